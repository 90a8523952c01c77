"""Cloth-centred input: a depth image to an orthographic height map of a fixed metric window on the cloth.

The camera sees a 1.16 m square of table of which a crumpled cloth covers a fraction; the network should
see the cloth. `ClothWindow` back-projects every pixel to the world, keeps the points between ``z_min``
and ``z_max`` above the table (the cloth: not the table, nor an arm or gripper nearer the camera),
centres a ``side`` x ``side`` metre window on their mean ``(x, y)`` (`ClothWindow.centre`) and rasterises
the highest point of each of its ``size`` x ``size`` cells (heights in metres over ``height_scale``; 0 is
the table). A cell no point fell in takes the mean of its filled neighbours when at least ``FILL_NEIGHBOURS`` of its 3x3
neighbourhood are filled (pixels spread apart where the surface is steep), for ``fill_iterations``
rounds; what is left is table.

Since the window is metric and every pixel is back-projected, the same network reads depth from another
camera (intrinsics, pose, image size) as long as it sees the cloth at a similar density: pass that
camera's projection (`clothlift.core.camera.CameraModel.normalized_projection`).

Window frame: ``x`` along the columns and ``y`` along the rows of the height map, centred on the window,
axes parallel to the world's (a world point ``(x, y, z)`` is ``(x - cx, y - cy, z)`` in the window);
column ``j`` covers ``x`` in ``[-side/2 + j * side/size, ...]``, so ``grid_sample`` coordinates of a
window-frame point are ``(x, y) / (side / 2)``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

FILL_NEIGHBOURS = 4
"""Filled cells of a 3x3 neighbourhood that fill an empty cell (of 9): a hole, not the cloth's border."""


def pixel_rays(projection: torch.Tensor, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The world ray of every pixel of a camera: ``point = origin + depth * ray`` for planar depth (m).

    Args:
        projection: ``(3, 4)`` world to homogeneous ``[-1, 1]`` image coordinates (third row: the depth), or
            ``(B, 3, 4)``, one camera an image.
        height, width: image size in pixels.

    Returns:
        ``rays`` ``(H * W, 3)`` (``(B, H * W, 3)``) in row-major pixel order and the camera centre ``origin``
        ``(3,)`` (``(B, 3)``), metres.
    """
    p = projection.double()
    inverse = torch.linalg.inv(p[..., :3])
    origin = -(inverse @ p[..., 3:])[..., 0]
    b, a = torch.meshgrid((torch.arange(height, dtype=torch.float64) + 0.5) * 2 / height - 1,
                          (torch.arange(width, dtype=torch.float64) + 0.5) * 2 / width - 1, indexing="ij")
    pixels = torch.stack([a, b, torch.ones_like(a)], -1).reshape(-1, 3).to(p.device)
    return (pixels @ inverse.transpose(-1, -2)).float(), origin.float()


class ClothWindow(nn.Module):
    """``depth (B, H, W)`` metres -> ``(window (B, 1, size, size), centre (B, 2) m)`` (module docstring).

    Args:
        projection: the training camera's ``(3, 4)`` normalised projection (row-major 12 numbers).
        image_size: ``(H, W)`` of that camera's images.
        size: window cells per side.
        side: window side in metres.
        z_min, z_max: the height band (m above the table) whose points are cloth.
        height_scale: heights are divided by this (m).
        fill_iterations: rounds of hole filling.
    """

    rays: torch.Tensor
    """``(H * W, 3)`` the training camera's pixel rays (a buffer)."""
    origin: torch.Tensor
    """``(3,)`` the training camera's centre, metres (a buffer)."""

    def __init__(self, projection: tuple[float, ...], image_size: tuple[int, int], size: int, side: float,
                 z_min: float = 0.002, z_max: float = 0.4, height_scale: float = 0.1, fill_iterations: int = 2):
        super().__init__()
        self.size, self.side, self.z_min, self.z_max = size, side, z_min, z_max
        self.height_scale, self.fill_iterations = height_scale, fill_iterations
        rays, origin = pixel_rays(torch.tensor(projection, dtype=torch.float32).reshape(3, 4), *image_size)
        self.register_buffer("rays", rays, persistent=False)
        self.register_buffer("origin", origin, persistent=False)
        self.image_size = tuple(image_size)

    def points(self, depth: torch.Tensor, projection: torch.Tensor | None = None
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """World points ``(B, H * W, 3)`` (m) of ``depth`` and the mask ``(B, H * W)`` of those in the cloth's
        height band (finite, positive depth). ``projection``: another camera's ``(3, 4)``, or ``(B, 3, 4)`` one
        camera an image; None for the training one."""
        if projection is None:
            if tuple(depth.shape[-2:]) != self.image_size:
                raise ValueError(f"depth is {tuple(depth.shape[-2:])} but the training camera renders "
                                 f"{self.image_size}; pass that camera's projection")
            rays, origin = self.rays, self.origin
        else:
            rays, origin = pixel_rays(projection, *depth.shape[-2:])
            rays, origin = rays.to(depth.device), origin.to(depth.device)
            if projection.ndim == 3:
                origin = origin[:, None]
        d = depth.float().reshape(len(depth), -1, 1)
        valid = torch.isfinite(d[..., 0]) & (d[..., 0] > 0)
        points = origin + torch.where(valid[..., None], d, torch.zeros_like(d)) * rays
        z = points[..., 2]
        return points, valid & (z >= self.z_min) & (z <= self.z_max)

    def centre(self, xy: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``(B, 2)`` window centres (m): the mean of the cloth points ``xy`` ``(B, P, 2)`` (where ``mask``)
        that lie within the window around their median, so that a stray blob far off does not pull it
        (and a hole does not make it jump, as the median alone would between rows); (0, 0) without any."""
        nan = torch.full_like(xy, float("nan"))
        median = torch.nan_to_num(torch.where(mask[..., None], xy, nan).nanmedian(dim=1).values, nan=0.0)
        near = mask & ((xy - median[:, None]).abs().amax(dim=-1) <= self.side / 2)
        weight = near[..., None].float()
        count = weight.sum(dim=1)
        return torch.where(count > 0, (xy * weight).sum(dim=1) / count.clamp_min(1), median)

    def forward(self, depth: torch.Tensor, projection: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.autocast(depth.device.type, enabled=False):
            points, mask = self.points(depth, projection)
            b, s = len(depth), self.size
            centre = self.centre(points[..., :2], mask)
            cell = (points[..., :2] - centre[:, None]) / (self.side / s) + s / 2
            col, row = cell[..., 0].floor().long(), cell[..., 1].floor().long()
            inside = mask & (col >= 0) & (col < s) & (row >= 0) & (row < s)
            index = torch.where(inside, row * s + col, torch.full_like(col, s * s))  # s * s: a discard cell
            heights = torch.where(inside, points[..., 2], torch.zeros_like(points[..., 2]))
            grid = torch.zeros(b, s * s + 1, device=depth.device)
            grid = grid.scatter_reduce(1, index, heights, reduce="amax", include_self=True)[:, :-1]
            grid = grid.reshape(b, 1, s, s)
            for _ in range(self.fill_iterations):
                filled = (grid > 0).float()
                count = F.avg_pool2d(filled, 3, 1, 1, count_include_pad=True) * 9
                mean = F.avg_pool2d(grid, 3, 1, 1, count_include_pad=True) * 9 / count.clamp_min(1)
                grid = torch.where((filled == 0) & (count >= FILL_NEIGHBOURS), mean, grid)
            return grid / self.height_scale, centre
