"""A trained checkpoint as a depth image -> cloth mesh function: `ClothStateEstimator` (`state_estimator`),
the depth-input contract (`depth_input`) and the optional fit of the mesh to the depth (`refine`).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"ClothStateEstimator": "estimator.inference.state_estimator", "DEFAULT_CHECKPOINT": "estimator.inference.state_estimator", "predict_batched": "estimator.inference.state_estimator"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
