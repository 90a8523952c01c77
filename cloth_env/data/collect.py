"""``clothlift collect``: a dataset of the cloth states a policy visits in a gymnasium cloth environment.

Writes the same format as ``clothlift generate`` (`clothlift.core.storage`), so the estimator can be trained on
the states a user's own policy produces: one sample per observation of an episode (``step`` 0 is the start
state, ``step`` t the state after the t-th action), ``depth`` from the environment's camera and the
simulator's true ``vertices``. ``action`` encodes the action that led to the sample as the dataset's
``(2, 5)`` rows: ``pick_lift`` gives ``[pick_x, pick_y, height_cap, 0, 0]`` (m), ``pick_place`` one row per
gripper ``[pick_x, pick_y, place_x, place_y, 0]`` (m, as commanded), ``picker`` the picker's ``[x, y, z]``
after the step and NaN drags; the start state and an unused second gripper are NaN.

Shard ``k`` holds episodes ``k * EPISODES_PER_SHARD + j`` reset with seeds drawn from ``(seed, k, j)``, so the
data does not depend on the worker count and an interrupted run resumes by collecting only the shards
whose files are missing (rerun the same command). Episodes cut short by an unstable simulation keep
their samples before the failure.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, cast

import numpy as np
from tqdm import tqdm

from cloth_env.data.generator import check_physics
from cloth_env.data.ray_pool import require_ray, run_shard_jobs
from cloth_env.data.shard_pool import ShardJob
from cloth_env.sim.material import material_record
from cloth_env.sim.simulator import physics_identity
from clothlift.core import storage

EPISODES_PER_SHARD = 1000
"""Sequence-id stride between shards (a shard never holds more episodes than this)."""
SPLIT_FRACTIONS = (0.8, 0.1, 0.1)


def jsonable(value: Any) -> Any:
    """`json.dumps` default for environment keyword arguments: config dataclasses as dicts, paths as strings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)  # SceneConfig / GeneratorConfig: the environments accept the dicts
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"env_kwargs value {value!r} is not JSON-able")


def default_obs_mode(policy: str) -> str:
    """``mesh_true`` for policies that ignore the observation (no estimator cost), else ``mesh_estimated``."""
    return "mesh_true" if policy in ("random", "centre_true") else "mesh_estimated"


def _encode_action(env: Any, action: np.ndarray) -> np.ndarray:
    row = np.full((2, 5), np.nan, dtype=np.float32)
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if env.action_mode == "pick_lift":
        row[0] = [*(a * env.pick_workspace), env.height_cap, 0.0, 0.0]
    elif env.action_mode == "pick_place":  # one row per gripper: its pick and place point as commanded
        k = env.action.grippers
        picks, places = a[:2 * k].reshape(k, 2), a[2 * k:].reshape(k, 2)
        row[:k, :4] = np.concatenate([picks, places], axis=1) * env.action.workspace
        row[:k, 4] = 0.0
    else:
        row[0, :3] = env.gripper_state()[:3]
    return row


def collect_shard(env: Any, policy: Any, seed: int, shard: int, count: int, progress: Any = None
                  ) -> dict[str, np.ndarray]:
    """The ``count`` samples of shard ``shard`` (see the module docstring) as `clothlift.core.storage` arrays."""
    unwrapped = env.unwrapped
    rows: dict[str, list[Any]] = {k: [] for k in storage.GENERATED_KEYS}

    def record(action_row: np.ndarray, sequence: int, step: int) -> None:
        cloth = unwrapped.sim.cloth
        for key, value in (("depth", unwrapped.depth_image()), ("vertices", unwrapped.sim.vertices()),
                           ("action", action_row), ("sequence", sequence), ("step", step),
                           ("cloth_side", cloth.side), ("material", material_record(cloth))):
            rows[key].append(value)
        if progress is not None:
            progress.put(1)

    j = 0
    while len(rows["depth"]) < count:
        if j >= EPISODES_PER_SHARD:
            raise RuntimeError(f"shard {shard} needs more than {EPISODES_PER_SHARD} episodes; lower the shard size")
        episode_seed = int(np.random.SeedSequence([seed, shard, j]).generate_state(1)[0])
        sequence, j = shard * EPISODES_PER_SHARD + j, j + 1
        obs, _ = env.reset(seed=episode_seed)
        if hasattr(policy, "reset"):
            policy.reset(episode_seed)
        record(np.full((2, 5), np.nan, np.float32), sequence, 0)
        step, done = 0, False
        while not done and len(rows["depth"]) < count:
            action = policy(obs)
            obs, _, terminated, truncated, info = env.step(action)
            if info.get("sim_unstable"):
                break
            step += 1
            record(_encode_action(unwrapped, action), sequence, step)
            done = terminated or truncated
    return {k: np.stack(v) if k in ("depth", "vertices", "action", "material") else np.asarray(v)
            for k, v in rows.items()}


# ---------------------------------------------------------------------- worker processes
_worker: dict[str, Any] = {}


def _make(env_id: str, env_kwargs: dict[str, Any], policy: str, seed: int) -> tuple[Any, Any]:
    import gymnasium as gym

    import cloth_env  # noqa: F401  (registers the environments)
    from cloth_env.envs.policies import make_policy

    env = gym.make(env_id, **env_kwargs)
    return env, make_policy(policy, env, seed)


def _describe(env_id: str, env_kwargs: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """The observation camera's description (for the manifest) and the cloth config of an environment."""
    import gymnasium as gym

    import cloth_env  # noqa: F401
    from cloth_env.envs.base import ClothEnv
    from cloth_env.sim.camera import camera_model

    env = cast(ClothEnv, gym.make(env_id, **{**env_kwargs, "obs_mode": "mesh_true"}).unwrapped)
    camera, cloth = camera_model(env.scene.camera).to_dict(), env.scene.cloth
    env.close()
    return camera, cloth


def _init_worker(env_id: str, env_kwargs: dict[str, Any], policy: str, seed: int, progress: Any) -> None:
    env, pol = _make(env_id, env_kwargs, policy, seed)
    _worker.update(env=env, policy=pol, progress=progress)


def _run_shard(job: ShardJob) -> dict[str, np.ndarray]:
    return collect_shard(_worker["env"], _worker["policy"], job.seed, job.shard, job.count, _worker["progress"])


def collect_dataset(out: str | Path, samples: int, policy: str = "random", env_id: str = "ClothLift-v0",
                    env_kwargs: dict[str, Any] | None = None, seed: int = 0, shard_size: int = 50,
                    workers: int = 1, show_progress: bool = True, ray_address: str | None = None) -> dict[str, Any]:
    """Collect (or finish collecting) ``samples`` samples of ``policy`` in ``env_id`` into ``out``.

    Args:
        out: dataset directory (created; the same call after an interruption completes it).
        samples: number of samples (observations) to write.
        policy: ``random``, ``scripted`` (the task's), ``centre_estimated``, ``centre_true`` or an SB3 model path
            (`cloth_env.envs.policies.make_policy`).
        env_id: a registered environment id.
        env_kwargs: keyword arguments of ``gymnasium.make`` (JSON-able); ``obs_mode`` defaults to
            `default_obs_mode`.
        seed: collection seed (episode seeds and splits derive from it).
        shard_size: samples per shard file.
        workers: parallel environment processes (the data does not depend on it).
        ray_address: run the shards as Ray tasks (`cloth_env.data.ray_pool`): ``"local"`` starts a local Ray
            instance of ``workers`` CPUs, another value joins that cluster; None: local processes.

    Returns:
        The manifest.
    """
    if samples < 1 or workers < 1 or shard_size < 1:
        raise ValueError("samples, workers and shard_size must be at least 1")
    env_kwargs = json.loads(json.dumps(dict(env_kwargs or {}), default=jsonable))
    env_kwargs.setdefault("obs_mode", default_obs_mode(policy))
    if ray_address is not None:
        require_ray()  # before anything is written or shown
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    request = {"seed": seed, "env": env_id, "env_kwargs": env_kwargs, "policy": str(policy), "shard_size": shard_size,
               "physics": physics_identity()}
    check_physics(out)
    storage.check_or_write_request(out, request)
    counts, pending = storage.pending_shards(out, samples, shard_size)
    todo = [ShardJob(seed, k, count) for k, count in pending]
    bar = tqdm(total=samples, initial=samples - sum(j.count for j in todo), unit="sample", disable=not show_progress,
               desc="collect")

    def write(job: ShardJob, arrays: dict[str, np.ndarray]) -> None:
        storage.write_shard(out / storage.shard_name(job.shard), arrays)

    if todo and workers == 1 and ray_address is None:
        env, pol = _make(env_id, env_kwargs, policy, seed)

        class _Bar:
            put = staticmethod(bar.update)
        _worker.update(env=env, policy=pol, progress=_Bar())
        try:
            for job in todo:
                write(job, _run_shard(job))
        finally:
            _worker.clear()
            env.close()
    else:
        run_shard_jobs(todo, _run_shard, workers, _init_worker, (env_id, env_kwargs, policy, seed), bar, write,
                       ray_address)
    bar.close()
    camera, cloth = _describe(env_id, env_kwargs)
    generator = {"env": env_id, "env_kwargs": env_kwargs, "policy": str(policy),
                 "action_encoding": "pick_lift: [pick_x, pick_y, height_cap, 0, 0]; pick_place: [pick_x, pick_y, "
                                    "place_x, place_y, 0] a gripper; picker: [x, y, z, nan, nan] of the picker "
                                    "after the step; start state: nan"}
    manifest = storage.build_manifest(out, [storage.shard_name(k) for k in range(len(counts))], seed,
                                      SPLIT_FRACTIONS, grid_n=cloth.grid_n, cloth_side=cloth.side,
                                      cloth_radius=cloth.radius, camera=camera, generator=generator,
                                      source="clothlift collect")
    storage.write_manifest(out, manifest)
    return manifest
