"""A cloth of any side through the shipped checkpoint: ``predict(depth, cloth_side=S)``."""

from __future__ import annotations

import numpy as np
import pytest

from clothlift.core.camera import CameraModel


@pytest.fixture(scope="module")
def flat_small():
    from cloth_env.sim.camera import DepthCamera, camera_model
    from cloth_env.sim.config import ClothConfig, SceneConfig
    from cloth_env.sim.simulator import ClothSim

    scene = SceneConfig(cloth=ClothConfig(side=0.3))
    sim = ClothSim(scene)
    camera = DepthCamera(sim.model, scene.camera)
    depth = camera.render(sim.data)
    camera.close()
    return depth, camera_model(scene.camera), sim.vertices()


def test_a_smaller_cloth_is_read_at_its_own_size(flat_small):
    from estimator.inference.state_estimator import ClothStateEstimator

    depth, camera, truth = flat_small
    est = ClothStateEstimator.default()
    as_is = est.predict(depth, camera, fit=False)[0]
    sized = est.predict(depth, camera, cloth_side=0.3)[0]
    assert np.ptp(sized[:, 0]) == pytest.approx(0.3, abs=0.03)  # the flat cloth's own side
    assert np.ptp(as_is[:, 0]) > 0.4  # read as the checkpoint's 0.5 m cloth
    assert np.abs(sized[:, 2]).max() < 0.02  # flat on the table
    error = np.linalg.norm(np.sort(sized[:, :2], axis=0) - np.sort(truth[:, :2], axis=0), axis=1).mean()
    assert error < 0.02


def test_a_side_out_of_range_or_a_camera_checkpoint_is_refused(flat_small):
    from estimator.inference.sizes import scaled_view, size_factor
    from estimator.inference.state_estimator import ClothStateEstimator

    depth, camera, _ = flat_small
    with pytest.raises(ValueError, match="outside 0.25 to 0.6 m"):
        ClothStateEstimator.default().predict(depth, camera, cloth_side=0.8)
    scaled, bigger = scaled_view(depth, camera, size_factor(0.3, 0.5))
    assert isinstance(bigger, CameraModel) and scaled.dtype == np.float32
    np.testing.assert_allclose(bigger.backproject(scaled), camera.backproject(depth) * 0.5 / 0.3, atol=1e-4)
