"""The simulated scene: its configuration (`config`), the MJCF model (`scene`), the MuJoCo flex cloth
simulator (`simulator`), the headless depth camera (`camera`) and the OpenGL backend choice (`gl_backend`).

Importing this package is cheap; MuJoCo loads when a simulator or camera is first used.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"ClothSim": "cloth_env.sim.simulator", "DepthCamera": "cloth_env.sim.camera", "ClothConfig": "cloth_env.sim.config", "CameraConfig": "cloth_env.sim.config", "SceneConfig": "cloth_env.sim.config", "scene_preset": "cloth_env.sim.config"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
