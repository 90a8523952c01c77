"""Training: the L1 loss of eq. 3.9, Adam with the thesis' step schedule, cutout, resumable runs.

`train` is the loop; `estimator.training.run_dir` holds what a run writes (checkpoints, metrics, the
resume state). Runs repeat exactly: the initial weights come from ``torch.manual_seed(seed)``, and each
epoch's shuffle and augmentation from ``np.random.default_rng([seed, epoch])``, so resuming after the last
completed epoch gives the same weights as a run that was never interrupted.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from clothlift.core import machine
from clothlift.core.camera import CameraModel
from clothlift.core.grid import canonical_labels
from clothlift.core.sensor import SensorModel
from clothlift.core.storage import DatasetError, camera_of, open_dataset, read_manifest
from estimator.dataset.noise import depth_noise
from estimator.dataset.occlusion import cutout, drop_pixels, occlude
from estimator.dataset.rotation import check_rotatable, rotate_quarter_turns
from estimator.evaluation.metrics import l1_loss, summary
from estimator.inference.depth_input import fill_missing
from estimator.network.checkpoint import AS_GENERATED, CANONICAL, load_checkpoint
from estimator.network.config import ModelConfig, preset_config
from estimator.network.model import EstimatorModel, build_model
from estimator.training.config import RESUME_FREE, TrainConfig
from estimator.training.data import TrainSplit, as_read, read_split
from estimator.training.losses import MeshLoss
from estimator.training.run_dir import RunDir, run_checkpoint

__all__ = ["TrainConfig", "lr_at", "model_config_for", "run_checkpoint", "train"]

def lr_at(config: TrainConfig, epoch: int) -> float:
    """Learning rate of 0-based ``epoch``: ``lr``, then ``lr_final`` for the last ``lr_drop_fraction``."""
    drop = config.epochs - int(config.epochs * config.lr_drop_fraction)
    return config.lr if epoch < drop else config.lr_final


def model_config_for(config: TrainConfig, manifest: dict[str, Any], depth: np.ndarray) -> ModelConfig:
    """The preset's model config with template, image size, depth normalisation and (for pixel-aligned
    features) the camera projection taken from the data."""
    data_fields = {"grid_n": int(manifest["grid_n"]), "cloth_side": float(manifest.get("cloth_side", 0.5)),
                   "cloth_z0": float(manifest.get("cloth_radius", 0.0)),
                   "image_height": int(depth.shape[1]), "image_width": int(depth.shape[2]),
                   "depth_mean": float(depth.mean(dtype=np.float64)),
                   "depth_std": float(max(depth.std(dtype=np.float64), 1e-6))}
    clash = {k: v for k, v in config.model_overrides.items() if k in data_fields and v != data_fields[k]}
    if clash:
        raise ValueError(f"model_overrides {clash} contradict the data ({ {k: data_fields[k] for k in clash} }); "
                         "grid, cloth, image size and depth normalisation come from the dataset")
    model_config = preset_config(config.preset, config.arch, **config.model_overrides, **data_fields)
    if model_config.needs_projection and "pixel_projection" not in config.model_overrides:
        camera = camera_of(manifest)
        if camera is None:
            raise ValueError(f"pixel_features and framing 'cloth' need the dataset's camera, but {config.data}'s "
                             "manifest records none")
        model_config = model_config.replace(pixel_projection=tuple(camera.normalized_projection().ravel()))
    return model_config


def augment(depth: np.ndarray, vertices: np.ndarray, config: TrainConfig, rng: np.random.Generator,
            template: np.ndarray, fill: float) -> tuple[np.ndarray, np.ndarray]:
    """One training batch's augmentation: quarter turns, the depth sensor, arm occluders, cutout, missing
    pixels, then depth noise (each when enabled; missing pixels are left 0 for the caller to fill).

    Args:
        depth: ``(B, H, W)`` float32 metres, a copy (modified in place).
        vertices: ``(B, V, 3)`` float32 metres.
        config: the run's options (which augmentations, how strong).
        rng: this epoch's generator.
        template: ``(V, 3)`` flat template, for relabelling turned targets canonically.
        fill: depth in metres that cutout writes (the model's normalisation mean).
    """
    if config.rotate_prob > 0:
        turns = rng.integers(1, 4, len(depth)) * (rng.random(len(depth)) < config.rotate_prob)
        depth, vertices = rotate_quarter_turns(depth, vertices, turns)
        if config.canonical_labels:  # a turned cloth is relabelled like any other target
            vertices = canonical_labels(vertices, template)
    if config.sensor_prob > 0:  # drawn only when used, as below
        sensor = SensorModel()
        for i in np.flatnonzero(rng.random(len(depth)) < config.sensor_prob):
            depth[i] = sensor.apply(depth[i], rng)
    # drawn only when used, so that runs without these augmentations keep the random stream they had
    seed = int(rng.integers(2 ** 31)) if config.occluder_prob > 0 or config.missing_prob > 0 else 0
    if config.occluder_prob > 0:
        for i in np.flatnonzero(rng.random(len(depth)) < config.occluder_prob):
            depth[i] = occlude(depth[i:i + 1], rng.uniform(0.05, 0.3), "arm", fill, seed=seed + int(i))[0][0]
    if config.cutout_prob > 0:
        cutout(depth, rng, config.cutout_prob, config.cutout_count, config.cutout_size, fill)
    if config.missing_prob > 0:
        for i in np.flatnonzero(rng.random(len(depth)) < config.missing_prob):
            depth[i] = drop_pixels(depth[i:i + 1], rng.uniform(0.0, 0.05), seed=seed + int(i))[0]
    if config.depth_noise_std > 0:
        depth_noise(depth, rng, config.depth_noise_std)
    return depth, vertices


def _train_epoch(model: EstimatorModel, optimizer: torch.optim.Optimizer, data: TrainSplit, config: TrainConfig,
                 epoch: int) -> float:
    """One pass over the training split; returns the mean L1 (m, in the model's world) of the final mesh."""
    rng = np.random.default_rng([config.seed, epoch])
    order = rng.permutation(len(data))
    batches = [order[i:i + config.batch_size] for i in range(0, len(order), config.batch_size)]
    if len(batches) > 1 and len(batches[-1]) < 2:  # BatchNorm cannot train on one sample
        batches.pop()
    model.train()
    every = model.config.pixel_resample_every if model.config.pixel_features else 0
    looked = config.resample_loss_weight > 0 and 0 < every < model.config.message_steps
    criterion = MeshLoss(model.template, config.symmetric_loss, config.edge_loss_weight, config.keypoint_loss_weight)
    total, count = 0.0, 0
    bar = tqdm(batches, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not config.progress,
               leave=False, file=sys.stderr)
    for idx in bar:
        # fancy indexing copies: augmentation never touches the dataset
        images, target = augment(data.depth[idx], data.vertices[idx], config, rng, model.template.vertices,
                                 model.fill_value)
        images, target, seen = data.scaled(idx, images, target)
        x = fill_missing(torch.from_numpy(images).to(config.device))
        y = torch.from_numpy(np.ascontiguousarray(target)).to(config.device)
        projection = None if seen is None else torch.from_numpy(seen).to(config.device)
        with torch.autocast(torch.device(config.device).type, dtype=torch.bfloat16, enabled=config.bf16):
            # (L + 1, B, V, 3) with the re-sampling loss, else (B, V, 3)
            pred = model(x, all_steps=looked, projection=projection)
        mesh = pred[-1].float() if looked else pred.float()
        labelled = criterion.labelled(mesh, y)
        loss, final = criterion(mesh, labelled)
        if looked:  # the meshes the nodes re-sample at: after updates k, 2k, ... (< L)
            loss = loss + config.resample_loss_weight * torch.stack(
                [l1_loss(p.float(), labelled) for p in pred[every:-1:every]]).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        total += final.item() * len(idx)
        count += len(idx)
        bar.set_postfix(l1=f"{total / count:.4f}")
    return total / max(count, 1)


def _validate(model: EstimatorModel, data: TrainSplit) -> dict[str, float]:
    """l1 (m), mve_cm and mve_sym_cm of the validation split, in the model's world."""
    if not len(data):
        return {"l1": math.nan, "mve_cm": math.nan, "mve_sym_cm": math.nan}
    depth, vertices, projections = data.scaled(np.arange(len(data)), data.depth, data.vertices)
    return summary(model.meshes(depth, projections=projections), vertices, surface=False)


def train(config: TrainConfig, on_epoch_end: Callable[[int, dict[str, Any]], None] | None = None) -> Path:
    """Train an estimator and return the path of its best checkpoint's weights.

    Args:
        config: the run's options.
        on_epoch_end: called as ``on_epoch_end(epoch, metrics_row)`` after each epoch is saved (an exception
            raised there stops the run, which ``resume=True`` then continues).

    Returns:
        ``out/best.safetensors`` (lowest validation l1; mve_sym with the symmetric loss), or
        ``out/last.safetensors`` without a val split.
    """
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    if config.bf16 and torch.device(config.device).type == "cpu" and not machine.cpu_has_native_bf16():
        warnings.warn("bf16 is on, but this CPU has neither AMX nor AVX512-BF16: bfloat16 autocast is emulated "
                      "here and trains slower than float32 (about 1.8x on an AVX512 Xeon); drop --bf16 on this "
                      "machine", RuntimeWarning, stacklevel=2)
    run = RunDir(Path(config.out))
    run.check_new_or_resuming(config.resume)
    directories = config.data_dirs
    manifest = open_dataset(directories[0], "train").manifest
    raw = read_split(directories, "train", config.max_train_samples, config.hold_out_bending)
    if len(raw.depth) < 2:
        raise DatasetError(f"the train split of {', '.join(directories)} has {len(raw.depth)} samples (after "
                           f"{raw.held_out} held out); generate more")
    if raw.vertices.shape[1] != int(manifest["grid_n"]) ** 2:
        raise DatasetError(f"{directories[0]}: vertices have V={raw.vertices.shape[1]} but "
                           f"grid_n={manifest['grid_n']}")
    raw_val = read_split(directories, "val", config.max_val_samples, config.hold_out_bending)
    torch.manual_seed(config.seed)
    if config.init_weights is not None:
        model, init_doc = load_checkpoint(config.init_weights, grid_n=int(manifest["grid_n"]),
                                          image_size=tuple(raw.depth.shape[1:]))
        model = model.to(config.device)
        camera = init_doc.get("training", {}).get("camera") or manifest.get("camera")
    else:
        model = build_model(model_config_for(config, manifest, raw.depth)).to(config.device)
        camera = manifest.get("camera")
    nominal = None if camera is None else CameraModel.from_dict(camera)
    data = as_read(raw, model.config.cloth_side, nominal)
    val = as_read(raw_val, model.config.cloth_side, nominal)
    if config.rotate_prob > 0:
        if data.projections is not None:
            raise ValueError("rotate_prob turns images about the training camera's axis, but this data has views of "
                             "their own camera, table or side (already turned as rendered): leave rotate_prob at 0")
        check_rotatable(camera_of(manifest))
    if config.canonical_labels:
        data = dataclasses.replace(data, vertices=canonical_labels(data.vertices, model.template.vertices))
        if len(val):
            val = dataclasses.replace(val, vertices=canonical_labels(val.vertices, model.template.vertices))
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    shards = manifest if len(directories) == 1 else {"shards": [read_manifest(Path(d))["shards"] for d in directories]}
    progress = run.start(config.to_dict(), shards, model, optimizer, resume=config.resume,
                         free=RESUME_FREE, defaults=_defaults(), tensorboard=config.tensorboard)
    provenance = {"data": config.to_dict()["data"], "dataset_seed": manifest.get("seed"),
                  "camera": camera, "labels": CANONICAL if config.canonical_labels else AS_GENERATED,
                  "train_samples": len(data), "val_samples": len(val), "held_out_samples": data.held_out + val.held_out,
                  "epochs": config.epochs, "machine": machine.machine_info(config.device),
                  "train_config": config.to_dict()}
    for epoch in range(progress.epoch, config.epochs):
        t0 = time.perf_counter()
        lr = lr_at(config, epoch)
        for group in optimizer.param_groups:
            group["lr"] = lr
        train_l1 = _train_epoch(model, optimizer, data, config, epoch)
        train_s = time.perf_counter() - t0
        scores = _validate(model, val)
        seconds = time.perf_counter() - t0
        row = {"epoch": epoch + 1, "lr": lr, "train_l1": train_l1, "val_l1": scores["l1"],
               "val_mve_cm": scores["mve_cm"], "val_mve_sym_cm": scores["mve_sym_cm"], "epoch_seconds": seconds,
               "train_seconds_per_sample": train_s / len(data)}
        # a symmetric loss lets the mesh take any grid labelling, which the as-generated l1 would count as error
        run.end_epoch(progress, row, model, optimizer, seconds, has_val=len(val) > 0,
                      info={**provenance, "epoch": epoch + 1, "val": scores, "train_l1_augmented": train_l1},
                      best_key="val_mve_sym_cm" if config.symmetric_loss else "val_l1")
        if config.progress:
            tqdm.write(f"epoch {epoch + 1}/{config.epochs} lr {lr:.0e} train_l1 {train_l1:.4f} m  val_l1 "
                       f"{scores['l1']:.4f} m  val_mve {scores['mve_cm']:.2f} cm  ({seconds:.0f} s)", file=sys.stderr)
        if on_epoch_end is not None:
            on_epoch_end(epoch, row)
    run.close()
    return run_checkpoint(config.out)


def _defaults() -> dict[str, Any]:
    """The options' defaults (an option added after a run started counts as its default there)."""
    return {f.name: f.default for f in dataclasses.fields(TrainConfig) if f.default is not dataclasses.MISSING}
