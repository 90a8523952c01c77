"""Evaluation: ``l1``, ``mve_cm``, ``mve_sym_cm`` and ``p2s_cm`` on a split, clean and under occlusion.

Each sample is read as it was recorded (`load_views`): with its own camera where it records one that is not the
checkpoint's training camera, with its cloth side where that is not the checkpoint's, and on a table chosen by
``table`` (`READ_TABLES`):

- ``"nominal"``: the rig's assumption, the table top at z = 0 of the frame the camera's pose is given in; the
  table plane a view records is not used for the prediction. The prediction is in that (the rig's) frame and is
  scored against the labels moved into the rig's frame with the recorded true plane
  (`clothlift.core.camera.table_frame`), so a table that is not at z = 0 costs what it costs a real rig. Samples
  over the flat table ``(0, 0, 1, 0)`` (every generated sample, format-1 data) are scored as they are stored.
- ``"fit"``: the plane fitted to each image (`ClothStateEstimator.table_planes`, camera expressed in the fitted
  table's frame); the prediction is in the fitted table's frame and is scored against the stored labels, which
  are in the true table's frame. An image where the fit fails is read on the nominal table (``table_fit``
  counts them).

Samples are predicted by `ClothStateEstimator.predict` with its fit (``fit``, the fast fit by default), in groups
that share camera and side (one model call an image where the table is fitted); the network's meshes alone
(``fit=False``) of samples with the training camera, the checkpoint's side and the nominal table come from
`EstimatorModel.meshes` in batches.

Occlusion covers 10, 25 and 40% of each image's cloth area (`estimator.dataset.occlusion`) with one occluder of
each shape in `SHAPES`: a rectangle or a non-rectangular blob, erased and filled like training cutout (the
model's depth mean), or an arm reaching in from the image border, a nearer surface the camera sees. Masks are
repeatable: the same ``seed`` occludes the same pixels for every checkpoint, so models are compared on
identical inputs. The occluders find the cloth as a top-down camera sees it (nearer than the table's depth), so
on tilted views their fractions are approximate.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from clothlift.core.camera import FLAT_TABLE, CameraModel, table_frame, to_table_frame, visible_vertices
from clothlift.core.storage import camera_of, open_dataset
from clothlift.core.table import TableFitError, camera_in_table_frame
from estimator.dataset.occlusion import SHAPES, drop_pixels, occlude
from estimator.dataset.views import Views, views_of
from estimator.evaluation.metrics import (
    edge_strain,
    per_sample_trtm_l1,
    per_vertex_error_sym,
    silhouette_errors,
    summary,
)
from estimator.inference.depth_fit import DepthFitConfig, RefineConfig
from estimator.inference.state_estimator import READ_TABLES, TABLE_MODES, ClothStateEstimator, FitOption

COVERAGE_BINS = (0.0, 0.3, 0.45, 0.6, 0.75, 1.01)
"""Edges of the crumpling bins: a true state's coverage (`clothlift.core.coverage.coverage_ratio`, its projected
area over the flat cloth's; a heap covers little)."""
TRTM_MIX = (0.13, 0.41, 0.26, 0.16, 0.04)
"""The share of TRTM's published simulated test set in each of `COVERAGE_BINS` (median coverage 0.44): figures
weighted by it compare with TRTM's at the same crumpling."""
LEVELS = (0.0, 0.10, 0.25, 0.40)
MISSING_SHARES = (0.03, 0.10)
"""Shares of an image's pixels made missing (0) in the ``missing`` rows, half of them at depth edges."""


def cloth_threshold(z0: float) -> float:
    """Depth margin (metres) above the table that counts as cloth: half the template height, 0.5 to 3 mm."""
    return float(np.clip(0.5 * z0, 5e-4, 3e-3))


def load_split(data_dir: str | os.PathLike, split: str, max_samples: int | None = None
               ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Depth ``(N, H, W)``, vertices ``(N, V, 3)`` (float32 metres) and the manifest of a split (``"all"``:
    every sample, e.g. of a dataset that no model was trained on). An empty split is a `DatasetError` that
    says what to do."""
    from clothlift.core.storage import DatasetError

    dataset = open_dataset(data_dir, None if split == "all" else split)
    if len(dataset) == 0:  # a small dataset can leave a split empty (splits are drawn per sequence)
        splits = dataset.manifest["splits"]
        held = "/".join(s for s, indices in splits.items() if indices)
        raise DatasetError(f"split {split!r} of {data_dir} is empty ({dataset.manifest['num_samples']} samples, "
                           f"all in {held}): pass --split all (split='all') to evaluate every sample, or generate "
                           "more samples")
    if max_samples is not None:
        dataset = dataset.subset(slice(0, max_samples))
    depth, vertices = dataset.arrays()
    return depth, vertices, dataset.manifest


def load_views(data_dir: str | os.PathLike, split: str, max_samples: int | None = None
               ) -> tuple[np.ndarray, list[CameraModel | None], np.ndarray]:
    """Each sample's cloth side ``(N,)`` (m), camera as the rig knows it (the manifest's where the sample
    records none; None without either) and table plane ``(N, 4)``, in `load_split`'s order
    (`estimator.dataset.views.views_of`)."""
    dataset = open_dataset(data_dir, None if split == "all" else split)
    if max_samples is not None:
        dataset = dataset.subset(slice(0, max_samples))
    views = views_of(dataset)
    return views.sides, views.cameras, views.planes


def rig_frame(points: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Points ``(N, V, 3)`` (m) of each sample's table frame in the rig's frame, where its table is
    ``planes[i]`` ``(N, 4)`` (inverse of `clothlift.core.camera.to_table_frame`); samples on the flat table are
    returned unchanged. Same dtype as ``points``."""
    out = np.array(points, copy=True)
    for i in np.flatnonzero(~np.all(planes == np.asarray(FLAT_TABLE), axis=1)):
        rotation, translation = table_frame(planes[i])
        out[i] = (np.asarray(points[i], dtype=np.float64) @ rotation.T + translation).astype(out.dtype)
    return out


def table_frames(points: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Points ``(N, V, 3)`` (m) of the rig's frame in each sample's table frame (`to_table_frame` of
    ``planes[i]``); samples on the flat table are returned unchanged. Same dtype as ``points``."""
    out = np.array(points, copy=True)
    for i in np.flatnonzero(~np.all(planes == np.asarray(FLAT_TABLE), axis=1)):
        out[i] = to_table_frame(points[i], planes[i]).astype(out.dtype)
    return out


def own_camera(est: ClothStateEstimator, camera: CameraModel | None) -> CameraModel | None:
    """``camera`` where it sees the scene differently from the checkpoint's training camera, else None (also
    when either is None: the sample is read as the training camera sees it)."""
    if camera is None or est.camera is None or not est.camera.view_differences(camera):
        return None
    return camera


def _groups(est: ClothStateEstimator, views: Views) -> list[tuple[CameraModel | None, float | None, np.ndarray]]:
    """``(camera or None, side or None, indices)`` of the samples that share their camera and side (None: the
    checkpoint's), in order of first appearance."""
    groups: dict[tuple[bytes, float], tuple[CameraModel | None, float | None, list[int]]] = {}
    for i, (camera, side) in enumerate(zip(views.cameras, views.sides, strict=True)):
        cam = own_camera(est, camera)
        own_side = None if abs(float(side) - est.config.cloth_side) <= 1e-6 else float(side)
        key = (b"" if cam is None else cam.pack().tobytes(), -1.0 if own_side is None else own_side)
        groups.setdefault(key, (cam, own_side, []))[2].append(i)
    return [(cam, side, np.asarray(indices)) for cam, side, indices in groups.values()]


def predict_views(est: ClothStateEstimator, depth: np.ndarray, views: Views, table: str = "nominal",
                  batch_size: int = 64, fit: FitOption = False, symmetries: int = 1
                  ) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Predict every sample as it was recorded.

    Args:
        est: the estimator (on ``device``).
        depth: ``(N, H, W)`` float32 metres, each image from its sample's camera.
        views: each sample's camera, side and true table (`load_views`).
        table: ``"nominal"`` (the table at z = 0 of the rig's frame) or ``"fit"`` (fitted to each image).
        batch_size: images a model call.
        fit: the fit of each prediction to its depth, as `ClothStateEstimator.predict` takes it.
        symmetries: average over this many turns of the world (`estimator.inference.symmetries`; 1: none).

    Returns:
        ``(pred, planes, failures)``: ``(N, V, 3)`` float32 metres, in the rig's frame (``"nominal"``) or each
        image's fitted table frame (``"fit"``); the fitted planes ``(N, 4)`` in the rig's frame (None with
        ``"nominal"``); the number of images whose fit failed (read on the nominal table, plane ``(0, 0, 1, 0)``).
    """
    if table not in READ_TABLES:
        raise ValueError(f"table must be one of {READ_TABLES}, got {table!r}")
    pred = np.empty((len(depth), est.grid_n ** 2, 3), dtype=np.float32)
    planes = np.tile(np.asarray(FLAT_TABLE, dtype=np.float64), (len(depth), 1)) if table == "fit" else None
    failures = 0
    for camera, side, indices in _groups(est, views):
        if table == "nominal" and camera is None and side is None and fit is False and symmetries == 1:
            pred[indices] = est.model.meshes(depth[indices], batch_size)
            continue
        if planes is not None:
            for i in indices:
                try:
                    planes[i] = est.table_planes(depth[i], camera, "fit")[0]
                except TableFitError:
                    failures += 1
        for start in range(0, len(indices), batch_size):
            chunk = indices[start:start + batch_size]
            spec: str | np.ndarray = "nominal" if planes is None else planes[chunk]
            pred[chunk] = np.asarray(est.predict(depth[chunk], camera, table=spec, cloth_side=side, fit=fit,
                                                 symmetries=symmetries))
    return pred, planes, failures


def scored_labels(vertices: np.ndarray, views: Views, table: str) -> np.ndarray:
    """The labels ``(N, V, 3)`` (m) in the frame `predict_views` predicts in: the rig's frame for ``"nominal"``
    (`rig_frame` of the true planes), the stored table frame for ``"fit"``."""
    return rig_frame(vertices, views.planes) if table == "nominal" else vertices


def in_true_table_frame(pred: np.ndarray, views: Views, fitted: np.ndarray | None) -> np.ndarray:
    """Predictions of `predict_views` ``(N, V, 3)`` (m) moved into each sample's true table frame: from the
    rig's frame (``fitted`` None) or from the fitted table's frame (``fitted`` ``(N, 4)``, rig's frame)."""
    rig = pred if fitted is None else rig_frame(pred, fitted)
    return table_frames(rig, views.planes)


def open_for_data(checkpoint: str | os.PathLike, manifest: dict[str, Any], depth: np.ndarray,
                  data_dir: str | os.PathLike) -> ClothStateEstimator:
    """Load a checkpoint and check it against a dataset (template size, cloth size; image size and camera for
    framing ``"camera"`` checkpoints, which read their training camera only)."""
    est = ClothStateEstimator.from_checkpoint(checkpoint)
    any_camera = est.config.framing == "cloth"  # each sample's camera is passed to predict
    est.check_fits(grid_n=int(manifest["grid_n"]), image_size=None if any_camera else tuple(depth.shape[1:]),
                   cloth_side=manifest.get("cloth_side"), camera=None if any_camera else camera_of(manifest),
                   target=f"dataset {data_dir}")
    return est


def visibility_errors(pred: np.ndarray, vertices: np.ndarray, depth: np.ndarray, manifest: dict[str, Any],
                      cameras: list[CameraModel] | None = None, scored: np.ndarray | None = None
                      ) -> dict[str, float] | None:
    """``mve_sym`` split into the vertices the camera sees and those hidden under other layers.

    Args:
        pred, vertices: ``(N, V, 3)`` predicted and true positions (m).
        depth: ``(N, H, W)`` the depth images (m) the truth was rendered to.
        manifest: the dataset manifest (its ``camera`` and ``cloth_radius``).
        cameras: each sample's camera in the frame of ``vertices`` (the true table's); None: the manifest's.
        scored: ``(N, V, 3)`` the labels ``pred`` is scored against where they are in another frame than
            ``vertices`` (m); None: ``vertices``.

    Returns:
        ``{"visible_fraction", "mve_sym_visible_cm", "mve_sym_hidden_cm"}``, or None when the manifest has
        no camera or cloth radius.
    """
    camera, radius = camera_of(manifest), manifest.get("cloth_radius")
    if (camera is None and cameras is None) or radius is None:
        return None
    tolerance = 2 * float(radius)
    if cameras is None:
        assert camera is not None
        visible = visible_vertices(vertices, depth, camera, tolerance=tolerance)
    else:
        visible = np.concatenate([visible_vertices(vertices[i:i + 1], depth[i:i + 1], c, tolerance=tolerance)
                                  for i, c in enumerate(cameras)]) if len(cameras) else np.zeros((0, 0), bool)
    error = per_vertex_error_sym(pred, vertices if scored is None else scored) * 100
    return {"visible_fraction": float(visible.mean()),
            "mve_sym_visible_cm": float(error[visible].mean()) if visible.any() else float("nan"),
            "mve_sym_hidden_cm": float(error[~visible].mean()) if (~visible).any() else float("nan")}


def fit_record(fit: FitOption) -> dict[str, Any]:
    """What ``fit=`` of `ClothStateEstimator.predict` ran: ``{"method": "fast" | "refine" | "none", "config": its
    settings (None for "none")}``."""
    from dataclasses import asdict

    if fit is False:
        return {"method": "none", "config": None}
    if isinstance(fit, RefineConfig):
        return {"method": "refine", "config": asdict(fit)}
    return {"method": "fast", "config": asdict(fit if isinstance(fit, DepthFitConfig) else DepthFitConfig())}


def crumpling(pred: np.ndarray, labels: np.ndarray, vertices: np.ndarray, sides: np.ndarray, grid_n: int
              ) -> dict[str, Any]:
    """TRTM's L1 by how crumpled the true states are: ``{"bins": [{"coverage": [lo, hi], "n", "trtm_l1_cm"}, ...],
    "trtm_mix": {"trtm_l1_cm", "weights", "missing_bins"}}``, the bins of `COVERAGE_BINS` and their means weighted
    by `TRTM_MIX` (over the bins that hold samples, the weights renormalised; ``missing_bins`` names the others).

    Args:
        pred, labels: ``(N, V, 3)`` predictions and the labels they are scored against (m).
        vertices: ``(N, V, 3)`` the true states in their table frame (m), whose coverage bins them.
        sides: ``(N,)`` cloth sides (m).
        grid_n: vertices per cloth side.
    """
    from clothlift.core.coverage import coverage_ratio

    error = per_sample_trtm_l1(pred, labels, sides) * 100
    coverage = np.array([coverage_ratio(v, grid_n, float(side)) for v, side in zip(vertices, sides, strict=True)])
    edges = np.asarray(COVERAGE_BINS)
    bins = np.digitize(coverage, edges[1:-1])
    rows = [{"coverage": [float(edges[b]), float(edges[b + 1])], "n": int((bins == b).sum()),
             "trtm_l1_cm": float(error[bins == b].mean()) if (bins == b).any() else None}
            for b in range(len(edges) - 1)]
    held = [b for b, row in enumerate(rows) if row["n"]]
    weights = np.asarray(TRTM_MIX)[held]
    mix = float(sum(w * rows[b]["trtm_l1_cm"] for w, b in zip(weights, held, strict=True)) / weights.sum()) \
        if held else float("nan")
    return {"bins": rows, "coverage_median": float(np.median(coverage)) if len(coverage) else float("nan"),
            "trtm_mix": {"trtm_l1_cm": mix, "weights": list(TRTM_MIX),
                         "missing_bins": [rows[b]["coverage"] for b in range(len(rows)) if not rows[b]["n"]]}}


def occluded_inputs(depth: np.ndarray, fraction: float, shape: str, fill: float, z0: float, seed: int = 0,
                    far: float | None = None, near: float | None = None) -> tuple[np.ndarray, float]:
    """The split's depth with ``fraction`` of each cloth erased, and the mean achieved fraction (``far``, ``near``:
    the camera's clipping distances, m)."""
    if fraction == 0:
        return depth, 0.0
    occluded, achieved = occlude(depth, fraction, shape, fill, seed=seed, threshold=cloth_threshold(z0), far=far,
                                 near=near)
    return occluded, float(achieved.mean())


def evaluate(checkpoint: str | os.PathLike, data_dir: str | os.PathLike, split: str = "test",
             levels: tuple[float, ...] = LEVELS, shapes: tuple[str, ...] = SHAPES, seed: int = 0,
             max_samples: int | None = None, batch_size: int = 64, device: str = "cpu", surface: bool = True,
             table: str = "auto", missing: tuple[float, ...] = MISSING_SHARES, fit: FitOption = True,
             symmetries: int = 1) -> dict[str, Any]:
    """Metrics of a checkpoint on a dataset split, each sample read as it was recorded (the module docstring).

    Args:
        checkpoint: ``<stem>.safetensors`` / ``.json`` / ``<stem>``.
        data_dir: dataset directory; its template (and, for framing ``"camera"`` checkpoints, its camera and
            image size) must match the checkpoint.
        split: ``"train"``, ``"val"``, ``"test"`` or ``"all"``. The truth is compared in the checkpoint's vertex
            labelling (`ClothStateEstimator.labels`); ``mve_sym_cm`` does not depend on it.
        levels: occluded fractions of the cloth's image area.
        shapes: occluder shapes, of ``"rect"``, ``"blob"`` (erased) and ``"arm"`` (a nearer occluder).
        seed: occlusion seed.
        max_samples: evaluate only the first this many samples.
        batch_size: inference batch size.
        device: torch device.
        surface: also compute ``p2s_cm``, the slowest metric (its cost: docs/experiments.md, "Losses, labels and
            metrics"); False leaves it out.
        table: ``"auto"`` (the default: as `ClothStateEstimator.predict` picks, ``"fit"`` for a framing
            ``"cloth"`` checkpoint that records its camera, else ``"nominal"``), ``"nominal"`` (the table top at
            z = 0 of the rig's frame, scored in the rig's frame) or ``"fit"`` (fitted to each image, scored in the
            table's frame): the module docstring.
        missing: shares of the pixels made missing for the ``"missing"`` rows (empty: none).
        fit: the fit of the predictions to the depth, as `ClothStateEstimator.predict` takes it (its default:
            the fast fit); False scores the network's meshes.
        symmetries: average the predictions of this many turns of the world (1, 4 or 8,
            `estimator.inference.symmetries`; ``predict(symmetries=)``).

    Returns:
        ``{"l1": m, "mve_cm": cm, "mve_sym_cm": cm, "p2s_cm": cm, "edge_strain": ratio, "trtm_l1_cm": cm,
        "silhouette_pct": per cent (where the dataset records its cameras), "edge_strain_true":
        the truth's, "labels": ..., "num_samples": N, "table": the mode read, "depth_fit": whether a fit ran,
        "fit": {"method": "fast", "refine" or "none", "config": its settings}, "crumpling": `crumpling`,
        "views": {"own_camera": samples read with their own camera, "own_side": samples of another side,
        "offset_table": samples whose table is not z = 0}, "table_fit": {"failures", "offset_error_mm",
        "tilt_error_deg"} (``"fit"`` only: the fitted planes against the recorded ones, mean over samples), ...,
        "visibility": `visibility_errors` (or None), "occlusion": {shape: {"10": {"l1", "mve_cm", "mve_sym_cm",
        "p2s_cm", "edge_strain", "occluded_fraction"}, ...}}, "missing": {"3": {...}, "10": {...}}}`` (with
        3 % and 10 % of the pixels missing, half at depth edges, filled as `predict` fills them); the
        top-level metrics are unoccluded
        (`estimator.evaluation.metrics`).
    """
    if table not in TABLE_MODES:
        raise ValueError(f"table must be one of {TABLE_MODES}, got {table!r}")
    t0 = time.perf_counter()
    depth, vertices, manifest = load_split(data_dir, split, max_samples)
    est = open_for_data(checkpoint, manifest, depth, data_dir).to(device)
    if table == "auto":
        table = "nominal" if est.config.framing != "cloth" or est.camera is None else "fit"
    if est.camera is None:
        fit = False  # predict fits only with the camera known: the record says what ran
    vertices = est.in_labelling(vertices)
    camera = camera_of(manifest)
    far = None if camera is None else camera.zfar
    sides, cameras, planes = load_views(data_dir, split, max_samples)
    views = Views(sides, cameras, planes)
    groups = _groups(est, views)
    plain = table == "nominal" and all(c is None and s is None for c, s, _ in groups) and bool(views.flat().all())
    labels = scored_labels(vertices, views, table)

    def predicted(x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, int]:
        return predict_views(est, x, views, table, batch_size, fit, symmetries)

    pred, fitted, failures = predicted(depth)
    clean = summary(pred, labels, surface, sides)
    known = [c for c in cameras if c is not None]
    if len(known) == len(cameras):
        clean["silhouette_pct"] = float(silhouette_errors(in_true_table_frame(pred, views, fitted), depth, known,
                                                          planes).mean())
    if plain:
        visibility = visibility_errors(pred, vertices, depth, manifest)
    elif len(known) == len(cameras):
        seen = [camera_in_table_frame(c, plane) for c, plane in zip(known, planes, strict=True)]
        visibility = visibility_errors(pred, vertices, depth, manifest, seen, labels)
    else:
        visibility = None
    result: dict[str, Any] = {"checkpoint": str(checkpoint), "arch": est.config.arch, "data": str(data_dir),
                              "split": split, "labels": est.labels, "num_samples": int(len(depth)), **clean,
                              "edge_strain_true": edge_strain(vertices, sides), "table": table,
                              "depth_fit": fit is not False, "fit": fit_record(fit),
                              "views": {"own_camera": int(sum(len(i) for c, _, i in groups if c is not None)),
                                        "own_side": int(sum(len(i) for _, s, i in groups if s is not None)),
                                        "offset_table": int((~views.flat()).sum())},
                              "visibility": visibility,
                              "crumpling": crumpling(pred, labels, vertices, sides, est.grid_n), "occlusion": {}}
    if fitted is not None:
        tilt = np.degrees(np.arccos(np.clip((fitted[:, :3] * planes[:, :3]).sum(1), -1.0, 1.0)))
        result["table_fit"] = {"failures": failures,
                               "offset_error_mm": float(np.abs(fitted[:, 3] - planes[:, 3]).mean() * 1000),
                               "tilt_error_deg": float(tilt.mean())}
    for shape in shapes:
        result["occlusion"][shape] = {}
        for fraction in levels:
            x, achieved = occluded_inputs(depth, fraction, shape, est.fill_value, est.config.cloth_z0, seed, far,
                                          None if camera is None else camera.znear)
            metrics = clean if fraction == 0 else summary(predicted(x)[0], labels, surface, sides)
            result["occlusion"][shape][f"{round(fraction * 100)}"] = {**metrics, "occluded_fraction": achieved}
    result["missing"] = {f"{round(share * 100)}": summary(predicted(drop_pixels(depth, share, seed))[0], labels,
                                                          surface, sides)
                         for share in missing}
    result["seconds"] = time.perf_counter() - t0
    return result


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of an `evaluate` result."""
    table = f", table {result['table']}" if "table" in result else ""
    table += f", fit {result['fit']['method']}" if "fit" in result else ""
    lines = [f"{result['arch']} on {result['data']} [{result['split']}], {result['num_samples']} samples{table}",
             f"{'occlusion':<14}{'l1 (m)':>10}{'mve (cm)':>10}{'mve_sym (cm)':>14}{'p2s (cm)':>10}"
             f"{'strain':>8}{'occluded':>10}"]
    for shape, per_level in result["occlusion"].items():
        for level, m in per_level.items():
            p2s = f"{m['p2s_cm']:>10.2f}" if "p2s_cm" in m else f"{'-':>10}"
            lines.append(f"{shape + ' ' + level + '%':<14}{m['l1']:>10.4f}{m['mve_cm']:>10.2f}"
                         f"{m['mve_sym_cm']:>14.2f}{p2s}{m['edge_strain']:>8.3f}{m['occluded_fraction']:>10.2f}")
    for share, m in result.get("missing", {}).items():
        lines.append(f"{share} % of the pixels missing: mve_sym {m['mve_sym_cm']:.2f} cm, l1 {m['l1']:.4f} m")
    lines.append(f"edge_strain (median over samples of the mean |edge / rest - 1|): {result['edge_strain']:.3f} "
                 f"predicted, {result['edge_strain_true']:.3f} true")
    silhouette = f", silhouette error {result['silhouette_pct']:.1f} %" if "silhouette_pct" in result else ""
    lines.append(f"TRTM's figures: L1 per coordinate on a 0.3 m cloth {result['trtm_l1_cm']:.2f} cm{silhouette}")
    if result.get("crumpling"):
        c = result["crumpling"]
        bins = ", ".join(f"{b['coverage'][0]:g}-{min(b['coverage'][1], 1.0):g}: "
                         + ("-" if b["trtm_l1_cm"] is None else f"{b['trtm_l1_cm']:.2f}") for b in c["bins"])
        lines.append(f"L1 by coverage ({bins} cm); at TRTM's crumpling mix {c['trtm_mix']['trtm_l1_cm']:.2f} cm "
                     f"(median coverage {c['coverage_median']:.2f}, TRTM's 0.44)")
    if result.get("table_fit"):
        f = result["table_fit"]
        lines.append(f"fitted table: {f['offset_error_mm']:.2f} mm and {f['tilt_error_deg']:.2f} deg from the recorded "
                     f"one on average, {f['failures']} fits failed (read on the nominal table)")
    if result.get("visibility"):
        v = result["visibility"]
        lines.append(f"unoccluded mve_sym: {v['mve_sym_visible_cm']:.2f} cm on the {100 * v['visible_fraction']:.0f} % "
                     f"of vertices the camera sees, {v['mve_sym_hidden_cm']:.2f} cm on those under other layers")
    return "\n".join(lines)

