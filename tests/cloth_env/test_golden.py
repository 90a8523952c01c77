"""ClothLift-v0 golden rollouts (`examples/research/golden_rollouts.py`): seeded random episodes in the
checkpoint-free modes replay bit for bit on a CPU of the model that recorded them, and in their discrete
outcomes (grasped vertex, flags, attempt) on any other CPU, where floating-point results differ in their last
bits and grow through contacts."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from clothlift.core.machine import machine_info

ROOT = Path(__file__).resolve().parents[2]
RECORDS = sorted(Path(__file__).with_name("golden").glob("clothlift_v0*.json"))
"""One record a CPU model: ``clothlift_v0.json`` (every mode) and per-CPU subsets."""


def _record_for_this_cpu() -> dict:
    docs = [json.loads(path.read_text()) for path in RECORDS]
    cpu = machine_info("cpu")["cpu"]
    return next((d for d in docs if d["machine"]["cpu"] == cpu), docs[0])


def test_golden_rollouts_reproduce(tmp_path, monkeypatch):
    monkeypatch.setenv("CLOTHLIFT_CACHE_DIR", str(tmp_path))  # the start states are generated afresh
    assert RECORDS
    doc = _record_for_this_cpu()
    sys.path.insert(0, str(ROOT / "examples" / "research"))
    from golden_rollouts import check

    # the checkpoint-free modes (the estimated mesh changes with the shipped estimator), seed 0
    subset = {**doc, "episodes": [e for e in doc["episodes"] if e["obs_mode"] != "mesh_estimated" and e["seed"] < 1]}
    assert len(subset["episodes"]) == 4
    assert check(subset) == []
