"""Template-mesh graph attention network (the thesis' eqs. 3.1 to 3.8), MeshGraphNets style.

Encode, process, decode on the fixed template graph ``u`` (`TemplateGraph`), given a global image feature
``f`` of each sample. Edge ``k`` runs from sender ``j = senders[k]`` to receiver ``i = receivers[k]``::

    h_i^0  = phi_v([u_i, f])                                   (3.1) node encoder
    e_ij^0 = phi_e([u_j - u_i, |u_j - u_i|])                   (3.2) edge encoder
    for l = 0 .. L-1:
      e_ij^{l+1} = e_ij^l + LN(psi_e([e_ij^l, h_i^l, h_j^l]))   (3.3) edge function
      a_ij       = psi_a(e_ij^{l+1})                           (3.4) attention logit
      alpha_ij   = exp(a_ij) / sum_{k -> i} exp(a_ik)           (3.5) softmax over i's incoming edges
      m_i        = sum_{j -> i} alpha_ij e_ij^{l+1}             (3.6) attention-weighted pooling
      h_i^{l+1}  = h_i^l + LN(psi_v([h_i^l, m_i]))              (3.7) node function
    x_i = u_i + s * delta(h_i^L)                               (3.8) decoder

Optional pixel-aligned node features (not in the thesis): given a ``sampler`` that returns image
features ``g(x)`` ``(B, V, C)`` at points ``x`` ``(B, V, 3)``, the node encoder also gets ``g(u)`` at the template,
``h_i^0 = phi_v([u_i, f, g_i(u)])``, and with ``resample_every = k`` the nodes look again at where they are
now predicted to be before every ``k``-th update, ``h^l += W_l g(x^l)`` with ``x^l`` the decoded (detached)
positions, in the manner of Pixel2Mesh's perceptual feature pooling.

``phi``, ``psi`` and ``delta`` are ReLU MLPs; the encoders end in LayerNorm, the decoder has none. The
decoder predicts the offset of each vertex from its template position, in units of ``s = side / 2``; its
last layer starts at zero, so an untrained network predicts the flat template. Inputs are scaled to
O(1): ``u / s`` for node positions, displacements over the template's mean edge length.

Speed: the first linear layer of ``psi_e`` is split into ``W_e e + W_s h_j + W_r h_i``, with the node
terms computed once per node and then gathered (V << E); the softmax is a vectorised scatter softmax;
there is no Python loop over nodes, edges or samples, and no in-place op on a linear layer's output
(a view, whose backward would copy).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import torch
from torch import nn

from clothlift.core.grid import TemplateGraph
from estimator.network.heads import Head, Sampler

if TYPE_CHECKING:
    from estimator.network.config import ModelConfig


class MLP(nn.Sequential):
    """ReLU MLP ``in -> hidden x layers -> out``, optionally ending in LayerNorm.

    Args:
        c_in: input features.
        hidden: width of every hidden layer.
        c_out: output features.
        layers: number of hidden layers (>= 0).
        layer_norm: append ``LayerNorm(c_out)``.
    """

    def __init__(self, c_in: int, hidden: int, c_out: int, layers: int = 1, layer_norm: bool = True):
        widths = [c_in] + [hidden] * layers + [c_out]
        mods: list[nn.Module] = []
        for k in range(len(widths) - 1):
            mods.append(nn.Linear(widths[k], widths[k + 1]))
            if k < len(widths) - 2:
                mods.append(nn.ReLU())  # not in place: a 3-D linear's output is a view (slow backward)
        if layer_norm:
            mods.append(nn.LayerNorm(c_out))
        super().__init__(*mods)


def scatter_softmax(logits: torch.Tensor, index: torch.Tensor, num_nodes: int) -> torch.Tensor:
    """Softmax of edge logits over the edges that share a receiver, numerically stable.

    Args:
        logits: ``(B, E)`` edge logits.
        index: ``(E,)`` int64 receiver of each edge.
        num_nodes: number of receivers ``V``.

    Returns:
        ``(B, E)`` weights; for every sample and node they sum to 1 over the node's incoming edges.
    """
    b, e = logits.shape
    with torch.no_grad():  # the softmax is shift-invariant, so the shift needs no gradient
        peak = logits.new_full((b, num_nodes), -torch.inf)
        peak.scatter_reduce_(1, index.expand(b, e), logits, "amax", include_self=True)
    ex = (logits - peak.index_select(1, index)).exp()
    denom = logits.new_zeros(b, num_nodes).index_add_(1, index, ex)
    return ex / denom.index_select(1, index)


class EdgeFunction(nn.Module):
    """``psi_e([e, h_i, h_j])`` with its first layer split into an edge term and two gathered node terms."""

    def __init__(self, latent: int, edge_latent: int, layers: int):
        super().__init__()
        self.edge_in = nn.Linear(edge_latent, edge_latent, bias=False)
        self.sender_in = nn.Linear(latent, edge_latent)                 # W_s h_j + b, computed per node
        self.receiver_in = nn.Linear(latent, edge_latent, bias=False)  # W_r h_i, computed per node
        self.rest = MLP(edge_latent, edge_latent, edge_latent, layers - 1, layer_norm=True) if layers > 1 \
            else nn.Sequential(nn.Linear(edge_latent, edge_latent), nn.LayerNorm(edge_latent))

    def forward(self, h: torch.Tensor, e: torch.Tensor, senders: torch.Tensor,
                receivers: torch.Tensor) -> torch.Tensor:
        x = (self.edge_in(e) + self.sender_in(h).index_select(1, senders)
             + self.receiver_in(h).index_select(1, receivers))
        return self.rest(torch.relu(x))


class GATLayer(nn.Module):
    """One message-passing update, eqs. 3.3 to 3.7.

    Shapes:
        h: ``(B, V, latent)`` node states; e: ``(B, E, edge_latent)`` edge states.
        returns ``(h', e', alpha)`` with ``alpha`` ``(B, E)``.
    """

    def __init__(self, latent: int, edge_latent: int, mlp_layers: int, attention_hidden: int):
        super().__init__()
        self.edge_fn = EdgeFunction(latent, edge_latent, mlp_layers)
        self.attention = MLP(edge_latent, attention_hidden, 1, 1, layer_norm=False)
        self.node_fn = MLP(latent + edge_latent, latent, latent, mlp_layers, layer_norm=True)

    def forward(self, h: torch.Tensor, e: torch.Tensor, senders: torch.Tensor,
                receivers: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        e = e + self.edge_fn(h, e, senders, receivers)                       # (3.3)
        alpha = scatter_softmax(self.attention(e).squeeze(-1), receivers, h.shape[1])  # (3.4, 3.5)
        pooled = h.new_zeros(h.shape[0], h.shape[1], e.shape[2])
        pooled.index_add_(1, receivers, alpha.unsqueeze(-1) * e)              # (3.6)
        h = h + self.node_fn(torch.cat([h, pooled], dim=-1))                 # (3.7)
        return h, e, alpha


class TemplateGAT(Head):
    """Graph attention network that deforms the template mesh given a global image feature (arch ``"gat"``).

    Args:
        template: the template graph (vertices, two-way edges).
        feature_dim: size of the image feature ``f``.
        latent: node state width (128 in the thesis).
        edge_latent: edge state and message width (defaults to ``latent``).
        steps: number of message-passing updates ``L`` (15 in the thesis).
        mlp_layers: hidden layers of every MLP (MeshGraphNets uses 2).
        attention_hidden: hidden width of the attention-logit MLP ``psi_a``.
        node_feature_dim: width ``C`` of the sampled pixel-aligned features (0: none, the thesis' model).
        resample_every: with ``node_feature_dim``, sample again at the decoded positions before every
            ``resample_every``-th update (0: only at the template).

    Shapes:
        features: ``(B, feature_dim)``; sampler: ``(B, V, 3)`` metres -> ``(B, V, node_feature_dim)``.
        output: ``(B, V, 3)`` vertex positions in metres, world frame, template vertex order; with
        ``all_steps=True`` ``(L + 1, B, V, 3)``, the decoder applied to ``h^0 .. h^L``.
    """

    template: torch.Tensor
    """``(V, 3)`` template vertices, metres (a buffer, like `senders`, `receivers` ``(E,)`` and `edge_geometry`
    ``(E, 4)``)."""
    senders: torch.Tensor
    receivers: torch.Tensor
    edge_geometry: torch.Tensor

    def __init__(self, template: TemplateGraph, feature_dim: int, latent: int = 128,
                 edge_latent: int | None = None, steps: int = 15, mlp_layers: int = 1,
                 attention_hidden: int = 32, node_feature_dim: int = 0, resample_every: int = 0):
        super().__init__()
        if steps < 1 or mlp_layers < 1 or resample_every < 0:
            raise ValueError(f"steps and mlp_layers must be >= 1 and resample_every >= 0, got steps={steps}, "
                             f"mlp_layers={mlp_layers}, resample_every={resample_every}")
        edge_latent = latent if edge_latent is None else edge_latent
        self.grid_n, self.feature_dim, self.latent, self.edge_latent = template.grid_n, feature_dim, latent, edge_latent
        self.steps, self.mlp_layers, self.attention_hidden = steps, mlp_layers, attention_hidden
        self.scale = template.side / 2
        u = torch.from_numpy(template.vertices)
        senders, receivers = (torch.from_numpy(template.edges[k].copy()) for k in range(2))
        rel = u[senders] - u[receivers]                                       # u_j - u_i
        dist = rel.norm(dim=-1, keepdim=True)
        edge_scale = dist.mean().clamp_min(1e-9)
        self.register_buffer("template", u, persistent=False)
        self.register_buffer("senders", senders, persistent=False)
        self.register_buffer("receivers", receivers, persistent=False)
        self.register_buffer("edge_geometry", torch.cat([rel, dist], -1) / edge_scale, persistent=False)
        self.node_pos_in = nn.Linear(3, latent)
        self.node_feat_in = nn.Linear(feature_dim, latent, bias=False)
        self.node_feature_dim = node_feature_dim
        self.resample_every = resample_every if node_feature_dim else 0
        self.node_local_in = nn.Linear(node_feature_dim, latent, bias=False) if node_feature_dim else None
        resamples = (steps - 1) // self.resample_every if self.resample_every else 0
        self.resample_in = nn.ModuleList(nn.Linear(node_feature_dim, latent, bias=False) for _ in range(resamples))
        self.node_rest = MLP(latent, latent, latent, mlp_layers - 1, layer_norm=True) if mlp_layers > 1 \
            else nn.Sequential(nn.Linear(latent, latent), nn.LayerNorm(latent))
        self.edge_encoder = MLP(4, edge_latent, edge_latent, mlp_layers, layer_norm=True)
        self.layers = nn.ModuleList(GATLayer(latent, edge_latent, mlp_layers, attention_hidden)
                                    for _ in range(steps))
        self.decoder = MLP(latent, latent, 3, mlp_layers, layer_norm=False)
        self.reset_parameters()

    @classmethod
    def from_config(cls, config: ModelConfig, template: TemplateGraph, feature_dim: int,
                    node_feature_dim: int = 0) -> TemplateGAT:
        """The GAT of ``config``: ``latent``, ``edge_latent``, ``message_steps``, ``mlp_layers``,
        ``attention_hidden`` and ``pixel_resample_every``."""
        return cls(template, feature_dim, config.latent, config.edge_latent, config.message_steps, config.mlp_layers,
                   config.attention_hidden, node_feature_dim=node_feature_dim,
                   resample_every=config.pixel_resample_every)

    def reset_parameters(self) -> None:
        """Default init, except the decoder's last layer is zero: training starts from the flat template."""
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.LayerNorm)) and m is not self:
                m.reset_parameters()
        last = cast(nn.Linear, self.decoder[-1])
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def encode(self, features: torch.Tensor, sampler: Sampler | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Node and edge states ``h^0 (B, V, latent)``, ``e^0 (B, E, edge_latent)`` (eqs. 3.1, 3.2)."""
        x = self.node_pos_in(self.template / self.scale) + self.node_feat_in(features).unsqueeze(1)
        if self.node_local_in is not None:
            assert sampler is not None, "a GAT with pixel features needs its sampler"
            x = x + self.node_local_in(sampler(self.template.expand(features.shape[0], -1, -1)))
        h = self.node_rest(torch.relu(x))
        e = self.edge_encoder(self.edge_geometry).expand(features.shape[0], -1, -1).contiguous()
        return h, e

    def decode(self, h: torch.Tensor) -> torch.Tensor:
        """Vertex positions ``(B, V, 3)`` in metres from node states (eq. 3.8)."""
        return self.template + self.scale * self.decoder(h)

    def forward(self, features: torch.Tensor, sampler: Sampler | None = None, all_steps: bool = False,
                return_attention: bool = False) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        """Predict the mesh.

        Args:
            features: ``(B, feature_dim)`` image features.
            sampler: pixel-aligned features at points; required when ``node_feature_dim > 0``, else None.
            all_steps: decode after the encoder and after every update: ``(L + 1, B, V, 3)``.
            return_attention: also return the ``L`` attention weight tensors, each ``(B, E)``.
        """
        if features.ndim != 2 or features.shape[1] != self.feature_dim:
            raise ValueError(f"features must have shape (B, {self.feature_dim}), got {tuple(features.shape)}")
        if (sampler is None) != (self.node_feature_dim == 0):
            raise ValueError("pass a pixel feature sampler exactly when the GAT has node_feature_dim > 0 "
                             f"(it has {self.node_feature_dim})")
        h, e = self.encode(features, sampler)
        decoded, attention = [self.decode(h)] if all_steps else [], []
        for k, layer in enumerate(self.layers):
            if self.resample_every and k and k % self.resample_every == 0:
                assert sampler is not None, "a resampling GAT needs its sampler"
                h = h + self.resample_in[k // self.resample_every - 1](sampler(self.decode(h).detach()))
            h, e, alpha = layer(h, e, self.senders, self.receivers)
            if return_attention:
                attention.append(alpha)
            if all_steps:
                decoded.append(self.decode(h))
        out = torch.stack(decoded) if all_steps else self.decode(h)
        return (out, attention) if return_attention else out

    def extra_repr(self) -> str:
        return (f"grid_n={self.grid_n}, V={self.template.shape[0]}, E={self.senders.numel()}, "
                f"feature_dim={self.feature_dim}, latent={self.latent}, edge_latent={self.edge_latent}, "
                f"steps={self.steps}, mlp_layers={self.mlp_layers}, node_feature_dim={self.node_feature_dim}, "
                f"resample_every={self.resample_every}")
