"""Gymnasium environments of clothlift: `base` (`ClothEnv`, shared by the cloth tasks), `cloth_lift`
(`ClothLiftEnv`, registered as ``ClothLift-v0``), `start_states` (start-state sources and their cache),
`estimator_adapter` and `calibrate` (the height-cap measurement).

Importing this package is cheap; the classes load MuJoCo when first used.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"ClothEnv": "cloth_env.envs.base", "ClothLiftEnv": "cloth_env.envs.cloth_lift",
            "ObservationLayout": "cloth_env.envs.base"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'cloth_env.envs' has no attribute {name!r}")
