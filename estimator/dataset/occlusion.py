"""Erasing parts of depth images: training-time cutout and evaluation-time occlusion of the cloth.

Erased pixels are set to a fill depth; the estimator uses its normalisation mean (``model.fill_value``),
which is 0 after normalisation, for both cutout and occlusion, so the model is tested on the kind of
erasure it was trained with.

Cloth pixels are those noticeably closer to the camera than the table: ``depth < table - threshold``, with
the table depth estimated per image as a high percentile (99th) of the pixels that see something (depth
below the camera's far value). This holds for the top-down camera of clothlift's scenes, whose table plane
fills the background at one depth; pass ``table_depth`` to override it.

Occlusion masks cover a chosen fraction of the cloth's image area exactly (up to ties): a distance field
around a random cloth pixel is thresholded at the quantile of its values over the cloth pixels. A
Chebyshev distance with a random aspect ratio gives a rectangle; a Euclidean distance divided by a random
smooth angular radius function gives a star-shaped, non-rectangular blob.
"""

from __future__ import annotations

import numpy as np

SHAPES = ("rect", "blob")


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
    if shape == "blob":
        theta = np.arctan2(dr, dc)
        radius = np.ones_like(theta)
        for k in range(2, 6):
            radius += rng.uniform(0.0, 0.15) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
        return np.hypot(dr, dc) / radius
    raise ValueError(f"unknown occlusion shape {shape!r}; valid shapes are {SHAPES}")


def occlusion_mask(cloth: np.ndarray, fraction: float, shape: str, rng: np.random.Generator) -> np.ndarray:
    """A mask covering ``fraction`` of the cloth pixels with one rectangle or blob.

    Args:
        cloth: ``(H, W)`` bool cloth mask (`cloth_mask`).
        fraction: share of the cloth pixels to cover, in [0, 1].
        shape: ``"rect"`` or ``"blob"``.
        rng: random generator (centre, aspect ratio, blob outline).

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
    field = _distance_field(shape, *cloth.shape, centre, rng)
    threshold = np.partition(field.ravel()[pixels], k - 1)[k - 1]
    return field <= threshold


def occlude(depth: np.ndarray, fraction: float, shape: str, fill: float, seed: int = 0,
            table: float | None = None, threshold: float = 0.002, far: float | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Occlude ``fraction`` of each image's cloth area, repeatably.

    Args:
        depth: ``(N, H, W)`` float32 metres.
        fraction: share of each image's cloth pixels to erase.
        shape: ``"rect"`` or ``"blob"``.
        fill: depth written to erased pixels, metres.
        seed: image ``i`` uses ``np.random.default_rng([seed, i])``.
        table, threshold, far: cloth detection (`cloth_mask`).

    Returns:
        The occluded copy ``(N, H, W)`` float32 and the achieved cloth fractions ``(N,)``.
    """
    out = np.array(depth, dtype=np.float32, copy=True)
    achieved = np.zeros(len(out))
    for i, image in enumerate(out):
        cloth = cloth_mask(image, table, threshold, far)
        mask = occlusion_mask(cloth, fraction, shape, np.random.default_rng([seed, i]))
        achieved[i] = (mask & cloth).sum() / max(cloth.sum(), 1)
        image[mask] = fill
    return out, achieved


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
