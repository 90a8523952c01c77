"""Speed of the estimator: batch-1 latency and batched throughput of every architecture (the GAT and the MLP
baseline, `estimator.network.archs.ARCHS`), at the default and thesis sizes.

Models are freshly initialised (speed does not depend on the weights) and timed in eval mode under
``torch.inference_mode`` with torch's default thread count; the figure reported is the median of the
repeats after warm-up, the batch-1 calls of all models of a preset taking turns (`time_models`). Keys are
``{arch}_{preset}[_cuda]_batch1_ms``, ``..._batch1_hz`` and ``..._batch{B}_samples_per_s``, plus
``gat_default_batch1_hz`` (the shipped GAT: the number the real-time claim is about),
``gat_global_default_*`` (the GAT with the thesis' node input, the image feature only),
``gat_camera_default_*`` (the GAT on the whole camera image instead of the cloth-centred height map) and
``{default}_over_{arch}_{preset}_batch1_latency_ratio`` for every other arch, e.g.
``gat_over_mlp_default_batch1_latency_ratio`` (a ratio from one run, comparable across CPUs). The shipped
checkpoint's `ClothStateEstimator.predict` at batch 1 and one torch thread, without the fit to the depth, with
it, as by default, as by default with the mean of eight turns of the world and a tracking step (`time_predict`):
``predict_{plain,fit,default,symmetries8,track}_batch1_ms`` / ``_hz``, ``predict_fit_over_plain_batch1_latency_ratio``,
``predict_symmetries8_over_default_batch1_latency_ratio`` and ``predict_track_over_default_batch1_latency_ratio``.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
import torch

from clothlift.core.machine import machine_info
from estimator.network.archs import ARCHS, DEFAULT_ARCH
from estimator.network.config import preset_config
from estimator.network.model import build_model, count_parameters

ABLATIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "gat_global": ("gat", {"pixel_features": 0}),  # the thesis' node input: the image feature only
    "gat_camera": ("gat", {"framing": "camera"}),  # the whole camera image, not the cloth-centred height map
}
"""Variants of the shipped GAT, timed at the default preset only: name -> (arch, model config overrides)."""
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {**{arch: (arch, {}) for arch in ARCHS}, **ABLATIONS}
"""Timed models: every architecture as its preset builds it, then `ABLATIONS`: name -> (arch, overrides)."""


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def time_models(variants: dict[str, tuple[str, dict[str, Any]]], preset: str, device: str, repeats: int,
                batch: int, warmup: int = 3) -> dict[str, dict[str, float]]:
    """Batch-1 latency and batch-``batch`` throughput of freshly built models on ``device``: ``{name: figures}``.

    The batch-1 runs of all models take turns (one call each, ``repeats`` rounds, the median reported), so
    that a CPU whose speed drifts during the benchmark (turbo, a neighbour's load) moves them all alike and
    their ratios hold; the batched runs (a fifth as many) follow one model at a time.
    """
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    calls, result = {}, {}
    for name, (arch, overrides) in variants.items():
        torch.manual_seed(0)
        model = build_model(preset_config(preset, arch, **overrides)).to(device).eval()
        h, w = model.config.image_size

        def call(b: int, model=model, h=h, w=w):
            x = 1.3 + 0.1 * torch.rand(b, h, w, device=device)  # 0 to 0.1 m above the table: all cloth

            def fn() -> None:
                with torch.inference_mode():
                    model(x)
                sync()
            return fn
        calls[name] = (call(1), call(batch))
        result[name] = {"parameters": count_parameters(model), "weights_mb": count_parameters(model) * 4 / 2**20}
    for one, _ in calls.values():
        for _ in range(warmup):
            one()
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, (one, _) in calls.items():
            times[name].append(_seconds(one))
    for name, (_, many) in calls.items():
        many()
        t_many = sorted(_seconds(many) for _ in range(max(2, repeats // 5)))[max(2, repeats // 5) // 2]
        t_one = sorted(times[name])[repeats // 2]
        result[name].update({"batch1_ms": t_one * 1e3, "batch1_hz": 1.0 / t_one,
                             f"batch{batch}_samples_per_s": batch / t_many})
    return result


def heap_depth(camera: Any, seed: int = 0) -> np.ndarray:
    """``(H, W)`` float32 m: ``camera``'s view of a table at z = 0 with a wavy 0.35 m heap up to 8 cm high on it
    (a stand-in for a crumpled cloth, for timing)."""
    rng = np.random.default_rng(seed)
    points = camera.backproject(np.full(camera.image_size, float(camera.position[2]), dtype=np.float32))
    x, y = points[:, 0], points[:, 1]
    inside = (np.abs(x) < 0.175) & (np.abs(y) < 0.175)
    phase = rng.uniform(0, 2 * np.pi, 2)
    height = np.where(inside, 0.04 + 0.04 * np.sin(18 * x + phase[0]) * np.cos(14 * y + phase[1]), 0.0)
    return (float(camera.position[2]) - np.clip(height, 0.0, None)).reshape(camera.image_size).astype(np.float32)


def time_predict(repeats: int = 50) -> dict[str, float]:
    """Batch-1 ``ClothStateEstimator.predict`` of the shipped GAT on `heap_depth`, without the fit to the depth
    (``fit=False``, the nominal table), with it, as by default (the fitted table and the fit) and so with
    ``symmetries=8``, and a `ClothStateEstimator.track` step (the heap's estimate carried 10 cm by one gripper and
    fitted, beside the image's own estimate), the calls taking turns (one torch thread):
    ``predict_{plain,fit,default,symmetries8,track}_batch1_ms`` / ``_hz`` and the ratios ``predict_fit_over_plain``,
    ``predict_symmetries8_over_default`` and ``predict_track_over_default`` ``_batch1_latency_ratio``."""
    from estimator.inference.state_estimator import ClothStateEstimator
    from estimator.inference.tracking import Motion

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        est = ClothStateEstimator.default()
        depth = heap_depth(est.camera)
        previous = np.asarray(est.predict(depth, table="nominal"))[0]
        motion = Motion(previous[:1, :2], previous[:1, :2] + np.array([[0.1, 0.0]]))
        calls = {"plain": lambda: est.predict(depth, table="nominal", fit=False),
                 "fit": lambda: est.predict(depth, table="nominal"), "default": lambda: est.predict(depth),
                 "symmetries8": lambda: est.predict(depth, symmetries=8),
                 "track": lambda: est.track(depth, previous, motion)}
        for call in calls.values():
            call()
        times: dict[str, list[float]] = {name: [] for name in calls}
        for _ in range(repeats):
            for name, call in calls.items():
                times[name].append(_seconds(call))
    finally:
        torch.set_num_threads(threads)
    out: dict[str, float] = {}
    for name, values in times.items():
        median = float(np.median(values))
        out[f"predict_{name}_batch1_ms"], out[f"predict_{name}_batch1_hz"] = median * 1e3, 1.0 / median
    out["predict_fit_over_plain_batch1_latency_ratio"] = out["predict_fit_batch1_ms"] / out["predict_plain_batch1_ms"]
    out["predict_symmetries8_over_default_batch1_latency_ratio"] = (out["predict_symmetries8_batch1_ms"]
                                                                    / out["predict_default_batch1_ms"])
    out["predict_track_over_default_batch1_latency_ratio"] = (out["predict_track_batch1_ms"]
                                                              / out["predict_default_batch1_ms"])
    return out


def bench_estimator(repeats: int = 50, thesis_repeats: int = 5, batch: int = 32, thesis_batch: int = 8,
                    thesis: bool = True, cuda: bool | None = None) -> dict[str, Any]:
    """Time every architecture at the default and thesis presets (`ABLATIONS` at the default only).

    Args:
        repeats: timed batch-1 runs at the default preset (batched runs use a fifth as many).
        thesis_repeats: the same at the thesis preset (51x51, ResNet-34 full width, 1080x1080 depth
            downsampled to 256x256).
        batch: batch size of the default preset's throughput figure.
        thesis_batch: batch size of the thesis preset's throughput figure.
        thesis: also time the thesis preset.
        cuda: also time on the GPU; None: when CUDA is available.

    Returns:
        A flat dict of floats plus ``machine`` (CPU, threads, torch version).
    """
    cuda = torch.cuda.is_available() if cuda is None else cuda
    result: dict[str, Any] = {"machine": machine_info("cuda" if cuda else "cpu"),
                              "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    result.update(time_predict(repeats))
    runs = [("default", repeats, batch)] + ([("thesis", thesis_repeats, thesis_batch)] if thesis else [])
    devices = ["cpu"] + (["cuda"] if cuda else [])
    for device in devices:
        for preset, reps, b in runs:
            variants = {name: v for name, v in VARIANTS.items() if preset == "default" or name not in ABLATIONS}
            timed = time_models(variants, preset, device, reps, b, 3 if preset == "default" else 1)
            for name, figures in timed.items():
                tag = f"{name}_{preset}" + ("_cuda" if device == "cuda" else "")
                for key, value in figures.items():
                    result[f"{tag}_{key}"] = value
        suffix = "_cuda" if device == "cuda" else ""
        for preset, _, _ in runs:  # within one run, so comparable across machines
            ms = {arch: result[f"{arch}_{preset}{suffix}_batch1_ms"] for arch in ARCHS}
            for other in (arch for arch in ARCHS if arch != DEFAULT_ARCH):
                key = f"{DEFAULT_ARCH}_over_{other}_{preset}{suffix}_batch1_latency_ratio"
                result[key] = ms[DEFAULT_ARCH] / ms[other]
    return result
