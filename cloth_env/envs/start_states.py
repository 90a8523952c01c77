"""Start states of the cloth tasks: crumpled cloths from the random pick-lift-drag-release generator.

Every `cloth_env.envs.base.ClothEnv` starts an episode from a settled, crumpled cloth made by
`cloth_env.data.generator.apply_action_in_view` (1 to 4 actions from the flat cloth, each kept in the
camera's view, as in the dataset). Generating one costs several simulated seconds (about 5 to 10 s of
wall time on one core), so by default the states come from a *pool* that is generated on first use and
cached on disk. The ``start_states`` argument of the environments chooses the source:

- ``"cache"`` (default): a pool of ``pool_size`` states; state ``i`` is the generator sequence seeded by
  ``(pool_seed, i)``, generated the first time an episode draws it and stored as
  ``<cache>/start_states/<key>/state_<i>.npy`` (float32 ``(V, 3)`` metres). ``<cache>`` is
  ``$CLOTHLIFT_CACHE_DIR``, else ``$XDG_CACHE_HOME/clothlift``, else ``~/.cache/clothlift``; ``<key>`` hashes
  the cloth, camera and generator configuration and the pool seed, so another configuration never reads these
  states. A state is the same whether it is read or generated (the environment always places the cloth
  at the stored float32 positions, at rest), so caching never changes an episode. Files are written
  atomically, so parallel workers can share one cache. Fill it ahead of time with
  ``clothlift start-states --count 200 --workers 2``; delete the directory to drop it.
- ``"generate"``: no pool: a new sequence for every reset, seeded from the environment's seeded RNG.
- ``"flat"``: a flat cloth with small wrinkles, moved up to ``FLAT_OFFSET`` on the table (`flat_start_state`),
  drawn from the environment's seeded RNG at every reset (it costs about a simulated second).
- ``"eval"``: the task's shipped evaluation states (`EVAL_SETS`), compact state stores in ``assets/start_states``
  (committed, so an evaluation never builds a pool and reads the same states on every machine).
- a path: a dataset directory written by ``clothlift generate`` or ``clothlift collect`` (its vertices), or
  a ``.npy`` / ``.npz`` file holding ``(N, V, 3)`` float32 vertices (key ``vertices`` in an ``.npz``).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
from collections.abc import Callable
from dataclasses import asdict, replace
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from cloth_env.data.generator import RENAMED, GeneratorConfig, apply_action_in_view
from cloth_env.data.shard_pool import worker_initargs
from cloth_env.sim.camera import camera_model
from cloth_env.sim.config import ClothConfig, SceneConfig
from cloth_env.sim.simulator import ClothSim, SimulationUnstableError, physics_identity
from clothlift.core.files import cache_root
from clothlift.core.store import save_states

SOURCES = ("cache", "generate", "flat", "eval")
FLAT_OFFSET = 0.05
"""Largest move (m) of a ``"flat"`` start state from the table's centre, in x and in y."""
EVAL_DIR = Path(str(files("clothlift.assets") / "start_states"))
EVAL_SETS = {"crumpled": EVAL_DIR / "crumpled_eval", "flat": EVAL_DIR / "flat_eval"}
"""The shipped evaluation start states (state stores): ``crumpled`` (lift, flatten) and ``flat`` (fold)."""
CACHE_VERSION = 2
OLD_NAMES = {new: old for old, new in RENAMED.items()}
ADDED_FIELDS = ("table_friction", "bending", "elastic_thickness", "poisson", "bending_integrator", "bending_substeps",
                "materials", "cloth_sides", "fine_spacing", "fine_substeps", "held_young")
"""Config fields added since the pool keys were first made: left out of a key while at their defaults."""


def _without_added(fields: dict[str, Any], defaults: Any) -> dict[str, Any]:
    return {k: v for k, v in fields.items() if not (k in ADDED_FIELDS and v == asdict(defaults).get(k))}
GENERATION_TRIES = 5
"""Sequences tried (with derived seeds) before a start state is given up as unstable."""


def generate_start_state(sim: ClothSim, config: GeneratorConfig, seed: list[int] | int) -> np.ndarray:
    """Flat cloth, then 1 to 4 random pick-lift-drag-release actions seeded by ``seed``; ``(V, 3)`` float32.

    A sequence that makes the simulation unstable is replaced by the one seeded ``(*seed, try)``.
    """
    base = list(np.atleast_1d(seed).astype(np.int64).tolist())
    view = camera_model(config.scene.camera)
    for attempt in range(GENERATION_TRIES):
        rng = np.random.default_rng(base + [attempt])
        sim.reset()
        try:
            for _ in range(int(rng.integers(config.min_actions, config.max_actions + 1))):
                if apply_action_in_view(sim, config, rng, view) is None:
                    break  # no action kept the cloth in view: keep the state before it
        except SimulationUnstableError:
            continue
        return sim.vertices()
    raise SimulationUnstableError(f"start state {base} made the simulation unstable {GENERATION_TRIES} times")


def flat_start_state(sim: ClothSim, rng: np.random.Generator, max_offset: float = FLAT_OFFSET) -> np.ndarray:
    """A flat cloth with small wrinkles, moved by up to ``max_offset`` (m) in x and y; ``(V, 3)`` float32.

    The flat grid is pushed together by up to 3 % along a random direction, the excess length raised in 1 to
    3 waves across it (so the edges start near rest length), and settles for at most a simulated second: a
    cloth laid down by hand.
    """
    sim.reset()
    v = sim.vertices().astype(np.float64)
    angle = rng.uniform(0.0, np.pi)
    u = np.array([np.cos(angle), np.sin(angle)])
    along = v[:, :2] @ u
    squeeze = rng.uniform(0.0, 0.03)
    waves = rng.integers(1, 4)
    side = sim.cloth.side
    v[:, :2] -= squeeze * along[:, None] * u[None, :]
    # a sin^2 profile of k waves and amplitude a adds about (pi a k)^2 / (4 L) of length over L
    amplitude = 2 * side * np.sqrt(squeeze) / (np.pi * waves)
    v[:, 2] += amplitude * np.sin(np.pi * waves * (along / side + 0.5)) ** 2
    v[:, :2] += rng.uniform(-max_offset, max_offset, 2)
    sim.set_state(v)
    sim.settle(1.0, 0.02)
    return sim.vertices()


def load_vertices(path: str | os.PathLike, num_vertices: int, cloth_side: float | None = None) -> np.ndarray:
    """``(N, V, 3)`` float32 vertices from a dataset directory, a state store (`clothlift.core.store`) or a
    ``.npy`` / ``.npz`` file, checked: against ``cloth_side`` (m) too where the source records its cloths."""
    path = Path(path)
    sides = None
    if path.is_dir() and (path / "states.json").is_file():
        from clothlift.core.store import open_states

        store = open_states(path)
        vertices, sides = store.vertices, store.cloth_side
    elif path.is_dir():
        from clothlift.core.storage import read_manifest, read_shard, shard_defaults

        manifest = read_manifest(path)
        shards = [shard_defaults(read_shard(path / s["file"], s["sha256"]), manifest) for s in manifest["shards"]]
        vertices = np.concatenate([shard["vertices"] for shard in shards])
        sides = np.concatenate([shard["cloth_side"] for shard in shards])
    elif path.suffix == ".npy" and path.is_file():
        vertices = np.load(path, allow_pickle=False)
    elif path.suffix == ".npz" and path.is_file():
        with np.load(path, allow_pickle=False) as z:
            vertices = z["vertices"] if "vertices" in z else z[z.files[0]]
    else:
        raise FileNotFoundError(f"start_states {str(path)!r} is neither {' nor '.join(map(repr, SOURCES))} nor a "
                                "dataset directory or .npy/.npz file of (N, V, 3) vertices")
    vertices = np.asarray(vertices, dtype=np.float32)
    if vertices.ndim != 3 or vertices.shape[1:] != (num_vertices, 3) or len(vertices) == 0:
        raise ValueError(f"start states in {path} have shape {vertices.shape}; this environment's cloth needs "
                         f"(N, {num_vertices}, 3): generate them with the same grid size")
    if not np.isfinite(vertices).all():
        raise ValueError(f"start states in {path} hold NaN or infinite vertices")
    if cloth_side is not None and sides is not None and np.abs(sides - cloth_side).max() > 1e-4:
        other = float(sides[np.argmax(np.abs(sides - cloth_side))])
        raise ValueError(f"start states in {path} include a {other:g} m cloth, and this environment's cloth is "
                         f"{cloth_side:g} m: pass start_states='cache' (generated for its cloth) or states of its size")
    return vertices


class StartStateSource:
    """Where an environment's start states come from (see the module docstring).

    Args:
        source: ``"cache"``, ``"generate"`` or a path.
        generator: the generator configuration; its scene must be the environment's.
        pool_size: states in the ``"cache"`` pool.
        pool_seed: seed of the ``"cache"`` pool.
        num_vertices: the cloth's ``V`` (checks a path source).
    """

    def __init__(self, source: str | os.PathLike, generator: GeneratorConfig, pool_size: int = 200,
                 pool_seed: int = 0, num_vertices: int | None = None):
        self.source, self.generator, self.pool_seed = source, generator, int(pool_seed)
        self._vertices: np.ndarray | None = None
        if source == "cache":
            if pool_size < 1:
                raise ValueError(f"start_pool_size must be at least 1, got {pool_size}")
            self.pool_size: int | None = int(pool_size)
        elif source in ("generate", "flat"):
            self.pool_size = None
        else:
            if source == "eval":
                raise ValueError("start_states='eval' names a task's shipped set: pass the path of one of "
                                 f"{sorted(EVAL_SETS)} (cloth_env.envs.start_states.EVAL_SETS)")
            if generator.draws_cloth:
                raise ValueError(f"a 'random' material or cloth side draws a cloth for each start state, which "
                                 f"start states from {str(source)!r} do not have: use start_states 'cache', "
                                 "'generate' or 'flat'")
            self._vertices = load_vertices(source, num_vertices or generator.scene.cloth.num_vertices,
                                           generator.scene.cloth.side)
            self.pool_size = len(self._vertices)

    @property
    def directory(self) -> Path:
        """The cache directory of this pool (``"cache"`` source)."""
        # the key of a pool does not change with a rename, or with a field added at its default
        cloth = _without_added(asdict(self.generator.scene.cloth), ClothConfig())
        if not self.generator.draws_cloth and self.generator.scene.cloth.bending <= 0:
            cloth.pop("held_plate_substeps", None)  # it changes nothing on a cloth without bending
        gen = {k: v for k, v in asdict(self.generator).items() if k not in ("scene", "shard_size", "split_fractions")}
        gen = {OLD_NAMES.get(k, k): v for k, v in _without_added(gen, GeneratorConfig()).items()}
        key_doc = {"version": CACHE_VERSION, "cloth": cloth, "camera": asdict(self.generator.scene.camera),
                   "generator": gen, "pool_seed": self.pool_seed, "physics": physics_identity()}
        key = hashlib.blake2b(json.dumps(key_doc, sort_keys=True).encode(), digest_size=8).hexdigest()
        return cache_root() / "start_states" / key

    def state(self, sim: ClothSim, index: int) -> np.ndarray:
        """Pool state ``index``: ``(V, 3)`` float32 metres (generated and cached on first use)."""
        if self.pool_size is None:
            raise ValueError(f"start_states={self.source!r} has no pool to index; use a 'cache' or path source")
        if not 0 <= index < self.pool_size:
            raise ValueError(f"start index must be in [0, {self.pool_size}), got {index}")
        if self._vertices is not None:
            return self._vertices[index].copy()
        path = self.directory / f"state_{index:05d}.npy"
        if path.is_file():
            try:
                state = np.load(path, allow_pickle=False)
                if state.shape == (sim.num_vertices, 3) and np.isfinite(state).all():
                    return state.astype(np.float32)
            except (OSError, ValueError):
                pass  # a damaged file: generate it again
        if self.draws_cloth and sim.cloth != self.cloth_of(index):
            raise ValueError(f"pool state {index} is of another cloth than the simulator's: simulate it on "
                             "cloth_of(index)")
        state = generate_start_state(sim, self.generator, [self.pool_seed, index])
        self._write(path, state)
        return state

    @property
    def draws_cloth(self) -> bool:
        """Whether each start state has a cloth of its own (the generator draws materials or sides)."""
        return self.generator.draws_cloth

    def cloth_of(self, index: int) -> ClothConfig:
        """The cloth of pool state ``index``: drawn from ``(pool_seed, index, 0, 1)`` when `draws_cloth`,
        else the scene's."""
        return self.generator.cloth_for(self.pool_seed, index, 0) if self.draws_cloth else self.generator.scene.cloth

    def draw(self, sim: ClothSim | Callable[[ClothConfig], ClothSim], rng: np.random.Generator
             ) -> tuple[np.ndarray, int]:
        """A start state drawn with ``rng``: ``((V, 3) float32, pool index or -1 for 'generate' and 'flat')``.

        ``sim`` is the simulator, or (for a source that `draws_cloth`) a function that returns the simulator of
        a cloth, called with the drawn state's cloth before it is made."""
        def sim_of(cloth: ClothConfig) -> ClothSim:
            return sim if isinstance(sim, ClothSim) else sim(cloth)

        if self.pool_size is None:
            seeded = self.draws_cloth or self.source == "generate"
            seed = [int(s) for s in rng.integers(2**62, size=2)] if seeded else []
            cloth = self.generator.cloth_for(seed[0], seed[1], 1) if self.draws_cloth else self.generator.scene.cloth
            if self.source == "flat":
                return flat_start_state(sim_of(cloth), rng), -1
            return generate_start_state(sim_of(cloth), self.generator, seed), -1
        index = int(rng.integers(self.pool_size))
        return self.state(sim_of(self.cloth_of(index)), index), index

    def _write(self, path: Path, state: np.ndarray) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = path.parent / "config.json"
        if not meta.exists():
            doc = {"pool_seed": self.pool_seed, "generator": asdict(self.generator)}
            tmp = meta.with_name(f"{meta.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(doc, indent=1))
            os.replace(tmp, meta)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npy")
        np.save(tmp, state.astype(np.float32))
        os.replace(tmp, path)


def write_flat_set(out: str | os.PathLike, count: int = 50, seed: int = 0, scene: SceneConfig | None = None) -> Path:
    """Write ``count`` `flat_start_state` states (state ``i`` seeded by ``(seed, i)``) as a state store ``out``."""
    sim = ClothSim(scene or SceneConfig())
    states = np.stack([flat_start_state(sim, np.random.default_rng([seed, i])) for i in range(count)])
    save_states(out, states, {"name": "cloth_env.envs.start_states.flat_start_state", "seed": seed,
                              "cloth": asdict(sim.cloth)})
    return Path(out)


def _fill(job: tuple[GeneratorConfig, int, int, int]) -> int:
    generator, pool_size, pool_seed, index = job
    pool = StartStateSource("cache", generator, pool_size, pool_seed)
    pool.state(ClothSim(generator.scene), index)
    return index


def fill_cache(count: int, pool_seed: int = 0, scene: SceneConfig | None = None,
               generator: GeneratorConfig | None = None, workers: int = 1) -> Path:
    """Generate the first ``count`` states of a ``"cache"`` pool ahead of time; return its directory.

    ``count`` should be the environments' ``start_pool_size`` (default 200) for a full pool.
    """
    generator = generator or GeneratorConfig()
    generator = replace(generator, scene=scene) if scene is not None else generator
    pool = StartStateSource("cache", generator, count, pool_seed)
    jobs = [(generator, count, pool_seed, i) for i in range(count)
            if not (pool.directory / f"state_{i:05d}.npy").is_file()]
    if workers > 1 and len(jobs) > 1:
        with mp.get_context("spawn").Pool(workers, **worker_initargs()) as p:  # workers end with this process
            for _ in p.imap_unordered(_fill, jobs):
                pass
    else:
        for job in jobs:
            _fill(job)
    return pool.directory


StartStates = StartStateSource
"""Deprecated alias of `StartStateSource` (the old name), kept for one release."""
