"""Test-time symmetries: the mean of the predictions of the turned and mirrored world
(`estimator.inference.symmetries`, ``predict(symmetries=)``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clothlift.core.grid import grid_symmetries
from estimator.inference.symmetries import mean_of_turns, table_symmetries

STORE = Path(__file__).resolve().parents[2] / "datasets" / "crumpled"


def test_the_table_symmetries_are_the_square_s_eight():
    g = table_symmetries()
    assert g.shape == (8, 3, 3) and np.array_equal(g[0], np.eye(3))
    np.testing.assert_allclose(g @ g.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (8, 3, 3)), atol=1e-12)
    assert (g[:, 2, 2] == 1).all()  # z kept
    flat = {tuple(m.round().astype(int).ravel()) for m in g}
    assert len(flat) == 8 and all(tuple((a @ b).round().astype(int).ravel()) in flat for a in g for b in g)


def test_turned_copies_of_one_mesh_average_back_to_it_whatever_their_labels():
    rng = np.random.default_rng(0)
    n = 5
    mesh = rng.normal(size=(n * n, 3))
    perms = grid_symmetries(n)
    import torch

    turned = np.stack([(mesh @ g.T)[perms[k % 8]] for k, g in enumerate(table_symmetries())])  # relabelled too
    out = mean_of_turns(torch.from_numpy(turned[None]), n)[0].numpy()
    np.testing.assert_allclose(out, mesh, atol=1e-12)


@pytest.fixture(scope="module")
def crumpled_view():
    from cloth_env.sim.camera import DepthCamera, camera_model
    from cloth_env.sim.config import SceneConfig
    from cloth_env.sim.simulator import ClothSim
    from clothlift.core.store import open_states

    scene = SceneConfig()
    sim = ClothSim(scene)
    sim.set_state(open_states(STORE).vertices[3])
    camera = DepthCamera(sim.model, scene.camera)
    depth = camera.render(sim.data)
    camera.close()
    return depth, camera_model(scene.camera), sim.vertices()


def test_the_mean_of_eight_turns_turns_with_the_world(crumpled_view):
    """Reading the image with the camera turned a quarter about the table's axis turns the world; the estimate
    of eight turns turns with it (the same eight predictions), where one prediction alone does not."""
    from estimator.evaluation.metrics import mve_sym_cm
    from estimator.inference.state_estimator import ClothStateEstimator

    depth, camera, truth = crumpled_view
    est = ClothStateEstimator.default()
    quarter = table_symmetries()[1]
    turned_camera = camera.moved(quarter, np.zeros(3))

    def estimate(seen_by, count: int) -> np.ndarray:
        return est.predict(depth, seen_by, table="nominal", fit=False, symmetries=count)[0]

    gap = {k: mve_sym_cm((estimate(camera, k) @ quarter.T)[None], estimate(turned_camera, k)[None]) for k in (1, 8)}
    assert gap[8] < 0.05 and gap[1] > 5 * gap[8]  # cm
    one, eight = (mve_sym_cm(estimate(camera, k)[None], truth[None]) for k in (1, 8))
    assert eight < 1.1 * one


def test_a_symmetry_count_other_than_1_4_or_8_is_refused(crumpled_view):
    from estimator.inference.state_estimator import ClothStateEstimator

    depth, camera, _ = crumpled_view
    with pytest.raises(ValueError, match=r"symmetries must be one of \(1, 4, 8\)"):
        ClothStateEstimator.default().predict(depth, camera, symmetries=3)
