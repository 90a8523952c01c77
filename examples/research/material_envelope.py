"""The physics envelope of a cloth material: generator samples of one material and side, with the edge stretch
while held and settled, the creep after settling, the cost, and the shape figures that tell materials apart.

For each ``--material`` (a name of `cloth_env.sim.material.MATERIALS` at ``--side``, or ``random``: a material and
side drawn per sequence as ``clothlift generate --material random --cloth-side 0.25:0.6`` draws them) it runs shard 0 of
``--seed`` for ``--samples`` samples and prints one JSON line: the worst edge over rest of every held physics
step (`examples/research/probe_held_stretch.py`), the settled samples' longest edge (median, worst), the largest
vertex move in 1 s of further simulation after each settle (creep, mm; and how many settles ran into the generator's
``settle_max_time`` cap, and the creep of those that did not), the CPU seconds a sample, and the
median and IQR of the shape figures (top height, mean height, coverage, depth-image curvature). With two
materials it also prints the shape table: a figure tells the two apart when the medians differ by more than
the IQR of both groups pooled. ``--cost N`` instead measures the CPU seconds a sample of the default cloth and of
cloths drawn per sequence (``--material random --cloth-side 0.25:0.6``), N samples of seeds 0 and 1 each, and
their ratio.

    python examples/research/material_envelope.py --materials soft stiff --samples 16 --seed 0
    python examples/research/material_envelope.py --cost 12
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

FIGURES = ("top_cm", "mean_z_cm", "coverage", "depth_curvature")
"""Shape figures of a settled sample: highest vertex and mean vertex height (cm), projected area over the flat
cloth's (`clothlift.core.coverage`), mean |Laplacian| of the depth inside the cloth (1/m, x 1e3)."""


def shape_figures(vertices: np.ndarray, depth: np.ndarray, side: float, grid_n: int, table_depth: float) -> dict:
    """The `FIGURES` of one sample: ``vertices (V, 3)`` m, ``depth (H, W)`` m."""
    from clothlift.core.coverage import coverage_ratio

    inside = depth < table_depth - 0.002
    lap = np.abs(depth[:-2, 1:-1] + depth[2:, 1:-1] + depth[1:-1, :-2] + depth[1:-1, 2:] - 4 * depth[1:-1, 1:-1])
    curvature = float(lap[inside[1:-1, 1:-1]].mean()) * 1e3 if inside[1:-1, 1:-1].any() else 0.0
    return {"top_cm": 100 * float(vertices[:, 2].max()), "mean_z_cm": 100 * float(vertices[:, 2].mean()),
            "coverage": coverage_ratio(vertices, grid_n, side), "depth_curvature": curvature}


def envelope(material: str, side: float, samples: int, seed: int) -> dict[str, Any]:
    """The figures of one material and side (see the module docstring)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from probe_held_stretch import watch_held_steps

    from cloth_env.data.generator import GeneratorConfig, generate_shard
    from cloth_env.sim.camera import DepthCamera
    from cloth_env.sim.config import SceneConfig
    from cloth_env.sim.material import MATERIALS
    from cloth_env.sim.simulator import ClothSim
    from clothlift.core.grid import TemplateGraph

    if material == "random":  # a material and side drawn per sequence, as `clothlift generate` draws them
        from cloth_env.sim.material import SIDE_RANGE, MaterialRanges

        cloth = SceneConfig().cloth
        config = GeneratorConfig(materials=MaterialRanges(), cloth_sides=SIDE_RANGE)
    else:
        cloth = MATERIALS[material].cloth(side)
        config = GeneratorConfig(scene=SceneConfig(cloth=cloth))
    tallies: list[dict[str, Any]] = []
    creep: list[float] = []
    capped: list[bool] = []

    def instrument(sim: ClothSim) -> None:  # every sim the generator builds (one a drawn cloth)
        tallies.append(watch_held_steps(sim, 1.10, lambda: "held"))
        settle = sim.settle

        def settle_and_measure(*args: Any, **kwargs: Any) -> float:
            out = settle(*args, **kwargs)
            before, snapshot = sim.vertices(), sim.snapshot()
            sim.step(int(round(1.0 / sim.cloth.timestep)))
            creep.append(1e3 * float(np.linalg.norm(sim.vertices() - before, axis=1).max()))
            capped.append(out >= config.settle_max_time - 1e-9)
            sim.restore(snapshot)
            return out

        sim.settle = settle_and_measure  # type: ignore[method-assign]

    build = ClothSim.__init__

    def instrumented(self: ClothSim, *args: Any, **kwargs: Any) -> None:
        build(self, *args, **kwargs)
        instrument(self)

    ClothSim.__init__ = instrumented  # type: ignore[method-assign]
    try:
        sim = ClothSim(config.scene)
        camera = DepthCamera(sim.model, config.scene.camera)
        started = time.process_time()
        arrays, cut = generate_shard(sim, camera, config, seed, 0, samples)
        cpu = time.process_time() - started
        camera.close()
    finally:
        ClothSim.__init__ = build  # type: ignore[method-assign]
    tally = {"worst": max(t["worst"] for t in tallies)}
    sides = np.broadcast_to(np.asarray(arrays.get("cloth_side", side), dtype=np.float64), (len(arrays["depth"]),))
    stretch = np.array([TemplateGraph(cloth.grid_n, float(s)).edge_stretch(v[None]).max()
                        for v, s in zip(arrays["vertices"], sides, strict=True)])
    table = float(config.scene.camera.position[2])
    figures = [shape_figures(v, d, float(s), cloth.grid_n, table)
               for v, d, s in zip(arrays["vertices"], arrays["depth"], sides, strict=True)]
    drawn = material == "random"
    return {"material": material, "side": None if drawn else side, "bending": None if drawn else cloth.bending,
            "substeps": None if drawn else cloth.substeps(False),
            "samples": len(stretch), "seed": seed, "cut": cut, "cpu_s_per_sample_with_creep": cpu / len(stretch),
            "worst_held": float(tally["worst"]), "settled_median": float(np.median(stretch)),
            "settled_worst": float(stretch.max()), "creep_mm_median": float(np.median(creep)),
            "creep_mm_max": float(max(creep)), "settles": len(creep), "settles_capped": int(sum(capped)),
            "creep_mm_max_not_capped": max([c for c, cap in zip(creep, capped, strict=True) if not cap], default=None),
            "creep_mm_max_capped": max([c for c, cap in zip(creep, capped, strict=True) if cap], default=None),
            "figures": {k: [f[k] for f in figures] for k in FIGURES}}


def shape_table(a: dict[str, Any], b: dict[str, Any]) -> list[dict[str, Any]]:
    """Per figure: both medians and IQRs, the pooled IQR and whether the medians differ by more."""
    def iqr(x: np.ndarray) -> float:
        return float(np.subtract(*np.percentile(x, [75, 25])))

    rows = []
    for k in FIGURES:
        x, y = np.asarray(a["figures"][k]), np.asarray(b["figures"][k])
        diff, pooled = abs(float(np.median(x) - np.median(y))), iqr(np.concatenate([x, y]))
        rows.append({"figure": k, a["material"]: [float(np.median(x)), iqr(x)],
                     b["material"]: [float(np.median(y)), iqr(y)], "pooled_iqr": pooled, "median_gap": diff,
                     "tells_apart": diff > pooled})
    return rows


def cost_ratio(samples: int) -> dict[str, float]:
    """CPU seconds a generated sample, default cloth against drawn cloths, ``samples`` each of seeds 0 and 1."""
    from cloth_env.data.generator import GeneratorConfig, generate_shard
    from cloth_env.sim.camera import DepthCamera
    from cloth_env.sim.material import SIDE_RANGE, MaterialRanges
    from cloth_env.sim.simulator import ClothSim

    out: dict[str, float] = {}
    for name, config in (("default", GeneratorConfig()),
                         ("random", GeneratorConfig(materials=MaterialRanges(), cloth_sides=SIDE_RANGE))):
        cpu = done = 0.0
        for seed in (0, 1):
            sim = ClothSim(config.scene)
            camera = DepthCamera(sim.model, config.scene.camera)
            started = time.process_time()
            arrays, _ = generate_shard(sim, camera, config, seed, 0, samples)
            cpu, done = cpu + time.process_time() - started, done + len(arrays["depth"])
            camera.close()
        out[f"{name}_cpu_s_per_sample"] = cpu / done
    out["random_over_default"] = out["random_cpu_s_per_sample"] / out["default_cpu_s_per_sample"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--materials", nargs="+", default=["soft", "stiff"])
    parser.add_argument("--side", type=float, default=0.5)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cost", type=int, default=0, metavar="N", help="measure the cost ratio instead")
    args = parser.parse_args()
    if args.cost:
        print(json.dumps(cost_ratio(args.cost)))
        return
    results = [envelope(m, args.side, args.samples, args.seed) for m in args.materials]
    for r in results:
        print(json.dumps({k: v for k, v in r.items() if k != "figures"}))
    if len(results) == 2:
        print(json.dumps({"shape_table": shape_table(*results)}))


if __name__ == "__main__":
    main()
