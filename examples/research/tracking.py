"""The tracked estimate against the single-image one, step by step, in scripted episodes.

Runs a task's scripted policy on ``--obs-mode`` (``mesh_tracked`` by default) for ``--episodes`` episodes (the
shipped evaluation set: episode k from state k, seed ``--seed`` + k; ``--start flat``: fresh flat starts of those
seeds) and after every action scores, against the true state, the observed mesh and the single-image estimate
of the same depth image (`ClothStateEstimator.predict`, its default fit): mve_sym (cm). One JSON line an episode
(its final score and success, the per-step errors, the tracked estimate's sources), then the summary: mean
final score, success rate, the mean step errors and the share of steps that kept the carried mesh.

    MUJOCO_GL=egl python examples/research/tracking.py --env ClothFold-v0 --episodes 50
    MUJOCO_GL=egl python examples/research/tracking.py --env ClothFold-v0 --episodes 10 --start flat --seed 7000
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import cloth_env  # noqa: F401  (registers the tasks)
from cloth_env.envs.policies import make_policy
from estimator.evaluation.metrics import per_sample_mve_sym


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="ClothFold-v0")
    parser.add_argument("--obs-mode", default="mesh_tracked")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--start", choices=("eval", "flat", "cache"), default="eval")
    args = parser.parse_args()
    env = gym.make(args.env, obs_mode=args.obs_mode, start_states=args.start)
    task = env.unwrapped
    policy = make_policy("scripted", env)
    from estimator.inference.state_estimator import ClothStateEstimator

    single = task.estimator.estimator if task.estimator is not None else ClothStateEstimator.default()
    scores, successes, observed, alone_errors, sources = [], [], [], [], []
    started = time.perf_counter()
    for k in range(args.episodes):
        seed = args.seed + k
        obs, info = env.reset(seed=seed, options={"start_index": k} if args.start == "eval" else None)
        policy.reset(seed)  # type: ignore[attr-defined]
        done, episode = False, {"observed": [], "single_image": [], "sources": []}
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            done = terminated or truncated
            truth = task.sim.vertices()[None]
            mesh = task.layout.split(obs)["mesh"][None]
            alone = single.predict(task.observed_depth(), table="nominal", cloth_side=task.sim.cloth.side)
            episode["observed"].append(float(per_sample_mve_sym(mesh, truth)[0] * 100))
            episode["single_image"].append(float(per_sample_mve_sym(alone, truth)[0] * 100))
            episode["sources"].append(info.get("estimate_source", "image"))
        scores.append(float(info["score"]))
        successes.append(bool(info["is_success"]))
        observed += episode["observed"]
        alone_errors += episode["single_image"]
        sources += episode["sources"]
        print(json.dumps({"episode": k, "seed": seed, "score": scores[-1], "success": successes[-1], **episode}),
              flush=True)
    print(json.dumps({"env": args.env, "obs_mode": args.obs_mode, "start": args.start, "episodes": args.episodes,
                      "mean_final_score": float(np.mean(scores)), "success_rate": float(np.mean(successes)),
                      "step_mve_sym_cm": float(np.mean(observed)),
                      "single_image_step_mve_sym_cm": float(np.mean(alone_errors)),
                      "steps": len(observed), "carried_share": float(np.mean([s == "carried" for s in sources])),
                      "seconds": time.perf_counter() - started}), flush=True)


if __name__ == "__main__":
    main()
