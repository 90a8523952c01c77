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
    with pytest.raises(ValueError, match="expert in"):
        ImitationConfig(expert="human")
    env = gym.make("ClothFold-v0", obs_mode="mesh_estimated", **{k: v for k, v in lift_kwargs.items()
                                                                 if k not in ("action_mode",)})
    with pytest.raises(FileNotFoundError, match="no learned policy is shipped for ClothFold-v0 on mesh_estimated"):
        make_policy("learned", env)
    env.close()


@pytest.mark.parametrize("env_id, obs_mode", [("ClothFlatten-v0", "mesh_estimated"), ("ClothFold-v0", "mesh_tracked")])
def test_the_shipped_pointer_policies_load_by_name_and_act_on_their_observation_mode(env_id, obs_mode):
    from stable_baselines3 import TD3

    from cloth_env.envs.pointer_policy import PointerActor
    from cloth_env.envs.policies import learned_obs_mode, learned_policy_path, make_policy

    assert learned_obs_mode(env_id) == obs_mode
    env = gym.make(env_id, obs_mode=obs_mode, start_states="eval")
    obs, _ = env.reset(seed=0, options={"start_index": 0})
    action = make_policy("learned", env)(obs)
    assert action.shape == env.action_space.shape and env.action_space.contains(action.astype(np.float32))
    assert isinstance(TD3.load(learned_policy_path(env), device="cpu").actor, PointerActor)  # SB3's own load
    assert learned_policy_path(env).stat().st_size < 5e6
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


@pytest.fixture()
def fold_kwargs(small_kwargs):
    kwargs = small_kwargs("mesh_true", action_mode="dual_pick_place", max_actions=2)
    return {k: v for k, v in kwargs.items() if k != "obs_mode"}


def test_the_pointer_actors_flat_fit_and_grasp_mask_are_the_scripted_flattens(small_kwargs):
    import torch

    from cloth_env.envs.pointer_policy import flat_fit_moves, mesh_sides, top_mask
    from cloth_env.envs.policies import fit_flat, top_vertices

    env = gym.make("ClothFlatten-v0", **small_kwargs("mesh_true", action_mode="pick_place"))
    env.reset(seed=0)
    sim = env.unwrapped.sim
    mesh = sim.vertices()
    side = torch.tensor([sim.cloth.side])
    policy = make_policy_for(env)
    target = fit_flat(mesh, policy.template, policy.max_shift, policy.weights(mesh))
    batch = torch.as_tensor(mesh[None], dtype=torch.float32)
    moves = flat_fit_moves(batch, side)[0].numpy() * sim.cloth.side
    np.testing.assert_allclose(mesh[:, :2] + moves, target, atol=1e-4)
    top = top_mask(batch, side * sim.cloth.grasp_radius / sim.cloth.side)[0].numpy()
    np.testing.assert_array_equal(top, top_vertices(mesh, sim.cloth.grasp_radius))
    assert abs(float(mesh_sides(batch, sim.cloth.grid_n)[0]) - sim.cloth.side) < 0.05 * sim.cloth.side
    env.close()


def make_policy_for(env):
    from cloth_env.envs.policies import make_policy

    return make_policy("scripted", env)


def test_the_oracles_fold_actions_are_vertices_and_offsets_the_pointer_actor_can_output(fold_kwargs):
    import torch
    from stable_baselines3 import TD3

    from cloth_env.envs.pointer_policy import PointerPolicy, pointer_layout, pointer_targets

    env = gym.make("ClothFold-v0", obs_mode="mesh_true", **fold_kwargs)
    obs, _ = env.reset(seed=0)
    expert = make_policy_for(env)
    expert.reset(0)
    label = expert(obs)
    model = TD3(PointerPolicy, env, policy_kwargs={"net_arch": {"pi": [8], "qf": [8]},
                                                   "pointer": {**pointer_layout(env, "vertex"), "width": 8}})
    actor = model.actor
    targets = pointer_targets(actor, obs[None], label[None], np.array([env.unwrapped.action.workspace]))
    mesh, _, side = actor.split(torch.as_tensor(obs[None]))
    xy = mesh[0, :, :2].numpy()
    picks = xy[targets["pick"][0]]
    places = xy[targets["place"][0]] + targets["offset"][0] * float(side[0])
    rebuilt = np.concatenate([picks.ravel(), places.ravel()]) / (actor.workspace_share * float(side[0]))
    # a pick is the vertex a grasp there takes (within the grasp radius); a place is exact
    radius = env.unwrapped.sim.cloth.grasp_radius / env.unwrapped.action.workspace
    np.testing.assert_allclose(rebuilt[:4], label[:4], atol=radius)
    np.testing.assert_allclose(rebuilt[4:], label[4:], atol=1e-4)
    action = model.predict(obs, deterministic=True)[0]
    assert action.shape == (8,) and env.action_space.contains(action.astype(np.float32))
    env.close()


def test_a_pointer_policy_is_cloned_saved_and_loaded_with_sb3s_own_load(fold_kwargs, tmp_path):
    from stable_baselines3 import TD3

    from cloth_env.envs.imitation import ImitationConfig, train_policy
    from cloth_env.envs.pointer_policy import PointerActor
    from cloth_env.envs.policies import make_policy

    config = ImitationConfig(env="ClothFold-v0", obs_mode="mesh_estimated", method="bc", policy="pointer",
                             expert="scripted", out=str(tmp_path / "run"), demo_episodes=1, epochs=300, lr=1e-2,
                             net_arch=(16,), eval_episodes=0, env_kwargs=fold_kwargs)
    first = train_policy(config, progress=False)
    assert first["samples"] == 2 and first["cpu_hours"] > 0
    model = TD3.load(tmp_path / "run" / "model.zip", device="cpu")
    assert isinstance(model.actor, PointerActor)
    env = gym.make("ClothFold-v0", obs_mode="mesh_estimated", **fold_kwargs)
    obs, _ = env.reset(seed=1000)
    np.testing.assert_allclose(make_policy(str(tmp_path / "run" / "model.zip"), env)(obs),
                               model.predict(obs, deterministic=True)[0], atol=1e-6)
    env.close()
    # fitted to its two labels, the cloned actor points at the expert's vertices on the demonstration's states,
    # which the scripted expert chose reading the learner's own observation
    import torch

    from cloth_env.envs.pointer_policy import pointer_targets

    with np.load(tmp_path / "run" / "round_0.npz") as data:
        np.testing.assert_array_equal(data["expert_observations"], data["observations"])
        targets = pointer_targets(model.actor, data["observations"], data["labels"], data["workspaces"])
        with torch.no_grad():
            encoded = model.actor.encode(torch.as_tensor(data["observations"]))
            pick_logits = model.actor.pick_logits(encoded)
            place_logits, _ = model.actor.place_heads(encoded, torch.as_tensor(targets["pick"]))
    np.testing.assert_array_equal(pick_logits.argmax(-1).numpy(), targets["pick"])
    np.testing.assert_array_equal(place_logits.argmax(-1).numpy(), targets["place"])
