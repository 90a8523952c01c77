"""`Head`: what every estimator head is, the part of the network after the ResNet encoder.

A head maps the global image feature ``f`` ``(B, F)`` (and, if it has nodes, pixel-aligned features sampled
where its vertices project) to the mesh, ``(B, V, 3)`` metres. What differs between the architectures is data:
each is registered by name in `estimator.network.archs.HEADS` with its capabilities (`HeadSpec`: display name,
node features, message passing), which the model (`EstimatorModel.spec`), inference, figures and benchmark read
instead of testing its name; the class builds itself from a config (`from_config`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch
from torch import nn

if TYPE_CHECKING:
    from clothlift.core.grid import TemplateGraph
    from estimator.network.config import ModelConfig

Sampler = Callable[[torch.Tensor], torch.Tensor]
"""Pixel-aligned image features at points: ``(B, V, 3)`` metres -> ``(B, V, C)``."""


class Head(nn.Module):
    """Base class of the heads: image feature ``(B, F)`` -> vertices ``(B, V, 3)`` metres, world frame (the
    window's with framing ``"cloth"``), row-major template order."""

    @classmethod
    def from_config(cls, config: ModelConfig, template: TemplateGraph, feature_dim: int,
                    node_feature_dim: int = 0) -> Head:
        """The head of ``config``'s architecture on ``template``, for image features of ``feature_dim`` and
        sampled node features of ``node_feature_dim`` channels (0: none)."""
        raise NotImplementedError

    def forward(self, features: torch.Tensor, sampler: Sampler | None = None, all_steps: bool = False,
                return_attention: bool = False) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        """``(B, V, 3)`` metres from ``features`` ``(B, F)``; with ``all_steps`` ``(L + 1, B, V, 3)`` and with
        ``return_attention`` also the ``L`` attention tensors ``(B, E)`` (`HeadSpec.message_passing` heads only)."""
        raise NotImplementedError
