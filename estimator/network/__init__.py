"""The estimator network: its configuration and presets (`config`), the ResNet `encoder`, the template-mesh
`gat`, the MLP `baseline`, the assembled `model`, and its on-disk `checkpoint` format.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"ModelConfig": "estimator.network.config", "preset_config": "estimator.network.config", "EstimatorModel": "estimator.network.model", "build_model": "estimator.network.model", "CheckpointError": "estimator.network.checkpoint", "load_checkpoint": "estimator.network.checkpoint", "save_checkpoint": "estimator.network.checkpoint"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
