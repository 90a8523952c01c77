"""ClothFlatten-v0 and ClothFold-v0: both env checkers in every mode, input errors, seeding, their scores,
the scripted policies, the shipped evaluation start states and the rollout runner."""

from __future__ import annotations

import functools
import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import cloth_env  # noqa: F401  (registers the environments)
from cloth_env.envs.cloth_fold import FOLD_LINES, fold_distance, fold_halves, line_direction
from cloth_env.envs.start_states import EVAL_SETS, load_vertices
from clothlift.core.coverage import coverage_ratio, flat_area

TASKS = {"ClothFlatten-v0": ("pick_place", "picker"), "ClothFold-v0": ("dual_pick_place", "pick_place", "picker")}
MODES = [(t, o, a) for t, modes in TASKS.items() for o in ("mesh_estimated", "mesh_true", "depth") for a in modes]


def flat_grid(n: int, side: float = 0.5) -> np.ndarray:
    t = np.linspace(-side / 2, side / 2, n)
    x, y = np.meshgrid(t, t, indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, 0.004)], axis=1)


@pytest.fixture
def task_kwargs(small_kwargs):
    def kwargs(env_id: str, obs_mode: str = "mesh_true", action_mode: str | None = None, **overrides) -> dict:
        k = small_kwargs(obs_mode, action_mode or TASKS[env_id][0], **overrides)
        if env_id == "ClothFold-v0":
            k["start_states"] = "flat"
        return k
    return kwargs


@pytest.mark.parametrize("env_id,obs_mode,action_mode", MODES)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(task_kwargs, env_id, obs_mode, action_mode):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, **task_kwargs(env_id, obs_mode, action_mode))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)
    env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_invalid_actions_raise_and_out_of_range_ones_are_clipped(task_kwargs, env_id):
    env = gym.make(env_id, **task_kwargs(env_id)).unwrapped
    env.reset(seed=0)
    dim = env.action_space.shape[0]
    with pytest.raises(ValueError, match=f"shape \\({dim},\\)"):
        env.step(np.zeros(dim + 1))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(dim, np.nan))
    _, _, _, _, info = env.step(np.full(dim, 3.0))
    assert info["action_clipped"] and {"score", "is_success", "attempt", "grasped_vertex"} <= set(info)
    with pytest.raises(ValueError, match="valid modes"):
        gym.make(env_id, **task_kwargs(env_id, action_mode="pick_lift"))
    env.close()


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_equal_seeds_give_equal_episodes(task_kwargs, env_id):
    runs = []
    for _ in range(2):
        env = gym.make(env_id, **task_kwargs(env_id))
        obs, info = env.reset(seed=7)
        env.action_space.seed(7)
        steps = [obs]
        for _ in range(2):
            obs, reward, *_ = env.step(env.action_space.sample())
            steps.append(np.append(obs, reward))
        runs.append(steps)
        env.close()
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_async_vector_env_runs_both_tasks(task_kwargs):
    for env_id in sorted(TASKS):
        make = functools.partial(gym.make, env_id, **task_kwargs(env_id))
        envs = gym.vector.AsyncVectorEnv([make, make], context="spawn")
        try:
            obs, _ = envs.reset(seed=[0, 1])
            envs.action_space.seed(0)
            obs, rewards, _, _, infos = envs.step(envs.action_space.sample())
            assert np.isfinite(obs).all() and rewards.shape == (2,) and infos["score"].shape == (2,)
        finally:
            envs.close()


def test_coverage_is_one_flat_anywhere_and_half_when_folded():
    n = 21
    flat = flat_grid(n)
    assert flat_area(n, 0.5) == pytest.approx(0.25)
    c, s = np.cos(0.6), np.sin(0.6)
    turned = flat @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + [0.1, -0.05, 0]
    assert coverage_ratio(turned, n, 0.5) == pytest.approx(1.0, abs=0.01)
    folded = flat.reshape(n, n, 3).copy()
    folded[:, n // 2 + 1:, 1] *= -1  # the upper half mirrored onto the lower one
    assert coverage_ratio(folded.reshape(-1, 3), n, 0.5) == pytest.approx(0.5, abs=0.01)
    heap = flat * [0.3, 0.3, 1]
    assert coverage_ratio(heap, n, 0.5) == pytest.approx(0.09, abs=0.01)


@pytest.mark.parametrize("line", FOLD_LINES)
def test_fold_halves_pair_mirror_images(line):
    n = 9
    a, b = fold_halves(n, line)
    assert len(a) == len(b) == (n * n - n) // 2 and not set(a) & set(b)
    flat = flat_grid(n)
    direction = line_direction(flat, n, line)
    # mirroring a across the line (through the centre) lands each vertex on its partner
    xy = flat[a, :2]
    np.testing.assert_allclose(2 * (xy @ direction)[:, None] * direction - xy, flat[b, :2], atol=1e-12)
    folded = flat.copy()
    folded[a] = flat[b] + [0, 0, 0.008]  # a perfect fold: half a lies on b, one layer up
    distance, gap = fold_distance(folded, flat, n, line)
    assert gap == pytest.approx(0.008) and distance == pytest.approx(0.008)
    assert fold_distance(flat, flat, n, line)[1] > 0.1


def test_fold_observation_carries_the_line_direction(task_kwargs):
    env = gym.make("ClothFold-v0", **task_kwargs("ClothFold-v0")).unwrapped
    for line in FOLD_LINES:
        obs, info = env.reset(seed=1, options={"fold_line": line})
        goal = env.layout.split(obs)["goal"]
        assert info["fold_line"] == line and info["score"] == 0.0
        np.testing.assert_allclose(goal, line_direction(env.sim.vertices(), 9, line), atol=1e-6)
    with pytest.raises(ValueError, match="fold_line"):
        env.reset(seed=1, options={"fold_line": "anti_diagonal"})
    env.close()


def test_fold_reward_is_the_unclipped_progress_so_dragging_the_cloth_costs(task_kwargs):
    env = gym.make("ClothFold-v0", **task_kwargs("ClothFold-v0")).unwrapped
    env.reset(seed=2, options={"fold_line": "mid_row"})
    start = env.sim.vertices()
    centre = start[:, :2].mean(axis=0) / env.action.workspace
    drag = np.concatenate([centre, centre, centre + 0.4, centre + 0.4]).astype(np.float32)
    total = 0.0
    for _ in range(2):  # both grippers at the start centre, carried 0.2 m away: the cloth moves, nothing folds
        _, reward, _, _, info = env.step(drag)
        total += reward
    distance, _ = fold_distance(env.sim.vertices(), start, 9, "mid_row")
    start_distance, _ = fold_distance(start, start, 9, "mid_row")
    assert info["score"] == 0.0 and total < -0.1
    assert total == pytest.approx(1 - distance / start_distance)
    env.close()


def test_scripted_flatten_spreads_the_default_cloth():
    from cloth_env.envs.policies import make_policy

    env = gym.make("ClothFlatten-v0", obs_mode="mesh_true", start_states="eval")
    policy = make_policy("scripted", env)
    obs, info = env.reset(seed=1, options={"start_index": 1})  # a heap covering a third of the flat area
    start, total, done = info["score"], 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total, done = total + reward, terminated or truncated
    assert start < 0.4 and info["score"] > start + 0.2 and total == pytest.approx(info["score"] - start)
    assert info["normalized_performance"] == pytest.approx((info["score"] - start) / max(1 - start, 0.05))
    env.close()


def test_scripted_fold_on_the_default_cloth_folds_it():
    from cloth_env.envs.policies import make_policy

    env = gym.make("ClothFold-v0", obs_mode="mesh_true", start_states="eval")
    policy = make_policy("scripted", env)
    obs, info = env.reset(seed=0, options={"start_index": 0, "fold_line": "mid_row"})
    policy.reset(0)
    obs, reward, terminated, truncated, info = env.step(policy(obs))
    assert info["fold_gap"] < 0.03 and info["score"] > 0.8 and reward == pytest.approx(info["score"])
    env.close()


def test_the_shipped_evaluation_sets_load():
    for name, path in EVAL_SETS.items():
        states = load_vertices(path, 441)
        assert states.shape == (50, 441, 3), name
    flat = load_vertices(EVAL_SETS["flat"], 441)
    assert all(coverage_ratio(v, 21, 0.5) > 0.95 for v in flat[:5])
    crumpled = load_vertices(EVAL_SETS["crumpled"], 441)
    assert all(coverage_ratio(v, 21, 0.5) < 0.95 for v in crumpled[:5])


def test_a_rollout_on_estimated_meshes_does_not_resume_with_another_estimator(tmp_path):
    from cloth_env.envs.rollout import check_resumable, run_settings
    from estimator.inference.state_estimator import DEFAULT_CHECKPOINT

    mlp = DEFAULT_CHECKPOINT.with_name("estimator_mlp.safetensors")
    shipped = run_settings("ClothFold-v0", "scripted", "mesh_estimated", 0, {"start_states": "eval"})
    other = run_settings("ClothFold-v0", "scripted", "mesh_estimated", 0,
                         {"start_states": "eval", "checkpoint": str(mlp)})
    assert shipped["estimator"] != other["estimator"] and len(shipped["estimator"]) == 64
    check_resumable(tmp_path / "run.jsonl", shipped, dict(shipped))  # the same run resumes
    with pytest.raises(ValueError, match="mix two estimators"):
        check_resumable(tmp_path / "run.jsonl", {**other, "env_kwargs": shipped["env_kwargs"]}, shipped)
    recorded_before = {k: v for k, v in shipped.items() if k != "estimator"}
    with pytest.raises(ValueError, match="names no estimator"):
        check_resumable(tmp_path / "run.jsonl", recorded_before, shipped)
    assert "estimator" not in run_settings("ClothFold-v0", "scripted", "mesh_true", 0, {})


def test_a_rollout_of_a_policy_file_does_not_resume_with_other_weights(tmp_path):
    import zipfile

    from cloth_env.envs.rollout import check_resumable, run_settings

    learned = run_settings("ClothFold-v0", "learned", "mesh_tracked", 0, {"start_states": "eval"})
    assert len(learned["policy_sha256"]) == 64
    assert "policy_sha256" not in run_settings("ClothFold-v0", "scripted", "mesh_true", 0, {})
    path = tmp_path / "policy.zip"

    def save(weights: bytes, when: bytes) -> dict:  # an SB3 file: the weights in policy.pth, beside the rest
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("policy.pth", weights)
            archive.writestr("system_info.txt", when)
        return run_settings("ClothFold-v0", str(path), "mesh_true", 0, {})

    recorded = save(b"weights", b"saved on one day")
    check_resumable(tmp_path / "run.jsonl", recorded, save(b"weights", b"saved again later"))  # the same weights
    with pytest.raises(ValueError, match="mix two policies"):
        check_resumable(tmp_path / "run.jsonl", recorded, save(b"other weights", b"saved later"))
    with pytest.raises(ValueError, match="names no policy weights"):
        check_resumable(tmp_path / "run.jsonl", {k: v for k, v in learned.items() if k != "policy_sha256"}, learned)


def test_rollout_resumes_and_summarises(tmp_path, task_kwargs):
    from cloth_env.envs.rollout import rollout

    kwargs = {k: v for k, v in task_kwargs("ClothFlatten-v0", max_actions=2).items() if k != "obs_mode"}
    out = tmp_path / "episodes.jsonl"
    first = rollout("ClothFlatten-v0", "random", "mesh_true", episodes=2, seed=5, out=out, env_kwargs=kwargs)
    assert first["episodes"] == 2 and len(out.read_text().splitlines()) == 3  # settings + 2 episodes
    again = rollout("ClothFlatten-v0", "random", "mesh_true", episodes=3, seed=5, out=out, env_kwargs=kwargs)
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(lines) == 4 and [r["episode"] for r in lines[1:]] == [0, 1, 2]
    assert {"success_rate", "mean_return", "mean_final_score", "episodes"} <= set(again)
    assert again["mean_final_score"] == pytest.approx(np.mean([r["final_score"] for r in lines[1:]]))
    with pytest.raises(ValueError, match="other settings"):
        rollout("ClothFlatten-v0", "random", "mesh_true", episodes=3, seed=6, out=out, env_kwargs=kwargs)
