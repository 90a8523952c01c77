"""The `clothlift` command a user types: smoke runs (tiny budgets), its error lines and exit statuses, and its
help texts."""

import argparse
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clothlift.cli import build_parser, main
from clothlift.core import storage

REPO = Path(__file__).resolve().parents[1]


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
    from clothlift.core.plotting import plt
    from clothlift.demo import run_demo

    paths = run_demo(tmp_path / "demo", samples=1)
    summary = (tmp_path / "demo" / "summary.txt").read_text()
    assert summary.startswith("1 cloth, the last state of a random pick-lift-drag-release sequence (seed 0)")
    assert re.search(r"sample 0: mean vertex error [\d.]+ cm, surface distance \(p2s\) [\d.]+ cm \(after [1-4] "
                     r"actions?\)", summary)
    attempts = int(re.search(r"ClothLift-v0 episode .*: (\d) attempt", summary).group(1))
    frames = sorted((tmp_path / "demo" / "episode").glob("frame_*.png"))
    assert len(frames) == attempts + 1 and set(frames) <= set(paths)
    assert all(p.stat().st_size > 0 for p in paths)
    frame = plt.imread(frames[-1])
    assert frame.shape[1] > 1.5 * frame.shape[0]  # the top-down view beside the oblique one


def test_demo_cloths_come_from_independent_sequences():
    from cloth_env.data.generator import GeneratorConfig
    from cloth_env.sim.config import CameraConfig, ClothConfig, SceneConfig
    from clothlift.demo import simulate_cloths

    small = SceneConfig(cloth=ClothConfig(grid_n=9), camera=CameraConfig(width=32, height=32))
    cloths = simulate_cloths(2, seed=0, config=GeneratorConfig(scene=small))
    assert cloths["depth"].shape == (2, 32, 32) and cloths["vertices"].shape == (2, 81, 3)
    assert [s // 1000 for s in cloths["sequence"]] == [0, 1]  # one generator shard (and sequence) per cloth
    assert all(1 <= n <= 4 for n in cloths["actions"])
    assert not np.allclose(cloths["vertices"][0], cloths["vertices"][1])


# ---------------------------------------------------------------------- expected errors: one line, exit 2
SEED = 0


def _sequences_in(split: str, count: int) -> list[int]:
    """The first ``count`` sequence ids that the split hash puts in ``split`` (seed `SEED`)."""
    ids = (s for s in range(10_000) if storage.split_of_sequence(SEED, s, (0.8, 0.1, 0.1)) == split)
    return [next(ids) for _ in range(count)]


def write_dataset(directory: Path, sequences: list[int]) -> Path:
    """A tiny synthetic dataset in the real format (3x3 cloth, 8x8 depth, one sample per sequence), in 2 shards;
    no simulation."""
    directory.mkdir(parents=True)
    rng = np.random.default_rng(0)
    halves = [sequences[: len(sequences) // 2], sequences[len(sequences) // 2:]]
    for k, seqs in enumerate(halves):
        n = len(seqs)
        storage.write_shard(directory / storage.shard_name(k), {
            "depth": rng.uniform(1.3, 1.4, (n, 8, 8)), "vertices": rng.uniform(-0.2, 0.2, (n, 9, 3)),
            "action": np.full((n, 2, 5), np.nan), "sequence": np.asarray(seqs), "step": np.zeros(n)})
    manifest = storage.build_manifest(directory, [storage.shard_name(k) for k in range(2)], SEED, (0.8, 0.1, 0.1),
                                      grid_n=3, cloth_side=0.5)
    storage.write_manifest(directory, manifest)
    return directory


def run_cli(*args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    """``clothlift ARGS`` in a fresh interpreter (what a user sees on the terminal)."""
    environ = {k: v for k, v in os.environ.items() if k != "CLOTHLIFT_DEBUG"}
    return subprocess.run([sys.executable, "-m", "clothlift.cli", *args], check=False, cwd=cwd, capture_output=True,
                          text=True, timeout=120, env={**environ, "PYTHONPATH": str(REPO), **env})


def assert_one_error_line(result: subprocess.CompletedProcess, *fragments: str) -> None:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and 1 <= len(lines) <= 3, result.stderr
    assert lines[-1].startswith("clothlift: error: ")
    for fragment in fragments:
        assert fragment in result.stderr


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """4 train, 2 val and 2 test sequences."""
    seqs = _sequences_in("train", 4) + _sequences_in("val", 2) + _sequences_in("test", 2)
    return write_dataset(tmp_path_factory.mktemp("cli") / "data", sorted(seqs))


def test_evaluate_with_a_missing_checkpoint_is_one_line_and_exit_2(dataset, tmp_path):
    result = run_cli("evaluate", "--checkpoint", "missing.safetensors", "--data", str(dataset), cwd=tmp_path)
    assert_one_error_line(result, "missing.json not found")


def _corrupt(kind: str, dataset: Path, tmp_path: Path) -> Path:
    if kind == "missing":
        return tmp_path / "no_such_dataset"
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in dataset.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    if kind == "manifest_not_json":
        (copy / storage.MANIFEST_NAME).write_text('{"format_version": 1, "shards": [')
    elif kind == "truncated_shard":
        data = (copy / storage.shard_name(0)).read_bytes()
        (copy / storage.shard_name(0)).write_bytes(data[: len(data) // 2])
    elif kind == "missing_shard":
        (copy / storage.shard_name(0)).unlink()
    return copy


@pytest.mark.parametrize("kind, fragment", [("missing", "manifest.json not found"),
                                            ("manifest_not_json", "is not valid JSON"),
                                            ("truncated_shard", "does not match its checksum"),
                                            ("missing_shard", "is missing")])
def test_show_on_a_missing_or_corrupt_dataset_is_one_line_and_exit_2(dataset, tmp_path, kind, fragment):
    data = _corrupt(kind, dataset, tmp_path)
    result = run_cli("show", str(data), "--out", str(tmp_path / "sample.png"), cwd=tmp_path)
    assert_one_error_line(result, fragment)
    assert not (tmp_path / "sample.png").exists()


def test_a_truncated_shard_is_named_when_its_checksum_is_not_checked(dataset, tmp_path):
    data = _corrupt("truncated_shard", dataset, tmp_path)
    with pytest.raises(storage.DatasetError, match="truncated or corrupt"):
        storage.read_shard(data / storage.shard_name(0))


@pytest.mark.parametrize("how", ["--debug", "--debug after the subcommand", "CLOTHLIFT_DEBUG=1"])
def test_debug_shows_the_traceback(tmp_path, how):
    args, env = ["show", str(tmp_path / "nothing"), "--out", "x.png"], {}
    if how == "--debug":
        args = ["--debug", *args]
    elif how == "CLOTHLIFT_DEBUG=1":
        env = {"CLOTHLIFT_DEBUG": "1"}
    else:
        args = [*args, "--debug"]
    result = run_cli(*args, cwd=tmp_path, **env)
    assert result.returncode == 1
    assert "Traceback (most recent call last)" in result.stderr and "DatasetError" in result.stderr


def test_a_bad_argument_value_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["generate", "--out", str(tmp_path / "d"), "--samples", "0", "--no-progress"]) == 2
    assert capsys.readouterr().err == "clothlift: error: samples and workers must be at least 1\n"
    assert main(["show", str(tmp_path / "d"), "--out", "x.png"]) == 2  # no manifest.json: a DatasetError
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["generate", "--out", str(tmp_path / "e"), "--samples", "1", "--held-young", "-1"]) == 2
    assert "held_young must be a positive Young's modulus" in capsys.readouterr().err


def test_generate_on_the_held_twin_records_it(tmp_path, capsys):
    out = tmp_path / "twin"
    assert main(["generate", "--out", str(out), "--samples", "1", "--held-young", "8.5e5", "--no-progress"]) == 0
    request = json.loads((out / "generation.json").read_text())
    assert request["generator"]["scene"]["cloth"]["held_young"] == 8.5e5  # the states say how they were held


def test_compact_and_render_of_the_wrong_directory_are_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["compact", str(tmp_path / "empty"), str(tmp_path / "store")]) == 2
    assert capsys.readouterr().err == (f"clothlift: error: {tmp_path / 'empty'} has no generation.json: not a "
                                       "`clothlift generate` directory\n")
    assert main(["render", str(tmp_path / "empty"), "--out", str(tmp_path / "views")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("clothlift: error: ") and "state store" in err and err.count("\n") == 1
    collected = tmp_path / "collected"  # a `clothlift collect` dataset: nothing to re-render it from
    collected.mkdir()
    (collected / "generation.json").write_text('{"seed": 0, "env": "ClothFold-v0", "policy": "scripted"}')
    assert main(["compact", str(collected), str(tmp_path / "store")]) == 2
    err = capsys.readouterr().err
    assert "`clothlift collect`" in err and "train on this one directly" in err and err.count("\n") == 1
    assert not (tmp_path / "store").exists()


def test_show_with_an_index_out_of_range_is_one_line(dataset, tmp_path, capsys):
    assert main(["show", str(dataset), "--split", "test", "--index", "5", "--out", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err == f"clothlift: error: --index 5 is out of range: {dataset} [test] has 2 samples\n"


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["generate", "--samples", "3"])
    assert exit_.value.code == 2 and "the following arguments are required: --out" in capsys.readouterr().err


@pytest.mark.parametrize("error", [FileNotFoundError(2, "No such file or directory", "some/file.npz"),
                                   FileExistsError(17, "File exists", "out/run")])
def test_missing_and_existing_paths_are_one_line(monkeypatch, dataset, capsys, error):
    import cloth_env.data.stats

    def fail(_data):
        raise error

    monkeypatch.setattr(cloth_env.data.stats, "dataset_stats", fail)
    assert main(["stats", str(dataset)]) == 2
    assert capsys.readouterr().err == f"clothlift: error: {error.strerror}: {error.filename}\n"


def test_bugs_keep_their_traceback(monkeypatch, dataset):
    """A ValueError from deep inside numpy or any other unexpected exception is a bug: not turned into a line."""
    import cloth_env.data.stats

    def numpy_bug(_data):
        return np.zeros(2).reshape(3)

    monkeypatch.setattr(cloth_env.data.stats, "dataset_stats", numpy_bug)
    with pytest.raises(ValueError, match="reshape"):
        main(["stats", str(dataset)])

    def bug(_data):
        raise KeyError("grid_n")

    monkeypatch.setattr(cloth_env.data.stats, "dataset_stats", bug)
    with pytest.raises(KeyError):
        main(["stats", str(dataset)])


def test_ctrl_c_exits_130_with_one_line(monkeypatch, dataset, capsys):
    import cloth_env.data.stats

    def interrupted(_data):
        raise KeyboardInterrupt

    monkeypatch.setattr(cloth_env.data.stats, "dataset_stats", interrupted)
    assert main(["stats", str(dataset)]) == 130
    assert capsys.readouterr().err == "clothlift: interrupted\n"


# ---------------------------------------------------------------------- an empty split says what to do
def test_evaluate_on_an_empty_test_split_says_to_pass_split_all(tmp_path, capsys):
    data = write_dataset(tmp_path / "small", sorted(_sequences_in("train", 7) + _sequences_in("val", 1)))
    assert main(["evaluate", "--checkpoint", "any.safetensors", "--data", str(data)]) == 2
    err = capsys.readouterr().err
    assert err == (f"clothlift: error: split 'test' of {data} is empty (8 samples, all in train/val): pass "
                   "--split all (split='all') to evaluate every sample, or generate more samples\n")

    from estimator.evaluation.evaluate import load_split

    depth, vertices, _ = load_split(data, "all")  # what the message suggests works
    assert depth.shape == (8, 8, 8) and vertices.shape == (8, 9, 3)
    with pytest.raises(storage.DatasetError, match="0 test; splits are drawn per sequence"):
        storage.open_dataset(data, "test").arrays()
    with pytest.raises(storage.DatasetError, match="no samples selected"):
        storage.open_dataset(data, "train").subset(slice(0, 0)).arrays()


# ---------------------------------------------------------------------- help texts
def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _help_blocks(text: str) -> dict[str, str]:
    """Option help blocks of a help text: first option string -> the block joined into one line."""
    blocks, current = {}, None
    for line in text.splitlines():
        match = re.match(r"^  (-[-\w]+)", line)
        if match:
            current = match.group(1)
            blocks[current] = line
        elif current and line.startswith("    "):
            blocks[current] += " " + line.strip()
        else:
            current = None
    return {k: " ".join(v.split()) for k, v in blocks.items()}


def test_every_option_with_a_value_states_its_default_in_the_help():
    missing = []
    for name, parser in _subcommands().items():
        blocks = _help_blocks(parser.format_help())
        for action in parser._actions:
            if not action.option_strings or action.nargs == 0 or action.required:
                continue  # flags, positionals and required options have no default to state
            block = blocks[action.option_strings[0]]
            if not re.search(r"[\[(]default[: ]", block):
                missing.append(f"{name} {action.option_strings[0]}")
            elif action.default is not None:  # the value shown is the real one
                shown = " ".join(map(str, action.default)) if isinstance(action.default, tuple) else action.default
                assert f"default: {shown}" in block, (name, block)
    assert not missing, f"options whose help states no default: {missing}"
    generate = _help_blocks(_subcommands()["generate"].format_help())
    assert "[default: 1; with --ray, every core]" in generate["--workers"] and "(default: 0)" in generate["--seed"]
    evaluate = _help_blocks(_subcommands()["evaluate"].format_help())
    assert "(default: 64)" in evaluate["--batch-size"] and "(default: cpu)" in evaluate["--device"]
    assert "[default: all]" in evaluate["--max-samples"]
    assert "[default: all samples]" in _help_blocks(_subcommands()["stats"].format_help())["--split"]


def test_train_flags_are_train_configs_fields():
    """Every `TrainConfig` field but data, out and model_overrides is a flag of its own name, whose default is the
    field's and whose help is the field's docstring; parsed, the flags give the config back."""
    import dataclasses

    from clothlift.cli.fields import field_docs
    from clothlift.cli.train import TRAIN_FLAGS_SKIP
    from estimator.training.config import TrainConfig

    parser = _subcommands()["train"]
    blocks = _help_blocks(parser.format_help())
    for f in dataclasses.fields(TrainConfig):
        if f.name not in TRAIN_FLAGS_SKIP:
            block = blocks["--" + f.name.replace("_", "-")]
            assert " ".join(field_docs(TrainConfig)[f.name].split()[:4]) in block, (f.name, block)
    args = build_parser().parse_args(["train", "--data", "d", "--out", "o"])
    from clothlift.cli.fields import fields_of

    assert TrainConfig(data="d", out="o", **fields_of(args, args.config_fields)) == TrainConfig(data="d", out="o")
    args = build_parser().parse_args(["train", "--data", "d", "--out", "o", "--cutout-size", "0.2", "0.4",
                                      "--hold-out-bending", "1e-4:1e-3", "--max-samples", "8", "--no-progress"])
    given = TrainConfig(data="d", out="o", **fields_of(args, args.config_fields))
    assert (given.cutout_size, given.hold_out_bending, given.max_train_samples, given.progress) == (
        (0.2, 0.4), (1e-4, 1e-3), 8, False)


def test_train_takes_model_as_the_deprecated_name_of_arch(capsys):
    def arch(*options: str) -> str:
        return build_parser().parse_args(["train", "--data", "d", "--out", "o", *options]).arch

    assert arch() == "gat" and arch("--arch", "mlp") == "mlp" and capsys.readouterr().err == ""
    assert arch("--model", "mlp") == "mlp"
    assert capsys.readouterr().err == "clothlift train: --model is deprecated and will be removed; use --arch\n"
    assert "deprecated" in _help_blocks(_subcommands()["train"].format_help())["--model"]


def test_bench_help_says_what_each_target_measures():
    entries, current = {}, None
    for line in _subcommands()["bench"].format_help().splitlines():
        match = re.match(r"^  (sim|estimator|env) {2,}(.*)", line)
        if match:
            current = match.group(1)
            entries[current] = match.group(2)
        elif current and line.startswith(" " * 13):
            entries[current] += " " + line.strip()
        else:
            current = None
    assert "physics steps/s" in entries["sim"] and "depth frames/s" in entries["sim"]
    assert "batch-1 latency" in entries["estimator"] and "throughput" in entries["estimator"]
    assert "steps/s in every action x observation mode" in entries["env"]


def test_noslip_from_release_is_gone(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["generate", "--out", "d", "--samples", "1", "--noslip-from-release"])
    assert "unrecognized arguments: --noslip-from-release" in capsys.readouterr().err


def test_ray_alone_uses_every_core_and_workers_wins():
    import os

    from clothlift.cli.common import worker_count

    parser = build_parser()
    for command in ("generate", "collect"):
        base = [command, "--out", "x", "--samples", "1", *(["--policy", "random"] if command == "collect" else [])]
        assert worker_count(parser.parse_args(base)) == 1
        assert worker_count(parser.parse_args([*base, "--ray"])) == os.cpu_count()
        assert worker_count(parser.parse_args([*base, "--ray", "--workers", "3"])) == 3
        assert worker_count(parser.parse_args([*base, "--ray", "auto"])) == 1  # a cluster's address: --workers or 1


def test_train_policy_flags_are_imitation_configs_fields():
    from cloth_env.envs.imitation import ImitationConfig
    from clothlift.cli.fields import fields_of

    args = build_parser().parse_args(["train-policy", "--env", "ClothFold-v0", "--net-arch", "32", "32",
                                      "--env-kwargs", '{"start_pool_size": 4}', "--method", "bc"])
    config = ImitationConfig(**fields_of(args, args.config_fields))
    assert (config.env, config.net_arch, config.env_kwargs, config.method) == (
        "ClothFold-v0", (32, 32), {"start_pool_size": 4}, "bc")
    defaults = build_parser().parse_args(["train-policy"])
    assert ImitationConfig(**fields_of(defaults, defaults.config_fields)) == ImitationConfig()
    blocks = _help_blocks(_subcommands()["train-policy"].format_help())
    assert "[default: 64 64]" in blocks["--net-arch"] and "DAgger round k" in blocks["--beta"]
