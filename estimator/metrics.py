"""Mesh error metrics (DESIGN.md): ``l1`` (the thesis' eq. 3.9), ``mve_cm`` and ``mve_sym_cm``.

All take predicted and true vertex positions ``(B, V, 3)`` (or one mesh ``(V, 3)``) in metres, as numpy
arrays or torch tensors, in the row-major grid order of an ``n x n`` template (``V = n * n``).

- ``l1``: mean over samples and vertices of the L1 norm of the xyz error, metres (eq. 3.9; also the loss).
- ``mve_cm``: mean Euclidean vertex error, centimetres.
- ``mve_sym_cm``: ``mve_cm`` minimised per sample over the 8 symmetries of the square grid (the labels of a
  square cloth's vertices are ambiguous from a depth image; its geometry is not).
- ``chamfer_cm``: the symmetric Chamfer distance between the predicted and the true vertex sets,
  centimetres: the mean distance from each vertex to the nearest vertex of the other mesh, averaged over
  both directions. It ignores labels altogether, so it scores the shape alone; ``mve_sym_cm - chamfer_cm``
  is roughly what wrong correspondence (which part of the cloth lies where) costs.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from estimator.template import grid_symmetries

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


def per_vertex_error_sym(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B, V)`` Euclidean error of each true vertex, metres, in the grid symmetry of the prediction that
    has the least mean error for that sample (the labelling ``mve_sym`` scores)."""
    p, t = _pair(pred, true)
    n = math.isqrt(p.shape[1])
    if n * n != p.shape[1]:
        raise ValueError(f"mve_sym needs a square grid; V={p.shape[1]} is not a square number")
    perms = torch.from_numpy(grid_symmetries(n)).to(p.device)                     # (8, V)
    errors = (p[:, perms] - t.unsqueeze(1)).norm(dim=-1)                          # (B, 8, V)
    best = errors.mean(-1).argmin(dim=1)                                          # (B,)
    return errors[torch.arange(len(best)), best].cpu().numpy()


def per_sample_mve_sym(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B,)`` mean Euclidean vertex error minimised over the 8 grid symmetries, metres."""
    return per_vertex_error_sym(pred, true).mean(-1)


def per_sample_chamfer(pred: ArrayLike, true: ArrayLike) -> np.ndarray:
    """``(B,)`` symmetric Chamfer distance between the vertex sets, metres:
    ``(mean_i min_j |p_i - t_j| + mean_j min_i |p_i - t_j|) / 2``."""
    p, t = _pair(pred, true)
    distances = torch.cdist(p, t)                                                 # (B, V, V)
    return ((distances.min(dim=2).values.mean(-1) + distances.min(dim=1).values.mean(-1)) / 2).cpu().numpy()


def l1(pred: ArrayLike, true: ArrayLike) -> float:
    """Eq. 3.9 averaged over samples, metres."""
    return float(per_sample_l1(pred, true).mean())


def mve_cm(pred: ArrayLike, true: ArrayLike) -> float:
    """Mean Euclidean vertex error, centimetres."""
    return float(per_sample_mve(pred, true).mean() * 100)


def mve_sym_cm(pred: ArrayLike, true: ArrayLike) -> float:
    """Mean Euclidean vertex error minimised per sample over the 8 grid symmetries, centimetres."""
    return float(per_sample_mve_sym(pred, true).mean() * 100)


def chamfer_cm(pred: ArrayLike, true: ArrayLike) -> float:
    """Symmetric Chamfer distance between the vertex sets, centimetres, averaged over samples."""
    return float(per_sample_chamfer(pred, true).mean() * 100)


def summary(pred: ArrayLike, true: ArrayLike) -> dict[str, float]:
    """``{"l1": metres, "mve_cm": cm, "mve_sym_cm": cm, "chamfer_cm": cm}`` for a batch of meshes."""
    return {"l1": l1(pred, true), "mve_cm": mve_cm(pred, true), "mve_sym_cm": mve_sym_cm(pred, true),
            "chamfer_cm": chamfer_cm(pred, true)}
