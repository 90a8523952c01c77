"""Materials and sizes: the default cloth is today's, drawn cloths are deterministic whatever runs them, every
sample records its cloth, bad options are refused before anything is written, and format-1 data still loads."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from cloth_env.data.generator import GeneratorConfig, generate_dataset
from cloth_env.sim.config import CameraConfig, ClothConfig, SceneConfig
from cloth_env.sim.material import MATERIALS, SIDE_RANGE, Material, MaterialRanges, material_record
from clothlift.core import storage

SMALL = SceneConfig(cloth=ClothConfig(grid_n=9), camera=CameraConfig(width=32, height=32))
DRAWN = GeneratorConfig(scene=SMALL, shard_size=2, max_actions=2, materials=MaterialRanges(), cloth_sides=SIDE_RANGE)


def _digests(directory: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(directory.glob("shard_*.npz"))}


def test_the_default_material_is_the_default_cloth_and_the_ends_differ():
    assert Material().cloth() == ClothConfig()
    assert Material.of(ClothConfig()) == Material()
    soft, stiff = MATERIALS["soft"].cloth(0.3), MATERIALS["stiff"].cloth(0.6)
    assert soft.side == 0.3 and soft.mass == pytest.approx(0.15 * 0.09) and soft.radius == pytest.approx(0.003)
    assert stiff.bending > 10 * soft.bending and stiff.substeps(False) >= 2
    assert ClothConfig().substeps(False) == 1 and ClothConfig().substeps(True) == 2  # today's physics
    fine = ClothConfig(side=0.3)  # edges of 15 mm stretch more at one step: two while not held
    assert fine.substeps(False) == 2 and fine.substeps(True) == 2 and ClothConfig(side=0.36).substeps(False) == 1
    thesis = ClothConfig(grid_n=51, timestep=0.0025)  # 10 mm edges at half the step: as stiff as the default
    assert thesis.substeps(False) == 1 and thesis.substeps(True) == 2
    assert stiff.substeps(True) == stiff.substeps(False) + 1  # a plate at its limit steps once more while held
    assert MATERIALS["soft"].cloth(0.5).substeps(True) == 2
    record = material_record(stiff)
    assert record.shape == (len(storage.MATERIAL_KEYS),) and record[0] == pytest.approx(stiff.bending)


def test_drawn_densities_follow_the_bending_and_stay_uniform():
    rng = np.random.default_rng(0)
    drawn = [MaterialRanges().draw(rng) for _ in range(2000)]
    place = np.log10([m.bending for m in drawn]) + 6  # 0 to 3
    density = np.array([m.density for m in drawn])
    assert np.corrcoef(place, density)[0, 1] > 0.9  # a stiff fabric is a heavy one
    assert 0.15 <= density.min() and density.max() <= 0.6
    assert np.histogram(density, bins=5, range=(0.15, 0.6))[0].min() > 330  # about uniform: 400 a bin


@pytest.fixture(scope="module")
def drawn(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("drawn") / "one"
    generate_dataset(out, 4, DRAWN, seed=3, workers=1, show_progress=False)
    return out


def test_drawn_cloths_give_the_same_shards_on_one_or_two_workers(drawn, tmp_path):
    generate_dataset(tmp_path / "two", 4, DRAWN, seed=3, workers=2, show_progress=False)
    assert _digests(drawn) == _digests(tmp_path / "two") and len(_digests(drawn)) == 2


def test_every_sample_records_its_cloth_and_the_cloths_differ(drawn):
    data = storage.open_dataset(drawn)
    sides, materials = data.cloth_sides(), data.materials()
    assert data.manifest["format_version"] == storage.FORMAT_VERSION == 2
    assert ((SIDE_RANGE[0] <= sides) & (sides <= SIDE_RANGE[1])).all() and len(np.unique(sides)) >= 2
    ranges = MaterialRanges()
    assert ((ranges.bending[0] <= materials[:, 0]) & (materials[:, 0] <= ranges.bending[1] * 1.0001)).all()
    density = materials[:, 1] / sides ** 2
    assert ((ranges.density[0] * 0.999 <= density) & (density <= ranges.density[1] * 1.001)).all()
    for i in range(len(data)):  # every vertex within its own cloth's edge lengths of its grid neighbour
        sample = data[i]
        grid = sample.vertices.reshape(9, 9, 3)
        edges = np.linalg.norm(np.diff(grid, axis=0), axis=-1)
        assert edges.max() <= 1.15 * sample.cloth_side / 8


def test_resuming_with_other_material_options_is_refused(drawn):
    with pytest.raises(ValueError, match="generator.materials"):
        generate_dataset(drawn, 4, dataclasses.replace(DRAWN, materials=None), seed=3, show_progress=False)


@pytest.mark.parametrize(("flags", "fragment"), [
    (["--cloth-side", "0.6:0.3"], "MIN is greater than MAX"),
    (["--cloth-side", "0.2:0.5"], "outside 0.25 to 0.6 m"),
    (["--cloth-side", "big"], "expects MIN:MAX"),
    (["--material", "bad_json"], "not valid JSON"),
    (["--material", "out_of_range"], "1e-07 <= low <= high <= 0.001"),
    (["--material", "unknown_field"], "unknown fields ['stretch']"),
    (["--material", "missing.json"], "is no file"),
])
def test_bad_material_options_are_one_line_and_write_nothing(flags, fragment, tmp_path, capsys):
    from clothlift.cli import main

    files = {"bad_json": "{bad", "out_of_range": json.dumps({"bending": [1e-9, 1e-4]}),
             "unknown_field": json.dumps({"stretch": [0, 1]})}
    flags = [str(tmp_path / f"{f}.json") if f in files else f for f in flags]
    for name, text in files.items():
        (tmp_path / f"{name}.json").write_text(text)
    out = tmp_path / "out"
    assert main(["generate", "--out", str(out), "--samples", "2", *flags, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0] and not out.exists()


def test_a_format_1_dataset_loads_as_one_cloth_and_evaluates(dataset_factory_v1):
    from estimator.evaluation.evaluate import evaluate

    directory, checkpoint = dataset_factory_v1
    data = storage.open_dataset(directory)
    assert data.manifest["format_version"] == 1
    assert (data.cloth_sides() == 0.5).all() and np.allclose(data.materials()[:, 1], 0.1)
    result = evaluate(checkpoint, directory, "all")
    assert result["num_samples"] == len(data) and result["mve_cm"] > 0


@pytest.fixture
def dataset_factory_v1(tmp_path):
    """A format-1 dataset (no per-sample cloth arrays, manifest version 1) of the generator, and a tiny
    untrained checkpoint that fits it."""
    import torch

    from estimator.network.checkpoint import save_checkpoint
    from estimator.network.config import preset_config
    from estimator.network.model import build_model

    out = tmp_path / "v1"
    generate_dataset(out, 2, GeneratorConfig(scene=SMALL, shard_size=2, max_actions=1), seed=0, show_progress=False)
    for path in out.glob("shard_*.npz"):  # as format 1 wrote them
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k not in storage.V2_KEYS}
        np.savez(path, **arrays)
    manifest = storage.build_manifest(out, [p.name for p in sorted(out.glob("shard_*.npz"))], 0, (0.8, 0.1, 0.1),
                                      **{k: v for k, v in storage.read_manifest(out).items() if k in
                                         ("grid_n", "cloth_side", "cloth_radius", "camera", "generator", "source")})
    storage.write_manifest(out, {**manifest, "format_version": 1})
    torch.manual_seed(0)
    model = build_model(preset_config("tiny", grid_n=9, image_height=32, image_width=32, cloth_side=0.5,
                                      cloth_z0=0.004))
    return out, save_checkpoint(tmp_path / "tiny", model)


def test_trtm_l1_and_the_silhouette_error(tmp_path):
    """TRTM's two figures: the L1 per coordinate in the best labelling scaled to a 0.3 m cloth, and the share of
    the observed cloth that the projected mesh gets wrong."""
    from clothlift.core.camera import FLAT_TABLE
    from clothlift.core.grid import grid_symmetries
    from estimator.evaluation.metrics import per_sample_trtm_l1, silhouette_errors

    scene = SceneConfig(cloth=ClothConfig(grid_n=9), camera=CameraConfig(width=64, height=64))
    generate_dataset(tmp_path / "d", 2, GeneratorConfig(scene=scene, shard_size=1, max_actions=1), seed=2,
                     show_progress=False)
    data = storage.open_dataset(tmp_path / "d")
    truth = np.stack([data[i].vertices for i in range(2)])
    depth = np.stack([data[i].depth for i in range(2)])
    off = truth + np.array([0.01, 0.0, 0.0], np.float32)
    turned = off[:, grid_symmetries(9)[3]]  # another labelling of the same mesh
    assert per_sample_trtm_l1(off, truth, 0.5) == pytest.approx([0.01 / 3 * 0.3 / 0.5] * 2, rel=1e-5)
    assert per_sample_trtm_l1(turned, truth, 0.5) == pytest.approx(per_sample_trtm_l1(off, truth, 0.5), rel=1e-5)
    assert per_sample_trtm_l1(off, truth, np.array([0.3, 0.6])) == pytest.approx([0.01 / 3, 0.01 / 3 / 2], rel=1e-5)
    cameras, planes = [data.camera] * 2, np.tile(FLAT_TABLE, (2, 1))
    right = silhouette_errors(truth, depth, cameras, planes)
    wrong = silhouette_errors(truth + np.array([0.08, 0.0, 0.0], np.float32), depth, cameras, planes)
    assert (right < 15).all() and (wrong > 2 * right + 10).all()


def test_records_from_before_the_held_plate_substep_load_as_they_ran():
    from dataclasses import asdict

    from cloth_env.data.generator import generator_from_dict

    def record(config: GeneratorConfig) -> dict:
        doc = json.loads(json.dumps(asdict(config)))
        del doc["scene"]["cloth"]["held_plate_substeps"]
        return doc

    assert generator_from_dict(record(DRAWN)).scene.cloth.held_plate_substeps == 0  # drawn cloths: as generated
    assert generator_from_dict(record(GeneratorConfig())) == GeneratorConfig()  # no bending: nothing changes
    assert generator_from_dict(json.loads(json.dumps(asdict(DRAWN)))) == DRAWN
