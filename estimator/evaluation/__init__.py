"""Scoring an estimator: error `metrics`, `evaluate` on a dataset split (clean and occluded), the thesis'
`figures` and the `plotting` helpers they share.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"evaluate": "estimator.evaluation.evaluate", "format_table": "estimator.evaluation.evaluate"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
