"""``examples/compare_policies.py``: rows on the same seeds, and merging rows computed in separate runs."""

from __future__ import annotations


def test_compare_evaluates_the_chosen_rows_and_merges_them_with_earlier_ones(small_kwargs, load_example):
    compare_policies = load_example("compare_policies")
    kwargs = small_kwargs("mesh_true")
    kwargs.pop("obs_mode")
    rows = compare_policies.compare(episodes=2, seed=3, env_kwargs=kwargs, rows=("centre_true", "sb3_true"))
    assert [r["row"] for r in rows] == ["centre_true", "sb3_true"]
    assert rows[0]["episodes"] == 2 and 0.0 <= rows[0]["success_rate"] <= 1.0
    assert rows[1]["note"] == "no model given"
    earlier = [{"row": "random", "success_rate": 0.5}, {"row": "centre_true", "success_rate": -1.0}]
    merged = compare_policies.merge_rows(earlier, rows)
    assert [r["row"] for r in merged] == ["random", "sb3_true", "centre_true"]  # table order
    assert merged[2] is rows[0]  # the new row replaces the earlier one of its key
    assert "| random |" not in compare_policies.markdown(rows) and "| scripted, true centre |" in \
        compare_policies.markdown(rows)


def test_task_table_is_built_from_rollout_records(tmp_path, load_example):
    """A task row whose episodes are all recorded is read back, not rerun: the committed oracle fold run."""
    import json
    import shutil
    from pathlib import Path

    compare_policies = load_example("compare_policies")
    results = Path(__file__).parents[2] / "docs" / "results" / "tasks"
    shutil.copy(results / "fold_scripted_true.jsonl", tmp_path)
    rows = compare_policies.compare_task("ClothFold-v0", ("sb3_estimated", "scripted_true"), episodes=50,
                                         out=tmp_path)
    assert rows[0]["note"] == "no model given"
    recorded = json.loads((results / "fold_scripted_true.json").read_text())
    for key in ("episodes", "success_rate", "mean_final_score", "mean_steps"):
        assert rows[1][key] == recorded[key], key
    table = compare_policies.task_markdown("ClothFold-v0", rows)
    assert "| scripted (oracle) | `mesh_true` | 50 | 92 % |" in table and "final fold score" in table
