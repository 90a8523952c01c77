"""Policies for ``ClothLift-v0`` and a seeded evaluation loop.

A policy is a callable ``policy(obs) -> action`` for one environment (policies that keep state also have
``reset(seed)``). `make_policy` builds one from a name or an SB3 model path:

- ``random``: uniform actions from the action space, seeded;
- ``centre_estimated``: pick at the centre vertex (row n // 2, col n // 2) of the mesh in the observation:
  the estimated centre with ``obs_mode="mesh_estimated"`` (the true one with ``mesh_true``);
- ``centre_true``: pick at the simulator's true centre vertex (privileged; the upper bound of the task);
- a path to a stable-baselines3 model ``.zip`` (SAC, PPO, TD3, A2C or DDPG): its deterministic action,
  on observations normalised by the ``VecNormalize`` statistics saved beside it (``vecnormalize.pkl``, as
  ``examples/train_sb3.py`` writes them) when that file exists.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np

POLICY_NAMES = ("random", "centre_estimated", "centre_true")
Policy = Callable[[np.ndarray], np.ndarray]


def _pick_lift_env(env: gym.Env, policy: str) -> Any:
    unwrapped = env.unwrapped
    if getattr(unwrapped, "action_mode", None) != "pick_lift":
        raise ValueError(f"the {policy} policy picks points: it needs action_mode='pick_lift', got "
                         f"{getattr(unwrapped, 'action_mode', None)!r}")
    return unwrapped


def _centre_index(unwrapped: Any) -> int:
    n = unwrapped.scene.cloth.grid_n
    return (n // 2) * n + n // 2


def _pick_action(xy: np.ndarray, workspace: float) -> np.ndarray:
    return np.clip(np.asarray(xy, dtype=np.float64) / workspace, -1.0, 1.0).astype(np.float32)


class RandomPolicy:
    """Uniform random actions of ``action_space``, seeded by ``seed`` (and again by `reset`)."""

    def __init__(self, action_space: gym.Space, seed: int | None = None):
        self.action_space = copy.deepcopy(action_space)
        self.action_space.seed(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.action_space.seed(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.action_space.sample()


class EstimatedCentrePolicy:
    """Pick at the centre vertex of the observed mesh (``(..., obs_size)`` -> ``(..., 2)``, batches too)."""

    def __init__(self, env: gym.Env):
        unwrapped = _pick_lift_env(env, "centre_estimated")
        if unwrapped.obs_mode not in ("mesh_estimated", "mesh_true"):
            raise ValueError(f"the centre_estimated policy reads the mesh from the observation: it needs "
                             f"obs_mode 'mesh_estimated' or 'mesh_true', got {unwrapped.obs_mode!r}")
        self.layout, self.centre = unwrapped.layout, _centre_index(unwrapped)
        self.workspace = unwrapped.pick_workspace

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return _pick_action(self.layout.split(obs)["mesh"][..., self.centre, :2], self.workspace)


class TrueCentrePolicy:
    """Pick at the simulator's true centre vertex (privileged: reads ``env.unwrapped.sim``)."""

    def __init__(self, env: gym.Env):
        self.env = _pick_lift_env(env, "centre_true")
        self.centre = _centre_index(self.env)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return _pick_action(self.env.sim.vertices()[self.centre, :2], self.env.pick_workspace)


NORMALIZE_FILE = "vecnormalize.pkl"
"""Name of the ``VecNormalize`` statistics file beside an SB3 model (``VecNormalize.save``)."""


class SB3Policy:
    """A stable-baselines3 model's deterministic action.

    ``normalize``: the ``VecNormalize`` wrapper the model was trained behind (its statistics, frozen), or
    None when it saw raw observations.
    """

    def __init__(self, model: Any, deterministic: bool = True, normalize: Any | None = None):
        self.model, self.deterministic, self.normalize = model, deterministic, normalize
        if normalize is not None:
            normalize.training = False

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.normalize is not None:
            obs = self.normalize.normalize_obs(obs)
        return self.model.predict(obs, deterministic=self.deterministic)[0]


def load_normalize(model_path: str | os.PathLike) -> Any | None:
    """The ``VecNormalize`` statistics saved beside ``model_path`` (`NORMALIZE_FILE`), or None if there are none."""
    import pickle

    path = Path(model_path).with_name(NORMALIZE_FILE)
    if not path.is_file():
        return None
    with open(path, "rb") as f:
        return pickle.load(f)  # VecNormalize pickles without its venv; normalize_obs needs none


def load_sb3_model(path: str | os.PathLike) -> Any:
    """Load an SB3 model ``.zip``, finding its algorithm from the saved policy class."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.save_util import load_from_zip_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy {str(path)!r} is neither one of {POLICY_NAMES} nor an SB3 model file")
    data, _, _ = load_from_zip_file(path, device="cpu")
    module = getattr(data.get("policy_class"), "__module__", "")
    for name in ("SAC", "PPO", "TD3", "A2C", "DDPG"):
        if f".{name.lower()}." in f"{module}.":
            return getattr(sb3, name).load(path, device="cpu")
    raise ValueError(f"{path}: cannot tell the SB3 algorithm from its policy class module {module!r}")


def make_policy(spec: str, env: gym.Env, seed: int | None = None) -> Policy:
    """The policy named ``spec`` (see the module docstring) or the SB3 model at path ``spec``."""
    if spec == "random":
        return RandomPolicy(env.action_space, seed)
    if spec == "centre_estimated":
        return EstimatedCentrePolicy(env)
    if spec == "centre_true":
        return TrueCentrePolicy(env)
    model = load_sb3_model(spec)
    if model.observation_space.shape != env.observation_space.shape:
        raise ValueError(f"model {spec} takes observations of shape {model.observation_space.shape} but the "
                         f"environment gives {env.observation_space.shape}: use the obs_mode it was trained on")
    return SB3Policy(model, normalize=load_normalize(spec))


def evaluate(env: gym.Env, policy: Policy, seeds: Sequence[int]) -> dict[str, Any]:
    """Run one episode per seed (``env.reset(seed=s)``); success rate and per-episode figures.

    Returns:
        ``success_rate``, ``mean_return``, ``mean_steps``, ``mean_final_lifted`` and the lists
        ``successes``, ``returns``, ``steps``, ``final_lifted``, ``sim_unstable`` (one entry per seed).
    """
    out: dict[str, list] = {"successes": [], "returns": [], "steps": [], "final_lifted": [], "sim_unstable": []}
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        if hasattr(policy, "reset"):
            policy.reset(int(seed))
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total, steps, done = total + float(reward), steps + 1, terminated or truncated
        out["successes"].append(bool(info["is_success"]))
        out["returns"].append(total)
        out["steps"].append(steps)
        out["final_lifted"].append(float(info["lifted_fraction"]))
        out["sim_unstable"].append(bool(info["sim_unstable"]))
    n = max(1, len(seeds))
    return {"episodes": len(seeds), "success_rate": sum(out["successes"]) / n, "mean_return": sum(out["returns"]) / n,
            "mean_steps": sum(out["steps"]) / n, "mean_final_lifted": sum(out["final_lifted"]) / n, **out}
