"""`clothlift stats`: how wrinkled a dataset or a state store is, whether overlapping layers interpenetrate, and
the distribution of its cloths where each sequence drew its own."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from clothlift.core.camera import CameraModel
from clothlift.core.coverage import coverage_ratio
from clothlift.core.grid import TemplateGraph
from clothlift.core.storage import MATERIAL_KEYS

if TYPE_CHECKING:
    from clothlift.core.store import StateStore


class Samples(Protocol):
    """What `dataset_stats` reads: a `clothlift.core.storage.ClothDataset`, or a state store (`store_stats`)."""

    @property
    def grid_n(self) -> int: ...

    @property
    def camera(self) -> CameraModel | None: ...

    def __len__(self) -> int: ...

    def __getitem__(self, i: int) -> Any: ...


def layer_separation(vertices: np.ndarray, grid_n: int, spacing: float) -> np.ndarray:
    """Distances ``(P,)`` (m) between vertex pairs of *different layers* that overlap in (x, y).

    A pair overlaps when the two vertices are closer than half an edge horizontally while being more than
    two grid steps apart on the cloth (so they are not neighbours on one smooth layer). For stacked
    horizontal layers the distance is their vertical gap; for steep layers side by side it is their
    sideways gap. Separated layers are about two flex radii apart; much less means interpenetration.

    Args:
        vertices: ``(V, 3)`` metres, row-major grid order.
    """
    rows, cols = np.divmod(np.arange(grid_n * grid_n), grid_n)
    diff = vertices[:, None, :2] - vertices[None, :, :2]
    close = np.einsum("ijk,ijk->ij", diff, diff) < (0.5 * spacing) ** 2
    apart = np.maximum(np.abs(rows[:, None] - rows[None, :]), np.abs(cols[:, None] - cols[None, :])) > 2
    i, j = np.nonzero(np.triu(close & apart, 1))
    return np.linalg.norm(vertices[i] - vertices[j], axis=1)


def dataset_stats(data: Samples, lifted_threshold: float = 0.01) -> dict[str, Any]:
    """Wrinkle and interpenetration figures over every sample of ``data``.

    Returns:
        ``share_wrinkled``: share of samples with a vertex higher than ``lifted_threshold`` (m) above the
        table; ``overlap_pairs``: overlapping vertex pairs of different layers (see `layer_separation`);
        ``share_pairs_closer_than_radius``: of those, the share closer than one flex radius
        (interpenetration: separated layers are about two radii apart); ``min_vertex_z_m`` (the lowest
        vertex centre), ``min_vertex_z_sample`` (its sample index, for ``clothlift show``) and
        ``samples_below_radius`` (samples with a vertex centre more than one flex radius below the
        table top); height percentiles; coverage percentiles (projected area over the flat cloth's,
        `clothlift.core.coverage.coverage_ratio`); ``share_in_view``: share of samples whose vertices all project
        inside the image; ``max_edge_stretch_percentiles_50_90_100``: of each sample's longest mesh edge
        over its rest length, and ``max_edge_stretch_sample``, the sample with the longest; where the samples'
        cloths differ, ``cloths``: the 0/10/50/90/100th percentiles of their sides (m) and of every material field
        (`clothlift.core.storage.MATERIAL_KEYS`).
    """
    n, camera = data.grid_n, data.camera
    heights, lowest, gaps, stretch, visible, radii, gap_radii, cloths, coverage = [], [], [], [], [], [], [], [], []
    templates: dict[float, TemplateGraph] = {}
    for i in range(len(data)):
        sample = data[i]  # its own cloth: side and contact radius (a format-1 dataset's are the manifest's)
        v, side, radius = sample.vertices, float(sample.cloth_side), float(sample.material[-1])
        template = templates.setdefault(side, TemplateGraph(n, side))
        stretch.append(float(template.edge_stretch(v).max()))
        visible.append(camera is None or camera.in_view(v))
        heights.append(float(v[:, 2].max()))
        coverage.append(coverage_ratio(v, n, side))
        lowest.append(float(v[:, 2].min()))
        gaps.append(layer_separation(v, n, side / (n - 1)))
        radii.append(radius)
        gap_radii.append(np.full(len(gaps[-1]), radius))
        cloths.append([side, *np.asarray(sample.material, dtype=np.float64).tolist()])
    gaps_all = np.concatenate(gaps) if gaps else np.zeros(0)
    gap_radius = np.concatenate(gap_radii) if gap_radii else np.zeros(0)
    heights_arr, radius_arr = np.asarray(heights), np.asarray(radii)
    return {
        "samples": len(data),
        "share_wrinkled": float(np.mean(heights_arr > lifted_threshold + radius_arr)),
        "max_height_m_percentiles_10_50_90": np.percentile(heights_arr, [10, 50, 90]).round(4).tolist(),
        "coverage_percentiles_10_50_90": np.percentile(coverage, [10, 50, 90]).round(4).tolist() if coverage else None,
        "min_vertex_z_m": min(lowest, default=np.inf),
        "min_vertex_z_sample": int(np.argmin(lowest)) if lowest else None,
        "samples_below_radius": int(np.sum(np.asarray(lowest) < -radius_arr)),
        "overlap_pairs": int(len(gaps_all)),
        "share_samples_with_overlap": float(np.mean([len(g) > 0 for g in gaps])),
        "share_pairs_closer_than_radius": float(np.mean(gaps_all < gap_radius)) if len(gaps_all) else 0.0,
        "median_layer_gap_m": float(np.median(gaps_all)) if len(gaps_all) else None,
        "share_in_view": float(np.mean(visible)),
        "max_edge_stretch_percentiles_50_90_100": np.percentile(stretch, [50, 90, 100]).round(4).tolist(),
        "max_edge_stretch_sample": int(np.argmax(stretch)) if stretch else None,
        **cloth_distribution(np.asarray(cloths)),
    }


def cloth_distribution(cloths: np.ndarray) -> dict[str, Any]:
    """``{"cloths": {"side_m": [p0, p10, p50, p90, p100], "bending": [...], ...}}`` of ``cloths`` ``(N, 1 + 6)``
    (side, then `MATERIAL_KEYS`) where they differ; ``{}`` when every sample has the same cloth."""
    if len(cloths) == 0 or np.all(cloths == cloths[:1]):
        return {}
    names = ("side_m", *MATERIAL_KEYS)
    return {"cloths": {name: [float(f"{x:.4g}") for x in np.percentile(cloths[:, k], [0, 10, 50, 90, 100])]
                       for k, name in enumerate(names)}}


@dataclass
class _StoreSamples:
    """A state store's states as `dataset_stats` reads a dataset's samples."""

    store: StateStore
    grid_n: int
    camera: CameraModel | None

    def __len__(self) -> int:
        return len(self.store)

    def __getitem__(self, i: int) -> SimpleNamespace:
        store = self.store
        return SimpleNamespace(vertices=store.vertices[i], cloth_side=store.cloth_side[i], material=store.material[i])


def store_stats(directory: str | os.PathLike, lifted_threshold: float = 0.01) -> dict[str, Any]:
    """`dataset_stats` of a state store (`clothlift.core.store`): its states, seen by its generator's camera."""
    from cloth_env.data.generator import generator_from_dict
    from cloth_env.sim.camera import camera_model
    from clothlift.core.store import open_states

    store = open_states(Path(directory))
    camera = camera_model(generator_from_dict(store.index["generator"]).scene.camera)
    return dataset_stats(_StoreSamples(store, int(store.index["grid_n"]), camera), lifted_threshold)
