"""Test-time augmentation over the square's symmetries: predict the cloth turned and mirrored, and average.

A framing ``"cloth"`` model reads a metric, axis-aligned window on the table (`estimator.network.framing`). A
world turned by a quarter turn about the table's vertical axis, or mirrored across one of its axes, is the same
window turned or mirrored, which the camera gives without touching the image: the world point ``g x`` is seen
where ``x`` was, so the projection of the turned world is ``P g^-1``. The model predicts the turned cloth; ``g^-1``
brings each prediction back, each is relabelled by the grid symmetry that brings it closest to the first (a
turned square grid is the same grid with its vertices renamed), and the mean is the estimate. The eight
predictions see the same pixels through differently turned filters, so their mean has less of each one's error
(`docs/results.md`, "Test-time symmetries"). It costs a model call on ``count`` images for each image.

Importing this module does not load torch (the command line reads `COUNTS` for its choices).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from clothlift.core.grid import grid_symmetries

if TYPE_CHECKING:
    import torch

COUNTS = (1, 4, 8)
"""How many symmetries an estimate may average: the identity, the four quarter turns, or those and their mirror
images (the dihedral group of the square)."""


@functools.cache
def table_symmetries() -> np.ndarray:
    """``(8, 3, 3)`` float64 maps of the table frame ``x -> g x`` (z kept): the quarter turns by 0, 90, 180 and 270
    degrees, then the same after mirroring x; element 0 is the identity."""
    out = []
    for mirror in (1.0, -1.0):
        for k in range(4):
            c, s = (round(np.cos(k * np.pi / 2)), round(np.sin(k * np.pi / 2)))
            g = np.eye(3)
            g[:2, :2] = np.array([[c, -s], [s, c]], dtype=np.float64) @ np.diag([mirror, 1.0])
            out.append(g)
    return np.stack(out)


def turned_projections(projection: torch.Tensor, count: int) -> torch.Tensor:
    """``(B, 3, 4)`` normalised projections -> ``(B, count, 3, 4)``: the same cameras seeing the world mapped by
    each of the first ``count`` `table_symmetries` (``P g^-1``)."""
    import torch

    g = torch.zeros(count, 4, 4, dtype=torch.float64, device=projection.device)
    g[:, :3, :3] = torch.from_numpy(table_symmetries()[:count]).to(projection.device).transpose(-1, -2)  # g^-1
    g[:, 3, 3] = 1.0
    return (projection.double()[:, None] @ g).to(projection.dtype)


def mean_of_turns(meshes: torch.Tensor, grid_n: int) -> torch.Tensor:
    """``(B, count, V, 3)`` predictions of the turned worlds (m) -> ``(B, V, 3)``: each brought back, relabelled by
    the grid symmetry closest to the first's labelling, and averaged."""
    import torch

    count = meshes.shape[1]
    g = torch.from_numpy(table_symmetries()[:count]).to(meshes)
    back = torch.einsum("bkvj,kji->bkvi", meshes, g)  # x = g^-1 x_g, with g orthogonal: x^T = x_g^T g
    perms = torch.from_numpy(grid_symmetries(grid_n)).to(meshes.device)
    candidates = back[:, :, perms]  # (B, count, 8, V, 3)
    error = (candidates - back[:, :1, None]).abs().mean(dim=(-1, -2))  # (B, count, 8)
    best = error.argmin(dim=-1)  # (B, count)
    index = best[..., None, None, None].expand(-1, -1, 1, *back.shape[2:])
    return candidates.gather(2, index)[:, :, 0].mean(dim=1)


def check_count(count: int) -> int:
    """``count`` as an int of `COUNTS`, else ValueError naming them."""
    if count not in COUNTS:
        raise ValueError(f"symmetries must be one of {COUNTS} (the identity, the quarter turns, and those with their "
                         f"mirror images), got {count!r}")
    return int(count)
