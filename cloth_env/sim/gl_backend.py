"""Choose MuJoCo's headless OpenGL backend before ``mujoco`` is imported.

MuJoCo reads ``MUJOCO_GL`` once, at import. With no display the default (glfw) cannot render, so when
the variable is unset we probe ``egl`` (Mesa's software EGL works without a GPU) in a subprocess, fall
back to ``osmesa``, and fail with a message naming the Debian packages to install. The choice is written
to ``os.environ`` so that worker processes inherit it without probing again.
"""

from __future__ import annotations

import os
import subprocess
import sys

BACKENDS = ("egl", "osmesa")
DEBIAN_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libosmesa6"
_PROBE = ("import mujoco\n"
          "ctx = mujoco.GLContext(16, 16)\n"
          "ctx.make_current()\n"
          "ctx.free()\n")


class RenderBackendError(RuntimeError):
    """No headless OpenGL backend could be started."""


def _probe(backend: str) -> str | None:
    """Return None when ``backend`` can create a GL context, else the error text."""
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                                timeout=60)
    except subprocess.TimeoutExpired:
        return "timed out"
    if result.returncode == 0:
        return None
    lines = (result.stderr or result.stdout).strip().splitlines()
    return lines[-1] if lines else f"exit code {result.returncode}"


def ensure_gl_backend() -> str:
    """Make sure ``MUJOCO_GL`` names a working headless backend; return its name.

    A value the user set is respected (and not probed). Raises `RenderBackendError` when neither
    backend works.
    """
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        if chosen in BACKENDS:
            os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
        return chosen
    if "mujoco" in sys.modules:
        return ""  # too late to choose: MuJoCo already picked its backend
    errors = {}
    for backend in BACKENDS:
        error = _probe(backend)
        if error is None:
            os.environ["MUJOCO_GL"] = backend
            os.environ["PYOPENGL_PLATFORM"] = backend
            return backend
        errors[backend] = error
    details = "; ".join(f"{b}: {e}" for b, e in errors.items())
    raise RenderBackendError(
        f"no headless OpenGL backend works ({details}). Install Mesa's software renderers with "
        f"`apt-get install -y {DEBIAN_PACKAGES}`, or set MUJOCO_GL to a backend that works here.")
