"""Test error of checkpoints on depth images with Gaussian pixel noise of fixed standard deviations.

Measures what `clothlift train --depth-noise-std` buys: each checkpoint is evaluated on the same split with
the same noise draws (seeded), at every ``--stds`` level (metres). Prints one JSON line per checkpoint.

Usage (the figures of docs/results.md)::

    python examples/research/noise_robustness.py --data data/c1600 --checkpoints runs/lr633_2e-3/mlp_linear \
        runs/noise633/mlp_linear
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    from estimator.evaluation.evaluate import load_split, open_for_data
    from estimator.evaluation.metrics import mve_sym_cm
    from estimator.training.train import run_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--checkpoints", nargs="+", required=True, help="run directories or checkpoint paths")
    parser.add_argument("--split", default="test")
    parser.add_argument("--stds", type=float, nargs="+", default=[0.0, 0.002, 0.004, 0.008])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    depth, vertices, manifest = load_split(args.data, args.split)
    noise = np.random.default_rng(args.seed).standard_normal(depth.shape, dtype=np.float32)
    for path in args.checkpoints:
        checkpoint = run_checkpoint(path) if Path(path).is_dir() else path  # a run directory, or a checkpoint
        est = open_for_data(checkpoint, manifest, depth, args.data)
        truth = est.in_labelling(vertices)
        row = {"checkpoint": str(checkpoint), "split": args.split, "samples": len(depth)}
        for std in args.stds:
            error = mve_sym_cm(est.model.meshes(depth + std * noise, 64), truth)
            row[f"mve_sym_cm_at_{std * 1000:g}mm"] = round(error, 3)
        print(json.dumps(row))


if __name__ == "__main__":
    main()
