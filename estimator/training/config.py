"""`TrainConfig`: the options of one training run, in a module that imports no torch (the CLI derives
`clothlift train`'s flags from its fields, `clothlift.cli.fields`)."""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from estimator.network.archs import ARCHS, DEFAULT_ARCH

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
