"""Benchmarks of the simulation side: physics, rendering and generation (`sim`) and environment steps (`env`).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"bench_sim": "cloth_env.bench.sim", "bench_env": "cloth_env.bench.env"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
