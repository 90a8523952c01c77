"""Renamed options and keys keep working for one release: each old name is still accepted or still loads."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest

from cloth_env.data.generator import GeneratorConfig, generator_from_dict, upgrade_request
from clothlift.core import storage


def test_generate_takes_the_old_flag_names():
    from clothlift.cli import build_parser

    new = build_parser().parse_args(["generate", "--out", "d", "--samples", "1", "--scene", "thesis",
                                     "--two-gripper-share", "0.5"])
    old = build_parser().parse_args(["generate", "--out", "d", "--samples", "1", "--preset", "thesis",
                                     "--two-handed-share", "0.5"])
    assert (old.scene, old.two_gripper_share) == (new.scene, new.two_gripper_share) == ("thesis", 0.5)


def test_a_stored_generator_config_with_the_old_field_name_loads():
    stored = {"min_actions": 1, "two_handed_share": 0.7}
    assert generator_from_dict(stored) == GeneratorConfig(two_gripper_share=0.7)


def test_a_dataset_started_under_the_old_field_name_resumes(tmp_path):
    new = {"seed": 3, "generator": json.loads(json.dumps(asdict(GeneratorConfig())))}
    old_generator = {("two_handed_share" if k == "two_gripper_share" else k): v for k, v in new["generator"].items()
                     if k not in ("materials", "cloth_sides")}  # as stored before the rename and the new fields
    (tmp_path / storage.GENERATION_NAME).write_text(json.dumps({"seed": 3, "generator": old_generator}))
    storage.check_or_write_request(tmp_path, new, upgrade=upgrade_request)  # the same request: no error
    with pytest.raises(ValueError, match="another seed or config"):
        storage.check_or_write_request(tmp_path, {**new, "seed": 4}, upgrade=upgrade_request)


def test_the_start_state_cache_key_did_not_change_with_the_rename_and_changes_with_the_physics(monkeypatch):
    from cloth_env.envs import start_states
    from cloth_env.envs.start_states import StartStates, StartStateSource

    assert StartStates is StartStateSource
    monkeypatch.setattr(start_states, "physics_identity", lambda: {"mujoco": "4.2.0", "revision": 2})
    assert StartStateSource("cache", GeneratorConfig(), 200, 0).directory.name == "1b6d4f3239abb7f8"
    monkeypatch.setattr(start_states, "physics_identity", lambda: {"mujoco": "4.0.1", "revision": 2})
    other = StartStateSource("cache", GeneratorConfig(), 200, 0).directory.name
    assert other != "1b6d4f3239abb7f8"  # never another physics' states


def test_an_old_lift_table_with_mean_final_lifted_merges(load_example):
    compare_policies = load_example("compare_policies")
    old = [{"row": "random", "policy": "random", "obs_mode": "mesh_true", "success_rate": 0.5, "mean_return": -1.0,
            "mean_attempts": 3.0, "mean_final_lifted": 0.9}]
    rows = compare_policies.merge_rows(old, [])
    assert rows[0]["mean_final_score"] == 0.9 and "mean_final_lifted" not in rows[0]
    assert "0.900" in compare_policies.markdown(rows)


def test_committed_results_use_the_new_key():
    root = Path(__file__).resolve().parents[2] / "docs" / "results"
    assert not [p.name for p in root.rglob("*.json") if "mean_final_lifted" in p.read_text()]
