"""The README's quick starts in one script: an environment on estimated mesh states, and the shipped
estimator on a depth image. Run it from anywhere once clothlift is installed (CI runs it from a wheel).

    python examples/quickstart.py
"""

from __future__ import annotations

import gymnasium

import cloth_env  # noqa: F401  (registers the environments)
from estimator import ClothStateEstimator
from estimator.evaluation.metrics import per_vertex_error_sym


def main() -> None:
    env = gymnasium.make("ClothLift-v0", obs_mode="mesh_estimated")
    obs, info = env.reset(seed=0)                           # a crumpled cloth on the table

    depth = env.unwrapped.depth_image()                     # (128, 128) float32 metres, the env's camera
    estimator = ClothStateEstimator.default()
    vertices = estimator.predict(depth)                     # (1, 441, 3) float32 metres, world frame
    true = env.unwrapped.sim.vertices()[None]
    # a square cloth's vertex labels are ambiguous up to its 8 symmetries: score the best one
    error_cm = 100 * float(per_vertex_error_sym(vertices, true).mean())
    print(f"estimator: {vertices.shape} vertices, mean vertex error {error_cm:.1f} cm (best grid symmetry)")

    env.action_space.seed(0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    print(f"ClothLift-v0: observation {obs.shape}, reward {reward:.3f}, lifted fraction {info['lifted_fraction']:.2f}")
    env.close()


if __name__ == "__main__":
    main()
