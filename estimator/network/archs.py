"""The estimator's architectures by name: the one list of them and what each can do, in a module that imports
neither torch nor MuJoCo.

`HEADS` maps each name to a `HeadSpec`: the import path of the head class that implements it
(`estimator.network.heads.Head`, like stable-baselines3's ``policy_aliases``) and its capabilities as data, so
that reading them (the CLI's ``--arch`` choices, `ModelConfig` and `TrainConfig` validation, the benchmark, the
figures, the research scripts) loads no torch, and `head_class` imports the one class asked for. Adding an
architecture is a `Head` subclass and one entry here. `RESNET_LAYOUTS` names the encoder's depths.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from estimator.network.heads import Head


@dataclass(frozen=True)
class HeadSpec:
    """One architecture's head: where its class is and what it can do."""

    path: str
    """``"module:class"`` of its `estimator.network.heads.Head` subclass."""
    display_name: str
    """How figures and messages name it, e.g. ``"GAT"``."""
    node_features: bool = False
    """Whether it takes pixel-aligned node features (`ModelConfig.pixel_features`, a sampler in ``forward``)."""
    message_passing: bool = False
    """Whether it refines the mesh in message-passing updates, decoding after each (``all_steps``) with attention
    weights (``return_attention``)."""


HEADS: dict[str, HeadSpec] = {
    "gat": HeadSpec("estimator.network.gat:TemplateGAT", "GAT", node_features=True, message_passing=True),
    "mlp": HeadSpec("estimator.network.baseline:MLPHead", "MLP"),
}
"""Architecture name -> its head: the template-mesh GAT and the MLP baseline."""
ARCHS: tuple[str, ...] = tuple(HEADS)
"""The architecture names, in `HEADS` order."""
DEFAULT_ARCH: str = ARCHS[0]
"""The architecture of a config that names none (the shipped GAT)."""
RESNET_LAYOUTS: dict[int, tuple[str, tuple[int, ...]]] = {
    18: ("basic", (2, 2, 2, 2)), 34: ("basic", (3, 4, 6, 3)), 50: ("bottleneck", (3, 4, 6, 3))}
"""ResNet depth -> its block kind and the blocks of each of its four stages (He et al. 2016)."""


def head_spec(arch: str) -> HeadSpec:
    """The `HeadSpec` of architecture ``arch``; a ValueError names the valid ones."""
    if arch not in HEADS:
        raise ValueError(f"unknown arch {arch!r}; valid archs are {ARCHS}")
    return HEADS[arch]


def head_class(arch: str) -> type[Head]:
    """The head class of architecture ``arch`` (imported on first use); a ValueError names the valid ones."""
    module, name = head_spec(arch).path.split(":")
    head: type[Head] = getattr(importlib.import_module(module), name)
    return head


def with_arch_key(options: dict[str, Any]) -> dict[str, Any]:
    """Saved training options (a `TrainConfig.to_dict`: ``train_config.json``, ``train_state.pt``, a checkpoint's
    ``training.train_config``) with the architecture under ``"arch"``; options saved before the rename have it
    under ``"model"``. Returns ``options`` itself when there is nothing to rename."""
    if "model" not in options or "arch" in options:
        return options
    return {("arch" if key == "model" else key): value for key, value in options.items()}
