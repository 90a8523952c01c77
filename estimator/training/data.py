"""What training reads: one split of one or several datasets, joined, with how the model reads each sample.

Samples recorded with their own camera, table or cloth side (rendered views, `estimator.dataset.views`) are read
in their true table's frame, scaled to the model's cloth side: the depth and the label are multiplied by the
sample's factor at each step (after augmentation, which sees the depth as the camera did), and the model
back-projects the depth with the sample's projection. A split whose samples are all seen by the model's camera
on the flat table at its side is read as before, without projections.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clothlift.core.camera import CameraModel
from clothlift.core.storage import MATERIAL_KEYS, DatasetError, open_dataset
from estimator.dataset.views import Views, views_of

BENDING = MATERIAL_KEYS.index("bending")


@dataclass(frozen=True)
class TrainSplit:
    """One split of the training data, every array in the same sample order."""

    depth: np.ndarray
    """``(N, H, W)`` float32 metres, as recorded."""
    vertices: np.ndarray
    """``(N, V, 3)`` float32 metres, the labels in the sample's table frame, as recorded."""
    factors: np.ndarray
    """``(N,)`` float32 the model's cloth side over the sample's (depth and label are scaled by it)."""
    projections: np.ndarray | None
    """``(N, 3, 4)`` float32 normalised projection of each sample's camera in its table's frame, scaled; None: all
    seen by the model's camera on the flat table at its side."""
    held_out: int
    """Samples left out for their bending (`TrainConfig.hold_out_bending`)."""

    def __len__(self) -> int:
        return len(self.depth)

    def scaled(self, indices: np.ndarray, depth: np.ndarray, vertices: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``depth`` ``(B, H, W)`` and ``vertices`` ``(B, V, 3)`` of the samples ``indices`` (augmented copies)
        in the model's world, and their projections ``(B, 3, 4)`` (None as `projections`)."""
        if self.projections is None:
            return depth, vertices, None
        f = self.factors[indices][:, None, None]
        return (depth * f).astype(np.float32), (vertices * f).astype(np.float32), self.projections[indices]


@dataclass(frozen=True)
class RawSplit:
    """A split as the datasets store it, before the model's side and camera are known."""

    depth: np.ndarray
    """``(N, H, W)`` float32 metres."""
    vertices: np.ndarray
    """``(N, V, 3)`` float32 metres."""
    views: list[Views]
    """How the samples were recorded, one `Views` a dataset (that gave samples), in order."""
    held_out: int
    """Samples left out for their bending."""


def read_split(directories: tuple[str, ...], split: str, limit: int | None,
               hold_out_bending: tuple[float, float] | None) -> RawSplit:
    """``split`` of each of ``directories`` (its first ``limit`` samples, all for None), less the samples whose
    bending lies in ``hold_out_bending``, joined. Image and mesh shapes must agree (`DatasetError` otherwise)."""
    depth: list[np.ndarray] = []
    vertices: list[np.ndarray] = []
    views: list[Views] = []
    held = 0
    for directory in directories:
        dataset = open_dataset(directory, split)
        if limit is not None:
            dataset = dataset.subset(slice(0, limit))
        if len(dataset) == 0:
            continue
        if hold_out_bending is not None:
            bending = dataset.materials()[:, BENDING]
            low, high = hold_out_bending
            keep = np.flatnonzero(~((bending >= np.float32(low)) & (bending <= np.float32(high))))
            held += len(dataset) - len(keep)
            dataset = dataset.subset(keep)
            if len(dataset) == 0:
                continue
        d, v = dataset.arrays()
        if depth and (d.shape[1:] != depth[0].shape[1:] or v.shape[1:] != vertices[0].shape[1:]):
            raise DatasetError(f"{directory} has images {d.shape[1:]} and meshes {v.shape[1:]}, but "
                               f"{directories[0]} has {depth[0].shape[1:]} and {vertices[0].shape[1:]}: train "
                               "together only datasets of one image size and grid")
        depth.append(d)
        vertices.append(v)
        views.append(views_of(dataset))
    if not depth:
        return RawSplit(np.zeros((0, 1, 1), np.float32), np.zeros((0, 1, 3), np.float32), [], held)
    return RawSplit(np.concatenate(depth), np.concatenate(vertices), views, held)


def as_read(raw: RawSplit, model_side: float, camera: CameraModel | None) -> TrainSplit:
    """``raw`` as a model of ``model_side`` (m) trained on ``camera`` reads it (`Views.readings`)."""
    factors, projections = [], []
    for views in raw.views:
        f, p = views.readings(model_side, camera)
        factors.append(f)
        projections.append(p)
    if any(p is not None for p in projections):
        if camera is None:
            raise DatasetError("the training data has views of their own camera, table or side, but records no "
                               "camera of its own for the model")
        nominal = camera.normalized_projection().astype(np.float32)
        joined: np.ndarray | None = np.concatenate(
            [p if p is not None else np.broadcast_to(nominal, (len(f), 3, 4))
             for f, p in zip(factors, projections, strict=True)])
    else:
        joined = None
    scale = np.concatenate(factors).astype(np.float32) if factors else np.ones(0, np.float32)
    return TrainSplit(raw.depth, raw.vertices, scale, joined, raw.held_out)
