"""Tracking: carry the previous estimate of a cloth through the pick-and-place that moved it.

One image of a folded cloth cannot say which half lies where: the hidden half lies right under the visible
one. The estimate before the fold and the commanded motion can. `carry` moves the previous mesh as a
pick-and-place moves a cloth: the grippers pinch the top layer at their pick points, and the part of the
cloth they hold turns over a hinge half-way between the grasped points and the place points (the
perpendicular bisector of the carry), landing upside down on what stays; a carry away from the cloth pulls it
instead. `ClothStateEstimator.track` then
fits the carried mesh to the new depth image (`estimator.inference.depth_fit`: the seen vertices move onto
the surface, the hidden ones follow them and stay near their carried place) and keeps it unless the image's
own estimate explains the image better (the track is lost).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from clothlift.core.grasp import grasp_vertex
from clothlift.core.grid import TemplateGraph

PULLED_SHARE = 0.75
"""A carry whose held part would be more than this share of the vertices pulls the cloth instead of folding it."""


@dataclass(frozen=True)
class Motion:
    """The commanded pick-and-place of one step, in the frame of the meshes (m).

    Attributes:
        picks: ``(K, 2)`` the grippers' pick points (x, y), K = 1 or 2.
        places: ``(K, 2)`` their place points.
        grasp_radius: a gripper pinches a vertex within this distance (m) of its pick point (the simulator's
            `cloth_env.sim.config.ClothConfig.grasp_radius`).
    """

    picks: np.ndarray
    places: np.ndarray
    grasp_radius: float = 0.03

    def __post_init__(self) -> None:
        picks, places = np.asarray(self.picks, dtype=np.float64), np.asarray(self.places, dtype=np.float64)
        if picks.ndim != 2 or picks.shape[1] != 2 or picks.shape != places.shape or len(picks) not in (1, 2):
            raise ValueError(f"a motion needs picks and places of the same shape (K, 2), K = 1 or 2; got "
                             f"{picks.shape} and {places.shape}")
        if not (np.isfinite(picks).all() and np.isfinite(places).all() and self.grasp_radius > 0):
            raise ValueError("a motion's points must be finite and its grasp_radius > 0 m")
        object.__setattr__(self, "picks", picks)
        object.__setattr__(self, "places", places)

    def scaled(self, factor: float) -> Motion:
        """The same motion in a world scaled by ``factor``."""
        return Motion(self.picks * factor, self.places * factor, self.grasp_radius * factor)


def carry(vertices: np.ndarray, motion: Motion, template: TemplateGraph) -> np.ndarray:
    """The mesh ``vertices (V, 3)`` (m, table at z = 0) after ``motion``: ``(V, 3)`` float32.

    The grasped vertices (`clothlift.core.grasp.grasp_vertex`, the top layer, as the simulator grasps) move from
    their mean ``a`` to the places' mean ``b``.
    The hinge is the vertical plane half-way between them, normal to ``a - b``; the held part is every vertex
    on ``a``'s side that the mesh connects to a grasped vertex without crossing the hinge (so a layer under the
    grasped one stays). It turns half a turn about a horizontal axis in the hinge plane, one cloth radius over
    the cloth's top: mirrored in (x, y), its height ``z`` becomes ``2 h - z`` (its layers' order reversed, the
    lowest landing a cloth thickness over the top). Where the held part would be more than `PULLED_SHARE` of the
    cloth (a carry away from the cloth, not over it), the cloth is pulled instead: each vertex moves by ``b - a`` times
    ``1 - r / side``, ``r`` its distance on the flat template from the nearest grasped vertex (0 beyond a side).
    A carry shorter than a millimetre moves nothing.
    """
    x = np.asarray(vertices, dtype=np.float64)
    radius = float(template.z0)
    grasped = [grasp_vertex(x, p, motion.grasp_radius, radius) for p in motion.picks]
    a, b = x[grasped, :2].mean(axis=0), motion.places.mean(axis=0)
    length = float(np.linalg.norm(a - b))
    if length < 1e-3:
        return x.astype(np.float32)
    normal = (a - b) / length
    offset = (x[:, :2] - (a + b) / 2) @ normal  # > 0: a's side of the hinge
    side = offset > 0
    senders, receivers = np.asarray(template.edges, dtype=np.int64)
    keep = side[senders] & side[receivers]
    graph = coo_matrix((np.ones(int(keep.sum())), (senders[keep], receivers[keep])), shape=(len(x), len(x)))
    _, component = connected_components(graph, directed=False)
    held = side & np.isin(component, component[[g for g in grasped if side[g]]])
    out = x.copy()
    if held.sum() > PULLED_SHARE * len(x):  # nearly all of the cloth before the hinge: pulled, not folded
        rest = template.vertices[:, :2].astype(np.float64)
        apart = np.linalg.norm(rest[:, None] - rest[grasped][None], axis=-1).min(axis=1)
        out[:, :2] += np.clip(1 - apart / template.side, 0.0, 1.0)[:, None] * (b - a)[None]
        return out.astype(np.float32)
    out[held, :2] -= 2 * offset[held, None] * normal[None]
    hinge = float(x[:, 2].max()) + radius
    out[held, 2] = 2 * hinge - x[held, 2]
    return out.astype(np.float32)
