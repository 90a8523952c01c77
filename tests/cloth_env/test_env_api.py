"""ClothLift-v0's API: registration, both env checkers in every mode, pickling, argument errors."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import cloth_env  # noqa: F401  (registers ClothLift-v0)
from cloth_env.envs.cloth_lift import ClothLiftEnv

MODES = [(o, a) for o in ("mesh_estimated", "mesh_true", "depth") for a in ("pick_lift", "picker")] + [
    ("mesh_tracked", "pick_lift")]


def test_import_is_cheap_and_both_ids_make_the_env(small_kwargs):
    code = ("import sys, cloth_env, gymnasium\n"
            "assert 'mujoco' not in sys.modules and 'torch' not in sys.modules, 'loaded MuJoCo/torch'\n"
            "assert 'ClothLift-v0' in gymnasium.registry\n")
    subprocess.run([sys.executable, "-c", code], check=True)
    # a fresh interpreter that never imported cloth_env: the module-qualified id imports it
    code = (f"import gymnasium\nenv = gymnasium.make('cloth_env:ClothLift-v0', **{small_kwargs('mesh_true')!r})\n"
            "print(env.reset(seed=0)[0].shape, env.spec.max_episode_steps)\n")
    code = "from cloth_env.sim.config import *\n" + code
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.split() == ["(247,)", "200"]  # 81 * 3 + 4


@pytest.mark.parametrize("obs_mode,action_mode", MODES)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(small_kwargs, obs_mode, action_mode):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("ClothLift-v0", **small_kwargs(obs_mode, action_mode))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # with a spec: also makes the env in each render mode and closes it twice
        sb3_check_env(env.unwrapped, warn=True)
    env.close()
    assert [str(w.message) for w in caught] == []


def test_spaces_and_layout(small_kwargs):
    env = ClothLiftEnv(**small_kwargs("mesh_true"))
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (81 * 3 + 4,) and env.observation_space.dtype == np.float32
    parts = env.layout.split(obs)
    np.testing.assert_allclose(parts["mesh"], np.clip(env.sim.vertices(), -1, 1), atol=1e-6)
    np.testing.assert_allclose(parts["gripper"], [0.0, 0.0, 0.40, 0.0], atol=1e-6)  # open, at home
    depth_env = ClothLiftEnv(**small_kwargs("depth", "picker"))
    assert depth_env.observation_space.shape == (32 * 32 + 4,) and depth_env.action_space.shape == (4,)
    obs, _ = depth_env.reset(seed=0)
    height = depth_env.layout.split(obs)["depth"]
    camera_z = depth_env.scene.camera.position[2]
    np.testing.assert_allclose(height, np.clip((camera_z - depth_env.depth_image()) / camera_z, 0, 1), atol=1e-6)
    assert height.max() > 0.0 and height.min() == 0.0  # cloth above the table, table at 0
    env.close()
    depth_env.close()


def test_pickle_round_trip_rebuilds_the_env_from_its_arguments(small_kwargs):
    env = ClothLiftEnv(**small_kwargs("mesh_estimated", height_cap=0.35))
    clone = pickle.loads(pickle.dumps(env))
    assert clone.height_cap == 0.35 and clone.obs_mode == "mesh_estimated" and clone.sim is not env.sim
    a, _ = env.reset(seed=3)
    b, _ = clone.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    env.close()
    clone.close()


def test_invalid_arguments_name_the_valid_values(small_kwargs):
    with pytest.raises(ValueError, match="valid modes are .*mesh_true"):
        ClothLiftEnv(**small_kwargs("mesh"))
    with pytest.raises(ValueError, match="valid modes are .*picker"):
        ClothLiftEnv(**small_kwargs("mesh_true", "push"))
    with pytest.raises(ValueError, match="height_cap must be positive"):
        ClothLiftEnv(**small_kwargs("mesh_true", height_cap=0.0))
    env = ClothLiftEnv(**small_kwargs("mesh_true"))
    with pytest.raises(ValueError, match="valid options are"):
        env.reset(options={"start": 1})
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2, np.float32))
    env.close()


def test_mismatched_checkpoint_fails_at_construction_with_a_clear_error(small_kwargs, tmp_path):
    from estimator.network.checkpoint import CheckpointError, save_checkpoint
    from estimator.network.config import preset_config
    from estimator.network.model import build_model

    wrong = save_checkpoint(tmp_path / "wrong", build_model(preset_config("tiny", grid_n=5)))  # 5x5, 128x128
    with pytest.raises(CheckpointError, match=r"5x5 template .* environment uses 9x9.*128x128 depth"):
        ClothLiftEnv(**{**small_kwargs("mesh_estimated"), "checkpoint": str(wrong)})


def test_missing_default_checkpoint_says_what_to_do(small_kwargs, tmp_path, monkeypatch):
    import estimator.inference.state_estimator

    monkeypatch.setattr(estimator.inference.state_estimator, "DEFAULT_CHECKPOINT", tmp_path / "not_shipped.safetensors")
    with pytest.raises(FileNotFoundError, match="pass checkpoint="):
        ClothLiftEnv(**{**small_kwargs("mesh_estimated"), "checkpoint": None})


def test_estimated_meshes_report_their_silhouette_error():
    """``info["estimate_silhouette_pct"]``: the estimate's outline against the observed cloth, in reset and step
    (2 to 4 % on flat evaluation starts with the shipped GAT, 76 to 82 % on a folded cloth it gets wrong)."""
    env = gym.make("ClothFold-v0", start_states="eval")  # mesh_estimated by default, the shipped GAT
    _, info = env.reset(seed=0, options={"start_index": 0})
    assert 0.0 <= info["estimate_silhouette_pct"] < 10.0
    env.close()
    env = gym.make("ClothFold-v0", start_states="eval", obs_mode="mesh_true")
    _, info = env.reset(seed=0, options={"start_index": 0})
    assert "estimate_silhouette_pct" not in info
    env.close()


def test_the_tracked_mode_carries_its_estimate_through_pick_and_place(small_kwargs):
    from cloth_env.envs.cloth_fold import ClothFoldEnv

    kwargs = {k: v for k, v in small_kwargs("mesh_tracked").items() if k != "action_mode"}
    env = ClothFoldEnv(action_mode="pick_place", **kwargs)
    obs, info = env.reset(seed=0)
    assert info["estimate_source"] == "image" and np.isfinite(info["estimate_silhouette_pct"])
    assert env.observation_space.contains(obs)
    corner = env.layout.split(obs)["mesh"][0, :2] / env.action.workspace
    obs, _, _, _, info = env.step(np.concatenate([corner, -corner]).astype(np.float32))
    assert info["estimate_source"] in ("carried", "image") and env.observation_space.contains(obs)
    assert env.action.motion is not None and env.action.motion[0].shape == (1, 2)
    assert env.timings["estimate"] > 0
    env.reset(seed=1)
    assert env.action.motion is None  # a new episode starts from the image
    env.close()
