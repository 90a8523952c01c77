"""`ClothEnv`: the shared core of the cloth tasks (simulator, camera, observations, estimator, start states,
rendering, the step loop and its input checks).

A task is one small subclass (``cloth_lift``, ``cloth_flatten``, ``cloth_fold``): it picks an
`cloth_env.envs.actions.ActionMode` (how an action moves the grippers) and defines its score, success, reward
terms and extra info (the hooks `score`, `is_success`, `rewards`, `task_info`, `reset_task`, `goal`). The core
owns:

- the physics (`cloth_env.sim.simulator.ClothSim`, ``self.sim``) and the start states (`start_states`);
- the top-down `cloth_env.sim.camera.DepthCamera` that renders the depth image observations (created on first
  use, so ``mesh_true`` environments never open a GL context unless they render);
- the `EstimatorAdapter` for ``mesh_estimated`` (checked at construction, weights loaded on first use);
- the observation vector (see `ObservationLayout`) and ``render()`` (``rgb_array`` / ``depth_array``);
- `step`: check the action, run it, score the new state, sum the reward terms, end the episode on success or
  after ``max_actions``, and turn a numerically unstable simulation into a truncation.

Observations are one flat float32 ``Box`` (not a ``Dict``): every SB3 algorithm takes it with ``MlpPolicy``
as it is, ``VecNormalize`` and frame stacking work on it, and SB3's checker accepts it without warnings
(it warns on a ``(V, 3)`` or a float image entry of a ``Dict``). The index table is in each task's
docstring; `ObservationLayout.split` turns a vector (or a batch of them) back into named ``(V, 3)`` /
``(H, W)`` arrays.
"""

from __future__ import annotations

import os
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any, cast

import gymnasium as gym
import numpy as np

from cloth_env.data.generator import GeneratorConfig, generator_from_dict
from cloth_env.envs.actions import ActionMode
from cloth_env.envs.estimator_adapter import EstimatorAdapter
from cloth_env.envs.observations import (
    DEFAULT_OBS_MODE,
    POSITION_HIGH,
    POSITION_LOW,
    ObservationLayout,
    observation_mode,
)
from cloth_env.envs.start_states import EVAL_SETS, StartStateSource
from cloth_env.sim.camera import DepthCamera, camera_model
from cloth_env.sim.config import ClothConfig, SceneConfig, scene_from_dict
from cloth_env.sim.material import (
    SIDE_RANGE,
    Material,
    MaterialRanges,
    check_side,
    material_of,
    material_ranges,
    parse_side_range,
    size_scale,
)
from cloth_env.sim.simulator import ClothSim, SimulationUnstableError
from cloth_env.tasks import TaskSpec, spec_of_class
from clothlift.core.sensor import DepthModel
from clothlift.core.sensor import depth_model as make_depth_model

MaterialOption = str | dict[str, Any] | Material | MaterialRanges | None
SideOption = float | str | tuple[float, float] | None
SIMS_KEPT = 4
"""Simulators of drawn cloths an environment keeps for later episodes."""
RENDER_MODES = ("rgb_array", "depth_array")
RESET_OPTIONS = ("start_index", "start_state", "yaw")


class ClothEnv(gym.Env):
    """The core of the cloth tasks; see the module docstring.

    A task subclass builds its `ActionMode` and passes it with the ``max_actions`` an episode may take (None: no
    limit but the registration's ``max_episode_steps``), the size of its goal (``goal_dim`` observation entries)
    and the options below, which every task takes as keywords (``gymnasium.make(id, **kwargs)``); a misspelled
    option raises ``TypeError`` naming it.

    ## Arguments
    | Parameter           | Type            | Default           | Description                                        |
    |---------------------|-----------------|-------------------|----------------------------------------------------|
    | ``obs_mode``        | str or None     | the task's        | `cloth_env.envs.observations.OBS_MODES`; None: the |
    |                     |                 | ("mesh_estimated")| task's default (`cloth_env.tasks.TaskSpec`)        |
    | ``render_mode``     | str or None     | None              | "rgb_array" or "depth_array"                       |
    | ``checkpoint``      | path or None    | None              | estimator checkpoint; None: the shipped GAT        |
    | ``scene``           | SceneConfig     | None (defaults)   | cloth, physics and camera (or its asdict form)     |
    | ``start_states``    | str or path     | "cache"           | "cache", "generate", "flat", "eval", a dataset dir |
    |                     |                 |                   | or .npy/.npz (`cloth_env.envs.start_states`)       |
    | ``start_pool_size`` | int             | 200               | states in the "cache" pool                         |
    | ``start_pool_seed`` | int             | 0                 | seed of the "cache" pool                           |
    | ``start_yaw``       | bool            | True              | random yaw of the start state                      |
    | ``start_generator`` | GeneratorConfig | None (defaults)   | generator of the start states (its scene ignored)  |
    | ``render_width``    | int             | 256               | ``render()`` image width (pixels)                  |
    | ``render_height``   | int             | 256               | ``render()`` image height (pixels)                 |
    | ``torch_threads``   | int or None     | 1                 | torch threads of the estimator (process-wide)      |
    | ``depth_fit``       | bool            | True              | ``mesh_estimated``: fit the estimate to the depth  |
    |                     |                 |                   | as ``predict`` does (`estimator.inference.         |
    |                     |                 |                   | depth_fit`); False: the network's mesh alone       |
    | ``depth_model``     | str, float,     | None              | the depth sensor (`clothlift.core.sensor`): None,  |
    |                     | dict or None    |                   | "sensor" (noise growing with distance, 1 mm steps, |
    |                     |                 |                   | lost and flying pixels at edges, holes), a dict of |
    |                     |                 |                   | `SensorModel` fields, or a Gaussian std (m); drawn |
    |                     |                 |                   | from the episode's seed                            |
    | ``depth_noise_std`` | float           | 0.0               | Gaussian pixel noise (m): ``depth_model``'s        |
    |                     |                 |                   | Gaussian case, kept for its old name               |
    | ``material``        | str, dict, None | None              | the cloth's material: a name of                    |
    |                     |                 |                   | `cloth_env.sim.material.MATERIALS` ("soft",        |
    |                     |                 |                   | "stiff"), `Material` fields; "random" (or a        |
    |                     |                 |                   | `MaterialRanges`): one per start state; None: the  |
    |                     |                 |                   | scene's                                            |
    | ``cloth_side``      | float, str,     | None              | the cloth's side (m), 0.25 to 0.6; "random" (or    |
    |                     | tuple or None   |                   | ``(min, max)``): one per start state; None: the    |
    |                     |                 |                   | scene's (0.5). The task's lengths scale with it    |

    A task's lengths (its height cap, pick workspace, success gap, ...) are given for the 0.5 m cloth and
    follow ``cloth_side`` (`cloth_env.sim.material.size_scale`); `scene_of` gives a task the scene it will run.
    With a "random" material or side each start state has a cloth of its own, drawn from its seed: state ``i``
    of a "cache" pool always has the same cloth (`StartStateSource.cloth_of`), and a "generate" or "flat"
    draw takes its cloth from the episode's seed; `reset` rebuilds the simulator (``self.sim``) and the task's
    `build_action` for it, and ``info["cloth_side"]`` and ``info["bending"]`` name it. Start states from a path
    have no cloth of their own and are refused then; a ``reset`` option ``start_state`` keeps the current cloth.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}

    def __init__(self, action: ActionMode | None = None, max_actions: int | None = None, goal_dim: int = 0,
                 obs_mode: str | None = None, render_mode: str | None = None,
                 checkpoint: str | os.PathLike | None = None, scene: SceneConfig | dict | None = None,
                 start_states: str | os.PathLike = "cache", start_pool_size: int = 200, start_pool_seed: int = 0,
                 start_yaw: bool = True, start_generator: GeneratorConfig | None = None,
                 render_width: int = 256, render_height: int = 256, torch_threads: int | None = 1,
                 depth_noise_std: float = 0.0, material: MaterialOption = None, cloth_side: SideOption = None,
                 depth_model: str | float | dict[str, Any] | DepthModel | None = None,
                 depth_fit: bool = True):
        self.task = type(self).task_spec()
        """The registered task of this class (`cloth_env.tasks.TaskSpec`), or None for an unregistered one."""
        obs_mode = obs_mode or (self.task.obs_mode if self.task else DEFAULT_OBS_MODE)
        observation_mode(obs_mode, 1, (1, 1))  # a clear error for an unknown mode, before any work
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid modes are {RENDER_MODES} or None")
        if not depth_noise_std >= 0:
            raise ValueError(f"depth_noise_std must be >= 0 metres, got {depth_noise_std!r}")
        if depth_noise_std > 0 and depth_model is not None:
            raise ValueError("give depth_model or depth_noise_std (its Gaussian case), not both")
        self.obs_mode, self.render_mode = obs_mode, render_mode
        self.depth_noise_std = float(depth_noise_std)
        self.depth_model = make_depth_model(depth_model if depth_model is not None else self.depth_noise_std)
        """The sensor model of the observation depth (`clothlift.core.sensor`), or None for ideal depth."""
        if isinstance(start_generator, dict):
            start_generator = generator_from_dict({k: v for k, v in start_generator.items() if k != "scene"})
        materials, sides = cloth_draws(material, cloth_side)
        self.scene = scene_of(scene, None if materials else cast("str | dict[str, Any] | Material | None", material),
                              None if sides else cast("float | None", cloth_side))
        self.size_scale = size_scale(self.scene.cloth.side)
        """The current cloth's side over 0.5 m: the factor the task's lengths follow."""
        cloth, cam = self.scene.cloth, self.scene.camera
        self.sim = ClothSim(self.scene)
        self.layout = ObservationLayout(obs_mode, cloth.num_vertices, (cam.height, cam.width), goal_dim)
        self.observation = self.layout.mode
        """The `cloth_env.envs.observations.ObservationMode` that makes the observation's main part."""
        low, high = self.layout.bounds()
        self.observation_space: gym.spaces.Box = gym.spaces.Box(low, high, dtype=np.float32)
        self.action = action if action is not None else self.build_action(self.size_scale)
        action = self.action
        self.action_mode = action.name
        self.action_space = action.space
        self.max_actions = max_actions
        self.metadata = {**self.metadata, "render_fps": action.render_fps(cloth.timestep)}
        self.estimator = None
        if self.observation.estimator:
            for side in sides or (cloth.side,):  # a checkpoint must know every side the episodes may draw
                self.estimator = EstimatorAdapter(checkpoint, cloth.grid_n, (cam.height, cam.width), side,
                                                  torch_threads, camera_model(cam),
                                                  fit=bool(depth_fit))
        generator = replace(start_generator or GeneratorConfig(), scene=self.scene, materials=materials,
                            cloth_sides=sides)
        if isinstance(start_states, str) and start_states == "eval":
            start_states = EVAL_SETS[self.task.eval_set if self.task else "crumpled"]
        self.start_states = StartStateSource(start_states, generator, start_pool_size, start_pool_seed,
                                             cloth.num_vertices)
        self.start_yaw = bool(start_yaw)
        self.start_index = -1
        """Pool index of the current episode's start state (-1: not from a pool)."""
        self._sims = {cloth: self.sim}
        self._render_size = (int(render_height), int(render_width))
        self._camera: DepthCamera | None = None
        self._render_camera: DepthCamera | None = None
        self.timings: dict[str, float] = defaultdict(float)
        """Wall seconds spent in ``physics``, ``render`` (observation depth), ``estimate`` and ``start_state``."""
        self._actions, self._needs_reset = 0, True
        self._last_obs: np.ndarray | None = None
        self._last_task_info: dict[str, Any] = {}
        """`task_info` of the last state scored; an unstable step reports it (its own state is broken)."""

    @classmethod
    def task_spec(cls) -> TaskSpec | None:
        """The registered task whose entry point is this class (or one it derives from), or None."""
        return spec_of_class(cls)

    @classmethod
    def check_action_mode(cls, action_mode: str | None) -> str:
        """``action_mode``, or the task's default for None; ValueError if the task does not take it."""
        spec = cls.task_spec()
        if spec is None:
            if action_mode is None:
                raise ValueError(f"{cls.__name__} is not a registered task: pass its action_mode")
            return action_mode
        if action_mode is None:
            return spec.default_action_mode
        if action_mode not in spec.action_modes:
            raise ValueError(f"unknown action_mode {action_mode!r}; valid modes are {spec.action_modes}")
        return action_mode

    # ------------------------------------------------------------------ task hooks
    def score(self) -> float:
        """The task's score of the current state (``info["score"]``): a function of the state alone that writes
        nothing (dm_control's ``get_reward(physics)``), so the hooks below may be called in any order and read
        the state again themselves."""
        raise NotImplementedError

    def is_success(self, score: float) -> bool:
        """Whether the current state, of score ``score``, completes the task (the episode then terminates)."""
        raise NotImplementedError

    def rewards(self, score: float, success: bool) -> dict[str, float]:
        """The step's reward terms (``reward_*``, in ``info``); the reward is their sum."""
        raise NotImplementedError

    def task_info(self, score: float) -> dict[str, Any]:
        """The task's own ``info`` entries for a state of score ``score``."""
        return {}

    def unstable_score(self) -> float:
        """The score reported when the simulation became unstable (default: the last one)."""
        return self._last_score

    def reset_task(self) -> None:
        """Called by `reset` after the cloth is placed, before the first observation."""

    def build_action(self, scale: float) -> ActionMode:
        """The task's `ActionMode` for a cloth of ``scale`` times the 0.5 m cloth's side, its lengths scaled
        (`cloth_env.sim.material.size_scale`); the task's own lengths follow too. Called at construction when
        the task passes no action, and by `reset` when the episode's cloth has another side."""
        raise NotImplementedError(f"{type(self).__name__} passes no ActionMode and defines no build_action")

    def goal(self) -> np.ndarray:
        """``(goal_dim,)`` float32 in [-1, 1]: the episode's goal in the observation (none by default)."""
        return np.zeros(0, dtype=np.float32)

    def gripper_state(self) -> np.ndarray:
        """``(4,)``: gripper x, y, z (m) and holding (0/1), as the action mode reports it."""
        return self.action.gripper_state(self)

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Place the cloth at a start state and return the first observation.

        Args:
            seed: seeds the start-state draw and yaw (equal seeds give equal episodes).
            options: ``start_index`` (int, a pool state), ``start_state`` (``(V, 3)`` vertices, m) and
                ``yaw`` (radians about the cloth's centroid; default uniform when ``start_yaw``).
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid options are {RESET_OPTIONS}")
        with self.timer("start_state"):
            if options.get("start_state") is not None:
                vertices, self.start_index = np.asarray(options["start_state"], dtype=np.float32), -1
            elif options.get("start_index") is not None:
                self.start_index = int(options["start_index"])
                self.use_cloth(self.start_states.cloth_of(self.start_index))
                vertices = self.start_states.state(self.sim, self.start_index)
            else:
                vertices, self.start_index = self.start_states.draw(self.use_cloth, self.np_random)
            yaw = self.np_random.uniform(0.0, 2 * np.pi) if self.start_yaw else 0.0
            if options.get("yaw") is not None:
                yaw = float(options["yaw"])
            self.sim.set_state(rotate_about_centroid(vertices, yaw))
        self.action.reset(self)
        self._actions, self._needs_reset = 0, False
        self.reset_task()
        obs = self.observe()
        self._last_obs, self._last_score = obs, self.score()
        self._last_task_info = self.task_info(self._last_score)
        info = {"start_index": self.start_index, "score": self._last_score, **self._last_task_info,
                **self.observation.info()}
        if self.start_states.draws_cloth:
            info.update(cloth_side=self.sim.cloth.side, bending=self.sim.cloth.bending)
        return obs, info

    def use_cloth(self, cloth: ClothConfig) -> ClothSim:
        """Make ``cloth`` the episode's cloth (a no-op when it already is): its simulator (kept for the next
        episode that draws it), the cameras on its model and the task's lengths (`build_action`)."""
        if cloth != self.sim.cloth:
            self.close()  # the cameras render the old model
            if cloth not in self._sims:
                if len(self._sims) >= SIMS_KEPT:
                    self._sims.pop(next(iter(self._sims)))
                self._sims[cloth] = ClothSim(replace(self.scene, cloth=cloth))
            self.sim, self.scene = self._sims[cloth], replace(self.scene, cloth=cloth)
            scale = size_scale(cloth.side)
            if scale != self.size_scale:
                self.size_scale = scale
                self.action = self.build_action(scale)
        return self.sim

    @property
    def actions_taken(self) -> int:
        """Actions of the current episode so far (0 right after `reset`)."""
        return self._actions

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Run one action (see the task's Action Space); ``(obs, reward, terminated, truncated, info)``.

        Raises:
            ValueError: the action has the wrong shape or a non-finite entry (out-of-range entries are
                clipped to [-1, 1] and ``info["action_clipped"]`` says so).
            RuntimeError: the episode has ended (or never started): call `reset`.
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): the episode has not started or has ended (an unstable "
                               "simulation must be reset)")
        action, clipped = self.action.check(action)
        self._actions += 1
        try:
            with self.timer("physics"):
                vertex = self.action.apply(self, action)
            score = self.score()
            success = self.is_success(score)
            info, reward = self._info(score, success, vertex, clipped)
            with self.timer("physics"):
                self.action.finish(self, success)
        except SimulationUnstableError:
            self._needs_reset = True
            info, reward = self._info(self.unstable_score(), False, -1, clipped, unstable=True)
            assert self._last_obs is not None  # reset() set it: step() refuses to run before reset()
            return self._last_obs.copy(), reward, False, True, info
        truncated = not success and self.max_actions is not None and self._actions >= self.max_actions
        self._needs_reset = success or truncated
        obs = self.observe()
        self._last_obs, self._last_score = obs, score
        info.update(self.observation.info())
        return obs, float(reward), bool(success), bool(truncated), info

    def _info(self, score: float, success: bool, vertex: int, clipped: bool, unstable: bool = False
              ) -> tuple[dict[str, Any], float]:
        """The step's ``info`` and its reward, the sum of the task's reward terms."""
        rewards = self.rewards(score, success)
        if not unstable:
            self._last_task_info = self.task_info(score)
        info = {**self._last_task_info, "score": float(score), "is_success": bool(success), **rewards,
                "sim_unstable": unstable, "attempt": self.action.grasps, "grasped_vertex": int(vertex),
                "action_clipped": clipped}
        return info, float(sum(rewards.values()))

    def observe(self) -> np.ndarray:
        """The observation of the current state (float32, inside ``observation_space``)."""
        return self.observation_of(self.observation.observe(self))

    def observation_of(self, main: np.ndarray) -> np.ndarray:
        """The observation with ``main`` as its mode's part (the layout's ``main_size`` entries, e.g. the true
        mesh in place of the estimate) and the current gripper state and goal, float32 inside
        ``observation_space``."""
        gripper = self.gripper_state().astype(np.float32)
        gripper[:3] = np.clip(gripper[:3], POSITION_LOW, POSITION_HIGH)
        obs = np.concatenate([main.ravel(), gripper, self.goal()]).astype(np.float32)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def observed_depth(self) -> np.ndarray:
        """The observation camera's depth image ``(H, W)`` float32 metres as the sensor reports it
        (``depth_model``, drawn from the episode's seed; 0: a lost pixel): what the estimator and the ``depth``
        mode see."""
        depth = self.depth_image()
        if self.depth_model is not None:
            depth = self.depth_model.apply(depth, self.np_random)
        return depth

    def depth_image(self) -> np.ndarray:
        """The observation camera's noiseless depth image ``(H, W)`` float32 metres (what the estimator sees,
        before ``depth_noise_std``)."""
        with self.timer("render"):
            if self._camera is None:
                self._camera = DepthCamera(self.sim.model, self.scene.camera)
            return self._camera.render(self.sim.data)

    def lifted_fraction(self, threshold: float) -> float:
        """Share of vertices whose centre is more than ``threshold`` (m) above the table."""
        return float((self.sim.vertices()[:, 2] > threshold).mean())

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """``rgb_array``: ``(H, W, 3)`` uint8; ``depth_array``: ``(H, W)`` float32 metres; from the top-down
        camera at ``render_height`` x ``render_width``. None without a render mode."""
        if self.render_mode is None:
            return None
        if self._render_camera is None:
            h, w = self._render_size
            self._render_camera = DepthCamera(self.sim.model, replace(self.scene.camera, width=w, height=h))
        if self.render_mode == "rgb_array":
            return self._render_camera.render_rgb(self.sim.data)
        return self._render_camera.render(self.sim.data)

    def close(self) -> None:
        for name in ("_camera", "_render_camera"):
            camera = getattr(self, name, None)
            if camera is not None:
                camera.close()
                setattr(self, name, None)

    # ------------------------------------------------------------------ helpers
    @contextmanager
    def timer(self, key: str) -> Iterator[None]:
        """Add the wall time of the block to ``timings[key]``."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings[key] += time.perf_counter() - start


def cloth_draws(material: MaterialOption, cloth_side: SideOption
                ) -> tuple[MaterialRanges | None, tuple[float, float] | None]:
    """The ranges the episodes draw their cloth from: the material's (for ``"random"`` or a `MaterialRanges`)
    and the side's (for ``"random"``, the whole `SIDE_RANGE`, or ``(min, max)`` m); None for a fixed one."""
    materials = material_ranges(material) if material == "random" or isinstance(material, MaterialRanges) else None
    sides = None
    if isinstance(cloth_side, str):
        if cloth_side != "random":
            raise ValueError(f"cloth_side must be a side in metres, (min, max) or 'random', got {cloth_side!r}")
        sides = SIDE_RANGE
    elif isinstance(cloth_side, tuple | list):
        if len(cloth_side) != 2:
            raise ValueError(f"cloth_side as a range is (min, max) in metres, got {cloth_side!r}")
        sides = parse_side_range((float(cloth_side[0]), float(cloth_side[1])))
    return materials, sides


def scene_of(scene: SceneConfig | dict[str, Any] | None = None,
             material: str | dict[str, Any] | Material | None = None, cloth_side: float | None = None
             ) -> SceneConfig:
    """The scene an environment runs: ``scene`` (its asdict form, or None for the defaults) with its cloth made
    of ``material`` and of side ``cloth_side`` (m) where given (`cloth_env.sim.material`)."""
    if isinstance(scene, dict):
        scene = scene_from_dict(scene)
    scene = scene or SceneConfig()
    chosen = material_of(material)
    if chosen is None and cloth_side is None:
        return scene
    cloth = scene.cloth
    side = cloth.side if cloth_side is None else check_side(cloth_side)
    return replace(scene, cloth=(chosen or Material.of(cloth)).cloth(side, cloth))


def rotate_about_centroid(vertices: np.ndarray, yaw: float) -> np.ndarray:
    """``(V, 3)`` vertices turned by ``yaw`` (radians) about the vertical axis through their xy centroid."""
    if yaw == 0.0:
        return np.asarray(vertices, dtype=np.float32).copy()
    v = np.asarray(vertices, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    centre = v[:, :2].mean(axis=0)
    xy = (v[:, :2] - centre) @ np.array([[c, s], [-s, c]]) + centre
    return np.concatenate([xy, v[:, 2:]], axis=1).astype(np.float32)
