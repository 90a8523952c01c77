"""ResNet depth encoder in plain torch (He et al. 2016), 1-channel input, global average pooling.

The layout is torchvision's (7x7/2 stem, 3x3/2 max pool, four stages at strides 4, 8, 16, 32), with a
configurable base width: at ``width=64`` ResNet-18/34 give a 512-D feature and ResNet-50 a 2048-D one.
Weights start from random (Kaiming) initialisation; the last BatchNorm of every residual branch starts at
zero, so each block starts as the identity (Goyal et al. 2017), which trains small ResNets faster.
"""

from __future__ import annotations

from typing import cast

import torch
from torch import nn

from estimator.network.archs import RESNET_LAYOUTS

# blocks per stage and the block type of each supported depth


def _conv_bn(c_in: int, c_out: int, kernel: int, stride: int = 1) -> list[nn.Module]:
    return [nn.Conv2d(c_in, c_out, kernel, stride, kernel // 2, bias=False), nn.BatchNorm2d(c_out)]


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (ResNet-18/34)."""

    expansion = 1

    def __init__(self, c_in: int, c: int, stride: int):
        super().__init__()
        self.branch = nn.Sequential(*_conv_bn(c_in, c, 3, stride), nn.ReLU(inplace=True), *_conv_bn(c, c, 3))
        self.shortcut = (nn.Sequential(*_conv_bn(c_in, c, 1, stride)) if stride != 1 or c_in != c
                         else nn.Identity())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.branch(x) + self.shortcut(x))


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3, 1x1 expand (x4) with a residual connection (ResNet-50)."""

    expansion = 4

    def __init__(self, c_in: int, c: int, stride: int):
        super().__init__()
        c_out = c * self.expansion
        self.branch = nn.Sequential(*_conv_bn(c_in, c, 1), nn.ReLU(inplace=True),
                                    *_conv_bn(c, c, 3, stride), nn.ReLU(inplace=True), *_conv_bn(c, c_out, 1))
        self.shortcut = (nn.Sequential(*_conv_bn(c_in, c_out, 1, stride)) if stride != 1 or c_in != c_out
                         else nn.Identity())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.branch(x) + self.shortcut(x))


class ResNetEncoder(nn.Module):
    """ResNet-18/34/50 mapping a 1-channel image to a global feature vector.

    Args:
        depth: 18, 34 or 50.
        width: channels of the stem and first stage (64 in the original ResNet); stage ``k`` has
            ``width * 2**k`` channels (times 4 at the output of a bottleneck block).
        in_channels: input channels (1 for a depth image).

    Shapes:
        input: ``(B, in_channels, H, W)``, any ``H, W >= 32``.
        output: ``(B, feature_dim)`` with ``feature_dim = 8 * width * expansion`` (512 for ResNet-18/34
        at width 64).
    """

    def __init__(self, depth: int = 18, width: int = 64, in_channels: int = 1):
        super().__init__()
        if depth not in RESNET_LAYOUTS:
            raise ValueError(f"ResNet depth must be one of {sorted(RESNET_LAYOUTS)}, got {depth}")
        if width < 1:
            raise ValueError(f"ResNet width must be a positive channel count, got {width}")
        self.depth, self.width, self.in_channels = depth, width, in_channels
        kind, counts = RESNET_LAYOUTS[depth]
        block = BasicBlock if kind == "basic" else Bottleneck
        self.stem = nn.Sequential(*_conv_bn(in_channels, width, 7, 2), nn.ReLU(inplace=True),
                                  nn.MaxPool2d(3, 2, 1))
        stages, c_in = [], width
        for k, count in enumerate(counts):
            c = width * 2**k
            blocks = []
            for i in range(count):
                blocks.append(block(c_in, c, 2 if (i == 0 and k > 0) else 1))
                c_in = c * block.expansion
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.Sequential(*stages)
        self.feature_dim = c_in
        self.stage_channels = tuple(width * 2**k * block.expansion for k in range(len(counts)))
        """Channels of each stage's output (strides 4, 8, 16, 32)."""
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
                m.reset_running_stats()
        for m in self.modules():
            if isinstance(m, (BasicBlock, Bottleneck)):
                nn.init.zeros_(cast(nn.BatchNorm2d, m.branch[-1]).weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x)).mean(dim=(2, 3))

    def stage_maps(self, x: torch.Tensor, count: int) -> tuple[list[torch.Tensor], torch.Tensor]:
        """The first ``count`` stages' feature maps (``(B, stage_channels[k], H / 2**(k + 2), W / 2**(k + 2))``)
        and the global feature ``(B, feature_dim)``, in one pass."""
        x, maps = self.stem(x), []
        for k, stage in enumerate(self.stages):
            x = stage(x)
            if k < count:
                maps.append(x)
        return maps, x.mean(dim=(2, 3))

    def extra_repr(self) -> str:
        return (f"depth={self.depth}, width={self.width}, in_channels={self.in_channels}, "
                f"feature_dim={self.feature_dim}")
