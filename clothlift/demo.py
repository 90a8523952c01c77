"""``clothlift demo``: generate a few samples with the simulator and plot each one.

Once a checkpoint is shipped in ``assets/`` the demo also estimates each mesh from its depth image.
"""

from __future__ import annotations

from pathlib import Path

from cloth_env.figures import save_sample_figure
from cloth_env.generator import GeneratorConfig, generate_dataset
from estimator.dataset import open_dataset


def run_demo(out: str | Path, samples: int = 4, seed: int = 0) -> list[Path]:
    """Generate ``samples`` samples into ``out/data`` and write one figure per sample; return the paths."""
    out = Path(out)
    generate_dataset(out / "data", samples, GeneratorConfig(), seed=seed, workers=1)
    data = open_dataset(out / "data")
    paths = []
    for i in range(len(data)):
        s = data[i]
        paths.append(save_sample_figure(s.depth, s.vertices, data.grid_n, out / f"sample_{i:02d}.png",
                                        f"sample {i}: sequence {s.sequence}, after action {s.step + 1}"))
    return paths
