"""``clothlift demo``: simulate a few crumpled cloths, estimate each mesh from its depth image with the
shipped checkpoint, and plot the depth image, the simulated mesh and the estimate side by side."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cloth_env.figures import save_sample_figure
from cloth_env.generator import GeneratorConfig, generate_dataset
from estimator.dataset import open_dataset


def run_demo(out: str | Path, samples: int = 4, seed: int = 0) -> list[Path]:
    """Generate ``samples`` samples into ``out/data``, estimate them, write one figure each; return the paths."""
    from estimator.inference import ClothStateEstimator

    out = Path(out)
    generate_dataset(out / "data", samples, GeneratorConfig(), seed=seed, workers=1)
    data = open_dataset(out / "data")
    depth, vertices = data.arrays()
    estimator = ClothStateEstimator.default()
    estimator.check_compatible(grid_n=data.grid_n, image_size=depth.shape[1:])
    estimates = estimator.predict(depth)
    errors_cm = 100 * np.linalg.norm(estimates - vertices, axis=2).mean(axis=1)
    paths = []
    for i in range(len(data)):
        s = data[i]
        paths.append(save_sample_figure(
            s.depth, s.vertices, data.grid_n, out / f"sample_{i:02d}.png",
            f"sample {i}: sequence {s.sequence}, after action {s.step + 1}", estimate=estimates[i]))
    summary = out / "summary.txt"
    summary.write_text("".join(f"sample {i}: mean vertex error {e:.2f} cm\n" for i, e in enumerate(errors_cm)))
    return [*paths, summary]
