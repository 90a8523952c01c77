"""Data production: the random pick-lift-drag-release `generator`, collection of environment rollouts
(`collect`), the process pool both run on (`shard_pool`), dataset `stats` and sample `figures`.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"GeneratorConfig": "cloth_env.data.generator", "generate_dataset": "cloth_env.data.generator"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
