"""`EstimatorAdapter`: the environments' view of a `ClothStateEstimator` checkpoint.

The checkpoint's config is read and checked against the environment when the adapter is built (so a
mismatched checkpoint fails at ``gymnasium.make``), and its weights are loaded on the first prediction
(so environments in other observation modes, and processes that never predict, never load torch weights).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, cast

import numpy as np

from clothlift.core.camera import CameraModel


class EstimatorAdapter:
    """Depth image -> estimated cloth vertices for one environment.

    Args:
        checkpoint: ``<stem>.safetensors`` / ``.json`` / ``<stem>`` of an estimator checkpoint; None for the
            GAT checkpoint shipped in ``assets/`` (`ClothStateEstimator.default`).
        grid_n: the environment's vertices per cloth side.
        image_size: the environment's depth image ``(H, W)``.
        cloth_side: the environment's cloth side (m).
        torch_threads: torch intra-op threads, set when the weights load (process-wide); None keeps
            torch's setting. One thread per environment process is fastest on a shared CPU.
        camera: the environment's `clothlift.core.camera.CameraModel`, checked against the
            camera the checkpoint was trained with (when it records one).
        fit: fit each estimate to its depth image (`estimator.inference.depth_fit`), as `predict` does by default.

    Raises:
        FileNotFoundError: the default checkpoint is not shipped yet.
        estimator.network.checkpoint.CheckpointError: the checkpoint does not fit the environment (says how).
    """

    def __init__(self, checkpoint: str | os.PathLike | None, grid_n: int, image_size: tuple[int, int],
                 cloth_side: float, torch_threads: int | None = 1, camera: CameraModel | None = None,
                 fit: bool = True):
        from estimator.inference.state_estimator import DEFAULT_CHECKPOINT
        from estimator.network.checkpoint import check_fits, checkpoint_paths, read_checkpoint_config

        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        weights, meta = checkpoint_paths(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint)
        if checkpoint is None and not (weights.is_file() and meta.is_file()):
            raise FileNotFoundError(
                f"obs_mode='mesh_estimated' needs an estimator checkpoint, and the shipped one ({weights} + "
                f"{meta.name}) is missing: pass checkpoint='PATH.safetensors' (from `clothlift train`), or use "
                "obs_mode='mesh_true' or 'depth'")
        config, doc = read_checkpoint_config(weights)
        check_fits(config, doc, grid_n=grid_n, image_size=image_size, cloth_side=cloth_side, camera=camera,
                   source=f"estimator checkpoint {meta}", target="the environment")
        self.weights, self.camera = weights, camera
        self.grid_n, self.cloth_side = grid_n, cloth_side
        self.image_size = cast("tuple[int, int]", tuple(image_size))
        self.torch_threads, self.fit = torch_threads, fit
        self._estimator: Any = None

    @property
    def estimator(self) -> Any:
        """The loaded `estimator.inference.state_estimator.ClothStateEstimator` (loads it on first use)."""
        if self._estimator is None:
            import torch

            from estimator.inference.state_estimator import ClothStateEstimator

            if self.torch_threads is not None:
                torch.set_num_threads(self.torch_threads)
            if self.checkpoint is None:
                self._estimator = ClothStateEstimator.default()
            else:
                self._estimator = ClothStateEstimator.from_checkpoint(self.weights, grid_n=self.grid_n,
                                                                       image_size=self.image_size)
        return self._estimator

    def predict(self, depth: np.ndarray, cloth_side: float | None = None) -> np.ndarray:
        """``(H, W)`` float32 metres -> ``(V, 3)`` float32 metres (world frame, row-major grid order), for a
        cloth of ``cloth_side`` (m; None: the environment's at construction)."""
        side = self.cloth_side if cloth_side is None else cloth_side
        depth = np.ascontiguousarray(depth, dtype=np.float32)
        return np.asarray(self.estimator.predict(depth, table="nominal", cloth_side=side, fit=self.fit)[0])

    def track(self, depth: np.ndarray, previous: np.ndarray | None, motion: Any, cloth_side: float | None = None
              ) -> Any:
        """`ClothStateEstimator.track` of ``(H, W)`` float32 metres after ``motion`` (an
        `estimator.inference.tracking.Motion`, world frame) from ``previous`` ``(V, 3)`` metres (None: the
        first image), for a cloth of ``cloth_side`` (m; None: the environment's): a
        `estimator.inference.state_estimator.Track`."""
        side = self.cloth_side if cloth_side is None else cloth_side
        depth = np.ascontiguousarray(depth, dtype=np.float32)
        return self.estimator.track(depth, previous, motion, cloth_side=side, fit=self.fit)

    def __repr__(self) -> str:
        return f"EstimatorAdapter({self.weights}, loaded={self._estimator is not None})"
