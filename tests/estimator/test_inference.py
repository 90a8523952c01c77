import numpy as np
import pytest
import torch

from clothlift.core.camera import CameraModel
from estimator.inference.depth_input import fill_missing
from estimator.inference.state_estimator import DEFAULT_CHECKPOINT, ClothStateEstimator
from estimator.network.checkpoint import CheckpointError, save_checkpoint
from estimator.network.config import preset_config
from estimator.network.model import build_model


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
    assert estimator.predict(depth(32, 40), all_steps=True, fit=False).shape == (3 + 1, 1, 25, 3)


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


def test_missing_pixels_are_filled_from_their_neighbours(estimator):
    clean = depth(32, 40)
    holes = clean.copy()
    holes[np.random.default_rng(1).random(holes.shape) < 0.03] = 0.0   # 3 % dropped pixels, as a real camera gives
    holes[5, 7], holes[20, 30] = np.nan, np.inf
    filled = fill_missing(torch.from_numpy(holes)[None])[0].numpy()
    assert np.isfinite(filled).all() and (filled >= 0.9).all() and (filled <= 1.0).all()
    valid = np.isfinite(holes) & (holes > 0)
    assert np.array_equal(filled[valid], holes[valid])                 # valid pixels are kept as they are
    assert np.isfinite(estimator.predict(holes)).all()
    band = clean.copy()
    band[:, 10:14] = 0.0                                               # a 4-pixel-wide gap is filled too
    assert bool(torch.isfinite(fill_missing(torch.from_numpy(band)[None])).all())


def test_predict_refuses_depth_that_cannot_come_from_the_camera(estimator):
    for bad, message in ((np.zeros((32, 40), np.float32), "valid pixels"),
                         (depth(32, 40) * 1000, "median is 9.*expected metres"),
                         (depth(32, 40) * 10, "median is 9.*expected metres"),
                         (-depth(32, 40), "negative")):
        with pytest.raises(ValueError, match=message):
            estimator.predict(bad)
    with pytest.raises(TypeError, match="numpy array or torch tensor"):
        estimator.predict([[0.9] * 40] * 32)


def test_the_training_camera_bounds_the_depth(estimator):
    camera = CameraModel(40, 32, 38.6, 38.6, 20.0, 16.0, (0.0, 0.0, 1.4), znear=0.2, zfar=1.5).to_dict()
    with_camera = ClothStateEstimator(estimator.model, {"training": {"camera": camera}})
    x = depth(32, 40)
    x[0, :5] = 1.9                                                     # beyond the far plane
    with pytest.raises(ValueError, match=r"outside the camera's range.*0.2 to 1.5 m"):
        with_camera.predict(x)


def test_check_fits_names_the_mismatch(estimator):
    estimator.check_fits(grid_n=5, image_size=(32, 40))
    with pytest.raises(CheckpointError, match="5x5 template"):
        estimator.check_fits(grid_n=21)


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


def test_the_refinement_is_an_option_of_predict_and_needs_the_camera(estimator):
    from estimator.inference.depth_fit import RefineConfig

    flat = np.full((2, 32, 40), 1.39, np.float32)
    np.testing.assert_array_equal(estimator.predict(flat, fit=RefineConfig(steps=5)), estimator.predict(flat))
    camera = CameraModel(40, 32, 38.6, 38.6, 20.0, 16.0, (0.0, 0.0, 1.4)).to_dict()
    with_camera = ClothStateEstimator(estimator.model, {"training": {"camera": camera}})
    refined = with_camera.predict(flat, fit=RefineConfig(steps=5))
    assert refined.shape == (2, 25, 3) and refined.dtype == np.float32 and np.isfinite(refined).all()
    assert not np.allclose(refined, with_camera.predict(flat, fit=False))


def test_batches_and_steps_are_options_of_predict(estimator):
    many = depth(5, 32, 40)
    np.testing.assert_allclose(estimator.predict(many, batch_size=2), estimator.predict(many), atol=1e-6)
    steps = estimator.predict(many[:2], all_steps=True, fit=False, table="nominal")
    assert steps.shape == (3 + 1, 2, 25, 3)
    np.testing.assert_allclose(steps[-1], estimator.predict(many[:2], fit=False), atol=1e-6)
    with pytest.raises(ValueError, match="fit=False"):
        estimator.predict(many[:2], all_steps=True, symmetries=4, fit=False)
    with pytest.raises(ValueError, match="fit=False"):  # a plane is no nominal table
        estimator.predict(many[:2], all_steps=True, fit=False, table=np.array([0.0, 0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="batch_size"):
        estimator.predict(many, batch_size=0)
    with pytest.raises(ValueError, match="float32"):  # the input's checks come before the table's
        estimator.predict(many.astype(np.float64) * 1000, table="fit")