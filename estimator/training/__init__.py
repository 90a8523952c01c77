"""Training an estimator: the loop (`train`) and the run directory it resumes from (`run_dir`).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"TrainConfig": "estimator.training.train", "train": "estimator.training.train"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
