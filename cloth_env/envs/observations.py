"""Observation modes of the cloth tasks: what the flat observation vector holds before the gripper state.

One class a mode, chosen by name (``obs_mode=``) from `OBSERVATION_MODES`: it says what it observes (`observe`),
its part of the observation space (`size`, `bounds`) and how to read it back (`split`). `ObservationLayout`
puts a mode's part, the gripper state and the task's goal into one vector. Importing this module loads
neither MuJoCo nor torch (the CLI's choices read `OBS_MODES`).

- `MeshTrue` (``"mesh_true"``): the simulator's vertices (privileged);
- `MeshEstimated` (``"mesh_estimated"``): the estimator's mesh from the rendered depth image;
- `MeshTracked` (``"mesh_tracked"``): the previous estimate carried through the last pick-and-place and fitted
  to the new image (the image's own estimate when the track is lost);
- `Depth` (``"depth"``): the rendered depth image, scaled to the seen surface's height above the table.

A new mode is one subclass here and one entry of `OBSERVATION_MODES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

POSITION_LOW = np.array([-1.0, -1.0, -0.1], dtype=np.float32)
"""Lower bound (m) of every position in an observation (vertices and gripper); values are clipped to it."""
POSITION_HIGH = np.array([1.0, 1.0, 1.0], dtype=np.float32)
"""Upper bound (m) of every position in an observation."""
GRIPPER_DIM = 4
"""Gripper state entries: x, y, z (m) and holding (1.0 when the gripper holds cloth, else 0.0)."""


class ObservationMode:
    """Base of the observation modes: the part of the observation before the gripper state.

    Subclasses set ``name``, ``key`` (the name `split` gives the part), ``mesh`` (whether the part is the
    ``(V, 3)`` mesh, which the scripted policies read) and ``estimator`` (whether the environment needs the
    estimator), and define `size`, `bounds` and `observe`.
    """

    name: ClassVar[str] = ""
    key: ClassVar[str] = ""
    mesh: ClassVar[bool] = False
    estimator: ClassVar[bool] = False

    def __init__(self, num_vertices: int, image_size: tuple[int, int]):
        self.num_vertices, self.image_size = int(num_vertices), (int(image_size[0]), int(image_size[1]))

    @property
    def size(self) -> int:
        """Entries of the part."""
        raise NotImplementedError

    @property
    def shape(self) -> tuple[int, ...]:
        """The part's shape as `split` returns it (after the leading batch dimensions)."""
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` float32 vectors ``(size,)`` of the part."""
        raise NotImplementedError

    def observe(self, env: Any) -> np.ndarray:
        """The part of the current state of ``env`` (a `cloth_env.envs.base.ClothEnv`), float32."""
        raise NotImplementedError

    def info(self) -> dict[str, Any]:
        """Entries of ``info`` about the last `observe` (none by default)."""
        return {}


class _Mesh(ObservationMode):
    key, mesh = "mesh", True

    @property
    def size(self) -> int:
        return 3 * self.num_vertices

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.num_vertices, 3)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.tile(POSITION_LOW, self.num_vertices), np.tile(POSITION_HIGH, self.num_vertices)


class MeshTrue(_Mesh):
    """``(V, 3)`` world-frame vertex positions (m) from the simulator, clipped to the position bounds."""

    name = "mesh_true"

    def observe(self, env: Any) -> np.ndarray:
        return np.clip(env.sim.vertices(), POSITION_LOW, POSITION_HIGH)


class MeshEstimated(_Mesh):
    """``(V, 3)`` world-frame vertex positions (m) the estimator predicts from the observation depth image
    (`cloth_env.envs.base.ClothEnv.observed_depth`), clipped to the position bounds.

    Its confidence goes to ``info["estimate_silhouette_pct"]``: TRTM's silhouette error of the estimate against
    the cloth the depth image shows (`estimator.evaluation.metrics.silhouette_errors`, per cent; no ground
    truth needed), so a policy or a robot can tell a bad estimate (a folded cloth's wrong estimate reads 76 to
    82 %, a flat cloth's 2 to 4 %, `docs/results.md`)."""

    name, estimator = "mesh_estimated", True
    _silhouette_pct = float("nan")

    def observe(self, env: Any) -> np.ndarray:
        from clothlift.core.camera import FLAT_TABLE
        from estimator.evaluation.metrics import silhouette_errors

        depth = env.observed_depth()
        with env.timer("estimate"):
            mesh = env.estimator.predict(depth, env.sim.cloth.side)
            camera = env.estimator.camera
            self._silhouette_pct = float("nan") if camera is None else float(
                silhouette_errors(mesh[None], depth[None], [camera], np.asarray([FLAT_TABLE]))[0])
        return np.clip(mesh, POSITION_LOW, POSITION_HIGH)

    def info(self) -> dict[str, Any]:
        return {"estimate_silhouette_pct": self._silhouette_pct}


class MeshTracked(_Mesh):
    """``(V, 3)`` world-frame vertex positions (m): the estimate of the previous step carried through the last
    pick-and-place and fitted to the new depth image (`estimator.inference.state_estimator.ClothStateEstimator.
    track`), or the image's own estimate at an episode's start, after an action that is no pick-and-place, and
    when the carried mesh explains the image worse than it (the track is lost). Clipped to the position bounds.

    ``info["estimate_silhouette_pct"]`` is its silhouette error against the image (as `MeshEstimated`'s), and
    ``info["estimate_source"]`` says which estimate it is (``"carried"`` or ``"image"``)."""

    name, estimator = "mesh_tracked", True

    def __init__(self, num_vertices: int, image_size: tuple[int, int]):
        super().__init__(num_vertices, image_size)
        self._previous: np.ndarray | None = None
        self._info: dict[str, Any] = {"estimate_silhouette_pct": float("nan"), "estimate_source": "image"}

    def observe(self, env: Any) -> np.ndarray:
        from estimator.inference.tracking import Motion

        depth, motion = env.observed_depth(), env.action.motion
        previous = self._previous if env.actions_taken > 0 else None
        with env.timer("estimate"):
            step = env.estimator.track(depth, previous, None if motion is None else Motion(
                motion[0], motion[1], env.sim.cloth.grasp_radius), env.sim.cloth.side)
        self._previous = step.vertices
        self._info = {"estimate_silhouette_pct": step.silhouette_pct, "estimate_source": step.source}
        return np.clip(step.vertices, POSITION_LOW, POSITION_HIGH)

    def info(self) -> dict[str, Any]:
        return dict(self._info)


class Depth(ObservationMode):
    """``(H, W)`` height of the surface each pixel sees as a share of the camera height:
    ``clip((camera_z - depth) / camera_z, 0, 1)``, 0 for the table and for a pixel the sensor lost."""

    name, key = "depth", "depth"

    @property
    def size(self) -> int:
        return self.image_size[0] * self.image_size[1]

    @property
    def shape(self) -> tuple[int, ...]:
        return self.image_size

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(self.size, np.float32), np.ones(self.size, np.float32)

    def observe(self, env: Any) -> np.ndarray:
        camera_z, depth = env.scene.camera.position[2], env.observed_depth()
        return np.where(depth > 0, np.clip((camera_z - depth) / camera_z, 0.0, 1.0), 0.0)


OBSERVATION_MODES: dict[str, type[ObservationMode]] = {m.name: m for m in (MeshEstimated, MeshTracked, MeshTrue,
                                                                           Depth)}
"""Every observation mode by name."""
OBS_MODES = tuple(OBSERVATION_MODES)
"""The observation mode names."""
DEFAULT_OBS_MODE = "mesh_estimated"
"""The tasks' default observation mode."""


def observation_mode(name: str, num_vertices: int, image_size: tuple[int, int]) -> ObservationMode:
    """The mode called ``name``; ValueError naming the valid modes otherwise."""
    if name not in OBSERVATION_MODES:
        raise ValueError(f"unknown obs_mode {name!r}; valid modes are {OBS_MODES}")
    return OBSERVATION_MODES[name](num_vertices, image_size)


@dataclass(frozen=True)
class ObservationLayout:
    """Where each quantity sits in the flat observation vector.

    ``obs[:main_size]`` is the mode's part (`ObservationMode`): for the mesh modes ``obs[3 * i : 3 * i + 3]`` is
    vertex ``i``'s xyz (m), row-major grid order, for ``i < V``; for ``depth`` the scaled depth image row by row.
    Then the gripper state (`GRIPPER_DIM` entries). A task with a goal (a fold line) puts its ``goal_dim``
    entries, each in [-1, 1], last.
    """

    obs_mode: str
    num_vertices: int
    image_size: tuple[int, int]
    goal_dim: int = 0

    @cached_property
    def mode(self) -> ObservationMode:
        """The layout's `ObservationMode` (built once: `split` runs every policy step)."""
        return observation_mode(self.obs_mode, self.num_vertices, self.image_size)

    @property
    def main_size(self) -> int:
        """Entries before the gripper state."""
        return self.mode.size

    @property
    def size(self) -> int:
        return self.main_size + GRIPPER_DIM + self.goal_dim

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` float32 vectors of the observation space."""
        low, high = self.mode.bounds()
        g_low = np.concatenate([POSITION_LOW, [0.0], -np.ones(self.goal_dim)]).astype(np.float32)
        g_high = np.concatenate([POSITION_HIGH, [1.0], np.ones(self.goal_dim)]).astype(np.float32)
        return np.concatenate([low, g_low]), np.concatenate([high, g_high])

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of ``obs (..., size)``: ``mesh (..., V, 3)`` or ``depth (..., H, W)``; ``gripper (..., 4)``;
        ``goal (..., goal_dim)`` when the task has one."""
        obs = np.asarray(obs)
        if obs.shape[-1] != self.size:
            raise ValueError(f"observation has {obs.shape[-1]} entries; the {self.obs_mode} layout has {self.size}")
        mode, lead = self.mode, obs.shape[:-1]
        out = {"gripper": obs[..., mode.size:mode.size + GRIPPER_DIM]}
        if self.goal_dim:
            out["goal"] = obs[..., mode.size + GRIPPER_DIM:]
        out[mode.key] = obs[..., :mode.size].reshape(*lead, *mode.shape)
        return out
