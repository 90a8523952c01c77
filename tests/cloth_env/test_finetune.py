"""RL fine-tuning of a pointer policy (`cloth_env.envs.finetune`) on the tests' small cloth: a few episodes."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import cloth_env  # noqa: F401  (registers the tasks)


@pytest.fixture()
def fold_kwargs(small_kwargs):
    kwargs = small_kwargs("mesh_estimated", action_mode="dual_pick_place", max_actions=2)
    return {k: v for k, v in kwargs.items() if k != "obs_mode"}


@pytest.fixture()
def pointer_model(fold_kwargs, tmp_path):
    """An (uncloned) pointer policy's SB3 file for the small fold, with its ``.json``."""
    from stable_baselines3 import TD3

    from cloth_env.envs.pointer_policy import PointerPolicy, pointer_layout
    from cloth_env.envs.policies import info_path, policy_info

    env = gym.make("ClothFold-v0", obs_mode="mesh_estimated", **fold_kwargs)
    model = TD3(PointerPolicy, env, seed=0, device="cpu", policy_kwargs={
        "net_arch": {"pi": [8], "qf": [8]}, "pointer": {**pointer_layout(env, "vertex"), "width": 8}})
    path = tmp_path / "clone.zip"
    model.save(path)
    info_path(path).write_text(json.dumps(policy_info(env)))
    env.close()
    return path


def test_group_advantages_centre_each_group_and_share_one_scale():
    from cloth_env.envs.finetune import group_advantages

    advantage = group_advantages(np.array([1.0, 0.0, 0.5, 0.5]), group=2)
    # centred (0.5, -0.5, 0, 0), whose standard deviation is 0.5 / sqrt(2)
    np.testing.assert_allclose(advantage, [2 ** 0.5, -(2 ** 0.5), 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(group_advantages(np.full(4, 0.7), group=2), np.zeros(4))


def test_the_sampled_policys_log_probability_and_kl_are_its_distributions(pointer_model, fold_kwargs):
    from stable_baselines3 import TD3

    from cloth_env.envs.finetune import log_prob_and_kl, sample_choice
    from cloth_env.envs.pointer_policy import vertex_offsets

    actor = TD3.load(pointer_model, device="cpu").actor
    env = gym.make("ClothFold-v0", obs_mode="mesh_estimated", **fold_kwargs)
    obs = torch.as_tensor(np.stack([env.reset(seed=s)[0] for s in (0, 1)]))
    env.close()
    with torch.no_grad():
        encoded = actor.encode(obs)
        choice = sample_choice(actor, encoded, 1.0, 0.01, torch.Generator().manual_seed(0))
        logp, kl = log_prob_and_kl(actor, actor, obs, choice, 1.0, 0.01)
        # by hand: each gripper's pick and place categoricals and the offset's Gaussian (without its constant)
        pick = actor.pick_logits(encoded).log_softmax(-1)
        place_logits, offsets = actor.place_heads(encoded, choice["pick"])
        place = place_logits.log_softmax(-1)
        expected = torch.gather(pick, 2, choice["pick"][..., None]) + torch.gather(place, 2, choice["place"][..., None])
        offset = ((choice["offset"] - vertex_offsets(offsets, choice["place"])) ** 2).sum((1, 2)) / (2 * 0.01 ** 2)
        torch.testing.assert_close(logp, expected[..., 0].sum(1) - offset)
        torch.testing.assert_close(kl, torch.zeros(2), atol=1e-5, rtol=0)  # the policy against itself
        # a cold sampler is the greedy actor (an uncloned actor's logits differ by 1e-5: colder than that)
        cold = sample_choice(actor, encoded, 1e-9, 1e-9, torch.Generator().manual_seed(0))
        greedy = actor.choose(encoded)
        torch.testing.assert_close(actor.action_of(encoded, cold), actor.action_of(encoded, greedy))
    assert choice["pick"].shape == (2, 2) and choice["offset"].shape == (2, 2, 2)


def test_finetuning_updates_saves_resumes_and_refuses_other_settings(pointer_model, fold_kwargs, tmp_path):
    from stable_baselines3 import TD3

    from cloth_env.envs.finetune import FinetuneConfig, finetune_policy
    from cloth_env.envs.pointer_policy import PointerActor

    config = FinetuneConfig(env="ClothFold-v0", obs_mode="mesh_estimated", init=str(pointer_model),
                            out=str(tmp_path / "run"), iterations=1, starts=1, group=2, epochs=2, lr=1e-2,
                            temperature=3.0, workers=1, env_kwargs=fold_kwargs)
    first = finetune_policy(config, progress=False)
    assert first["iteration"] == 0 and first["episodes"] == 2 and first["env_steps"] >= 2 and first["cpu_hours"] > 0
    model = TD3.load(tmp_path / "run" / "model.zip", device="cpu")
    assert isinstance(model.actor, PointerActor)
    before = TD3.load(pointer_model, device="cpu").actor.state_dict()
    assert any(not torch.equal(before[k], v) for k, v in model.actor.state_dict().items())
    info = json.loads((tmp_path / "run" / "model.json").read_text())
    assert info["method"] == "ppo" and info["env"] == "ClothFold-v0" and info["obs_mode"] == "mesh_estimated"
    # a rerun with more iterations resumes after the first; the first's row stays as it was
    second = finetune_policy(FinetuneConfig(**{**config.__dict__, "iterations": 2}), progress=False)
    assert second["iteration"] == 1 and second["episodes"] == 4
    rows = (tmp_path / "run" / "curve.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[1].split(",")[:2] == ["0", "2"]
    with pytest.raises(ValueError, match="holds a run of other settings"):
        finetune_policy(FinetuneConfig(**{**config.__dict__, "lr": 1e-3}), progress=False)


def test_finetuning_refuses_a_policy_that_is_no_pointer_and_bad_settings(fold_kwargs, tmp_path):
    from stable_baselines3 import TD3

    from cloth_env.envs.finetune import FinetuneConfig, finetune_policy

    env = gym.make("ClothFold-v0", obs_mode="mesh_estimated", **fold_kwargs)
    TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, device="cpu").save(tmp_path / "mlp.zip")
    env.close()
    with pytest.raises(ValueError, match="is not a pointer policy"):
        finetune_policy(FinetuneConfig(env="ClothFold-v0", obs_mode="mesh_estimated", init=str(tmp_path / "mlp.zip"),
                                       out=str(tmp_path / "run"), env_kwargs=fold_kwargs), progress=False)
    with pytest.raises(FileNotFoundError, match="no policy file"):
        finetune_policy(FinetuneConfig(env="ClothFold-v0", obs_mode="mesh_estimated", init=str(tmp_path / "none.zip"),
                                       out=str(tmp_path / "run"), env_kwargs=fold_kwargs), progress=False)
    assert not (tmp_path / "run").exists()  # nothing written
    with pytest.raises(ValueError, match="group >= 2"):
        FinetuneConfig(group=1)
