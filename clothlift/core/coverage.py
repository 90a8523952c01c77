"""Coverage: the table area a cloth mesh covers, seen from above, on a fixed raster.

The area of the union of the mesh's triangles projected on the table, counted on a square raster of
``cell`` (5 mm) cells over ``|x|, |y| <= half_extent`` (0.8 m, beyond the camera's 1.16 m view): a cell counts
when its centre lies in a projected triangle (edges included). Overlapping layers count once, so folding or
crumpling lowers it, and a flat cloth's coverage is its area to within the raster's edge cells (the flat 0.5 m
template covers 100 x 100 cells: 0.25 m^2). `coverage_ratio` divides by the flat template's coverage on the
same raster, ``c_flat``, so a flat cloth scores 1.0 wherever it lies.
"""

from __future__ import annotations

import numpy as np

from clothlift.core.grid import grid_faces

CELL = 0.005
"""Raster cell side (m)."""
HALF_EXTENT = 0.8
"""The raster spans ``[-HALF_EXTENT, HALF_EXTENT]`` in x and y (m); cloth outside it does not count."""


def covered_cells(vertices: np.ndarray, faces: np.ndarray, cell: float = CELL,
                  half_extent: float = HALF_EXTENT) -> np.ndarray:
    """Boolean raster ``(R, R)`` (``R = 2 half_extent / cell``; ``[i, j]`` is x cell i, y cell j) of the cells
    whose centre lies in one of the triangles ``faces (F, 3)`` of ``vertices (V, 3)`` m projected on z = 0."""
    size = int(round(2 * half_extent / cell))
    grid = np.zeros((size, size), dtype=bool)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)][:, :, :2]  # (F, 3, 2)
    lo = np.floor((tri.min(axis=1) + half_extent) / cell - 0.5).astype(np.int64) + 1  # first centre >= min
    hi = np.floor((tri.max(axis=1) + half_extent) / cell - 0.5).astype(np.int64)  # last centre <= max
    span = int(max(1, (hi - lo).max() + 1))
    offsets = np.arange(span)
    ix = lo[:, 0, None, None] + offsets[None, :, None]  # (F, span, 1)
    iy = lo[:, 1, None, None] + offsets[None, None, :]  # (F, 1, span)
    px = (ix + 0.5) * cell - half_extent
    py = (iy + 0.5) * cell - half_extent
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]

    def side(p, q):  # sign of the cross product (q - p) x (point - p), broadcast over the candidates
        return ((q[:, 0] - p[:, 0])[:, None, None] * (py - p[:, 1, None, None])
                - (q[:, 1] - p[:, 1])[:, None, None] * (px - p[:, 0, None, None]))

    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    eps = 1e-12  # m^2: a centre on an edge shared by two triangles must count for one of them despite rounding
    inside = ((s1 >= -eps) & (s2 >= -eps) & (s3 >= -eps)) | ((s1 <= eps) & (s2 <= eps) & (s3 <= eps))
    inside &= (ix <= hi[:, 0, None, None]) & (iy <= hi[:, 1, None, None])
    inside &= (ix >= 0) & (ix < size) & (iy >= 0) & (iy < size)
    f, i, j = np.nonzero(inside)
    grid[ix[f, i, 0], iy[f, 0, j]] = True
    return grid


def covered_area(vertices: np.ndarray, grid_n: int) -> float:
    """Area (m^2) of the table covered by the ``grid_n x grid_n`` cloth ``vertices (V, 3)`` m."""
    return float(covered_cells(vertices, grid_faces(grid_n)).sum()) * CELL ** 2


def flat_area(grid_n: int, side: float) -> float:
    """``c_flat``: `covered_area` of the flat ``side`` (m) template, axis-aligned at the origin (m^2)."""
    t = np.linspace(-side / 2, side / 2, grid_n)
    x, y = np.meshgrid(t, t, indexing="ij")
    return covered_area(np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1), grid_n)


def coverage_ratio(vertices: np.ndarray, grid_n: int, side: float) -> float:
    """``c / c_flat``: 1.0 for a flat cloth, less when crumpled or folded (slightly above 1 when stretched)."""
    return covered_area(vertices, grid_n) / flat_area(grid_n, side)
