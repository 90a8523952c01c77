"""How far from the training camera a cloth-framed checkpoint still reads a cloth: `predict(depth, camera=)`.

Places states of a state store (default: the shipped crumpled evaluation set, seed 5151) in the simulator,
renders each with cameras straight above the table at other heights, resolutions and fields of view, and
scores `ClothStateEstimator.predict(depth, camera=camera_model(config))` against the state (mve_sym, cm),
beside the training camera's figure. Writes one JSON object.

    python examples/research/camera_range.py --states 16 --out docs/results/camera_range.json
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

CAMERAS = {  # name: CameraConfig changes from the training camera (128x128, 45 deg, 1.4 m)
    "training camera": {},
    "0.8 m": {"position": (0.0, 0.0, 0.8)},
    "1.0 m": {"position": (0.0, 0.0, 1.0)},
    "1.2 m": {"position": (0.0, 0.0, 1.2)},
    "1.7 m": {"position": (0.0, 0.0, 1.7)},
    "2.0 m": {"position": (0.0, 0.0, 2.0)},
    "2.6 m": {"position": (0.0, 0.0, 2.6)},
    "64x64": {"width": 64, "height": 64},
    "256x256": {"width": 256, "height": 256},
    "160x120, 1.1 m": {"width": 160, "height": 120, "position": (0.0, 0.0, 1.1)},
    "58 deg, 1.0 m (a RealSense D435's vertical field)": {"fovy_deg": 58.0, "position": (0.0, 0.0, 1.0)},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=None, help="state store [default: the shipped crumpled evaluation set]")
    parser.add_argument("--states", type=int, default=16)
    parser.add_argument("--checkpoint", default=None, help="[default: the shipped GAT]")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    import torch

    from cloth_env.envs.start_states import EVAL_SETS, load_vertices
    from cloth_env.sim.camera import DepthCamera, camera_model
    from cloth_env.sim.config import SceneConfig
    from cloth_env.sim.simulator import ClothSim
    from estimator.evaluation.metrics import per_sample_mve_sym
    from estimator.inference.state_estimator import ClothStateEstimator

    torch.set_num_threads(1)
    estimator = (ClothStateEstimator.default() if args.checkpoint is None
                 else ClothStateEstimator.from_checkpoint(args.checkpoint))
    states = load_vertices(args.store or EVAL_SETS["crumpled"], 441)[:args.states]
    scene = SceneConfig()
    result = {"checkpoint": str(args.checkpoint or "shipped GAT"), "states": len(states), "cameras": {}}
    for name, changes in CAMERAS.items():
        config = replace(scene.camera, **changes)
        sim = ClothSim(replace(scene, camera=config))  # the scene's camera is where the renderer looks from
        camera = DepthCamera(sim.model, config)
        errors = []
        for state in states:
            sim.set_state(state)
            depth = camera.render(sim.data)
            pred = estimator.predict(depth, camera=camera_model(config) if changes else None, table="nominal",
                                     fit=False)
            errors.append(float(per_sample_mve_sym(pred, state[None])[0]) * 100)
        camera.close()
        result["cameras"][name] = {"mve_sym_cm": float(np.mean(errors)), "config": changes}
        print(f"{name}: mve_sym {np.mean(errors):.2f} cm", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
