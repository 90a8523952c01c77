"""The fast fit of a mesh to its depth image (`estimator.inference.depth_fit`)."""

from __future__ import annotations

import numpy as np
import pytest

from clothlift.core.camera import CameraModel
from clothlift.core.grid import TemplateGraph
from estimator.inference.depth_fit import DepthFitConfig, RefineConfig, fit_to_depth, refine_to_depth

CAMERA = CameraModel(64, 64, 77.25, 77.25, 32.0, 32.0, (0.0, 0.0, 1.4))
RADIUS = 0.004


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


def flat_cloth_depth(template: TemplateGraph, shift_x: float) -> tuple[np.ndarray, np.ndarray]:
    """A flat cloth lying on the table moved by ``shift_x`` (m): its vertices (V, 3) and depth (64, 64)."""
    truth = template.vertices + np.array([shift_x, 0.0, 0.0], np.float32)
    depth = np.full((64, 64), 1.4, np.float32)
    lo = CAMERA.project(truth.min(0, keepdims=True))[0]
    hi = CAMERA.project(truth.max(0, keepdims=True))[0]
    (c0, c1), (r0, r1) = sorted((lo[0], hi[0])), sorted((lo[1], hi[1]))
    depth[int(np.ceil(r0)):int(r1), int(np.ceil(c0)):int(c1)] = 1.4 - 2 * RADIUS  # the cloth's top surface
    return truth, depth


@pytest.mark.parametrize("method", ["fast", "refine"])
def test_both_fits_move_a_misplaced_mesh_onto_the_cloth_and_ignore_an_arm_and_holes(method):
    template = TemplateGraph(9, 0.3, RADIUS)
    truth, depth = flat_cloth_depth(template, shift_x=0.05)
    guess = template.vertices.copy()                       # the prediction: 5 cm off in x

    def fitted(image: np.ndarray) -> np.ndarray:
        if method == "fast":
            return fit_to_depth(guess[None], image[None], CAMERA, template)[0]
        return refine_to_depth(guess[None], image[None], CAMERA, template)[0]

    clean = fitted(depth)
    before = np.linalg.norm(guess - truth, axis=-1).mean()
    after = np.linalg.norm(clean - truth, axis=-1).mean()
    assert after < 0.5 * before, (before, after)
    # edges near rest length (the 64-pixel image draws the outline up to a 1.8 cm pixel inside the cloth; the
    # refinement's edge term acts only beyond 5 %)
    strain = np.abs(template.edge_stretch(clean) - 1).mean()
    assert strain < (0.05 if method == "fast" else 0.08) and clean[:, 2].min() > 0.0
    arm = depth.copy()
    arm[:6, 28:36] = 0.9                                   # an arm reaching in from the border, 0.5 m up
    arm[6:30, 30:34] = 0.9
    holes = depth.copy()
    holes[::5, ::3] = 0.0                                  # missing pixels are no points
    for image in (arm, holes):  # still a fit (read as points 0.5 m up, the arm leaves 3.2 and 14 cm)
        error = np.linalg.norm(fitted(image) - truth, axis=-1).mean()
        assert error < 0.6 * before, (method, error, after)


def test_zero_steps_return_the_prediction_and_bad_shapes_are_refused():
    template = TemplateGraph(5, 0.3, RADIUS)
    truth, depth = flat_cloth_depth(template, 0.0)
    assert np.array_equal(refine_to_depth(truth[None], depth[None], CAMERA, template, RefineConfig(steps=0))[0], truth)
    with pytest.raises(ValueError, match="same B"):
        refine_to_depth(truth[None], np.stack([depth, depth]), CAMERA, template)
    with pytest.raises(ValueError, match="steps"):
        RefineConfig(steps=-1)
    with pytest.raises(ValueError, match="occluder_margin"):
        DepthFitConfig(occluder_margin=0.0)


def test_an_occluder_is_nearer_than_the_cloth_and_touches_the_border():
    from clothlift.core.camera import FLAT_TABLE
    from clothlift.core.table import occluder_mask

    template = TemplateGraph(9, 0.3, RADIUS)
    _, depth = flat_cloth_depth(template, 0.0)
    depth[:10, 30:34] = 0.9            # from the border: an arm
    depth[40:44, 40:44] = 0.9          # as high, but inside the image: a held cloth's gripper, say
    mask = occluder_mask(depth, CAMERA, np.asarray(FLAT_TABLE), cloth_top=2 * RADIUS)
    assert mask[:10, 30:34].all() and mask.sum() == 40
    assert not occluder_mask(depth, CAMERA, np.asarray(FLAT_TABLE), cloth_top=0.6).any()  # a cloth that high
