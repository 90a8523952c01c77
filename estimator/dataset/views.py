"""How each sample of a dataset was recorded (its cloth side, camera and true table), and how a model reads it.

A rendered view (`cloth_env.data.views`, format 2) records the camera as the rig knows it (pose in the rig's
frame) and the true table plane in that frame; its label is in the table's frame (table top at z = 0). A model
reads such a sample as `ClothStateEstimator.predict` reads a depth image on its table: with the camera expressed
in the table's frame (`clothlift.core.table.camera_in_table_frame`) and, for a cloth of another side, in a world
scaled by the model's side over the cloth's (`estimator.inference.sizes`). Training reads every sample so, and
scores it in that scaled world (an error relative to the cloth's size).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clothlift.core.camera import FLAT_TABLE, CameraModel
from clothlift.core.storage import ClothDataset
from clothlift.core.table import camera_in_table_frame
from estimator.inference.sizes import size_factor


@dataclass(frozen=True)
class Views:
    """How the samples of a split were recorded, as `ClothStateEstimator.predict` reads them."""

    sides: np.ndarray
    """``(N,)`` float64 cloth side of each sample (m)."""
    cameras: list[CameraModel | None]
    """Each sample's camera as the rig knows it, pose in the rig's frame (None: none recorded)."""
    planes: np.ndarray
    """``(N, 4)`` float64 the true table plane ``(nx, ny, nz, d)`` in the rig's frame."""

    def flat(self) -> np.ndarray:
        """``(N,)`` bool: the samples whose table is exactly ``(0, 0, 1, 0)`` (the rig's frame is the table's)."""
        return np.all(self.planes == np.asarray(FLAT_TABLE), axis=1)

    def subset(self, indices: np.ndarray) -> Views:
        """The views of the samples ``indices`` (positions into this one), in that order."""
        return Views(self.sides[indices], [self.cameras[int(i)] for i in indices], self.planes[indices])

    def readings(self, model_side: float, nominal: CameraModel | None) -> tuple[np.ndarray, np.ndarray | None]:
        """How a model trained on ``model_side`` (m) with the camera ``nominal`` reads each sample in its true
        table's frame: the scale ``factors`` ``(N,)`` (model side / sample side: depth and label are multiplied by
        it) and the ``(N, 3, 4)`` float32 normalised projections of the sample cameras there, scaled; None when
        every sample is seen by ``nominal`` on the flat table at ``model_side`` (read as the model's own images).

        Raises:
            ValueError: a side outside `clothlift.core.grid.SIDE_RANGE`, or a sample that needs its camera where
                neither it nor ``nominal`` records one.
        """
        factors = np.array([1.0 if abs(float(s) - model_side) <= 1e-6 else size_factor(s, model_side)
                            for s in self.sides])
        own = [c is not None and nominal is not None and bool(nominal.view_differences(c)) for c in self.cameras]
        if not any(own) and bool(self.flat().all()) and bool((factors == 1.0).all()):
            return factors, None
        projections = np.empty((len(factors), 3, 4), dtype=np.float32)
        for i, (camera, plane, factor) in enumerate(zip(self.cameras, self.planes, factors, strict=True)):
            camera = camera or nominal
            if camera is None:
                raise ValueError(f"sample {i} is of another side or table, which needs its camera, but neither it "
                                 "nor the dataset's manifest records one")
            projections[i] = camera_in_table_frame(camera, plane).scaled(factor).normalized_projection()
        return factors, projections


def views_of(dataset: ClothDataset) -> Views:
    """Each sample's side, camera (the manifest's where the sample records none; None without either) and true
    table, in the dataset's (split's) order."""
    nominal = dataset.camera
    samples = [dataset[i] for i in range(len(dataset))]
    cameras = [nominal.unpack(s.camera) if nominal is not None and np.isfinite(s.camera).all() else nominal
               for s in samples]
    planes = np.stack([s.table_plane for s in samples]) if samples else np.zeros((0, 4))
    return Views(np.array([s.cloth_side for s in samples], dtype=np.float64), cameras, planes)
