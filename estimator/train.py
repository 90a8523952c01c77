"""Training: the L1 loss of eq. 3.9, Adam with the thesis' step schedule, cutout, resumable runs.

A run directory holds::

    train_config.json        the TrainConfig of the run
    last.safetensors/.json   the checkpoint after the latest epoch
    best.safetensors/.json   the checkpoint with the lowest validation l1 so far
    train_state.pt           weights, Adam state, epoch, history: what `resume=True` continues from
    metrics.csv              one row per epoch (train l1, val l1 / mve_cm / mve_sym_cm, lr, seconds)
    tensorboard/             the same scalars, when TensorBoard is installed

Runs repeat exactly: the initial weights come from ``torch.manual_seed(seed)``, and each epoch's shuffle and
cutout from ``np.random.default_rng([seed, epoch])``, so resuming after the last completed epoch gives the
same weights as a run that was never interrupted.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import platform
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

from estimator.checkpoint import AS_GENERATED, CANONICAL, checkpoint_paths, save_checkpoint
from estimator.dataset import ClothDataset, DatasetError, open_dataset
from estimator.inference import predict_batched
from estimator.metrics import l1_loss, summary
from estimator.model import PRESETS, EstimatorModel, ModelConfig, build_model, preset_config
from estimator.noise import depth_noise
from estimator.occlusion import cutout
from estimator.projection import normalized_projection
from estimator.rotation import check_rotatable, rotate_quarter_turns
from estimator.template import canonical_labels

STATE_NAME, CONFIG_NAME, METRICS_NAME = "train_state.pt", "train_config.json", "metrics.csv"
METRIC_COLUMNS = ("epoch", "lr", "train_l1", "val_l1", "val_mve_cm", "val_mve_sym_cm", "epoch_seconds",
                  "train_seconds_per_sample")
# fields that may differ between an interrupted run and its resumption
RESUME_FREE = ("resume", "progress", "tensorboard", "threads")


@dataclass(frozen=True)
class TrainConfig:
    """Options of one training run (`clothlift train` parses its flags into this)."""

    data: str
    """Dataset directory written by `clothlift generate`."""
    out: str
    """Run directory for checkpoints, metrics and the resume state."""
    model: str = "gat"
    """``"gat"`` or ``"mlp"`` (the baseline)."""
    preset: str = "default"
    """Model preset (`estimator.model.PRESETS`): ``"default"``, ``"thesis"`` or ``"tiny"``."""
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
    (`estimator.template.canonical_labels`); the checkpoint records it as ``training.labels``."""
    rotate_prob: float = 0.0
    """Probability that a training sample is turned by 1 to 3 random quarter turns about the camera axis,
    image and vertices together (`estimator.rotation`; WenbWa/TRTM trains with 90-degree turns); 0: off.
    Needs a square image from a camera straight above the world origin."""
    depth_noise_std: float = 0.0
    """Largest standard deviation (m) of Gaussian pixel noise added to each training image after cutout
    (`estimator.noise`; each image draws its own from [0, this]); 0: off. A real depth camera at the
    default 1.4 m has a few mm."""
    resample_loss_weight: float = 0.0
    """For a GAT with ``pixel_resample_every = k``: the L1 loss of the meshes decoded where its nodes
    re-sample the image (after updates k, 2k, ...), times this, is added to the final mesh's; 0: the final
    mesh only (eq. 3.9)."""
    max_train_samples: int | None = None
    """Use only the first this many training samples (quick runs); None: all."""
    max_val_samples: int | None = None
    """Validate on only the first this many validation samples; None: all."""
    bf16: bool = False
    """Run forward passes under bfloat16 autocast (about 1.5x faster training on CPUs with AMX/AVX512-BF16, slower
    on CPUs without them: see `cpu_has_native_bf16`)."""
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
        if self.model not in ("gat", "mlp"):
            raise ValueError(f"model must be 'gat' or 'mlp', got {self.model!r}")
        if self.epochs < 1 or self.batch_size < 2:
            raise ValueError(f"need epochs >= 1 and batch_size >= 2 (BatchNorm), got {self.epochs}, "
                             f"{self.batch_size}")
        if not 0 <= self.rotate_prob <= 1:
            raise ValueError(f"rotate_prob must lie in [0, 1], got {self.rotate_prob}")
        if self.depth_noise_std < 0:
            raise ValueError(f"depth_noise_std must be >= 0 metres, got {self.depth_noise_std}")
        if self.resample_loss_weight < 0:
            raise ValueError(f"resample_loss_weight must be >= 0, got {self.resample_loss_weight}")
        if not 0 <= self.cutout_prob <= 1 or self.cutout_count < 1:
            raise ValueError("cutout_prob must lie in [0, 1] and cutout_count be >= 1")
        lo, hi = self.cutout_size
        if not 0 < lo <= hi <= 1:
            raise ValueError(f"cutout_size must be (min, max) with 0 < min <= max <= 1, got {self.cutout_size}")
        object.__setattr__(self, "cutout_size", (float(lo), float(hi)))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["cutout_size"] = list(self.cutout_size)
        d["data"], d["out"] = str(Path(self.data).resolve()), str(Path(self.out).resolve())
        return d


def lr_at(config: TrainConfig, epoch: int) -> float:
    """Learning rate of 0-based ``epoch``: ``lr``, then ``lr_final`` for the last ``lr_drop_fraction``."""
    drop = config.epochs - int(config.epochs * config.lr_drop_fraction)
    return config.lr if epoch < drop else config.lr_final


def _arrays(dataset: ClothDataset, limit: int | None) -> tuple[np.ndarray, np.ndarray]:
    if limit is not None:
        dataset.indices = dataset.indices[:limit]
    if len(dataset) == 0:
        return np.zeros((0, 1, 1), np.float32), np.zeros((0, 1, 3), np.float32)
    return dataset.arrays()


def model_config_for(config: TrainConfig, manifest: dict[str, Any], depth: np.ndarray) -> ModelConfig:
    """The preset's model config with template, image size and depth normalisation taken from the data."""
    data_fields = {"grid_n": int(manifest["grid_n"]), "cloth_side": float(manifest.get("cloth_side", 0.5)),
                   "cloth_z0": float(manifest.get("cloth_radius", 0.0)),
                   "image_height": int(depth.shape[1]), "image_width": int(depth.shape[2]),
                   "depth_mean": float(depth.mean(dtype=np.float64)),
                   "depth_std": float(max(depth.std(dtype=np.float64), 1e-6))}
    clash = {k: v for k, v in config.model_overrides.items() if k in data_fields and v != data_fields[k]}
    if clash:
        raise ValueError(f"model_overrides {clash} contradict the data ({ {k: data_fields[k] for k in clash} }); "
                         "grid, cloth, image size and depth normalisation come from the dataset")
    fields = {**config.model_overrides, **data_fields}
    if fields.get("pixel_features", PRESETS[config.preset].get("pixel_features", 0)) and \
            fields.get("pixel_projection") is None:
        if manifest.get("camera") is None:
            raise ValueError(f"pixel_features needs the dataset's camera, but {config.data}'s manifest records none")
        fields["pixel_projection"] = tuple(normalized_projection(manifest["camera"]).ravel())
    return preset_config(config.preset, config.model, **fields)


def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AMX or AVX512-BF16). Without either, oneDNN emulates it
    and bfloat16 autocast is slower than float32: on an AVX512 Xeon without them (2026-12-16) a batch-8
    training step of the shipped GAT took 2.6 s under autocast against 1.5 s in float32."""
    caps = torch.cpu.get_capabilities() if hasattr(torch.cpu, "get_capabilities") else {}
    return bool(caps.get("amx_bf16") or caps.get("avx512_bf16"))


def machine_info(device: str) -> dict[str, Any]:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    info = {"cpu": cpu, "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__, "python": sys.version.split()[0], "device": device}
    if device.startswith("cuda") and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(device)
    else:
        info["cpu_native_bf16"] = cpu_has_native_bf16()
    return info


def _data_fingerprint(manifest: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(manifest["shards"], sort_keys=True).encode()).hexdigest()[:16]


def _atomic_torch_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _write_metrics(path: Path, history: list[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=METRIC_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(history)
    os.replace(tmp, path)


def _tensorboard(out: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(out / "tensorboard"))


def _train_epoch(model: EstimatorModel, optimizer: torch.optim.Optimizer, depth: np.ndarray,
                 vertices: np.ndarray, config: TrainConfig, epoch: int) -> float:
    template = model.template.vertices
    rng = np.random.default_rng([config.seed, epoch])
    order = rng.permutation(len(depth))
    batches = [order[i:i + config.batch_size] for i in range(0, len(order), config.batch_size)]
    if len(batches) > 1 and len(batches[-1]) < 2:  # BatchNorm cannot train on one sample
        batches.pop()
    model.train()
    every = model.config.pixel_resample_every if model.config.pixel_features else 0
    looked = config.resample_loss_weight > 0 and every > 0 and every < model.config.message_steps
    total, count = 0.0, 0
    bar = tqdm(batches, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not config.progress,
               leave=False, file=sys.stderr)
    for idx in bar:
        x, target = depth[idx], vertices[idx]  # fancy indexing copies: augmentation never touches the dataset
        if config.rotate_prob > 0:
            turns = rng.integers(1, 4, len(idx)) * (rng.random(len(idx)) < config.rotate_prob)
            x, target = rotate_quarter_turns(x, target, turns)
            if config.canonical_labels:  # a turned cloth is relabelled like any other target
                target = canonical_labels(target, template)
        if config.cutout_prob > 0:
            cutout(x, rng, config.cutout_prob, config.cutout_count, config.cutout_size, model.fill_value)
        if config.depth_noise_std > 0:
            depth_noise(x, rng, config.depth_noise_std)
        x = torch.from_numpy(x).to(config.device)
        y = torch.from_numpy(np.ascontiguousarray(target)).to(config.device)
        with torch.autocast(torch.device(config.device).type, dtype=torch.bfloat16, enabled=config.bf16):
            pred = model(x, all_steps=looked)  # (L + 1, B, V, 3) with the re-sampling loss, else (B, V, 3)
        final = l1_loss(pred[-1].float() if looked else pred.float(), y)
        loss = final
        if looked:  # the meshes the nodes re-sample at: after updates k, 2k, ... (< L)
            loss = loss + config.resample_loss_weight * torch.stack(
                [l1_loss(p.float(), y) for p in pred[every:-1:every]]).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        total += final.item() * len(idx)
        count += len(idx)
        bar.set_postfix(l1=f"{total / count:.4f}")
    return total / max(count, 1)


def _load_state(config: TrainConfig, state_path: Path, fingerprint: str, model: EstimatorModel,
                optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    state = torch.load(state_path, map_location="cpu", weights_only=True)
    saved = json.loads(state["train_config"])
    now = json.loads(json.dumps(config.to_dict()))  # tuples -> lists, as saved
    # an option added after the run started counts as its default there
    defaults = json.loads(json.dumps({f.name: f.default for f in dataclasses.fields(TrainConfig)
                                      if f.default is not dataclasses.MISSING}))
    diff = sorted(k for k in now if k not in RESUME_FREE and saved.get(k, defaults.get(k)) != now[k])
    if diff:
        raise ValueError(f"cannot resume {config.out}: options {diff} differ from the interrupted run "
                         f"({ {k: saved.get(k) for k in diff} }); rerun with the same options, or use a new --out")
    if state["data_fingerprint"] != fingerprint:
        raise ValueError(f"cannot resume {config.out}: the dataset {config.data} changed since the run started "
                         "(shard list or checksums differ); use a new --out")
    model.load_state_dict(state["model"])
    optimizer.load_state_dict(state["optimizer"])
    torch.set_rng_state(state["torch_rng"])
    return state


def train(config: TrainConfig, on_epoch_end: Callable[[int, dict[str, Any]], None] | None = None) -> Path:
    """Train an estimator and return the path of its best checkpoint's weights.

    Args:
        config: the run's options.
        on_epoch_end: called as ``on_epoch_end(epoch, metrics_row)`` after each epoch is saved (an exception
            raised there stops the run, which ``resume=True`` then continues).

    Returns:
        ``out/best.safetensors`` (lowest validation l1), or ``out/last.safetensors`` without a val split.
    """
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    if config.bf16 and torch.device(config.device).type == "cpu" and not cpu_has_native_bf16():
        warnings.warn("bf16 is on, but this CPU has neither AMX nor AVX512-BF16: bfloat16 autocast is emulated "
                      "here and trains slower than float32 (about 1.8x on an AVX512 Xeon); drop --bf16 on this "
                      "machine", RuntimeWarning, stacklevel=2)
    out = Path(config.out)
    state_path = out / STATE_NAME
    if state_path.exists() and not config.resume:
        raise FileExistsError(f"{out} already holds a training run ({state_path.name}); pass --resume to "
                              "continue it, or choose another --out")
    train_set = open_dataset(config.data, "train")
    manifest = train_set.manifest
    depth, vertices = _arrays(train_set, config.max_train_samples)
    if len(depth) < 2:
        raise DatasetError(f"the train split of {config.data} has {len(depth)} samples; generate more")
    if vertices.shape[1] != int(manifest["grid_n"]) ** 2:
        raise DatasetError(f"{config.data}: vertices have V={vertices.shape[1]} but grid_n={manifest['grid_n']}")
    if config.rotate_prob > 0:
        check_rotatable(manifest.get("camera"))
    val_depth, val_vertices = _arrays(open_dataset(config.data, "val"), config.max_val_samples)
    model_config = model_config_for(config, manifest, depth)
    torch.manual_seed(config.seed)
    model = build_model(model_config).to(config.device)
    if config.canonical_labels:
        vertices = canonical_labels(vertices, model.template.vertices)
        if len(val_vertices):
            val_vertices = canonical_labels(val_vertices, model.template.vertices)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    start, history, best_val, wall = 0, [], math.inf, 0.0
    fingerprint = _data_fingerprint(manifest)
    if config.resume and state_path.exists():
        state = _load_state(config, state_path, fingerprint, model, optimizer)
        start, history, best_val, wall = state["epoch"], state["history"], state["best_val_l1"], state["wall_s"]
    out.mkdir(parents=True, exist_ok=True)
    (out / CONFIG_NAME).write_text(json.dumps(config.to_dict(), indent=1))
    writer = _tensorboard(out) if config.tensorboard else None
    for epoch in range(start, config.epochs):
        t0 = time.perf_counter()
        lr = lr_at(config, epoch)
        for group in optimizer.param_groups:
            group["lr"] = lr
        train_l1 = _train_epoch(model, optimizer, depth, vertices, config, epoch)
        train_s = time.perf_counter() - t0
        val = (summary(predict_batched(model, val_depth, device=config.device), val_vertices, surface=False)
               if len(val_depth) else {"l1": math.nan, "mve_cm": math.nan, "mve_sym_cm": math.nan})
        wall += time.perf_counter() - t0
        row = {"epoch": epoch + 1, "lr": lr, "train_l1": train_l1, "val_l1": val["l1"], "val_mve_cm": val["mve_cm"],
               "val_mve_sym_cm": val["mve_sym_cm"], "epoch_seconds": time.perf_counter() - t0,
               "train_seconds_per_sample": train_s / len(depth)}
        history.append(row)
        info = {"data": str(Path(config.data).resolve()), "dataset_seed": manifest.get("seed"),
                "camera": manifest.get("camera"),
                "labels": CANONICAL if config.canonical_labels else AS_GENERATED,
                "train_samples": len(depth), "val_samples": len(val_depth), "epoch": epoch + 1,
                "epochs": config.epochs, "wall_time_s": wall, "machine": machine_info(config.device),
                "train_config": config.to_dict(), "val": val, "train_l1_augmented": train_l1}
        save_checkpoint(out / "last", model, info)
        if len(val_depth) and val["l1"] < best_val:
            best_val = val["l1"]
            save_checkpoint(out / "best", model, info)
        _atomic_torch_save({"epoch": epoch + 1, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                            "best_val_l1": best_val, "history": history, "wall_s": wall,
                            "torch_rng": torch.get_rng_state(), "data_fingerprint": fingerprint,
                            "train_config": json.dumps(config.to_dict())}, state_path)
        _write_metrics(out / METRICS_NAME, history)
        if writer is not None:
            for key in METRIC_COLUMNS[1:]:
                writer.add_scalar(key, row[key], epoch + 1)
            writer.flush()
        if config.progress:
            tqdm.write(f"epoch {epoch + 1}/{config.epochs} lr {lr:.0e} train_l1 {train_l1:.4f} m  val_l1 "
                       f"{val['l1']:.4f} m  val_mve {val['mve_cm']:.2f} cm  ({row['epoch_seconds']:.0f} s)",
                       file=sys.stderr)
        if on_epoch_end is not None:
            on_epoch_end(epoch, row)
    if writer is not None:
        writer.close()
    return run_checkpoint(out)


def run_checkpoint(out: str | os.PathLike) -> Path:
    """The weights a training run in ``out`` stands for: ``best.safetensors`` (lowest validation l1), or
    ``last.safetensors`` when the data has no val split."""
    best = checkpoint_paths(Path(out) / "best")[0]
    return best if best.exists() else checkpoint_paths(Path(out) / "last")[0]
