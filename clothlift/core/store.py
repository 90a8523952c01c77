"""State stores: simulated cloth states without their images, compact enough to commit (pure numpy).

A dataset of `clothlift.core.storage` holds depth images (64 KB a sample at 128x128); the simulation
behind them is what costs (seconds a state against milliseconds a render). A *state store* keeps only the
simulated states, vertex positions quantised to 0.1 mm (about 1.6 KB a state compressed), and
`cloth_env.data.views` renders them, as many views a state as wanted, into an ordinary dataset in a local
cache. A store grows by whole shards and is only ever added to, so that it can be committed and grown by
later runs of the same generation::

    DIR/
      states.json            format version, source (seed, generator config), grid, shards with checksums
      states_00000.npz       vertex_deltas (N, n, n, 3) int16, 0.1 mm: each vertex relative to its
      states_00001.npz       left neighbour in its grid row (the first of a row to 0); action (N, 2, 5)
      ...                    float32; sequence (N,) int64; step (N,) int64; cloth_side (N,), material (N, 6)
                             float32 (as in a dataset shard; format 2, a format-1 store has one cloth)

Store shard ``k`` holds exactly the states of shard ``k`` of the dataset it was made from, so a state
can be re-simulated from the seed, its shard index and the generator config (`compact_dataset`), and
splits are the dataset's own (by sequence, `storage.split_of_sequence`).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from clothlift.core import storage
from clothlift.core.files import file_sha256, read_versioned_json, write_json_atomic, write_npz_atomic

FORMAT_VERSION = 2
READS_VERSIONS = (1, 2)
STATES_NAME = "states.json"
QUANTUM = 1e-4
"""Vertex position step in metres (0.1 mm)."""
_KEYS = {"vertex_deltas": np.int16, "action": np.float32, "sequence": np.int64, "step": np.int64}
CLOTH_KEYS = ("cloth_side", "material")
"""The per-state cloth arrays of a format-2 store (a store keeps states, not views: no cameras)."""


def states_shard_name(index: int) -> str:
    return f"states_{index:05d}.npz"


def encode_vertices(vertices: np.ndarray, grid_n: int) -> np.ndarray:
    """``(N, V, 3)`` float metres -> ``(N, grid_n, grid_n, 3)`` int16 row deltas in `QUANTUM` units.

    Positions are quantised first and the deltas taken of the integers, so decoding is exact up to the
    quantisation (at most 0.05 mm a coordinate). Raises ValueError for a vertex beyond +-3.2 m.
    """
    q = np.round(np.asarray(vertices, np.float64) / QUANTUM)
    if np.abs(q).max(initial=0) > np.iinfo(np.int16).max:
        raise ValueError("a vertex lies more than 3.2 m from the origin: not a cloth on the table")
    grid = q.reshape(len(q), grid_n, grid_n, 3)
    return np.diff(grid, axis=2, prepend=0).astype(np.int16)


def decode_vertices(deltas: np.ndarray) -> np.ndarray:
    """Inverse of `encode_vertices`: ``(N, n, n, 3)`` int16 -> ``(N, n * n, 3)`` float32 metres."""
    grid = np.cumsum(deltas.astype(np.int64), axis=2)
    return (grid.reshape(len(grid), -1, 3) * QUANTUM).astype(np.float32)


def write_states_shard(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write one store shard atomically (compressed), from ``vertex_deltas``, ``action``, ``sequence``, ``step``
    and, when given, the `CLOTH_KEYS` arrays."""
    keys = {**_KEYS, **{k: storage.SHARD_KEYS[k] for k in CLOTH_KEYS if k in arrays}}
    write_npz_atomic(path, {k: np.ascontiguousarray(arrays[k], dtype=d) for k, d in keys.items()}, compressed=True)


def read_states_shard(path: Path, expected_sha256: str | None = None) -> dict[str, np.ndarray]:
    """One store shard with ``vertices`` ``(N, V, 3)`` float32 metres decoded; `DatasetError` when bad."""
    path = Path(path)
    if expected_sha256 is not None and (not path.is_file() or file_sha256(path) != expected_sha256):
        raise storage.DatasetError(f"state shard {path} is missing or does not match its checksum in "
                                   f"{STATES_NAME}; restore it from version control")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in (*_KEYS, *(k for k in CLOTH_KEYS if k in z.files))}
    except (zipfile.BadZipFile, OSError, ValueError, KeyError, EOFError) as err:
        raise storage.DatasetError(f"state shard {path} is truncated or corrupt ({err})") from err
    arrays["vertices"] = decode_vertices(arrays.pop("vertex_deltas"))
    return arrays


def compact_dataset(source: str | os.PathLike, out: str | os.PathLike) -> dict[str, Any]:
    """Add the whole shards of a generated dataset ``source`` that ``out`` lacks to the state store ``out``.

    ``source`` may still be generating: its ``generation.json`` names the seed and config, and only its
    complete shards of the full shard size are taken (a short last shard would change when the dataset
    grows). A store only ever gains shards: one made from another seed or config is refused, and the
    shards it holds are never rewritten. Returns the store's ``states.json`` content.
    """
    source, out = Path(source), Path(out)
    request_path = source / storage.GENERATION_NAME
    if not request_path.is_file():
        raise storage.DatasetError(f"{source} has no {storage.GENERATION_NAME}: not a `clothlift generate` directory")
    request = json.loads(request_path.read_text())
    if "generator" not in request:
        raise storage.DatasetError(f"{source} was written by `clothlift collect` ({request.get('env')}, policy "
                                   f"{request.get('policy')}), not `clothlift generate`: a state store re-renders "
                                   "the generator's scene, so compact only generated datasets; train on this one "
                                   "directly (`clothlift train --data` it)")
    generator = request["generator"]
    shard_size, cloth = int(generator["shard_size"]), generator["scene"]["cloth"]
    grid_n = int(cloth["grid_n"])
    out.mkdir(parents=True, exist_ok=True)
    index_path = out / STATES_NAME
    if index_path.exists():
        index = read_states_index(out)
        if index["seed"] != request["seed"] or index["generator"] != generator:
            raise ValueError(f"{out} holds states of another seed or generator config than {source}; "
                             "compact into another directory")
        if index.get("physics") != request.get("physics"):
            raise ValueError(f"{out} holds states simulated with other physics ({index.get('physics')}) than "
                             f"{source} ({request.get('physics')}); compact into another directory")
    else:
        index = {"format_version": FORMAT_VERSION, "seed": request["seed"], "generator": generator,
                 "physics": request.get("physics"),
                 "grid_n": grid_n, "cloth_side": cloth["side"], "cloth_radius": cloth["radius"],
                 "quantum_m": QUANTUM, "shard_size": shard_size, "source": "clothlift generate",
                 "num_states": 0, "shards": []}
    have = {entry["index"] for entry in index["shards"]}
    for path in sorted(source.glob("shard_*.npz")):
        k = int(path.stem.split("_")[1])
        if k in have:
            continue
        arrays = storage.read_shard(path)
        if len(arrays["depth"]) != shard_size:
            continue
        deltas = encode_vertices(arrays["vertices"], grid_n)
        name = states_shard_name(k)
        write_states_shard(out / name, {"vertex_deltas": deltas, **{key: arrays[key] for key in
                                                                     ("action", "sequence", "step", *CLOTH_KEYS)
                                                                     if key in arrays}})
        index["shards"].append({"index": k, "file": name, "samples": shard_size, "sha256": file_sha256(out / name)})
    index["shards"].sort(key=lambda entry: entry["index"])
    index["num_states"] = sum(entry["samples"] for entry in index["shards"])
    write_json_atomic(index_path, index)
    return index


def save_states(directory: str | os.PathLike, vertices: np.ndarray, source: dict[str, Any]) -> dict[str, Any]:
    """Write ``vertices (N, V, 3)`` metres as a one-shard state store made by something other than
    `compact_dataset` (``source`` says what: a name and its seed, recorded in ``states.json``).

    Such a store has no generator config: it can be read (`open_states`) and placed, not split or grown.
    Refuses to overwrite a store.
    """
    directory = Path(directory)
    if (directory / STATES_NAME).exists():
        raise ValueError(f"{directory} already holds a state store; write into another directory")
    vertices = np.asarray(vertices, dtype=np.float32)
    n, v = len(vertices), vertices.shape[1]
    grid_n = int(round(np.sqrt(v)))
    directory.mkdir(parents=True, exist_ok=True)
    name = states_shard_name(0)
    write_states_shard(directory / name, {"vertex_deltas": encode_vertices(vertices, grid_n),
                                          "action": np.full((n, 2, 5), np.nan, np.float32),
                                          "sequence": np.arange(n), "step": np.zeros(n, np.int64)})
    index = {"format_version": FORMAT_VERSION, "seed": source.get("seed"), "generator": None, "grid_n": grid_n,
             "quantum_m": QUANTUM, "shard_size": n, "source": source, "num_states": n,
             "shards": [{"index": 0, "file": name, "samples": n, "sha256": file_sha256(directory / name)}]}
    write_json_atomic(directory / STATES_NAME, index)
    return index


def read_states_index(directory: Path) -> dict[str, Any]:
    """A state store's ``states.json``, checked for this format version; `DatasetError` otherwise."""
    path = Path(directory) / STATES_NAME
    return read_versioned_json(path, what="state store index", version=READS_VERSIONS, error=storage.DatasetError,
                               missing=f"{path} not found: is {directory} a clothlift state store?")


@dataclass(frozen=True)
class StateStore:
    """Every state of a store, loaded and checksum-verified.

    Attributes:
        index: the ``states.json`` content.
        vertices: ``(N, V, 3)`` float32 world-frame metres, row-major grid order.
        action: ``(N, 2, 5)`` float32, the action that led to each state (`clothlift.core.storage`).
        sequence: ``(N,)`` global sequence ids; ``step``: ``(N,)`` index inside the sequence.
        shard: ``(N,)`` the store shard (= generated shard) each state belongs to.
        cloth_side: ``(N,)`` float32, each state's cloth side (m).
        material: ``(N, 6)`` float32, each state's material (`storage.MATERIAL_KEYS`).
    """

    index: dict[str, Any]
    vertices: np.ndarray
    action: np.ndarray
    sequence: np.ndarray
    step: np.ndarray
    shard: np.ndarray
    cloth_side: np.ndarray
    material: np.ndarray

    def __len__(self) -> int:
        return len(self.vertices)

    def split_of(self, i: int) -> str:
        """The split of state ``i`` (the generated dataset's: by sequence)."""
        fractions = tuple(self.index["generator"]["split_fractions"])
        return storage.split_of_sequence(self.index["seed"], int(self.sequence[i]), fractions)


def open_states(directory: str | os.PathLike) -> StateStore:
    """Load a state store written by `compact_dataset`."""
    directory = Path(directory)
    index = read_states_index(directory)
    parts = [storage.shard_defaults(read_states_shard(directory / e["file"], e["sha256"]), index)
             for e in index["shards"]]
    if not parts:
        raise storage.DatasetError(f"state store {directory} holds no shards")
    shard = np.concatenate([np.full(e["samples"], e["index"]) for e in index["shards"]])
    vertices, action, sequence, step, cloth_side, material = (
        np.concatenate([p[k] for p in parts]) for k in ("vertices", "action", "sequence", "step", *CLOTH_KEYS))
    return StateStore(index, vertices, action, sequence, step, shard=shard, cloth_side=cloth_side,
                      material=material)
