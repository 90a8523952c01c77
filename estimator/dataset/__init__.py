"""The clothlift dataset (numpy only): the on-disk format (`storage`) and the augmentations training draws
from it (`occlusion`, `noise`, `rotation`).

The format's public names are re-exported here: ``from estimator.dataset import open_dataset``.
"""

from estimator.dataset.storage import (
                                       FORMAT_VERSION,
                                       MANIFEST_NAME,
                                       SPLITS,
                                       ClothDataset,
                                       DatasetError,
                                       Sample,
                                       camera_of,
                                       open_dataset,
                                       read_manifest,
                                       read_shard,
                                       write_shard,
)

__all__ = ["FORMAT_VERSION", "MANIFEST_NAME", "SPLITS", "ClothDataset", "DatasetError", "Sample", "camera_of",
           "open_dataset", "read_manifest", "read_shard", "write_shard"]
