"""How much a table that is not where the rig thinks costs the estimator, read nominally and in a fitted table frame.

A rig knows its camera's pose in its own frame and assumes the table top at z = 0; the true table is
``offset`` (m) higher. Each state of a rendered dataset (view 0 of its states, e.g. the 50 crumpled evaluation
states of seed 5151) is rendered again over the true table: in the table's frame the camera is ``offset``
lower (`clothlift.core.table.camera_in_table_frame` of the plane ``(0, 0, 1, offset)``). The depth is then read
with the nominal camera in two ways:

- ``nominal``: ``predict(depth)``, the table at z = 0 of the rig's frame. The prediction is in the rig's frame,
  so it is scored against the labels in the rig's frame (the simulated vertices plus ``offset`` in z):
  ``mve_sym_cm``, ``trtm_l1_cm``; ``*_table_frame`` score the same prediction against the unshifted vertices.
- ``fit``: ``predict(depth, table="fit")``, the plane fitted to each image and the camera expressed in the
  table's frame. The prediction is in the table's frame, scored against the simulated vertices (the table's
  frame); ``plane_error_mm`` is the mean |fitted - true| offset of the plane and ``plane_tilt_deg`` the largest
  fitted tilt.

One JSON line per condition (offset) and table. ``--time N`` also times ``predict`` of one image, nominal and
fitted, N calls each after 10 warm-up calls (torch threads 1), one JSON line each.

    clothlift render assets/start_states/crumpled_eval --out data/eval5151_v1 --views 1
    MUJOCO_GL=egl python examples/research/table_frame.py --data data/eval5151_v1 --time 300 \\
        > data/table_frame.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from cloth_env.data.generator import generator_from_dict
from cloth_env.sim.camera import DepthCamera
from cloth_env.sim.simulator import ClothSim
from clothlift.core import storage
from clothlift.core.storage import open_dataset
from clothlift.core.table import camera_in_table_frame
from estimator.evaluation.metrics import mve_sym_cm, trtm_l1_cm
from estimator.inference.state_estimator import DEFAULT_CHECKPOINT, ClothStateEstimator

OFFSETS = (0.0, 0.004, -0.004, 0.01, -0.01)
"""True table heights (m) over the rig's z = 0."""
RADIUS = storage.MATERIAL_KEYS.index("radius")


def render_offsets(data: str, offsets: tuple[float, ...]) -> dict[float, np.ndarray]:
    """``{offset: (N, H, W) depth (m)}`` of every sample of ``data`` seen over a table ``offset`` higher than the
    rig's z = 0 (rendered in the table's frame with the camera ``offset`` lower, straight down)."""
    dataset = open_dataset(data)
    scene = generator_from_dict(dataset.manifest["generator"]).scene
    sim = ClothSim(scene)
    camera = DepthCamera(sim.model, scene.camera)
    out: dict[float, list[np.ndarray]] = {offset: [] for offset in offsets}
    for i in range(len(dataset)):
        sample = dataset[i]
        sim.model.flex_radius[:] = sample.material[RADIUS]
        sim.set_state(sample.vertices)
        for offset in offsets:
            camera.place(sim.model, sim.data, camera_in_table_frame(camera.pinhole, np.array([0, 0, 1.0, offset])))
            out[offset].append(camera.render(sim.data))
    camera.close()
    return {offset: np.stack(images) for offset, images in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a rendered dataset (straight-down views over a flat table)")
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="a framing 'cloth' checkpoint")
    parser.add_argument("--offsets", type=float, nargs="+", default=OFFSETS, help="true table heights (m)")
    parser.add_argument("--time", type=int, default=0, metavar="N", help="also time N predict calls of one image")
    args = parser.parse_args()
    torch.set_num_threads(1)
    est = ClothStateEstimator.from_checkpoint(args.checkpoint)
    dataset = open_dataset(args.data)
    stored, vertices = dataset.arrays()
    vertices = est.in_labelling(vertices)
    side = np.array([dataset[i].cloth_side for i in range(len(dataset))], dtype=np.float64)
    images = render_offsets(args.data, tuple(args.offsets))
    for offset, depth in images.items():
        common = {"offset_mm": round(offset * 1000, 3), "samples": len(depth)}
        if offset == 0:
            common["max_diff_to_stored_depth_m"] = float(np.abs(depth - stored).max())
        rig = vertices + np.array([0.0, 0.0, offset], np.float32)
        pred = np.asarray(est.predict(depth, table="nominal", fit=False))
        print(json.dumps({**common, "table": "nominal", "mve_sym_cm": mve_sym_cm(pred, rig),
                          "trtm_l1_cm": trtm_l1_cm(pred, rig, side),
                          "mve_sym_cm_table_frame": mve_sym_cm(pred, vertices),
                          "trtm_l1_cm_table_frame": trtm_l1_cm(pred, vertices, side)}), flush=True)
        planes = est.table_planes(depth, table="fit")
        pred = np.asarray(est.predict(depth, table=planes, fit=False))
        print(json.dumps({**common, "table": "fit", "mve_sym_cm": mve_sym_cm(pred, vertices),
                          "trtm_l1_cm": trtm_l1_cm(pred, vertices, side),
                          "plane_error_mm": float(np.abs(planes[:, 3] - offset).mean() * 1000),
                          "plane_tilt_deg": float(np.degrees(np.arccos(np.clip(planes[:, 2], -1, 1))).max())}),
              flush=True)
    if args.time:
        image = images[args.offsets[0]][0]
        for table in ("nominal", "fit"):
            for _ in range(10):
                est.predict(image, table=table, fit=False)
            start = time.perf_counter()
            for _ in range(args.time):
                est.predict(image, table=table, fit=False)
            seconds = (time.perf_counter() - start) / args.time
            print(json.dumps({"timing": table, "calls": args.time, "ms_per_call": seconds * 1000,
                              "torch_threads": torch.get_num_threads()}), flush=True)


if __name__ == "__main__":
    main()
