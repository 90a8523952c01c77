"""The cloth's inextensibility as edge equality constraints (the scene's) against flex stretch elasticity under
MuJoCo's ``discrete`` integrator: time a physics step and the worst edge while a gripper lifts the default cloth
by a corner 0.3 m in 1 s and drags it 0.3 m in 1 s, one physics step per 5 ms (no substeps).

    python examples/research/edge_model.py                      # equality edges, then young 1e6, 1e7, 1e8 Pa

The stretch model has no edge constraint rows, so the Newton solve handles contacts only; MuJoCo's dual noslip
is not available under ``discrete`` (noslip is off in both runs here).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cloth_env.sim.config import ClothConfig, SceneConfig
from cloth_env.sim.scene import build_model, grasp_equality_name, mujoco


def probe(young: float | None, steps: int = 400) -> dict[str, float | str | None]:
    """Lift and drag the default cloth by its corner vertex; ms a step and the worst edge over rest. ``young``:
    the scene's held twin of that modulus (`ClothConfig.held_young`); None: the scene's equality edges."""
    scene = SceneConfig(cloth=ClothConfig(noslip_iterations=0, held_young=young))
    m = build_model(scene, held=young is not None)
    d = mujoco.MjData(m)
    bodies = m.flex_vertbodyid[m.flex_vertadr[0]:m.flex_vertadr[0] + m.flex_vertnum[0]]
    edges = m.flex_edge[m.flex_edgeadr[0]:m.flex_edgeadr[0] + m.flex_edgenum[0]]
    rest = np.linalg.norm(m.body_pos[bodies][edges[:, 0]] - m.body_pos[bodies][edges[:, 1]], axis=1)
    mujoco.mj_forward(m, d)
    corner, eq = bodies[-1], mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, grasp_equality_name(0, 0))
    mocap = m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "gripper0")]
    start = d.xpos[corner].copy()
    d.mocap_pos[mocap], m.eq_obj2id[eq], m.eq_data[eq, :], d.eq_active[eq] = start, corner, 0.0, 1
    worst, began = 1.0, time.perf_counter()
    for k in range(steps):
        lift, drag = min(2 * k / steps, 1.0), max(0.0, 2 * k / steps - 1.0)
        d.mocap_pos[mocap] = start + np.array([0.3 * drag, 0.0, 0.3 * lift])
        mujoco.mj_step(m, d)
        x = d.xpos[bodies]
        worst = max(worst, float((np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1) / rest).max()))
    return {"edges": "equality" if young is None else "stretch elasticity, discrete", "young_pa": young,
            "ms_per_step": round(1e3 * (time.perf_counter() - began) / steps, 2), "worst_held_edge": round(worst, 4),
            "finite": bool(np.isfinite(d.qpos).all())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--young", type=float, nargs="*", default=[1e6, 1e7, 1e8], help="Young's moduli (Pa)")
    args = parser.parse_args()
    for young in [None, *args.young]:
        print(json.dumps(probe(young)))


if __name__ == "__main__":
    main()
