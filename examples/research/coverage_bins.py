"""TRTM's L1 by how crumpled each state is: is a dataset harder for the estimator, or are its states harder?

Each dataset is predicted as ``predict`` reads it by default (`estimator.evaluation.evaluate.predict_views`, the
fitted table and the fit to the depth) and each sample's TRTM L1 (scaled to a 0.3 m cloth, cm) is binned by the
true state's coverage (`clothlift.core.coverage.coverage_ratio`: the share of the flat cloth's area it covers; a
heap covers little). The mean of each bin, and each further dataset's bins weighted by the first's sample counts:
its error on states as crumpled as the first's. One JSON line per dataset, then one per reweighted dataset.

    python examples/research/coverage_bins.py --checkpoint CKPT data/cond_v3/clean data/eval_side0.3 data/eval_side0.6
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np
import torch

EDGES = (0.0, 0.3, 0.45, 0.6, 0.75, 1.01)
"""Coverage bin edges."""


def per_sample(est: Any, data: str) -> tuple[np.ndarray, np.ndarray]:
    """``(trtm_l1 (N,) cm, coverage (N,))`` of every sample of ``data`` for ``est`` (a `ClothStateEstimator`)."""
    from clothlift.core.coverage import coverage_ratio
    from clothlift.core.storage import open_dataset
    from estimator.dataset.views import views_of
    from estimator.evaluation.evaluate import predict_views
    from estimator.evaluation.metrics import per_sample_trtm_l1

    dataset = open_dataset(data, None)
    views = views_of(dataset)
    samples = [dataset[i] for i in range(len(dataset))]
    depth = np.stack([s.depth for s in samples]).astype(np.float32)
    true = est.in_labelling(np.stack([s.vertices for s in samples]).astype(np.float32))
    pred, _, _ = predict_views(est, depth, views, table="fit", fit=True)
    coverage = np.array([coverage_ratio(t, est.grid_n, float(side)) for t, side in zip(true, views.sides, strict=True)])
    return per_sample_trtm_l1(pred, true, views.sides) * 100, coverage


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("data", nargs="+", help="datasets; the first is the reference for the reweighting")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from estimator.inference.state_estimator import ClothStateEstimator

    est = ClothStateEstimator.from_checkpoint(args.checkpoint)
    edges = np.asarray(EDGES)
    rows = {}
    for data in args.data:
        error, coverage = per_sample(est, data)
        bins = np.digitize(coverage, edges[1:-1])
        rows[data] = (error, bins)
        print(json.dumps({"data": data, "n": len(error), "trtm_l1_cm": float(error.mean()),
                          "coverage_median": float(np.median(coverage)), "bins": [
                              {"coverage": [float(edges[b]), float(edges[b + 1])], "n": int((bins == b).sum()),
                               "trtm_l1_cm": float(error[bins == b].mean()) if (bins == b).any() else None}
                              for b in range(len(edges) - 1)]}), flush=True)
    reference, (base_error, base_bins) = args.data[0], rows[args.data[0]]
    for data in args.data[1:]:
        error, bins = rows[data]
        shared = [b for b in range(len(edges) - 1) if (bins == b).any() and (base_bins == b).any()]
        weights = np.array([(base_bins == b).sum() for b in shared], dtype=np.float64)
        means = np.array([error[bins == b].mean() for b in shared])
        reweighted = float((weights * means).sum() / weights.sum())
        print(json.dumps({"data": data, "reweighted_to": reference, "trtm_l1_cm": reweighted,
                          "ratio": reweighted / float(base_error.mean()),
                          "ratio_unweighted": float(error.mean() / base_error.mean())}), flush=True)


if __name__ == "__main__":
    main()
