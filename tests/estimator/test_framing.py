"""The cloth-centred input: a metric height-map window centred on the cloth, from any camera."""

import numpy as np
import pytest
import torch
from box_scene import box_depth

from clothlift.core.camera import DEFAULT_CAMERA, CameraModel
from estimator.network.config import preset_config
from estimator.network.framing import ClothWindow
from estimator.network.model import build_model

SIDE, CELLS = 0.8, 64


def window_for(camera: CameraModel) -> ClothWindow:
    return ClothWindow(tuple(camera.normalized_projection().ravel()), camera.image_size, CELLS, SIDE)


def test_the_window_is_centred_on_the_cloth_and_holds_its_heights():
    window = window_for(DEFAULT_CAMERA)
    depth = box_depth(DEFAULT_CAMERA, [(0.12, -0.05, 0.15, 0.05)])
    grid, centre = window(depth[None])
    np.testing.assert_allclose(centre[0].numpy(), [0.12, -0.05], atol=0.01)
    filled = grid[0, 0] > 0
    assert filled.float().sum().item() * (SIDE / CELLS) ** 2 == pytest.approx(0.3 ** 2, rel=0.15)
    assert grid[0, 0][filled].mean().item() == pytest.approx(0.05 / window.height_scale, rel=0.02)
    rows, cols = torch.nonzero(filled, as_tuple=True)  # the square sits in the middle of the window
    middle = (CELLS - 1) / 2
    assert abs(rows.float().mean().item() - middle) < 1.5 and abs(cols.float().mean().item() - middle) < 1.5


def test_an_arm_above_the_band_and_missing_pixels_do_not_move_the_window():
    window = window_for(DEFAULT_CAMERA)
    clean = box_depth(DEFAULT_CAMERA, [(0.0, 0.0, 0.15, 0.05)])
    armed = box_depth(DEFAULT_CAMERA, [(0.0, 0.0, 0.15, 0.05), (0.3, 0.1, 0.05, 0.6)])
    holed = clean.clone()
    holed[62:66, :] = 0.0  # a band of missing pixels across the middle
    holed[10, 10] = float("nan")
    grids, centres = window(torch.stack([clean, armed, holed]))
    np.testing.assert_allclose(centres.numpy(), np.zeros((3, 2)), atol=0.01)
    assert torch.equal(grids[0], grids[1])  # the arm, 0.6 m up, is not cloth


def test_another_camera_gives_the_same_window():
    lower = CameraModel.top_down(256, 256, 50.0, (0.05, 0.0, 1.0))
    boxes = [(0.1, 0.1, 0.12, 0.04), (0.0, 0.05, 0.05, 0.1)]
    a, ca = window_for(DEFAULT_CAMERA)(box_depth(DEFAULT_CAMERA, boxes)[None])
    b, cb = window_for(DEFAULT_CAMERA)(box_depth(lower, boxes)[None],
                                       torch.tensor(lower.normalized_projection(), dtype=torch.float32))
    np.testing.assert_allclose(ca.numpy(), cb.numpy(), atol=0.01)
    overlap = ((a > 0) & (b > 0)).float().sum() / ((a > 0) | (b > 0)).float().sum()
    assert overlap.item() > 0.85
    with pytest.raises(ValueError, match="pass that camera's projection"):
        window_for(DEFAULT_CAMERA)(box_depth(lower, boxes)[None])


@pytest.mark.parametrize("arch", ["gat", "mlp"])
def test_an_untrained_cloth_framed_model_puts_the_flat_template_on_the_cloth(arch):
    torch.manual_seed(0)
    config = preset_config("tiny", arch, grid_n=5, framing="cloth", input_size=32,
                           image_height=DEFAULT_CAMERA.height, image_width=DEFAULT_CAMERA.width)
    model = build_model(config).eval()
    assert model.fill_value == 0.0  # an erased pixel is a missing one
    depth = box_depth(DEFAULT_CAMERA, [(-0.1, 0.2, 0.2, 0.03)])[None]
    with torch.no_grad():
        out = model(depth)
    template = torch.from_numpy(model.template.vertices)
    if arch == "gat":  # its decoder starts at zero: the template itself, in the window frame
        np.testing.assert_allclose((out[0] - template).numpy(), np.tile([-0.1, 0.2, 0.0], (25, 1)), atol=0.01)
    else:
        assert out.shape == (1, 25, 3)
        moved = build_model(config).eval()
        moved.load_state_dict(model.state_dict())
        shifted = box_depth(DEFAULT_CAMERA, [(0.0, 0.2, 0.2, 0.03)])[None]
        with torch.no_grad():  # the same cloth 10 cm further: the same mesh 10 cm further
            delta = (moved(shifted) - out)[0].mean(0).numpy()
        np.testing.assert_allclose(delta, [0.1, 0.0, 0.0], atol=0.015)


def test_a_cloth_framed_estimator_reads_another_camera(tmp_path):
    from estimator.inference.state_estimator import ClothStateEstimator
    from estimator.network.checkpoint import save_checkpoint

    torch.manual_seed(0)
    config = preset_config("tiny", grid_n=5, framing="cloth", input_size=32, depth_mean=1.4,
                           image_height=DEFAULT_CAMERA.height, image_width=DEFAULT_CAMERA.width)
    model = build_model(config)
    with torch.no_grad():  # untrained, the decoder puts out the flat template whatever the image: perturb it
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    estimator = ClothStateEstimator.from_checkpoint(save_checkpoint(tmp_path / "m", model))
    boxes = [(0.1, -0.05, 0.15, 0.06)]
    lower = CameraModel.top_down(160, 120, 55.0, (0.0, 0.05, 1.1))
    seen = estimator.predict(box_depth(DEFAULT_CAMERA, boxes).numpy(), fit=False)
    other = estimator.predict(box_depth(lower, boxes).numpy(), camera=lower, fit=False)
    assert np.linalg.norm(seen - other, axis=-1).mean() < 0.01  # the same window, so nearly the same mesh
    with pytest.raises(ValueError, match=r"\(120, 160\)"):
        estimator.predict(box_depth(lower, boxes).numpy())  # without its camera: refused, not misread
    camera_framed = ClothStateEstimator.from_checkpoint(
        save_checkpoint(tmp_path / "c", build_model(config.replace(framing="camera", pixel_projection=None))))
    with pytest.raises(ValueError, match="framing 'cloth'"):
        camera_framed.predict(box_depth(lower, boxes).numpy(), camera=lower)
