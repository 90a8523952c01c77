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


def run_episode(env: Any, policy: Any, seed: int, index: int) -> dict[str, Any]:
    """Episode ``index`` of a run, reset with ``seed`` (from start state ``index`` of a finite set); its record."""
    from cloth_env.envs.policies import run_episode as episode

    unwrapped = env.unwrapped
    pool = unwrapped.start_states.pool_size if unwrapped.start_states.source != "cache" else None
    record = episode(env, policy, seed, {"start_index": index % pool} if pool else None)
    return {"episode": index, "seed": seed, "start_index": unwrapped.start_index, **record}


def _init(env_id: str, policy: str, obs_mode: str, env_kwargs: dict[str, Any], seed: int) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER["env"], _WORKER["policy"] = _make(env_id, policy, obs_mode, env_kwargs, seed)


def _job(job: tuple[int, int]) -> dict[str, Any]:
    seed, index = job
    return run_episode(_WORKER["env"], _WORKER["policy"], seed, index)


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The run's figures from its episode records."""
    n = max(1, len(records))
    return {"episodes": len(records), "success_rate": sum(r["success"] for r in records) / n,
            "mean_return": sum(r["return"] for r in records) / n,
            "mean_final_score": sum(r["final_score"] for r in records) / n,
            "mean_start_score": sum(r["start_score"] for r in records) / n,
            "mean_steps": sum(r["steps"] for r in records) / n,
            "sim_unstable": sum(r["sim_unstable"] for r in records)}


def rollout(env_id: str, policy: str = "random", obs_mode: str = "mesh_true", episodes: int = 50, seed: int = 0,
            out: str | os.PathLike | None = None, workers: int = 1, env_kwargs: dict[str, Any] | None = None,
            progress: bool = False) -> dict[str, Any]:
    """Run ``episodes`` seeded episodes of ``policy`` (see `cloth_env.envs.policies.make_policy`) on ``env_id``.

    Args:
        env_kwargs: passed to ``gymnasium.make`` (``start_states`` defaults to ``"eval"``).
        out: a JSON-lines file of finished episodes; resumed when it exists (a record whose run settings
            differ is refused).
        workers: parallel processes (spawned; one torch thread each).

    Returns:
        `summarize` of all the run's episodes, with ``env``, ``policy``, ``obs_mode``, ``seed`` and ``seconds``.
    """
    from tqdm import tqdm

    from cloth_env.data.collect import jsonable

    env_kwargs = json.loads(json.dumps({"start_states": "eval", **(env_kwargs or {})}, default=jsonable))
    settings = {"env": env_id, "policy": policy, "obs_mode": obs_mode, "seed": seed, "env_kwargs": env_kwargs}
    records: list[dict[str, Any]] = []
    path = Path(out) if out is not None else None
    if path is not None and path.is_file():
        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        if lines and lines[0].get("settings") != settings:
            raise ValueError(f"{path} holds a run with other settings ({lines[0].get('settings')}); pass another "
                             "--out or delete it")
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
                keep(run_episode(env, pol, s, k))
        finally:
            env.close()
    bar.close()
    records.sort(key=lambda r: r["episode"])
    return {**{k: v for k, v in settings.items() if k != "env_kwargs"}, **summarize(records),
            "seconds": time.perf_counter() - started, "mean_episode_seconds":
            float(np.mean([r["seconds"] for r in records])) if records else 0.0}


def _rollout_command(args: Any) -> int:
    summary = rollout(args.env, args.policy, args.obs_mode, args.episodes, args.seed, args.out, args.workers,
                      json.loads(args.env_kwargs) if args.env_kwargs else None, progress=not args.no_progress)
    print(json.dumps(summary, indent=1) if args.json else
          f"{args.env} {args.policy} on {args.obs_mode}: {summary['episodes']} episodes, success rate "
          f"{summary['success_rate']:.2f}, mean return {summary['mean_return']:.3f}, mean final score "
          f"{summary['mean_final_score']:.3f}")
    return 0


def add_rollout_subcommand(subparsers: Any) -> Any:
    """Add ``rollout`` to a ``clothlift`` subparsers object; returns its parser."""
    from cloth_env.data.collect import json_object
    from estimator.cli import HelpFormatter

    p = subparsers.add_parser("rollout", help="run seeded episodes of a policy on a cloth task and print its success "
                                              "rate, mean return and mean final score", formatter_class=HelpFormatter)
    p.add_argument("--env", default="ClothFlatten-v0", help="registered environment id")
    p.add_argument("--policy", default="scripted",
                   help="random | scripted (the task's, on the observed mesh) | PATH of a stable-baselines3 model .zip")
    p.add_argument("--obs-mode", choices=("mesh_estimated", "mesh_true", "depth"), default="mesh_true",
                   help="observation mode")
    p.add_argument("--episodes", type=int, default=50,
                   help="episodes (episode k: start state k of the set, seed S + k)")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0")
    p.add_argument("--out", default=None, help="JSON-lines file of finished episodes (rerun to resume) [default: none]")
    p.add_argument("--workers", type=int, default=1, help="parallel environment processes")
    p.add_argument("--env-kwargs", default=None, type=json_object,
                   help='JSON keyword arguments of gymnasium.make [default: start_states "eval"]')
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_rollout_command)
    return p
