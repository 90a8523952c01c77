"""``examples/train_sb3.py`` end to end on the small cloth: trains, saves, evaluates, and resumes."""

from __future__ import annotations

from dataclasses import replace

import pytest


def test_train_sb3_saves_evaluates_and_resumes_an_interrupted_run(small_kwargs, tmp_path, load_example):
    train_sb3 = load_example("train_sb3")
    out = tmp_path / "run"
    config = train_sb3.TrainConfig(obs_mode="mesh_true", timesteps=8, n_envs=1, out=str(out), eval_episodes=2,
                                   env_kwargs=small_kwargs("mesh_true"), learning_starts=4, batch_size=4,
                                   net_arch=(8,), checkpoint_every=4)
    first = train_sb3.train(config)
    for name in ("model.zip", "vecnormalize.pkl", "learning_curve.png", "results.json", "checkpoint/model.zip",
                 "checkpoint/replay_buffer.pkl", "checkpoint/vecnormalize.pkl"):
        assert (out / name).is_file(), name
    assert first["timesteps_done"] == 8 and not first["resumed"]
    # the buffer holds the run, not SB3's default million transitions (10.6 GB per checkpoint at 21x21)
    assert (out / "checkpoint" / "replay_buffer.pkl").stat().st_size < 1_000_000
    assert not list((out / "checkpoint").glob("tmp_*"))
    assert first["evaluation"]["episodes"] == 2 and 0.0 <= first["success_rate"] <= 1.0
    episodes_before = len(train_sb3.read_monitor(out / "monitor"))

    with pytest.raises(FileExistsError, match="--resume"):
        train_sb3.train(config)  # never silently overwrites an earlier run

    resumed = train_sb3.train(replace(config, timesteps=12, resume=True))
    assert resumed["resumed"] and resumed["timesteps_done"] == 12
    episodes = train_sb3.read_monitor(out / "monitor")
    assert len(episodes) > episodes_before  # appended to the earlier episodes, not overwritten
    assert [e["t"] for e in episodes] == sorted(e["t"] for e in episodes)
    assert sum(e["l"] for e in episodes) <= 12


def test_train_sb3_on_a_task_stops_at_its_time_limit_and_evaluates_with_rollout(small_kwargs, env_files, tmp_path,
                                                                                load_example):
    train_sb3 = load_example("train_sb3")
    kwargs = small_kwargs("mesh_true", "pick_place")
    config = train_sb3.TrainConfig(env_id="ClothFlatten-v0", obs_mode="mesh_true", timesteps=50, n_envs=1,
                                   out=str(tmp_path / "run"), eval_episodes=1, env_kwargs=kwargs, learning_starts=2,
                                   batch_size=2, net_arch=(8,), time_limit_minutes=1e-6,
                                   eval_start_states=str(env_files["start_states"]))
    result = train_sb3.train(config)
    assert result["timesteps_done"] == 1  # stopped after its first step, and saved
    assert (tmp_path / "run" / "checkpoint" / "model.zip").is_file()
    lines = (tmp_path / "run" / "eval.jsonl").read_text().splitlines()
    assert len(lines) == 2  # the run's settings and its one episode (resumable, as clothlift rollout writes)
    assert result["evaluation"]["episodes"] == 1 and 0.0 <= result["evaluation"]["mean_final_score"] <= 1.0
