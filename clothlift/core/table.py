"""The table plane from a depth image itself (pure numpy): a robust plane fit to the pixels around the cloth.

A real rig knows its table to a few millimetres at best; the depth image shows it to better than that. The
table is the largest plane in the view: `fit_table_plane` finds it by RANSAC over the back-projected pixels
(seeded, so a fit is reproducible; candidates scored on up to `SCORED_POINTS` pixels) and refines it by
least squares on its inliers. The plane comes in the frame of the camera it was read with, as
``(nx, ny, nz, d)`` (points with n . x = d, n the unit normal towards the camera), the form
`clothlift.core.camera.to_table_frame` takes.
"""

from __future__ import annotations

import warnings

import numpy as np

from clothlift.core.camera import CameraModel, table_frame, to_table_frame

MIN_TABLE_PIXELS = 200
"""Fewer table pixels than this cannot place the plane: `fit_table_plane` raises."""


SCORED_POINTS = 2048
"""Pixels (drawn once, seeded) on which RANSAC counts each candidate plane's inliers."""


class TableFitError(ValueError):
    """Too little of the table is in view to fit its plane."""


def fit_table_plane(depth: np.ndarray, camera: CameraModel, mask: np.ndarray | None = None,
                    inlier: float = 0.003, iterations: int = 200, seed: int = 0) -> np.ndarray:
    """The table plane ``(4,)`` of a depth image ``(H, W)`` (m, 0: missing) read with ``camera``.

    Args:
        mask: ``(H, W)`` bool, pixels that may be table (e.g. not the cloth's, or not clutter's); default all.
        inlier: distance (m) within which a point lies on a candidate plane.
        iterations: RANSAC draws of three points.
        seed: the draws' seed.

    Raises:
        TableFitError: fewer than `MIN_TABLE_PIXELS` valid pixels, or no plane with that many inliers.
    """
    depth = np.asarray(depth, dtype=np.float64)
    valid = (depth > 0) & np.isfinite(depth) & (depth < camera.zfar - 1e-3)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    points = camera.backproject(np.where(valid, depth, 0.0)).astype(np.float64)[valid.ravel()]
    if len(points) < MIN_TABLE_PIXELS:
        raise TableFitError(f"only {len(points)} valid pixels to fit the table plane to (need {MIN_TABLE_PIXELS}): "
                            "show more of the table around the cloth, or pass the table plane yourself")
    rng = np.random.default_rng(seed)
    a, b, c = (points[k] for k in rng.integers(0, len(points), (3, iterations)))  # (iterations, 3) each
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    keep = norms > 1e-9
    normals, a = normals[keep] / norms[keep, None], a[keep]
    scored = points[rng.choice(len(points), min(len(points), SCORED_POINTS), replace=False)]
    counts = (np.abs(_dot(scored[:, None], normals) - (a * normals).sum(1)) < inlier).sum(0)  # each draw's inliers
    best = None
    if len(counts):
        normal = normals[int(np.argmax(counts))]
        offset = float(normal @ a[int(np.argmax(counts))])
        if int((np.abs(_dot(points, normal) - offset) < inlier).sum()) >= MIN_TABLE_PIXELS:
            best = (normal, offset)
    if best is None:
        raise TableFitError(f"no plane holds {MIN_TABLE_PIXELS} pixels within {inlier * 1000:.0f} mm: is the table "
                            "in view?")
    normal, offset = best
    for _ in range(2):  # least squares on the inliers, twice
        on = points[np.abs(_dot(points, normal) - offset) < inlier]
        centre = on.mean(axis=0)
        spread = np.einsum("pi,pj->ij", on - centre, on - centre)
        normal = np.linalg.eigh(spread)[1][:, 0]  # the direction of least spread
        offset = float(normal @ centre)
    if normal @ (np.asarray(camera.position) - centre) < 0:  # the normal points towards the camera
        normal, offset = -normal, -offset
    return np.array([*normal, offset])


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(x * y).sum(-1)`` over the last axis of 3 with elementwise arithmetic (no BLAS call, whose threads
    would keep spinning against torch's after every fit)."""
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]


def camera_in_table_frame(camera: CameraModel, plane: np.ndarray) -> CameraModel:
    """``camera`` (its pose in the rig's frame) expressed in the frame of the table ``plane`` ``(4,)`` of that
    frame (`clothlift.core.camera.table_frame`: the table top at z = 0, its normal along +z)."""
    rotation, translation = table_frame(np.asarray(plane, dtype=np.float64))
    return camera.moved(rotation.T, -rotation.T @ translation)


def tilt_deg(camera: CameraModel) -> float:
    """Angle (degrees) between ``camera``'s optical axis and straight down (-z of its frame)."""
    axis = np.asarray(camera.world_from_camera, dtype=np.float64)[:, 2]
    return float(np.degrees(np.arccos(np.clip(-axis[2] / np.linalg.norm(axis), -1.0, 1.0))))


def median3(image: np.ndarray) -> np.ndarray:
    """``image (H, W)`` (m; 0: missing) with each valid pixel the median of the valid pixels of its 3x3
    neighbourhood: a sensor's speckle and flying pixels out (an outline's corners lose a pixel)."""
    padded = np.pad(np.where(image > 0, image, np.nan), 1, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, (3, 3)).reshape(*image.shape, 9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-missing windows
        median = np.nanmedian(windows, axis=-1)
    return np.where(image > 0, np.nan_to_num(median, nan=0.0), 0.0)


def cloth_mask(depth: np.ndarray, camera: CameraModel, plane: np.ndarray, above: float = 0.003,
               sigmas: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """The pixels of ``depth (H, W)`` (m; 0: missing) that see the cloth, over the table ``plane`` (4,) of the
    camera's frame, and the depth they were read from.

    A pixel sees the cloth when its point lies more than ``above`` (m) over the table, or more than ``sigmas``
    times the table's height noise where that is higher (the median absolute deviation x 1.48 of the pixels
    within 1 cm of the table); on such a noisy image the depth is first filtered with `median3`.

    Returns:
        ``(mask (H, W) bool, depth (H, W) float64 m)``: the depth as filtered, or as given.
    """
    image = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0)
    valid = image > 0

    def heights_and_noise(img: np.ndarray) -> tuple[np.ndarray, float]:
        heights = to_table_frame(camera.backproject(img), plane)[:, 2].reshape(img.shape)
        floor = heights[valid & (np.abs(heights) < 0.01)]
        return heights, 1.48 * float(np.median(np.abs(floor - np.median(floor)))) if len(floor) > 50 else 0.0

    heights, noise = heights_and_noise(image)
    if sigmas * noise > above:
        image = median3(image)
        heights, noise = heights_and_noise(image)
    return valid & (heights > max(above, sigmas * noise)), image


OCCLUDER_MARGIN = 0.05
"""An occluder's pixels lie more than this (m) above every part of the cloth (`occluder_mask`)."""


def occluder_mask(depth: np.ndarray, camera: CameraModel, plane: np.ndarray, cloth_top: float,
                  margin: float = OCCLUDER_MARGIN) -> np.ndarray:
    """The pixels of ``depth (H, W)`` (m; 0: missing) that see something nearer the camera than any cloth can
    be: a point more than ``margin`` over ``cloth_top`` (m above the table ``plane (4,)``, the highest point of
    the cloth as a mesh places it), in a region of such pixels that touches the image border (a robot's arm,
    a tool reaching in). ``(H, W)`` bool; what such pixels show is neither cloth nor table."""
    from scipy import ndimage

    image = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0)
    heights = to_table_frame(camera.backproject(image), plane)[:, 2].reshape(image.shape)
    high = (image > 0) & (heights > cloth_top + margin)
    if not high.any():
        return high
    labels, _ = ndimage.label(high)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    return np.isin(labels, border[border > 0])
