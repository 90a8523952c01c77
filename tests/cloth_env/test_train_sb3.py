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
