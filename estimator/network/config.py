"""The estimator's configuration: `ModelConfig` (everything that defines a network, stored in every
checkpoint's JSON) and its named presets.

Depth normalisation is ``(depth - depth_mean) / depth_std`` with the mean and standard deviation fitted on
the training split's pixels (`estimator.training.train`). Cutout and occlusion fill erased pixels with
``depth_mean``, which is 0 after normalisation (DeVries and Taylor's cutout on normalised inputs).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from clothlift.core.camera import DEFAULT_CAMERA
from estimator.network.archs import ARCHS, DEFAULT_ARCH, HEADS, RESNET_LAYOUTS, head_spec

FRAMINGS = ("camera", "cloth")

@dataclass(frozen=True)
class ModelConfig:
    """Everything that defines an estimator network; stored in every checkpoint's JSON."""

    arch: str = DEFAULT_ARCH
    """The head on the encoder, one of `estimator.network.archs.ARCHS`: the template-mesh GAT (the default) or
    the MLP baseline."""
    grid_n: int = 21
    """Template vertices per side; ``V = grid_n ** 2``."""
    cloth_side: float = 0.5
    """Cloth edge length in metres."""
    cloth_z0: float = 0.0
    """Height of the flat template above the table in metres (the cloth radius)."""
    image_height: int = 128
    """Height in pixels of the depth images the model accepts."""
    image_width: int = 128
    """Width in pixels of the depth images the model accepts."""
    input_size: int | None = 96
    """Side of the square image the encoder sees: with framing ``"camera"`` the depth image area-downsampled
    inside the model (None: no resize), with ``"cloth"`` the height map's cells per side."""
    framing: str = "camera"
    """What the encoder sees: ``"camera"``, the whole depth image, normalised; ``"cloth"``, a height map of a
    ``window_side`` metre window centred on the cloth (`estimator.network.framing`), predicting in that
    window's frame and mapping back to the world."""
    window_side: float = 0.8
    """With framing ``"cloth"``: the window's side in metres."""
    encoder_depth: int = 18
    """ResNet depth: 18, 34 or 50."""
    encoder_width: int = 32
    """ResNet base width (64 is the original ResNet; the feature is ``8 * width`` for ResNet-18/34)."""
    latent: int = 128
    """GAT node state width."""
    edge_latent: int = 32
    """GAT edge state and message width."""
    message_steps: int = 15
    """GAT message-passing updates ``L``."""
    mlp_layers: int = 1
    """Hidden layers of every GAT MLP."""
    attention_hidden: int = 32
    """Hidden width of the GAT's attention-logit MLP."""
    mlp_hidden: tuple[int, ...] = (1024, 1024)
    """Hidden widths of the baseline's MLP head."""
    depth_mean: float = 0.95
    """Depth normalisation mean in metres (fitted on the training data); also the cutout fill."""
    depth_std: float = 0.05
    """Depth normalisation standard deviation in metres (fitted on the training data)."""
    pixel_features: int = 0
    """GAT only: channels of pixel-aligned node features taken from each of the encoder's first
    `PIXEL_STAGES` stages (1x1-projected, bilinearly sampled where a vertex projects into the image), plus
    the normalised depth there; 0: the thesis' node input ``[u_i, f]`` only (`estimator.network.gat`)."""
    pixel_resample_every: int = 0
    """With pixel_features: sample again where the vertices are predicted to be before every this many
    message-passing updates (0: only at the template)."""
    pixel_projection: tuple[float, ...] | None = None
    """Row-major 3x4 matrix from world ``(x, y, z, 1)`` (m) to homogeneous image coordinates in [-1, 1]
    (`clothlift.core.camera.normalized_projection` of the training data's camera); needed with
    pixel_features and framing ``"cloth"`` (which back-projects the depth with it)."""

    def __post_init__(self) -> None:
        def bad(name: str, rule: str) -> ValueError:
            return ValueError(f"model config: {name}={getattr(self, name)!r} is invalid: {rule}")
        if self.arch not in ARCHS:
            raise bad("arch", f"must be one of {ARCHS}")
        if self.encoder_depth not in RESNET_LAYOUTS:
            raise bad("encoder_depth", f"must be one of {sorted(RESNET_LAYOUTS)}")
        for name in ("grid_n", "image_height", "image_width", "encoder_width", "latent", "edge_latent",
                     "message_steps", "mlp_layers", "attention_hidden"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < (2 if name == "grid_n" else 1):
                raise bad(name, "must be a positive integer (grid_n >= 2)")
        if self.input_size is not None and self.input_size < 32:
            raise bad("input_size", "must be None or at least 32 pixels (the ResNet downsamples 32x)")
        if min(self.image_height, self.image_width) < 32 and self.input_size is None:
            raise bad("image_height", "images under 32 pixels need input_size >= 32 to be upsampled")
        if self.cloth_side <= 0 or self.depth_std <= 0:
            raise bad("cloth_side" if self.cloth_side <= 0 else "depth_std", "must be positive")
        object.__setattr__(self, "mlp_hidden", tuple(int(w) for w in self.mlp_hidden))
        if not isinstance(self.pixel_features, int) or self.pixel_features < 0:
            raise bad("pixel_features", "must be a non-negative integer")
        if self.pixel_features and not head_spec(self.arch).node_features:
            with_nodes = " or ".join(repr(arch) for arch, spec in HEADS.items() if spec.node_features)
            raise bad("pixel_features", f"pixel-aligned node features need arch {with_nodes} (the "
                      f"{head_spec(self.arch).display_name} has no nodes)")
        if not isinstance(self.pixel_resample_every, int) or self.pixel_resample_every < 0:
            raise bad("pixel_resample_every", "must be a non-negative integer")
        if self.pixel_projection is not None:
            object.__setattr__(self, "pixel_projection", tuple(float(v) for v in self.pixel_projection))
        if self.framing not in FRAMINGS:
            raise bad("framing", f"must be one of {FRAMINGS}")
        if self.framing == "cloth" and (self.input_size is None or not self.window_side > 0):
            raise bad("window_side", "framing 'cloth' needs window_side > 0 m and input_size (its cells)")
        if self.needs_projection and (self.pixel_projection is None or len(self.pixel_projection) != 12):
            raise bad("pixel_projection", "pixel_features and framing 'cloth' need the 12 numbers of the camera's "
                      "3x4 projection (train takes it from the dataset's camera)")

    @property
    def needs_projection(self) -> bool:
        """Whether the model uses the training camera's projection (pixel features or the cloth framing)."""
        return bool(self.pixel_features) or self.framing == "cloth"

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` of accepted depth images."""
        return (self.image_height, self.image_width)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["mlp_hidden"] = list(self.mlp_hidden)
        if self.pixel_projection is not None:
            d["pixel_projection"] = list(self.pixel_projection)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Rebuild from `to_dict` output; unknown or missing keys raise a ValueError naming them (fields
        added later, `ADDED_FIELDS`, take their defaults when a checkpoint predates them)."""
        names = {f.name for f in dataclasses.fields(cls)}
        data = {**{k: v for k, v in ADDED_FIELDS.items() if k not in data}, **data}
        unknown, missing = sorted(set(data) - names), sorted(names - set(data))
        if unknown or missing:
            raise ValueError(f"model config keys do not match this clothlift version: unknown {unknown}, "
                             f"missing {missing}; was it written by another version?")
        return cls(**data)

    def replace(self, **changes: Any) -> ModelConfig:
        """A copy with some fields changed; unknown names raise a ValueError listing the valid ones."""
        names = [f.name for f in dataclasses.fields(self)]
        unknown = sorted(set(changes) - set(names))
        if unknown:
            raise ValueError(f"unknown model config field(s) {unknown}; valid fields are {names}")
        return dataclasses.replace(self, **changes)


ADDED_FIELDS: dict[str, Any] = {"pixel_features": 0, "pixel_resample_every": 0, "pixel_projection": None,
                                 "framing": "camera", "window_side": 0.8}
"""Fields newer than the first checkpoints, with the value that reproduces those checkpoints' model."""


PRESETS: dict[str, dict[str, Any]] = {
    # the shipped GAT, real time on a 2-core CPU (docs/results.md): narrow ResNet-18 on the cloth-centred 96x96
    # height map of a 0.8 m window (estimator.network.framing), L = 6 updates (3 and 15 score the same: the
    # README's sizing rows) with 128-wide nodes and 32-wide edge states/messages, and 16-channel pixel-aligned
    # node features from the encoder's first two stages, re-sampled where the mesh is every 3 updates
    "default": dict(framing="cloth", message_steps=6, pixel_features=16, pixel_resample_every=3),
    # the thesis' model: 51x51 template, ResNet-34 at full width (512-D), L = 15, latent 128,
    # MeshGraphNets' two-hidden-layer MLPs; 1080x1080 depth (`clothlift generate --preset thesis`)
    # area-downsampled to 256x256 inside the model
    "thesis": dict(grid_n=51, image_height=1080, image_width=1080, input_size=256, encoder_depth=34,
                   encoder_width=64, latent=128, edge_latent=128, message_steps=15, mlp_layers=2,
                   pixel_features=0),
    # smoke tests and CI: seconds per epoch on a CPU
    "tiny": dict(input_size=32, encoder_width=8, latent=32, edge_latent=16, message_steps=3,
                 attention_hidden=8, mlp_hidden=(128,)),
}


def preset_config(preset: str = "default", arch: str = DEFAULT_ARCH, **overrides: Any) -> ModelConfig:
    """The `ModelConfig` of a preset for an architecture, with optional field overrides.

    A head without nodes (the MLP) takes a preset's encoder and sizes but not its pixel-aligned node features
    (`estimator.network.archs.HeadSpec.node_features`). A GAT with pixel features and no ``pixel_projection``
    override projects with the default scene camera (`clothlift.core.camera.DEFAULT_CAMERA`); training
    replaces it with the dataset's camera.

    Args:
        preset: one of `PRESETS` (``"default"``, ``"thesis"``, ``"tiny"``).
        arch: one of `estimator.network.archs.ARCHS`.
        **overrides: `ModelConfig` fields to change.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid presets are {sorted(PRESETS)}")
    fields = dict(PRESETS[preset])
    if not head_spec(arch).node_features:
        fields = {k: v for k, v in fields.items() if not k.startswith("pixel_")}
    fields.update(overrides)
    if (fields.get("pixel_features") or fields.get("framing") == "cloth") and fields.get("pixel_projection") is None:
        fields["pixel_projection"] = tuple(DEFAULT_CAMERA.normalized_projection().ravel())
    return ModelConfig(arch=arch).replace(**fields)
