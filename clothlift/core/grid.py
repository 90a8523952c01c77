"""The template mesh: the flat cloth grid the GAT deforms, its triangles and its two-way edges.

Vertex order is row-major over the grid, ``index = row * grid_n + col``, with ``row`` the x-index and ``col`` the
y-index (MuJoCo flexcomp's grid order, used by the simulator, the dataset and every prediction). The flat
template lies in the world frame, centred on the origin, at height ``z0`` (the cloth radius: a flat cloth
resting on the table at z = 0)::

    x = -side / 2 + row * side / (grid_n - 1)
    y = -side / 2 + col * side / (grid_n - 1)
    z = z0
"""

from __future__ import annotations

import numpy as np

SIDE_RANGE = (0.25, 0.6)
"""The cloth sides (m) the 21x21 template, the simulator's tasks and the estimator support: square cloths."""


def grid_faces(grid_n: int) -> np.ndarray:
    """Triangles of a ``grid_n x grid_n`` grid, two per cell, counter-clockwise seen from +z.

    Cell ``(r, c)`` with corners ``a = (r, c)``, ``b = (r+1, c)``, ``c' = (r+1, c+1)``, ``d = (r, c+1)`` is split
    along its ``a``-``c'`` diagonal into ``(a, b, c')`` and ``(a, c', d)``.

    Returns:
        ``(F, 3)`` int64 vertex indices, ``F = 2 (grid_n - 1)^2``.
    """
    if grid_n < 2:
        raise ValueError(f"a grid needs at least 2 vertices per side, got grid_n={grid_n}")
    idx = np.arange(grid_n * grid_n, dtype=np.int64).reshape(grid_n, grid_n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def triangles_to_edges(faces: np.ndarray) -> np.ndarray:
    """Two-way, deduplicated edges of a triangle mesh (MeshGraphNets' helper; every user calls this one).

    Args:
        faces: ``(F, 3)`` integer vertex indices.

    Returns:
        ``(2, E)`` int64 ``[senders, receivers]``: every undirected mesh edge once in each direction, sorted
        by (sender, receiver).
    """
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {faces.shape}")
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    undirected = np.unique(np.sort(pairs, axis=1), axis=0)
    two_way = np.concatenate([undirected, undirected[:, ::-1]])
    order = np.lexsort((two_way[:, 1], two_way[:, 0]))
    return np.ascontiguousarray(two_way[order].T)


def grid_symmetries(grid_n: int) -> np.ndarray:
    """The 8 symmetries of the square grid (dihedral group D4) as vertex index permutations.

    ``positions[perm[k]]`` relabels a mesh by symmetry ``k``; ``perm[0]`` is the identity.

    Returns:
        ``(8, V)`` int64.
    """
    idx = np.arange(grid_n * grid_n, dtype=np.int64).reshape(grid_n, grid_n)
    perms = []
    for grid in (idx, idx.T):
        for k in range(4):
            perms.append(np.rot90(grid, k).ravel())
    return np.stack(perms)


def canonical_labels(vertices: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Relabel each mesh by the grid symmetry that brings it closest to the flat template.

    A square cloth's depth image does not say which corner is vertex 0: the 8 relabellings of a mesh by the
    grid's symmetries (`grid_symmetries`) are all the same cloth. Training on raw labels asks the network to
    guess among them; relabelling every target by the symmetry with the least squared distance to the
    template (the published TRTM code does this over the 4 rotations) makes the choice a function of the
    shape, which the image shows.

    Args:
        vertices: ``(N, V, 3)`` or ``(V, 3)`` positions in metres, ``V = grid_n * grid_n``.
        template: ``(V, 3)`` flat template positions in metres (centred on the origin in x and y, so a
            translation of the mesh does not change the choice).

    Returns:
        The relabelled positions, same shape and dtype as ``vertices`` (a new array).
    """
    v = np.asarray(vertices)
    single = v.ndim == 2
    batch = v[None] if single else v
    grid_n = int(round(np.sqrt(template.shape[0])))
    if batch.ndim != 3 or batch.shape[1:] != template.shape or grid_n * grid_n != template.shape[0]:
        raise ValueError(f"vertices must have shape (N, {template.shape[0]}, 3) for a square grid, got {v.shape}")
    perms = grid_symmetries(grid_n)                                                    # (8, V)
    # |v[p] - t|^2 = |v|^2 + |t|^2 - 2 <v[p], t>: the closest relabelling has the largest inner product
    scores = np.stack([np.einsum("bvc,vc->b", batch[:, p], template) for p in perms], axis=1)  # (N, 8)
    out = np.take_along_axis(batch, perms[scores.argmax(axis=1)][:, :, None], axis=1)
    return out[0] if single else out


class TemplateGraph:
    """The flat template mesh of a ``grid_n x grid_n`` cloth grid.

    Args:
        grid_n: vertices per side (21 by default in clothlift, 51 in the thesis preset).
        side: edge length of the square cloth in metres.
        z0: height of the flat cloth's vertices above the table in metres (the cloth radius).
        edges: optional ``(2, E)`` edge list to use instead of ``triangles_to_edges(faces)`` (tests use it to
            permute the edge order).

    Attributes:
        vertices: ``(V, 3)`` float32 template positions in metres, ``V = grid_n * grid_n``, row-major.
        faces: ``(F, 3)`` int64 triangles.
        edges: ``(2, E)`` int64 ``[senders, receivers]``, two-way.
    """

    def __init__(self, grid_n: int, side: float = 0.5, z0: float = 0.0, edges: np.ndarray | None = None):
        if side <= 0:
            raise ValueError(f"cloth side must be positive metres, got {side}")
        self.grid_n, self.side, self.z0 = int(grid_n), float(side), float(z0)
        self.faces = grid_faces(self.grid_n)
        coords = -side / 2 + np.arange(grid_n) * side / (grid_n - 1)
        rows, cols = np.meshgrid(coords, coords, indexing="ij")
        self.vertices = np.stack([rows.ravel(), cols.ravel(), np.full(grid_n * grid_n, z0)], 1).astype(np.float32)
        self.edges = triangles_to_edges(self.faces) if edges is None else np.asarray(edges, dtype=np.int64)
        if self.edges.ndim != 2 or self.edges.shape[0] != 2:
            raise ValueError(f"edges must have shape (2, E), got {self.edges.shape}")
        if self.edges.size and (self.edges.min() < 0 or self.edges.max() >= self.num_vertices):
            raise ValueError(f"edge indices must lie in [0, {self.num_vertices}); got "
                             f"[{self.edges.min()}, {self.edges.max()}]")

    @property
    def num_vertices(self) -> int:
        return self.grid_n * self.grid_n

    @property
    def num_edges(self) -> int:
        return int(self.edges.shape[1])

    @property
    def rest_lengths(self) -> np.ndarray:
        """``(E,)`` float32 length (m) of every edge of the flat template, in the order of ``edges``."""
        senders, receivers = self.edges
        return np.linalg.norm(self.vertices[senders] - self.vertices[receivers], axis=-1)

    def edge_stretch(self, vertices: np.ndarray) -> np.ndarray:
        """Length over rest length of every edge of a deformed mesh.

        Args:
            vertices: ``(..., V, 3)`` metres, in the template's vertex order.

        Returns:
            ``(..., E)`` ratios (1 = rest length), in the order of ``edges``.
        """
        senders, receivers = self.edges
        v = np.asarray(vertices)
        return np.linalg.norm(v[..., senders, :] - v[..., receivers, :], axis=-1) / self.rest_lengths

    def symmetries(self) -> np.ndarray:
        """``(8, V)`` vertex permutations of the square grid's symmetries (see `grid_symmetries`)."""
        return grid_symmetries(self.grid_n)

    def __repr__(self) -> str:
        return (f"TemplateGraph(grid_n={self.grid_n}, side={self.side}, z0={self.z0}, V={self.num_vertices}, "
                f"F={len(self.faces)}, E={self.num_edges})")
