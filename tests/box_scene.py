"""A stand-in cloth for tests: flat-topped squares on a table, and the planar depth a camera sees of them."""

from __future__ import annotations

import torch

from clothlift.core.camera import CameraModel
from estimator.network.framing import pixel_rays

Box = tuple[float, float, float, float]
"""A flat-topped square ``(x, y, half side, height over the table)`` (m)."""


def box_depth(camera: CameraModel, boxes: list[Box], table: float = 0.0) -> torch.Tensor:
    """Planar depth ``(H, W)`` float32 (m) of ``boxes`` on a table top at z = ``table`` (m), seen by ``camera``
    (its pose in the same frame)."""
    projection = torch.tensor(camera.normalized_projection(), dtype=torch.float32)
    rays, origin = pixel_rays(projection, camera.height, camera.width)
    depth = (table - origin[2]) / rays[:, 2]
    for x, y, half, height in boxes:
        d = (table + height - origin[2]) / rays[:, 2]
        hit = origin + d[:, None] * rays
        inside = ((hit[:, 0] - x).abs() <= half) & ((hit[:, 1] - y).abs() <= half)
        depth = torch.where(inside, torch.minimum(depth, d), depth)
    return depth.reshape(camera.height, camera.width)
