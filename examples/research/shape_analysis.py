"""Where the shipped estimators' error sits, label-free: the "Estimator on fresh data" figures
of docs/results.md.

On every sample of a dataset (e.g. fresh data no model was trained on), writes three JSON files to
``--out``:

- ``eval200_references.json``: ``mve_cm``, ``mve_sym_cm`` and ``p2s_cm`` of two shape-free guesses, the flat
  template and the data's mean shape, each moved to every sample's true centroid (x, y; the mean shape in z too);
- ``p2s_directions_eval200.json``: per checkpoint, the mean distance of its predicted vertices to the true
  surface, and of the true vertices to its predicted surface, all and split into the vertices the camera
  sees and those under other layers (`clothlift.core.camera.visible_vertices`, two cloth radii);
- ``label_offset_eval200.json``: per checkpoint, after the best grid symmetry, how far on the cloth (metres
  of template) the label of the predicted vertex nearest to each true vertex lies from the true label.

    python examples/research/shape_analysis.py --data data/eval200 --out docs/results
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from estimator.network.archs import ARCHS


def references(vertices: np.ndarray, side: float) -> dict[str, dict[str, float]]:
    """Errors of the flat template and of the mean shape placed at each sample's true centroid."""
    from clothlift.core.grid import TemplateGraph
    from estimator.evaluation.metrics import per_sample_mve, per_sample_mve_sym, per_sample_p2s

    n = int(round(np.sqrt(vertices.shape[1])))
    centroid = vertices.mean(1, keepdims=True)
    flat = np.broadcast_to(TemplateGraph(n, side).vertices, vertices.shape).copy()
    flat[..., :2] += centroid[..., :2]
    mean = vertices.mean(0, keepdims=True)
    mean_shape = mean - mean.mean(1, keepdims=True) + centroid
    return {name: {"mve_cm": float(per_sample_mve(guess, vertices).mean() * 100),
                   "mve_sym_cm": float(per_sample_mve_sym(guess, vertices).mean() * 100),
                   "p2s_cm": float(per_sample_p2s(guess, vertices).mean() * 100)}
            for name, guess in (("flat template at the true centroid", flat),
                                ("mean shape at the true centroid", mean_shape))}


def directions(pred: np.ndarray, vertices: np.ndarray, visible: np.ndarray) -> dict[str, float]:
    """The two halves of ``p2s_cm`` (cm), the true-to-predicted one split by visibility."""
    from clothlift.core.grid import grid_faces
    from estimator.evaluation.metrics import point_to_mesh_distance

    faces = torch.from_numpy(grid_faces(int(round(np.sqrt(vertices.shape[1])))))
    pair = [(torch.as_tensor(p[None], dtype=torch.float64), torch.as_tensor(t[None], dtype=torch.float64))
            for p, t in zip(pred, vertices, strict=True)]
    true_to_pred = np.concatenate([point_to_mesh_distance(t, p, faces).numpy() for p, t in pair])
    pred_to_true = np.concatenate([point_to_mesh_distance(p, t, faces).numpy() for p, t in pair])
    return {"pred_vertices_to_true_surface_cm": float(pred_to_true.mean() * 100),
            "true_vertices_to_pred_surface_cm": float(true_to_pred.mean() * 100),
            "true_seen_vertices_to_pred_surface_cm": float(true_to_pred[visible].mean() * 100),
            "true_hidden_vertices_to_pred_surface_cm": float(true_to_pred[~visible].mean() * 100)}


def label_offsets(pred: np.ndarray, vertices: np.ndarray, side: float) -> dict[str, float]:
    """How far on the cloth the label of the nearest predicted vertex lies from each true vertex's label."""
    from clothlift.core.grid import TemplateGraph, grid_symmetries
    from estimator.evaluation.metrics import best_symmetry

    n = int(round(np.sqrt(vertices.shape[1])))
    uv, perms = TemplateGraph(n, side).vertices[:, :2], grid_symmetries(n)
    offsets = []
    for p, t, k in zip(pred, vertices, best_symmetry(pred, vertices), strict=True):
        p = p[perms[k]]
        nearest = np.linalg.norm(t[:, None] - p[None], axis=2).argmin(1)
        offsets.append(np.linalg.norm(uv - uv[nearest], axis=1))
    offsets = np.concatenate(offsets)
    return {"label_offset_mean_cm": float(offsets.mean() * 100),
            "label_offset_median_cm": float(np.median(offsets) * 100),
            "share_within_one_edge": float((offsets <= side / (n - 1) + 1e-9).mean())}


def main() -> None:
    from clothlift.core.camera import visible_vertices
    from estimator.evaluation.evaluate import load_split, open_for_data

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="all")
    parser.add_argument("--checkpoints", nargs="+", default=[f"assets/estimator_{arch}.safetensors" for arch in ARCHS])
    parser.add_argument("--names", nargs="+", default=list(ARCHS))
    parser.add_argument("--out", default="docs/results")
    args = parser.parse_args()
    torch.set_num_threads(1)
    depth, vertices, manifest = load_split(args.data, args.split)
    side = float(manifest["cloth_side"])
    visible = visible_vertices(vertices, depth, manifest["camera"], tolerance=2 * float(manifest["cloth_radius"]))
    sides: dict[str, dict] = {"directions": {"data": f"{args.data} [{args.split}], {len(depth)} samples",
                                             "visible_fraction": float(visible.mean())}, "offsets": {}}
    for name, checkpoint in zip(args.names, args.checkpoints, strict=True):
        pred = open_for_data(checkpoint, manifest, depth, args.data).model.meshes(depth, 64)
        sides["directions"][name] = directions(pred, vertices, visible)
        sides["offsets"][name] = label_offsets(pred, vertices, side)
    out = Path(args.out)
    for file, result in (("eval200_references.json", references(vertices, side)),
                         ("p2s_directions_eval200.json", sides["directions"]),
                         ("label_offset_eval200.json", sides["offsets"])):
        (out / file).write_text(json.dumps(result, indent=1))
        print(file, json.dumps(result))


if __name__ == "__main__":
    main()
