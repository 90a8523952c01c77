"""The fast fit to the depth against the prediction alone and the gradient-descent refinement.

On a rendered dataset (default: the 50 crumpled evaluation states of seed 5151, view 0), the shipped GAT's
predictions are scored as they are, after `estimator.inference.depth_fit.fit_to_depth` and (``--refine N``:
on the first N samples) after `estimator.inference.refine.refine_to_depth`: mve_sym (cm), TRTM's L1 (cm),
the silhouette error (%, against the observed mask) and the mean |error| of the hidden vertices (those under
another layer, cm), with the seconds a sample of each step (one torch thread). One JSON line a method.

    clothlift render assets/start_states/crumpled_eval --out data/eval5151_v1 --views 1
    MUJOCO_GL=egl python examples/research/depth_fit.py --data data/eval5151_v1 --refine 12
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from clothlift.core.camera import FLAT_TABLE
from clothlift.core.storage import open_dataset
from estimator.evaluation.metrics import per_sample_mve_sym, per_vertex_error_sym, silhouette_errors, trtm_l1_cm
from estimator.inference.depth_fit import DepthFitConfig, fit_to_depth
from estimator.inference.refine import refine_to_depth
from estimator.inference.state_estimator import ClothStateEstimator


def scores(pred: np.ndarray, truth: np.ndarray, depth: np.ndarray, camera, sides: np.ndarray) -> dict:
    """mve_sym_cm, trtm_l1_cm, silhouette_pct and hidden_mve_cm of ``pred (N, V, 3)`` against ``truth``."""
    planes = np.tile(np.asarray(FLAT_TABLE), (len(pred), 1))
    hidden = []
    errors = per_vertex_error_sym(pred, truth)
    for t, e in zip(truth, errors, strict=True):
        # a vertex is hidden when another lies over it: within 1 cm in xy and more than 4 mm higher
        gap = np.linalg.norm(t[None, :, :2] - t[:, None, :2], axis=-1)
        above = (gap < 0.01) & (t[None, :, 2] > t[:, None, 2] + 0.004)
        under = above.any(axis=1)
        hidden.append(e[under].mean() if under.any() else np.nan)
    return {"mve_sym_cm": float(per_sample_mve_sym(pred, truth).mean() * 100),
            "trtm_l1_cm": trtm_l1_cm(pred, truth, sides),
            "silhouette_pct": float(silhouette_errors(pred, depth, [camera] * len(pred), planes).mean()),
            "hidden_mve_cm": float(np.nanmean(hidden) * 100)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/eval5151_v1")
    parser.add_argument("--refine", type=int, default=0, metavar="N", help="also the refinement on N samples")
    parser.add_argument("--iterations", type=int, default=DepthFitConfig.iterations)
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = open_dataset(args.data)
    depth, truth = data.arrays()
    sides = data.cloth_sides()
    est = ClothStateEstimator.default()
    camera = est.camera
    started = time.perf_counter()
    pred = np.concatenate([est.predict(d, table="nominal", fit=False) for d in depth])
    predict_s = (time.perf_counter() - started) / len(depth)
    config = DepthFitConfig(iterations=args.iterations)
    started = time.perf_counter()
    fitted = np.concatenate([fit_to_depth(p[None], d[None], camera, est.model.template, config)
                             for p, d in zip(pred, depth, strict=True)])
    fit_s = (time.perf_counter() - started) / len(depth)
    print(json.dumps({"method": "predict", "n": len(pred), "s_per_sample": predict_s,
                      **scores(pred, truth, depth, camera, sides)}))
    print(json.dumps({"method": "predict + fit_to_depth", "n": len(pred), "s_per_sample": fit_s,
                      "iterations": config.iterations, **scores(fitted, truth, depth, camera, sides)}))
    if args.refine:
        n = args.refine
        started = time.perf_counter()
        refined = refine_to_depth(pred[:n], depth[:n], camera, est.model.template)
        refine_s = (time.perf_counter() - started) / n
        for name, p in (("predict", pred[:n]), ("predict + fit_to_depth", fitted[:n]),
                        ("predict + refine_to_depth", refined)):
            print(json.dumps({"method": name, "n": n, "subset": True,
                              **({"s_per_sample": refine_s} if name.endswith("refine_to_depth") else {}),
                              **scores(p, truth[:n], depth[:n], camera, sides[:n])}))


if __name__ == "__main__":
    main()
