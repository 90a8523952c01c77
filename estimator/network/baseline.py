"""The thesis' baseline (Fig. 4.2): the image feature through an MLP straight to all ``V * 3`` coordinates."""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import torch
from torch import nn

from clothlift.core.grid import TemplateGraph
from estimator.network.heads import Head, Sampler

if TYPE_CHECKING:
    from estimator.network.config import ModelConfig


class MLPHead(Head):
    """MLP from the global image feature to the whole mesh, with no graph (arch ``"mlp"``).

    Like `TemplateGAT` it predicts offsets from the flat template in units of ``side / 2``, so the two
    heads differ only in how they map the feature to vertices.

    Args:
        template: the template graph (only its vertices are used).
        feature_dim: size of the image feature.
        hidden: widths of the hidden layers.

    Shapes:
        features: ``(B, feature_dim)``; output: ``(B, V, 3)`` vertex positions in metres.
    """

    template: torch.Tensor
    """``(V, 3)`` template vertices, metres (a buffer)."""

    def __init__(self, template: TemplateGraph, feature_dim: int, hidden: tuple[int, ...] = (1024, 1024)):
        super().__init__()
        self.grid_n, self.feature_dim, self.hidden = template.grid_n, feature_dim, tuple(hidden)
        self.scale = template.side / 2
        self.register_buffer("template", torch.from_numpy(template.vertices), persistent=False)
        widths = [feature_dim, *self.hidden, 3 * template.num_vertices]
        mods: list[nn.Module] = []
        for k in range(len(widths) - 1):
            mods.append(nn.Linear(widths[k], widths[k + 1]))
            if k < len(widths) - 2:
                mods.append(nn.ReLU())
        self.mlp = nn.Sequential(*mods)
        last = cast(nn.Linear, self.mlp[-1])
        nn.init.zeros_(last.weight)  # start from the flat template, like the GAT
        nn.init.zeros_(last.bias)

    @classmethod
    def from_config(cls, config: ModelConfig, template: TemplateGraph, feature_dim: int,
                    node_feature_dim: int = 0) -> MLPHead:
        """The MLP of ``config``: hidden widths ``mlp_hidden`` (it has no nodes: ``node_feature_dim`` must be 0)."""
        if node_feature_dim:
            raise ValueError("the MLP baseline has no nodes to take pixel-aligned features")
        return cls(template, feature_dim, config.mlp_hidden)

    def forward(self, features: torch.Tensor, sampler: Sampler | None = None, all_steps: bool = False,
                return_attention: bool = False) -> torch.Tensor:
        """``(B, V, 3)`` metres from ``features`` ``(B, feature_dim)``; it has no nodes or updates, so
        ``sampler``, ``all_steps`` and ``return_attention`` raise a ValueError."""
        if sampler is not None or all_steps or return_attention:
            raise ValueError("all_steps, return_attention and pixel-aligned features need a message-passing head "
                             "(a GAT model); this one is the MLP baseline")
        if features.ndim != 2 or features.shape[1] != self.feature_dim:
            raise ValueError(f"features must have shape (B, {self.feature_dim}), got {tuple(features.shape)}")
        offsets = self.mlp(features).view(features.shape[0], -1, 3)
        return self.template + self.scale * offsets

    def extra_repr(self) -> str:
        return f"grid_n={self.grid_n}, feature_dim={self.feature_dim}, hidden={self.hidden}"
