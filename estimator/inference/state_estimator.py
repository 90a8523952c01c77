"""`ClothStateEstimator`: a trained checkpoint as a depth image -> cloth mesh function."""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np
import torch

from clothlift.core.camera import FLAT_TABLE, CameraModel
from clothlift.core.grid import canonical_labels
from clothlift.core.table import TableFitError, camera_in_table_frame, fit_table_plane
from estimator.inference.depth_fit import DepthFitConfig, RefineConfig, fit_to_depth, refine_to_depth
from estimator.inference.depth_input import check_depth, fill_missing
from estimator.inference.sizes import size_factor
from estimator.inference.symmetries import check_count, mean_of_turns, turned_projections
from estimator.inference.tracking import Motion, carry
from estimator.network.checkpoint import CANONICAL, check_fits, checkpoint_paths, label_convention, load_checkpoint
from estimator.network.config import ModelConfig
from estimator.network.model import EstimatorModel

TableSpec = str | np.ndarray
"""The ``table=`` of `ClothStateEstimator.predict`: ``"nominal"``, ``"fit"`` or a plane ``(4,)`` / ``(B, 4)``."""
TABLE_MODES = ("auto", "nominal", "fit")
READ_TABLES = TABLE_MODES[1:]
"""The two tables an image is read on (``"auto"`` picks one of them): what evaluation compares."""
FitOption = bool | DepthFitConfig | RefineConfig
"""The ``fit=`` of `ClothStateEstimator.predict`: True (the fast fit's defaults), its `DepthFitConfig`, a
`RefineConfig` (the gradient-descent refinement) or False (the network's mesh alone)."""

KEEP_CARRIED_PCT = 5.0
"""`ClothStateEstimator.track` keeps the carried mesh while its silhouette error is at most this many percentage
points above the image's own estimate's."""


@dataclass(frozen=True)
class Track:
    """One step of `ClothStateEstimator.track`.

    Attributes:
        vertices: ``(V, 3)`` float32 metres, the estimate (row-major grid order, the table at z = 0).
        source: ``"carried"`` (the previous estimate carried through the motion and fitted to the image) or
            ``"image"`` (the image's own estimate: no previous one, or the track was lost).
        silhouette_pct: the estimate's silhouette error against the image (%, `silhouette_errors`).
        image_silhouette_pct: that of the image's own estimate.
    """

    vertices: np.ndarray
    source: str
    silhouette_pct: float
    image_silhouette_pct: float


DEFAULT_CHECKPOINT = Path(str(files("clothlift.assets") / "estimator_gat.safetensors"))
"""The shipped GAT checkpoint (the repository's ``assets/``, installed as ``clothlift.assets``)."""


def _is_nominal(table: TableSpec) -> bool:
    return isinstance(table, str) and table == "nominal"


class ClothStateEstimator:
    """Estimates the full 3D cloth mesh from one depth image.

    Build it with `from_checkpoint` or `default`, move it with `.to(device)`, and call `predict`.

    Args:
        model: a trained `EstimatorModel` (put in eval mode).
        info: the checkpoint's JSON document (training provenance), if any.

    Example::

        est = ClothStateEstimator.default()
        vertices = est.predict(depth)          # (H, W) float32 metres -> (1, V, 3) float32 metres
    """

    def __init__(self, model: EstimatorModel, info: dict[str, Any] | None = None):
        self.model = model.eval()
        self.info = info or {}
        camera = self.info.get("training", {}).get("camera")
        self._camera = None if camera is None else CameraModel.from_dict(camera)  # parsed once, read every predict

    @property
    def labels(self) -> str:
        """The vertex labelling of the predictions: ``"as_generated"`` (the simulator's order) or
        ``"canonical"`` (relabelled by the grid symmetry closest to the flat template; the centre vertex
        is the same in both)."""
        return label_convention(self.info)

    def in_labelling(self, vertices: np.ndarray) -> np.ndarray:
        """Ground-truth ``(N, V, 3)`` metres (simulator order) relabelled the way this model predicts."""
        if self.labels == CANONICAL:
            return canonical_labels(vertices, self.model.template.vertices)
        return vertices

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, *, grid_n: int | None = None,
                        image_size: tuple[int, int] | None = None) -> ClothStateEstimator:
        """Load ``<stem>.safetensors`` + ``<stem>.json``; when given, ``grid_n`` and ``image_size`` must match."""
        model, doc = load_checkpoint(path, grid_n=grid_n, image_size=image_size)
        return cls(model, doc)

    @classmethod
    def default(cls) -> ClothStateEstimator:
        """The GAT checkpoint shipped in the repository's ``assets/`` directory."""
        weights, meta = checkpoint_paths(DEFAULT_CHECKPOINT)
        if not weights.is_file() or not meta.is_file():
            raise FileNotFoundError(f"the shipped estimator checkpoint {weights} (+ {meta.name}) is missing; "
                                    "train one with `clothlift train --data DIR --out runs/gat` and copy its "
                                    f"best.safetensors and best.json to {weights} and {meta}")
        return cls.from_checkpoint(weights)

    @property
    def config(self) -> ModelConfig:
        return self.model.config

    @property
    def grid_n(self) -> int:
        """Vertices per side of the estimated mesh; ``V = grid_n ** 2``."""
        return self.config.grid_n

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` of the depth images `predict` accepts."""
        return self.config.image_size

    @property
    def fill_value(self) -> float:
        """Depth in metres to write into occluded pixels (the training cutout fill)."""
        return self.model.fill_value

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def to(self, device: str | torch.device) -> ClothStateEstimator:
        """Move the model to ``device`` (``"cpu"``, ``"cuda"``, ...); returns self."""
        self.model.to(device)
        return self

    @property
    def camera(self) -> CameraModel | None:
        """The camera the checkpoint was trained on (None when it records none)."""
        return self._camera

    def check_fits(self, grid_n: int | None = None, image_size: tuple[int, int] | None = None,
                   cloth_side: float | None = None, camera: CameraModel | None = None,
                   target: str = "the environment") -> None:
        """Raise `estimator.network.checkpoint.CheckpointError` if this checkpoint does not fit ``target``
        (template, image size, cloth size, camera)."""
        check_fits(self.config, self.info, grid_n=grid_n, image_size=image_size, cloth_side=cloth_side,
                   camera=camera, source="the estimator checkpoint", target=target)

    def _as_batch(self, depth: np.ndarray | torch.Tensor, camera: CameraModel | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Check ``depth`` against the depth-input contract (`estimator.inference.depth_input`) and return it
        as a ``(B, H, W)`` float32 tensor on the model's device, missing pixels filled, with the projection of
        ``camera`` for the model (None for the training camera)."""
        if not isinstance(depth, (np.ndarray, torch.Tensor)):
            raise TypeError(f"depth must be a numpy array or torch tensor, got {type(depth).__name__}")
        is_f32 = depth.dtype == np.float32 if isinstance(depth, np.ndarray) else depth.dtype == torch.float32
        if not is_f32:
            raise ValueError(f"depth must be float32 metres, got dtype {depth.dtype}; convert it with "
                             "depth.astype(np.float32) (numpy) or depth.float() (torch)")
        projection, expected_depth = None, self.config.depth_mean
        if camera is not None:
            if self.config.framing != "cloth":
                raise ValueError("this checkpoint reads depth from its training camera only (framing 'camera'); "
                                 "leave camera= out, or use a checkpoint trained with framing 'cloth'")
            matrix = camera.normalized_projection()
            projection = torch.tensor(matrix, dtype=torch.float32, device=self.device)
            expected_depth = float(matrix[2, 3])  # the depth of the table's centre in that camera
        h, w = self.image_size if camera is None else camera.image_size
        if depth.ndim not in (2, 3) or tuple(depth.shape[-2:]) != (h, w):
            raise ValueError(f"depth must have shape ({h}, {w}) or (B, {h}, {w}) for this "
                             f"{'camera' if camera is not None else 'checkpoint'}, got {tuple(depth.shape)}; render "
                             f"at {w}x{h} or pass the camera it comes from (camera=, framing 'cloth' checkpoints)")
        x = torch.as_tensor(depth)
        x = (x.unsqueeze(0) if x.ndim == 2 else x).to(self.device)
        camera = camera or self.camera
        check_depth(x, expected_depth, *((camera.znear, camera.zfar) if camera else (None, None)))
        return fill_missing(x), projection

    def table_planes(self, depth: np.ndarray | torch.Tensor, camera: CameraModel | None = None,
                     table: TableSpec = "fit", mask: np.ndarray | None = None) -> np.ndarray:
        """The table plane of each image, ``(B, 4)`` float64 ``(nx, ny, nz, d)`` (points with n . x = d, n the unit
        normal towards the camera) in the frame ``camera``'s pose is given in.

        Args:
            depth: ``(H, W)`` or ``(B, H, W)`` metres (0, NaN: missing).
            camera: the camera of ``depth``; None: the checkpoint's training camera.
            table: ``"fit"`` (`clothlift.core.table.fit_table_plane` on each image), ``"nominal"`` (z = 0 of the
                camera's frame) or a plane ``(4,)`` (every image) or ``(B, 4)`` (one an image).
            mask: ``(H, W)`` or ``(B, H, W)`` bool, the pixels that may be table (``"fit"`` only); default all.

        Raises:
            TableFitError: ``"fit"`` with too little table in an image (fewer than
                `clothlift.core.table.MIN_TABLE_PIXELS` valid pixels on one plane).
            ValueError: a plane that is not ``(4,)`` / ``(B, 4)`` with a unit normal towards the camera.
        """
        images = np.asarray(depth.detach().cpu() if isinstance(depth, torch.Tensor) else depth, dtype=np.float64)
        images = images[None] if images.ndim == 2 else images
        if isinstance(table, str) and table not in TABLE_MODES:
            raise ValueError(f"table must be one of {TABLE_MODES} or a plane (nx, ny, nz, d), got {table!r}")
        if _is_nominal(table):
            return np.tile(np.asarray(FLAT_TABLE), (len(images), 1))
        camera = self._camera_for_table(camera)
        if isinstance(table, str):
            masks = None if mask is None else np.broadcast_to(np.asarray(mask, dtype=bool), images.shape)
            fitted = []
            for i, image in enumerate(images):
                try:
                    fitted.append(fit_table_plane(np.nan_to_num(image, nan=0.0), camera,
                                                  None if masks is None else masks[i]))
                except TableFitError as err:
                    raise TableFitError(f"image {i}: {err}; or give the table: table='nominal' (the top of the "
                                        "table at z = 0 of the camera's frame) or table=(nx, ny, nz, d)") from err
            return np.stack(fitted)
        planes = np.asarray(table, dtype=np.float64)
        planes = np.tile(planes, (len(images), 1)) if planes.shape == (4,) else planes
        if planes.shape != (len(images), 4) or not np.isfinite(planes).all():
            raise ValueError(f"a table plane must be (4,) or ({len(images)}, 4) finite (nx, ny, nz, d), got shape "
                             f"{np.shape(table)}")
        norms = np.linalg.norm(planes[:, :3], axis=1)
        if not np.allclose(norms, 1.0, atol=1e-3):
            raise ValueError(f"a table plane's normal (nx, ny, nz) must be a unit vector, got lengths {norms}")
        if ((planes[:, :3] @ np.asarray(camera.position) - planes[:, 3]) <= 0).any():
            raise ValueError("the camera is not above the table plane: the normal must point towards the camera "
                             "(fit_table_plane returns it so)")
        return planes

    def _camera_for_table(self, camera: CameraModel | None) -> CameraModel:
        """The camera whose depth is read in a table's frame (checks that this checkpoint can)."""
        if self.config.framing != "cloth":
            raise ValueError("this checkpoint reads depth from its training camera only (framing 'camera'), so not in "
                             "a table's frame: use table='nominal', or a checkpoint trained with framing 'cloth'")
        camera = camera or self.camera
        if camera is None:
            raise ValueError("this checkpoint records no training camera: pass the camera the depth comes from "
                             "(camera=) to read it in the table's frame")
        return camera

    def _auto_is_nominal(self, camera: CameraModel | None) -> bool:
        """Whether ``table="auto"`` reads the nominal table without looking at the image."""
        return self.config.framing != "cloth" or (camera or self.camera) is None

    def _auto_table(self, depth: np.ndarray | torch.Tensor, camera: CameraModel | None) -> TableSpec:
        """``table="auto"``: the fitted planes ``(B, 4)``, or ``"nominal"`` (see `predict`)."""
        if self._auto_is_nominal(camera):
            return "nominal"
        try:
            return self.table_planes(depth, camera, "fit")
        except TableFitError as err:
            warnings.warn(f"{err}; reading the table at z = 0 of the camera's frame", stacklevel=3)
            return "nominal"

    def _cameras(self, depth: np.ndarray | torch.Tensor, camera: CameraModel | None, table: TableSpec
                 ) -> list[CameraModel]:
        """The camera each image is read with in the table's frame (``table`` other than ``"nominal"``)."""
        camera = self._camera_for_table(camera)
        return [camera_in_table_frame(camera, plane) for plane in self.table_planes(depth, camera, table)]

    def predict(self, depth: np.ndarray | torch.Tensor, camera: CameraModel | None = None, *,
                table: TableSpec = "auto", cloth_side: float | None = None, fit: FitOption = True,
                symmetries: int = 1, batch_size: int = 64, all_steps: bool = False) -> np.ndarray | torch.Tensor:
        """Estimate the cloth's vertices.

        Args:
            depth: ``(H, W)`` or ``(B, H, W)`` float32 metres along the optical axis, from the camera the
                checkpoint was trained on. Pixels that are 0 or NaN are missing (what a real depth camera
                reports where it sees nothing) and are filled from their nearest valid neighbours first.
            camera: the camera ``depth`` comes from, when it is not the training camera (intrinsics, pose,
                image size): only for checkpoints trained with framing ``"cloth"``, which read a metric
                window on the cloth from any camera that sees it at a density like the training camera's.
            table: where the table is. ``"auto"`` (the default): ``"fit"`` for a framing ``"cloth"`` checkpoint
                whose camera is known, falling back to ``"nominal"`` with a warning when an image shows too little
                table; ``"nominal"`` otherwise. ``"nominal"``: the plane z = 0 of the frame the camera's pose is
                given in. ``"fit"``: fitted to each image's own pixels (`clothlift.core.table.fit_table_plane`), for a
                rig that knows its table only roughly (a few millimetres off doubles the error). A plane
                ``(4,)`` or ``(B, 4)`` ``(nx, ny, nz, d)`` (points with n . x = d, unit n towards the camera) in
                the camera's frame. Other than ``"nominal"``, the depth is read with the camera expressed in the
                table's frame (tilted as much as camera and table are to each other: the window back-projects
                every pixel), and only framing ``"cloth"`` checkpoints take it. `table_planes` gives the planes.
            cloth_side: the square cloth's side (m, `clothlift.core.grid.SIDE_RANGE`); None: the checkpoint's. A
                cloth of another side is read as the checkpoint's in a world scaled by their ratio
                (`estimator.inference.sizes`; framing ``"cloth"`` checkpoints only).
            fit: move each mesh onto the surface the depth shows and inside its outline, edges at their rest
                length, pixels of occluders (an arm nearer the camera) and missing pixels left out
                (`estimator.inference.depth_fit`), with the camera the depth is read with (the checkpoint's or
                ``camera``; none known: no fit). True (the default) or a `DepthFitConfig`: the fast fit
                (`fit_to_depth`, about a network pass's time); a `RefineConfig`: the slower gradient-descent
                refinement (`refine_to_depth`, about a second an image); False: the network's mesh alone.
            symmetries: 1 (the default), or 4 or 8: average the predictions of the world turned by quarter turns
                about the table's vertical axis (and mirrored), `estimator.inference.symmetries`; ``symmetries``
                times the network's time, framing ``"cloth"`` checkpoints that know the camera only.
            batch_size: images a network pass (a memory bound; the result does not depend on it).
            all_steps: the network's mesh after its encoder and after each message-passing update instead,
                ``(L + 1, B, V, 3)`` (heads with `estimator.network.archs.HeadSpec.message_passing`, the GAT; with
                ``fit=False``, the training camera and the nominal table).

        Returns:
            ``(B, V, 3)`` float32 vertex positions in metres, row-major grid order (``B = 1`` for a single
            image), in the table's frame (the table top at z = 0; with ``"nominal"`` the camera's world frame):
            a numpy array for numpy input, a tensor on the model's device otherwise.

        Raises:
            ValueError: the wrong dtype or shape, negative depth, fewer than half the pixels valid, or values
                that cannot come from the checkpoint's camera (millimetres, a camera far higher or lower than
                in training): the message says what is expected (`estimator.inference.depth_input`); a table
                other than ``"nominal"`` for a framing ``"camera"`` checkpoint, or a bad plane.
            TableFitError: ``table="fit"`` where an image shows too little table (a `ValueError`): show more of
                the table around the cloth, or pass ``table="nominal"`` or the plane.
        """
        x, projection = self._as_batch(depth, camera)  # the input's checks come first
        if all_steps:
            return self._steps(x, camera, table, cloth_side, fit, symmetries, isinstance(depth, np.ndarray))
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if len(x) > batch_size:
            parts = [self.predict(depth[i:i + batch_size], camera, table=table if isinstance(table, str) or
                                  np.ndim(table) == 1 else np.asarray(table)[i:i + batch_size],
                                  cloth_side=cloth_side, fit=fit, symmetries=symmetries, batch_size=batch_size)
                     for i in range(0, len(x), batch_size)]
            return np.concatenate(parts) if isinstance(depth, np.ndarray) else torch.cat(parts)  # type: ignore[arg-type]
        if isinstance(table, str) and table == "auto":
            table = self._auto_table(depth, camera)
        if cloth_side is not None and abs(float(cloth_side) - self.config.cloth_side) > 1e-6:
            factor = size_factor(cloth_side, self.config.cloth_side)
            view = camera or self.camera
            if view is None or self.config.framing != "cloth":
                raise ValueError(f"a {float(cloth_side):g} m cloth needs a checkpoint with framing 'cloth' that "
                                 "records its camera (or camera=); this one reads its training cloth only")
            if not isinstance(table, str):  # the plane n . x = d in the scaled world: n . x = factor d
                table = np.asarray(table, dtype=np.float64) * np.array([1.0, 1.0, 1.0, factor])
            out = self.predict(depth * factor, view.scaled(factor), table=table, fit=fit, symmetries=symmetries)
            return out / factor
        cameras = None if _is_nominal(table) else self._cameras(depth, camera, table)
        with torch.inference_mode():
            if symmetries != 1:
                out = self._turned(x, projection, cameras, symmetries)
            elif cameras is None:
                out = self.model(x, projection=projection)
            else:  # one camera an image
                out = torch.cat([self.model(x[i:i + 1], projection=self._projection(c))
                                 for i, c in enumerate(cameras)])
        view = camera or self.camera
        if fit is not False and view is not None:
            images = np.asarray(depth.detach().cpu() if isinstance(depth, torch.Tensor) else depth, dtype=np.float32)
            images = images[None] if images.ndim == 2 else images
            meshes = out.cpu().numpy()
            fitted = np.concatenate([self._fit(meshes[i:i + 1], images[i:i + 1],
                                               view if cameras is None else cameras[i], fit)
                                     for i in range(len(meshes))])
            out = torch.from_numpy(fitted).to(out.device)
        return out.cpu().numpy() if isinstance(depth, np.ndarray) else out

    def _fit(self, meshes: np.ndarray, depth: np.ndarray, camera: CameraModel, fit: FitOption) -> np.ndarray:
        """``meshes (B, V, 3)`` fitted to ``depth (B, H, W)`` (m) as ``fit`` says (`predict`)."""
        if isinstance(fit, RefineConfig):
            return refine_to_depth(meshes, depth, camera, self.model.template, fit)
        config = fit if isinstance(fit, DepthFitConfig) else None
        return fit_to_depth(meshes, depth, camera, self.model.template, config)

    def _steps(self, x: torch.Tensor, camera: CameraModel | None, table: TableSpec, cloth_side: float | None,
               fit: FitOption, symmetries: int, as_numpy: bool) -> np.ndarray | torch.Tensor:
        """`predict` with ``all_steps``: ``(L + 1, B, V, 3)`` metres."""
        if not self.model.spec.message_passing:
            raise ValueError(f"all_steps needs a head with message-passing updates (a GAT checkpoint); this one is "
                             f"the {self.model.spec.display_name}")
        nominal = _is_nominal(table) or (isinstance(table, str) and table == "auto" and self._auto_is_nominal(None))
        if fit is not False or camera is not None or symmetries != 1 or not nominal or (
                cloth_side is not None and abs(float(cloth_side) - self.config.cloth_side) > 1e-6):
            raise ValueError("all_steps gives the network's meshes as the training camera sees the nominal table: "
                             "pass fit=False and table='nominal', without camera=, cloth_side= or symmetries=")
        with torch.inference_mode():
            out = self.model(x, all_steps=True)
        return out.cpu().numpy() if as_numpy else out

    def track(self, depth: np.ndarray, previous: np.ndarray | None = None, motion: Motion | None = None,
              camera: CameraModel | None = None, *, cloth_side: float | None = None,
              fit: FitOption = True, keep_pct: float = KEEP_CARRIED_PCT) -> Track:
        """Estimate the cloth after a pick-and-place from the estimate before it (`estimator.inference.tracking`).

        ``previous`` is carried through ``motion`` (`carry`) and fitted to ``depth`` (the seen vertices onto the
        surface, the hidden ones kept near their carried place); the image's own estimate (`predict`) is made
        beside it, and the carried mesh is kept unless its silhouette error is more than ``keep_pct`` percentage
        points above the image's (the track is lost: a motion the carry does not model, a cloth that slid).
        Without ``previous`` or ``motion`` (the first image of an episode) it is `predict`'s estimate.

        Args:
            depth: ``(H, W)`` float32 metres from ``camera`` (None: the training camera).
            previous: ``(V, 3)`` metres, the estimate before the motion, in the camera's world frame (the table
                top at z = 0), as `predict` with ``table="nominal"`` gives it.
            motion: the pick-and-place between the two images, in the same frame.
            camera: the camera of ``depth``, when it is not the training camera (framing ``"cloth"``).
            cloth_side: the cloth's side (m), as in `predict`.
            fit: the fit of both estimates to the image, as in `predict`.
            keep_pct: see above.

        Returns:
            A `Track`: the estimate, where it came from, and both silhouette errors.
        """
        view = camera or self.camera
        if view is None:
            raise ValueError("tracking needs the camera of the depth (camera=, or a checkpoint that records it)")
        if cloth_side is not None and abs(float(cloth_side) - self.config.cloth_side) > 1e-6:
            factor = size_factor(cloth_side, self.config.cloth_side)
            scaled = self.track(depth * factor, None if previous is None else np.asarray(previous) * factor,
                                None if motion is None else motion.scaled(factor), view.scaled(factor), fit=fit,
                                keep_pct=keep_pct)
            return Track(scaled.vertices / factor, scaled.source, scaled.silhouette_pct, scaled.image_silhouette_pct)
        depth = np.asarray(depth)
        if depth.ndim != 2:
            raise ValueError(f"track takes one (H, W) depth image, got shape {depth.shape}")
        image = np.asarray(self.predict(depth, camera, table="nominal", fit=fit))[0]
        image_pct = self._silhouette(image, depth, view)
        if previous is None or motion is None:
            return Track(image, "image", image_pct, image_pct)
        previous = np.asarray(previous, dtype=np.float32)
        if previous.shape != image.shape:
            raise ValueError(f"previous must be the ({len(image)}, 3) estimate before the motion, got {previous.shape}")
        carried = carry(previous, motion, self.model.template)
        if fit is not False:
            carried = self._fit(carried[None], depth[None], view, fit)[0]
        carried_pct = self._silhouette(carried, depth, view)
        if carried_pct <= image_pct + keep_pct:
            return Track(carried, "carried", carried_pct, image_pct)
        return Track(image, "image", image_pct, image_pct)

    @staticmethod
    def _silhouette(mesh: np.ndarray, depth: np.ndarray, camera: CameraModel) -> float:
        from estimator.evaluation.metrics import silhouette_errors

        return float(silhouette_errors(mesh[None], depth[None], [camera], np.asarray([FLAT_TABLE]))[0])

    def _turned(self, x: torch.Tensor, projection: torch.Tensor | None, cameras: list[CameraModel] | None,
                symmetries: int) -> torch.Tensor:
        """The mean of the model's predictions of ``x`` ``(B, H, W)`` in the world turned by ``symmetries`` table
        symmetries (`estimator.inference.symmetries`): ``(B, V, 3)`` metres. ``cameras``: each image's camera in its
        table's frame, else ``projection`` (None: the training camera) for all."""
        count = check_count(symmetries)
        if cameras is not None:
            seen = torch.stack([self._projection(c) for c in cameras])  # type: ignore[misc]
        else:
            if projection is None:
                if self.config.framing != "cloth" or self.camera is None:
                    raise ValueError("symmetries need a framing 'cloth' checkpoint that records its camera (or "
                                     "camera=): the world is turned through the camera")
                projection = self._projection(self.camera)
            assert projection is not None
            seen = projection.expand(len(x), 3, 4)
        turned = turned_projections(seen, count).reshape(-1, 3, 4)
        out = self.model(x.repeat_interleave(count, dim=0), projection=turned)
        return mean_of_turns(out.reshape(len(x), count, *out.shape[1:]), self.grid_n)

    def _projection(self, camera: CameraModel | None) -> torch.Tensor | None:
        """``camera``'s ``(3, 4)`` normalised projection on the model's device (None for None)."""
        if camera is None:
            return None
        return torch.tensor(camera.normalized_projection(), dtype=torch.float32, device=self.device)

    def __repr__(self) -> str:
        c = self.config
        return (f"ClothStateEstimator(arch={c.arch}, grid_n={c.grid_n}, image_size={c.image_size}, "
                f"resnet{c.encoder_depth}x{c.encoder_width}, device={self.device})")
