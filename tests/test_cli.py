"""Smoke tests of the `clothlift` command a user types (tiny budgets)."""

import json

from clothlift.cli import main


def test_generate_show_stats_through_the_cli(tmp_path, capsys):
    out = tmp_path / "data"
    assert main(["generate", "--out", str(out), "--samples", "2", "--shard-size", "1", "--no-progress"]) == 0
    assert "2 samples in 2 shards" in capsys.readouterr().out
    figure = tmp_path / "sample.png"
    assert main(["show", str(out), "--index", "1", "--out", str(figure)]) == 0
    assert figure.stat().st_size > 10_000
    capsys.readouterr()
    assert main(["stats", str(out)]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["samples"] == 2 and stats["min_vertex_z_m"] > -0.004


def test_demo_estimates_with_the_shipped_checkpoint_and_runs_an_episode(tmp_path):
    from clothlift.demo import run_demo

    paths = run_demo(tmp_path / "demo", samples=1)
    summary = (tmp_path / "demo" / "summary.txt").read_text()
    assert "sample 0: mean vertex error" in summary and "surface distance (p2s)" in summary
    assert "ClothLift-v0 episode" in summary
    assert all(p.stat().st_size > 0 for p in paths)
