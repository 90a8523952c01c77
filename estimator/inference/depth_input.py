"""The depth-input contract of every estimator: what `ClothStateEstimator.predict` accepts, and how it
repairs what a real depth camera leaves out.

- Depth is float32 metres along the optical axis (planar depth), ``(H, W)`` or ``(B, H, W)`` at the
  checkpoint's image size.
- A pixel that is 0, NaN or infinite is **missing** (a real depth camera reports 0 where it sees nothing:
  at depth edges, on dark or specular spots, outside its range). Missing pixels are filled before the
  network, from their nearest valid neighbours: repeatedly, every missing pixel with a valid 3x3 neighbour
  takes the mean of its valid neighbours, until none is left (`fill_missing`).
- An image must keep at least `MIN_VALID_SHARE` of its pixels valid, every valid pixel must lie inside the
  training camera's clipping range ``(znear, zfar]`` (1 % tolerance), and the median valid depth must lie
  within a factor `MAX_SCALE` of the training data's mean depth. Otherwise the image cannot come from the
  checkpoint's camera (millimetres given as metres, a camera ten times too far, an empty frame) and
  `check_depth` raises `ValueError` saying what was expected: the estimate would be silently wrong.
- Negative depth is never valid and raises.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

MIN_VALID_SHARE = 0.5
"""Least share of an image's pixels that must be valid (not 0, NaN or infinite)."""
MAX_SCALE = 2.0
"""Largest factor between an image's median valid depth and the training data's mean depth."""


def missing_mask(depth: torch.Tensor) -> torch.Tensor:
    """``(B, H, W)`` bool: the pixels that are missing (0, NaN or infinite)."""
    return ~torch.isfinite(depth) | (depth == 0)


def check_depth(depth: torch.Tensor, depth_mean: float, znear: float | None = None, zfar: float | None = None
                ) -> None:
    """Raise `ValueError` unless every image of ``depth`` ``(B, H, W)`` (m) can come from the checkpoint's
    camera (see the module docstring). ``depth_mean`` (m) is the training data's mean depth; ``znear`` and
    ``zfar`` (m) the training camera's clipping range, when the checkpoint records it."""
    missing = missing_mask(depth)
    valid = depth[~missing]
    if bool((valid < 0).any()):
        raise ValueError("depth has negative values; it must be metres along the optical axis (>= 0; 0 or NaN marks a "
                         "missing pixel)")
    share = (~missing).flatten(1).float().mean(1)
    if bool((share < MIN_VALID_SHARE).any()):
        worst = float(share.min())
        raise ValueError(f"a depth image has only {100 * worst:.0f} % valid pixels (0, NaN and inf are missing); the "
                         f"estimator needs at least {100 * MIN_VALID_SHARE:.0f} % of the image seen")
    expected = (f"metres along the optical axis from the checkpoint's camera (about {depth_mean:.2f} m on average"
                + (f", within {znear:g} to {zfar:g} m" if znear is not None and zfar is not None else "") + ")")
    if znear is not None and zfar is not None:
        lo, hi = float(valid.min()), float(valid.max())
        if lo < znear * 0.99 or hi > zfar * 1.01:
            raise ValueError(f"depth values span {lo:.3g} to {hi:.3g}, outside the camera's range: "
                             f"expected {expected}; convert millimetres to metres, or use a checkpoint trained on "
                             "your camera")
    for b in range(len(depth)):
        median = float(depth[b][~missing[b]].median())
        if not depth_mean / MAX_SCALE <= median <= depth_mean * MAX_SCALE:
            raise ValueError(f"a depth image's median is {median:.3g}, but expected {expected}; convert millimetres "
                             "to metres, or use a checkpoint trained on your camera's view")


def fill_missing(depth: torch.Tensor) -> torch.Tensor:
    """``(B, H, W)`` metres with every missing pixel (0, NaN, inf) filled from its nearest valid neighbours
    (iterated 3x3 mean of the valid ones); images without missing pixels come back unchanged."""
    missing = missing_mask(depth)
    if not bool(missing.any()):
        return depth
    valid = (~missing).unsqueeze(1).to(depth.dtype)               # (B, 1, H, W)
    x = torch.where(missing, torch.zeros_like(depth), depth).unsqueeze(1)
    for _ in range(max(depth.shape[-2:])):
        total = F.avg_pool2d(x * valid, 3, 1, 1, count_include_pad=False)
        count = F.avg_pool2d(valid, 3, 1, 1, count_include_pad=False)
        grow = (valid == 0) & (count > 0)
        if not bool(grow.any()):
            break
        x = torch.where(grow, total / count.clamp_min(1e-12), x)
        valid = torch.where(grow, torch.ones_like(valid), valid)
    return x.squeeze(1)
