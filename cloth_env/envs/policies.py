"""Policies for the cloth tasks and a seeded evaluation loop.

A policy is a callable ``policy(obs) -> action`` for one environment (policies that keep state also have
``reset(seed)``). `make_policy` builds one from a name or an SB3 model path:

- ``random``: uniform actions from the action space, seeded;
- ``scripted``: the task's scripted policy, reading the mesh in the observation (the oracle on ``mesh_true``,
  the estimator's view on ``mesh_estimated``): ``centre_estimated`` on ``ClothLift-v0``, `FlattenPolicy` on
  ``ClothFlatten-v0``, `FoldPolicy` on ``ClothFold-v0``;
- ``centre_estimated``: pick at the centre vertex (row n // 2, col n // 2) of the mesh in the observation:
  the estimated centre with ``obs_mode="mesh_estimated"`` (the true one with ``mesh_true``);
- ``centre_true``: pick at the simulator's true centre vertex (privileged; the upper bound of the task);
- ``learned``: the policy shipped for the task and the environment's observation mode (`learned_policy_path`,
  made by ``clothlift train-policy``: imitation of the oracle, `cloth_env.envs.imitation`);
- a path to a stable-baselines3 model ``.zip`` (SAC, PPO, TD3, A2C or DDPG): its deterministic action,
  on observations normalised by the ``VecNormalize`` statistics saved beside it (``vecnormalize.pkl``, as
  ``examples/train_sb3.py`` writes them) when that file exists.
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cloth_env.envs.observations import OBSERVATION_MODES

POLICY_NAMES = ("random", "scripted", "centre_estimated", "centre_true", "learned")
Policy = Callable[[np.ndarray], np.ndarray]


def _mesh_obs(unwrapped: Any, policy: str) -> None:
    """Raise unless ``unwrapped``'s observation holds the mesh (the scripted policies read it)."""
    if not unwrapped.observation.mesh:
        mesh_modes = " or ".join(repr(name) for name, mode in OBSERVATION_MODES.items() if mode.mesh)
        raise ValueError(f"the {policy} policy reads the mesh from the observation: it needs obs_mode {mesh_modes}, "
                         f"got {unwrapped.obs_mode!r}")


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
        _mesh_obs(unwrapped, "centre_estimated")
        self.env, self.layout, self.centre = unwrapped, unwrapped.layout, _centre_index(unwrapped)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return _pick_action(self.layout.split(obs)["mesh"][..., self.centre, :2], self.env.pick_workspace)


class TrueCentrePolicy:
    """Pick at the simulator's true centre vertex (privileged: reads ``env.unwrapped.sim``)."""

    def __init__(self, env: gym.Env):
        self.env = _pick_lift_env(env, "centre_true")
        self.centre = _centre_index(self.env)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return _pick_action(self.env.sim.vertices()[self.centre, :2], self.env.pick_workspace)


def fit_flat(mesh: np.ndarray, template_xy: np.ndarray, max_shift: float,
             weights: np.ndarray | None = None) -> np.ndarray:
    """``(V, 2)``: where a flat cloth fitted to ``mesh (V, 3)`` would put each vertex.

    The template's xy ``(V, 2)`` is turned (or mirrored: a cloth may lie upside down) and moved by the
    least-squares 2D rigid fit to the mesh's xy (Kabsch, each vertex weighted by ``weights (V,)``, default
    equal); its centre is then pulled to within ``max_shift`` (m) of the table's centre, so that the spread
    cloth stays in reach and in view.
    """
    x = np.asarray(mesh, dtype=np.float64)[:, :2]
    p = np.asarray(template_xy, dtype=np.float64)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    pm, centre = w @ p, w @ x
    pc, xc = p - pm, x - centre
    u, _, vt = np.linalg.svd((pc * w[:, None]).T @ xc)
    rotation = u @ vt  # the orthogonal Procrustes solution, mirror images allowed: pc @ rotation ~ xc
    norm = float(np.linalg.norm(centre))
    if norm > max_shift:
        centre = centre * (max_shift / norm)
    return pc @ rotation + centre


def top_vertices(mesh: np.ndarray, radius: float) -> np.ndarray:
    """``(V,)`` bool: vertices that a grasp at their own xy would take (none higher within ``radius`` m)."""
    v = np.asarray(mesh, dtype=np.float64)
    d = np.linalg.norm(v[:, None, :2] - v[None, :, :2], axis=-1)
    higher = (d <= radius) & (v[None, :, 2] > v[:, None, 2] + 1e-4)
    return ~higher.any(axis=1)


def _mesh_env(env: gym.Env, policy: str, env_class: str) -> Any:
    unwrapped: Any = env.unwrapped  # any task class: checked by name below
    if type(unwrapped).__name__ != env_class or getattr(unwrapped.action, "name", None) != "pick_place":
        raise ValueError(f"the {policy} policy needs {env_class} with pick-and-place actions, got "
                         f"{type(unwrapped).__name__} in action_mode {getattr(unwrapped, 'action_mode', None)!r}")
    _mesh_obs(unwrapped, policy)
    return unwrapped


class FlattenPolicy:
    """``ClothFlatten-v0``: pick the vertex farthest from where a flat cloth fitted to the observed mesh puts
    it (among the vertices a grasp can take: nothing higher within the grasp radius), place it there.

    The fit is anchored on the layer lying on the table: vertices within ``anchor_height`` (m) of the lowest
    one weigh 1, the others ``anchor_weight`` (``anchor_height=None``: all weigh the same). A flap folded over
    the cloth then lies far from its fitted place and on top, where a grasp takes it, so it is unfolded; fitted
    to all vertices alike, the flat cloth follows the flap as much as the layer under it, the far vertices are
    the buried ones, and the policy can only shuffle the top layer (both fits' coverage on the evaluation
    episodes: `docs/experiments.md`).
    Works on the observation's mesh alone, so ``mesh_true`` gives the oracle and ``mesh_estimated`` the
    estimator's cost. ``max_shift`` (m): how far from the table's centre the fitted cloth may lie.
    """

    def __init__(self, env: gym.Env, max_shift: float = 0.05, anchor_height: float | None = 0.004,
                 anchor_weight: float = 0.1):
        unwrapped = _mesh_env(env, "scripted flatten", "ClothFlattenEnv")
        self.env, self.layout, self.max_shift = unwrapped, unwrapped.layout, max_shift
        self.anchor_height, self.anchor_weight = anchor_height, anchor_weight

    @property
    def template(self) -> np.ndarray:
        """``(V, 2)`` xy (m) of the episode's cloth laid flat at the table's centre."""
        cloth = self.env.sim.cloth
        t = np.linspace(-cloth.side / 2, cloth.side / 2, cloth.grid_n)
        gx, gy = np.meshgrid(t, t, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def weights(self, mesh: np.ndarray) -> np.ndarray | None:
        """``(V,)`` weights of the fit for ``mesh (V, 3)``: 1 on the table layer, ``anchor_weight`` above it."""
        if self.anchor_height is None:
            return None
        z = mesh[:, 2]
        return np.where(z <= z.min() + self.anchor_height, 1.0, self.anchor_weight)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        mesh = self.layout.split(obs)["mesh"]
        target = fit_flat(mesh, self.template, self.max_shift, self.weights(mesh))
        gap = np.linalg.norm(target - mesh[:, :2], axis=1)
        gap[~top_vertices(mesh, self.env.sim.cloth.grasp_radius)] = -1.0
        i = int(np.argmax(gap))
        workspace = self.env.action.workspace
        return np.concatenate([_pick_action(mesh[i, :2], workspace), _pick_action(target[i], workspace)])


class FoldPolicy:
    """``ClothFold-v0``: fold the half on one side of the goal line onto the other, corners first.

    From the observation alone: the fold line is the one of `cloth_env.envs.cloth_fold.FOLD_LINES` (or the
    anti-diagonal: an estimated mesh may be labelled turned) whose direction on the observed mesh is closest
    to the goal's, and the moving half is ``fold_halves(...)[0]``.
    The first action carries the moving half's outer corners onto their partners (both at once with
    ``dual_pick_place``, one an action with ``pick_place``); each later one carries the handle (those corners
    and the outer edges' midpoints) farthest from its partner, or, once every handle lies within ``done_gap``
    (m) of its partner, picks and places on one point (about nothing: another carry of a folded half drags it
    more than it mends). A long carry is placed ``undershoot[line]`` (m) short of the partner, toward the line
    (both lengths for the 0.5 m cloth, scaled with the task's cloth):
    the fold's bend takes up some length, and a half placed exactly lands that much beyond its partners (the
    undershoots were measured on flat starts, `docs/experiments.md`). Call `reset` at every episode start.
    """

    def __init__(self, env: gym.Env, undershoot: dict[str, float] | None = None, done_gap: float = 0.05):
        from cloth_env.envs.cloth_fold import FOLD_LINES, fold_halves

        unwrapped = _mesh_env(env, "scripted fold", "ClothFoldEnv")
        n = unwrapped.scene.cloth.grid_n
        self.env, self.n, self.layout = unwrapped, n, unwrapped.layout
        # an estimated mesh may carry a turned labelling, in which the task's diagonal is the anti-diagonal
        self.lines = (*FOLD_LINES, "anti_diagonal")
        self.grippers, self._done_gap = unwrapped.action.grippers, done_gap
        self._undershoot = undershoot or {"mid_row": 0.04, "mid_col": 0.04, "diagonal": 0.05, "anti_diagonal": 0.05}
        m = n // 2
        corners = {"mid_row": [(0, 0), (0, n - 1)], "mid_col": [(0, 0), (n - 1, 0)], "diagonal": [(n - 1, 0)],
                   "anti_diagonal": [(n - 1, n - 1)]}
        midpoints = {"mid_row": [(0, m)], "mid_col": [(m, 0)], "diagonal": [(n - 1, m), (m, 0)],
                     "anti_diagonal": [(n - 1, m), (m, n - 1)]}
        self.corners, self.handles = {}, {}
        for line in self.lines:
            a, b = fold_halves(n, line)
            partner = dict(zip(a.tolist(), b.tolist(), strict=True))
            self.corners[line] = [(r * n + c, partner[r * n + c]) for r, c in corners[line]]
            self.handles[line] = self.corners[line] + [(r * n + c, partner[r * n + c]) for r, c in midpoints[line]]
        self.steps = 0

    def reset(self, seed: int | None = None) -> None:
        self.steps = 0

    def line_of(self, mesh: np.ndarray, goal: np.ndarray) -> str:
        """The fold line whose direction on ``mesh`` is closest to ``goal`` ``(2,)``."""
        from cloth_env.envs.cloth_fold import line_direction

        return max(self.lines, key=lambda line: abs(float(line_direction(mesh, self.n, line) @ goal)))

    @property
    def done_gap(self) -> float:
        """``done_gap`` (m) of the episode's cloth (the lengths are the 0.5 m cloth's)."""
        return self._done_gap * self.env.size_scale

    @property
    def undershoot(self) -> dict[str, float]:
        """``undershoot`` (m) per line for the episode's cloth."""
        return {line: length * self.env.size_scale for line, length in self._undershoot.items()}

    def _place(self, mesh: np.ndarray, i: int, j: int, line: str) -> np.ndarray:
        move = mesh[j, :2] - mesh[i, :2]
        length = float(np.linalg.norm(move))
        short = self.undershoot[line] if length > 4 * self.undershoot[line] else 0.0
        return mesh[j, :2] - short * move / max(length, 1e-9)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        parts = self.layout.split(obs)
        mesh, goal = parts["mesh"], parts["goal"]
        line = self.line_of(mesh, goal)
        corners = self.corners[line]
        if self.grippers == 1 and self.steps < len(corners):
            pairs = [corners[self.steps]]
        elif self.steps == 0:
            pairs = corners
        else:
            worst = max(self.handles[line], key=lambda h: float(np.linalg.norm(mesh[h[0]] - mesh[h[1]])))
            done = float(np.linalg.norm(mesh[worst[0]] - mesh[worst[1]])) < self.done_gap
            pairs = [(worst[0], worst[0])] if done else [worst]
        pairs = (pairs * self.grippers)[:self.grippers]  # one pair for both grippers: one holds it
        self.steps += 1
        workspace = self.env.action.workspace
        picks = [_pick_action(mesh[i, :2], workspace) for i, _ in pairs]
        places = [_pick_action(self._place(mesh, i, j, line), workspace) for i, j in pairs]
        return np.concatenate(picks + places)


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


def info_path(model: str | os.PathLike) -> Path:
    """The file beside a policy's ``NAME.zip``, ``NAME.json``, that names the task, observation and action mode it
    was made for."""
    return Path(model).with_suffix(".json")


def policy_info(env: Any, **extra: Any) -> dict[str, Any]:
    """What a policy file was made for: ``env``'s task, observation mode, action mode and observation shape."""
    task = env.unwrapped
    return {"env": task.spec.id if task.spec is not None else type(task).__name__, "obs_mode": task.obs_mode,
            "action_mode": task.action_mode, "observation_shape": list(task.observation_space.shape), **extra}


def check_policy_file(path: str | os.PathLike, env: Any) -> None:
    """ValueError in one line when the policy at ``path`` was made for another task, observation mode or action
    mode than ``env`` (read from its `info_path`; a model without one is checked by shape only)."""
    info = info_path(path)
    if not info.is_file():
        return
    made_for, here = json.loads(info.read_text()), policy_info(env)
    wrong = [f"{key} {made_for.get(key)!r} (this environment: {here[key]!r})"
             for key in ("env", "obs_mode", "action_mode", "observation_shape") if made_for.get(key) != here[key]]
    if wrong:
        raise ValueError(f"policy {path} was made for {', '.join(wrong)}: make the environment it was trained on")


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
    if data is None:
        raise ValueError(f"{path}: not an SB3 model file (it holds no saved data)")
    policy_class = data.get("policy_class")
    modules = [getattr(c, "__module__", "") for c in getattr(policy_class, "__mro__", [policy_class])]
    for name in ("SAC", "PPO", "TD3", "A2C", "DDPG"):  # a custom policy class derives from its algorithm's
        if any(f".{name.lower()}." in f"{module}." for module in modules):
            return getattr(sb3, name).load(path, device="cpu")
    raise ValueError(f"{path}: cannot tell the SB3 algorithm from its policy class module {modules[0]!r}")


def shipped_policies() -> Path:
    """The directory of the shipped learned policies, ``clothlift.assets/policies``."""
    from importlib.resources import files

    return Path(str(files("clothlift.assets") / "policies"))


def shipped_policy_file(task_name: str, obs_mode: str) -> Path:
    """Where the learned policy of task ``task_name`` (`cloth_env.tasks.TaskSpec.name`) on ``obs_mode`` is
    shipped: ``clothlift.assets/policies/{task_name}_{obs_mode}.zip`` (it may not exist)."""
    return shipped_policies() / f"{task_name}_{obs_mode}.zip"


def learned_policy_path(env: gym.Env) -> Path:
    """The shipped learned policy of ``env``'s task and observation mode, ``clothlift.assets/policies/
    {task}_{obs_mode}.zip``; FileNotFoundError naming the ones shipped and how to make one otherwise."""
    unwrapped: Any = env.unwrapped
    task = getattr(unwrapped, "task", None)
    if task is None:
        raise ValueError(f"no learned policy for {type(unwrapped).__name__}: it is not a registered task")
    shipped = shipped_policies()
    path = shipped_policy_file(task.name, unwrapped.obs_mode)
    if not path.is_file():
        have = sorted(p.stem for p in shipped.glob("*.zip")) if shipped.is_dir() else []
        raise FileNotFoundError(f"no learned policy is shipped for {task.id} on {unwrapped.obs_mode} (shipped: "
                                f"{', '.join(have) or 'none'}); make one with `clothlift train-policy --env {task.id} "
                                f"--obs-mode {unwrapped.obs_mode}` and pass its model.zip as --policy")
    return path


def learned_obs_mode(env_id: str) -> str:
    """The observation mode of the learned policy shipped for ``env_id`` (read from its `info_path`);
    FileNotFoundError when none is shipped."""
    from cloth_env.tasks import task_spec

    name = task_spec(env_id).name
    shipped = sorted(shipped_policies().glob(f"{name}_*.json"))
    if not shipped:
        raise FileNotFoundError(f"no learned policy is shipped for {env_id}; make one with `clothlift train-policy "
                                f"--env {env_id}` and pass its model.zip as --policy")
    return str(json.loads(shipped[0].read_text())["obs_mode"])


def make_policy(spec: str, env: gym.Env, seed: int | None = None) -> Policy:
    """The policy named ``spec`` (see the module docstring) or the SB3 model at path ``spec``."""
    if spec == "random":
        return RandomPolicy(env.action_space, seed)
    if spec == "scripted":  # the task's scripted policy (`cloth_env.tasks.TaskSpec`), on the observation's mesh
        task = getattr(env.unwrapped, "task", None)
        if task is None:
            raise ValueError(f"no scripted policy for {type(env.unwrapped).__name__}: it is not a registered task")
        return task.make_scripted_policy(env)
    if spec == "centre_estimated":
        return EstimatedCentrePolicy(env)
    if spec == "centre_true":
        return TrueCentrePolicy(env)
    if spec == "learned":
        spec = str(learned_policy_path(env))
    check_policy_file(spec, env)
    model = load_sb3_model(spec)
    if model.observation_space.shape != env.observation_space.shape:
        raise ValueError(f"model {spec} takes observations of shape {model.observation_space.shape} but the "
                         f"environment gives {env.observation_space.shape}: use the obs_mode it was trained on")
    return SB3Policy(model, normalize=load_normalize(spec))


def run_episode(env: gym.Env, policy: Policy, seed: int, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One episode: ``env.reset(seed=seed, options=options)``, the policy reset with ``seed``, then its actions to
    the end. Returns ``start_score``, ``final_score`` (``info["score"]``), ``return``, ``steps``, ``success``,
    ``sim_unstable`` and ``seconds``."""
    import time

    started = time.perf_counter()
    obs, info = env.reset(seed=int(seed), options=options)
    if hasattr(policy, "reset"):
        policy.reset(int(seed))
    start_score, total, steps, done = float(info["score"]), 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    return {"start_score": start_score, "final_score": float(info["score"]), "return": total, "steps": steps,
            "success": bool(info["is_success"]), "sim_unstable": bool(info["sim_unstable"]),
            "seconds": time.perf_counter() - started}


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The figures of a run from its `run_episode` records: ``episodes``, ``success_rate``, ``mean_return``,
    ``mean_final_score``, ``mean_start_score``, ``mean_steps`` and ``sim_unstable`` (a count)."""
    n = max(1, len(records))
    return {"episodes": len(records), "success_rate": sum(r["success"] for r in records) / n,
            "mean_return": sum(r["return"] for r in records) / n,
            "mean_final_score": sum(r["final_score"] for r in records) / n,
            "mean_start_score": sum(r["start_score"] for r in records) / n,
            "mean_steps": sum(r["steps"] for r in records) / n,
            "sim_unstable": sum(r["sim_unstable"] for r in records)}


def evaluate(env: gym.Env, policy: Policy, seeds: Sequence[int]) -> dict[str, Any]:
    """Run one episode per seed (`run_episode`); `summarize` of them with the per-episode lists ``successes``,
    ``returns``, ``steps`` and ``final_scores`` (one entry per seed)."""
    records = [run_episode(env, policy, seed) for seed in seeds]
    return {**summarize(records), "successes": [r["success"] for r in records],
            "returns": [r["return"] for r in records], "steps": [r["steps"] for r in records],
            "final_scores": [r["final_score"] for r in records]}
