"""How one checkpoint does under the conditions users meet, each read as recorded, on the nominal and a fitted table.

Each row evaluates the checkpoint (`estimator.evaluation.evaluate.evaluate`, clean inputs, split ``all``) on one
dataset whose samples carry the camera, table plane and cloth side they were recorded with, once with
``table="nominal"`` (the rig's table at z = 0 of its frame; prediction and labels scored in the rig's frame) and
once with ``table="fit"`` (the plane fitted to each image; scored in the table's frame):

- ``clean``: the states of a dataset (``--clean``; by default the 200 default-cloth states of seed 7300,
  ``clothlift generate --out data/eval_default --samples 200 --seed 7300``) rendered again straight down, by the
  renderer of the rows below (``rerender_max_diff_m`` compares it with the stored depth).
- ``table_+4mm`` ... ``table_-10mm``: the same states over a true table 4 mm / 1 cm higher or lower than the rig's
  z = 0, read with the nominal camera: rendered with the camera in the true table's frame (`render_rig`, as
  ``table_frame.py`` does), each view recording the nominal camera and the true plane ``(0, 0, 1, offset)``.
- ``camera_tilt_5deg``: the same states seen by the default camera (1.4 m over the table's centre) tilted by
  5 degrees about the horizontal x axis through the table's centre, as ``clothlift render --real-rig`` tilts its
  cameras (`cloth_env.data.views.draw_rig`): it stays 1.4 m from the centre and looks at it (height 1.395 m,
  12 cm to the side). Its true pose is recorded, so the estimator reads the depth with ``camera=`` that pose.
- ``sensor``: the same images seen through the depth sensor model (`clothlift.core.sensor.SensorModel`, as
  ``clothlift render ... --depth-model sensor`` applies it; image ``i`` draws from ``(SENSOR_SEED, i)``).
- ``bending_LOW_HIGH``: the samples of a dataset of drawn materials on the 0.5 m cloth (``--materials``,
  ``clothlift generate --out data/eval_materials --samples 200 --seed 7304 --material random``) in each
  bending band of `BANDS`, the last of them held out of training.
- ``side_0.3``, ``side_0.6``, ``stiff_band``: generated datasets of fresh seeds (``--generated``): 0.3 m and
  0.6 m cloths and the stiff material band (held out of training), other states than the clean row's; each sample
  is read at its own side. ``--depth-fit`` scores every row after the fit to the depth, ``--symmetries 8`` the mean of
  the world's eight turns (`estimator.inference.symmetries`), ``--tables fit`` only the fitted table.

A generated dataset is evaluated when its manifest says it is complete; with ``--partial`` one still being
generated is evaluated on its finished shards (copied with a manifest into ``--work``; ``n`` says how many).
Rendered rows are written to ``--work``. Per row: ``n``, ``mve_sym_cm``, ``trtm_l1_cm``, ``silhouette_pct``, the
ratios of ``trtm_l1_cm`` and ``mve_sym_cm`` to the clean row of the same table mode, and for ``fit`` the fitted
planes' mean offset (mm) and tilt (degrees) error against the recorded ones. One JSON line per row and table
mode, on stdout.

    MUJOCO_GL=egl python examples/research/conditions.py --checkpoint assets/estimator_gat.safetensors \\
        > docs/results/conditions_gat_v2.jsonl
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cloth_env.data.generator import generator_from_dict
from cloth_env.data.views import RIG_TABLE_HALF
from cloth_env.sim.camera import DepthCamera, camera_model
from cloth_env.sim.simulator import ClothSim
from clothlift.core import storage
from clothlift.core.camera import FLAT_TABLE, CameraModel, rotation_between
from clothlift.core.sensor import SensorModel
from clothlift.core.storage import open_dataset
from clothlift.core.table import camera_in_table_frame
from estimator.evaluation.evaluate import evaluate
from estimator.inference.state_estimator import DEFAULT_CHECKPOINT, READ_TABLES
from estimator.inference.symmetries import COUNTS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table_frame import OFFSETS  # noqa: E402

TILT_DEG = 5.0
"""Tilt of the ``camera_tilt_5deg`` row's camera (degrees, about the x axis through the table's centre)."""
GENERATED = {"side_0.3": "data/eval_side0.3", "side_0.6": "data/eval_side0.6", "stiff_band": "data/eval_stiffband"}
"""The generated rows' default datasets."""
RADIUS = storage.MATERIAL_KEYS.index("radius")
BENDING = storage.MATERIAL_KEYS.index("bending")
BANDS = ((1e-6, 1e-5), (1e-5, 1e-4), (1e-4, 2.5e-4), (2.5e-4, 1.0001e-3))
"""The bending bands (N m) of the ``bending_*`` rows; the last is the band held out of training."""
SENSOR_SEED = 1
"""Seed of the ``sensor`` row's sensor errors."""


def tilted(camera: CameraModel, degrees: float) -> CameraModel:
    """``camera`` (straight down over the table's centre) turned by ``degrees`` about the horizontal x axis through
    the table's centre (the origin): it keeps its distance to the centre and looks at it."""
    angle = np.deg2rad(degrees)
    return camera.moved(rotation_between(np.array([0.0, 0.0, 1.0]), np.array([0.0, np.sin(angle), np.cos(angle)])),
                        np.zeros(3))


def render_rig(source: str | Path, out: str | Path, camera: CameraModel, plane: np.ndarray
               ) -> tuple[Path, dict[str, Any]]:
    """Render every sample of ``source`` again, seen by ``camera`` (its pose in the rig's frame) over the true table
    ``plane`` ``(nx, ny, nz, d)`` of the rig's frame, into the dataset ``out``.

    The labels stay the source's vertices (the table's frame); each view records ``camera`` and ``plane``. The
    scene is the source's with the table `RIG_TABLE_HALF` (m) wide, as ``clothlift render`` renders tilted rigs.

    Returns:
        ``out`` and ``{"rerender_max_diff_m": the largest |depth - stored depth| (m), the re-render's check where
        ``camera`` and ``plane`` are the source's; "in_view": the samples whose every vertex the camera sees}``.
    """
    scene = generator_from_dict(storage.read_manifest(Path(source))["generator"]).scene
    scene = replace(scene, cloth=replace(scene.cloth, table_half_size=RIG_TABLE_HALF))
    sim = ClothSim(scene)
    depth_camera = DepthCamera(sim.model, scene.camera)
    seen_by = camera_in_table_frame(camera, plane)
    depth_camera.place(sim.model, sim.data, seen_by)
    check = {"rerender_max_diff_m": 0.0, "in_view": 0}

    def rendered(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        images = []
        for j, vertices in enumerate(arrays["vertices"]):
            sim.model.flex_radius[:] = arrays["material"][j, RADIUS]
            sim.set_state(vertices)
            check["in_view"] += int(seen_by.in_view(vertices))
            images.append(depth_camera.render(sim.data))
        depth = np.stack(images)
        check["rerender_max_diff_m"] = max(check["rerender_max_diff_m"], float(np.abs(depth - arrays["depth"]).max()))
        n = len(depth)
        return {**arrays, "depth": depth, "camera": np.tile(camera.pack(), (n, 1)),
                "table_plane": np.tile(plane, (n, 1))}

    copy_shards(source, out, rendered, rig={"camera": camera.to_dict(), "table_plane": [float(v) for v in plane]})
    depth_camera.close()
    return Path(out), check


def copy_shards(source: str | Path, out: str | Path, change: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]],
                **extra: Any) -> int:
    """Each shard of the dataset ``source`` through ``change`` (its arrays to the arrays to write; a shard left
    without samples is not written) into the dataset ``out``, whose manifest has ``source``'s fields and
    ``extra``. Returns the samples written (0: nothing, not even the manifest)."""
    manifest, out = storage.read_manifest(Path(source)), Path(out)
    names, count = [], 0
    for entry in manifest["shards"]:
        arrays = change(storage.shard_defaults(storage.read_shard(Path(source) / entry["file"], entry["sha256"]),
                                               manifest))
        if len(arrays["depth"]):
            out.mkdir(parents=True, exist_ok=True)
            names.append(storage.shard_name(len(names)))
            storage.write_shard(out / names[-1], arrays)
            count += len(arrays["depth"])
    if count:
        fields = {k: v for k, v in manifest.items()
                  if k not in ("format_version", "seed", "num_samples", "split_fractions", "splits", "shards")}
        fields.update(rendered_by="examples/research/conditions.py", rendered_from=str(source), **extra)
        storage.write_manifest(out, storage.build_manifest(out, names, manifest["seed"],
                                                           tuple(manifest["split_fractions"]), **fields))
    return count


def sensor_copy(source: str | Path, out: str | Path) -> Path:
    """Every sample of ``source`` with its depth seen through the default `SensorModel` (image ``i`` of the
    dataset draws from ``(SENSOR_SEED, i)``), into the dataset ``out``."""
    sensor, index = SensorModel(), 0

    def seen(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        nonlocal index
        first, index = index, index + len(arrays["depth"])
        return {**arrays, "depth": np.stack([sensor.apply(image, np.random.default_rng([SENSOR_SEED, first + j]))
                                             for j, image in enumerate(arrays["depth"])])}

    copy_shards(source, out, seen, depth_model="sensor")
    return Path(out)


def band_copy(source: str | Path, out: str | Path, band: tuple[float, float]) -> tuple[Path, int]:
    """The samples of ``source`` whose bending rigidity (N m) lies in ``[low, high)``, into the dataset ``out``,
    and their count (0: nothing written)."""
    def in_band(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        bending = arrays["material"][:, BENDING]
        keep = (bending >= np.float32(band[0])) & (bending < np.float32(band[1]))
        return {k: v[keep] for k, v in arrays.items()}

    return Path(out), copy_shards(source, out, in_band, bending_band=list(band))


def dataset_status(directory: str | Path) -> tuple[bool, int]:
    """Whether the generated dataset ``directory`` is complete (its manifest written), and its finished samples
    (the manifest's count, else the samples of its shard files)."""
    directory = Path(directory)
    if (directory / storage.MANIFEST_NAME).is_file():
        return True, int(storage.read_manifest(directory)["num_samples"])
    return False, sum(len(storage.read_shard(p)["depth"]) for p in sorted(directory.glob("shard_*.npz")))


def partial_copy(directory: str | Path, out: str | Path) -> Path:
    """The finished shards of a dataset still being generated, copied to ``out`` with a manifest built from its
    ``generation.json`` (the same fields `clothlift generate` records)."""
    directory, out = Path(directory), Path(out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    request = json.loads((directory / storage.GENERATION_NAME).read_text())
    generator = generator_from_dict(request["generator"])
    names = []
    for path in sorted(directory.glob("shard_*.npz")):
        shutil.copyfile(path, out / path.name)
        names.append(path.name)
    cloth = generator.scene.cloth
    manifest = storage.build_manifest(out, names, int(request["seed"]), generator.split_fractions,
                                      grid_n=cloth.grid_n, cloth_side=cloth.side, cloth_radius=cloth.radius,
                                      camera=camera_model(generator.scene.camera).to_dict(),
                                      generator=request["generator"], source=f"partial copy of {directory}")
    storage.write_manifest(out, manifest)
    return out


def score(checkpoint: str, data: str | Path, table: str, depth_fit: bool = False, symmetries: int = 1
          ) -> dict[str, Any]:
    """The clean figures of ``checkpoint`` on every sample of ``data`` read on ``table`` (after the fit to the
    depth with ``depth_fit``, averaged over ``symmetries`` turns of the world)."""
    result = evaluate(checkpoint, data, "all", levels=(0.0,), shapes=(), surface=False, table=table, missing=(),
                      fit=depth_fit, symmetries=symmetries)
    row = {"n": result["num_samples"], "mve_sym_cm": result["mve_sym_cm"], "trtm_l1_cm": result["trtm_l1_cm"],
           "silhouette_pct": result.get("silhouette_pct"), "views": result["views"]}
    if "table_fit" in result:
        row.update(plane_offset_error_mm=result["table_fit"]["offset_error_mm"],
                   plane_tilt_error_deg=result["table_fit"]["tilt_error_deg"],
                   fit_failures=result["table_fit"]["failures"])
    row["seconds"] = round(result["seconds"], 2)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="a framing 'cloth' checkpoint")
    parser.add_argument("--clean", default="data/eval_default", help="the clean dataset (straight down)")
    parser.add_argument("--materials", default="data/eval_materials", help="a dataset of drawn materials (0.5 m)")
    parser.add_argument("--generated", nargs="*", default=[f"{k}={v}" for k, v in GENERATED.items()],
                        metavar="NAME=DIR", help="generated rows, each NAME=DIR")
    parser.add_argument("--work", default="data/conditions", help="where the rendered rows are written")
    parser.add_argument("--partial", action="store_true",
                        help="also evaluate generated datasets still being written, on their finished shards")
    parser.add_argument("--only", nargs="*", default=None, metavar="PREFIX",
                        help="render and evaluate only the rows whose name starts with one of these (and clean)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--depth-fit", action="store_true", help="score the predictions after the fit to the depth")
    parser.add_argument("--symmetries", type=int, choices=COUNTS, default=1,
                        help="average the predictions of this many turns of the world (predict(symmetries=))")
    parser.add_argument("--tables", nargs="+", choices=READ_TABLES, default=list(READ_TABLES),
                        help="the table modes to read each row on")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    work = Path(args.work)
    nominal = camera_model(generator_from_dict(open_dataset(args.clean).manifest["generator"]).scene.camera)
    flat = np.asarray(FLAT_TABLE, dtype=np.float64)

    def wanted(name: str) -> bool:  # the clean row always: the others' ratios are to it
        return args.only is None or name == "clean" or name.startswith(tuple(args.only))

    rows: list[tuple[str, Path, dict[str, Any]]] = []
    clean_path, check = render_rig(args.clean, work / "clean", nominal, flat)  # as the other rows are rendered
    rows.append(("clean", clean_path, {"states": "clean", **check}))
    for offset in (o for o in OFFSETS if o != 0):
        name = f"table_{offset * 1000:+.0f}mm"
        if not wanted(name):
            continue
        path, info = render_rig(args.clean, work / name, nominal, np.array([0.0, 0.0, 1.0, offset]))
        rows.append((name, path, {"states": "clean", "table_offset_mm": offset * 1000, "in_view": info["in_view"]}))
    if wanted("camera_tilt_5deg"):
        path, info = render_rig(args.clean, work / "camera_tilt_5deg", tilted(nominal, TILT_DEG), flat)
        rows.append(("camera_tilt_5deg", path, {"states": "clean", "camera_tilt_deg": TILT_DEG,
                                                "in_view": info["in_view"]}))
    if wanted("sensor"):
        rows.append(("sensor", sensor_copy(clean_path, work / "sensor"), {"states": "clean"}))
    if (Path(args.materials) / storage.MANIFEST_NAME).is_file():
        for band in BANDS:
            name = f"bending_{band[0]:.3g}_{band[1]:.3g}"
            if not wanted(name):
                continue
            path, count = band_copy(args.materials, work / name, band)
            if count:
                rows.append((name, path, {"states": "own", "bending_band": list(band), "held_out": band == BANDS[-1]}))
    for item in args.generated:
        name, directory = item.split("=", 1)
        if not wanted(name):
            continue
        if not Path(directory).is_dir():
            print(json.dumps({"condition": name, "data": directory, "skipped": "not there"}), flush=True)
            continue
        complete, samples = dataset_status(directory)
        if not complete and not (args.partial and samples):
            print(json.dumps({"condition": name, "data": directory, "skipped": f"incomplete ({samples} samples "
                              "in finished shards; --partial evaluates them)"}), flush=True)
            continue
        path = Path(directory) if complete else partial_copy(directory, work / f"partial_{name}")
        rows.append((name, path, {"states": "own", "complete": complete}))

    clean: dict[str, dict[str, Any]] = {}
    for name, path, extra in rows:
        for table in args.tables:
            started = time.perf_counter()
            row = {"condition": name, "table": table, "depth_fit": args.depth_fit, "symmetries": args.symmetries,
                   "data": str(path), **extra, **score(args.checkpoint, path, table, args.depth_fit, args.symmetries)}
            if name == "clean":
                clean[table] = row
            base = clean[table]
            row["trtm_l1_ratio"] = row["trtm_l1_cm"] / base["trtm_l1_cm"]
            row["mve_sym_ratio"] = row["mve_sym_cm"] / base["mve_sym_cm"]
            row["wall_seconds"] = round(time.perf_counter() - started, 2)
            print(json.dumps({"checkpoint": args.checkpoint, **row}), flush=True)


if __name__ == "__main__":
    main()
