"""The task registry: the one place that lists the cloth tasks and what the tooling needs to know of each.

`register_task` registers a `TaskSpec` with gymnasium and adds it to `TASKS`; everything that iterates over
the tasks reads `TASKS` (``gymnasium.make``, ``clothlift rollout``, ``clothlift bench env``, the comparison and
picture examples, the layout test). Importing this module loads neither MuJoCo nor torch: entry points and
scripted policies are ``"module:attribute"`` strings (or the objects themselves) resolved when first used.

A new task is one module: its `cloth_env.envs.base.ClothEnv` subclass and one call ::

    register_task(TaskSpec(id="MyTask-v0", entry_point=MyTaskEnv, name="mytask", action_modes=("pick_place",),
                           scripted_policy=MyScriptedPolicy, score="my score"))

after which ``gymnasium.make("MyTask-v0")``, ``clothlift rollout --env MyTask-v0`` (in the process that imported
the module) and the benches know it. The built-in tasks are registered at the bottom of this module.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gymnasium.envs.registration import register, registry

from cloth_env.envs.observations import DEFAULT_OBS_MODE, OBS_MODES

EntryPoint = str | Callable[..., Any]


@dataclass(frozen=True)
class TaskSpec:
    """What the tooling needs to know of a cloth task.

    Attributes:
        id: the gymnasium id, e.g. ``"ClothLift-v0"``.
        entry_point: the environment class (a `ClothEnv` subclass), or ``"module:Class"``.
        name: a short name (``"lift"``): the prefix of the task's bench keys and result files.
        action_modes: the action mode names the task takes (`cloth_env.envs.actions.ACTION_MODES`); the first is
            its default.
        scripted_policy: the task's scripted policy, a class (or ``"module:Class"``) built as ``cls(env)``,
            reading the mesh in the observation; None: the task has none.
        score: what ``info["score"]`` measures, in words (``"lifted fraction"``), for tables.
        obs_mode: the default observation mode (`cloth_env.envs.observations.OBS_MODES`).
        eval_set: the shipped evaluation set ``start_states="eval"`` reads
            (`cloth_env.envs.start_states.EVAL_SETS`).
        bench_all_modes: ``clothlift bench env`` times every action mode in every observation mode; otherwise
            (default) the default action mode in ``bench_obs_modes``. ``bench_prefix`` starts their keys
            (``"{bench_prefix}{action_mode}_{obs_mode}_steps_per_s"``; default ``"{name}_"``).
        bench_obs_modes: the observation modes timed without ``bench_all_modes`` (the fold: also the tracked mesh).
        max_episode_steps: gymnasium's step limit (the horizon of step-wise action modes).
    """

    id: str
    entry_point: EntryPoint
    name: str
    action_modes: tuple[str, ...]
    scripted_policy: EntryPoint | None = None
    score: str = "score"
    obs_mode: str = DEFAULT_OBS_MODE
    eval_set: str = "crumpled"
    bench_all_modes: bool = False
    bench_prefix: str | None = None
    bench_obs_modes: tuple[str, ...] = ("mesh_true",)
    max_episode_steps: int = 200

    @property
    def default_action_mode(self) -> str:
        return self.action_modes[0]

    @property
    def bench_modes(self) -> tuple[tuple[str, str], ...]:
        """The ``(action_mode, obs_mode)`` pairs ``clothlift bench env`` times (see ``bench_all_modes``)."""
        if self.bench_all_modes:
            return tuple((a, o) for a in self.action_modes for o in OBS_MODES)
        return tuple((self.default_action_mode, o) for o in self.bench_obs_modes)

    @property
    def bench_key_prefix(self) -> str:
        return f"{self.name}_" if self.bench_prefix is None else self.bench_prefix

    def env_class(self) -> type:
        """The environment class (imports its module)."""
        return _resolve(self.entry_point)

    def make_scripted_policy(self, env: Any) -> Any:
        """The task's scripted policy for ``env``; ValueError when the task has none."""
        if self.scripted_policy is None:
            raise ValueError(f"{self.id} has no scripted policy")
        return _resolve(self.scripted_policy)(env)


TASKS: dict[str, TaskSpec] = {}
"""Every registered task by id, in registration order."""


def _resolve(target: EntryPoint) -> Any:
    if not isinstance(target, str):
        return target
    module, _, attribute = target.partition(":")
    return getattr(importlib.import_module(module), attribute)


def _qualified(target: EntryPoint) -> str:
    return target if isinstance(target, str) else f"{target.__module__}:{target.__qualname__}"


def register_task(spec: TaskSpec) -> TaskSpec:
    """Add ``spec`` to `TASKS` and register its id with gymnasium; returns it.

    Registering the same id again replaces the task (as a reloaded module does); ValueError when the id is
    taken by an environment that is not a registered cloth task, or the spec lists no action mode.
    """
    if not spec.action_modes:
        raise ValueError(f"task {spec.id} lists no action mode")
    if spec.id in registry and spec.id not in TASKS:
        raise ValueError(f"{spec.id} is already registered with gymnasium by another package")
    registry.pop(spec.id, None)  # re-registering replaces the task (gymnasium would warn)
    TASKS[spec.id] = spec
    register(id=spec.id, entry_point=spec.entry_point, max_episode_steps=spec.max_episode_steps)
    return spec


def unregister_task(env_id: str) -> None:
    """Remove the task ``env_id`` from `TASKS` and from gymnasium's registry (a no-op if it is not there)."""
    if TASKS.pop(env_id, None) is not None:
        registry.pop(env_id, None)


def task_ids() -> tuple[str, ...]:
    """The ids of every registered task."""
    return tuple(TASKS)


def task_spec(env_id: str) -> TaskSpec:
    """The registered task ``env_id``; ValueError naming the registered ids otherwise."""
    if env_id not in TASKS:
        raise ValueError(f"unknown cloth task {env_id!r}; registered tasks are {task_ids()}")
    return TASKS[env_id]


def spec_of_class(cls: type) -> TaskSpec | None:
    """The registered task whose entry point is ``cls`` (or a class it derives from), or None."""
    names = {f"{c.__module__}:{c.__qualname__}" for c in cls.__mro__}
    exact = f"{cls.__module__}:{cls.__qualname__}"
    matches = [s for s in TASKS.values() if _qualified(s.entry_point) in names]
    return next((s for s in matches if _qualified(s.entry_point) == exact), matches[0] if matches else None)


register_task(TaskSpec(
    id="ClothLift-v0", entry_point="cloth_env.envs.cloth_lift:ClothLiftEnv", name="lift",
    action_modes=("pick_lift", "picker"), scripted_policy="cloth_env.envs.policies:EstimatedCentrePolicy",
    score="lifted fraction", bench_all_modes=True, bench_prefix=""))
register_task(TaskSpec(
    id="ClothFlatten-v0", entry_point="cloth_env.envs.cloth_flatten:ClothFlattenEnv", name="flatten",
    action_modes=("pick_place", "picker"), scripted_policy="cloth_env.envs.policies:FlattenPolicy",
    score="coverage"))
register_task(TaskSpec(
    id="ClothFold-v0", entry_point="cloth_env.envs.cloth_fold:ClothFoldEnv", name="fold",
    action_modes=("dual_pick_place", "pick_place", "picker"), scripted_policy="cloth_env.envs.policies:FoldPolicy",
    score="fold score", eval_set="flat", bench_obs_modes=("mesh_true", "mesh_tracked")))
