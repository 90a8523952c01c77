"""Scripted and SB3 policies, and the seeded evaluation loop."""

from __future__ import annotations

import numpy as np
import pytest

from cloth_env.envs.cloth_lift import ClothLiftEnv
from cloth_env.envs.policies import EstimatedCentrePolicy, RandomPolicy, TrueCentrePolicy, evaluate, make_policy


def test_centre_policies_pick_the_centre_vertex(small_kwargs):
    env = ClothLiftEnv(**small_kwargs("mesh_true"))
    obs, _ = env.reset(seed=2)
    estimated, true = EstimatedCentrePolicy(env), TrueCentrePolicy(env)
    centre_xy = env.sim.vertices()[4 * 9 + 4, :2]
    np.testing.assert_allclose(true(obs) * env.pick_workspace, centre_xy, atol=1e-6)
    np.testing.assert_allclose(estimated(obs), true(obs), atol=1e-6)  # the observed mesh is the true one here
    assert estimated(np.stack([obs, obs])).shape == (2, 2)  # batches of observations too
    env.close()


def test_policies_refuse_modes_they_cannot_act_in(small_kwargs):
    picker = ClothLiftEnv(**small_kwargs("mesh_true", "picker"))
    with pytest.raises(ValueError, match="action_mode='pick_lift'"):
        TrueCentrePolicy(picker)
    depth = ClothLiftEnv(**small_kwargs("depth"))
    with pytest.raises(ValueError, match="obs_mode 'mesh_estimated' or 'mesh_tracked' or 'mesh_true'"):
        EstimatedCentrePolicy(depth)
    with pytest.raises(FileNotFoundError, match="neither one of"):
        make_policy("no/such/model.zip", depth)
    picker.close()
    depth.close()


def test_evaluate_is_seeded_and_sb3_models_load_from_their_file(small_kwargs, tmp_path):
    from stable_baselines3 import SAC

    env = ClothLiftEnv(**small_kwargs("mesh_true"))
    a = evaluate(env, RandomPolicy(env.action_space, seed=0), seeds=[0, 1])
    b = evaluate(env, make_policy("random", env, seed=0), seeds=[0, 1])
    assert a == b and a["episodes"] == 2 and 0.0 <= a["success_rate"] <= 1.0
    SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, device="cpu").save(tmp_path / "sac.zip")
    policy = make_policy(str(tmp_path / "sac.zip"), env)
    obs, _ = env.reset(seed=0)
    assert policy(obs).shape == (2,)
    other = ClothLiftEnv(**small_kwargs("depth"))
    with pytest.raises(ValueError, match="use the obs_mode it was trained on"):
        make_policy(str(tmp_path / "sac.zip"), other)
    env.close()
    other.close()


def test_sb3_policy_applies_the_vecnormalize_statistics_saved_beside_the_model(small_kwargs, tmp_path):
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from cloth_env.envs.policies import NORMALIZE_FILE, SB3Policy

    env = ClothLiftEnv(**small_kwargs("mesh_true"))
    venv = VecNormalize(DummyVecEnv([lambda: env]), norm_obs=True, norm_reward=False)
    venv.reset()
    venv.obs_rms.mean[:] = 0.25  # distinctive statistics, as if learned
    venv.obs_rms.var[:] = 4.0
    model = SAC("MlpPolicy", venv, policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")
    model.save(tmp_path / "sac.zip")
    venv.save(str(tmp_path / NORMALIZE_FILE))
    policy = make_policy(str(tmp_path / "sac.zip"), env)
    assert isinstance(policy, SB3Policy) and policy.normalize is not None and not policy.normalize.training
    obs, _ = env.reset(seed=0)
    expected = model.predict(np.clip((obs - 0.25) / np.sqrt(4.0 + venv.epsilon), -10, 10), deterministic=True)[0]
    np.testing.assert_allclose(policy(obs), expected, atol=1e-6)
    assert not np.allclose(policy(obs), model.predict(obs, deterministic=True)[0], atol=1e-4)  # raw obs differ
    (tmp_path / NORMALIZE_FILE).unlink()
    assert make_policy(str(tmp_path / "sac.zip"), env).normalize is None
    env.close()
