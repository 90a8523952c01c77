"""The pinhole model of a dataset's depth camera (pure numpy): projection, back-projection, visibility.

``camera`` is the dictionary a dataset manifest stores (`cloth_env.camera.describe_camera`): intrinsics
``fx, fy, cx, cy`` (pixels), image ``width, height``, position ``pos`` (m) and the rotation
``world_from_camera``. Pixel ``(v, u)`` (row, column) has its centre at image coordinates ``(u + 0.5,
v + 0.5)``; depth is planar, metres along the optical axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def camera_frame(points: np.ndarray, camera: dict[str, Any]) -> np.ndarray:
    """World points ``(..., 3)`` (m) in the camera frame ``(..., 3)`` (m; z along the optical axis)."""
    rotation = np.asarray(camera["world_from_camera"], dtype=np.float64)
    return (np.asarray(points, dtype=np.float64) - np.asarray(camera["pos"], dtype=np.float64)) @ rotation


def project(points: np.ndarray, camera: dict[str, Any]) -> np.ndarray:
    """Pixel coordinates ``(..., 2)`` (column u, row v; pixel centres at +0.5) of world points ``(..., 3)`` (m).

    Points behind the camera get NaN.
    """
    local = camera_frame(points, camera)
    z = np.where(local[..., 2] > 0, local[..., 2], np.nan)
    return np.stack([camera["fx"] * local[..., 0] / z + camera["cx"], camera["fy"] * local[..., 1] / z + camera["cy"]],
                    -1)


def normalized_projection(camera: dict[str, Any]) -> np.ndarray:
    """The ``(3, 4)`` matrix taking world ``(x, y, z, 1)`` (m) to homogeneous image coordinates in [-1, 1]
    (torch's ``grid_sample`` convention with ``align_corners=False``: -1 and 1 are the image's outer edges).
    Divide the first two rows' results by the third's (the depth, m)."""
    rotation = np.asarray(camera["world_from_camera"], dtype=np.float64)
    w, h = camera["width"], camera["height"]
    intrinsics = np.array([[2 * camera["fx"] / w, 0.0, 2 * camera["cx"] / w - 1],
                           [0.0, 2 * camera["fy"] / h, 2 * camera["cy"] / h - 1], [0.0, 0.0, 1.0]])
    extrinsics = np.concatenate([rotation.T, -rotation.T @ np.asarray(camera["pos"], dtype=np.float64)[:, None]], 1)
    return intrinsics @ extrinsics


def backproject(depth: np.ndarray, camera: dict[str, Any]) -> np.ndarray:
    """Back-project a planar depth image ``(H, W)`` (m) into world points ``(H * W, 3)`` float32 (m)."""
    h, w = depth.shape
    if (h, w) != (camera["height"], camera["width"]):
        raise ValueError(f"depth is {h}x{w} but the camera renders {camera['height']}x{camera['width']}")
    v, u = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
    z = depth.astype(np.float64)
    local = np.stack([(u - camera["cx"]) * z / camera["fx"], (v - camera["cy"]) * z / camera["fy"], z], -1)
    rotation = np.asarray(camera["world_from_camera"])
    return (local.reshape(-1, 3) @ rotation.T + np.asarray(camera["pos"])).astype(np.float32)


def visible_vertices(vertices: np.ndarray, depth: np.ndarray, camera: dict[str, Any], tolerance: float
                     ) -> np.ndarray:
    """Which vertices the camera sees: ``(N, V)`` bool for vertices ``(N, V, 3)`` and depth ``(N, H, W)`` (m).

    A vertex is visible when its depth is at most ``tolerance`` (m) behind the surface seen by the pixel it
    projects to. A visible vertex's centre lies one cloth radius behind the rendered surface and one under
    another layer at least three, so twice the radius separates the two (`evaluate` uses that).
    """
    if vertices.ndim != 3 or depth.ndim != 3 or len(vertices) != len(depth):
        raise ValueError(f"need vertices (N, V, 3) and depth (N, H, W) of the same N, got {vertices.shape} and "
                         f"{depth.shape}")
    n, h, w = depth.shape
    uv = project(vertices, camera)
    col = np.clip(np.nan_to_num(np.floor(uv[..., 0]), nan=-1), 0, w - 1).astype(np.int64)
    row = np.clip(np.nan_to_num(np.floor(uv[..., 1]), nan=-1), 0, h - 1).astype(np.int64)
    seen = depth[np.arange(n)[:, None], row, col]
    return camera_frame(vertices, camera)[..., 2] <= seen + tolerance
