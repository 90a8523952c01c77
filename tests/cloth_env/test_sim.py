"""Physics invariants of the cloth scene: compilation, grasping, stretch, table contact, stability."""

import numpy as np
import pytest

from cloth_env.data.generator import GeneratorConfig, apply_action, random_action
from cloth_env.sim.config import ClothConfig, SceneConfig
from cloth_env.sim.simulator import ClothSim, SimulationUnstableError


@pytest.mark.parametrize("n", [21, 51])
def test_scene_compiles_with_row_major_flat_template(n):
    sim = ClothSim(ClothConfig(grid_n=n))
    v = sim.vertices()
    assert v.shape == (n * n, 3) and v.dtype == np.float32
    spacing = 0.5 / (n - 1)
    row, col = 2, 5
    np.testing.assert_allclose(v[row * n + col, :2], [-0.25 + row * spacing, -0.25 + col * spacing], atol=1e-6)
    np.testing.assert_allclose(v[:, 2], sim.cloth.radius, atol=1e-6)
    assert sim.model.opt.timestep == pytest.approx(sim.cloth.timestep)
    sim.step(2)
    assert sim.data.ncon == n * n  # a flat cloth touches the table only: no false self-contacts


def test_thesis_preset_cloth_hangs_within_10_percent_stretch():
    from cloth_env.sim.config import scene_preset

    sim = ClothSim(scene_preset("thesis").cloth)
    assert sim.num_vertices == 2601 and sim.cloth.radius == pytest.approx(0.002)
    sim.grasp(0, (0.1, 0.1))
    sim.move({0: (0.1, 0.1, 0.06)}, speed=0.5)
    assert sim.edge_stretch().max() < 1.10


def test_grasped_vertex_follows_gripper_and_edges_stay_within_10_percent():
    sim = ClothSim()
    corner = sim.grasp(0, (-0.25, -0.25))
    assert corner == 0
    target = np.array([-0.1, -0.05, 0.40])
    sim.move({0: target}, speed=0.5)
    assert sim.edge_stretch().max() < 1.10  # hanging, while moving
    sim.hold(0.3)
    v = sim.vertices()
    assert np.linalg.norm(v[corner] - target) < 0.01
    assert v[:, 2].min() > -sim.cloth.radius  # the hanging cloth's tail lies on the table, not in it
    assert sim.edge_stretch().max() < 1.10  # hanging at rest
    sim.release()
    sim.settle(max_time=2.0)
    assert sim.edge_stretch().max() < 1.10
    assert sim.vertices()[:, 2].min() > -sim.cloth.radius


def test_two_gripper_lift_and_settle_keep_the_cloth_sound():
    sim = ClothSim()
    sim.grasp(0, (-0.2, 0.0))
    sim.grasp(1, (0.2, 0.0))
    sim.move({0: (-0.2, 0.0, 0.25), 1: (0.2, 0.0, 0.25)}, speed=0.5)
    sim.move({0: (-0.1, 0.1, 0.25), 1: (0.3, 0.1, 0.25)}, speed=0.5)
    assert sim.edge_stretch().max() < 1.10
    sim.release()
    elapsed = sim.settle(max_time=2.0)
    assert elapsed <= 2.0 + 1e-9
    assert sim.edge_stretch().max() < 1.10
    assert sim.vertices()[:, 2].min() > -sim.cloth.radius
    assert sim.max_vertex_speed() < 1.0


def test_held_steps_run_in_substeps_and_restore_the_timestep_and_solref():
    sim = ClothSim()
    timestep, solref = sim.model.opt.timestep, sim.model.eq_solref.copy()
    sim.grasp(0, (0.0, 0.0))
    start = sim.time
    sim.step(3)
    assert sim.time == pytest.approx(start + 3 * timestep)  # 3 steps of 2 substeps each
    assert sim.model.opt.timestep == timestep
    np.testing.assert_array_equal(sim.model.eq_solref, solref)
    one = ClothSim(ClothConfig(held_substeps=1))
    one.grasp(0, (0.0, 0.0))
    sim.move({0: (0.0, 0.0, 0.2)}, speed=0.5)
    one.move({0: (0.0, 0.0, 0.2)}, speed=0.5)
    assert sim.steps_taken - 3 == one.steps_taken  # same steps, each split in two for `sim`
    assert not np.allclose(sim.vertices(), one.vertices(), atol=1e-4)


TWIN = ClothConfig(held_young=8.5e5)


def test_held_steps_run_on_the_elastic_twin_and_hand_the_state_back():
    from cloth_env.sim.scene import mujoco

    sim = ClothSim(TWIN)  # held steps on the stretch-elastic twin, one step a timestep
    assert sim.cloth.held_elastic and sim.cloth.substeps(True) == 1 and not ClothConfig().held_elastic
    assert sim.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # the model of the free steps
    sim.grasp(0, (0.25, 0.25))
    start = sim.time
    sim.move({0: (0.25, 0.25, 0.3)}, speed=0.5)
    sim.move({0: (0.0, 0.25, 0.3)}, speed=0.5)
    assert sim.time == pytest.approx(start + sim.steps_taken * sim.cloth.timestep)  # no substeps
    assert sim.edge_stretch().max() < 1.06  # held from a corner, 0.3 m up
    corner = sim.grasped[0][0]
    assert np.linalg.norm(sim.vertices()[corner] - sim.gripper_positions()[0]) < 0.015  # trails a moving grasp
    sim.hold(0.1)
    assert np.linalg.norm(sim.vertices()[corner] - sim.gripper_positions()[0]) < 0.001  # and catches up
    # the state came back to the scene's own data, positions of its bodies included (what a render reads)
    flex_xpos = sim.data.flexvert_xpos[:sim.num_vertices]
    np.testing.assert_allclose(flex_xpos, sim.vertices(), atol=1e-6)
    sim.release()
    assert sim.settle() < 2.0 and sim.edge_stretch().max() < 1.10


def test_the_held_twin_is_refused_where_it_does_not_apply():
    from cloth_env.sim.scene import build_scene_xml

    with pytest.raises(ValueError, match="held_young must be a positive"):
        ClothConfig(held_young=0.0)
    bending = ClothConfig(held_young=8.5e5, bending=1e-4)  # a plate keeps its equality edges while held
    assert not bending.held_elastic and bending.substeps(True) >= 2
    with pytest.raises(ValueError, match="no held twin"):
        build_scene_xml(SceneConfig(cloth=bending), held=True)


def test_a_held_twin_step_depends_on_the_scene_state_alone():
    a, b = ClothSim(TWIN), ClothSim(TWIN)
    b.grasp(1, (-0.2, 0.1))
    b.move({1: (-0.2, 0.1, 0.2)}, speed=0.5)  # b's twin has stepped before
    b.release()
    b.reset()
    for sim in (a, b):
        sim.grasp(0, (0.1, 0.0))
        sim.move({0: (0.1, 0.0, 0.15)}, speed=0.5)
    np.testing.assert_array_equal(a.vertices(), b.vertices())


def _dropped_cloth() -> ClothSim:
    sim = ClothSim()
    sim.grasp(0, (0.1, 0.05))
    sim.move({0: (0.1, 0.05, 0.3)}, speed=0.5)
    sim.release()
    return sim


def test_settle_turns_noslip_on_only_once_the_cloth_slows_down():
    sim = _dropped_cloth()
    window = 0.1  # ClothSim.settle's default
    windows = []  # (noslip iterations, largest vertex displacement) of each settle window
    step = sim.step

    def recording_step(n=1):
        before = sim.vertices()
        iterations = int(sim.model.opt.noslip_iterations)
        step(n)
        windows.append((iterations, float(np.abs(sim.vertices() - before).max())))

    sim.step = recording_step
    elapsed = sim.settle(max_time=2.0, noslip_speed=0.3)
    iterations = [it for it, _ in windows]
    assert len(windows) == round(elapsed / window) and elapsed < 2.0
    assert iterations[-1] == sim.cloth.noslip_iterations and windows[-1][1] < 0.02 * window  # at rest, with noslip
    # off while the cloth falls faster than 0.3 m/s, then on for good
    first_on = iterations.index(sim.cloth.noslip_iterations)
    assert first_on >= 1 and set(iterations[:first_on]) == {0}
    assert set(iterations[first_on:]) == {sim.cloth.noslip_iterations}
    assert all(moved > 0.3 * window for _, moved in windows[:first_on - 1])
    assert windows[first_on - 1][1] <= 0.3 * window
    assert sim.model.opt.noslip_iterations == sim.cloth.noslip_iterations  # restored for the resting cloth
    assert sim.edge_stretch().max() < 1.10


def test_grasp_picks_the_top_most_vertex_near_the_point():
    sim = ClothSim()
    v = sim.vertices()
    v[220, 2] += 0.02  # the centre vertex raised 2 cm: it is the top-most near the centre
    sim.set_state(v)
    assert sim.vertex_at((0.01, 0.01)) == 220
    assert set(sim.grid_neighbours(0)) == {0, 1, 21, 22}
    assert len(sim.grid_neighbours(220)) == 9


def test_unstable_state_raises_and_reset_recovers():
    sim = ClothSim()
    sim.data.qvel[:] = 1e3
    with pytest.raises(SimulationUnstableError, match="exploding"):
        sim.step()
    sim.data.qpos[0] = np.nan
    with pytest.raises(SimulationUnstableError, match="NaN"):
        sim.check_stable()
    sim.reset()
    sim.step(10)
    assert np.isfinite(sim.vertices()).all()


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="grid_n"):
        ClothConfig(grid_n=2)
    sim = ClothSim()
    with pytest.raises(ValueError, match="gripper"):
        sim.grasp(2, (0, 0))
    with pytest.raises(ValueError, match="shape"):
        sim.set_state(np.zeros((3, 3)))


def test_dragging_cloth_over_the_table_and_itself_stays_within_10_percent():
    # A random generator action that stretched edges by 15 % while noslip's hard friction held the part of
    # the cloth lying on the table against the drag (noslip is now off while a gripper holds the cloth).
    sim = ClothSim()
    rng = np.random.default_rng([5, 9])
    rng.integers(1, 5)
    config = GeneratorConfig()
    action = random_action(sim, config, rng)
    start = sim.vertices()[sim.grasp(0, action[0, :2])]
    assert sim.model.opt.noslip_iterations == 0
    sim.move({0: (*start[:2], action[0, 2])}, config.speed)
    sim.move({0: (*(start[:2] + action[0, 3:5]), action[0, 2])}, config.speed)
    sim.hold(0.3)
    assert sim.edge_stretch().max() < 1.10
    sim.release()
    assert sim.model.opt.noslip_iterations == sim.cloth.noslip_iterations


def test_restore_returns_to_a_snapshot_exactly():
    sim = ClothSim()
    config = GeneratorConfig(max_actions=1, lift_max=0.1)
    before, state = sim.vertices(), sim.snapshot()
    action = np.array([[0.1, 0.1, 0.1, 0.05, 0.0], [np.nan] * 5], dtype=np.float32)
    apply_action(sim, action, config)
    first = sim.vertices()
    sim.restore(state)
    np.testing.assert_array_equal(sim.vertices(), before)
    apply_action(sim, action, config)
    np.testing.assert_array_equal(sim.vertices(), first)


def test_the_physics_identity_names_mujoco_and_the_stepping():
    import mujoco

    from cloth_env.sim.simulator import PHYSICS_REVISION, physics_identity

    assert physics_identity() == {"mujoco": mujoco.__version__, "revision": PHYSICS_REVISION}
