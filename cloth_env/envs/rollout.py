"""Seeded policy rollouts on the cloth tasks (``clothlift rollout``), resumable, in parallel processes.

Episode ``k`` of a run with seed ``S`` is ``env.reset(seed=S + k)``, from start state ``k`` of the start-state
source when it is a finite set (the shipped ``"eval"`` set by default: every policy meets the same states),
and the policy is reset with the same seed. With ``out``, each finished episode is appended to that file as
one JSON line; a rerun skips the episodes already there, so an interrupted run resumes. The summary holds
``episodes``, ``success_rate``, ``mean_return``, ``mean_final_score`` and ``mean_steps``.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

_WORKER: dict[str, Any] = {}


def _make(env_id: str, policy: str, obs_mode: str, env_kwargs: dict[str, Any], seed: int) -> tuple[Any, Any]:
    import gymnasium as gym

    import cloth_env  # noqa: F401
    from cloth_env.envs.policies import make_policy

    env = gym.make(env_id, obs_mode=obs_mode, **env_kwargs)
    return env, make_policy(policy, env, seed=seed)


def episode_record(env: Any, policy: Any, seed: int, index: int) -> dict[str, Any]:
    """Episode ``index`` of a run (`cloth_env.envs.policies.run_episode`), reset with ``seed`` and, when the
    start-state source is a finite set, from its state ``index``; its record with ``episode``, ``seed`` and
    ``start_index``."""
    from cloth_env.envs.policies import run_episode

    unwrapped = env.unwrapped
    pool = unwrapped.start_states.pool_size if unwrapped.start_states.source != "cache" else None
    record = run_episode(env, policy, seed, {"start_index": index % pool} if pool else None)
    return {"episode": index, "seed": seed, "start_index": unwrapped.start_index, **record}


def _init(env_id: str, policy: str, obs_mode: str, env_kwargs: dict[str, Any], seed: int) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER["env"], _WORKER["policy"] = _make(env_id, policy, obs_mode, env_kwargs, seed)


def _job(job: tuple[int, int]) -> dict[str, Any]:
    seed, index = job
    return episode_record(_WORKER["env"], _WORKER["policy"], seed, index)


def run_settings(env_id: str, policy: str, obs_mode: str, seed: int, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """What makes a run's episodes comparable, as its record's first line holds it: the task, policy, observation
    mode, seed and ``env_kwargs``, for ``mesh_estimated`` the ``weights_sha256`` of the estimator checkpoint
    the observations come from (``env_kwargs["checkpoint"]`` or the shipped GAT), as ``estimator``, and for a
    policy file (``learned``: the one shipped for the task and observation mode) the sha256 of its weights, as
    ``policy_sha256``."""
    settings: dict[str, Any] = {"env": env_id, "policy": policy, "obs_mode": obs_mode, "seed": seed,
                                "env_kwargs": env_kwargs}
    if policy not in ("random", "scripted"):
        import hashlib

        from cloth_env.envs.policies import shipped_policy_file
        from cloth_env.tasks import task_spec

        path = shipped_policy_file(task_spec(env_id).name, obs_mode) if policy == "learned" else Path(policy)
        if path.is_file():
            settings["policy_sha256"] = hashlib.sha256(_policy_weights(path)).hexdigest()
    if obs_mode == "mesh_estimated":
        from estimator.inference.state_estimator import DEFAULT_CHECKPOINT
        from estimator.network.checkpoint import read_checkpoint_config

        doc = read_checkpoint_config(env_kwargs.get("checkpoint") or DEFAULT_CHECKPOINT)[1]
        settings["estimator"] = doc.get("weights_sha256")
    return settings


def _policy_weights(path: Path) -> bytes:
    """The bytes of a policy file's weights: an SB3 ``.zip``'s ``policy.pth`` (the same for the same weights,
    where the zip's own bytes hold the time it was saved), else the whole file."""
    import zipfile

    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            if "policy.pth" in archive.namelist():
                return archive.read("policy.pth")
    return path.read_bytes()


def check_resumable(path: Path, recorded: dict[str, Any] | None, settings: dict[str, Any]) -> None:
    """Raise `ValueError` unless the run recorded in ``path`` (its ``recorded`` settings) is the run of
    ``settings`` (`run_settings`), saying what differs."""
    if recorded == settings:
        return
    recorded = recorded or {}
    if "estimator" in settings and recorded.get("estimator") != settings["estimator"]:
        which = ("names no estimator (recorded before runs named theirs)" if "estimator" not in recorded
                 else f"was run with the estimator of weights {str(recorded['estimator'])[:12]}...")
        raise ValueError(f"{path} {which}, but this run's observations come from weights "
                         f"{str(settings['estimator'])[:12]}...: its episodes would mix two estimators; pass another "
                         "--out or delete it")
    if "policy_sha256" in settings and recorded.get("policy_sha256") != settings["policy_sha256"]:
        which = ("names no policy weights (recorded before runs named theirs)" if "policy_sha256" not in recorded
                 else f"was run with the policy file of sha256 {str(recorded['policy_sha256'])[:12]}...")
        raise ValueError(f"{path} {which}, but this run's policy file is {settings['policy_sha256'][:12]}...: its "
                         "episodes would mix two policies; pass another --out or delete it")
    raise ValueError(f"{path} holds a run with other settings ({recorded}); pass another --out or delete it")


def rollout(env_id: str, policy: str = "random", obs_mode: str = "mesh_true", episodes: int = 50, seed: int = 0,
            out: str | os.PathLike | None = None, workers: int = 1, env_kwargs: dict[str, Any] | None = None,
            progress: bool = False) -> dict[str, Any]:
    """Run ``episodes`` seeded episodes of ``policy`` (see `cloth_env.envs.policies.make_policy`) on ``env_id``.

    Args:
        env_kwargs: passed to ``gymnasium.make`` (``start_states`` defaults to ``"eval"``).
        out: a JSON-lines file of finished episodes; resumed when it exists (a record whose run settings,
            `run_settings`, differ is refused: another estimator checkpoint among them).
        workers: parallel processes (spawned; one torch thread each).

    Returns:
        `cloth_env.envs.policies.summarize` of all the run's episodes, with ``env``, ``policy``, ``obs_mode``,
        ``seed`` and ``seconds``.
    """
    from tqdm import tqdm

    from cloth_env.data.collect import jsonable
    from cloth_env.envs.policies import summarize

    env_kwargs = json.loads(json.dumps({"start_states": "eval", **(env_kwargs or {})}, default=jsonable))
    settings = run_settings(env_id, policy, obs_mode, seed, env_kwargs)
    records: list[dict[str, Any]] = []
    path = Path(out) if out is not None else None
    if path is not None and path.is_file():
        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        if lines:
            check_resumable(path, lines[0].get("settings"), settings)
        records = [r for r in lines[1:] if r.get("episode", episodes) < episodes]
    elif path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"settings": settings}) + "\n")
    done = {r["episode"] for r in records}
    jobs = [(seed + k, k) for k in range(episodes) if k not in done]
    started = time.perf_counter()
    bar = tqdm(total=episodes, initial=len(done), unit="episode", disable=not progress, desc=env_id)

    def keep(record: dict[str, Any]) -> None:
        records.append(record)
        if path is not None:
            with open(path, "a") as f:
                f.write(json.dumps(record) + "\n")
        bar.update(1)

    if workers > 1 and len(jobs) > 1:
        from cloth_env.data.shard_pool import worker_initargs

        init = worker_initargs(_init, (env_id, policy, obs_mode, env_kwargs, seed))
        with mp.get_context("spawn").Pool(min(workers, len(jobs)), **init) as pool:
            for record in pool.imap_unordered(_job, jobs):
                keep(record)
    elif jobs:
        env, pol = _make(env_id, policy, obs_mode, env_kwargs, seed)
        try:
            for s, k in jobs:
                keep(episode_record(env, pol, s, k))
        finally:
            env.close()
    bar.close()
    records.sort(key=lambda r: r["episode"])
    return {**{k: v for k, v in settings.items() if k != "env_kwargs"}, **summarize(records),
            "seconds": time.perf_counter() - started, "mean_episode_seconds":
            float(np.mean([r["seconds"] for r in records])) if records else 0.0}
