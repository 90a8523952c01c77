"""Any cloth size through one model: a square cloth of side S is read as the checkpoint's cloth in a world
scaled by ``reference / S``.

A model learns the 21x21 template at its training side (0.5 m for the shipped checkpoints). Seen by a camera,
a cloth of side S with the world scaled by ``k = reference / S`` about the table frame's origin is a cloth of
the reference side, every height and distance ``k`` times larger, and the same image: the depth ``k`` times as
far, read with the camera moved ``k`` times as far from the origin (`clothlift.core.camera.CameraModel.scaled`).
The model predicts in that world and the vertices are scaled back by ``1 / k``. The image is the same, so the
cloth covers as many pixels as it does; what changes is the density the metric window samples it at (a 0.3 m
cloth 1.4 m away is read as a 0.5 m cloth 2.33 m away). Sizes are square cloths of `SIDE_RANGE`.
"""

from __future__ import annotations

import numpy as np

from clothlift.core.camera import CameraModel
from clothlift.core.grid import SIDE_RANGE


def size_factor(cloth_side: float, reference_side: float) -> float:
    """``reference_side / cloth_side``, the scale that makes a cloth of ``cloth_side`` (m) the checkpoint's;
    ValueError for a side outside `SIDE_RANGE`."""
    side = float(cloth_side)
    if not SIDE_RANGE[0] - 1e-6 <= side <= SIDE_RANGE[1] + 1e-6:  # sides stored as float32 round off
        raise ValueError(f"cloth_side {side:g} m is outside {SIDE_RANGE[0]:g} to {SIDE_RANGE[1]:g} m, the square "
                         "cloths the estimator reads (rectangles are not supported)")
    return float(reference_side) / side


def scaled_view(depth: np.ndarray, camera: CameraModel, factor: float) -> tuple[np.ndarray, CameraModel]:
    """``depth`` ``(..., H, W)`` (m; 0 or NaN: missing, kept) and its ``camera``, in the world scaled by
    ``factor`` about its origin: the depth ``factor`` times as far and the camera `CameraModel.scaled`."""
    return (np.asarray(depth) * np.float32(factor)).astype(np.float32), camera.scaled(factor)
