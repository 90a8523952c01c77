"""`DepthCamera`: metric depth (and RGB) of the scene from MuJoCo's offscreen renderer, headless."""

from __future__ import annotations

from typing import Any

import numpy as np

from cloth_env.config import CameraConfig
from cloth_env.gl_backend import DEBIAN_PACKAGES, RenderBackendError
from cloth_env.scene import mujoco
from estimator.projection import backproject, project

__all__ = ["DepthCamera", "backproject", "describe_camera", "in_view", "project"]


class DepthCamera:
    """The top-down pinhole camera ``depth`` of the scene, rendered offscreen.

    Pixel convention: pixel ``(v, u)`` (row, column) has its centre at image coordinates
    ``(u + 0.5, v + 0.5)``; the camera looks along world -z with its x axis along world +x and its
    y axis along world +y, so image columns grow with world x and image rows grow towards world -y.
    Depth is float32 metres along the optical axis (planar depth, not ray length); a pixel that sees
    nothing holds ``config.zfar``.

    Args:
        model: the compiled scene (see `cloth_env.scene.build_model`).
        config: resolution, field of view, pose; must match the camera the model was built with.
    """

    def __init__(self, model: mujoco.MjModel, config: CameraConfig):
        self.config = config
        self._camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "depth")
        if self._camera_id < 0:
            raise ValueError("the model has no camera named 'depth'; build it with cloth_env.scene.build_model")
        try:
            self._renderer = mujoco.Renderer(model, height=config.height, width=config.width)
        except Exception as err:  # MuJoCo raises several types for a missing GL platform
            raise RenderBackendError(
                f"MuJoCo could not open an offscreen OpenGL context ({type(err).__name__}: {err}). Install "
                f"Mesa's software renderers with `apt-get install -y {DEBIAN_PACKAGES}` and use "
                "MUJOCO_GL=egl (default) or MUJOCO_GL=osmesa. If `mujoco` was imported before `cloth_env`, "
                "MUJOCO_GL was read before clothlift could choose it: set it in the environment or import "
                "cloth_env.scene first.") from err
        self._options = mujoco.MjvOption()
        self._description = describe_camera(config)
        d = self._description
        self.intrinsics = np.array([[d["fx"], 0.0, d["cx"]], [0.0, d["fy"], d["cy"]], [0, 0, 1]])
        self.position = np.asarray(d["pos"], dtype=np.float64)
        self.world_from_camera = np.asarray(d["world_from_camera"])

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """Depth image ``(H, W)`` float32 metres of the current state of ``data``."""
        self._renderer.enable_depth_rendering()
        self._renderer.update_scene(data, camera=self._camera_id, scene_option=self._options)
        depth = self._renderer.render()
        self._renderer.disable_depth_rendering()
        return np.minimum(depth, np.float32(self.config.zfar))

    def render_rgb(self, data: mujoco.MjData) -> np.ndarray:
        """Colour image ``(H, W, 3)`` uint8 from the same camera."""
        self._renderer.update_scene(data, camera=self._camera_id, scene_option=self._options)
        return self._renderer.render().copy()

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """World-frame points ``(H * W, 3)`` metres of a depth image ``(H, W)``, row-major pixel order."""
        return backproject(depth, self.describe())

    def describe(self) -> dict[str, Any]:
        """Intrinsics and pose as plain JSON types (stored in dataset manifests); see `describe_camera`."""
        return dict(self._description)

    def close(self) -> None:
        self._renderer.close()


def describe_camera(config: CameraConfig) -> dict[str, Any]:
    """Intrinsics and pose of the scene's depth camera for ``config``, as plain JSON types.

    ``world_from_camera``'s columns are the optical-frame axes in world coordinates: x right (+x world),
    y down in the image (-y world), z forward along the view direction (-z world).
    """
    focal = 0.5 * config.height / float(np.tan(np.deg2rad(config.fovy_deg) / 2))
    return {"width": config.width, "height": config.height, "fx": focal, "fy": focal, "cx": config.width / 2,
            "cy": config.height / 2, "fovy_deg": config.fovy_deg, "pos": [float(v) for v in config.position],
            "world_from_camera": [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            "znear": config.znear, "far": config.zfar}


def in_view(points: np.ndarray, camera: dict[str, Any], margin_px: float = 1.0) -> bool:
    """Whether every world point ``(N, 3)`` (m) projects inside the image, ``margin_px`` from its border."""
    uv = project(points, camera)
    size = np.array([camera["width"], camera["height"]], dtype=np.float64)
    return bool(np.isfinite(uv).all() and (uv >= margin_px).all() and (uv <= size - margin_px).all())
