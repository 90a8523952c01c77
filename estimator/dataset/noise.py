"""Depth-sensor noise augmentation: Gaussian pixel noise of a random per-image strength.

A structured-light or stereo depth camera about 1.4 m above a table has a few millimetres of pixel noise;
the simulator's depth has none. Training on noisy copies (WenbWa/TRTM adds depth noise as well) keeps the
estimator from relying on sub-millimetre depth detail that a real camera does not deliver.
"""

from __future__ import annotations

import numpy as np


def depth_noise(depth: np.ndarray, rng: np.random.Generator, max_std: float) -> np.ndarray:
    """Add Gaussian noise to every pixel, in place; each image draws its standard deviation uniformly
    from ``[0, max_std]``, so the network sees clean and noisy images alike.

    Args:
        depth: ``(N, H, W)`` float32 metres, modified in place and returned.
        rng: the random generator (the caller seeds it per epoch, so runs repeat).
        max_std: the largest per-image standard deviation, metres; 0 leaves the images unchanged.
    """
    if max_std < 0:
        raise ValueError(f"max_std must be >= 0 metres, got {max_std}")
    if max_std == 0 or depth.size == 0:
        return depth
    std = rng.uniform(0.0, max_std, len(depth)).astype(np.float32)
    depth += rng.standard_normal(depth.shape, dtype=np.float32) * std[:, None, None]
    return depth
