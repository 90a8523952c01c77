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

`refine_to_depth` is the slower alternative (``predict(fit=RefineConfig())``, about 30x the fast fit's time):
gradient descent (Adam, batched over samples) on the same evidence as point-to-mesh terms, in metres squared:
each observed cloth point lies on the mesh surface (``data``); no vertex lies in front of the surface its
pixel sees, and a vertex over bare table is drawn to the nearest observed cloth point (``free_space``); every
edge keeps its template length within ``edge_tolerance`` (``edge``); the vertices stay near the prediction
(``prior``); no vertex is below the table. The same pixels are cloth, table, missing or occluders as for the
fast fit; missing and occluded pixels are never read as points.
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
    vertices, depth = _checked(vertices, depth, np.float64)
    radius = float(template.z0)
    laplacian = _laplacian(template)
    senders, receivers, rest = _undirected_edges(template)
    system = _system_band(template, config)
    origin = np.asarray(camera.position, dtype=np.float64)
    h, w = depth.shape[1:]
    rng = np.random.default_rng(config.seed)
    out = np.empty_like(vertices)
    for k, (predicted, image) in enumerate(zip(vertices, depth, strict=True)):
        mask, table, image = _observed(image, camera, float(predicted[:, 2].max()) + radius, config.above,
                                       config.noise_sigmas, config.occluder_margin)
        world = camera.backproject(image).astype(np.float64)
        near = _near(world[:, :2], predicted[:, :2], config.reach)
        cloth = mask.ravel()
        observed = world[cloth & near]
        if len(observed) == 0:
            out[k] = predicted
            continue
        observed = observed[rng.integers(0, len(observed), config.points)]
        observed_tree = cKDTree(observed[:, :2])
        surface = np.where(cloth, image.ravel(), 0.0).reshape(h, w)
        x = predicted.copy()
        for _ in range(config.iterations):
            if config.inextensible:  # local step: each edge at rest length along its current direction
                shape_rhs = config.smooth * _edge_rhs(x, senders, receivers, rest)
            else:  # the prediction's edge vectors
                shape_rhs = config.smooth * laplacian @ predicted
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


@dataclass(frozen=True)
class RefineConfig:
    """Weights and optimiser settings of `refine_to_depth` (lengths in metres)."""

    steps: int = 150
    """Adam steps."""
    lr: float = 0.003
    """Adam learning rate (about the largest step of a vertex, m)."""
    points: int = 800
    """Observed cloth points drawn (with replacement) from each image."""
    free_space_weight: float = 1.0
    """Weight of the free-space term."""
    edge_weight: float = 10.0
    """Weight of the edge-length term."""
    edge_tolerance: float = 0.05
    """Relative change of an edge's length beyond which the edge term acts."""
    prior_weight: float = 0.001
    """Weight of the distance to the prediction."""
    above: float = 0.003
    """A pixel whose point lies more than this over the table sees the cloth (or ``noise_sigmas`` times the table's
    height noise where that is higher, as `DepthFitConfig`)."""
    noise_sigmas: float = 4.0
    """The cloth threshold in units of the table's height noise."""
    occluder_margin: float | None = OCCLUDER_MARGIN
    """As `DepthFitConfig.occluder_margin`."""
    seed: int = 0
    """Seed of the point draw (the result is repeatable)."""

    def __post_init__(self) -> None:
        if self.steps < 0 or self.points < 1 or self.lr <= 0 or not 0 <= self.edge_tolerance < 1:
            raise ValueError("need steps >= 0, points >= 1, lr > 0 and 0 <= edge_tolerance < 1")


def _checked(vertices: np.ndarray, depth: np.ndarray, dtype: type) -> tuple[np.ndarray, np.ndarray]:
    """``vertices (B, V, 3)`` as ``dtype`` and ``depth (B, H, W)`` float64 with NaN as 0 (missing); ValueError
    unless both are batches of the same size."""
    vertices = np.asarray(vertices, dtype=dtype)
    depth = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0)
    if vertices.ndim != 3 or depth.ndim != 3 or len(vertices) != len(depth):
        raise ValueError(f"need vertices (B, V, 3) and depth (B, H, W) of the same B, got {vertices.shape} and "
                         f"{depth.shape}")
    return vertices, depth


def _observed(image: np.ndarray, camera: CameraModel, mesh_top: float, above: float, noise_sigmas: float,
              occluder_margin: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What one depth image ``(H, W)`` (m; 0 or NaN: missing) shows: ``(cloth (H, W) bool, table (H, W) bool,
    depth (H, W) float64 m as filtered)``; missing pixels and occluders (over ``mesh_top`` + ``occluder_margin``)
    are neither cloth nor table."""
    mask, image = cloth_mask(image, camera, FLAT, above, noise_sigmas)
    valid = image > 0
    if occluder_margin is not None:
        blocked = occluder_mask(image, camera, FLAT, mesh_top, occluder_margin)
        mask &= ~blocked
        valid &= ~blocked
    return mask, valid & ~mask, image


def refine_to_depth(vertices: np.ndarray, depth: np.ndarray, camera: CameraModel, template: TemplateGraph,
                    config: RefineConfig | None = None) -> np.ndarray:
    """Refine predicted meshes to their depth images by gradient descent (the module docstring).

    Args:
        vertices: ``(B, V, 3)`` predicted positions (m) in the frame of ``camera``'s pose, the table at z = 0.
        depth: ``(B, H, W)`` the depth images (m; 0 or NaN: missing) they were predicted from.
        camera: the camera of the depth, in the same frame.
        template: the cloth's template graph; its ``z0`` is the cloth radius and its edges the rest lengths.
        config: weights and optimiser settings.

    Returns:
        ``(B, V, 3)`` float32 refined positions (m).
    """
    import torch

    config = config or RefineConfig()
    vertices, depth = _checked(vertices, depth, np.float32)
    radius = float(template.z0)
    rng = np.random.default_rng(config.seed)
    points, has_points, bare, surfaces = [], [], [], []
    for mesh, image in zip(vertices, depth, strict=True):
        cloth, table, image = _observed(image, camera, float(mesh[:, 2].max()) + radius, config.above,
                                        config.noise_sigmas, config.occluder_margin)
        world = camera.backproject(image).astype(np.float32)[cloth.ravel()]
        has_points.append(len(world) > 0)
        pick = rng.integers(0, max(len(world), 1), config.points)
        points.append(world[pick] if len(world) else np.zeros((config.points, 3), np.float32))
        bare.append(table)
        surfaces.append(np.where(cloth, image, 0.0))  # 0: no surface seen there (no free-space term)
    observed = torch.from_numpy(np.stack(points))                             # (B, P, 3)
    outside_of = torch.from_numpy(np.stack(bare))                             # (B, H, W) bare-table pixels
    seen = torch.from_numpy(np.stack(surfaces).astype(np.float32))            # (B, H, W) cloth depth, 0 elsewhere
    weight = torch.tensor(has_points, dtype=torch.float32)                     # (B,)
    projection = torch.tensor(camera.normalized_projection(), dtype=torch.float32)  # (3, 4), to [-1, 1]
    size = torch.tensor([camera.width, camera.height], dtype=torch.float32)
    senders, receivers = (torch.from_numpy(template.edges[k].astype(np.int64)) for k in range(2))
    rest = torch.from_numpy(template.rest_lengths.astype(np.float32))
    up = torch.tensor([0.0, 0.0, radius])
    batch = torch.arange(len(depth))[:, None]
    start = torch.from_numpy(vertices)
    x = start.clone().requires_grad_(True)
    optimiser = torch.optim.Adam([x], lr=config.lr)
    with torch.enable_grad():
        for _ in range(config.steps):
            distance = torch.cdist(observed, x + up)                                # (B, P, V)
            data = distance.min(-1).values.pow(2).mean(-1)                          # (B,)
            hom = x @ projection[:, :3].T + projection[:, 3]                         # (B, V, 3)
            z = hom[..., 2]                                                         # depth along the axis (m)
            uv = ((hom[..., :2] / z.unsqueeze(-1) + 1) * size / 2).minimum(size - 1).clamp_min(0)
            pixel = (batch, uv[..., 1].long(), uv[..., 0].long())                   # each vertex's pixel
            surface, outside = seen[pixel], outside_of[pixel].float()               # (B, V) each
            in_front = (surface > 0).float() * torch.relu(surface + radius - 0.002 - z).pow(2)
            free = (in_front + outside * distance.min(1).values.pow(2)).mean(-1)
            length = (x[:, senders] - x[:, receivers]).norm(dim=-1)
            edge = torch.relu((length - rest).abs() - config.edge_tolerance * rest).pow(2).mean(-1)
            prior = (x - start).pow(2).sum(-1).mean(-1)
            below = torch.relu(radius - x[..., 2]).pow(2).mean(-1)
            loss = (weight * data + config.free_space_weight * free + config.edge_weight * edge
                    + config.prior_weight * prior + 10.0 * below).sum()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    return x.detach().numpy().astype(np.float32)
