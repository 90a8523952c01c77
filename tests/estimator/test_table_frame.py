"""Depth read in the table's frame (`ClothStateEstimator.predict(table=...)`): the prediction does not move with
the table, a given plane is the nominal table when it is z = 0, and too little table is a clear error."""

import numpy as np
import pytest
import torch
from box_scene import box_depth

from clothlift.core.camera import FLAT_TABLE, CameraModel
from clothlift.core.table import TableFitError, camera_in_table_frame, tilt_deg
from estimator.network.framing import pixel_rays

CAMERA = CameraModel.top_down(64, 64, 45.0, (0.0, 0.0, 1.4))
"""The training camera of the test model: the default scene's, at 64x64 pixels."""
BOXES = [(0.08, -0.05, 0.16, 0.03), (0.0, 0.04, 0.07, 0.08), (-0.12, -0.1, 0.05, 0.015)]
"""A stand-in cloth: flat-topped squares ``(x, y, half side, height)`` (m) on the table."""


@pytest.fixture(scope="module")
def estimator(tmp_path_factory):
    """A tiny untrained, perturbed GAT with framing "cloth" that records `CAMERA` as its training camera."""
    from estimator.inference.state_estimator import ClothStateEstimator
    from estimator.network.checkpoint import save_checkpoint
    from estimator.network.config import preset_config
    from estimator.network.model import build_model

    torch.manual_seed(0)
    config = preset_config("tiny", grid_n=5, framing="cloth", input_size=32, depth_mean=1.4,
                           image_height=CAMERA.height, image_width=CAMERA.width,
                           pixel_projection=tuple(CAMERA.normalized_projection().ravel()))
    model = build_model(config)
    with torch.no_grad():  # untrained, the decoder puts out the flat template whatever the image: perturb it
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    path = save_checkpoint(tmp_path_factory.mktemp("table") / "m", model, {"camera": CAMERA.to_dict()})
    return ClothStateEstimator.from_checkpoint(path)


def test_a_table_4_mm_higher_gives_the_same_mesh_in_the_tables_frame(estimator):
    """The rig thinks the table is at z = 0; it is 4 mm higher. All depth 4 mm shorter, fitted, gives the mesh of
    the true table within 1 mm. Rendered as it is (in the table's frame the camera is 4 mm lower, so the boxes'
    edges fall on other pixels of 18 mm), z stays within 1 mm and the mesh moves sideways by less than a
    quarter pixel, where the nominal table misreads the raised table as cloth."""
    clean = box_depth(CAMERA, BOXES).numpy()
    reference = estimator.predict(clean, table="fit", fit=False)
    shorter = estimator.predict(clean - np.float32(0.004), table="fit", fit=False)
    assert np.abs(shorter - reference).max() < 1e-3
    raised = box_depth(camera_in_table_frame(CAMERA, np.array([0.0, 0.0, 1.0, 0.004])), BOXES).numpy()
    np.testing.assert_allclose(estimator.table_planes(raised)[0], [0.0, 0.0, 1.0, 0.004], atol=2e-4)
    fitted = estimator.predict(raised, table="fit", fit=False)
    moved = np.linalg.norm(fitted - reference, axis=-1).mean()
    assert np.abs(fitted - reference)[..., 2].max() < 1e-3 and moved < 5e-3
    nominal = estimator.predict(raised, table="nominal", fit=False)
    assert np.linalg.norm(nominal - reference, axis=-1).mean() > 10 * moved
    batch = estimator.predict(np.stack([clean, raised]), table="fit", fit=False)  # each image gets its own fit
    np.testing.assert_allclose(batch, np.concatenate([reference, fitted]), atol=1e-5)


def test_the_true_plane_of_a_flat_table_is_the_nominal_table(estimator):
    depth = box_depth(CAMERA, BOXES).numpy()
    nominal = estimator.predict(depth, table="nominal", fit=False)
    np.testing.assert_allclose(estimator.predict(depth, table=np.asarray(FLAT_TABLE), fit=False), nominal, atol=1e-5)
    np.testing.assert_allclose(estimator.predict(depth, table="fit", fit=False), nominal, atol=1e-4)
    np.testing.assert_allclose(estimator.predict(depth, camera=CAMERA, table="fit", fit=False), nominal, atol=1e-4)
    with pytest.raises(ValueError, match="unit vector"):
        estimator.predict(depth, table=np.array([0.0, 0.0, 2.0, 0.0]))
    with pytest.raises(ValueError, match="towards the camera"):
        estimator.predict(depth, table=np.array([0.0, 0.0, -1.0, 0.0]))
    with pytest.raises(ValueError, match="table must be one of"):
        estimator.predict(depth, table="level")


def test_a_tilted_table_is_read_with_the_tilted_camera_it_implies(estimator):
    """A table tilted 4 degrees to the rig: fitted, the prediction is the one with the true camera in the table's
    frame (tilted 4 degrees) within 1 mm, and near the straight-down view of the same scene."""
    normal = np.array([np.sin(np.radians(4.0)), 0.0, np.cos(np.radians(4.0))])
    plane = np.array([*normal, 0.006])
    seen_by = camera_in_table_frame(CAMERA, plane)
    assert tilt_deg(seen_by) == pytest.approx(4.0)
    depth = box_depth(seen_by, BOXES).numpy()
    fitted = estimator.predict(depth, table="fit", fit=False)
    truth = estimator.predict(depth, camera=seen_by, table="nominal", fit=False)
    assert np.abs(fitted - truth).max() < 1e-3
    straight = estimator.predict(box_depth(CAMERA, BOXES).numpy(), table="nominal", fit=False)
    assert np.linalg.norm(fitted - straight, axis=-1).mean() < 0.01
    np.testing.assert_allclose(estimator.predict(depth, table=plane, fit=False), truth, atol=1e-4)


def test_too_little_table_is_a_clear_error(estimator):
    """A dome filling most of the view (no plane holds enough of it) over a table that is mostly missing."""
    projection = torch.tensor(CAMERA.normalized_projection(), dtype=torch.float32)
    rays, origin = (t.numpy().astype(np.float64) for t in pixel_rays(projection, CAMERA.height, CAMERA.width))
    depth = -origin[2] / rays[:, 2]
    hit = origin + depth[:, None] * rays
    r2 = (hit[:, :2] ** 2).sum(1)
    dome = r2 < 0.55 ** 2
    depth = np.where(dome, (0.3 * (1 - r2 / 0.55 ** 2) - origin[2]) / rays[:, 2], depth)  # z = 0.3 (1 - r^2/R^2)
    depth[~dome & (np.arange(len(depth)) % 40 != 0)] = 0.0  # the table: missing, but for every 40th pixel
    depth = depth.reshape(CAMERA.image_size).astype(np.float32)
    with pytest.raises(TableFitError, match="table='nominal'") as err:
        estimator.predict(depth, table="fit")
    assert "table in view" in str(err.value)
    assert estimator.predict(depth, table="nominal").shape == (1, 25, 3)  # the nominal table still reads it


def test_a_camera_framed_checkpoint_reads_only_the_nominal_table(estimator, tmp_path):
    from estimator.inference.state_estimator import ClothStateEstimator
    from estimator.network.checkpoint import save_checkpoint
    from estimator.network.model import build_model

    config = estimator.config.replace(framing="camera", pixel_projection=None)
    camera_framed = ClothStateEstimator.from_checkpoint(save_checkpoint(tmp_path / "c", build_model(config),
                                                                        {"camera": CAMERA.to_dict()}))
    depth = box_depth(CAMERA, BOXES).numpy()
    assert camera_framed.predict(depth).shape == (1, 25, 3)
    for table in ("fit", np.asarray(FLAT_TABLE)):
        with pytest.raises(ValueError, match="framing 'camera'.*table='nominal'"):
            camera_framed.predict(depth, table=table)


def test_the_cloth_mask_ignores_a_noisy_tables_speckle():
    from clothlift.core.table import cloth_mask

    camera = CameraModel.top_down(96, 96, 45.0, (0.0, 0.0, 1.4))
    clean = np.full((96, 96), 1.4)
    clean[40:56, 40:56] = 1.4 - 0.02  # a 2 cm high patch
    truth = clean < 1.39
    mask, _ = cloth_mask(clean, camera, np.asarray(FLAT_TABLE))
    np.testing.assert_array_equal(mask, truth)
    noisy = clean + np.random.default_rng(0).normal(0.0, 0.003, clean.shape)  # 3 mm: a third over 3 mm
    mask, filtered = cloth_mask(noisy, camera, np.asarray(FLAT_TABLE))
    assert (mask & ~truth).sum() < 0.005 * (~truth).sum() and mask[truth].mean() > 0.95
    assert np.abs(filtered - clean).std() < np.abs(noisy - clean).std()
