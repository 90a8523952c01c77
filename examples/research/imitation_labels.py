"""Can a learner tell the expert's labels from what it reads? Held-out accuracy of the pointer actor on a round file.

A ``round_K.npz`` of ``clothlift train-policy`` holds the learner's observations, what the expert read and its
labels. This script fits a fresh pointer actor (`cloth_env.envs.pointer_policy`) on 80 % of the labels and reports,
on the other 20 %: the share of picks on the expert's vertex, of places on its vertex (``vertex`` anchor), and the
mean distance (cm) between the actor's and the expert's pick and place points. ``--relabel`` replaces the labels
by the task's scripted policy on the learner's own observations (``flatten``: it keeps no state) and also reports
how far those picks lie from the file's.

    python examples/research/imitation_labels.py --env ClothFlatten-v0 --obs-mode mesh_estimated \\
        --anchor picked runs/flatten_demos/round_0.npz [--relabel] [--epochs 40] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import TD3

import cloth_env  # noqa: F401  (registers the tasks)
from cloth_env.envs.imitation import clone
from cloth_env.envs.pointer_policy import PointerPolicy, pointer_layout, pointer_targets
from cloth_env.envs.policies import make_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rounds", nargs="+", help="round_K.npz files of one run")
    parser.add_argument("--env", default="ClothFlatten-v0")
    parser.add_argument("--obs-mode", default="mesh_estimated")
    parser.add_argument("--anchor", default="picked", choices=("picked", "vertex"))
    parser.add_argument("--relabel", action="store_true", help="label with the scripted policy on the observations")
    parser.add_argument("--epochs", type=int, default=40)
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument("--json", default=None, help="write the figures here too")
    args = parser.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(1)
    env = gym.make(args.env, obs_mode=args.obs_mode, start_states="eval")
    env.reset(seed=0)
    parts = [dict(np.load(path)) for path in args.rounds]
    data = {key: np.concatenate([p[key] for p in parts]) for key in ("observations", "labels", "workspaces")}
    figures: dict[str, float | int | str] = {"env": args.env, "labels": len(data["labels"]),
                                             "source": "scripted on the observation" if args.relabel else "file"}
    if args.relabel:
        if args.env != "ClothFlatten-v0":
            parser.error("--relabel needs a scripted policy that keeps no state: ClothFlatten-v0's")
        scripted = make_policy("scripted", env)
        relabelled = np.stack([scripted(o) for o in data["observations"]]).astype(np.float32)
        apart = np.linalg.norm((relabelled[:, :2] - data["labels"][:, :2]) * data["workspaces"][:, None], axis=1)
        figures |= {"relabel_pick_apart_median_cm": float(np.median(apart) * 100),
                    "relabel_pick_within_3cm": float(np.mean(apart < 0.03))}
        data["labels"] = relabelled
    model = TD3(PointerPolicy, env, device="cpu", seed=0, policy_kwargs={
        "net_arch": {"pi": [64], "qf": [16]}, "pointer": {**pointer_layout(env, args.anchor), "width": 64}})
    actor = model.actor
    x = torch.as_tensor(data["observations"], dtype=torch.float32)
    targets = {k: torch.as_tensor(v) for k, v in pointer_targets(actor, data["observations"], data["labels"],
                                                                 data["workspaces"]).items()}
    order = np.random.default_rng(0).permutation(len(x))
    test, train = torch.as_tensor(order[:len(x) // 5]), order[len(x) // 5:]
    started = time.perf_counter()
    clone(model, {key: value[train] for key, value in data.items()}, args.epochs, 64, args.lr, seed=0)
    with torch.no_grad():
        encoded = actor.encode(x[test])
        picks = actor.pick_logits(encoded).argmax(-1)
        places = actor.place_heads(encoded, targets["pick"][test])[0].argmax(-1)
        actions = actor(x[test]).numpy()
    labels, workspace = data["labels"][test.numpy()], data["workspaces"][test.numpy(), None]
    points = (actions - labels).reshape(len(labels), 2, -1, 2) * workspace[..., None, None]
    figures |= {"test_labels": len(test), "fit_seconds": time.perf_counter() - started,
                "pick_on_expert_vertex": float((picks == targets["pick"][test]).float().mean()),
                "place_on_expert_vertex": float((places == targets["place"][test]).float().mean()),
                "pick_apart_mean_cm": float(np.linalg.norm(points[:, 0], axis=-1).mean() * 100),
                "place_apart_mean_cm": float(np.linalg.norm(points[:, 1], axis=-1).mean() * 100)}
    print(json.dumps(figures, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=1)


if __name__ == "__main__":
    main()
