"""Training: the L1 loss of eq. 3.9, Adam with the thesis' step schedule, cutout, resumable runs.

`train` is the loop; `estimator.training.run_dir` holds what a run writes (checkpoints, metrics, the
resume state). Runs repeat exactly: the initial weights come from ``torch.manual_seed(seed)``, and each
epoch's shuffle and augmentation from ``np.random.default_rng([seed, epoch])``, so resuming after the last
completed epoch gives the same weights as a run that was never interrupted.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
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
from estimator.network.archs import ARCHS, DEFAULT_ARCH
from estimator.network.checkpoint import AS_GENERATED, CANONICAL, load_checkpoint
from estimator.network.config import ModelConfig, preset_config
from estimator.network.model import EstimatorModel, build_model
from estimator.training.data import TrainSplit, as_read, read_split
from estimator.training.losses import MeshLoss
from estimator.training.run_dir import RunDir, run_checkpoint

__all__ = ["TrainConfig", "lr_at", "model_config_for", "run_checkpoint", "train"]

RESUME_FREE = ("resume", "progress", "tensorboard", "threads")
"""Options that may differ between an interrupted run and its resumption."""


@dataclass(frozen=True)
class TrainConfig:
    """Options of one training run (`clothlift train` parses its flags into this).

    ``model=`` is accepted for ``arch=`` (its name before the rename, deprecated for one release), and so is the
    ``"model"`` key of a run saved before it (`estimator.network.archs.with_arch_key`).
    """

    data: str | tuple[str, ...]
    """Dataset directory written by `clothlift generate` or `clothlift render`, or several, trained on together
    (their splits joined; grid, cloth template and image size must agree)."""
    out: str
    """Run directory for checkpoints, metrics and the resume state."""
    arch: str = DEFAULT_ARCH
    """The architecture, one of `estimator.network.archs.ARCHS` (the GAT or the MLP baseline): `ModelConfig.arch`."""
    preset: str = "default"
    """Model preset (`estimator.network.config.PRESETS`): ``"default"``, ``"thesis"`` or ``"tiny"``."""
    model_overrides: dict[str, Any] = field(default_factory=dict)
    """`ModelConfig` fields to change from the preset (grid, cloth and image size always come from the data)."""
    epochs: int = 20
    """Passes over the training split."""
    batch_size: int = 8
    """Samples per Adam step."""
    lr: float = 1e-4
    """Adam learning rate for the first part of the run."""
    lr_final: float = 1e-5
    """Learning rate for the last ``lr_drop_fraction`` of the epochs."""
    lr_drop_fraction: float = 0.5
    """Share of the epochs (at the end) trained with ``lr_final``; the thesis drops for the last half."""
    seed: int = 0
    """Seeds the initial weights, the shuffles and the cutout."""
    cutout_prob: float = 0.5
    """Probability that a training image gets cutout; 0 disables cutout."""
    cutout_count: int = 2
    """Maximum rectangles per image (each image draws 1 to this many)."""
    cutout_size: tuple[float, float] = (0.1, 0.3)
    """Range of a rectangle's side, as a fraction of the image side."""
    canonical_labels: bool = False
    """Relabel every training and validation target by the grid symmetry closest to the flat template
    (`clothlift.core.grid.canonical_labels`); the checkpoint records it as ``training.labels``."""
    rotate_prob: float = 0.0
    """Probability that a training sample is turned by 1 to 3 random quarter turns about the camera axis,
    image and vertices together (`estimator.dataset.rotation`; WenbWa/TRTM trains with 90-degree turns); 0: off.
    Needs a square image from a camera straight above the world origin."""
    occluder_prob: float = 0.0
    """Probability that a training image gets an arm reaching in over the cloth, a nearer occluder covering
    5 to 30 % of the cloth's image area (`estimator.dataset.occlusion`, shape ``"arm"``); 0: off."""
    missing_prob: float = 0.0
    """Probability that a training image loses up to 5 % of its pixels (0: missing), half at depth edges,
    then filled as `predict` fills them (`estimator.inference.depth_input`); 0: off."""
    depth_noise_std: float = 0.0
    """Largest standard deviation (m) of Gaussian pixel noise added to each training image after cutout
    (`estimator.dataset.noise`; each image draws its own from [0, this]); 0: off. A real depth camera at the
    default 1.4 m has a few mm."""
    resample_loss_weight: float = 0.0
    """For a GAT with ``pixel_resample_every = k``: the L1 loss of the meshes decoded where its nodes
    re-sample the image (after updates k, 2k, ...), times this, is added to the final mesh's; 0: the final
    mesh only (eq. 3.9)."""
    symmetric_loss: bool = False
    """Score each sample against the truth relabelled by the grid symmetry under which the prediction is
    closest (`estimator.training.losses`); every loss term uses that labelling."""
    edge_loss_weight: float = 0.0
    """Weight of the prediction's mean ``|edge length / rest - 1|`` (a cloth neither stretches nor shrinks)."""
    keypoint_loss_weight: float = 0.0
    """Weight of the L1 of the 9 keypoints (corners, edge midpoints, centre), TRTM's keypoint term."""
    sensor_prob: float = 0.0
    """Probability that a training image is seen by the default depth sensor first (`clothlift.core.sensor.
    SensorModel`: noise growing with the square of the distance, 1 mm steps, lost and flying pixels at depth
    edges, holes), before the other augmentations; 0: off."""
    hold_out_bending: tuple[float, float] | None = None
    """Leave out of training and validation every sample whose bending rigidity (N m) lies in this range
    (inclusive), a band kept for testing only; None: keep all."""
    init_weights: str | None = None
    """Start from this checkpoint's architecture and weights (fine-tuning; ``preset`` and ``model_overrides``
    must be left at their defaults); None: fresh weights from ``seed``."""
    max_train_samples: int | None = None
    """Use only the first this many training samples of each dataset (quick runs); None: all."""
    max_val_samples: int | None = None
    """Validate on only the first this many validation samples; None: all."""
    bf16: bool = False
    """Run forward passes under bfloat16 autocast: faster training on CPUs with AMX/AVX512-BF16, slower on CPUs
    without them (`clothlift.core.machine.cpu_has_native_bf16`; docs/experiments.md measures both)."""
    device: str = "cpu"
    """Torch device to train on (``"cpu"`` or ``"cuda"``)."""
    threads: int | None = None
    """CPU threads for torch (None: torch's default, all cores). Use 1 when another process is busy on a
    2-core machine: torch's thread pool slows down many times over when a core is taken."""
    resume: bool = False
    """Continue the run in ``out`` from its last completed epoch."""
    progress: bool = True
    """Show a progress bar and one summary line per epoch (stderr)."""
    tensorboard: bool = True
    """Also log to ``out/tensorboard`` when TensorBoard is installed."""

    def __post_init__(self) -> None:
        if self.arch not in ARCHS:
            raise ValueError(f"arch must be one of {ARCHS}, got {self.arch!r}")
        if self.epochs < 1 or self.batch_size < 2:
            raise ValueError(f"need epochs >= 1 and batch_size >= 2 (BatchNorm), got {self.epochs}, "
                             f"{self.batch_size}")
        if not isinstance(self.data, str):
            object.__setattr__(self, "data", tuple(str(d) for d in self.data))
            if not self.data:
                raise ValueError("data must name at least one dataset directory")
        if self.hold_out_bending is not None:
            low, high = (float(v) for v in self.hold_out_bending)
            if not 0 <= low <= high:
                raise ValueError(f"hold_out_bending must be (low, high) N m with 0 <= low <= high, got "
                                 f"{self.hold_out_bending}")
            object.__setattr__(self, "hold_out_bending", (low, high))
        if self.init_weights is not None and (self.preset != "default" or self.model_overrides):
            raise ValueError("init_weights takes the checkpoint's architecture: leave preset and model_overrides "
                             "at their defaults")
        for name in ("rotate_prob", "occluder_prob", "missing_prob", "sensor_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.depth_noise_std < 0:
            raise ValueError(f"depth_noise_std must be >= 0 metres, got {self.depth_noise_std}")
        for name in ("resample_loss_weight", "edge_loss_weight", "keypoint_loss_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.cutout_prob <= 1 or self.cutout_count < 1:
            raise ValueError("cutout_prob must lie in [0, 1] and cutout_count be >= 1")
        lo, hi = self.cutout_size
        if not 0 < lo <= hi <= 1:
            raise ValueError(f"cutout_size must be (min, max) with 0 < min <= max <= 1, got {self.cutout_size}")
        object.__setattr__(self, "cutout_size", (float(lo), float(hi)))

    @property
    def model(self) -> str:
        """Deprecated name of `arch` (for one release)."""
        warnings.warn("TrainConfig.model is deprecated; use TrainConfig.arch", DeprecationWarning, stacklevel=2)
        return self.arch

    @property
    def data_dirs(self) -> tuple[str, ...]:
        """The dataset directories, one or several."""
        return (self.data,) if isinstance(self.data, str) else self.data

    def to_dict(self) -> dict[str, Any]:
        """The options as JSON-ready values, with ``data``, ``out`` and ``init_weights`` made absolute."""
        d = dataclasses.asdict(self)
        d["cutout_size"] = list(self.cutout_size)
        absolute = [str(Path(p).resolve()) for p in self.data_dirs]
        d["data"] = absolute[0] if isinstance(self.data, str) else absolute
        d["out"] = str(Path(self.out).resolve())
        if self.hold_out_bending is not None:
            d["hold_out_bending"] = list(self.hold_out_bending)
        if self.init_weights is not None:
            d["init_weights"] = str(Path(self.init_weights).resolve())
        return d


def _accept_model_keyword(init: Callable[..., None]) -> Callable[..., None]:
    """``TrainConfig.__init__`` that also takes ``model=``, the deprecated name of ``arch=``."""
    @functools.wraps(init)
    def __init__(self: TrainConfig, *args: Any, **kwargs: Any) -> None:
        if "model" in kwargs:
            if "arch" in kwargs:
                raise TypeError("TrainConfig got arch= and model=, its deprecated name; pass arch= only")
            warnings.warn("TrainConfig(model=...) is deprecated; use TrainConfig(arch=...)", DeprecationWarning,
                          stacklevel=2)
            kwargs["arch"] = kwargs.pop("model")
        init(self, *args, **kwargs)
    return __init__


TrainConfig.__init__ = _accept_model_keyword(TrainConfig.__init__)  # type: ignore[method-assign]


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


def _validate(model: EstimatorModel, data: TrainSplit, device: str) -> dict[str, float]:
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
        scores = _validate(model, val, config.device)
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
