"""Where a gripper grasps a cloth mesh: the simulator's rule, which the estimator's tracking applies to its
estimate (pure numpy)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def grasp_vertex(vertices: np.ndarray, point: ArrayLike, radius: float, layer: float | None = None) -> int:
    """The vertex a gripper grasps at the (x, y) ``point`` (m) of the mesh ``vertices (V, 3)`` (m): the top-most
    vertex within ``radius`` of it, or the horizontally nearest vertex when none is that close.

    With ``layer`` (m), the nearest of the vertices within ``radius`` that lie at most ``layer`` below the
    top-most one: a pinch of the top layer at the point, which on a flat cloth is the vertex under the point
    rather than whichever neighbour a wrinkle lifts a millimetre higher. Distances are in ``vertices``' dtype.
    """
    dist = np.linalg.norm(vertices[:, :2] - np.asarray(point, dtype=vertices.dtype)[None, :2], axis=1)
    near = np.flatnonzero(dist <= radius)
    if len(near) == 0:
        return int(np.argmin(dist))
    if layer is None:
        return int(near[np.argmax(vertices[near, 2])])
    top = near[vertices[near, 2] >= vertices[near, 2].max() - layer]
    return int(top[np.argmin(dist[top])])
