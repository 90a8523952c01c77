"""``clothlift demo``: simulate a few crumpled cloths, estimate each mesh from its depth image with the
shipped checkpoint, and plot the depth image, the simulated mesh and the estimate side by side; then run
one ``ClothLift-v0`` episode on estimated mesh states with the scripted estimated-centre policy and
write its frames."""

from __future__ import annotations

import shutil
from pathlib import Path

from cloth_env.data.figures import save_sample_figure
from cloth_env.data.generator import GeneratorConfig, generate_dataset
from estimator.dataset.storage import open_dataset
from estimator.evaluation.metrics import per_sample_mve, per_sample_p2s


def run_demo(out: str | Path, samples: int = 4, seed: int = 0) -> list[Path]:
    """Generate ``samples`` samples into ``out/data``, estimate them, write one figure each; return the paths."""
    from estimator.inference.state_estimator import ClothStateEstimator

    out = Path(out)
    # The demo's samples are scratch output: made anew each run, so a demo from an older clothlift
    # (another generator config) in the same directory never blocks this one.
    shutil.rmtree(out / "data", ignore_errors=True)
    generate_dataset(out / "data", samples, GeneratorConfig(), seed=seed, workers=1)
    data = open_dataset(out / "data")
    depth, vertices = data.arrays()
    estimator = ClothStateEstimator.default()
    estimator.check_fits(grid_n=data.grid_n, image_size=depth.shape[1:])
    estimates = estimator.predict(depth)
    errors_cm = 100 * per_sample_mve(estimates, vertices)
    surface_cm = 100 * per_sample_p2s(estimates, vertices)
    paths = []
    for i in range(len(data)):
        s = data[i]
        paths.append(save_sample_figure(
            s.depth, s.vertices, out / f"sample_{i:02d}.png",
            f"sample {i}: sequence {s.sequence}, after action {s.step + 1}", estimate=estimates[i]))
    lines = [f"sample {i}: mean vertex error {e:.2f} cm, surface distance (p2s) {s:.2f} cm\n"
             for i, (e, s) in enumerate(zip(errors_cm, surface_cm, strict=True))]
    frames, episode = run_episode(out / "episode", seed)
    summary = out / "summary.txt"
    summary.write_text("".join(lines) + episode)
    return [*paths, *frames, summary]


def run_episode(out: Path, seed: int = 0) -> tuple[list[Path], str]:
    """One seeded ``ClothLift-v0`` episode (mesh_estimated, scripted estimated-centre pick); one RGB frame
    per step. Returns the frame paths and a one-line summary."""
    import gymnasium as gym
    import matplotlib.pyplot as plt

    import cloth_env  # noqa: F401  (registers ClothLift-v0)
    from cloth_env.envs.policies import EstimatedCentrePolicy

    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("ClothLift-v0", obs_mode="mesh_estimated", render_mode="rgb_array", start_states="generate")
    policy = EstimatedCentrePolicy(env)
    obs, info = env.reset(seed=seed)
    frames, step, done = [], 0, False
    plt.imsave(out / "frame_00.png", env.render())
    frames.append(out / "frame_00.png")
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        step += 1
        frames.append(out / f"frame_{step:02d}.png")
        plt.imsave(frames[-1], env.render())
        done = terminated or truncated
    env.close()
    return frames, (f"ClothLift-v0 episode (seed {seed}, estimated-centre policy): {step} attempt(s), "
                    f"lifted fraction {info['lifted_fraction']:.3f}, success {bool(info['is_success'])}\n")
