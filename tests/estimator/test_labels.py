"""Canonical vertex labels: the relabelling is a function of the shape, and training and evaluation agree on it."""

import json

import numpy as np
import pytest

from clothlift.core.grid import TemplateGraph, canonical_labels, grid_symmetries
from estimator.evaluation.evaluate import evaluate, load_split
from estimator.evaluation.metrics import summary
from estimator.inference.state_estimator import ClothStateEstimator
from estimator.training.train import TrainConfig, train


def test_every_relabelling_of_a_mesh_gives_the_same_canonical_mesh(synthetic):
    n = 5
    template = TemplateGraph(n, 0.5, 0.005).vertices
    meshes = synthetic(n, 32, 6, seed=4)["vertices"]
    canonical = canonical_labels(meshes, template)
    for perm in grid_symmetries(n):
        np.testing.assert_array_equal(canonical_labels(meshes[:, perm], template), canonical)
    # the same positions, only reordered; an unrotated mesh keeps its labels
    np.testing.assert_array_equal(np.sort(canonical.reshape(-1)), np.sort(meshes.reshape(-1)))
    np.testing.assert_array_equal(canonical_labels(template, template), template)
    turned = template[grid_symmetries(n)[1]] + np.float32([0.1, -0.05, 0.0])  # rotated 90 degrees, then moved
    np.testing.assert_allclose(canonical_labels(turned, template), template + np.float32([0.1, -0.05, 0.0]))


def test_wrong_shapes_are_refused():
    template = TemplateGraph(5, 0.5).vertices
    with pytest.raises(ValueError, match=r"\(N, 25, 3\)"):
        canonical_labels(np.zeros((2, 24, 3), np.float32), template)


def test_a_model_trained_on_canonical_labels_is_evaluated_against_canonical_truth(dataset_factory, tmp_path):
    data = dataset_factory(n=5, count=30, seed=5)
    config = TrainConfig(data=str(data), out=str(tmp_path / "run"), preset="tiny", epochs=1, lr=1e-3,
                         canonical_labels=True, progress=False)
    weights = train(config)
    assert json.loads(weights.with_suffix(".json").read_text())["training"]["labels"] == "canonical"
    est = ClothStateEstimator.from_checkpoint(weights)
    assert est.labels == "canonical"
    result = evaluate(weights, data, "test", levels=(0.0,), shapes=("rect",))
    depth, truth, _ = load_split(data, "test")
    pred = est.model.meshes(depth)
    canonical = summary(pred, canonical_labels(truth, est.model.template.vertices))
    assert result["labels"] == "canonical"
    assert result["mve_cm"] == pytest.approx(canonical["mve_cm"], rel=1e-5)
    assert result["mve_sym_cm"] == pytest.approx(summary(pred, truth)["mve_sym_cm"], rel=1e-5)
