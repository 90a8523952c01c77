import numpy as np
import pytest
import torch

from estimator.checkpoint import CheckpointError, save_checkpoint
from estimator.inference import DEFAULT_CHECKPOINT, ClothStateEstimator
from estimator.model import build_model, preset_config


@pytest.fixture(scope="module")
def estimator(tmp_path_factory):
    torch.manual_seed(0)
    model = build_model(preset_config("tiny", grid_n=5, image_height=32, image_width=40))
    return ClothStateEstimator.from_checkpoint(save_checkpoint(tmp_path_factory.mktemp("ckpt") / "m", model))


def depth(*shape):
    return (0.9 + 0.1 * np.random.default_rng(0).random(shape)).astype(np.float32)


def test_predict_shapes_and_types(estimator):
    assert (estimator.grid_n, estimator.image_size) == (5, (32, 40))
    one = estimator.predict(depth(32, 40))
    many = estimator.predict(depth(3, 32, 40))
    assert one.shape == (1, 25, 3) and many.shape == (3, 25, 3)
    assert isinstance(one, np.ndarray) and one.dtype == np.float32
    out = estimator.predict(torch.from_numpy(depth(2, 32, 40)))
    assert isinstance(out, torch.Tensor) and out.shape == (2, 25, 3)
    assert np.allclose(estimator.predict(depth(3, 32, 40)[:1]), many[:1], atol=1e-5)
    assert estimator.predict_steps(depth(32, 40)).shape == (3 + 1, 1, 25, 3)


@pytest.mark.parametrize("bad,message", [
    (depth(32, 40).astype(np.float64), "float32"),
    ((depth(32, 40) * 1000).astype(np.int32), "float32"),
    (depth(40, 32), r"\(32, 40\)"),
    (depth(1, 1, 32, 40), r"\(B, 32, 40\)"),
    (depth(32), "shape"),
])
def test_predict_refuses_wrong_dtypes_and_shapes(estimator, bad, message):
    with pytest.raises(ValueError, match=message):
        estimator.predict(bad)


def test_predict_refuses_nan_inf_and_negative(estimator):
    for value, message in ((np.nan, "NaN"), (np.inf, "NaN or infinite"), (-1.0, "negative")):
        x = depth(32, 40)
        x[3, 4] = value
        with pytest.raises(ValueError, match=message):
            estimator.predict(x)
    with pytest.raises(TypeError, match="numpy array or torch tensor"):
        estimator.predict([[0.9] * 40] * 32)


def test_check_compatible_names_the_mismatch(estimator):
    estimator.check_compatible(grid_n=5, image_size=(32, 40))
    with pytest.raises(CheckpointError, match="5x5 template"):
        estimator.check_compatible(grid_n=21)


def test_to_device_round_trip(estimator):
    assert estimator.to("cpu").device.type == "cpu"
    if torch.cuda.is_available():
        out = estimator.to("cuda").predict(depth(32, 40))
        assert isinstance(out, np.ndarray) and out.shape == (1, 25, 3)
        estimator.to("cpu")


def test_default_loads_the_shipped_checkpoint_or_says_how_to_make_it():
    if DEFAULT_CHECKPOINT.is_file():
        assert ClothStateEstimator.default().grid_n >= 2
    else:
        with pytest.raises(FileNotFoundError, match="clothlift train"):
            ClothStateEstimator.default()


def test_predict_refined_needs_the_training_camera(estimator, tmp_path):
    with pytest.raises(ValueError, match="camera"):
        estimator.predict_refined(depth(32, 40))
    camera = {"width": 40, "height": 32, "fx": 38.6, "fy": 38.6, "cx": 20.0, "cy": 16.0, "pos": [0.0, 0.0, 1.4],
              "world_from_camera": [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]}
    with_camera = ClothStateEstimator(estimator.model, {"training": {"camera": camera}})
    refined = with_camera.predict_refined(np.full((2, 32, 40), 1.39, np.float32))
    assert refined.shape == (2, 25, 3) and refined.dtype == np.float32 and np.isfinite(refined).all()
