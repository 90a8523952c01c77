"""A vertex-pointer policy network for pick-and-place on a mesh observation, as an SB3 TD3 policy.

A pick-and-place on a cloth mesh is a choice of vertices more than a regression of coordinates: the task's
oracle picks a vertex (the one farthest from its flat place, a fold's corner) and places it on a vertex or at an
offset from one. An MLP on the 1,323 raw coordinates has to learn an argmax over 441 vertices from a few thousand
labels; `PointerActor` is built for it instead (PointNet-style, Qi et al. 2017, with pointer outputs, Vinyals et
al. 2015). Every vertex gets the same features of the observed mesh (scale-free: lengths in units of the cloth's
side, estimated from the mesh's median edge length):

- its position from the mesh's centroid and its height over the lowest vertex;
- its place in the flat template (u, v in [-0.5, 0.5]: which corner or edge it is);
- where a flat cloth fitted to the mesh would put it, as a move from where it is
  (`cloth_env.envs.policies.fit_flat`'s rigid fit, anchored on the table layer, computed in torch);
- whether a grasp at its xy takes it (nothing higher within the grasp radius,
  `cloth_env.envs.policies.top_vertices`);
- its position along and across the goal direction, how the goal lies on the grid's rows and columns, and the
  goal entries themselves (a fold line's direction; none for the other tasks).

A shared MLP embeds each vertex; the max and mean over vertices are the cloth's context. The **pick head**, a
shared MLP on each vertex's embedding and the context, gives every gripper a pick logit per vertex; the action
picks the vertex of the highest. The **place head** reads each vertex beside the picked one (both embeddings, the
move between them, their template coordinates' differences and sums) and gives a place logit and a place offset
(2, in sides); the action places at the vertex of the highest place logit (``place_anchor="vertex"``) or at the
picked vertex (``"picked"``) plus that vertex's offset. `pointer_loss` trains it: cross-entropy on the vertices of
the learner's mesh where the oracle picked and placed (`pointer_targets`), and L1 on its offset. The
action's map (an argmax) is not differentiable, and does not need to be.

`PointerPolicy` is TD3's policy with this actor, so a model saved by ``TD3.save`` loads with ``TD3.load`` (the
class lives here, so ``cloth_env`` must be importable). The critics stay SB3's MLPs, untrained by cloning.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.td3.policies import TD3Policy
from torch import nn


def pointer_layout(env: Any, place_anchor: str) -> dict[str, Any]:
    """The keywords of `PointerActor` for ``env`` (a task with a mesh observation and pick actions): where the mesh
    and the goal sit in the observation, the grid, the grippers and how the action scales with the cloth.
    ``place_anchor``: one of `cloth_env.envs.imitation.PLACE_ANCHORS` (``"vertex"`` or ``"picked"``)."""
    task = env.unwrapped
    if not task.observation.mesh:
        raise ValueError(f"the pointer policy reads a mesh: it needs a mesh obs_mode, got {task.obs_mode!r}")
    action = task.action
    grippers = int(getattr(action, "grippers", 1))
    dim = int(np.prod(env.action_space.shape))
    if dim not in (2 * grippers, 4 * grippers) or not hasattr(action, "workspace"):
        raise ValueError(f"the pointer policy acts by pick (and place) points; action mode {task.action_mode!r} "
                         f"has {dim} entries for {grippers} gripper(s)")
    layout, cloth = task.layout, task.scene.cloth
    return {"grid_n": int(cloth.grid_n), "mesh_size": int(layout.main_size),
            "goal_slice": (layout.size - layout.goal_dim, layout.size),
            "grippers": grippers, "places": dim == 4 * grippers, "place_anchor": place_anchor,
            "workspace_share": float(action.workspace / cloth.side),
            "grasp_share": float(cloth.grasp_radius / cloth.side)}


def mesh_sides(mesh: torch.Tensor, grid_n: int) -> torch.Tensor:
    """``(B,)`` the cloth's side (m) from ``mesh (B, V, 3)``: the median grid edge length times ``grid_n - 1``."""
    grid = mesh.view(len(mesh), grid_n, grid_n, 3)
    edges = torch.cat([(grid[:, 1:] - grid[:, :-1]).norm(dim=-1).flatten(1),
                       (grid[:, :, 1:] - grid[:, :, :-1]).norm(dim=-1).flatten(1)], dim=1)
    return edges.median(dim=1).values.clamp_min(1e-4) * (grid_n - 1)


def _template(grid_n: int) -> torch.Tensor:
    t = torch.linspace(-0.5, 0.5, grid_n)
    gx, gy = torch.meshgrid(t, t, indexing="ij")
    return torch.stack([gx.flatten(), gy.flatten()], dim=1)


def flat_fit_moves(mesh: torch.Tensor, side: torch.Tensor, anchor_height: float = 0.008,
                   anchor_weight: float = 0.1, max_shift: float = 0.1) -> torch.Tensor:
    """``(B, V, 2)`` in sides: the move from each vertex of ``mesh (B, V, 3)`` to where the rigid flat fit puts
    it (`cloth_env.envs.policies.fit_flat`: the template turned or mirrored onto the mesh's xy, vertices within
    ``anchor_height`` sides of the lowest weighing 1 and the others ``anchor_weight``; the centre pulled to within
    ``max_shift`` sides of the table's centre)."""
    b, v, _ = mesh.shape
    n = int(round(v ** 0.5))
    s = side[:, None, None]
    x = mesh[..., :2] / s
    z = mesh[..., 2] / side[:, None]
    w = torch.where(z <= z.min(dim=1, keepdim=True).values + anchor_height, 1.0, anchor_weight)
    w = w / w.sum(dim=1, keepdim=True)
    p = _template(n).to(mesh)[None].expand(b, v, 2)
    pm, centre = (w[..., None] * p).sum(1, keepdim=True), (w[..., None] * x).sum(1, keepdim=True)
    pc, xc = p - pm, x - centre
    u, _, vt = torch.linalg.svd((pc * w[..., None]).transpose(1, 2) @ xc)
    norm = centre.norm(dim=-1, keepdim=True)
    centre = centre * torch.clamp(max_shift / norm.clamp_min(1e-9), max=1.0)
    return pc @ (u @ vt) + centre - x


def top_mask(mesh: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """``(B, V)`` bool: vertices of ``mesh (B, V, 3)`` with nothing higher within ``radius (B,)`` m in xy."""
    d = torch.cdist(mesh[..., :2], mesh[..., :2])
    higher = (d <= radius[:, None, None]) & (mesh[:, None, :, 2] > mesh[:, :, None, 2] + 1e-4)
    return ~higher.any(dim=2)


def _axes(mesh: torch.Tensor, grid_n: int) -> torch.Tensor:
    """``(B, 2, 2)``: the unit xy directions of the mesh's grid rows (u) and columns (v) on the table."""
    grid = mesh[..., :2].reshape(len(mesh), grid_n, grid_n, 2)
    axes = torch.stack([(grid[:, -1] - grid[:, 0]).mean(1), (grid[:, :, -1] - grid[:, :, 0]).mean(1)], dim=1)
    return axes / axes.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def vertex_offsets(offsets: torch.Tensor, place: torch.Tensor) -> torch.Tensor:
    """``(B, G, 2)``: of ``offsets (B, G, V, 2)`` (`PointerActor.place_heads`'), each gripper's at vertex
    ``place (B, G)``."""
    return torch.gather(offsets, 2, place[..., None, None].expand(-1, -1, 1, 2))[:, :, 0]


class PointerActor(BasePolicy):
    """TD3 actor choosing vertices of the observed mesh (the module docstring).

    ``forward(obs (B, D)) -> (B, A)`` actions in [-1, 1]: every gripper's pick x, y, then (``places``) every
    gripper's place x, y, each divided by the pick workspace (``workspace_share`` times the mesh's side).
    `encode`, `pick_logits` and `place_heads` give what the loss reads; the place head reads the picked vertex.
    """

    FEATURES = 10
    """Per-vertex inputs of every task: position (2) and height (1), template u, v (2), flat-fit move (2) and its
    length (1), grasp-taken (1), a constant (1)."""
    GOAL_FEATURES = 6
    """Per-vertex inputs of a task with a goal direction, before the goal entries: position along and across it
    (2) and how it lies on the grid (its |cosine| with the rows, the columns and both diagonals, 4)."""
    PAIR_FEATURES = 7
    """Per-vertex inputs of the place head beside the picked vertex's: the move from the picked vertex (2) and its
    length (1), the template's u, v differences (2) and sums (2: a mirror image's partner sums to zero)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, net_arch: list[int],
                 features_extractor: nn.Module, features_dim: int, activation_fn: type[nn.Module] = nn.ReLU,
                 normalize_images: bool = True, *, grid_n: int, mesh_size: int, goal_slice: tuple[int, int],
                 grippers: int, places: bool, place_anchor: str, workspace_share: float, grasp_share: float,
                 width: int = 64):
        super().__init__(observation_space, action_space, features_extractor=features_extractor,
                         normalize_images=normalize_images, squash_output=True)
        self.net_arch, self.features_dim, self.activation_fn = net_arch, features_dim, activation_fn
        self.pointer = {"grid_n": grid_n, "mesh_size": mesh_size, "goal_slice": tuple(goal_slice),
                        "grippers": grippers, "places": places, "place_anchor": place_anchor,
                        "workspace_share": workspace_share, "grasp_share": grasp_share, "width": width}
        self.grid_n, self.mesh_size, self.goal_slice = grid_n, mesh_size, tuple(goal_slice)
        self.grippers, self.places, self.place_anchor = grippers, places, place_anchor
        self.workspace_share, self.grasp_share = workspace_share, grasp_share
        goal_dim = goal_slice[1] - goal_slice[0]

        def mlp(inputs: int, outputs: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(inputs, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(),
                                 nn.Linear(width, outputs))

        inputs = self.FEATURES + (self.GOAL_FEATURES + goal_dim if goal_dim else 0)
        self.embed = nn.Sequential(nn.Linear(inputs, width), nn.ReLU(),
                                   nn.Linear(width, width), nn.ReLU())
        context = 2 * width + goal_dim
        self.pick_head = mlp(width + context, grippers)
        self.place_head = mlp(2 * width + self.PAIR_FEATURES + context + grippers, 3)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(net_arch=self.net_arch, features_dim=self.features_dim, activation_fn=self.activation_fn,
                    features_extractor=self.features_extractor, **self.pointer)
        return data

    def split(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``mesh (B, V, 3)`` m, ``goal (B, goal_dim)`` and ``side (B,)`` m of ``obs (B, D)``."""
        obs = obs.float().reshape(len(obs), -1)
        mesh = obs[:, :self.mesh_size].reshape(len(obs), -1, 3)
        return mesh, obs[:, self.goal_slice[0]:self.goal_slice[1]], mesh_sides(mesh, self.grid_n)

    def vertex_features(self, mesh: torch.Tensor, goal: torch.Tensor, side: torch.Tensor) -> torch.Tensor:
        """``(B, V, F)`` inputs of every vertex: `FEATURES`, then with a goal `GOAL_FEATURES` and its entries."""
        with torch.no_grad():
            b, v, _ = mesh.shape
            s = side[:, None, None]
            xy = (mesh[..., :2] - mesh[..., :2].mean(dim=1, keepdim=True)) / s
            z = (mesh[..., 2:] - mesh[..., 2:].min(dim=1, keepdim=True).values) / s
            uv = _template(self.grid_n).to(mesh)[None].expand(b, -1, -1)
            move = flat_fit_moves(mesh, side)
            top = top_mask(mesh, self.grasp_share * side).to(mesh)[..., None]
            one = torch.ones_like(z)
            parts = [xy, 10 * z, uv, move, move.norm(dim=-1, keepdim=True), top, one]
            if goal.shape[1]:
                across = torch.stack([-goal[:, 1], goal[:, 0]], dim=1)
                along = torch.stack([(xy * goal[:, None]).sum(-1), (xy * across[:, None]).sum(-1)], dim=-1)
                axes = _axes(mesh, self.grid_n)
                u, w = axes[:, :1], axes[:, 1:]
                lines = torch.cat([u, w, (u + w) / 2 ** 0.5, (u - w) / 2 ** 0.5], dim=1)  # rows, columns, diagonals
                lies = (lines @ goal[..., None]).abs()[..., 0]
                parts += [along, lies[:, None].expand(-1, v, -1), goal[:, None, :].expand(-1, v, -1)]
            return torch.cat(parts, dim=-1)

    def encode(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``obs (B, D)``'s ``mesh (B, V, 3)``, ``side (B,)``, vertex embeddings ``(B, V, W)`` and the context
        beside every vertex ``(B, V, 2 W + goal_dim)``: what `pick_logits` and `place_heads` read."""
        mesh, goal, side = self.split(obs)
        h = self.embed(self.vertex_features(mesh, goal, side))
        context = torch.cat([h.max(dim=1).values, h.mean(dim=1), goal], dim=-1)
        return mesh, side, h, context[:, None, :].expand(-1, h.shape[1], -1)

    def pick_logits(self, encoded: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """``(B, G, V)``: every gripper's pick logit of every vertex (``encoded``: `encode`'s)."""
        _, _, h, context = encoded
        return self.pick_head(torch.cat([h, context], dim=-1)).transpose(1, 2)

    def place_heads(self, encoded: tuple[torch.Tensor, ...], pick: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Place logits ``(B, G, V)`` and offsets ``(B, G, V, 2)`` (sides) of every vertex, for the grippers
        picking vertices ``pick (B, G)`` (``encoded``: `encode`'s)."""
        mesh, side, h, context = encoded
        b, v, _ = h.shape
        xy = mesh[..., :2] / side[:, None, None]
        uv = _template(self.grid_n).to(mesh)[None].expand(b, -1, -1)
        logits, offsets = [], []
        for g in range(self.grippers):
            i = pick[:, g]
            at = torch.arange(b)
            move = xy - xy[at, i][:, None]
            pair = torch.cat([move, move.norm(dim=-1, keepdim=True), uv - uv[at, i][:, None], uv + uv[at, i][:, None]],
                             dim=-1)
            which = torch.zeros(b, v, self.grippers).to(h)
            which[..., g] = 1.0
            out = self.place_head(torch.cat([h, h[at, i][:, None].expand(-1, v, -1), pair, context, which], dim=-1))
            logits.append(out[..., 0])
            offsets.append(out[..., 1:])
        return torch.stack(logits, dim=1), torch.stack(offsets, dim=1)

    def choose(self, encoded: tuple[torch.Tensor, ...],
               select: Callable[[torch.Tensor], torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
        """The vertices the actor chooses on ``encoded`` (`encode`'s): ``pick (B, G)`` and ``place (B, G)``, each
        ``select``-ed from its logits ``(B, G, V)`` (default: the highest; a draw for a stochastic policy), the place
        the picked vertex when anchored there, and the place ``offset (B, G, 2)`` (sides) at the place vertex."""
        select = select or (lambda logits: logits.argmax(dim=-1))
        pick = select(self.pick_logits(encoded))
        if not self.places:
            return {"pick": pick, "place": pick, "offset": torch.zeros(*pick.shape, 2)}
        place_logits, offsets = self.place_heads(encoded, pick)
        place = pick if self.place_anchor == "picked" else select(place_logits)
        return {"pick": pick, "place": place, "offset": vertex_offsets(offsets, place)}

    def action_of(self, encoded: tuple[torch.Tensor, ...], choice: dict[str, torch.Tensor]) -> torch.Tensor:
        """``(B, A)`` actions in [-1, 1] of the vertices and offset of ``choice`` (`choose`'s keys) on the mesh
        of ``encoded``: every gripper's pick x, y, then every gripper's place x, y (the place vertex plus the
        offset), divided by the pick workspace."""
        mesh, side = encoded[0], encoded[1]
        xy = mesh[..., :2]
        parts = [torch.gather(xy, 1, choice["pick"][..., None].expand(-1, -1, 2))]
        if self.places:
            anchor = torch.gather(xy, 1, choice["place"][..., None].expand(-1, -1, 2))
            parts.append(anchor + choice["offset"] * side[:, None, None])
        workspace = (self.workspace_share * side)[:, None]
        return torch.cat([p.reshape(len(xy), -1) for p in parts], dim=1).div(workspace).clamp(-1.0, 1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        encoded = self.encode(obs)
        return self.action_of(encoded, self.choose(encoded))

    def _predict(self, observation: Any, deterministic: bool = False) -> torch.Tensor:
        return self(observation)


class PointerPolicy(TD3Policy):
    """TD3's policy with `PointerActor` as its actor (``policy_kwargs={"pointer": pointer_layout(env, ...)}``)."""

    def __init__(self, *args: Any, pointer: dict[str, Any], **kwargs: Any):
        self.pointer = dict(pointer)
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> PointerActor:  # type: ignore[override]
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return PointerActor(**actor_kwargs, **self.pointer).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "pointer": self.pointer}


def pointer_targets(actor: PointerActor, obs: np.ndarray, labels: np.ndarray, workspaces: np.ndarray,
                    buried: float = 0.02) -> dict[str, np.ndarray]:
    """The oracle's actions as the pointer actor's choices on the learner's meshes: ``pick (N, G)`` and
    ``place (N, G)`` vertex indices and the place ``offset (N, G, 2)`` in sides.

    ``labels (N, A)`` are the oracle's actions (in [-1, 1], times ``workspaces (N,)`` m), ``obs (N, D)`` the
    learner's observations. A pick is the learner's vertex nearest the oracle's pick point in xy, a vertex that a
    grasp would not take (something higher within the grasp radius) counting ``buried`` m farther; a place
    anchored on a vertex is the vertex nearest the oracle's place point. Indices are the learner's own, not the
    true mesh's: an estimate may label a square cloth turned or mirrored, and the oracle's choice is a point on
    the table, wherever the estimate's labels put it."""
    g = actor.grippers
    with torch.no_grad():
        mesh, _, side_t = actor.split(torch.as_tensor(obs, dtype=torch.float32))
        radius = actor.grasp_share * side_t
        covered = torch.cat([~top_mask(mesh[i:i + 256], radius[i:i + 256])  # (256, V, V) at a time, not (N, V, V)
                             for i in range(0, len(mesh), 256)])
    xy, side = mesh[..., :2].numpy().astype(np.float64), side_t.numpy().astype(np.float64)
    points = np.asarray(labels, dtype=np.float64).reshape(len(labels), -1, g, 2) * workspaces[:, None, None, None]
    distance = np.linalg.norm(xy[:, None] - points[:, 0, :, None], axis=-1)  # (N, G, V)
    pick = (distance + buried * covered.numpy()[:, None]).argmin(axis=-1)
    if not actor.places:
        return {"pick": pick, "place": pick, "offset": np.zeros((len(labels), g, 2), np.float32)}
    place_xy = points[:, 1]
    place = pick if actor.place_anchor == "picked" else \
        np.linalg.norm(xy[:, None] - place_xy[:, :, None], axis=-1).argmin(axis=-1)
    anchor = np.take_along_axis(xy, place[..., None].repeat(2, axis=-1), axis=1)
    offset = (place_xy - anchor) / side[:, None, None]
    return {"pick": pick, "place": place, "offset": offset.astype(np.float32)}


def pointer_loss(actor: PointerActor, obs: torch.Tensor, targets: dict[str, torch.Tensor],
                 offset_weight: float = 10.0) -> torch.Tensor:
    """Cross-entropy of the pick (and, anchored on a vertex, the place) logits on the oracle's vertices, plus
    ``offset_weight`` times the L1 error (sides) of the offset at the oracle's place vertex; ``obs (B, D)``,
    ``targets`` of `pointer_targets` as tensors. The place head reads the oracle's pick (teacher forcing)."""
    ce = nn.functional.cross_entropy
    encoded = actor.encode(obs)
    loss = ce(actor.pick_logits(encoded).flatten(0, 1), targets["pick"].flatten())
    if actor.places:
        place_logits, offsets = actor.place_heads(encoded, targets["pick"])
        if actor.place_anchor == "vertex":
            loss = loss + ce(place_logits.flatten(0, 1), targets["place"].flatten())
        predicted = vertex_offsets(offsets, targets["place"])
        loss = loss + offset_weight * (predicted - targets["offset"]).abs().mean()
    return loss
