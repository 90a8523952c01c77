"""Geometry both packages share, numpy only: the template grid and its symmetries (`grid`) and the pinhole
camera model (`camera`).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"TemplateGraph": "estimator.geometry.grid", "CameraModel": "estimator.geometry.camera"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
