"""A fast fit of a predicted mesh to the depth it was predicted from: a few linear least-squares solves.

The network places the cloth's layers; the depth image says exactly where the top layer is and where the
cloth is not. `fit_to_depth` keeps the prediction's shape and its edges' rest lengths (cloth does not stretch)
and moves it onto what the camera sees, in ``iterations`` rounds of: find targets for some vertices, then solve
one linear system for all.

What the image shows: a pixel is cloth, bare table, missing (0 or NaN: no point at all) or an **occluder**,
something nearer the camera than any part of the cloth can be (more than ``occluder_margin`` above the
prediction's highest vertex, in a region touching the image border: a robot's arm reaching in,
`clothlift.core.table.occluder_mask`). Missing and occluded pixels give no target: the vertices behind them
follow their neighbours.

Targets, each a vertex position (m) with a weight:

- **surface**: a vertex whose pixel sees the cloth and that lies in front of the seen surface, or on it within
  ``layer`` (the top layer), moves along its camera ray to one cloth radius behind the surface (vertex centres
  lie a radius under the top of the layer they belong to); vertices further behind are hidden layers and get
  no target;
- **outline**: a vertex whose pixel sees bare table, further than ``coverage_gap`` from every observed cloth
  point (the observed outline lies up to a pixel inside the true one), moves to the nearest observed cloth
  point (less the radius in z), so the outline shrinks to the observed one;
- **coverage**: each observed cloth point (``points`` drawn from the image) pulls its nearest vertex, so the
  outline grows over observed cloth no vertex covers.

The solve: minimise ``smooth * sum_edges |(x_i - x_j) - g_ij|^2 + sum_targets w |x_i - t|^2 + prior *
sum |x_i - p_i|^2`` over the vertices ``x``, with ``p`` the prediction and ``g_ij`` the edge at its rest length
along its direction in the previous round (``inextensible``, a local-global solve as in as-rigid-as-possible
fitting; else the prediction's edge vector ``p_i - p_j``): ``(smooth L + W + prior I) x = smooth D^T g + W t +
prior p`` with ``D`` the edges' incidence matrix and ``L = D^T D`` the template's graph Laplacian, one
``(V, V)`` system with three right-hand sides. Hidden vertices follow their visible neighbours through the edge
term. It does not change which vertex goes where (the labelling). The matrix is symmetric positive definite and
banded (a row-major grid's edges join vertices at most ``grid_n + 1`` apart), so each solve is a banded
Cholesky (`scipy.linalg.solveh_banded`, O(V grid_n^2)), and the nearest-point queries of the outline and
coverage targets run on k-d trees (`scipy.spatial.cKDTree`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solveh_banded
from scipy.spatial import cKDTree

from clothlift.core.camera import FLAT_TABLE, CameraModel
from clothlift.core.grid import TemplateGraph
from clothlift.core.table import OCCLUDER_MARGIN, cloth_mask, occluder_mask

FLAT = np.asarray(FLAT_TABLE, dtype=np.float64)


@dataclass(frozen=True)
class DepthFitConfig:
    """Settings of `fit_to_depth` (lengths in metres)."""

    iterations: int = 4
    """Rounds of targets and solve."""
    layer: float = 0.006
    """A vertex up to this far behind the seen surface (beyond its radius) belongs to the top layer."""
    above: float = 0.003
    """A pixel whose point lies more than this over the table sees the cloth, or more than ``noise_sigmas``
    times the table's noise where that is higher."""
    noise_sigmas: float = 4.0
    """The cloth threshold in units of the table's height noise (`clothlift.core.table.cloth_mask`)."""
    reach: float = 0.05
    """Observed cloth points further than this (m, in xy) from the prediction are left out (noise, clutter)."""
    points: int = 600
    """Observed cloth points drawn from the image for the outline and coverage targets."""
    surface_weight: float = 1.0
    """Weight of a surface target."""
    outline_weight: float = 4.0
    """Weight of an outline target."""
    coverage_weight: float = 1.0
    """Weight of a coverage target (a vertex pulled by several points: their mean, the weight once)."""
    coverage_gap: float = 0.01
    """A point pulls its nearest vertex, and a vertex over bare table moves to its nearest point, only when the
    two lie more than this (m, in xy) apart."""
    smooth: float = 16.0
    """Weight of the edge term (against a surface target's 1: strong, so that the fit barely stretches or
    shrinks an edge; weaker fits the outline closer at the price of strain, `docs/results.md`)."""
    inextensible: bool = True
    """The edge term keeps every edge at its rest length, along the direction it has in the current fit (a
    local-global solve: cloth does not stretch); False: it keeps the prediction's edge vectors, lengths and all."""
    prior: float = 0.01
    """Weight of staying at the prediction (fixes the hidden vertices' drift)."""
    occluder_margin: float | None = OCCLUDER_MARGIN
    """Pixels more than this (m) above the prediction's highest vertex, in regions touching the image border,
    are occluders (`clothlift.core.table.occluder_mask`: an arm) and give no target; None: every pixel is read."""
    seed: int = 0
    """Seed of the point draw."""

    def __post_init__(self) -> None:
        if self.iterations < 0 or self.points < 1 or min(self.smooth, self.prior) <= 0:
            raise ValueError("need iterations >= 0, points >= 1 and smooth, prior > 0")
        if self.occluder_margin is not None and self.occluder_margin <= 0:
            raise ValueError(f"occluder_margin must be > 0 m or None, got {self.occluder_margin}")


@functools.cache
def _laplacian_of(grid_n: int, edges: bytes) -> np.ndarray:
    return _laplacian_array(grid_n, np.frombuffer(edges, dtype=np.int64).reshape(2, -1))


def _laplacian(template: TemplateGraph) -> np.ndarray:
    """``(V, V)`` graph Laplacian of the template's undirected edges (computed once a template)."""
    return _laplacian_of(template.grid_n, _edge_key(template))


def _edge_key(template: TemplateGraph) -> bytes:
    return np.ascontiguousarray(template.edges, dtype=np.int64).tobytes()


@functools.cache
def _system_band_of(grid_n: int, edges: bytes, smooth: float, prior: float) -> np.ndarray:
    laplacian = _laplacian_of(grid_n, edges)
    band = lower_band(smooth * laplacian + prior * np.eye(len(laplacian)))
    band.flags.writeable = False  # shared between calls: a solve adds its weights to a copy
    return band


def _system_band(template: TemplateGraph, config: DepthFitConfig) -> np.ndarray:
    """Lower band of ``smooth L + prior I`` (`lower_band`), computed once a template and pair of weights."""
    return _system_band_of(template.grid_n, _edge_key(template), float(config.smooth), float(config.prior))


def lower_band(matrix: np.ndarray) -> np.ndarray:
    """``(K + 1, V)`` lower band of a symmetric ``(V, V)`` matrix whose nonzeros lie at most ``K`` off the
    diagonal, as `scipy.linalg.solveh_banded` reads it (``band[i, j] = matrix[j + i, j]``)."""
    rows, cols = np.nonzero(matrix)
    width = int(np.abs(rows - cols).max()) if len(rows) else 0
    v = len(matrix)
    band = np.zeros((width + 1, v))
    for i in range(width + 1):
        band[i, : v - i] = np.diagonal(matrix, -i)
    return band


def _laplacian_array(grid_n: int, edges: np.ndarray) -> np.ndarray:
    v = grid_n ** 2
    a, b = edges
    keep = a < b  # each undirected edge once
    a, b = a[keep], b[keep]
    laplacian = np.zeros((v, v))
    np.add.at(laplacian, (a, a), 1.0)
    np.add.at(laplacian, (b, b), 1.0)
    np.add.at(laplacian, (a, b), -1.0)
    np.add.at(laplacian, (b, a), -1.0)
    return laplacian


def _undirected_edges(template: TemplateGraph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each undirected edge of ``template`` once: senders ``(E,)``, receivers ``(E,)``, rest lengths ``(E,)`` (m)."""
    a, b = np.asarray(template.edges, dtype=np.int64)
    keep = a < b
    return a[keep], b[keep], np.asarray(template.rest_lengths, dtype=np.float64)[keep]


def _edge_rhs(x: np.ndarray, senders: np.ndarray, receivers: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """``D^T g`` ``(V, 3)``: the right-hand side of ``sum_e |(x_i - x_j) - g_e|^2`` with ``g_e`` edge ``e`` at its
    rest length along its direction in ``x (V, 3)`` (``D`` the edges' incidence matrix, ``D^T D`` the Laplacian)."""
    d = x[senders] - x[receivers]
    g = d * (rest / np.maximum(np.linalg.norm(d, axis=1), 1e-12))[:, None]
    out = np.zeros_like(x)
    np.add.at(out, senders, g)
    np.add.at(out, receivers, -g)
    return out


_NEIGHBOURS = np.array([(da, db) for da in (-1, 0, 1) for db in (-1, 0, 1)], dtype=np.int64)
"""``(9, 2)`` cell offsets of a cell and its 8 neighbours."""


def _near(points: np.ndarray, mesh: np.ndarray, reach: float) -> np.ndarray:
    """``(P,)`` bool: which xy ``points (P, 2)`` lie within ``reach`` (m) of a vertex of ``mesh (V, 2)``, tested on
    a grid of ``reach`` cells (a point is near when a vertex is in its cell or the 8 around it, so within
    about 2 reach)."""
    cell = np.floor(mesh / reach).astype(np.int64)
    occupied = (cell[:, None, :] + _NEIGHBOURS[None]).reshape(-1, 2)  # each vertex's cell and the 8 around it
    keys = np.floor(points / reach).astype(np.int64)
    return np.isin(keys[:, 0] * 1_000_003 + keys[:, 1], np.unique(occupied[:, 0] * 1_000_003 + occupied[:, 1]))


def fit_to_depth(vertices: np.ndarray, depth: np.ndarray, camera: CameraModel, template: TemplateGraph,
                 config: DepthFitConfig | None = None) -> np.ndarray:
    """Fit predicted meshes to their depth images (see the module docstring).

    Args:
        vertices: ``(B, V, 3)`` predicted positions (m) in the frame of ``camera``'s pose, the table at z = 0.
        depth: ``(B, H, W)`` the depth images (m; 0 or NaN: missing) they were predicted from.
        camera: the camera of the depth, in the same frame.
        template: the cloth's template graph; its ``z0`` is the cloth radius.
        config: settings.

    Returns:
        ``(B, V, 3)`` float32 fitted positions (m).
    """
    config = config or DepthFitConfig()
    vertices = np.asarray(vertices, dtype=np.float64)
    depth = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0)
    if vertices.ndim != 3 or depth.ndim != 3 or len(vertices) != len(depth):
        raise ValueError(f"need vertices (B, V, 3) and depth (B, H, W) of the same B, got {vertices.shape} and "
                         f"{depth.shape}")
    radius = float(template.z0)
    laplacian = _laplacian(template)
    senders, receivers, rest = _undirected_edges(template)
    system = _system_band(template, config)
    origin = np.asarray(camera.position, dtype=np.float64)
    h, w = depth.shape[1:]
    rng = np.random.default_rng(config.seed)
    out = np.empty_like(vertices)
    for k, (predicted, image) in enumerate(zip(vertices, depth, strict=True)):
        mask, image = cloth_mask(image, camera, FLAT, config.above, config.noise_sigmas)
        valid = image.ravel() > 0
        if config.occluder_margin is not None:
            blocked = occluder_mask(image, camera, FLAT, float(predicted[:, 2].max()) + radius, config.occluder_margin)
            mask &= ~blocked
            valid &= ~blocked.ravel()
        world = camera.backproject(image).astype(np.float64)
        near = _near(world[:, :2], predicted[:, :2], config.reach)
        cloth = mask.ravel()
        table = (valid & ~cloth).reshape(h, w)
        observed = world[cloth & near]
        if len(observed) == 0:
            out[k] = predicted
            continue
        observed = observed[rng.integers(0, len(observed), config.points)]
        observed_tree = cKDTree(observed[:, :2])
        surface = np.where(cloth, image.ravel(), 0.0).reshape(h, w)
        shape_rhs = config.smooth * laplacian @ predicted
        x = predicted.copy()
        for _ in range(config.iterations):
            if config.inextensible:  # local step: each edge at rest length along its current direction
                shape_rhs = config.smooth * _edge_rhs(x, senders, receivers, rest)
            rhs_fixed = shape_rhs + config.prior * predicted
            weight, target = np.zeros(len(x)), np.zeros_like(x)
            local = camera.camera_frame(x)
            z = local[:, 2]
            uv = camera.project(x)
            pixel = np.floor(np.nan_to_num(uv, nan=-1.0)).astype(np.int64)  # behind the camera: off the image
            col, row = np.clip(pixel[:, 0], -1, w), np.clip(pixel[:, 1], -1, h)
            inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
            seen = np.zeros(len(x))
            seen[inside] = surface[row[inside], col[inside]]
            bare = np.zeros(len(x), dtype=bool)
            bare[inside] = table[row[inside], col[inside]]
            top = (seen > 0) & (z < seen + radius + config.layer)
            along = seen[top] + radius  # the vertex centre's depth on its ray
            target[top] = origin + (x[top] - origin) * (along / z[top])[:, None]
            weight[top] = config.surface_weight
            gap, nearest = observed_tree.query(x[:, :2])  # each vertex's nearest observed point (xy)
            # off the outline by more than the pixels' own reach: the mask's edge lies up to a pixel inside
            bare &= gap > config.coverage_gap
            if bare.any():
                target[bare] = observed[nearest[bare]] - np.array([0.0, 0.0, radius])
                weight[bare] = config.outline_weight
            gap, closest = cKDTree(x[:, :2]).query(observed[:, :2])  # each point's nearest vertex
            far = gap > config.coverage_gap
            if far.any():
                pulled = np.zeros_like(x)
                counts = np.zeros(len(x))
                np.add.at(pulled, closest[far], observed[far] - np.array([0.0, 0.0, radius]))
                np.add.at(counts, closest[far], 1.0)
                free = (counts > 0) & (weight == 0)
                target[free] = pulled[free] / counts[free, None]
                weight[free] = config.coverage_weight
            band = system.copy()
            band[0] += weight
            x = solveh_banded(band, rhs_fixed + weight[:, None] * target, lower=True, check_finite=False)
            x[:, 2] = np.maximum(x[:, 2], radius)  # no vertex in the table
        out[k] = x
    return out.astype(np.float32)
