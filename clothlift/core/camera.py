"""`CameraModel`: the pinhole model of a depth camera (pure numpy): projection, back-projection, visibility.

Pixel ``(v, u)`` (row, column) has its centre at image coordinates ``(u + 0.5, v + 0.5)``; depth is
planar, metres along the optical axis. ``world_from_camera``'s columns are the optical-frame axes in world
coordinates (x right, y down in the image, z forward along the view direction). A dataset manifest and a
checkpoint's provenance store the model as `CameraModel.to_dict`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

TOP_DOWN = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
"""``world_from_camera`` of a camera looking straight down, image columns along world +x, rows along -y."""
PACKED = 16
"""Entries of `CameraModel.pack`."""
FLAT_TABLE = (0.0, 0.0, 1.0, 0.0)
"""The table plane ``(nx, ny, nz, d)`` (points with n . x = d) of a rig whose frame is the table's."""


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``(3, 3)`` taking the unit vector ``a`` to the unit vector ``b`` (Rodrigues)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def table_frame(plane: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rotation (3, 3), translation (3,))`` of the rigid map from the table's frame (its top at z = 0) into
    the frame a table ``plane`` ``(nx, ny, nz, d)`` is given in: the smallest rotation taking z to the unit
    normal, then ``d`` along it."""
    n = np.asarray(plane[:3], dtype=np.float64)
    n = n / np.linalg.norm(n)
    return rotation_between(np.array([0.0, 0.0, 1.0]), n), float(plane[3]) * n


def to_table_frame(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Points ``(..., 3)`` (m) of the rig's frame, in which the table is ``plane``, in the table's frame."""
    rotation, translation = table_frame(plane)
    return (np.asarray(points, dtype=np.float64) - translation) @ rotation


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and pose of a depth camera; lengths in metres, intrinsics in pixels."""

    width: int
    """Image width (pixels)."""
    height: int
    """Image height (pixels)."""
    fx: float
    """Focal length along image columns (pixels)."""
    fy: float
    """Focal length along image rows (pixels)."""
    cx: float
    """Principal point, column (pixels, from the image's left edge)."""
    cy: float
    """Principal point, row (pixels, from the image's top edge)."""
    position: tuple[float, float, float]
    """Optical centre in the world frame (m)."""
    world_from_camera: tuple[tuple[float, float, float], ...] = TOP_DOWN
    """Rotation whose columns are the camera's x, y, z axes in world coordinates."""
    znear: float = 0.2
    """Near clipping distance (m)."""
    zfar: float = 3.0
    """Far clipping distance (m): the depth a renderer writes where it sees nothing."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        for name in ("fx", "fy", "cx", "cy", "znear", "zfar"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "position", tuple(float(v) for v in self.position))
        object.__setattr__(self, "world_from_camera", tuple(tuple(float(v) for v in row)
                                                            for row in self.world_from_camera))
        if self.width < 1 or self.height < 1 or self.fx <= 0 or self.fy <= 0 or len(self.position) != 3:
            raise ValueError(f"invalid camera: {self}")

    @classmethod
    def top_down(cls, width: int, height: int, fovy_deg: float, position: tuple[float, float, float],
                 znear: float = 0.2, zfar: float = 3.0) -> CameraModel:
        """A camera looking straight down with square pixels and the principal point at the image centre."""
        focal = 0.5 * height / float(np.tan(np.deg2rad(fovy_deg) / 2))
        return cls(width, height, focal, focal, width / 2, height / 2, position, TOP_DOWN, znear, zfar)

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view (degrees)."""
        return float(np.rad2deg(2 * np.arctan(0.5 * self.height / self.fy)))

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` in pixels."""
        return (self.height, self.width)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (lists for tuples), with ``fovy_deg`` for readers."""
        d = asdict(self)
        d["position"] = list(self.position)
        d["world_from_camera"] = [list(row) for row in self.world_from_camera]
        return {**d, "fovy_deg": self.fovy_deg}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        """Rebuild from `to_dict` output; also reads the older manifest keys ``pos`` and ``far``."""
        d = dict(data)
        if "pos" in d:
            d["position"] = d.pop("pos")
        if "far" in d:
            d["zfar"] = d.pop("far")
        d.pop("fovy_deg", None)
        try:
            return cls(**d)
        except TypeError as err:
            raise ValueError(f"not a camera description ({err}): {sorted(data)}") from err

    def pack(self) -> np.ndarray:
        """``(PACKED,)`` float64: fx, fy, cx, cy, position (3), ``world_from_camera`` row-major (9); a dataset
        stores one row a view (`unpack` with the manifest's camera gives it back)."""
        return np.array([self.fx, self.fy, self.cx, self.cy, *self.position,
                         *np.asarray(self.world_from_camera, dtype=np.float64).ravel()])

    def unpack(self, row: np.ndarray) -> CameraModel:
        """This camera's image size and clipping with the intrinsics and pose of a `pack` row ``(PACKED,)``."""
        r = np.asarray(row, dtype=np.float64)
        return CameraModel(self.width, self.height, r[0], r[1], r[2], r[3], tuple(r[4:7]),
                           tuple(map(tuple, r[7:16].reshape(3, 3))), self.znear, self.zfar)

    def moved(self, rotation: np.ndarray, translation: np.ndarray) -> CameraModel:
        """This camera with its pose mapped by the rigid motion ``x -> rotation @ x + translation`` (m)."""
        rot = np.asarray(rotation, dtype=np.float64)
        position = rot @ np.asarray(self.position) + np.asarray(translation, dtype=np.float64)
        world = rot @ np.asarray(self.world_from_camera, dtype=np.float64)
        return CameraModel(self.width, self.height, self.fx, self.fy, self.cx, self.cy, tuple(position),
                           tuple(map(tuple, world)), self.znear, self.zfar)

    def scaled(self, factor: float) -> CameraModel:
        """This camera in the world scaled by ``factor`` about its origin (x -> factor x): the same image of a
        scene ``factor`` times the size, its depth ``factor`` times as far."""
        factor = float(factor)
        if not factor > 0:
            raise ValueError(f"scale factor must be positive, got {factor}")
        x, y, z = self.position
        return replace(self, position=(factor * x, factor * y, factor * z), znear=self.znear * factor,
                       zfar=self.zfar * factor)

    def camera_frame(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` (m) in the camera frame ``(..., 3)`` (m; z along the optical axis)."""
        rotation = np.asarray(self.world_from_camera, dtype=np.float64)
        return (np.asarray(points, dtype=np.float64) - np.asarray(self.position)) @ rotation

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` (column u, row v; pixel centres at +0.5) of world points ``(..., 3)``
        (m). Points behind the camera get NaN."""
        local = self.camera_frame(points)
        z = np.where(local[..., 2] > 0, local[..., 2], np.nan)
        return np.stack([self.fx * local[..., 0] / z + self.cx, self.fy * local[..., 1] / z + self.cy], -1)

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """Back-project a planar depth image ``(H, W)`` (m) into world points ``(H * W, 3)`` float32 (m)."""
        h, w = depth.shape
        if (h, w) != self.image_size:
            raise ValueError(f"depth is {h}x{w} but the camera renders {self.height}x{self.width}")
        v, u = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
        z = depth.astype(np.float64)
        local = np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], -1)
        rotation = np.asarray(self.world_from_camera)
        return (local.reshape(-1, 3) @ rotation.T + np.asarray(self.position)).astype(np.float32)

    def normalized_projection(self) -> np.ndarray:
        """The ``(3, 4)`` matrix taking world ``(x, y, z, 1)`` (m) to homogeneous image coordinates in [-1, 1]
        (torch's ``grid_sample`` convention with ``align_corners=False``: -1 and 1 are the image's outer
        edges). Divide the first two rows' results by the third's (the depth, m)."""
        rotation = np.asarray(self.world_from_camera, dtype=np.float64)
        w, h = self.width, self.height
        intrinsics = np.array([[2 * self.fx / w, 0.0, 2 * self.cx / w - 1],
                               [0.0, 2 * self.fy / h, 2 * self.cy / h - 1], [0.0, 0.0, 1.0]])
        extrinsics = np.concatenate([rotation.T, -rotation.T @ np.asarray(self.position)[:, None]], 1)
        return intrinsics @ extrinsics

    def in_view(self, points: np.ndarray, margin_px: float = 1.0) -> bool:
        """Whether every world point ``(N, 3)`` (m) projects inside the image, ``margin_px`` from its border."""
        uv = self.project(points)
        size = np.array([self.width, self.height], dtype=np.float64)
        return bool(np.isfinite(uv).all() and (uv >= margin_px).all() and (uv <= size - margin_px).all())

    def view_differences(self, other: CameraModel, atol: float = 1e-6) -> list[str]:
        """The fields in which ``other`` sees the scene differently (image size, intrinsics, pose); empty when
        the two give the same depth image."""
        names = ("width", "height", "fx", "fy", "cx", "cy", "position", "world_from_camera")
        return [f"{n} {getattr(self, n)} vs {getattr(other, n)}" for n in names
                if not np.allclose(np.asarray(getattr(self, n), float), np.asarray(getattr(other, n), float),
                                   rtol=0.0, atol=atol)]


DEFAULT_CAMERA = CameraModel.top_down(128, 128, 45.0, (0.0, 0.0, 1.4))
"""The default scene's depth camera (`cloth_env.sim.config.CameraConfig`'s defaults): 128x128 pixels, 45
degrees vertical field of view, 1.4 m straight above the table's centre."""


def visible_vertices(vertices: np.ndarray, depth: np.ndarray, camera: CameraModel, tolerance: float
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
    uv = camera.project(vertices)
    col = np.clip(np.nan_to_num(np.floor(uv[..., 0]), nan=-1), 0, w - 1).astype(np.int64)
    row = np.clip(np.nan_to_num(np.floor(uv[..., 1]), nan=-1), 0, h - 1).astype(np.int64)
    seen = depth[np.arange(n)[:, None], row, col]
    return camera.camera_frame(vertices)[..., 2] <= seen + tolerance
