"""Training on views of their own camera, table and cloth side reads each sample as `predict` reads it, and leaves a
band of bending out; fine-tuning starts from a checkpoint's weights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from box_scene import box_depth

from clothlift.core.camera import DEFAULT_CAMERA
from clothlift.core.grid import TemplateGraph
from clothlift.core.storage import build_manifest, open_dataset, shard_name, write_manifest, write_shard
from clothlift.core.table import camera_in_table_frame
from estimator.dataset.views import views_of
from estimator.inference.state_estimator import ClothStateEstimator
from estimator.network.checkpoint import save_checkpoint
from estimator.network.config import preset_config
from estimator.network.model import build_model
from estimator.training.train import TrainConfig, augment, train

GRID, COUNT, SIDES = 5, 12, (0.3, 0.5, 0.6)
STIFF = (2.5e-4, 1e-3)
TINY = {"framing": "cloth", "input_size": 32}


def rig_dataset(directory: Path) -> Path:
    """``COUNT`` flat-topped cloths of 0.3, 0.5 and 0.6 m, each seen by a drawn camera over a drawn true table
    (`cloth_env.data.views.draw_rig`, a real rig's ranges) and recording both; every third sample is stiff."""
    from cloth_env.data.views import REAL_RIG, ViewConfig, draw_rig

    rng = np.random.default_rng(0)
    config = ViewConfig(**REAL_RIG)
    arrays: dict[str, list] = {k: [] for k in ("depth", "vertices", "action", "sequence", "step", "cloth_side",
                                               "material", "camera", "table_plane")}
    for i in range(COUNT):
        side = SIDES[i % 3]
        camera, plane = draw_rig(DEFAULT_CAMERA, config, rng)
        x, y = rng.uniform(-0.1, 0.1, 2)
        seen = camera_in_table_frame(camera, plane)
        vertices = TemplateGraph(GRID, side, 0.004).vertices + np.array([x, y, 0.03], np.float32)
        for key, value in (("depth", box_depth(seen, [(x, y, side / 2, 0.03)]).numpy()), ("vertices", vertices),
                           ("action", np.full((2, 5), np.nan)), ("sequence", i), ("step", 0), ("cloth_side", side),
                           ("material", [1e-4 if i % 3 else 5e-4, 0.1, 0.8, 0.8, 0.0015, 0.004]),
                           ("camera", camera.pack()), ("table_plane", plane)):
            arrays[key].append(value)
    directory.mkdir(parents=True)
    write_shard(directory / shard_name(0), {k: np.asarray(v) for k, v in arrays.items()})
    manifest = build_manifest(directory, [shard_name(0)], 0, (0.6, 0.2, 0.2), grid_n=GRID, cloth_side=0.5,
                              cloth_radius=0.004, camera=DEFAULT_CAMERA.to_dict(), generator={"synthetic": True})
    write_manifest(directory, manifest)
    return directory


@pytest.fixture(scope="module")
def rig_data(tmp_path_factory) -> Path:
    return rig_dataset(tmp_path_factory.mktemp("rig") / "data")


def tiny_estimator(tmp_path: Path) -> ClothStateEstimator:
    torch.manual_seed(0)
    model = build_model(preset_config("tiny", grid_n=GRID, depth_mean=1.4, image_height=128, image_width=128, **TINY))
    with torch.no_grad():  # untrained, the decoder puts out the flat template whatever the image: perturb it
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return ClothStateEstimator.from_checkpoint(save_checkpoint(tmp_path / "m", model))


def test_training_reads_each_view_as_predict_reads_it_on_its_table_and_side(rig_data, tmp_path):
    est = tiny_estimator(tmp_path)
    data = open_dataset(rig_data)
    views = views_of(data)
    factors, projections = views.readings(0.5, DEFAULT_CAMERA)
    assert projections is not None and projections.shape == (COUNT, 3, 4)
    np.testing.assert_allclose(factors, [0.5 / SIDES[i % 3] for i in range(COUNT)], rtol=1e-6)
    depth, _ = data.arrays()
    trained = est.model.meshes(depth * factors[:, None, None].astype(np.float32),
                              projections=projections) / factors[:, None, None]
    for i in range(COUNT):  # what predict gives with the sample's camera, true table and side
        sample = data[i]
        read = est.predict(sample.depth, views.cameras[i], table=sample.table_plane, cloth_side=sample.cloth_side,
                           fit=False)
        np.testing.assert_allclose(trained[i], read[0], atol=2e-5)


def test_views_of_the_training_camera_on_the_flat_table_are_read_as_the_models_own_images(dataset_dir):
    data = open_dataset(dataset_dir)
    factors, projections = views_of(data).readings(0.5, data.camera)
    assert projections is None and (factors == 1.0).all()


def test_a_run_on_rig_views_trains_leaves_the_stiff_band_out_and_fine_tunes_from_its_weights(rig_data, tmp_path):
    config = TrainConfig(data=str(rig_data), out=str(tmp_path / "a"), preset="tiny", model_overrides=TINY, epochs=1,
                         batch_size=2, sensor_prob=0.5, hold_out_bending=STIFF, progress=False, tensorboard=False)
    first = train(config)
    info = json.loads(first.with_suffix(".json").read_text())["training"]
    splits = open_dataset(rig_data).manifest["splits"]
    kept = [i for i in splits["train"] + splits["val"] if i % 3]
    assert info["train_samples"] + info["val_samples"] == len(kept)
    assert info["held_out_samples"] == len(splits["train"]) + len(splits["val"]) - len(kept)
    row = (tmp_path / "a" / "metrics.csv").read_text().splitlines()[1].split(",")
    assert np.isfinite([float(v) for v in row[1:4]]).all()

    tuned = TrainConfig(data=(str(rig_data), str(rig_data)), out=str(tmp_path / "b"), epochs=1, batch_size=2,
                        lr=0.0, lr_final=0.0, init_weights=str(first), hold_out_bending=STIFF, progress=False,
                        tensorboard=False)
    second = train(tuned)
    before = ClothStateEstimator.from_checkpoint(first).model.state_dict()
    after = ClothStateEstimator.from_checkpoint(second).model.state_dict()
    weights = [k for k in before if k.endswith("weight")]
    assert weights and all(torch.equal(before[k], after[k]) for k in weights)  # lr 0: the weights it started from
    doubled = json.loads(second.with_suffix(".json").read_text())["training"]
    assert doubled["train_samples"] == 2 * info["train_samples"]  # the two datasets joined
    with pytest.raises(ValueError, match="leave preset and model_overrides"):
        TrainConfig(data="d", out="o", preset="tiny", init_weights=str(first))


def test_the_sensor_augmentation_quantises_and_drops_pixels_of_the_images_it_draws(rig_data):
    depth, vertices = open_dataset(rig_data).arrays()
    config = TrainConfig(data="d", out="o", cutout_prob=0.0, sensor_prob=1.0)
    seen, _ = augment(depth.copy(), vertices, config, np.random.default_rng(0), vertices[0], 0.0)
    assert (seen == 0).any(axis=(1, 2)).all()  # holes and lost edge pixels
    valid = seen[seen > 0]
    np.testing.assert_allclose(valid * 1000, np.round(valid * 1000), atol=1e-3)  # 1 mm steps
    untouched, _ = augment(depth.copy(), vertices, TrainConfig(data="d", out="o", cutout_prob=0.0),
                           np.random.default_rng(0), vertices[0], 0.0)
    assert np.array_equal(untouched, depth)
