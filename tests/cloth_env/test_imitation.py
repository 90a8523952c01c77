"""Imitation of the oracle (`cloth_env.envs.imitation`) on the tests' small cloth: a few episodes, seconds."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import cloth_env  # noqa: F401  (registers the tasks)


@pytest.fixture()
def lift_kwargs(small_kwargs):
    return {k: v for k, v in small_kwargs("mesh_estimated").items() if k != "obs_mode"}


def test_the_oracle_reads_the_true_mesh_in_the_learners_layout(lift_kwargs):
    from cloth_env.envs.imitation import expert_observation

    env = gym.make("ClothLift-v0", obs_mode="mesh_estimated", **lift_kwargs)
    obs, _ = env.reset(seed=0)
    expert = expert_observation(env)
    task = env.unwrapped
    assert expert.shape == obs.shape and env.observation_space.contains(expert)
    np.testing.assert_allclose(task.layout.split(expert)["mesh"], task.sim.vertices(), atol=1e-6)
    np.testing.assert_array_equal(task.layout.split(expert)["gripper"], task.layout.split(obs)["gripper"])
    env.close()


def test_dagger_trains_saves_resumes_and_its_policy_loads_only_where_it_was_made_for(lift_kwargs, tmp_path):
    from stable_baselines3 import TD3

    from cloth_env.envs.imitation import ImitationConfig, train_policy
    from cloth_env.envs.policies import info_path, make_policy

    config = ImitationConfig(env="ClothLift-v0", obs_mode="mesh_estimated", method="dagger", out=str(tmp_path / "run"),
                             demo_episodes=2, rounds=1, round_episodes=1, epochs=20, net_arch=(16,),
                             eval_episodes=0, env_kwargs=lift_kwargs)
    result = train_policy(config, progress=False)
    run = tmp_path / "run"
    assert result["round"] == 1 and result["samples"] >= 3 and np.isfinite(result["loss"])
    assert {p.name for p in run.iterdir()} >= {"round_0.npz", "round_1.npz", "model.zip", "model.json",
                                                "curve.csv", "curve.png", "config.json"}
    made_for = json.loads(info_path(run / "model.zip").read_text())
    assert (made_for["env"], made_for["obs_mode"], made_for["rounds"]) == ("ClothLift-v0", "mesh_estimated", 2)
    assert train_policy(config, progress=False)["samples"] == result["samples"]  # resumed: the rounds are kept
    model = TD3.load(run / "model.zip", device="cpu")  # SB3's own load
    env = gym.make("ClothLift-v0", obs_mode="mesh_estimated", **lift_kwargs)
    obs, _ = env.reset(seed=0)
    action = make_policy(str(run / "model.zip"), env)(obs)
    np.testing.assert_allclose(action, model.predict(obs, deterministic=True)[0], atol=1e-6)
    env.close()
    true_env = gym.make("ClothLift-v0", obs_mode="mesh_true", **lift_kwargs)
    with pytest.raises(ValueError, match="made for obs_mode 'mesh_estimated'"):
        make_policy(str(run / "model.zip"), true_env)
    true_env.close()
    with pytest.raises(ValueError, match="other settings"):
        train_policy(ImitationConfig(**{**config.__dict__, "epochs": 21}), progress=False)


def test_bad_settings_and_a_missing_learned_policy_are_one_clear_error(lift_kwargs):
    from cloth_env.envs.imitation import ImitationConfig
    from cloth_env.envs.policies import make_policy

    with pytest.raises(ValueError, match="what a robot reads"):
        ImitationConfig(obs_mode="mesh_true")
    with pytest.raises(ValueError, match="method"):
        ImitationConfig(method="gail")
    env = gym.make("ClothFold-v0", obs_mode="mesh_estimated", **{k: v for k, v in lift_kwargs.items()
                                                                 if k not in ("action_mode",)})
    with pytest.raises(FileNotFoundError, match="clothlift train-policy --env ClothFold-v0"):
        make_policy("learned", env)
    env.close()


def test_the_shipped_learned_lift_policy_loads_by_name_on_its_observation_mode():
    from cloth_env.envs.policies import learned_obs_mode, make_policy

    assert learned_obs_mode("ClothLift-v0") == "mesh_estimated"
    env = gym.make("ClothLift-v0", obs_mode="mesh_estimated", start_states="eval")
    obs, _ = env.reset(seed=0, options={"start_index": 0})
    action = make_policy("learned", env)(obs)
    assert action.shape == env.action_space.shape and env.action_space.contains(action.astype(np.float32))
    env.close()
    with pytest.raises(FileNotFoundError, match="no learned policy is shipped for ClothLift-v0 on mesh_true"):
        make_policy("learned", gym.make("ClothLift-v0", obs_mode="mesh_true", start_states="eval"))
