"""The random pick-lift-drag-release generator (thesis sec. 3.4) and sharded dataset generation.

A *sequence* starts from the flat cloth and applies 1 to 4 random actions; the settled state after each
action is one sample. Shard ``k`` holds the samples of sequences ``k * SEQUENCES_PER_SHARD + j`` (j = 0, 1,
...), each seeded from ``(seed, k, j)`` only, so the data does not depend on the worker count and an
interrupted run resumes by generating just the shards whose files are missing.

With ``materials`` and ``cloth_sides`` a sequence also draws its cloth: a material (`MaterialRanges`) and a
side, from ``(seed, k, j, 1)``, a stream of its own (the actions of a sequence are those it would draw on any
cloth). The generator's lengths (lifts, drags, workspace) are given for the 0.5 m cloth and scale with its side.
Every sample records its cloth's side and material (`clothlift.core.storage` format 2).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from cloth_env.data.ray_pool import require_ray, run_shard_jobs
from cloth_env.data.shard_pool import ShardJob
from cloth_env.sim.camera import DepthCamera, camera_model
from cloth_env.sim.config import ClothConfig, SceneConfig, scene_from_dict, tuples_from_lists
from cloth_env.sim.material import (
    Material,
    MaterialRanges,
    material_ranges,
    material_record,
    parse_side_range,
    size_scale,
)
from cloth_env.sim.simulator import ClothSim, SimulationUnstableError, physics_identity
from clothlift.core import parts, storage
from clothlift.core.camera import CameraModel

SEQUENCES_PER_SHARD = 1000
"""Sequence-id stride between shards (a shard never holds more sequences than this)."""


@dataclass(frozen=True)
class GeneratorConfig:
    """Every parameter of the random pick-lift-drag-release generator (lengths m, speeds m/s)."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    """The cloth, physics and camera."""
    min_actions: int = 1
    """Fewest actions in a sequence."""
    max_actions: int = 4
    """Most actions in a sequence (uniform in [min_actions, max_actions])."""
    two_gripper_share: float = 0.2
    """Share of actions done with two grippers at two random pick points."""
    lift_min: float = 0.05
    """Lowest lift height above the cloth's current top vertex."""
    lift_max: float = 0.30
    """Highest lift height above the cloth's current top vertex."""
    drag_max: float = 0.25
    """Largest horizontal drag length (direction uniform)."""
    workspace: float = 0.2
    """Drag targets are clipped to |x|, |y| <= workspace, so the cloth stays near the table centre."""
    redraws: int = 10
    """An action whose settled cloth has a vertex outside the camera image, or an edge longer than
    ``max_settled_stretch``, is undone and drawn again, up to this many times (then the sequence ends),
    so every sample shows the whole cloth."""
    max_settled_stretch: float = 1.10
    """Longest edge over its rest length that a settled sample may have (a fold pinched between layers can
    stretch an edge beyond it; `docs/results.md` measures how often)."""
    speed: float = 0.5
    """Gripper speed while lifting and dragging."""
    settle_max_time: float = 2.0
    """Cap on settling after a release (simulated s)."""
    settle_speed_tol: float = 0.02
    """Settled when no vertex moved faster than this on average over 0.1 s."""
    settle_noslip_speed: float = 0.3
    """Noslip stays off after a release until no vertex moves faster than this (m/s, over 0.1 s); see
    `ClothSim.settle`."""
    shard_size: int = 50
    """Samples per shard file."""
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    """(train, val, test) shares of sequences."""
    materials: MaterialRanges | None = None
    """Draw each sequence's material from these ranges; None: every sequence is the scene's cloth."""
    cloth_sides: tuple[float, float] | None = None
    """Draw each sequence's cloth side (m) uniformly from ``(min, max)``; None: the scene's side."""

    def __post_init__(self) -> None:
        if not 1 <= self.min_actions <= self.max_actions:
            raise ValueError("need 1 <= min_actions <= max_actions")
        if not 0.0 <= self.two_gripper_share <= 1.0:
            raise ValueError("two_gripper_share must be in [0, 1]")
        if not 0 < self.lift_min <= self.lift_max or self.drag_max < 0:
            raise ValueError("need 0 < lift_min <= lift_max and drag_max >= 0")
        if self.settle_noslip_speed < self.settle_speed_tol:
            raise ValueError("settle_noslip_speed must be at least settle_speed_tol")
        if self.max_settled_stretch < 1.0:
            raise ValueError("max_settled_stretch must be at least 1 (the rest length)")
        if self.shard_size < 1 or abs(sum(self.split_fractions) - 1.0) > 1e-6:
            raise ValueError("shard_size must be >= 1 and split_fractions must sum to 1")
        if self.materials is not None:
            object.__setattr__(self, "materials", material_ranges(self.materials))
        if self.cloth_sides is not None:
            low, high = self.cloth_sides
            object.__setattr__(self, "cloth_sides", parse_side_range((float(low), float(high))))

    @property
    def draws_cloth(self) -> bool:
        """Whether each sequence draws its own material or side."""
        return self.materials is not None or self.cloth_sides is not None

    def cloth_for(self, seed: int, shard: int, sequence: int) -> ClothConfig:
        """The cloth of sequence ``sequence`` of shard ``shard``: the scene's, or one drawn from
        ``(seed, shard, sequence, 1)`` (material first, then side)."""
        base = self.scene.cloth
        if not self.draws_cloth:
            return base
        rng = np.random.default_rng([seed, shard, sequence, 1])
        material = self.materials.draw(rng) if self.materials is not None else None
        side = float(rng.uniform(*self.cloth_sides)) if self.cloth_sides is not None else base.side
        return (material or Material.of(base)).cloth(side, base)


RENAMED = {"two_handed_share": "two_gripper_share"}
"""Old `GeneratorConfig` field names -> new ones: stored configs that use the old names still load."""


def upgrade_config_dict(d: dict[str, Any]) -> dict[str, Any]:
    """``d`` (a `GeneratorConfig` dict, as stored) with its old field names (`RENAMED`) replaced by the new."""
    return {RENAMED.get(k, k): v for k, v in d.items()}


def upgrade_request(request: dict[str, Any]) -> dict[str, Any]:
    """A stored generation request with its generator config as today's `GeneratorConfig` writes it (old
    field names renamed, fields added since at their defaults)."""
    if isinstance(request.get("generator"), dict):
        config = generator_from_dict(request["generator"])
        return {**request, "generator": json.loads(json.dumps(asdict(config)))}
    return request


def check_physics(out: Path) -> None:
    """Refuse, in one line, to continue the dataset in ``out`` if it was simulated under other physics than this
    installation's (`physics_identity`: MuJoCo's version and the project's stepping); a new directory passes."""
    path = Path(out) / storage.GENERATION_NAME
    if not path.is_file():
        return
    stored, now = json.loads(path.read_text()).get("physics"), physics_identity()
    if stored != now:
        was = (f"MuJoCo {stored.get('mujoco')}, physics revision {stored.get('revision')}" if isinstance(stored, dict)
               else "physics from before clothlift recorded it (MuJoCo 4.0.1 or older)")
        raise ValueError(f"{out} was simulated with {was}; this installation simulates MuJoCo {now['mujoco']}, physics "
                         f"revision {now['revision']}, whose shards would not continue the same dataset: generate into "
                         "another --out, or grow it with the MuJoCo and clothlift that made it")


def generator_from_dict(d: dict[str, Any]) -> GeneratorConfig:
    """A `GeneratorConfig` from its ``dataclasses.asdict`` / JSON form (the ``scene`` key optional; old field
    names load, `RENAMED`)."""
    fields = tuples_from_lists({k: v for k, v in upgrade_config_dict(d).items() if k not in ("scene", "materials")})
    if "scene" in d:
        cloth = d["scene"].get("cloth", {})
        if "held_plate_substeps" not in cloth and (d.get("materials") is not None or cloth.get("bending", 0) > 0):
            cloth = {**cloth, "held_plate_substeps": 0}  # a record from before the field: no substep added
        fields["scene"] = scene_from_dict({**d["scene"], "cloth": cloth})
    if d.get("materials") is not None:
        fields["materials"] = material_ranges(d["materials"])
    return GeneratorConfig(**fields)


def random_action(sim: ClothSim, config: GeneratorConfig, rng: np.random.Generator) -> np.ndarray:
    """Draw one action for the cloth's current state: ``(2, 5)`` float32, rows are grippers
    ``[pick_x, pick_y, lift_height, drag_dx, drag_dy]`` (NaN for an unused gripper); lift and drag lengths
    scale with the cloth's side (`size_scale`)."""
    v, scale = sim.vertices(), size_scale(sim.cloth.side)
    grippers = 2 if rng.random() < config.two_gripper_share else 1
    action = np.full((2, 5), np.nan, dtype=np.float32)
    height = float(v[:, 2].max() + rng.uniform(config.lift_min * scale, config.lift_max * scale))
    angle, length = rng.uniform(0, 2 * np.pi), rng.uniform(0, config.drag_max * scale)
    drag = (length * np.cos(angle), length * np.sin(angle))  # both grippers move together: the cloth between
    for g, vertex in enumerate(rng.choice(len(v), size=grippers, replace=False)):  # them is never torn
        action[g] = [v[vertex, 0], v[vertex, 1], height, *drag]
    return action


def apply_action(sim: ClothSim, action: np.ndarray, config: GeneratorConfig) -> float:
    """Grasp, lift, drag, release and settle; return the settling time (simulated s).

    With two grippers, both rise by the same height, so that the higher one reaches ``lift_height`` and
    they move as one rigid pair throughout: each gripper holds its pinch of cloth at a fixed orientation, so
    bringing two grippers at different heights level would pull the cloth between two nearby pinches long.
    """
    grippers = [h for h in range(2) if np.isfinite(action[h, 0])]
    grasp_points = {h: sim.vertices()[sim.grasp(h, action[h, :2])] for h in grippers}
    rise = max(action[h, 2] for h in grippers) - max(grasp_points[h][2] for h in grippers)
    sim.move({h: (*grasp_points[h][:2], grasp_points[h][2] + rise) for h in grippers}, config.speed)
    # Shorten the shared drag so that every gripper's target stays inside the workspace.
    drag, ws = action[grippers[0], 3:5].astype(np.float64), config.workspace * size_scale(sim.cloth.side)
    for h in grippers:
        start = grasp_points[h][:2]
        for axis in range(2):
            end = start[axis] + drag[axis]
            if abs(end) > ws:
                drag[axis] = np.clip(end, -ws, ws) - start[axis] if abs(start[axis]) <= ws else 0.0
    sim.move({h: (*(grasp_points[h][:2] + drag), grasp_points[h][2] + rise) for h in grippers}, config.speed)
    sim.release()
    return sim.settle(config.settle_max_time, config.settle_speed_tol, noslip_speed=config.settle_noslip_speed)


def apply_action_in_view(sim: ClothSim, config: GeneratorConfig, rng: np.random.Generator,
                         camera: CameraModel) -> np.ndarray | None:
    """Draw and apply random actions until the settled cloth lies wholly inside the image of ``camera``
    (a `CameraModel`) with no edge over ``config.max_settled_stretch``, undoing each one
    that fails; return the kept action, or None after ``1 + config.redraws`` failures (the cloth is then
    back in its state before the call)."""
    before = sim.snapshot()
    limit = config.max_settled_stretch
    for _ in range(1 + config.redraws):
        action = random_action(sim, config, rng)
        apply_action(sim, action, config)
        if camera.in_view(sim.vertices()) and sim.edge_stretch().max() <= limit:
            return action
        sim.restore(before)
    return None


class SceneCache:
    """The simulator and camera of the last cloth a worker simulated, rebuilt when a sequence draws another."""

    def __init__(self, sim: ClothSim, camera: DepthCamera):
        self.sim, self.camera = sim, camera
        self._owned = False

    def get(self, cloth: ClothConfig) -> tuple[ClothSim, DepthCamera]:
        """A simulator and camera of ``cloth`` in the scene's camera."""
        if cloth != self.sim.cloth:
            if self._owned:
                self.camera.close()
            scene = SceneConfig(cloth=cloth, camera=self.sim.config.camera)
            self.sim = ClothSim(scene)
            self.camera, self._owned = DepthCamera(self.sim.model, scene.camera), True
        return self.sim, self.camera

    def close(self) -> None:
        if self._owned:
            self.camera.close()


def generate_shard(sim: ClothSim, camera: DepthCamera, config: GeneratorConfig, seed: int, shard: int,
                   count: int, progress: Any = None) -> tuple[dict[str, np.ndarray], int]:
    """Simulate the ``count`` samples of one shard (``sim`` and ``camera`` are the scene's; a sequence that
    draws another cloth, `GeneratorConfig.cloth_for`, runs on a simulator of its own).

    Returns:
        The shard arrays (see `clothlift.core.storage`) and the number of sequences cut short because the
        simulation became unstable or no action kept the cloth in view (their earlier samples are kept).
    """
    rows: dict[str, list] = {k: [] for k in storage.GENERATED_KEYS}
    view = camera.pinhole
    scenes = SceneCache(sim, camera)
    dropped, j = 0, 0
    try:
        while len(rows["depth"]) < count:
            if j >= SEQUENCES_PER_SHARD:
                raise RuntimeError(f"shard {shard} needs more than {SEQUENCES_PER_SHARD} sequences; lower shard_size")
            rng = np.random.default_rng([seed, shard, j])
            sequence = shard * SEQUENCES_PER_SHARD + j
            sim, camera = scenes.get(config.cloth_for(seed, shard, j))
            material = material_record(sim.cloth)
            j += 1
            sim.reset()
            for step in range(int(rng.integers(config.min_actions, config.max_actions + 1))):
                if len(rows["depth"]) >= count:
                    break
                try:
                    action = apply_action_in_view(sim, config, rng, view)
                except SimulationUnstableError:
                    action = None
                if action is None:
                    dropped += 1
                    break
                for key, value in (("depth", camera.render(sim.data)), ("vertices", sim.vertices()),
                                   ("action", action), ("sequence", sequence), ("step", step),
                                   ("cloth_side", sim.cloth.side), ("material", material)):
                    rows[key].append(value)
                if progress is not None:
                    progress.put(1)
    finally:
        scenes.close()
    return {k: np.stack(v) if k in ("depth", "vertices", "action", "material") else np.asarray(v)
            for k, v in rows.items()}, dropped


# ---------------------------------------------------------------------- multi-process driver
_worker: dict[str, Any] = {}


def _init_worker(config: GeneratorConfig, progress: Any) -> None:
    sim = ClothSim(config.scene)
    _worker.update(sim=sim, camera=DepthCamera(sim.model, config.scene.camera), config=config, progress=progress)


def _run_shard(job: ShardJob) -> tuple[dict[str, np.ndarray], int]:
    return generate_shard(_worker["sim"], _worker["camera"], _worker["config"], job.seed, job.shard, job.count,
                          _worker["progress"])


def generate_dataset(out: str | Path, samples: int, config: GeneratorConfig | None = None, seed: int = 0,
                     workers: int = 1, show_progress: bool = True, shards: tuple[int, int] | None = None,
                     ray_address: str | None = None) -> dict[str, Any]:
    """Generate (or finish generating) a dataset of ``samples`` samples in ``out``.

    Shards already on disk are verified and kept, so the same call after an interruption completes the
    dataset without lost or duplicated samples; a call with a larger ``samples`` grows it.

    Args:
        out: the dataset directory.
        samples: samples of the whole dataset.
        config: the generator (defaults if None).
        seed: the dataset seed; shard ``k`` depends only on it, ``k`` and ``config``.
        workers: parallel simulator processes (the data does not depend on it).
        show_progress: a progress bar on stderr.
        shards: ``(A, B)``: write only shards A to B-1 of the dataset the full call would make, as a part
            (`clothlift.core.parts`) for `merge_parts` to join; None: the whole dataset.
        ray_address: run the shards as Ray tasks (`cloth_env.data.ray_pool`): ``"local"`` starts a local Ray
            instance of ``workers`` CPUs, another value joins that cluster; None: a local process pool.

    Returns:
        The manifest; for a part, its ``part.json`` content.
    """
    config = config or GeneratorConfig()
    if samples < 1 or workers < 1:
        raise ValueError("samples and workers must be at least 1")
    if ray_address is not None:
        require_ray()  # before anything is written or shown
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config_dict = asdict(config)
    check_physics(out)
    storage.check_or_write_request(out, {"seed": seed, "generator": config_dict, "physics": physics_identity()},
                                   upgrade=upgrade_request)
    counts, pending = storage.pending_shards(out, samples, config.shard_size)
    if shards is not None:
        if shards[1] > len(counts):
            raise ValueError(f"shard range {shards[0]}:{shards[1]} goes past the dataset's {len(counts)} shards "
                             f"({samples} samples in shards of {config.shard_size})")
        pending = [(k, count) for k, count in pending if shards[0] <= k < shards[1]]
    todo = [ShardJob(seed, k, count) for k, count in pending]
    started = time.time()
    total = samples if shards is None else sum(counts[shards[0]:shards[1]])
    bar = tqdm(total=total, initial=total - sum(j.count for j in todo), unit="sample", disable=not show_progress,
               desc="generate", smoothing=0.1)
    dropped = 0

    def write(job: ShardJob, result: tuple[dict[str, np.ndarray], int]) -> None:
        nonlocal dropped
        storage.write_shard(out / storage.shard_name(job.shard), result[0])
        dropped += result[1]

    run_shard_jobs(todo, _run_shard, workers, _init_worker, (config,), bar, write, ray_address)
    bar.close()
    fields: dict[str, Any] = dict(grid_n=config.scene.cloth.grid_n, cloth_side=config.scene.cloth.side,
                  cloth_radius=config.scene.cloth.radius, camera=camera_model(config.scene.camera).to_dict(),
                  generator=config_dict, source="clothlift generate")
    if shards is None:
        result = storage.build_manifest(out, [storage.shard_name(k) for k in range(len(counts))], seed,
                                        config.split_fractions, **fields)
        storage.write_manifest(out, result)
    else:
        fields.update(seed=seed, split_fractions=list(config.split_fractions))
        result = parts.write_part(out, shards, samples, config.shard_size, fields)
    if todo and show_progress:
        tqdm.write(f"generated {sum(j.count for j in todo)} samples in {time.time() - started:.0f} s "
                   f"({dropped} sequences cut short by an unstable simulation)")
    return result
