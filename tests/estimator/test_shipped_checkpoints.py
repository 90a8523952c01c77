"""The checkpoints shipped in assets/ fit the default scene and estimate freshly simulated cloths."""

import numpy as np
import pytest

from cloth_env.data.generator import GeneratorConfig, apply_action_in_view
from cloth_env.sim.camera import DepthCamera, camera_model
from cloth_env.sim.config import SceneConfig
from cloth_env.sim.simulator import ClothSim
from estimator.evaluation.metrics import mve_cm
from estimator.inference.state_estimator import DEFAULT_CHECKPOINT, ClothStateEstimator

SHIPPED = [DEFAULT_CHECKPOINT, DEFAULT_CHECKPOINT.with_name("estimator_mlp.safetensors")]


@pytest.fixture(scope="module")
def fresh_samples():
    """Three default-generator samples (seeded, not in any training set): depth (3, H, W), vertices (3, V, 3)."""
    scene = SceneConfig()
    sim = ClothSim(scene)
    camera = DepthCamera(sim.model, scene.camera)
    depth, vertices = [], []
    for seed in range(3):
        sim.reset()
        rng = np.random.default_rng([99, seed])
        for _ in range(2):
            assert apply_action_in_view(sim, GeneratorConfig(), rng, camera.pinhole) is not None
        depth.append(camera.render(sim.data))
        vertices.append(sim.vertices())
    camera.close()
    return np.stack(depth), np.stack(vertices)


@pytest.mark.parametrize("path", SHIPPED, ids=["gat", "mlp"])
def test_shipped_checkpoint_fits_the_default_scene(path, fresh_samples):
    est = ClothStateEstimator.from_checkpoint(path)
    scene = SceneConfig()
    est.check_fits(grid_n=scene.cloth.grid_n, image_size=(scene.camera.height, scene.camera.width),
                   cloth_side=scene.cloth.side, camera=camera_model(scene.camera))
    assert est.info["training"]["camera"] is not None
    depth, vertices = fresh_samples
    # Test-split mean 6.7 cm (GAT) / 6.9 cm (MLP); predicting the mean training shape gives 18.4 cm.
    assert mve_cm(est.predict(depth), vertices) < 11.0  # 6.9 cm (GAT) and 7.1 cm (MLP) here


@pytest.mark.parametrize("path", SHIPPED, ids=["gat", "mlp"])
def test_shipped_checkpoint_tolerates_depth_camera_noise(path, fresh_samples):
    """Trained with ``--depth-noise-std 0.004``: 4 mm of pixel noise costs little (6.9 to 6.9 cm for the GAT;
    checkpoints of the same settings trained on noiseless depth went from 6.8 to 17.8 cm)."""
    est = ClothStateEstimator.from_checkpoint(path)
    depth, vertices = fresh_samples
    noisy = depth + 0.004 * np.random.default_rng(0).standard_normal(depth.shape, dtype=np.float32)
    clean_error, noisy_error = mve_cm(est.predict(depth), vertices), mve_cm(est.predict(noisy), vertices)
    assert noisy_error < 1.15 * clean_error + 0.2, (clean_error, noisy_error)


@pytest.mark.parametrize("path", SHIPPED, ids=["gat", "mlp"])
def test_the_default_preset_builds_the_shipped_network(path):
    from cloth_env.sim.config import CameraConfig
    from estimator.geometry.camera import DEFAULT_CAMERA
    from estimator.network.checkpoint import read_checkpoint_config
    from estimator.network.config import preset_config

    shipped, _ = read_checkpoint_config(path)
    data = {k: getattr(shipped, k) for k in ("grid_n", "cloth_z0", "depth_mean", "depth_std")}  # from the data
    assert preset_config("default", shipped.arch, **data) == shipped
    assert camera_model(CameraConfig()) == DEFAULT_CAMERA
