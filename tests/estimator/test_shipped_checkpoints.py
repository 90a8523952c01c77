"""The checkpoints shipped in assets/ fit the default scene and estimate freshly simulated cloths."""

import numpy as np
import pytest

from cloth_env.envs.start_states import EVAL_SETS, load_vertices
from cloth_env.sim.camera import DepthCamera, camera_model
from cloth_env.sim.config import SceneConfig
from cloth_env.sim.simulator import ClothSim
from clothlift.core.sensor import SensorModel
from estimator.evaluation.metrics import mve_sym_cm
from estimator.inference.state_estimator import DEFAULT_CHECKPOINT, ClothStateEstimator

SHIPPED = [DEFAULT_CHECKPOINT, DEFAULT_CHECKPOINT.with_name("estimator_mlp.safetensors")]


@pytest.fixture(scope="module")
def eval_samples():
    """The first 16 states of the shipped crumpled evaluation set (no training set holds them; fixed data, so the
    figures do not move with the simulator), rendered by the default camera: depth (16, H, W), vertices (16, V, 3)."""
    scene = SceneConfig()
    sim = ClothSim(scene)
    camera = DepthCamera(sim.model, scene.camera)
    vertices = load_vertices(EVAL_SETS["crumpled"], scene.cloth.num_vertices)[:16]
    depth = []
    for state in vertices:
        sim.set_state(state)
        depth.append(camera.render(sim.data))
    camera.close()
    return np.stack(depth), vertices


@pytest.mark.parametrize("path", SHIPPED, ids=["gat", "mlp"])
def test_shipped_checkpoint_fits_the_default_scene(path, eval_samples):
    est = ClothStateEstimator.from_checkpoint(path)
    scene = SceneConfig()
    est.check_fits(grid_n=scene.cloth.grid_n, image_size=(scene.camera.height, scene.camera.width),
                   cloth_side=scene.cloth.side, camera=camera_model(scene.camera))
    assert est.info["training"]["camera"] is not None
    depth, vertices = eval_samples
    # Trained with the symmetric loss, a prediction may carry any of the grid's 8 labellings: mve_sym is the
    # figure. About 4.5 cm (GAT) and 5.5 cm (MLP) on fresh data; the flat template at the centroid gives 9.9 cm.
    assert mve_sym_cm(est.predict(depth), vertices) < 8.0


@pytest.mark.parametrize("path", SHIPPED, ids=["gat", "mlp"])
def test_shipped_checkpoint_tolerates_depth_camera_noise(path, eval_samples):
    """Trained with 2 mm of pixel noise (``--depth-noise-std 0.002``) and half the images through the sensor
    model (``--sensor-prob 0.5``): on these states either costs at most 2 % (GAT 4.60 cm clean, 4.60 with the
    noise, 4.71 through the sensor; MLP 5.10, 5.12, 5.18)."""
    est = ClothStateEstimator.from_checkpoint(path)
    depth, vertices = eval_samples
    noisy = depth + 0.002 * np.random.default_rng(0).standard_normal(depth.shape, dtype=np.float32)
    sensed = np.stack([SensorModel().apply(d, np.random.default_rng([1, i])) for i, d in enumerate(depth)])
    clean_error = mve_sym_cm(est.predict(depth), vertices)
    for seen in (noisy, sensed):
        error = mve_sym_cm(est.predict(seen), vertices)
        assert error < 1.15 * clean_error, (clean_error, error)


@pytest.mark.parametrize("path", SHIPPED, ids=["gat", "mlp"])
def test_the_default_preset_builds_the_shipped_network(path):
    from cloth_env.sim.config import CameraConfig
    from clothlift.core.camera import DEFAULT_CAMERA
    from estimator.network.checkpoint import read_checkpoint_config
    from estimator.network.config import preset_config

    shipped, _ = read_checkpoint_config(path)
    data = {k: getattr(shipped, k) for k in ("grid_n", "cloth_z0", "depth_mean", "depth_std", "pixel_projection")}
    if shipped.arch == "mlp":  # the GAT's fields mean nothing to the MLP; its checkpoint keeps what it was given
        data.update({k: getattr(shipped, k) for k in ("message_steps",)})
    assert preset_config("default", shipped.arch, **data) == shipped
    assert camera_model(CameraConfig()) == DEFAULT_CAMERA
