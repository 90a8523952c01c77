"""Estimator checkpoints: safetensors weights plus a JSON config beside them.

``NAME.safetensors`` holds the float32 weights (and BatchNorm statistics); ``NAME.json`` holds::

    {"format": "clothlift-estimator", "format_version": 1,
     "model": {ModelConfig fields: arch, grid_n, cloth_side, cloth_z0, image size, depth_mean, ...},
     "weights": "NAME.safetensors", "weights_sha256": "...", "num_parameters": ...,
     "training": {data, sample counts, epochs, wall time, machine, train config, val metrics}}

(``"model"`` is the whole `ModelConfig`; the architecture is its ``arch``. In ``training.train_config``,
checkpoints written before the rename name the architecture ``"model"``: `read_checkpoint_config` returns it
as ``"arch"``.)

Loading checks the format, the config, the weights' checksum, names and shapes, and, when the caller
says what it needs, the template size, cloth size and image size, raising `CheckpointError` with what
does not match and how to fix it.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from clothlift.core.camera import CameraModel
from clothlift.core.files import file_sha256, read_versioned_json, write_json_atomic
from clothlift.core.grid import SIDE_RANGE
from estimator.network.archs import with_arch_key
from estimator.network.config import ModelConfig
from estimator.network.model import EstimatorModel, build_model, count_parameters

FORMAT = "clothlift-estimator"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, from another version, or does not fit the data or environment."""


AS_GENERATED, CANONICAL = "as_generated", "canonical"
"""Vertex labellings a checkpoint can predict in (its JSON's ``training.labels``): the dataset's own order,
or relabelled by the grid symmetry closest to the flat template (`clothlift.core.grid.canonical_labels`)."""


def label_convention(doc: dict[str, Any]) -> str:
    """The vertex labelling of a checkpoint's predictions: `AS_GENERATED` (also for older checkpoints) or
    `CANONICAL`."""
    return doc.get("training", {}).get("labels", AS_GENERATED)


def checkpoint_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(weights, json)`` paths of a checkpoint given either file or their common stem."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".safetensors", ".json") else path
    return stem.with_name(stem.name + ".safetensors"), stem.with_name(stem.name + ".json")


def save_checkpoint(path: str | os.PathLike, model: EstimatorModel, training: dict[str, Any] | None = None
                    ) -> Path:
    """Write ``model`` as ``<stem>.safetensors`` and ``<stem>.json``, each atomically; return the weights path."""
    weights, meta = checkpoint_paths(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}
    tmp = weights.with_name(weights.name + ".tmp")
    save_file(state, str(tmp), metadata={"format": FORMAT, "model": json.dumps(model.config.to_dict())})
    os.chmod(tmp, 0o644)  # safetensors writes 0600
    os.replace(tmp, weights)
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "model": model.config.to_dict(),
           "weights": weights.name, "weights_sha256": file_sha256(weights),
           "num_parameters": count_parameters(model), "training": training or {}}
    write_json_atomic(meta, doc)
    return weights


def read_checkpoint_config(path: str | os.PathLike) -> tuple[ModelConfig, dict[str, Any]]:
    """The `ModelConfig` and the whole JSON document of a checkpoint, without loading its weights."""
    weights, meta = checkpoint_paths(path)
    doc = read_versioned_json(meta, what="clothlift estimator checkpoint", version=FORMAT_VERSION,
                              error=CheckpointError, fmt=FORMAT,
                              missing=f"checkpoint config {meta} not found; a checkpoint is a pair "
                              f"{weights.name} + {meta.name} written by `clothlift train`")
    try:
        config = ModelConfig.from_dict(doc["model"])
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{meta}: invalid 'model' config: {err}") from err
    training = doc.get("training")
    if isinstance(training, dict) and isinstance(training.get("train_config"), dict):
        training["train_config"] = with_arch_key(training["train_config"])  # saved before "model" became "arch"
    return config, doc


def check_compatible(config: ModelConfig, *, grid_n: int | None = None,
                     image_size: tuple[int, int] | None = None, cloth_side: float | None = None,
                     cloth_z0: float | None = None, source: str = "the checkpoint",
                     target: str = "the data") -> None:
    """Raise `CheckpointError` listing every way ``config`` does not fit what the caller needs."""
    problems = []
    if grid_n is not None and int(grid_n) != config.grid_n:
        problems.append(f"{source} estimates a {config.grid_n}x{config.grid_n} template "
                        f"(V={config.grid_n ** 2}) but {target} uses {grid_n}x{grid_n} (V={int(grid_n) ** 2})")
    if image_size is not None and tuple(int(s) for s in image_size) != config.image_size:
        h, w = config.image_size
        problems.append(f"{source} takes {h}x{w} depth images but {target} has "
                        f"{image_size[0]}x{image_size[1]}")
    any_side = (config.framing == "cloth" and cloth_side is not None
                and SIDE_RANGE[0] - 1e-6 <= cloth_side <= SIDE_RANGE[1] + 1e-6)
    if cloth_side is not None and not any_side and not math.isclose(cloth_side, config.cloth_side, abs_tol=1e-6):
        problems.append(f"{source} was trained on a {config.cloth_side} m cloth but {target} has a "
                        f"{cloth_side} m cloth (framing 'cloth' checkpoints read sides of {SIDE_RANGE[0]:g} to "
                        f"{SIDE_RANGE[1]:g} m)")
    if cloth_z0 is not None and not math.isclose(cloth_z0, config.cloth_z0, abs_tol=1e-6):
        problems.append(f"{source} has its flat template at z0={config.cloth_z0} m (cloth radius) but "
                        f"{target} has {cloth_z0} m")
    if problems:
        raise CheckpointError("; ".join(problems) + ". Use a checkpoint trained on matching data "
                              "(`clothlift train --data DIR` on data generated with the same grid, cloth "
                              "and camera), or generate data / configure the environment to match it.")


def check_camera(doc: dict[str, Any], camera: CameraModel | None, source: str = "the checkpoint",
                 target: str = "the data") -> None:
    """Raise `CheckpointError` if the camera a checkpoint was trained with (``doc["training"]["camera"]``, a
    `CameraModel.to_dict`) sees the scene differently from ``camera``: depth from another height or field of
    view puts the cloth at other pixels and depths, and the estimate would be silently wrong. Checkpoints that
    record no camera, or a ``camera`` of None, pass."""
    trained = (doc.get("training") or {}).get("camera")
    if trained is None or camera is None:
        return
    differs = CameraModel.from_dict(trained).view_differences(camera)
    if differs:
        raise CheckpointError(f"{source} was trained on depth from another camera than {target} "
                              f"({', '.join(differs)}): retrain it on data from this camera, or set the "
                              "camera (cloth_env.sim.config.CameraConfig) to the one it was trained with")


def check_fits(config: ModelConfig, doc: dict[str, Any], *, grid_n: int | None = None,
               image_size: tuple[int, int] | None = None, cloth_side: float | None = None,
               camera: CameraModel | None = None, source: str = "the checkpoint", target: str = "the data") -> None:
    """`check_compatible` and `check_camera` together: whether a checkpoint (its config and JSON document)
    fits the data or environment it is about to be used on."""
    check_compatible(config, grid_n=grid_n, image_size=image_size, cloth_side=cloth_side, source=source,
                     target=target)
    check_camera(doc, camera, source=source, target=target)


def load_checkpoint(path: str | os.PathLike, *, grid_n: int | None = None,
                    image_size: tuple[int, int] | None = None, cloth_side: float | None = None,
                    cloth_z0: float | None = None) -> tuple[EstimatorModel, dict[str, Any]]:
    """Load a checkpoint onto the CPU in eval mode, verified, and checked against what the caller needs.

    Args:
        path: ``<stem>.safetensors``, ``<stem>.json`` or ``<stem>``.
        grid_n, image_size, cloth_side, cloth_z0: when given, must match the checkpoint's config.

    Returns:
        The model and the checkpoint's JSON document.
    """
    config, doc = read_checkpoint_config(path)
    weights, meta = checkpoint_paths(path)
    check_compatible(config, grid_n=grid_n, image_size=image_size, cloth_side=cloth_side,
                     cloth_z0=cloth_z0, source=f"checkpoint {meta}")
    if not weights.is_file():
        raise CheckpointError(f"checkpoint weights {weights} not found (its config {meta} is there); copy "
                              "both files together")
    if doc.get("weights_sha256") and file_sha256(weights) != doc["weights_sha256"]:
        raise CheckpointError(f"{weights} does not match the checksum in {meta}: the two files come from "
                              "different saves or the weights are corrupt; copy the matching pair")
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError) as err:
        raise CheckpointError(f"{weights} is not a readable safetensors file ({err})") from err
    model = build_model(config)
    expected = model.state_dict()
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    wrong = [f"{k}: {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in expected.items()
             if k in state and state[k].shape != v.shape]
    if missing or unexpected or wrong:
        raise CheckpointError(f"{weights} does not fit the architecture in {meta}: missing {missing[:5]}, "
                              f"unexpected {unexpected[:5]}, wrong shapes {wrong[:5]}; the checkpoint was written by "
                              "another clothlift version or its two files come from different runs: retrain it")
    with torch.no_grad():
        model.load_state_dict(state, strict=True)
    model.eval()
    return model, doc
