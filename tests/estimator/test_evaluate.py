import pytest
import torch

from estimator.evaluation.evaluate import evaluate, format_table
from estimator.evaluation.figures import write_figures
from estimator.network.checkpoint import CheckpointError, save_checkpoint
from estimator.network.config import preset_config
from estimator.network.model import build_model


def checkpoint(tmp_path, arch="gat", grid_n=5):
    torch.manual_seed(0)
    model = build_model(preset_config("tiny", arch, grid_n=grid_n, image_height=32, image_width=32,
                                      cloth_z0=0.005, depth_mean=0.99, depth_std=0.03))
    return save_checkpoint(tmp_path / arch, model)


def test_metrics_at_every_occlusion_level_and_shape(dataset_dir, tmp_path):
    result = evaluate(checkpoint(tmp_path), dataset_dir, "test")
    assert result["num_samples"] > 0 and result["l1"] > 0
    for shape in ("rect", "blob"):
        levels = result["occlusion"][shape]
        assert list(levels) == ["0", "10", "25", "40"]
        assert levels["0"]["mve_cm"] == result["mve_cm"]
        for level, metrics in levels.items():
            assert metrics["occluded_fraction"] == pytest.approx(int(level) / 100, abs=0.04)
            assert metrics["mve_sym_cm"] <= metrics["mve_cm"] + 1e-9
            assert 0 < metrics["p2s_cm"] <= metrics["mve_sym_cm"] + 1e-9  # labels can only add error
    assert "blob 25%" in format_table(result) and "p2s" in format_table(result)
    seen = result["visibility"]
    assert 0 < seen["visible_fraction"] <= 1
    mixed = seen["visible_fraction"] * seen["mve_sym_visible_cm"]
    if seen["visible_fraction"] < 1:
        mixed += (1 - seen["visible_fraction"]) * seen["mve_sym_hidden_cm"]
    assert mixed == pytest.approx(result["mve_sym_cm"], rel=1e-6)  # the split adds up to the whole


def test_split_all_scores_every_sample(dataset_dir, tmp_path):
    ckpt = checkpoint(tmp_path)
    parts = [evaluate(ckpt, dataset_dir, split, levels=(0.0,), shapes=("rect",))["num_samples"]
             for split in ("train", "val", "test")]
    assert evaluate(ckpt, dataset_dir, "all", levels=(0.0,), shapes=("rect",))["num_samples"] == sum(parts)


def test_surface_false_leaves_only_the_point_to_surface_metric_out(dataset_dir, tmp_path):
    ckpt = checkpoint(tmp_path)
    full = evaluate(ckpt, dataset_dir, "test", levels=(0.0, 0.25), shapes=("rect",))
    fast = evaluate(ckpt, dataset_dir, "test", levels=(0.0, 0.25), shapes=("rect",), surface=False)
    assert "p2s_cm" not in fast and "p2s_cm" not in fast["occlusion"]["rect"]["25"]
    for key in ("l1", "mve_cm", "mve_sym_cm"):
        assert fast[key] == full[key]
        assert fast["occlusion"]["rect"]["25"][key] == full["occlusion"]["rect"]["25"][key]
    assert "rect 25%" in format_table(fast)


def test_checkpoint_for_another_grid_is_refused(dataset_dir, tmp_path):
    with pytest.raises(CheckpointError, match=r"7x7 template .* dataset .* uses 5x5"):
        evaluate(checkpoint(tmp_path, grid_n=7), dataset_dir)


def test_figures_are_written(dataset_dir, tmp_path):
    paths = write_figures(checkpoint(tmp_path), dataset_dir, tmp_path / "fig", baseline=checkpoint(tmp_path, "mlp"),
                          num_samples=2)
    names = sorted(p.name for p in paths)
    assert names == ["fig4_1_predictions.png", "fig4_3_gat_vs_mlp.png", "fig4_4_message_passing.png",
                     "fig4_5_occlusion.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_the_fit_that_ran_is_recorded_and_the_refinement_is_one(dataset_dir, tmp_path):
    from clothlift.core.storage import camera_of, open_dataset
    from estimator.inference.depth_fit import RefineConfig

    run = {"levels": (0.0,), "shapes": (), "missing": (), "max_samples": 2, "surface": False}
    assert evaluate(checkpoint(tmp_path), dataset_dir, "test", **run)["fit"]["method"] == "none"  # no camera known
    torch.manual_seed(0)
    model = build_model(preset_config("tiny", "gat", grid_n=5, image_height=32, image_width=32, cloth_z0=0.005,
                                      depth_mean=0.99, depth_std=0.03))
    camera = camera_of(open_dataset(dataset_dir).manifest)
    ckpt = save_checkpoint(tmp_path / "with_camera", model, {"camera": camera.to_dict()})
    plain = evaluate(ckpt, dataset_dir, "test", fit=False, **run)
    refined = evaluate(ckpt, dataset_dir, "test", fit=RefineConfig(steps=5), **run)
    assert plain["fit"] == {"method": "none", "config": None} and plain["depth_fit"] is False
    assert refined["fit"]["method"] == "refine" and refined["fit"]["config"]["steps"] == 5 and refined["depth_fit"]
    assert "fit refine" in format_table(refined) and "fit none" in format_table(plain)
    assert evaluate(ckpt, dataset_dir, "test", **run)["fit"]["method"] == "fast"  # the default