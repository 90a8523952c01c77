"""``clothlift bench env``: steps per second of every registered task (`cloth_env.tasks.TASKS`), with the share
of step time spent in physics, rendering (the observation's depth image) and estimation: ``ClothLift-v0`` in
every action and observation mode, the other tasks in their default action mode on true meshes (keys
``flatten_pick_place_mesh_true_*``, ``fold_dual_pick_place_mesh_true_*``; `TaskSpec.bench_modes`).

Figures are for one process with one torch thread (per core), random actions, at the environment's
defaults (21x21 cloth, 128x128 depth, the default estimator architecture). ``steps_per_s`` counts step()
time only, ``steps_per_s_with_resets`` adds the resets; the shares are of steps plus resets (render and
estimate run in both). Start states come from a 4-state cache pool, generated before timing on first use.
Without the shipped estimator checkpoint, an untrained checkpoint of the default architecture stands in
(the same compute).

Then each task in ``picker`` mode on true meshes in ``AsyncVectorEnv`` and SB3's ``SubprocVecEnv`` of 1 and 2
worker processes (`bench_vector`; ``*_vector_*_scaling``: steps per second at 2 workers over 1).

``clothlift bench env --random-steps 1000`` runs the 1,000-random-step check of every mode instead
(`random_steps_check`): it counts observations that are non-finite or outside the observation space (must be 0).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any, cast

import numpy as np

from cloth_env.envs.observations import OBS_MODES, observation_mode
from cloth_env.tasks import TASKS, TaskSpec

BENCH_STEPS = {"pick_lift": (3, 8), "picker": (20, 60)}
"""Timed steps ``(quick, full)`` of an action mode; the other modes take ``(2, 6)`` (a step is seconds long)."""


def _checkpoint(tmp: Path) -> tuple[str | None, str]:
    from estimator.inference.state_estimator import DEFAULT_CHECKPOINT

    if DEFAULT_CHECKPOINT.is_file():
        return None, f"shipped {DEFAULT_CHECKPOINT.name}"
    from estimator.network.checkpoint import save_checkpoint
    from estimator.network.config import preset_config
    from estimator.network.model import build_model

    weights = save_checkpoint(tmp / "untrained", build_model(preset_config("default", cloth_z0=0.004)))
    return str(weights), "untrained default preset (the shipped checkpoint is missing; same compute)"


def bench_mode(action_mode: str, obs_mode: str, steps: int, seed: int = 0, env_id: str = "ClothLift-v0",
               **env_kwargs: Any) -> dict[str, float]:
    """Time ``steps`` random steps of one mode of ``env_id``; steps/s and the physics / render / estimate shares."""
    import gymnasium as gym

    import cloth_env  # noqa: F401
    from cloth_env.envs.base import ClothEnv

    env = cast(ClothEnv, gym.make(env_id, obs_mode=obs_mode, action_mode=action_mode, **env_kwargs).unwrapped)
    for index in range(min(4, env.start_states.pool_size or 0)):
        env.reset(options={"start_index": index})  # warm-up: fills the start-state cache, opens GL, loads torch
    env.action_space.seed(seed)
    env.reset(seed=seed)
    env.timings.clear()
    step_time = reset_time = 0.0
    resets = done_steps = 0
    while done_steps < steps:
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        step_time += time.perf_counter() - start
        done_steps += 1
        if terminated or truncated:
            start = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - start
            resets += 1
    t = dict(env.timings)
    env.close()
    total = step_time + reset_time  # render and estimate also run in reset(); shares are of this total
    return {"steps_per_s": done_steps / step_time, "steps_per_s_with_resets": done_steps / total,
            "step_s": step_time / done_steps, "physics_share": t.get("physics", 0.0) / total,
            "render_share": t.get("render", 0.0) / total, "estimate_share": t.get("estimate", 0.0) / total,
            "reset_s": reset_time / max(1, resets), "steps": done_steps}


def bench_task(spec: TaskSpec, quick: bool = False, checkpoint: str | None = None,
               **env_kwargs: Any) -> dict[str, Any]:
    """The bench figures of one registered task (`TaskSpec.bench_modes`), keyed
    ``{bench_key_prefix}{action_mode}_{obs_mode}_{figure}``; ``env_kwargs`` go to ``gymnasium.make``."""
    result: dict[str, Any] = {}
    for action_mode, obs_mode in spec.bench_modes:
        steps = BENCH_STEPS.get(action_mode, (2, 6))[0 if quick else 1]
        kwargs: dict[str, Any] = {"start_pool_size": 4, **env_kwargs}
        if observation_mode(obs_mode, 1, (1, 1)).estimator:
            kwargs["checkpoint"] = checkpoint
        figures = bench_mode(action_mode, obs_mode, steps, env_id=spec.id, **kwargs)
        for key, value in figures.items():
            result[f"{spec.bench_key_prefix}{action_mode}_{obs_mode}_{key}"] = (round(value, 4)
                                                                               if isinstance(value, float) else value)
    return result


def bench_vector(spec: TaskSpec, steps: int, workers: tuple[int, ...] = (1, 2), seed: int = 0,
                 **env_kwargs: Any) -> dict[str, Any]:
    """Steps per second (all environments' steps together) of ``spec`` in gymnasium's ``AsyncVectorEnv`` and SB3's
    ``SubprocVecEnv`` at each worker count (one spawned process an environment, one torch thread), in ``picker``
    mode on true meshes with random actions: a picker step is the same 10 physics steps whatever the action, so
    the workers' steps cost alike and the figure is the vector's own scaling. Keys
    ``{bench_key_prefix}vector_{async|subproc}_{n}_steps_per_s`` and ``..._scaling`` (the last count over the first)."""
    import functools

    import gymnasium as gym
    from stable_baselines3.common.vec_env import SubprocVecEnv

    kwargs = {"obs_mode": "mesh_true", "action_mode": "picker", "start_pool_size": 4, "torch_threads": 1, **env_kwargs}
    make = functools.partial(gym.make, f"cloth_env:{spec.id}", **kwargs)  # the module registers the task in a worker
    result: dict[str, Any] = {}
    for kind in ("async", "subproc"):
        rates = []
        for n in workers:
            envs: Any = (gym.vector.AsyncVectorEnv([make] * n, context="spawn") if kind == "async"
                         else SubprocVecEnv([make] * n, start_method="spawn"))
            try:
                space = envs.single_action_space if kind == "async" else envs.action_space
                space.seed(seed)
                if kind == "async":
                    envs.reset(seed=[seed + i for i in range(n)])
                else:
                    envs.seed(seed)
                    envs.reset()
                envs.step(np.stack([space.sample() for _ in range(n)]))  # warm-up: start-state cache, GL
                start = time.perf_counter()
                for _ in range(steps):
                    envs.step(np.stack([space.sample() for _ in range(n)]))
                rates.append(n * steps / (time.perf_counter() - start))
            finally:
                envs.close()
            result[f"{spec.bench_key_prefix}vector_{kind}_{n}_steps_per_s"] = round(rates[-1], 4)
        result[f"{spec.bench_key_prefix}vector_{kind}_scaling"] = round(rates[-1] / rates[0], 3)
    return result


def bench_env(quick: bool = False) -> dict[str, Any]:
    """Every registered task (`cloth_env.tasks.TASKS`) as one JSON-able dictionary (key
    ``pick_lift_mesh_estimated_steps_per_s`` and friends)."""
    import torch

    from clothlift.core.machine import machine_info

    torch.set_num_threads(1)
    result: dict[str, Any] = {"machine": machine_info("cpu")}
    with tempfile.TemporaryDirectory() as tmp:
        checkpoint, note = _checkpoint(Path(tmp))
        result["estimator_checkpoint"] = note
        for spec in TASKS.values():
            result.update(bench_task(spec, quick, checkpoint))
        for spec in TASKS.values():
            result.update(bench_vector(spec, BENCH_STEPS["picker"][0 if quick else 1]))
    return result


def random_steps_check(steps: int = 1000, action_modes: tuple[str, ...] = TASKS["ClothLift-v0"].action_modes,
                       obs_modes: tuple[str, ...] = OBS_MODES, seed: int = 0, small: bool = False,
                       **env_kwargs: Any) -> dict[str, Any]:
    """``steps`` random steps per mode; counts of bad observations (must be 0), resets and unstable ends.

    ``small``: the tests' 9x9 cloth and 32x32 depth, with an untrained tiny estimator; ``env_kwargs`` go to
    ``gymnasium.make`` (``start_pool_size`` 8 unless given)."""
    import gymnasium as gym

    import cloth_env  # noqa: F401

    result: dict[str, Any] = {}
    env_kwargs = {"start_pool_size": 8, **env_kwargs}
    with tempfile.TemporaryDirectory() as tmp:
        if small:
            from cloth_env.sim.camera import camera_model
            from cloth_env.sim.config import CameraConfig, ClothConfig, SceneConfig
            from estimator.network.checkpoint import save_checkpoint
            from estimator.network.config import preset_config
            from estimator.network.model import build_model

            camera = CameraConfig(width=32, height=32)
            env_kwargs["scene"] = SceneConfig(cloth=ClothConfig(grid_n=9), camera=camera)
            env_kwargs["checkpoint"] = str(save_checkpoint(Path(tmp) / "tiny", build_model(preset_config(
                "tiny", grid_n=9, image_height=32, image_width=32, cloth_z0=0.004)),
                {"camera": camera_model(camera).to_dict()}))
        if any(observation_mode(m, 1, (1, 1)).estimator for m in obs_modes) and "checkpoint" not in env_kwargs:
            env_kwargs["checkpoint"] = _checkpoint(Path(tmp))[0]
        for action_mode in action_modes:
            for obs_mode in obs_modes:
                env = gym.make("ClothLift-v0", obs_mode=obs_mode, action_mode=action_mode, **env_kwargs)
                env.action_space.seed(seed)
                obs, _ = env.reset(seed=seed)
                bad = resets = unstable = 0
                started = time.perf_counter()
                for _ in range(steps):
                    obs, _, terminated, truncated, info = env.step(env.action_space.sample())
                    bad += int(not (np.isfinite(obs).all() and env.observation_space.contains(obs)))
                    unstable += int(info["sim_unstable"])
                    if terminated or truncated:
                        obs, _ = env.reset()
                        resets += 1
                env.close()
                result[f"{action_mode}_{obs_mode}"] = {"steps": steps, "bad_observations": bad, "resets": resets,
                                                       "unstable": unstable,
                                                       "seconds": round(time.perf_counter() - started, 1)}
    return result
