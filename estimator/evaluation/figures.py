"""The thesis' figures from our own data, as matplotlib PNGs.

- ``fig4_1_predictions.png``: depth, the predicted mesh (wireframe) over the true one (grey surface), and
  the per-vertex error, for a few test samples.
- ``fig4_3_gat_vs_mlp.png``: the GAT and the MLP baseline on the same samples (needs a baseline checkpoint).
- ``fig4_4_message_passing.png``: the mesh decoded after the encoder and after each message-passing update.
- ``fig4_5_occlusion.png``: predictions with 0, 10, 25 and 40% of the cloth occluded by rectangles and blobs.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from clothlift.core.plotting import draw_depth, draw_mesh, mesh_limits, save_figure  # noqa: E402
from clothlift.core.storage import camera_of  # noqa: E402
from estimator.evaluation.evaluate import LEVELS, load_split, occluded_inputs, open_for_data  # noqa: E402
from estimator.evaluation.metrics import per_sample_mve  # noqa: E402


def write_figures(checkpoint: str | os.PathLike, data_dir: str | os.PathLike, out_dir: str | os.PathLike,
                  split: str = "test", baseline: str | os.PathLike | None = None, num_samples: int = 3,
                  seed: int = 0) -> list[Path]:
    """Write the figures for ``num_samples`` samples of a split chosen with ``seed``; return their paths.

    Fig. 4.3 needs ``baseline`` (an MLP checkpoint); Fig. 4.4 needs ``checkpoint``'s head to have message-passing
    updates (`estimator.network.archs.HeadSpec.message_passing`: a GAT).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    depth_all, truth_all, manifest = load_split(data_dir, split)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(depth_all), size=min(num_samples, len(depth_all)), replace=False))
    depth, truth = depth_all[pick], truth_all[pick]
    est = open_for_data(checkpoint, manifest, depth, data_dir)
    truth = est.in_labelling(truth)
    pred = est.model.meshes(depth)
    err = per_sample_mve(pred, truth) * 100
    n, k = est.grid_n, len(depth)
    paths = []

    fig = plt.figure(figsize=(9, 3 * k))
    for i in range(k):
        draw_depth(fig.add_subplot(k, 3, 3 * i + 1), depth[i], f"depth (sample {pick[i]})")
        draw_mesh(fig.add_subplot(k, 3, 3 * i + 2, projection="3d"), truth[i], pred[i], mesh_limits(truth[i], pred[i]),
              f"{est.model.spec.display_name} (wire) vs truth (grey): {err[i]:.2f} cm")
        ax = fig.add_subplot(k, 3, 3 * i + 3)
        im = ax.imshow(np.linalg.norm(pred[i] - truth[i], axis=-1).reshape(n, n) * 100, cmap="magma")
        ax.set_title("vertex error (cm), grid rows x cols", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046)
    paths.append(save_figure(fig, out / "fig4_1_predictions.png"))

    if baseline is not None:
        base = open_for_data(baseline, manifest, depth, data_dir)
        if base.labels != est.labels:
            raise ValueError(f"{checkpoint} predicts {est.labels} vertex labels but {baseline} predicts "
                             f"{base.labels}: compare models trained with the same --canonical-labels setting")
        models = [(est.model.spec.display_name, pred, "tab:blue"),
                  (base.model.spec.display_name, base.model.meshes(depth), "tab:red")]
        fig = plt.figure(figsize=(9, 3 * k))
        for i in range(k):
            draw_depth(fig.add_subplot(k, 3, 3 * i + 1), depth[i], f"depth (sample {pick[i]})")
            lim = mesh_limits(truth[i], *(p[i] for _, p, _ in models))
            for j, (name, p, color) in enumerate(models):
                e = float(np.linalg.norm(p[i] - truth[i], axis=-1).mean() * 100)
                draw_mesh(fig.add_subplot(k, 3, 3 * i + 2 + j, projection="3d"), truth[i], p[i], lim,
                      f"{name}: {e:.2f} cm", color)
        paths.append(save_figure(fig, out / "fig4_3_gat_vs_mlp.png"))

    if est.model.spec.message_passing:
        steps = est.model.meshes(depth[:1], all_steps=True)[:, 0]  # (L + 1, V, 3)
        shown = np.unique(np.linspace(0, len(steps) - 1, 8).round().astype(int))
        lim = mesh_limits(truth[0], *steps[shown])
        fig = plt.figure(figsize=(12, 6))
        for j, s in enumerate(shown):
            e = float(np.linalg.norm(steps[s] - truth[0], axis=-1).mean() * 100)
            draw_mesh(fig.add_subplot(2, 4, j + 1, projection="3d"), truth[0], steps[s], lim,
                  f"{'encoder' if s == 0 else f'after update {s}'}: {e:.2f} cm")
        paths.append(save_figure(fig, out / "fig4_4_message_passing.png"))

    camera = camera_of(manifest)
    far = None if camera is None else camera.zfar
    fig = plt.figure(figsize=(12, 3 * len(LEVELS)))
    for r, fraction in enumerate(LEVELS):
        for j, shape in enumerate(("rect", "blob")):
            x, achieved = occluded_inputs(depth[:1], fraction, shape, est.fill_value, est.config.cloth_z0, seed, far)
            p = est.model.meshes(x)[0]
            e = float(np.linalg.norm(p - truth[0], axis=-1).mean() * 100)
            draw_depth(fig.add_subplot(len(LEVELS), 4, 4 * r + 2 * j + 1), x[0],
                   f"{shape}, {achieved * 100:.0f}% of cloth occluded")
            draw_mesh(fig.add_subplot(len(LEVELS), 4, 4 * r + 2 * j + 2, projection="3d"), truth[0], p,
                  mesh_limits(truth[0], p), f"prediction: {e:.2f} cm")
    paths.append(save_figure(fig, out / "fig4_5_occlusion.png"))
    return paths
