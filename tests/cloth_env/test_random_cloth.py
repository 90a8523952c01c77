"""Environments on a cloth drawn per start state: ``material="random"`` and ``cloth_side="random"``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cloth_env  # noqa: F401  (registers the tasks)
from cloth_env.data.generator import GeneratorConfig
from cloth_env.envs.start_states import StartStateSource
from cloth_env.sim.config import SceneConfig
from cloth_env.sim.material import SIDE_RANGE, MaterialRanges
from cloth_env.sim.simulator import ClothSim


def make(scene: SceneConfig, task: str = "ClothFlatten-v0", **kwargs):
    options = {"obs_mode": "mesh_true", "scene": scene, "material": "random", "cloth_side": "random",
               "start_states": "flat", **kwargs}
    return gym.make(task, **options)


def test_each_episode_draws_its_cloth_from_the_seed_and_the_task_follows_its_size(small_scene):
    env = make(small_scene)
    sides, starts = [], []
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        u = env.unwrapped
        assert u.sim.cloth.side == info["cloth_side"] and u.sim.cloth.bending == info["bending"] > 0
        assert SIDE_RANGE[0] <= info["cloth_side"] <= SIDE_RANGE[1]
        assert u.action.workspace == pytest.approx(0.5 * info["cloth_side"] / 0.5)  # the 0.5 m cloth's 0.5 m
        assert env.observation_space.contains(obs)
        starts.append(obs)
        obs, _, _, _, step = env.step(env.action_space.sample())
        assert not step["sim_unstable"] and 0 < step["coverage"] <= 1.05
        sides.append(info["cloth_side"])
    assert len(set(sides)) == 3
    obs, info = env.reset(seed=0)  # the same seed: the same cloth and start
    assert info["cloth_side"] == sides[0]
    np.testing.assert_array_equal(obs, starts[0])
    env.close()


def test_a_fixed_cloth_reports_no_draw_and_keeps_the_lengths(small_scene):
    env = gym.make("ClothLift-v0", obs_mode="mesh_true", scene=small_scene, cloth_side=0.3, start_states="flat")
    _, info = env.reset(seed=0)
    assert "cloth_side" not in info and env.unwrapped.height_cap == pytest.approx(0.24)
    env.close()


def test_a_pool_state_has_its_own_cloth_and_is_simulated_on_it(small_scene, tmp_path, monkeypatch):
    monkeypatch.setenv("CLOTHLIFT_CACHE_DIR", str(tmp_path))
    generator = GeneratorConfig(scene=small_scene, max_actions=1, materials=MaterialRanges(), cloth_sides=SIDE_RANGE)
    pool = StartStateSource("cache", generator, pool_size=2, pool_seed=0)
    assert pool.draws_cloth and pool.cloth_of(0) == pool.cloth_of(0) != pool.cloth_of(1)
    assert pool.directory != StartStateSource("cache", GeneratorConfig(scene=small_scene), 2, 0).directory
    with pytest.raises(ValueError, match="another cloth"):
        pool.state(ClothSim(small_scene), 0)
    state = pool.state(ClothSim(SceneConfig(cloth=pool.cloth_of(0), camera=small_scene.camera)), 0)
    assert state.shape == (81, 3) and np.isfinite(state).all()
    side = pool.cloth_of(0).side
    assert np.ptp(state[:, :2], axis=0).max() < side * 1.2  # a cloth of its own size


def test_estimated_meshes_need_a_checkpoint_of_every_drawn_size(small_scene, env_files):
    with pytest.raises(Exception, match="trained on a 0.5 m cloth"):
        make(small_scene, obs_mode="mesh_estimated", checkpoint=env_files["checkpoint"])
    with pytest.raises(ValueError, match="'random'"):
        make(small_scene, cloth_side="big")


def test_start_states_of_another_cloth_are_refused(small_scene, env_files):
    with pytest.raises(ValueError, match="0.5 m cloth, and this environment's cloth is 0.3 m"):
        gym.make("ClothLift-v0", obs_mode="mesh_true", cloth_side=0.3, start_states="eval")
    with pytest.raises(ValueError, match="draws a cloth for each start state"):
        make(small_scene, start_states=env_files["start_states"])


def test_the_shipped_estimator_reads_a_smaller_cloth_at_its_size():
    env = gym.make("ClothFlatten-v0", obs_mode="mesh_estimated", cloth_side=0.3, start_states="flat")
    obs, _ = env.reset(seed=0)
    mesh = env.unwrapped.layout.split(obs)["mesh"]
    truth = env.unwrapped.sim.vertices()
    assert np.ptp(mesh[:, 0]) == pytest.approx(np.ptp(truth[:, 0]), abs=0.04)  # 0.3 m, not the template's 0.5
    env.close()
