"""Erasing parts of depth images: training-time cutout and evaluation-time occlusion of the cloth.

Erased pixels are set to a fill depth; the estimator uses its normalisation mean (``model.fill_value``),
which is 0 after normalisation, for both cutout and the erasing occluders (rectangles and blobs), so the
model is tested on the kind of erasure it was trained with; the third occluder, an arm, is seen instead
(below).

Cloth pixels are those noticeably closer to the camera than the table: ``depth < table - threshold``, with
the table depth estimated per image as a high percentile (99th) of the pixels that see something (depth
below the camera's far value). This holds for the top-down camera of clothlift's scenes, whose table plane
fills the background at one depth; pass ``table_depth`` to override it.

Occlusion masks cover a chosen fraction of the cloth's image area exactly (up to ties): a distance field
around a random cloth pixel is thresholded at the quantile of its values over the cloth pixels. A
Chebyshev distance with a random aspect ratio gives a rectangle; a Euclidean distance divided by a random
smooth angular radius function gives a star-shaped, non-rectangular blob; the distance to a segment from
a random point of the image border to the cloth pixel gives an *arm* reaching in. Rectangles and blobs are
erased (set to the fill depth); an arm is a nearer occluder, as a robot's arm is: its pixels take the
depth of a surface `ARM_HEIGHT` above the table, so the camera sees the arm, not a hole.

`drop_pixels` makes the other thing a real depth camera does: pixels with no reading (0), most of them at
depth edges (where a structured-light or stereo camera loses the surface), the rest scattered.
"""

from __future__ import annotations

import numpy as np

SHAPES = ("rect", "blob", "arm")
"""Occluder shapes: a rectangle and a blob, erased, and an arm reaching in from the border, seen nearer."""
ARM_HEIGHT = (0.45, 0.9)
"""Range (m above the table) of the surface an arm occluder shows the camera."""
EDGE_JUMP = 0.01
"""A pixel is at a depth edge when its 3x3 neighbourhood spans more than this (m)."""


def table_depth(depth: np.ndarray, far: float | None = None) -> float:
    """Estimated depth of the table plane in one ``(H, W)`` image, metres (99th percentile of valid pixels)."""
    valid = depth[np.isfinite(depth)]
    if far is not None:
        valid = valid[valid < far * (1 - 1e-6)]
    if valid.size == 0:
        raise ValueError("the depth image has no pixel closer than the far value; cannot find the table")
    return float(np.percentile(valid, 99))


def cloth_mask(depth: np.ndarray, table: float | None = None, threshold: float = 0.002,
               far: float | None = None) -> np.ndarray:
    """Boolean ``(H, W)`` mask of cloth pixels: ``depth < table - threshold`` (metres)."""
    table = table_depth(depth, far) if table is None else table
    return depth < table - threshold


def _distance_field(shape: str, height: int, width: int, centre: tuple[int, int],
                    rng: np.random.Generator) -> np.ndarray:
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    dr, dc = rows - centre[0], cols - centre[1]
    if shape == "rect":
        aspect = np.exp(rng.uniform(-np.log(2.5), np.log(2.5)))
        return np.maximum(np.abs(dr) * np.sqrt(aspect), np.abs(dc) / np.sqrt(aspect))
    if shape == "arm":
        side, t = rng.integers(4), rng.uniform(0, 1)
        start = [(0.0, t * width), (height - 1.0, t * width), (t * height, 0.0), (t * height, width - 1.0)][side]
        sr, sc = start[0] - centre[0], start[1] - centre[1]
        length = max(np.hypot(sr, sc), 1e-9)
        along = np.clip((dr * sr + dc * sc) / length ** 2, 0.0, 1.0)  # 0 at the cloth pixel, 1 at the border
        return np.hypot(dr - along * sr, dc - along * sc)
    if shape == "blob":
        theta = np.arctan2(dr, dc)
        radius = np.ones_like(theta)
        for k in range(2, 6):
            radius += rng.uniform(0.0, 0.15) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
        return np.hypot(dr, dc) / radius
    raise ValueError(f"unknown occlusion shape {shape!r}; valid shapes are {SHAPES}")


def occlusion_mask(cloth: np.ndarray, fraction: float, shape: str, rng: np.random.Generator) -> np.ndarray:
    """A mask covering ``fraction`` of the cloth pixels with one rectangle, blob or arm (`SHAPES`).

    Args:
        cloth: ``(H, W)`` bool cloth mask (`cloth_mask`).
        fraction: share of the cloth pixels to cover, in [0, 1].
        shape: ``"rect"``, ``"blob"`` or ``"arm"``.
        rng: random generator (centre, aspect ratio, blob outline, arm direction).

    Returns:
        ``(H, W)`` bool; empty when ``fraction`` is 0 or the image has no cloth pixels.
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"occlusion fraction must lie in [0, 1], got {fraction}")
    if shape not in SHAPES:
        raise ValueError(f"unknown occlusion shape {shape!r}; valid shapes are {SHAPES}")
    mask = np.zeros(cloth.shape, dtype=bool)
    pixels = np.flatnonzero(cloth)
    k = int(round(fraction * pixels.size))
    if k == 0:
        return mask
    centre = np.unravel_index(rng.choice(pixels), cloth.shape)
    height, width = cloth.shape
    field = _distance_field(shape, height, width, centre, rng)
    threshold = np.partition(field.ravel()[pixels], k - 1)[k - 1]
    return field <= threshold


def occlude(depth: np.ndarray, fraction: float, shape: str, fill: float, seed: int = 0,
            table: float | None = None, threshold: float = 0.002, far: float | None = None,
            near: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Occlude ``fraction`` of each image's cloth area, repeatably.

    Args:
        depth: ``(N, H, W)`` float32 metres.
        fraction: share of each image's cloth pixels to erase.
        shape: ``"rect"``, ``"blob"`` or ``"arm"``.
        fill: depth written to erased pixels, metres (an arm writes its own nearer depth instead).
        seed: image ``i`` uses ``np.random.default_rng([seed, i])``.
        table, threshold, far: cloth detection (`cloth_mask`).
        near: the camera's near clipping distance (m): an arm is never nearer (a camera sees nothing nearer).

    Returns:
        The occluded copy ``(N, H, W)`` float32 and the achieved cloth fractions ``(N,)``.
    """
    out = np.array(depth, dtype=np.float32, copy=True)
    achieved = np.zeros(len(out))
    for i, image in enumerate(out):
        rng = np.random.default_rng([seed, i])
        below = table_depth(image, far) if table is None else table
        cloth = cloth_mask(image, below, threshold, far)
        mask = occlusion_mask(cloth, fraction, shape, rng)
        achieved[i] = (mask & cloth).sum() / max(cloth.sum(), 1)
        if shape == "arm":
            image[mask] = max(below - rng.uniform(*ARM_HEIGHT), near or 0.0)
        else:
            image[mask] = fill
    return out, achieved


def depth_edges(depth: np.ndarray, jump: float = EDGE_JUMP) -> np.ndarray:
    """``(H, W)`` bool: pixels whose 3x3 neighbourhood spans more than ``jump`` metres of depth."""
    padded = np.pad(depth, 1, mode="edge")
    h, w = depth.shape
    windows = np.stack([padded[r:r + h, c:c + w] for r in range(3) for c in range(3)])
    return windows.max(0) - windows.min(0) > jump


def drop_pixels(depth: np.ndarray, share: float, seed: int = 0, edge_share: float = 0.5) -> np.ndarray:
    """A copy of ``depth`` ``(N, H, W)`` with ``share`` of each image's pixels missing (0), repeatably.

    Up to ``edge_share`` of the dropped pixels are drawn from the depth edges (`depth_edges`), the rest from
    anywhere; image ``i`` uses ``np.random.default_rng([seed, i])``.
    """
    if not 0.0 <= share <= 1.0 or not 0.0 <= edge_share <= 1.0:
        raise ValueError(f"share and edge_share must lie in [0, 1], got {share} and {edge_share}")
    out = np.array(depth, dtype=np.float32, copy=True)
    for i, image in enumerate(out):
        rng = np.random.default_rng([seed, i])
        count = int(round(share * image.size))
        edges = np.flatnonzero(depth_edges(image))
        at_edges = rng.choice(edges, size=min(len(edges), int(round(edge_share * count))), replace=False)
        rest = rng.choice(np.setdiff1d(np.arange(image.size), at_edges), size=count - len(at_edges), replace=False)
        image.ravel()[np.concatenate([at_edges, rest])] = 0.0
    return out


def cutout(depth: np.ndarray, rng: np.random.Generator, prob: float, count: int,
           size: tuple[float, float], fill: float, threshold: float = 0.002) -> np.ndarray:
    """Cutout augmentation (DeVries and Taylor 2017), in place.

    With probability ``prob`` an image gets between 1 and ``count`` rectangles, each side drawn uniformly
    from ``size`` (fractions of the image side), each centred on a random cloth pixel (on a random pixel
    if the image shows no cloth), filled with ``fill`` metres.

    Args:
        depth: ``(N, H, W)`` float32 metres, modified in place and returned.
        rng: the random generator (the caller seeds it per epoch, so runs repeat).
        prob: per-image probability of any cutout.
        count: maximum rectangles per image.
        size: ``(min, max)`` rectangle side as a fraction of the image side.
        fill: depth written to erased pixels, metres.
        threshold: cloth detection threshold in metres (`cloth_mask`).
    """
    n, height, width = depth.shape
    for i in range(n):
        if prob <= 0 or rng.random() >= prob:
            continue
        pixels = np.flatnonzero(cloth_mask(depth[i], threshold=threshold))
        for _ in range(int(rng.integers(1, count + 1))):
            flat = rng.choice(pixels) if pixels.size else rng.integers(height * width)
            r, c = np.unravel_index(flat, (height, width))
            h = max(1, int(round(rng.uniform(*size) * height)))
            w = max(1, int(round(rng.uniform(*size) * width)))
            r0, c0 = max(0, r - h // 2), max(0, c - w // 2)
            depth[i, r0:r0 + h, c0:c0 + w] = fill
    return depth
