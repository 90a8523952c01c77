"""Render a state store (`clothlift.core.store`) into an ordinary dataset, several views a state.

A settled cloth moved on the table, turned about the vertical axis or mirrored is another settled cloth
(an isometry: every edge keeps its length, the vertex labels stay), and rendering it costs milliseconds
against the seconds its simulation took. View 0 of a state is the state as simulated; view ``v > 0``
turns it by a uniform yaw about its centroid, mirrors it (``x -> -x`` about the centroid) with
probability ``mirror_prob`` and moves it by up to ``max_shift`` along each table axis, redrawn until the
whole cloth is in the camera's view. The label is the moved state itself and the depth its render: image
and label agree exactly (no settling, so nothing moves between them).

Every view of state ``i`` is seeded from ``(seed, sequence, step)`` of the state, so a view depends only
on its state and the `ViewConfig`. The views of a state share its sequence id, so they fall into its
split. The dataset's manifest records ``num_states`` and ``views_per_state``; samples are state-major. A
view keeps its state's cloth side and material, and is rendered with the state's contact radius (a store of
many cloths renders in one scene: placing a state sets every vertex, whatever the scene's side). With a
``depth_model`` each view is seen by that sensor (`clothlift.core.sensor`), its errors drawn from
``(seed, sequence, step, 1)``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from cloth_env.data.generator import generator_from_dict
from cloth_env.sim.camera import DepthCamera, camera_model
from cloth_env.sim.config import CameraConfig
from cloth_env.sim.simulator import ClothSim
from clothlift.core import storage
from clothlift.core.camera import FLAT_TABLE, CameraModel, rotation_between, table_frame
from clothlift.core.files import cache_root
from clothlift.core.sensor import depth_model as make_depth_model
from clothlift.core.store import open_states, read_states_index

RADIUS = storage.MATERIAL_KEYS.index("radius")


@dataclass(frozen=True)
class ViewConfig:
    """How the views of a state are drawn (lengths in metres)."""

    views: int = 8
    """Views per state (view 0 is the state as simulated)."""
    mirror_prob: float = 0.5
    """Probability that a view ``v > 0`` is mirrored."""
    max_shift: float = 0.1
    """Largest move of a view along each table axis."""
    redraws: int = 20
    """Draws of a view until the cloth lies wholly in the image (then view 0 is used)."""
    seed: int = 0
    """Seed of the view draws."""
    depth_model: str | float | dict[str, Any] | None = None
    """The depth sensor the views are seen with (`clothlift.core.sensor.depth_model`: ``"sensor"``, a dict of
    `SensorModel` fields or a Gaussian std in m); None: ideal depth."""
    camera_heights: tuple[float, float] | None = None
    """Draw each view's camera height (m) in this range; None: the store's camera."""
    camera_tilt_deg: float = 0.0
    """Largest tilt of a view's camera from straight down (degrees, about a random horizontal axis through the
    table's centre, so the camera keeps looking at it)."""
    table_offset: float = 0.0
    """Largest offset (m) of the true table from the rig's z = 0, up or down."""
    table_tilt_deg: float = 0.0
    """Largest tilt of the true table (degrees, about a random horizontal axis)."""

    def __post_init__(self) -> None:
        if self.views < 1 or not 0.0 <= self.mirror_prob <= 1.0 or self.max_shift < 0:
            raise ValueError("need views >= 1, 0 <= mirror_prob <= 1 and max_shift >= 0")
        if self.camera_heights is not None:
            low, high = (float(v) for v in self.camera_heights)
            if not 0.5 <= low <= high <= 3.0:
                raise ValueError(f"camera_heights must be (low, high) with 0.5 <= low <= high <= 3 m, got "
                                 f"{self.camera_heights}")
            object.__setattr__(self, "camera_heights", (low, high))
        if not (0 <= self.camera_tilt_deg <= 30 and 0 <= self.table_tilt_deg <= 15 and 0 <= self.table_offset <= 0.05):
            raise ValueError("need camera_tilt_deg in [0, 30], table_tilt_deg in [0, 15] and table_offset in "
                             "[0, 0.05] m")

    @property
    def draws_rig(self) -> bool:
        """Whether the views draw their camera and table."""
        return (self.camera_heights is not None or self.camera_tilt_deg > 0 or self.table_offset > 0
                or self.table_tilt_deg > 0)
        make_depth_model(self.depth_model)  # a clear error for a bad model, before anything is rendered


def view_of(vertices: np.ndarray, yaw: float, mirror: bool, shift: tuple[float, float]) -> np.ndarray:
    """``(V, 3)`` metres moved as one view: mirrored (x about the centroid), turned by ``yaw`` (radians)
    about the vertical axis through the xy centroid, then moved by ``shift`` on the table."""
    v = np.asarray(vertices, dtype=np.float64).copy()
    centre = v[:, :2].mean(axis=0)
    xy = v[:, :2] - centre
    if mirror:
        xy[:, 0] = -xy[:, 0]
    c, s = np.cos(yaw), np.sin(yaw)
    v[:, :2] = xy @ np.array([[c, s], [-s, c]]) + centre + np.asarray(shift)
    return v.astype(np.float32)


def draw_views(vertices: np.ndarray, config: ViewConfig, rng: np.random.Generator, in_view: Any) -> np.ndarray:
    """``(views, V, 3)``: view 0 the state, the others drawn (see the module docstring); ``in_view(v)``
    says whether a ``(V, 3)`` state lies wholly in the image."""
    out = [np.asarray(vertices, np.float32)]
    for _ in range(config.views - 1):
        view = out[0]
        for _ in range(config.redraws):
            candidate = view_of(out[0], rng.uniform(0, 2 * np.pi), bool(rng.random() < config.mirror_prob),
                                tuple(rng.uniform(-config.max_shift, config.max_shift, 2)))
            if in_view(candidate):
                view = candidate
                break
        out.append(view)
    return np.stack(out)


RIG_TABLE_HALF = 3.0
"""Half side (m) of the table the views with drawn cameras are rendered on (a view that sees past it is redrawn)."""
REAL_RIG: dict[str, Any] = {"camera_heights": (1.0, 1.8), "camera_tilt_deg": 10.0, "table_offset": 0.01,
                            "table_tilt_deg": 5.0}
"""The camera and table draws of ``clothlift render --real-rig``: what a real rig's calibration leaves open."""


def _from_rig(plane: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid map ``(rotation, translation)`` from the rig's frame into the table's (inverse of
    `clothlift.core.camera.table_frame`)."""
    rotation, translation = table_frame(plane)
    return rotation.T, -rotation.T @ translation


def _tilt(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """A rotation ``(3, 3)`` by an angle uniform in [0, max_deg] about a uniformly turned horizontal axis."""
    azimuth, angle = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(0, max_deg))
    normal = np.array([np.sin(angle) * np.cos(azimuth), np.sin(angle) * np.sin(azimuth), np.cos(angle)])
    return rotation_between(np.array([0.0, 0.0, 1.0]), normal)


def draw_rig(nominal: CameraModel, config: ViewConfig, rng: np.random.Generator) -> tuple[CameraModel, np.ndarray]:
    """One view's camera as the rig knows it and the true table plane ``(nx, ny, nz, d)`` in the rig's frame:
    the camera at a drawn height over the table's centre, tilted about it; the table offset and tilted."""
    height = rng.uniform(*config.camera_heights) if config.camera_heights is not None else nominal.position[2]
    camera = replace(nominal, position=(0.0, 0.0, float(height))).moved(_tilt(rng, config.camera_tilt_deg),
                                                                         np.zeros(3))
    normal = _tilt(rng, config.table_tilt_deg)[:, 2]
    offset = rng.uniform(-config.table_offset, config.table_offset)
    return camera, np.array([*normal, normal[2] * offset])


def _on_table(camera: CameraModel, half: float) -> bool:
    """Whether every image corner's ray meets the table top (z = 0) within ``half`` (m) of its centre."""
    corners = np.array([[0.0, 0.0], [camera.width, 0.0], [0.0, camera.height], [camera.width, camera.height]])
    rotation, origin = np.asarray(camera.world_from_camera), np.asarray(camera.position)
    rays = np.stack([(corners[:, 0] - camera.cx) / camera.fx, (corners[:, 1] - camera.cy) / camera.fy,
                     np.ones(4)], -1) @ rotation.T
    if (rays[:, 2] >= 0).any():
        return False
    hits = origin[:2] + rays[:, :2] * (-origin[2] / rays[:, 2])[:, None]
    return bool((np.abs(hits) <= half).all())


def _request(index: dict[str, Any], config: ViewConfig, camera: CameraConfig) -> dict[str, Any]:
    """What a rendered dataset depends on besides the store's shards (which only grow): the store's source and
    physics (`physics_identity`, None for a store from before it was recorded), the views and the camera."""
    added = {"depth_model": None, "camera_heights": None, "camera_tilt_deg": 0.0, "table_offset": 0.0,
             "table_tilt_deg": 0.0}
    views = {k: v for k, v in asdict(config).items() if not (k in added and v == added[k])}  # as before them
    request = {"seed": index["seed"], "generator": index["generator"], "views": views, "camera": asdict(camera)}
    if index.get("physics") is not None:  # a store from before physics was recorded keeps its views' request
        request["physics"] = index["physics"]
    return request


def _redraws_before(out: Path) -> int:
    """The camera and table redraws of the shards already rendered into ``out`` (its manifest's; 0 without one)."""
    try:
        return int(storage.read_manifest(out).get("rig_redraws", 0))
    except storage.DatasetError:
        return 0


def views_cache_dir(store: str | os.PathLike, config: ViewConfig | None = None, camera: CameraConfig | None = None
                    ) -> Path:
    """Where `render_views` puts a store's views by default: ``cache_root()/views/<hash>`` of `_request`, the
    same directory as the store grows (its new shards are rendered there, the old ones kept)."""
    index = read_states_index(Path(store))
    camera = camera or generator_from_dict(index["generator"]).scene.camera
    text = json.dumps(_request(index, config or ViewConfig(), camera), sort_keys=True, default=str)
    return cache_root() / "views" / hashlib.sha256(text.encode()).hexdigest()[:16]


def render_views(store: str | os.PathLike, out: str | os.PathLike | None = None, config: ViewConfig | None = None,
                 camera: CameraConfig | None = None, show_progress: bool = True) -> dict[str, Any]:
    """Render every state of ``store`` as ``config.views`` views into the dataset ``out`` (resumable by shard).

    Args:
        store: a state store directory.
        out: the dataset directory to write (`clothlift.core.storage` format, one shard per store shard);
            None: `views_cache_dir`. Rerun after the store grew, it renders only the new shards.
        config: the views (defaults if None).
        camera: the depth camera; None: the one of the store's generator config.

    Returns:
        The dataset's manifest (its ``directory`` names where it was written).
    """
    config = config or ViewConfig()
    states = open_states(store)
    generator = generator_from_dict(states.index["generator"])
    scene = generator.scene if camera is None else replace(generator.scene, camera=camera)
    out = Path(out) if out is not None else views_cache_dir(store, config, scene.camera)
    out.mkdir(parents=True, exist_ok=True)
    storage.check_or_write_request(out, _request(states.index, config, scene.camera))
    render_scene = scene
    if config.draws_rig:  # a tilted or higher camera sees more of the table than the default one
        render_scene = replace(scene, cloth=replace(scene.cloth, table_half_size=RIG_TABLE_HALF))
    sim = ClothSim(render_scene)
    depth_camera = DepthCamera(sim.model, scene.camera)
    pinhole = depth_camera.pinhole
    names = []
    shards = sorted(set(states.shard.tolist()))
    bar = tqdm(total=len(states) * config.views, unit="view", disable=not show_progress, desc="render")
    sensor = make_depth_model(config.depth_model)
    redraws = _redraws_before(out)
    for k in shards:
        name = storage.shard_name(k)
        names.append(name)
        rows = np.flatnonzero(states.shard == k)
        if (out / name).exists():
            try:
                if len(storage.read_shard(out / name)["depth"]) == len(rows) * config.views:
                    bar.update(len(rows) * config.views)
                    continue
            except storage.DatasetError:
                pass
        arrays: dict[str, list] = {key: [] for key in storage.SHARD_KEYS}
        for i in rows:
            rng = np.random.default_rng([config.seed, int(states.sequence[i]), int(states.step[i])])
            noise = np.random.default_rng([config.seed, int(states.sequence[i]), int(states.step[i]), 1])
            rig = np.random.default_rng([config.seed, int(states.sequence[i]), int(states.step[i]), 2])
            sim.model.flex_radius[:] = states.material[i, RADIUS]  # the state's layer thickness, as rendered
            for view in draw_views(states.vertices[i], config, rng, pinhole.in_view):
                sim.set_state(view)
                seen_by, plane = pinhole, np.asarray(FLAT_TABLE)
                if config.draws_rig:
                    for _ in range(config.redraws):
                        seen_by, plane = draw_rig(pinhole, config, rig)
                        seen = seen_by.moved(*_from_rig(plane))  # the camera in the table's frame
                        if seen.in_view(view) and _on_table(seen, RIG_TABLE_HALF):
                            break
                        redraws += 1
                    else:
                        seen_by, plane = pinhole, np.asarray(FLAT_TABLE)
                    depth_camera.place(sim.model, sim.data, seen_by.moved(*_from_rig(plane)))
                depth = depth_camera.render(sim.data)
                if sensor is not None:
                    depth = sensor.apply(depth, noise)
                for key, value in (("depth", depth), ("vertices", view),
                                   ("action", states.action[i]), ("sequence", states.sequence[i]),
                                   ("step", states.step[i]), ("cloth_side", states.cloth_side[i]),
                                   ("material", states.material[i]), ("camera", seen_by.pack()),
                                   ("table_plane", plane)):
                    arrays[key].append(value)
                bar.update(1)
        storage.write_shard(out / name, {key: np.stack(value) for key, value in arrays.items()})
    bar.close()
    depth_camera.close()
    cloth = scene.cloth
    manifest = storage.build_manifest(out, names, states.index["seed"], generator.split_fractions,
                                      grid_n=cloth.grid_n, cloth_side=cloth.side, cloth_radius=cloth.radius,
                                      camera=camera_model(scene.camera).to_dict(), generator=states.index["generator"],
                                      source="clothlift render", num_states=len(states),
                                      views_per_state=config.views, views=asdict(config), rig_redraws=redraws)
    storage.write_manifest(out, manifest)
    return {**manifest, "directory": str(out)}
