"""Golden rollouts of a registered environment: record seeded episodes, or check that they reproduce.

Each episode is ``env.reset(seed=s)`` followed by the actions of a `RandomPolicy` seeded with ``s``
(``--steps`` at most), in every observation and action mode. A record keeps, per step, the SHA-256 of the
observation bytes, the reward, the flags and the info, and the CPU that ran it. ``check`` replays the
record's episodes: bit for bit (every hash equal) on the CPU that recorded them; on another CPU floating-point
results may differ in their last bits and grow through contacts, so only the discrete outcomes are compared
there (grasped vertex, flags, attempt).

    python examples/research/golden_rollouts.py record --env ClothLift-v0 --seeds 20 --out golden.json
    python examples/research/golden_rollouts.py check golden.json

A refactor of the environments keeps a record made before it reproducing bit for bit on the machine that made it;
a record of other physics (MuJoCo's version, `cloth_env.sim.simulator.physics_identity`) is refused.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import cloth_env  # noqa: F401  (registers the environments)
from cloth_env.envs.observations import OBS_MODES
from cloth_env.envs.policies import RandomPolicy
from cloth_env.sim.simulator import physics_identity
from cloth_env.tasks import TASKS, task_spec
from clothlift.core.machine import machine_info

DISCRETE = ("terminated", "truncated", "is_success", "grasped_vertex", "attempt", "sim_unstable", "action_clipped")


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def episode(env_id: str, seed: int, steps: int, **modes: str) -> list[dict[str, Any]]:
    """One seeded episode's record: the reset and each step (at most ``steps``)."""
    env = gym.make(env_id, **modes)
    try:
        obs, info = env.reset(seed=seed)
        policy = RandomPolicy(env.action_space, seed)
        rows = [{"obs_sha256": hashlib.sha256(obs.tobytes()).hexdigest(), **{k: _jsonable(v) for k, v in info.items()}}]
        for _ in range(steps):
            action = policy(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            rows.append({"obs_sha256": hashlib.sha256(obs.tobytes()).hexdigest(), "reward": float(reward),
                         "terminated": bool(terminated), "truncated": bool(truncated),
                         **{k: _jsonable(v) for k, v in info.items()}})
            if terminated or truncated:
                break
        return rows
    finally:
        env.close()


def record(env_id: str, seeds: int, steps: int) -> dict[str, Any]:
    """Every mode combination of ``env_id`` over seeds ``0 .. seeds - 1``."""
    episodes = []
    for obs_mode in OBS_MODES:
        for action_mode in task_spec(env_id).action_modes:
            for seed in range(seeds):
                rows = episode(env_id, seed, steps, obs_mode=obs_mode, action_mode=action_mode)
                episodes.append({"obs_mode": obs_mode, "action_mode": action_mode, "seed": seed, "steps": rows})
                print(obs_mode, action_mode, seed, len(rows) - 1, "steps", file=sys.stderr, flush=True)
    return {"env": env_id, "max_steps": steps, "machine": machine_info("cpu"), "physics": physics_identity(),
            "episodes": episodes}


def check(doc: dict[str, Any], limit: int | None = None) -> list[str]:
    """Replay a record's episodes (the first ``limit``); the differences found (empty: reproduced). A record of other
    physics (`physics_identity`) is one difference: its episodes are another simulator's."""
    if doc.get("physics") != physics_identity():
        return [f"recorded with physics {doc.get('physics')}, this installation simulates {physics_identity()}: "
                "record it again"]
    same_cpu = machine_info("cpu")["cpu"] == doc["machine"]["cpu"]
    problems = []
    for ep in doc["episodes"][:limit]:
        got = episode(doc["env"], ep["seed"], doc["max_steps"], obs_mode=ep["obs_mode"], action_mode=ep["action_mode"])
        name = f"{ep['obs_mode']}/{ep['action_mode']}/seed {ep['seed']}"
        if len(got) != len(ep["steps"]):
            problems.append(f"{name}: {len(got) - 1} steps, recorded {len(ep['steps']) - 1}")
            continue
        for t, (a, b) in enumerate(zip(got, ep["steps"], strict=True)):
            keys = sorted(b) if same_cpu else [k for k in DISCRETE if k in b]  # keys added since may differ
            diff = [k for k in keys if a.get(k) != b.get(k)]
            if diff:
                problems.append(f"{name} step {t}: {', '.join(diff)} differ")
                break
    return problems


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="record seeded episodes in every mode")
    rec.add_argument("--env", default="ClothLift-v0", choices=sorted(TASKS))
    rec.add_argument("--seeds", type=int, default=20)
    rec.add_argument("--steps", type=int, default=10, help="steps per episode at most")
    rec.add_argument("--out", required=True)
    chk = sub.add_parser("check", help="replay a record")
    chk.add_argument("record")
    chk.add_argument("--limit", type=int, default=None, help="replay only the first this many episodes")
    args = parser.parse_args()
    if args.command == "record":
        Path(args.out).write_text(json.dumps(record(args.env, args.seeds, args.steps), indent=0) + "\n")
        return 0
    doc = json.loads(Path(args.record).read_text())
    problems = check(doc, args.limit)
    print("\n".join(problems) if problems else f"reproduced {len(doc['episodes'][:args.limit])} episodes "
          f"({'bit for bit' if machine_info('cpu')['cpu'] == doc['machine']['cpu'] else 'discrete outcomes'})")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
