"""Metric depth from the headless renderer, and back-projection into the world frame."""

import numpy as np
import pytest

from cloth_env.sim.camera import DepthCamera, camera_model
from cloth_env.sim.config import CameraConfig, SceneConfig
from cloth_env.sim.simulator import ClothSim


@pytest.fixture(scope="module")
def flat():
    sim = ClothSim()
    camera = DepthCamera(sim.model, sim.config.camera)
    yield sim, camera
    camera.close()


def test_flat_cloth_depth_is_the_camera_to_surface_distance(flat):
    sim, camera = flat
    depth = camera.render(sim.data)
    assert depth.shape == (128, 128) and depth.dtype == np.float32
    surface = camera.pinhole.position[2] - (sim.vertices()[:, 2].mean() + sim.cloth.radius)
    points = camera.backproject(depth).reshape(128, 128, 3)
    on_cloth = (np.abs(points[..., 0]) < 0.24) & (np.abs(points[..., 1]) < 0.24)
    assert on_cloth.sum() > 2500  # 53 x 53 pixels from 1.4 m
    assert np.abs(depth[on_cloth] - surface).max() < 0.002
    table = (np.abs(points[..., 0]) > 0.27) | (np.abs(points[..., 1]) > 0.27)
    assert np.abs(depth[table] - camera.pinhole.position[2]).max() < 0.002


def test_backprojection_orientation_columns_are_x_rows_are_minus_y(flat):
    sim, camera = flat
    v = sim.vertices()
    v[0, 2] += 0.1  # lift the corner at (x, y) = (-0.25, -0.25) by 10 cm
    sim.set_state(v)
    depth = camera.render(sim.data)
    row, col = np.unravel_index(np.argmin(depth), depth.shape)
    assert col < 64 and row > 64  # world -x is image left, world -y is image bottom
    point = camera.backproject(depth)[row * 128 + col]
    assert np.linalg.norm(point[:2] - v[0, :2]) < 0.03
    assert abs(point[2] - (v[0, 2] + sim.cloth.radius)) < 0.01  # the nearest pixel centre, not the apex
    sim.reset()


def test_thesis_resolution_renders():
    scene = SceneConfig(camera=CameraConfig(width=1080, height=1080))
    sim = ClothSim(scene)
    camera = DepthCamera(sim.model, scene.camera)
    depth = camera.render(sim.data)
    camera.close()
    assert depth.shape == (1080, 1080)
    assert abs(float(depth[540, 540]) - (scene.camera.position[2] - 2 * sim.cloth.radius)) < 0.002


def test_backproject_refuses_a_mismatched_image(flat):
    with pytest.raises(ValueError, match="renders"):
        flat[1].pinhole.backproject(np.zeros((10, 10), np.float32))


def test_project_inverts_backproject_and_in_view_finds_points_outside_the_image(flat):
    sim, camera = flat
    pinhole = camera.pinhole
    depth = camera.render(sim.data)
    points = camera.backproject(depth)
    v, u = np.mgrid[0:128, 0:128] + 0.5
    np.testing.assert_allclose(pinhole.project(points), np.stack([u.ravel(), v.ravel()], -1), atol=1e-3)
    assert pinhole.in_view(sim.vertices())
    half_width = pinhole.position[2] * 64 / pinhole.fx  # the table edge of the image (m)
    assert not pinhole.in_view(np.array([[half_width + 0.01, 0.0, 0.0]]))
    assert not pinhole.in_view(np.array([[0.0, 0.0, 2.0]]))  # behind the camera
    assert pinhole.fovy_deg == pytest.approx(45.0) and type(pinhole).from_dict(pinhole.to_dict()) == pinhole


def test_a_quarter_turn_of_the_cloth_is_a_quarter_turn_of_its_depth_image(flat):
    from estimator.dataset.rotation import check_rotatable, rotate_quarter_turns

    sim, camera = flat
    check_rotatable(camera_model(sim.config.camera))
    sim.grasp(0, (0.15, 0.05))  # an asymmetric heap, off centre
    sim.move({0: (0.1, -0.05, 0.15)}, speed=0.5)
    sim.release()
    sim.settle(max_time=0.5)
    vertices = sim.vertices()
    depth = camera.render(sim.data)
    for turns in (1, 2, 3):
        want_depth, turned = rotate_quarter_turns(depth[None], vertices[None], np.array([turns]))
        sim.set_state(turned[0])
        got = camera.render(sim.data)
        on_cloth = np.abs(got - got.max()) > 1e-3  # pixels that see the cloth, not the bare table
        assert on_cloth.sum() > 200
        error = np.abs(got - want_depth[0])[on_cloth]
        # the same surface, pixel for pixel, but for a few pixels on steep fold edges, where the
        # rasteriser's tie-breaking rule (not rotation-invariant) picks the neighbouring surface
        assert np.median(error) < 1e-4 and np.mean(error > 2e-3) < 0.01
    sim.reset()
    with pytest.raises(ValueError, match="square image"):
        check_rotatable(camera_model(CameraConfig(width=160, height=128)))


def test_a_scaled_camera_sees_a_scaled_world_in_the_same_pixels():
    from clothlift.core.camera import CameraModel

    camera = CameraModel.top_down(64, 48, 45.0, (0.05, -0.02, 1.4))
    points = np.array([[0.1, 0.05, 0.02], [-0.2, 0.1, 0.3]])
    bigger = camera.scaled(0.5 / 0.3)
    np.testing.assert_allclose(bigger.project(points * 0.5 / 0.3), camera.project(points), atol=1e-9)
    depth = np.full((48, 64), 1.3, dtype=np.float32)
    np.testing.assert_allclose(bigger.backproject(depth * 0.5 / 0.3), camera.backproject(depth) * 0.5 / 0.3,
                               atol=1e-5)
