"""Tracking through a pick-and-place (`estimator.inference.tracking`, `ClothStateEstimator.track`)."""

from __future__ import annotations

import numpy as np
import pytest

from clothlift.core.grid import TemplateGraph
from estimator.inference.tracking import Motion, carry

N, RADIUS = 9, 0.004
TEMPLATE = TemplateGraph(N, 0.5, RADIUS)


def grid(mesh: np.ndarray) -> np.ndarray:
    return mesh.reshape(N, N, 3)


def test_a_carry_over_the_cloth_folds_the_held_half_over_the_hinge():
    flat = TEMPLATE.vertices.copy()
    g = grid(flat)
    folded = grid(carry(flat, Motion(g[0, 4, None, :2], g[8, 4, None, :2]), TEMPLATE))
    # rows 0-3 turn over the hinge at row 4 onto rows 8-5, a cloth thickness above them; the rest stays
    np.testing.assert_allclose(folded[:4, :, :2], g[8:4:-1, :, :2], atol=1e-6)
    np.testing.assert_allclose(folded[:4, :, 2], 3 * RADIUS, atol=1e-6)
    np.testing.assert_array_equal(folded[4:], g[4:])


def test_the_held_part_is_the_grasped_layer_and_a_short_carry_moves_nothing():
    flat = TEMPLATE.vertices.copy()
    g = grid(flat)
    once = carry(flat, Motion(g[0, 4, None, :2], g[8, 4, None, :2]), TEMPLATE)
    # fold the top layer's edge (old row 0, now over row 8) back by 6 cm: the bottom layer under it stays
    edge = grid(once)[0, 4, :2]
    twice = grid(carry(once, Motion(edge[None], edge[None] - np.array([[0.06, 0.0]])), TEMPLATE))
    np.testing.assert_array_equal(twice[4:], grid(once)[4:])
    assert twice[0, 4, 2] > grid(once)[0, 4, 2] + RADIUS  # turned over, onto the top layer
    np.testing.assert_array_equal(carry(flat, Motion(g[0, 4, None, :2], g[0, 4, None, :2] + 1e-4), TEMPLATE), flat)


def test_a_carry_away_from_the_cloth_pulls_it_instead():
    flat = TEMPLATE.vertices.copy()
    g = grid(flat)
    out = np.array([[-0.05, 0.0]])                           # 5 cm beyond row 0, away from the cloth
    pulled = grid(carry(flat, Motion(g[0, 4, None, :2], g[0, 4, None, :2] + out), TEMPLATE))
    np.testing.assert_allclose(pulled[0, 4, :2], g[0, 4, :2] + out[0], atol=1e-6)  # the grasp moves with it
    np.testing.assert_array_equal(pulled[..., 2], g[..., 2])                       # nothing turns over
    moved = np.linalg.norm(pulled[..., :2] - g[..., :2], axis=-1)
    assert moved[8, 4] < moved[4, 4] < moved[0, 4] and moved[8, 0] < 0.005       # less the farther, on the cloth


@pytest.mark.parametrize("picks,places,radius", [
    (np.zeros((3, 2)), np.zeros((3, 2)), 0.03), (np.zeros((1, 2)), np.zeros((2, 2)), 0.03),
    (np.zeros((1, 2)), np.full((1, 2), np.nan), 0.03), (np.zeros((1, 2)), np.zeros((1, 2)), 0.0)])
def test_a_bad_motion_is_refused(picks, places, radius):
    with pytest.raises(ValueError, match="motion"):
        Motion(picks, places, radius)


@pytest.fixture(scope="module")
def fold_view():
    """The shipped estimator, and the default cloth flat and folded in half by the simulator."""
    from cloth_env.sim.camera import DepthCamera, camera_model
    from cloth_env.sim.config import SceneConfig
    from cloth_env.sim.simulator import ClothSim
    from estimator.inference.state_estimator import ClothStateEstimator

    scene = SceneConfig()
    sim = ClothSim(scene)
    camera = DepthCamera(sim.model, scene.camera)
    flat_depth, flat = camera.render(sim.data), sim.vertices()
    n = scene.cloth.grid_n
    corners = [0, n - 1]                                       # row 0's corners onto row n - 1's
    picks, places = flat[corners, :2], flat[[(n - 1) * n, n * n - 1], :2]
    for g, vertex in enumerate(corners):
        sim.grasp_vertex(g, vertex)
    top = float(sim.vertices()[:, 2].max()) + 0.05
    sim.move({g: np.array([*picks[g], top]) for g in range(2)}, 1.0, smooth=True)
    sim.move({g: np.array([*places[g], top]) for g in range(2)}, 1.0, smooth=True)
    sim.move({g: np.array([*places[g], 0.03]) for g in range(2)}, 1.0, smooth=True)
    sim.release()
    sim.settle(1.0, 0.05)
    folded_depth, folded = camera.render(sim.data), sim.vertices()
    camera.close()
    est = ClothStateEstimator.default()
    return est, camera_model(scene.camera), flat_depth, flat, folded_depth, folded, Motion(picks, places)


def test_tracking_a_fold_beats_the_image_alone(fold_view):
    from estimator.evaluation.metrics import per_sample_mve_sym

    est, camera, flat_depth, flat, folded_depth, folded, motion = fold_view
    first = est.track(flat_depth)
    assert first.source == "image" and first.vertices.shape == flat.shape and first.silhouette_pct < 10
    np.testing.assert_allclose(first.vertices, est.predict(flat_depth, table="nominal")[0], atol=1e-6)
    step = est.track(folded_depth, first.vertices, motion)
    alone = est.predict(folded_depth, table="nominal")[0]
    error = {name: float(per_sample_mve_sym(mesh[None], folded[None])[0]) for name, mesh in
             (("tracked", step.vertices), ("alone", alone))}
    assert step.source == "carried" and step.silhouette_pct <= step.image_silhouette_pct + 5.0
    assert error["tracked"] < 0.05 and error["tracked"] < 0.5 * error["alone"], error
    with pytest.raises(ValueError, match="previous"):
        est.track(folded_depth, first.vertices[:10], motion)
    half = est.track(folded_depth, first.vertices, motion, cloth_side=0.5)  # the checkpoint's side: the same
    np.testing.assert_allclose(half.vertices, step.vertices, atol=1e-6)
