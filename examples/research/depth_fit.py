"""Fits of the predicted mesh to the depth, clean, with an arm in view and with missing pixels.

On a generated dataset (every sample, or the first ``--samples``), the shipped GAT's network meshes are fitted
by each variant of ``--variants`` (a JSON object: name -> `DepthFitConfig` fields, ``{"refine": {...}}`` for
`RefineConfig` fields, or null for the network's mesh alone) on three inputs: the clean depth; an **arm**, a
band `ARM_WIDTH` wide from a random image border point to the cloth's centre, `ARM_ABOVE` nearer the camera
than the table (a robot's arm reaching in); and 3 % of the pixels **missing** (half at depth edges,
`estimator.dataset.occlusion.drop_pixels`). Each gives mve_sym (cm), TRTM's L1 (cm), the edge strain (median
over samples of the mean |edge / rest - 1|), the silhouette error (%, against the clean image's cloth) and the
milliseconds of a `predict` (network and fit, one torch thread); ``arm_x`` and ``missing_x`` are the mve_sym
ratios to the clean input. One JSON line a variant.

    clothlift generate --out data/fresh_9302 --samples 100 --seed 9302 --workers 2
    MUJOCO_GL=egl python examples/research/depth_fit.py --data data/fresh_9302
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
import torch

from clothlift.core.camera import FLAT_TABLE, CameraModel
from clothlift.core.storage import open_dataset
from clothlift.core.table import cloth_mask
from estimator.dataset.occlusion import drop_pixels
from estimator.evaluation.metrics import edge_strain, per_sample_mve_sym, silhouette_errors, trtm_l1_cm
from estimator.inference.depth_fit import DepthFitConfig, RefineConfig
from estimator.inference.state_estimator import ClothStateEstimator

ARM_WIDTH = 0.08
"""Width (m, on the table) of the arm band."""
ARM_ABOVE = 0.5
"""How much nearer the camera than the table the arm is (m)."""
DEFAULT_VARIANTS = '{"none": null, "fast": {}}'


def with_arm(depth: np.ndarray, camera: CameraModel, seed: int = 0) -> np.ndarray:
    """``depth (N, H, W)`` (m) with an arm band from a random border point (``default_rng([seed, i])``) to the
    centre of each image's cloth pixels."""
    out = depth.copy()
    h, w = depth.shape[1:]
    metres_per_pixel = 2 * float(camera.position[2]) / (camera.fx + camera.fy)  # on the table
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    for i, image in enumerate(out):
        rng = np.random.default_rng([seed, i])
        cloth, _ = cloth_mask(image, camera, np.asarray(FLAT_TABLE))
        r, c = np.nonzero(cloth)
        centre = np.array([r.mean(), c.mean()])
        side, t = rng.integers(4), rng.uniform(0, 1)
        start = np.array([(0.0, t * w), (h - 1.0, t * w), (t * h, 0.0), (t * h, w - 1.0)][side])
        along = start - centre
        d = np.stack([rows - centre[0], cols - centre[1]], axis=-1)
        s = np.clip(d @ along / (along @ along), 0.0, 1.0)
        distance = np.linalg.norm(d - s[..., None] * along, axis=-1)
        table = float(np.percentile(image[image > 0], 99))
        image[distance <= ARM_WIDTH / metres_per_pixel / 2] = table - ARM_ABOVE
    return out


def fit_option(spec: dict[str, Any] | None) -> bool | DepthFitConfig | RefineConfig:
    """A variant's ``fit=`` of `ClothStateEstimator.predict`."""
    if spec is None:
        return False
    if "refine" in spec:
        return RefineConfig(**spec["refine"])
    return DepthFitConfig(**spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/fresh_9302")
    parser.add_argument("--samples", type=int, default=None, help="the first N samples [default: all]")
    parser.add_argument("--variants", default=DEFAULT_VARIANTS, help=f"JSON [default: {DEFAULT_VARIANTS}]")
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = open_dataset(args.data)
    depth, truth = data.arrays()
    sides = data.cloth_sides()
    n = len(depth) if args.samples is None else args.samples
    depth, truth, sides = depth[:n], truth[:n], sides[:n]
    est = ClothStateEstimator.default()
    camera = est.camera
    assert camera is not None
    inputs = {"clean": depth, "arm": with_arm(depth, camera), "missing": drop_pixels(depth, 0.03)}
    planes = np.tile(np.asarray(FLAT_TABLE), (n, 1))
    for name, spec in json.loads(args.variants).items():
        fit = fit_option(spec)
        row: dict[str, Any] = {"variant": name, "n": n, "fit": spec}
        for key, images in inputs.items():
            started = time.perf_counter()
            pred = np.concatenate([est.predict(image, table="nominal", fit=fit) for image in images])
            row[key] = {"mve_sym_cm": float(per_sample_mve_sym(pred, truth).mean() * 100),
                        "trtm_l1_cm": trtm_l1_cm(pred, truth, sides), "edge_strain": edge_strain(pred, sides),
                        "silhouette_pct": float(silhouette_errors(pred, depth, [camera] * n, planes).mean()),
                        "predict_ms": 1000 * (time.perf_counter() - started) / n}
        row["arm_x"] = row["arm"]["mve_sym_cm"] / row["clean"]["mve_sym_cm"]
        row["missing_x"] = row["missing"]["mve_sym_cm"] / row["clean"]["mve_sym_cm"]
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
