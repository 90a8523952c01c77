"""State stores: a generated dataset compacts to 0.1 mm states that only grow, renders back into views
whose view 0 is the generated sample, and the committed store re-simulates from its seed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cloth_env.data.generator import GeneratorConfig, generate_dataset, generate_shard, generator_from_dict
from cloth_env.data.views import ViewConfig, render_views, view_of
from cloth_env.sim.camera import DepthCamera
from cloth_env.sim.simulator import ClothSim, physics_identity
from clothlift.core.grid import TemplateGraph
from clothlift.core.store import QUANTUM, compact_dataset, open_states, read_states_index
from estimator.dataset import DatasetError, open_dataset

CONFIG = GeneratorConfig(shard_size=1, min_actions=1, max_actions=2)
COMMITTED_STORE = Path(__file__).resolve().parents[2] / "datasets" / "crumpled"


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("states")
    generate_dataset(root / "data", 2, CONFIG, seed=5, show_progress=False)
    return root


def test_a_dataset_compacts_to_quantised_states_and_the_store_only_grows(generated, tmp_path):
    data = open_dataset(generated / "data")
    index = compact_dataset(generated / "data", tmp_path / "store")
    assert index["num_states"] == 2 and [e["index"] for e in index["shards"]] == [0, 1]
    states = open_states(tmp_path / "store")
    truth = np.stack([data[i].vertices for i in range(2)])
    assert np.abs(states.vertices - truth).max() <= QUANTUM / 2 + 1e-6
    assert [states.split_of(i) for i in range(2)] == [_split(data, i) for i in range(2)]
    before = {e["file"]: e["sha256"] for e in index["shards"]}
    again = compact_dataset(generated / "data", tmp_path / "store")  # nothing new: nothing rewritten
    assert {e["file"]: e["sha256"] for e in again["shards"]} == before
    other = tmp_path / "other"
    generate_dataset(other, 1, CONFIG, seed=6, show_progress=False)
    with pytest.raises(ValueError, match="another seed or generator config"):
        compact_dataset(other, tmp_path / "store")
    index_path = tmp_path / "store" / "states.json"
    stored = json.loads(index_path.read_text())
    index_path.write_text(json.dumps({**stored, "physics": None}))  # a store from before physics was recorded
    with pytest.raises(ValueError, match="other physics"):
        compact_dataset(generated / "data", tmp_path / "store")
    index_path.write_text(json.dumps(stored))
    (tmp_path / "store" / "states_00001.npz").write_bytes(b"garbage")
    with pytest.raises(DatasetError, match="states_00001.npz"):
        open_states(tmp_path / "store")


def test_stats_of_a_store_match_its_dataset_and_name_drawn_cloths(generated, tmp_path):
    from cloth_env.data.stats import cloth_distribution, dataset_stats, store_stats

    compact_dataset(generated / "data", tmp_path / "store")
    assert read_states_index(tmp_path / "store")["physics"] == physics_identity()
    of_store, of_data = store_stats(tmp_path / "store"), dataset_stats(open_dataset(generated / "data"))
    assert of_store["samples"] == 2 and "cloths" not in of_store  # one cloth: no distribution
    for key in ("share_wrinkled", "overlap_pairs", "share_in_view", "samples_below_radius"):
        assert of_store[key] == of_data[key], key
    drawn = cloth_distribution(np.array([[0.3, 1e-6, 0.01, 0.6, 0.6, 0.0015, 0.003],
                                         [0.5, 1e-3, 0.06, 0.9, 0.9, 0.0015, 0.004]]))["cloths"]
    assert drawn["side_m"] == [0.3, 0.32, 0.4, 0.48, 0.5] and drawn["bending"][-1] == 1e-3


def _split(data, i):
    return next(name for name, rows in data.manifest["splits"].items() if i in rows)


def test_views_render_back_to_the_generated_samples_and_keep_every_edge(generated, tmp_path):
    compact_dataset(generated / "data", tmp_path / "store")
    config = ViewConfig(views=3, seed=1)
    manifest = render_views(tmp_path / "store", tmp_path / "views", config, show_progress=False)
    assert manifest["num_states"] == 2 and manifest["views_per_state"] == 3 and manifest["num_samples"] == 6
    views, data = open_dataset(tmp_path / "views"), open_dataset(generated / "data")
    template = TemplateGraph(21, 0.5)
    camera = views.camera
    for i in range(2):
        first = views[3 * i]
        off = np.abs(first.depth - data[i].depth)  # view 0: the simulated state, its vertices moved <= 0.05 mm
        assert np.median(off) < 1e-5 and (off > 1e-3).mean() < 0.005  # (a pixel at a fold's edge can jump)
        for v in (1, 2):
            view = views[3 * i + v]
            assert view.sequence == data[i].sequence and camera.in_view(view.vertices)
            np.testing.assert_allclose(template.edge_stretch(view.vertices[None]),
                                       template.edge_stretch(first.vertices[None]), atol=1e-5)
            assert np.abs(view.vertices[:, :2] - first.vertices[:, :2]).max() > 1e-3  # moved
    again = render_views(tmp_path / "store", tmp_path / "views2", config, show_progress=False)
    assert [s["sha256"] for s in again["shards"]] == [s["sha256"] for s in manifest["shards"]]


def test_a_mirrored_view_is_an_isometry_with_the_labels_kept():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(9, 3)).astype(np.float32)
    w = view_of(v, 0.7, True, (0.05, -0.02))
    pairs = np.triu_indices(9, 1)
    np.testing.assert_allclose(np.linalg.norm(v[pairs[0]] - v[pairs[1]], axis=1),
                               np.linalg.norm(w[pairs[0]] - w[pairs[1]], axis=1), atol=1e-5)
    np.testing.assert_allclose(w[:, 2], v[:, 2])


@pytest.mark.parametrize("store", [COMMITTED_STORE, COMMITTED_STORE.with_name("varied")], ids=lambda p: p.name)
def test_the_committed_store_re_simulates_from_its_seed_within_1_mm(store):
    if not (store / "states.json").exists():
        pytest.skip(f"no committed state store {store.name}")
    index = read_states_index(store)
    if index.get("physics") != physics_identity():
        pytest.skip(f"{store.name} was simulated with physics {index.get('physics')}, this installation simulates "
                    f"{physics_identity()}: regenerate the store with its command in datasets/README.md")
    states = open_states(store)
    config = generator_from_dict(index["generator"])
    sim = ClothSim(config.scene)
    camera = DepthCamera(sim.model, config.scene.camera)
    arrays, _ = generate_shard(sim, camera, config, index["seed"], 0, 2)  # the first states of shard 0
    camera.close()
    error = np.linalg.norm(arrays["vertices"] - states.vertices[:2], axis=-1)
    assert error.max() < 1e-3, f"re-simulated states differ by up to {1000 * error.max():.2f} mm"
    assert index["num_states"] == len(states)


def test_views_render_into_the_cache_and_only_the_new_shards_when_the_store_grows(generated, tmp_path, monkeypatch):
    import shutil

    monkeypatch.setenv("CLOTHLIFT_CACHE_DIR", str(tmp_path / "cache"))
    partial = tmp_path / "partial"  # the generation while it ran: its first shard only
    partial.mkdir()
    for name in ("generation.json", "shard_00000.npz"):
        shutil.copy(generated / "data" / name, partial / name)
    compact_dataset(partial, tmp_path / "store")
    config = ViewConfig(views=2)
    first = render_views(tmp_path / "store", config=config, show_progress=False)
    assert first["directory"].startswith(str(tmp_path / "cache")) and first["num_states"] == 1
    kept = (Path(first["directory"]) / "shard_00000.npz").stat().st_mtime_ns
    compact_dataset(generated / "data", tmp_path / "store")  # the store grew by a shard
    grown = render_views(tmp_path / "store", config=config, show_progress=False)
    assert grown["directory"] == first["directory"] and grown["num_samples"] == 4
    assert (Path(grown["directory"]) / "shard_00000.npz").stat().st_mtime_ns == kept
