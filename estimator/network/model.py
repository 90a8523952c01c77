"""The estimator network built from a `ModelConfig`.

`EstimatorModel` is ``depth (B, H, W) metres -> resize -> normalise -> ResNet -> head -> vertices (B, V, 3)
metres``, the head of ``config.arch`` (`estimator.network.archs.HEADS`: the GAT or the MLP baseline); with
``pixel_features`` the GAT also samples the ResNet's early feature maps where each vertex projects
(`EstimatorModel.sample_pixels`). With framing ``"cloth"`` the encoder sees a height map of a metric window
centred on the cloth instead (`estimator.network.framing`), the heads predict in that window's frame, and the
window's centre is added back.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from clothlift.core.grid import TemplateGraph
from estimator.network.archs import HeadSpec, head_class, head_spec
from estimator.network.config import ModelConfig
from estimator.network.encoder import ResNetEncoder
from estimator.network.framing import ClothWindow
from estimator.network.heads import Head

PIXEL_STAGES = 2
"""Encoder stages (strides 4 and 8) whose feature maps the pixel-aligned node features sample."""


class EstimatorModel(nn.Module):
    """Depth image to cloth mesh: resize, normalise, ResNet encoder, the head of ``config.arch``.

    Args:
        config: the architecture, template, image size and depth normalisation.

    Shapes:
        depth: ``(B, H, W)`` float32 metres, ``(H, W) = config.image_size``.
        output: ``(B, V, 3)`` float32 metres, world frame, row-major vertex order; ``(L + 1, B, V, 3)``
        with ``all_steps=True`` (heads with `HeadSpec.message_passing`: the GAT).
    """

    pixel_projection: torch.Tensor
    """With ``pixel_features``: the ``(3, 4)`` normalised projection of ``config.pixel_projection`` (a buffer)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.template = TemplateGraph(config.grid_n, config.cloth_side, config.cloth_z0)
        self.encoder = ResNetEncoder(config.encoder_depth, config.encoder_width, in_channels=1)
        # channels-last lets the CPU's oneDNN convolutions run instead of the default layout's slower fallback
        # (docs/experiments.md times both); the weights load into this layout from any checkpoint
        self.encoder.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        node_dim = PIXEL_STAGES * config.pixel_features + 1 if config.pixel_features else 0
        self.spec: HeadSpec = head_spec(config.arch)
        """What the head can do (`estimator.network.archs.HEADS`)."""
        self.head: Head = head_class(config.arch).from_config(config, self.template, self.encoder.feature_dim,
                                                              node_dim)
        self.pixel_proj = nn.ModuleList(nn.Conv2d(c, config.pixel_features, 1)
                                        for c in self.encoder.stage_channels[:PIXEL_STAGES]) \
            if config.pixel_features else None
        if config.pixel_features:
            projection = torch.tensor(config.pixel_projection, dtype=torch.float32).reshape(3, 4)
            self.register_buffer("pixel_projection", projection, persistent=False)
        self.window: ClothWindow | None = None
        if config.framing == "cloth":
            assert config.pixel_projection is not None and config.input_size is not None  # ModelConfig checks them
            self.window = ClothWindow(config.pixel_projection, config.image_size, config.input_size,
                                      config.window_side)

    @property
    def fill_value(self) -> float:
        """Depth in metres that cutout and occlusion write: the normalisation mean (0 after normalisation),
        or with framing ``"cloth"`` 0, a missing pixel (which the height map leaves empty)."""
        return 0.0 if self.window is not None else self.config.depth_mean

    def preprocess(self, depth: torch.Tensor, projection: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(B, H, W)`` metres to the encoder input ``(B, 1, s, s)``, resized and normalised, and the window
        centre ``(B, 2)`` (m) with framing ``"cloth"`` (else None). ``projection``: with framing ``"cloth"``,
        the ``(3, 4)`` normalised projection of the camera the depth comes from, if not the training one, or
        ``(B, 3, 4)``, one camera an image."""
        if self.window is not None:
            return self.window(depth, projection)
        if projection is not None:
            raise ValueError("this model reads depth from its training camera only (framing 'camera'); a model "
                             "trained with framing 'cloth' takes other cameras")
        x = depth.unsqueeze(1)
        size = self.config.input_size
        if size is not None and tuple(x.shape[-2:]) != (size, size):
            shrink = size <= min(x.shape[-2:])
            x = F.interpolate(x, size=(size, size), mode="area" if shrink else "bilinear",
                              align_corners=None if shrink else False)
        return (x - self.config.depth_mean) / self.config.depth_std, None

    def features(self, depth: torch.Tensor, projection: torch.Tensor | None = None
                 ) -> tuple[torch.Tensor, list[torch.Tensor], torch.Tensor | None]:
        """Global image features ``(B, F)``, the maps that pixel-aligned features sample (empty without
        ``pixel_features``: the projected stage maps ``(B, pixel_features, h_k, w_k)`` and the encoder input
        ``(B, 1, s, s)``) and the window centre (`preprocess`)."""
        x, centre = self.preprocess(depth, projection)
        x = x.contiguous(memory_format=torch.channels_last)
        if self.pixel_proj is None:
            return self.encoder(x), [], centre
        maps, f = self.encoder.stage_maps(x, PIXEL_STAGES)
        return f, [proj(m) for proj, m in zip(self.pixel_proj, maps, strict=True)] + [x], centre

    def sample_pixels(self, maps: list[torch.Tensor], points: torch.Tensor) -> torch.Tensor:
        """Bilinear samples of ``maps`` (from `features`) where ``points`` ``(B, V, 3)`` (m) project:
        ``(B, V, PIXEL_STAGES * pixel_features + 1)``; points outside the image take the border's value.
        The projection runs in float32 even under autocast (bfloat16 rounds a 1.4 m depth to 8 mm). With
        framing ``"cloth"``, ``points`` are in the window's frame and the maps are the window's."""
        with torch.autocast(points.device.type, enabled=False):
            if self.window is not None:
                grid = (points[..., :2].float() / (self.config.window_side / 2)).unsqueeze(1)
            else:
                p = self.pixel_projection
                hom = points.float() @ p[:, :3].T + p[:, 3]
                grid = (hom[..., :2] / hom[..., 2:].clamp_min(1e-6)).unsqueeze(1)  # (B, 1, V, 2), [-1, 1] inside
        sampled = [F.grid_sample(m, grid.to(m.dtype), mode="bilinear", padding_mode="border", align_corners=False)
                   for m in maps]
        return torch.cat(sampled, dim=1).squeeze(2).transpose(1, 2)

    def forward(self, depth: torch.Tensor, all_steps: bool = False, return_attention: bool = False,
                projection: torch.Tensor | None = None) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        """Vertices ``(B, V, 3)`` metres from depth ``(B, H, W)`` metres; ``all_steps`` and ``return_attention``
        as in `Head.forward` (message-passing heads only); ``projection`` as in `preprocess`."""
        f, maps, centre = self.features(depth, projection)
        sampler = (lambda points: self.sample_pixels(maps, points)) if maps else None
        out = self.head(f, sampler, all_steps=all_steps, return_attention=return_attention)
        if centre is None:
            return out
        shift = F.pad(centre, (0, 1))[:, None]  # (B, 1, 3): the window frame to the world
        if return_attention:
            return out[0] + shift, out[1]
        return out + shift


    def meshes(self, depth: np.ndarray, batch_size: int = 64, all_steps: bool = False,
               projections: np.ndarray | None = None) -> np.ndarray:
        """The network's meshes of ``(N, H, W)`` depth (m), in batches of ``batch_size`` on the model's device,
        missing pixels (0, NaN, inf) filled first as `ClothStateEstimator.predict` fills them: ``(N, V, 3)`` (or
        ``(L + 1, N, V, 3)`` with ``all_steps``) float32 metres. ``projections``: ``(N, 3, 4)`` each image's camera
        (framing ``"cloth"``); None: the training camera. What training validates and evaluation scores; a
        user's entry point is `ClothStateEstimator.predict` (input checks, table, fit)."""
        from estimator.inference.depth_input import fill_missing

        self.eval()
        device = next(self.parameters()).device
        outs = []
        with torch.inference_mode():
            for i in range(0, len(depth), batch_size):
                x = fill_missing(torch.from_numpy(np.ascontiguousarray(depth[i:i + batch_size])).to(device))
                seen = None if projections is None else torch.from_numpy(
                    np.ascontiguousarray(projections[i:i + batch_size], dtype=np.float32)).to(device)
                outs.append(self(x, all_steps=all_steps, projection=seen))
        return torch.cat(outs, dim=1 if all_steps else 0).cpu().numpy()


def build_model(config: ModelConfig) -> EstimatorModel:
    """A freshly initialised model for ``config`` (seed torch first for repeatable weights)."""
    return EstimatorModel(config)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
