"""`evaluate` reads each sample as it was recorded: its own camera, table plane and cloth side, with the shipped
checkpoint on a few of the crumpled evaluation states rendered straight down and through a drawn rig."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clothlift.core.camera import FLAT_TABLE
from clothlift.core.storage import open_dataset
from estimator.evaluation.evaluate import Views, evaluate, load_views, predict_views, rig_frame, table_frames
from estimator.evaluation.metrics import summary
from estimator.inference.state_estimator import DEFAULT_CHECKPOINT, ClothStateEstimator

STORE = Path(__file__).resolve().parents[2] / "assets" / "start_states" / "crumpled_eval"
SAMPLES = 4


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    """``(clean, rig)``: the store's states seen straight down over the flat table, and seen by a camera tilted up
    to 5 degrees over a true table up to 1 cm off the rig's z = 0 (each view records both)."""
    from cloth_env.data.views import ViewConfig, render_views

    root = tmp_path_factory.mktemp("views")
    clean = render_views(STORE, root / "clean", ViewConfig(views=1), show_progress=False)["directory"]
    rig = render_views(STORE, root / "rig", ViewConfig(views=1, camera_tilt_deg=5.0, table_offset=0.01),
                       show_progress=False)["directory"]
    return clean, rig


def run(data: str, table: str) -> dict:
    return evaluate(DEFAULT_CHECKPOINT, data, "all", levels=(0.0,), shapes=(), missing=(), surface=False,
                    table=table, max_samples=SAMPLES, fit=False)


def test_a_rig_view_read_on_its_fitted_table_scores_like_the_clean_view(views):
    clean, rig = views
    _, _, planes = load_views(rig, "all", SAMPLES)
    assert np.abs(planes[:, 3]).max() > 0.005  # the drawn tables are millimetres off z = 0
    reference = run(clean, "nominal")
    fitted = run(rig, "fit")
    nominal = run(rig, "nominal")
    assert fitted["views"] == {"own_camera": SAMPLES, "own_side": 0, "offset_table": SAMPLES}
    assert fitted["table_fit"]["failures"] == 0 and fitted["table_fit"]["offset_error_mm"] < 0.1
    assert fitted["mve_sym_cm"] == pytest.approx(reference["mve_sym_cm"], rel=0.05)
    assert fitted["trtm_l1_cm"] == pytest.approx(reference["trtm_l1_cm"], rel=0.05)
    assert fitted["silhouette_pct"] == pytest.approx(reference["silhouette_pct"], abs=3.0)
    assert nominal["mve_sym_cm"] > 1.5 * reference["mve_sym_cm"]  # the rig's z = 0 is not the table: scored so


def test_views_of_the_training_camera_on_the_nominal_table_are_predicted_as_before(views):
    clean, _ = views
    est = ClothStateEstimator.from_checkpoint(DEFAULT_CHECKPOINT)
    depth, vertices = open_dataset(clean).subset(slice(0, SAMPLES)).arrays()
    sides = np.full(SAMPLES, 0.5)
    expected = summary(est.model.meshes(depth), vertices, False, sides)
    result = run(clean, "nominal")
    assert result["views"] == {"own_camera": 0, "own_side": 0, "offset_table": 0}
    assert all(result[k] == expected[k] for k in expected)


def test_samples_of_another_side_are_read_at_their_side(views):
    clean, _ = views
    est = ClothStateEstimator.from_checkpoint(DEFAULT_CHECKPOINT)
    depth, _ = open_dataset(clean).subset(slice(0, 2)).arrays()
    recorded = Views(np.array([0.3, 0.5]), [est.camera, est.camera], np.tile(np.asarray(FLAT_TABLE), (2, 1)))
    pred, planes, failures = predict_views(est, depth, recorded)
    assert planes is None and failures == 0
    np.testing.assert_allclose(pred[:1], est.predict(depth[:1], table="nominal", cloth_side=0.3, fit=False), atol=1e-6)
    np.testing.assert_allclose(pred[1:], est.model.meshes(depth[1:]), atol=1e-6)


def test_rig_and_table_frames_are_inverse():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(2, 5, 3))
    normal = np.array([0.05, -0.03, 1.0]) / np.linalg.norm([0.05, -0.03, 1.0])
    planes = np.array([FLAT_TABLE, [*normal, 0.01]])
    moved = rig_frame(points, planes)
    assert np.array_equal(moved[0], points[0]) and not np.allclose(moved[1], points[1])
    np.testing.assert_allclose(table_frames(moved, planes), points, atol=1e-12)
    assert np.allclose(normal @ rig_frame(np.zeros((1, 1, 3)), planes[1:])[0, 0], 0.01)  # the table's origin
