"""Worst edge stretch at *every* physics step while a gripper holds the cloth: generator samples or env steps.

The tests check edges at the end of each lift and drag; this probe looks between, and counts the steps
whose worst edge is over ``--limit`` (1.10 by default).

- Generator (default): by phase (lift or drag) and by hands used, over ``--samples`` default samples.
- ``--env``: over ``--steps`` random ``ClothLift-v0`` ``pick_lift`` steps (``mesh_true``, seeded), by whether
  the gripper moved in that physics step (lifting or lowering) or stood still (the hold before scoring);
  ``--env-kwargs`` changes the env, e.g. its ``lift_speed`` (its start pool is 8 cached states unless given).

Usage (the figures of docs/results.md)::

    python examples/research/probe_held_stretch.py --samples 16 --seed 0
    python examples/research/probe_held_stretch.py --env --steps 12 --env-kwargs '{"lift_speed": 0.5}'
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from collections.abc import Callable
from typing import Any


def watch_held_steps(sim: Any, limit: float, phase: Callable[[], str]) -> dict[str, Any]:
    """Wrap ``sim.step`` so that every physics step with a held cloth is measured; return the live tally."""
    tally: dict[str, Any] = {"held_steps": 0, "worst": 1.0, "over": Counter(), "held_by_phase": Counter()}
    step = sim.step

    def probed_step(n: int = 1) -> None:
        for _ in range(n):
            step(1)
            hands = sum(len(g) > 0 for g in sim.grasped)
            if hands:
                worst, name = float(sim.edge_stretch().max()), phase()
                tally["held_steps"] += 1
                tally["held_by_phase"][name] += 1
                tally["worst"] = max(tally["worst"], worst)
                if worst > limit:
                    tally["over"][(name, hands)] += 1

    sim.step = probed_step
    return tally


def report(tally: dict[str, Any], limit: float, **header: Any) -> dict[str, Any]:
    over: Counter = tally["over"]
    total = sum(over.values())
    phases, hands = Counter(), Counter()
    for (p, h), count in over.items():
        phases[p] += count
        hands[h] += count
    return {**header, "held_steps": tally["held_steps"], "worst_held_stretch": round(tally["worst"], 3),
            f"steps_over_{limit}": total, "share_over": round(total / max(1, tally["held_steps"]), 4),
            "held_by_phase": dict(tally["held_by_phase"]), "over_by_phase": dict(phases),
            "over_by_hands": dict(hands)}


def probe_generator(samples: int, seed: int, limit: float, cloth: dict[str, Any] | None = None) -> dict[str, Any]:
    """Generate ``samples`` samples of shard 0 of ``seed`` (the default cloth, or with the `ClothConfig` fields in
    ``cloth``); per-step worst-edge figures while held."""
    from cloth_env.data.generator import GeneratorConfig, generate_shard
    from cloth_env.sim.camera import DepthCamera
    from cloth_env.sim.config import ClothConfig, SceneConfig
    from cloth_env.sim.simulator import ClothSim

    config = GeneratorConfig(scene=SceneConfig(cloth=ClothConfig(**(cloth or {}))))
    sim = ClothSim(config.scene)
    camera = DepthCamera(sim.model, config.scene.camera)
    moves = [0]
    move = sim.move

    def counted_move(*args: Any, **kwargs: Any) -> float:
        moves[0] += 1  # the generator moves twice an action: lift, then drag
        return move(*args, **kwargs)

    sim.move = counted_move
    tally = watch_held_steps(sim, limit, lambda: "lift" if moves[0] % 2 == 1 else "drag")
    generate_shard(sim, camera, config, seed, 0, samples)
    camera.close()
    return report(tally, limit, source="generator", samples=samples, seed=seed)


def probe_env(steps: int, seed: int, limit: float, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``steps`` random ``pick_lift`` steps of ``ClothLift-v0`` (``mesh_true``); per-step worst-edge figures."""
    import numpy as np

    from cloth_env.envs.cloth_lift import ClothLiftEnv

    env = ClothLiftEnv(obs_mode="mesh_true", **{"start_pool_size": 8, **env_kwargs})
    sim = env.sim
    last = [sim.gripper_positions()[0].copy()]

    def phase() -> str:
        now = sim.gripper_positions()[0]
        moved = not np.array_equal(now, last[0])
        last[0] = now.copy()
        return "moving" if moved else "still"

    tally = watch_held_steps(sim, limit, phase)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    successes = episodes = 0
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            episodes += 1
            successes += bool(info["is_success"])
            env.reset()
    env.close()
    return report(tally, limit, source="ClothLift-v0 pick_lift", steps=steps, seed=seed, env_kwargs=env_kwargs,
                  episodes=episodes, successes=successes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=16, help="generator samples")
    parser.add_argument("--env", action="store_true", help="probe ClothLift-v0 pick_lift steps instead")
    parser.add_argument("--steps", type=int, default=12, help="env steps (with --env)")
    parser.add_argument("--env-kwargs", type=json.loads, default={}, help="JSON keywords for the env")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limit", type=float, default=1.10)
    parser.add_argument("--cloth", type=json.loads, default={},
                        help='JSON ClothConfig fields of the generator\'s cloth, e.g. \'{"held_young": 8.5e5}\'')
    args = parser.parse_args()
    if args.env:
        result = probe_env(args.steps, args.seed, args.limit, args.env_kwargs)
    else:
        result = probe_generator(args.samples, args.seed, args.limit, args.cloth)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
