"""Where a task step's and a generated sample's time goes: simulated and wall seconds by phase (lift, carry,
lower, settle, hold, ...) and by held or free, with the physics substeps they took.

It wraps `ClothSim`'s motion methods from outside (no change to the code it measures), so the same script
measures any checkout: run it under each interpreter to compare two versions on one CPU.

    python examples/research/step_budget.py --flatten 2 --fold 4 --samples 12 --out budget.json
    python examples/research/step_budget.py --samples 10 --flatten 0 --fold 0 --cloth '{"held_young": 8.5e5}'

Phases: the first, second and third `ClothSim.move` of an action are its ``lift``, ``carry`` and ``lower``
(the generator's two are ``lift`` and ``drag``), a `ClothSim.follow` is ``arc`` (a carry on a half ellipse),
then ``settle`` and ``hold``; ``other`` is physics outside them (a start state's own settle, resets).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import defaultdict
from typing import Any

import numpy as np


def instrument() -> dict[str, Any]:
    """Wrap ClothSim and the action functions; return the live totals."""
    import mujoco

    from cloth_env.data import generator
    from cloth_env.envs import actions
    from cloth_env.sim.simulator import ClothSim

    totals: dict[str, Any] = {"phases": defaultdict(lambda: defaultdict(float)), "stack": [], "moves": [0],
                              "generator": [False]}
    phases, stack = totals["phases"], totals["stack"]
    step = ClothSim.step

    def timed_step(self: Any, n: int = 1) -> None:
        phase = stack[-1] if stack else "other"
        key = f"{phase}_{'held' if self.holding else 'free'}"
        start = time.perf_counter()
        step(self, n)
        row = phases[key]
        row["wall_s"] += time.perf_counter() - start
        row["sim_s"] += n * self.cloth.timestep
        row["mj_steps"] += n * self.cloth.substeps(self.holding)

    def labelled(method: Any, label: Any) -> Any:
        def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
            stack.append(label() if callable(label) else label)
            try:
                return method(self, *args, **kwargs)
            finally:
                stack.pop()
        return wrapper

    def move_label() -> str:
        totals["moves"][0] += 1
        names = ("lift", "drag") if totals["generator"][0] else ("lift", "carry", "lower")
        return names[min(totals["moves"][0], len(names)) - 1]

    def action_start(function: Any, in_generator: bool) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            totals["moves"][0] = 0
            totals["generator"][0] = in_generator
            return function(*args, **kwargs)
        return wrapper

    ClothSim.step = timed_step
    ClothSim.move = labelled(ClothSim.move, move_label)
    ClothSim.follow = labelled(ClothSim.follow, "arc")
    ClothSim.settle = labelled(ClothSim.settle, "settle")
    ClothSim.hold = labelled(ClothSim.hold, "hold")
    generator.apply_action = action_start(generator.apply_action, True)
    for mode in (actions.PickPlace, actions.PickLift):
        mode.apply = action_start(mode.apply, False)
    totals["mujoco"] = mujoco.__version__
    return totals


def summary(totals: dict[str, Any], count: int, wall: float) -> dict[str, Any]:
    rows = {k: {f: round(v / count, 4) for f, v in row.items()} for k, row in sorted(totals["phases"].items())}
    sim_s = sum(r["sim_s"] for r in rows.values())
    return {"per": count, "wall_s": round(wall / count, 3), "sim_s": round(sim_s, 3),
            "physics_wall_s": round(sum(r["wall_s"] for r in rows.values()), 3), "phases": rows}


def run_task(env_id: str, episodes: int, totals: dict[str, Any], cloth: dict[str, Any]) -> dict[str, Any]:
    import gymnasium as gym

    import cloth_env  # noqa: F401
    from cloth_env.envs.policies import make_policy

    scene = {"scene": {"cloth": cloth}} if cloth else {}  # an older checkout may not know the keyword
    env = gym.make(env_id, obs_mode="mesh_true", start_states="eval", **scene)
    policy = make_policy("scripted", env, seed=0)
    totals["phases"].clear()
    steps, scores, start = 0, [], time.perf_counter()
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode, options={"start_index": episode})
        if hasattr(policy, "reset"):
            policy.reset(episode)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            steps += 1
            done = terminated or truncated
        scores.append(float(info["score"]))
    wall = time.perf_counter() - start
    env.close()
    return {**summary(totals, steps, wall), "steps": steps, "scores": scores}


def run_generation(samples: int, totals: dict[str, Any], cloth: dict[str, Any]) -> dict[str, Any]:
    from cloth_env.data.generator import GeneratorConfig, generate_shard
    from cloth_env.sim.camera import DepthCamera
    from cloth_env.sim.config import ClothConfig, SceneConfig
    from cloth_env.sim.simulator import ClothSim

    config = GeneratorConfig(scene=SceneConfig(cloth=ClothConfig(**cloth)))
    sim = ClothSim(config.scene)
    camera = DepthCamera(sim.model, config.scene.camera)
    totals["phases"].clear()
    start = time.perf_counter()
    arrays, _ = generate_shard(sim, camera, config, 0, 0, samples)
    wall = time.perf_counter() - start
    camera.close()
    return {**summary(totals, len(arrays["depth"]), wall),
            "max_height_mean": float(np.mean(arrays["vertices"][:, :, 2].max(axis=1)))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flatten", type=int, default=2, help="ClothFlatten-v0 scripted episodes on mesh_true")
    parser.add_argument("--fold", type=int, default=4, help="ClothFold-v0 scripted episodes on mesh_true")
    parser.add_argument("--samples", type=int, default=12, help="generated samples (seed 0, shard 0)")
    parser.add_argument("--out", default=None, help="write the JSON here too")
    parser.add_argument("--cloth", type=json.loads, default={},
                        help='JSON ClothConfig fields of the tasks\' and the generator\'s cloth, '
                             'e.g. \'{"held_young": 8.5e5}\'')
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    totals = instrument()
    result: dict[str, Any] = {"mujoco": totals["mujoco"], "cpu": platform.processor() or platform.machine(),
                              "cloth": args.cloth}
    try:
        from clothlift.core.machine import machine_info

        result["cpu"] = machine_info("cpu")
    except Exception:  # noqa: BLE001 (an older checkout)
        pass
    if args.flatten:
        result["flatten_step"] = run_task("ClothFlatten-v0", args.flatten, totals, args.cloth)
    if args.fold:
        result["fold_step"] = run_task("ClothFold-v0", args.fold, totals, args.cloth)
    if args.samples:
        result["generated_sample"] = run_generation(args.samples, totals, args.cloth)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
