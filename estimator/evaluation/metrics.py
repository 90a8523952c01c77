"""Mesh error metrics (DESIGN.md): ``l1`` (the thesis' eq. 3.9), ``mve_cm`` and ``mve_sym_cm``.

All take predicted and true vertex positions ``(B, V, 3)`` (or one mesh ``(V, 3)``) in metres, as numpy
arrays or torch tensors, in the row-major grid order of an ``n x n`` template (``V = n * n``).

- ``l1``: mean over samples and vertices of the L1 norm of the xyz error, metres (eq. 3.9; also the loss).
- ``mve_cm``: mean Euclidean vertex error, centimetres.
- ``mve_sym_cm``: ``mve_cm`` minimised per sample over the 8 symmetries of the square grid (the labels of a
  square cloth's vertices are ambiguous from a depth image; its geometry is not).
- ``p2s_cm``: the symmetric point-to-surface distance, centimetres: the mean distance from each vertex of
  one mesh to the nearest point on the other mesh's triangles, averaged over both directions. It ignores
  labels altogether, so it scores the shape alone; ``mve_sym_cm - p2s_cm`` is roughly what wrong
  correspondence (which part of the cloth is put where) costs. (A Chamfer distance between the two vertex
  sets would not do at this resolution: the true surface sampled at its cell centres instead of its
  vertices already scores about what the models do; docs/experiments.md, "Losses, labels and metrics".)
- ``trtm_l1_cm``: TRTM's own figure, so that ours compare with its 1.22 cm: the mean absolute error *per
  coordinate* (``torch.nn.L1Loss`` over the ``(V, 3)`` vertices, not a Euclidean distance) in the grid labelling
  that minimises it, scaled to a 0.3 m cloth (TRTM's real template cloth): times ``0.3 / side``, centimetres.
  Comparable across cloth sizes.
- ``silhouette_pct``: TRTM's silhouette error, which needs no truth: the predicted mesh's triangles projected
  into the input camera against the cloth the depth image shows (its pixels more than 3 mm above the table),
  ``|predicted XOR observed| / |observed|``, per cent (`silhouette_errors`).
- ``edge_strain``: how far a mesh is from a cloth that can neither stretch nor shrink: per sample the mean
  over the grid's edges of ``|length / rest length - 1|``, then the median over samples (0 for a mesh at
  rest length, near 0 for settled simulated cloths as docs/results.md shows, 0.25 for a mesh shrunk by a
  quarter). It needs the cloth's side length and takes no truth.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from clothlift.core.camera import CameraModel, table_frame
from clothlift.core.grid import TemplateGraph, grid_faces, grid_symmetries
from clothlift.core.table import OCCLUDER_MARGIN, cloth_mask, occluder_mask

ArrayLike = np.ndarray | torch.Tensor


def _pair(pred: ArrayLike, true: ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
    p, t = torch.as_tensor(pred), torch.as_tensor(true)
    if p.ndim == 2 and t.ndim == 2:
        p, t = p.unsqueeze(0), t.unsqueeze(0)
    if p.shape != t.shape or p.ndim != 3 or p.shape[-1] != 3:
        raise ValueError(f"pred and true must both have shape (B, V, 3) or (V, 3); got {tuple(p.shape)} and "
                         f"{tuple(t.shape)}")
    return p.to(torch.float64), t.to(p.device, torch.float64)


def l1_loss(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """Eq. 3.9 as a differentiable loss: ``mean_{b,v} sum_xyz |pred - true|`` in metres, a scalar tensor."""
    return (pred - true).abs().sum(-1).mean()


def per_sample_l1(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B,)`` mean over vertices of the L1 norm of the xyz error, metres."""
    p, t = _pair(pred, true)
    return (p - t).abs().sum(-1).mean(-1).cpu().numpy()


def per_sample_mve(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B,)`` mean Euclidean vertex error, metres."""
    p, t = _pair(pred, true)
    return (p - t).norm(dim=-1).mean(-1).cpu().numpy()


def _symmetry_errors(pred: ArrayLike, true: ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, 8, V)`` Euclidean vertex errors of the prediction relabelled by each grid symmetry, metres, and
    ``(B,)`` the symmetry with the least mean error."""
    p, t = _pair(pred, true)
    n = math.isqrt(p.shape[1])
    if n * n != p.shape[1]:
        raise ValueError(f"mve_sym needs a square grid; V={p.shape[1]} is not a square number")
    perms = torch.from_numpy(grid_symmetries(n)).to(p.device)                     # (8, V)
    errors = (p[:, perms] - t.unsqueeze(1)).norm(dim=-1)                          # (B, 8, V)
    return errors, errors.mean(-1).argmin(dim=1)


def best_symmetry(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B,)`` index into `clothlift.core.grid.grid_symmetries` of the relabelling of each prediction with the
    least mean vertex error (the labelling ``mve_sym`` scores)."""
    return _symmetry_errors(pred, true)[1].cpu().numpy()


def per_vertex_error_sym(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B, V)`` Euclidean error of each true vertex, metres, in the grid symmetry of the prediction that
    has the least mean error for that sample (the labelling ``mve_sym`` scores)."""
    errors, best = _symmetry_errors(pred, true)
    return errors[torch.arange(len(best)), best].cpu().numpy()


def per_sample_mve_sym(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B,)`` mean Euclidean vertex error minimised over the 8 grid symmetries, metres."""
    return per_vertex_error_sym(pred, true).mean(-1)


def point_to_mesh_distance(points: torch.Tensor, vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Distance from every point to the nearest point of a triangle mesh.

    Every point-triangle pair is scored from dot products alone (matrix products over points and
    triangles, no ``(B, P, F, 3)`` temporaries): inside the triangle's prism the distance to its plane,
    else the distance to the nearest of its three edges.

    Args:
        points: ``(B, P, 3)``; vertices: ``(B, V, 3)``; faces: ``(F, 3)`` int64 indices into ``vertices``.

    Returns:
        ``(B, P)`` distances, in the unit of the inputs. Degenerate (collapsed) triangles count by their edges.
    """
    a, b, c = (vertices[:, faces[:, k]] for k in range(3))                     # (B, F, 3) each
    ab, ac = b - a, c - a
    normal = torch.linalg.cross(ab, ac)
    unit = normal / normal.norm(dim=-1, keepdim=True).clamp_min(1e-18)

    def along(direction: torch.Tensor) -> torch.Tensor:  # (q - a) . direction, (B, P, F)
        return points @ direction.transpose(1, 2) - (a * direction).sum(-1).unsqueeze(1)

    p_ab, p_ac, height = along(ab), along(ac), along(unit)
    p_sq = ((points * points).sum(-1).unsqueeze(2) - 2 * points @ a.transpose(1, 2)
            + (a * a).sum(-1).unsqueeze(1))                                      # |q - a|^2
    aa, cc, ac_ab = ((ab * ab).sum(-1).unsqueeze(1), (ac * ac).sum(-1).unsqueeze(1),
                     (ab * ac).sum(-1).unsqueeze(1))                              # (B, 1, F)
    det = aa * cc - ac_ab ** 2
    v = (cc * p_ab - ac_ab * p_ac) / det.clamp_min(1e-30)                       # barycentric coordinates
    w = (aa * p_ac - ac_ab * p_ab) / det.clamp_min(1e-30)                       # of the foot on the plane
    inside = (v >= 0) & (w >= 0) & (v + w <= 1) & (det > 1e-24)

    def to_segment(dot: torch.Tensor, length_sq: torch.Tensor, start_sq: torch.Tensor) -> torch.Tensor:
        s = (dot / length_sq.clamp_min(1e-30)).clamp(0, 1)
        return start_sq - 2 * s * dot + s * s * length_sq

    bc_dot = p_ac - p_ab - ac_ab + aa                                            # (q - b) . (c - b)
    edges_sq = torch.minimum(torch.minimum(to_segment(p_ab, aa, p_sq), to_segment(p_ac, cc, p_sq)),
                             to_segment(bc_dot, cc - 2 * ac_ab + aa, p_sq - 2 * p_ab + aa))
    distance_sq = torch.where(inside, height * height, edges_sq)
    return distance_sq.min(dim=-1).values.clamp_min(0).sqrt()


def per_sample_p2s(pred: ArrayLike, true: ArrayLike, chunk: int = 1) -> np.ndarray:
    """``(B,)`` symmetric point-to-surface distance, metres: the mean distance of the predicted vertices to
    the true surface and of the true vertices to the predicted surface, averaged (grid triangles of
    `clothlift.core.grid.grid_faces`). Computed ``chunk`` samples at a time (memory about ``20 * chunk * V * F``
    floats; one at a time keeps them in cache and was fastest: docs/experiments.md, "Losses, labels and
    metrics")."""
    p, t = _pair(pred, true)
    n = math.isqrt(p.shape[1])
    if n * n != p.shape[1]:
        raise ValueError(f"p2s needs a square grid; V={p.shape[1]} is not a square number")
    faces = torch.from_numpy(grid_faces(n)).to(p.device)
    out = [(point_to_mesh_distance(ps, ts, faces).mean(-1) + point_to_mesh_distance(ts, ps, faces).mean(-1)) / 2
           for ps, ts in zip(p.split(chunk), t.split(chunk), strict=True)]
    return torch.cat(out).cpu().numpy()


def l1(pred: ArrayLike, true: ArrayLike) -> float:
    """Eq. 3.9 averaged over samples, metres."""
    return float(per_sample_l1(pred, true).mean())


def mve_cm(pred: ArrayLike, true: ArrayLike) -> float:
    """Mean Euclidean vertex error, centimetres."""
    return float(per_sample_mve(pred, true).mean() * 100)


def mve_sym_cm(pred: ArrayLike, true: ArrayLike) -> float:
    """Mean Euclidean vertex error minimised per sample over the 8 grid symmetries, centimetres."""
    return float(per_sample_mve_sym(pred, true).mean() * 100)


def p2s_cm(pred: ArrayLike, true: ArrayLike) -> float:
    """Symmetric point-to-surface distance, centimetres, averaged over samples."""
    return float(per_sample_p2s(pred, true).mean() * 100)


def edge_strain_per_sample(pred: torch.Tensor, template: TemplateGraph) -> torch.Tensor:
    """``(B,)`` differentiable: mean over ``template``'s edges of ``|length / rest - 1|`` of ``pred``
    ``(B, V, 3)`` m."""
    senders, receivers = (torch.as_tensor(e, device=pred.device) for e in template.edges)
    rest = torch.as_tensor(template.rest_lengths, dtype=pred.dtype, device=pred.device)
    return ((pred[:, senders] - pred[:, receivers]).norm(dim=-1) / rest - 1).abs().mean(dim=1)


def per_sample_edge_strain(pred: ArrayLike, cloth_side: float | np.ndarray) -> np.ndarray:
    """``(B,)``: mean over the grid edges of ``|length / rest - 1|`` of each mesh of side ``cloth_side`` (m; one
    for all, or ``(B,)`` one a sample)."""
    p = torch.as_tensor(pred, dtype=torch.float32)
    p = p[None] if p.dim() == 2 else p
    n = math.isqrt(p.shape[1])
    if n * n != p.shape[1]:
        raise ValueError(f"edge_strain needs a square grid; V={p.shape[1]} is not a square number")
    sides = np.broadcast_to(np.asarray(cloth_side, dtype=np.float64), (len(p),))
    out = np.empty(len(p), dtype=np.float32)
    with torch.no_grad():
        for side in np.unique(sides):
            rows = np.flatnonzero(sides == side)
            out[rows] = edge_strain_per_sample(p[torch.from_numpy(rows)], TemplateGraph(n, float(side))).cpu().numpy()
    return out


def edge_strain(pred: ArrayLike, cloth_side: float | np.ndarray) -> float:
    """Median over samples of `per_sample_edge_strain` (0 = every edge at rest length)."""
    return float(np.median(per_sample_edge_strain(pred, cloth_side)))


TRTM_SIDE = 0.3
"""Side (m) of TRTM's real template cloth, the size ``trtm_l1_cm`` is scaled to."""


def per_sample_trtm_l1(pred: ArrayLike, true: ArrayLike, cloth_side: float | np.ndarray) -> np.ndarray:
    """``(B,)`` TRTM's L1 (mean |error| per coordinate, best grid labelling) scaled to a 0.3 m cloth, metres;
    ``cloth_side`` (m) one for all or ``(B,)`` one a sample."""
    p, t = _pair(pred, true)
    n = math.isqrt(p.shape[1])
    perms = torch.from_numpy(grid_symmetries(n)).to(p.device)
    errors = (p[:, perms] - t.unsqueeze(1)).abs().mean(dim=(-1, -2))  # (B, 8)
    scale = TRTM_SIDE / np.broadcast_to(np.asarray(cloth_side, dtype=np.float64), (len(errors),))
    return errors.min(dim=1).values.cpu().numpy() * scale


def trtm_l1_cm(pred: ArrayLike, true: ArrayLike, cloth_side: float | np.ndarray) -> float:
    """The mean `per_sample_trtm_l1`, centimetres."""
    return float(per_sample_trtm_l1(pred, true, cloth_side).mean() * 100)


def silhouette_errors(pred: ArrayLike, depth: np.ndarray, cameras: list[CameraModel], planes: np.ndarray,
                      above: float = 0.003, occluder_margin: float | None = OCCLUDER_MARGIN) -> np.ndarray:
    """``(B,)`` TRTM's silhouette error, per cent: ``|P XOR O| / |O|`` with ``P`` the pixels whose centres the
    predicted mesh ``(B, V, 3)`` (m, table frame) covers in the camera and ``O`` the pixels of ``depth (B, H, W)``
    (m; 0: missing) that see the cloth: a point more than ``above`` (m) over the table, or more than 4 sigmas of
    the table's noise on a noisy image (`clothlift.core.table.cloth_mask`). ``cameras``: each sample's camera
    as the rig knows it; ``planes`` ``(B, 4)``: the table in the rig's frame (`clothlift.core.camera`).
    Pixels of an occluder (more than ``occluder_margin`` m above the mesh's top, touching the image border:
    `clothlift.core.table.occluder_mask`) count in neither set; None: every pixel counts."""
    vertices = pred.detach().cpu().numpy() if isinstance(pred, torch.Tensor) else np.asarray(pred)
    n = math.isqrt(vertices.shape[1])
    faces = grid_faces(n)
    out = np.empty(len(vertices))
    for i, (mesh, image, camera, plane) in enumerate(zip(vertices, depth, cameras, planes, strict=True)):
        rotation, translation = table_frame(plane)
        rig_points = mesh.astype(np.float64) @ rotation.T + translation
        observed, _ = cloth_mask(image, camera, plane, above)
        covered = rasterize(camera.project(rig_points)[faces], image.shape)
        if occluder_margin is not None:
            seen = ~occluder_mask(image, camera, plane, float(mesh[:, 2].max()),
                                  occluder_margin)
            observed, covered = observed & seen, covered & seen
        out[i] = 100.0 * (covered ^ observed).sum() / max(int(observed.sum()), 1)
    return out


def rasterize(triangles: np.ndarray, shape: tuple[int, int], max_candidates: int = 4_000_000) -> np.ndarray:
    """``(H, W)`` bool: the pixels whose centres lie in any of ``triangles`` ``(F, 3, 2)`` (pixel coordinates,
    column then row, centres at +0.5; NaN corners: behind the camera, left out).

    Each triangle tests the pixel centres of a ``K x K`` window at its bounding box's corner, ``K`` the largest
    box side of them all (``F K^2`` tests: a mesh's triangles are a few pixels wide); a mesh with triangles so
    long that this passes ``max_candidates`` tests every pixel of the mesh's bounding box instead, in chunks.
    Both test the same centres the same way (edges inclusive)."""
    h, w = shape
    tri = np.asarray(triangles, dtype=np.float64)
    tri = tri[np.isfinite(tri).all(axis=(1, 2))]
    image = np.zeros((h, w), dtype=bool)
    if len(tri) == 0:
        return image
    lo = np.floor(tri.min(axis=1) - 0.5).astype(np.int64)  # (F, 2) the first pixel whose centre may be inside
    hi = np.floor(tri.max(axis=1) - 0.5).astype(np.int64)
    k = int((hi - lo).max()) + 1
    if len(tri) * k * k > max_candidates:
        return _rasterize_box(tri, shape)
    offsets = np.arange(k)
    cols = lo[:, None, None, 0] + offsets[None, None, :]  # (F, 1, K)
    rows = lo[:, None, None, 1] + offsets[None, :, None]  # (F, K, 1)
    inside = _inside(tri[:, None, None], cols + 0.5, rows + 0.5)  # (F, K, K)
    inside &= (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    f, r, q = np.nonzero(inside)
    image[rows[f, r, 0], cols[f, 0, q]] = True
    return image


def _rasterize_box(tri: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """`rasterize` by testing every pixel of the triangles' joint bounding box (``tri`` finite, ``(F, 3, 2)``)."""
    h, w = shape
    image = np.zeros((h, w), dtype=bool)
    lo, hi = tri.reshape(-1, 2).min(axis=0), tri.reshape(-1, 2).max(axis=0)  # the mesh's bounding box
    u0, v0 = max(0, int(lo[0]) - 1), max(0, int(lo[1]) - 1)
    u1, v1 = min(w, int(hi[0]) + 2), min(h, int(hi[1]) + 2)
    if u0 >= u1 or v0 >= v1:
        return image
    v, u = np.meshgrid(np.arange(v0, v1, dtype=np.float64) + 0.5, np.arange(u0, u1, dtype=np.float64) + 0.5,
                       indexing="ij")
    pixels = np.stack([u.reshape(-1), v.reshape(-1)], -1)  # (P, 2)
    covered = np.zeros(len(pixels), dtype=bool)
    for start in range(0, len(tri), 256):
        covered |= _inside(tri[start:start + 256, None], pixels[None, :, 0], pixels[None, :, 1]).any(axis=0)
    image[v0:v1, u0:u1] = covered.reshape(v1 - v0, u1 - u0)
    return image


def _inside(tri: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Whether the points ``(x, y)`` lie in the triangles ``tri`` ``(..., 3, 2)``, edges inclusive (the signs of
    the three edge functions agree); ``tri[..., 0, 0]`` broadcasts against ``x`` and ``y``."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]

    def side(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (y - p[..., 1]) - (q[..., 1] - p[..., 1]) * (x - p[..., 0])

    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    return ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))


def summary(pred: ArrayLike, true: ArrayLike, surface: bool = True, cloth_side: float | np.ndarray | None = None
            ) -> dict[str, float]:
    """``{"l1": metres, "mve_cm": cm, "mve_sym_cm": cm, "p2s_cm": cm, "edge_strain": ratio, "trtm_l1_cm": cm}``
    for a batch of meshes (without ``p2s_cm`` when ``surface`` is False: training's per-epoch validation skips
    its cost; without ``edge_strain`` and ``trtm_l1_cm`` when ``cloth_side`` (m, one or one a sample) is None)."""
    metrics = {"l1": l1(pred, true), "mve_cm": mve_cm(pred, true), "mve_sym_cm": mve_sym_cm(pred, true)}
    if surface:
        metrics["p2s_cm"] = p2s_cm(pred, true)
    if cloth_side is not None:
        metrics["edge_strain"] = edge_strain(pred, cloth_side)
        metrics["trtm_l1_cm"] = trtm_l1_cm(pred, true, cloth_side)
    return metrics
