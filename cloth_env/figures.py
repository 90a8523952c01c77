"""Figures of cloth samples: the depth image beside the 3D mesh (like the thesis' Fig. 3.3)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_mesh(ax, vertices: np.ndarray, grid_n: int, color: str = "tab:blue", label: str | None = None,
              frame: np.ndarray | None = None) -> None:
    """Draw a grid mesh ``(V, 3)`` metres on a 3D axis as a wireframe surface.

    Args:
        frame: vertices ``(N, 3)`` that set the axis limits (default: ``vertices``), so that several
            meshes can be drawn at the same scale.
    """
    grid = vertices.reshape(grid_n, grid_n, 3)
    ax.plot_surface(grid[..., 0], grid[..., 1], grid[..., 2], color=color, alpha=0.55, linewidth=0.3,
                    edgecolor="k", shade=True, label=label)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    frame = vertices if frame is None else frame
    lo, hi = frame[:, :2].min(), frame[:, :2].max()
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_zlim(0.0, max(0.05, float(frame[:, 2].max())))


def plot_depth(ax, depth: np.ndarray, title: str = "depth (m)") -> None:
    """Show a depth image ``(H, W)`` metres with a colour bar."""
    image = ax.imshow(depth, cmap="viridis_r")
    ax.set_title(title)
    ax.set_axis_off()
    plt.colorbar(image, ax=ax, fraction=0.046, pad=0.04)


def save_sample_figure(depth: np.ndarray, vertices: np.ndarray, grid_n: int, out: str | Path,
                       title: str = "", estimate: np.ndarray | None = None) -> Path:
    """Write ``out`` (PNG): the depth image beside the mesh, and beside the estimate when given."""
    panels = 2 if estimate is None else 3
    fig = plt.figure(figsize=(5 * panels, 4.5))
    plot_depth(fig.add_subplot(1, panels, 1), depth)
    ax = fig.add_subplot(1, panels, 2, projection="3d")
    frame = vertices if estimate is None else np.concatenate([vertices, estimate])
    plot_mesh(ax, vertices, grid_n, frame=frame)
    ax.set_title("vertices (simulated truth)")
    if estimate is not None:
        ax = fig.add_subplot(1, panels, 3, projection="3d")
        plot_mesh(ax, estimate, grid_n, color="tab:orange", frame=frame)
        error_cm = 100 * float(np.linalg.norm(estimate - vertices, axis=1).mean())
        ax.set_title(f"estimate (mean vertex error {error_cm:.1f} cm)")
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
