"""Test-time refinement: fit a predicted cloth mesh to the depth image it was predicted from.

A network that sees the depth image only through one global feature (the thesis' GAT, the MLP baselines)
puts its mesh only roughly where the depth says the cloth is. `refine_to_depth` moves the vertices by
gradient descent (Adam, batched over samples) on four terms, all in metres squared:

- ``data``: each observed cloth point (a back-projected pixel above the table) lies on the mesh surface
  (one cloth radius above the nearest vertex centre);
- ``free_space``: no vertex is in front of the surface its pixel sees (the camera would have seen it),
  and a vertex over a pixel that sees bare table is drawn to the nearest observed cloth point;
- ``edge``: every edge keeps its template length within ``edge_tolerance`` (cloth barely stretches, and a
  fold bends it between vertices rather than shortening its edges);
- ``prior``: the vertices stay near the prediction; plus no vertex below the table.

It does not change which vertex goes where (the labelling), only positions; on the test split it lowers the
mve_sym of a GAT with the thesis' node input more than that of a GAT with pixel-aligned features, and lowers
the surface distance ``p2s`` most (``docs/results.md``, "Test-time refinement", measures by how much).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from clothlift.core.camera import CameraModel
from clothlift.core.grid import TemplateGraph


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
    seed: int = 0
    """Seed of the point draw (the result is repeatable)."""

    def __post_init__(self) -> None:
        if self.steps < 0 or self.points < 1 or self.lr <= 0 or not 0 <= self.edge_tolerance < 1:
            raise ValueError("need steps >= 0, points >= 1, lr > 0 and 0 <= edge_tolerance < 1")


def refine_to_depth(vertices: np.ndarray, depth: np.ndarray, camera: CameraModel, template: TemplateGraph,
                    config: RefineConfig | None = None) -> np.ndarray:
    """Fit predicted meshes to their depth images.

    Args:
        vertices: ``(B, V, 3)`` predicted positions, metres, in the template's vertex order.
        depth: ``(B, H, W)`` the depth images (m) they were predicted from.
        camera: the camera of the depth.
        template: the cloth's template graph; its ``z0`` is the cloth radius and its edges the rest lengths.
        config: weights and optimiser settings.

    Returns:
        ``(B, V, 3)`` float32 refined positions, metres.
    """
    config = config or RefineConfig()
    if vertices.ndim != 3 or depth.ndim != 3 or len(vertices) != len(depth):
        raise ValueError(f"need vertices (B, V, 3) and depth (B, H, W) of the same B, got {vertices.shape} and "
                         f"{depth.shape}")
    radius = float(template.z0)
    rng = np.random.default_rng(config.seed)
    points, has_points = [], []
    for image in depth:
        world = camera.backproject(image)
        cloth = world[world[:, 2] > radius / 2 + 0.002]  # above the table by more than pixel-level noise
        has_points.append(len(cloth) > 0)
        pick = rng.integers(0, max(len(cloth), 1), config.points)
        points.append(cloth[pick] if len(cloth) else np.zeros((config.points, 3), np.float32))
    observed = torch.from_numpy(np.stack(points))                             # (B, P, 3)
    heights = np.stack([camera.backproject(image)[:, 2].reshape(image.shape) for image in depth])
    bare = torch.from_numpy(np.ascontiguousarray(heights <= radius / 2 + 0.002))  # (B, H, W) table pixels
    weight = torch.tensor(has_points, dtype=torch.float32)                     # (B,)
    seen = torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))     # (B, H, W)
    projection = torch.tensor(camera.normalized_projection(), dtype=torch.float32)  # (3, 4), to [-1, 1]
    size = torch.tensor([camera.width, camera.height], dtype=torch.float32)
    senders, receivers = (torch.from_numpy(template.edges[k].astype(np.int64)) for k in range(2))
    rest = torch.from_numpy(template.rest_lengths.astype(np.float32))
    up = torch.tensor([0.0, 0.0, radius])
    batch = torch.arange(len(depth))[:, None]
    start = torch.from_numpy(np.asarray(vertices, dtype=np.float32))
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
            surface, outside = seen[pixel], bare[pixel].float()                     # (B, V) each
            free = (torch.relu(surface + radius - 0.002 - z).pow(2)
                    + outside * distance.min(1).values.pow(2)).mean(-1)
            length = (x[:, senders] - x[:, receivers]).norm(dim=-1)
            edge = torch.relu((length - rest).abs() - config.edge_tolerance * rest).pow(2).mean(-1)
            prior = (x - start).pow(2).sum(-1).mean(-1)
            table = torch.relu(radius - x[..., 2]).pow(2).mean(-1)
            loss = (weight * data + config.free_space_weight * free + config.edge_weight * edge
                    + config.prior_weight * prior + 10.0 * table).sum()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    return x.detach().numpy().astype(np.float32)
