"""ClothLift-v0 in parallel: gymnasium's AsyncVectorEnv and SB3's SubprocVecEnv with 2 workers, each with
its own simulator, renderer and estimator; SB3 learns on it with MlpPolicy."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
from stable_baselines3.common.logger import Logger

import cloth_env  # noqa: F401


def test_async_vector_env_with_two_workers(small_kwargs):
    make = functools.partial(gym.make, "ClothLift-v0", **small_kwargs("mesh_estimated"))
    envs = gym.vector.AsyncVectorEnv([make, make], context="spawn")
    try:
        obs, infos = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 81 * 3 + 4) and obs.dtype == np.float32
        assert not np.array_equal(obs[0], obs[1])  # two start states, two renderers, two estimators
        envs.action_space.seed(0)
        for _ in range(4):
            obs, rewards, _, _, infos = envs.step(envs.action_space.sample())
            assert np.isfinite(obs).all() and all(envs.single_observation_space.contains(o) for o in obs)
            assert rewards.shape == (2,) and infos["lifted_fraction"].shape == (2,)
    finally:
        envs.close()


def test_sb3_subproc_vec_env_with_two_workers_and_sac(small_kwargs):
    from stable_baselines3 import SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env("ClothLift-v0", n_envs=2, seed=0, env_kwargs=small_kwargs("mesh_estimated"),
                        vec_env_cls=SubprocVecEnv, vec_env_kwargs={"start_method": "spawn"})
    try:
        model = SAC("MlpPolicy", venv, learning_starts=4, batch_size=4, buffer_size=100, seed=0,
                    policy_kwargs={"net_arch": [16]}, device="cpu")
        model.set_logger(Logger(None, []))  # no log directory under /tmp
        model.learn(total_timesteps=10)
        actions, _ = model.predict(venv.reset(), deterministic=True)
        assert actions.shape == (2, 2) and np.all(np.abs(actions) <= 1)
    finally:
        venv.close()


def test_ppo_mlp_policy_on_the_picker_mode(small_kwargs):
    """PPO collects one 16-step rollout of real depth observations, takes one epoch of Adam steps on it (its
    weights move, its loss is finite), and its policy then acts in the picker's action space."""
    import torch
    from stable_baselines3 import PPO

    env = gym.make("ClothLift-v0", **small_kwargs("depth", "picker"))
    try:
        model = PPO("MlpPolicy", env, n_steps=16, batch_size=8, n_epochs=1, seed=0, policy_kwargs={"net_arch": [16]},
                    device="cpu")
        model.set_logger(Logger(None, []))
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=16)
        assert model.num_timesteps == 16 and model._n_updates == 1
        observations = model.rollout_buffer.observations.reshape(16, -1)
        assert observations.shape[1] == env.observation_space.shape[0]
        assert all(env.observation_space.contains(o.astype(np.float32)) for o in observations)
        assert len({o.tobytes() for o in observations}) > 1  # the cloth and picker moved during the rollout
        assert np.isfinite(model.logger.name_to_value["train/loss"])
        changed = [not torch.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True)]
        assert all(changed), "every policy and value weight takes an Adam step"
        obs, _ = env.reset(seed=3)
        action, _ = model.predict(obs, deterministic=True)
        assert action.shape == env.action_space.shape == (4,) and env.action_space.contains(action)
    finally:
        env.close()
