"""The fast fit of a mesh to its depth image (`estimator.inference.depth_fit`)."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.inference.depth_fit import DepthFitConfig, fit_to_depth


@pytest.fixture(scope="module")
def flat_view():
    from cloth_env.sim.camera import DepthCamera, camera_model
    from cloth_env.sim.config import SceneConfig
    from cloth_env.sim.simulator import ClothSim
    from clothlift.core.grid import TemplateGraph

    scene = SceneConfig()
    sim = ClothSim(scene)
    camera = DepthCamera(sim.model, scene.camera)
    depth = camera.render(sim.data)
    camera.close()
    template = TemplateGraph(scene.cloth.grid_n, scene.cloth.side, scene.cloth.radius)
    return depth, camera_model(scene.camera), sim.vertices(), template


def test_a_misplaced_mesh_moves_onto_the_surface_and_into_the_outline(flat_view):
    depth, camera, truth, template = flat_view
    from clothlift.core.camera import FLAT_TABLE
    from estimator.evaluation.metrics import silhouette_errors

    # 12 % too long, 10 % too narrow and 2 cm above the surface the camera sees
    wrong = truth * np.array([1.12, 0.9, 1.0], dtype=np.float32) + np.array([0.0, 0.0, 0.02], dtype=np.float32)
    fitted = fit_to_depth(wrong[None], depth[None], camera, template)[0]
    assert fitted.shape == truth.shape and fitted.dtype == np.float32
    before, after = (np.linalg.norm(m - truth, axis=1).mean() for m in (wrong, fitted))
    assert after < 0.6 * before
    assert np.abs(fitted[:, 2] - truth[:, 2]).max() < 0.002  # on the flat cloth's surface

    def outline_error(mesh: np.ndarray) -> float:
        return float(silhouette_errors(mesh[None], depth[None], [camera], np.array([FLAT_TABLE]))[0])

    assert outline_error(fitted) < 0.65 * outline_error(wrong)


def test_a_mesh_that_fits_stays_and_an_empty_image_changes_nothing(flat_view):
    depth, camera, truth, template = flat_view
    np.testing.assert_allclose(fit_to_depth(truth[None], depth[None], camera, template)[0], truth, atol=0.004)
    table_only = np.full_like(depth, float(camera.position[2]))
    moved = truth + 0.05
    np.testing.assert_array_equal(fit_to_depth(moved[None], table_only[None], camera, template)[0], moved)
    with pytest.raises(ValueError, match="same B"):
        fit_to_depth(truth[None], depth[None].repeat(2, 0), camera, template)
    with pytest.raises(ValueError, match="iterations"):
        DepthFitConfig(iterations=-1)


def test_predict_with_the_fit_is_the_fitted_prediction(flat_view):
    from estimator.inference.state_estimator import ClothStateEstimator

    depth, camera, _, template = flat_view
    est = ClothStateEstimator.default()
    plain, fitted = est.predict(depth, table="nominal", fit=False), est.predict(depth, table="nominal")
    np.testing.assert_allclose(fitted, fit_to_depth(plain, depth[None], est.camera, est.model.template), atol=1e-5)
    assert not np.allclose(plain, fitted)
    np.testing.assert_allclose(est.predict(depth), fitted, atol=1e-3)  # the default: fitted table, fitted mesh
