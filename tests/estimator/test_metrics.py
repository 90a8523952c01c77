import numpy as np
import pytest
import torch

from clothlift.core.grid import TemplateGraph, grid_symmetries
from estimator.evaluation.metrics import (
    best_symmetry,
    edge_strain,
    l1,
    l1_loss,
    mve_cm,
    mve_sym_cm,
    p2s_cm,
    per_sample_edge_strain,
    per_sample_mve_sym,
    per_sample_p2s,
    per_vertex_error_sym,
    point_to_mesh_distance,
    summary,
)


def lifted_grid(n: int = 5) -> np.ndarray:
    """An asymmetric mesh: the flat grid with one corner lifted."""
    v = TemplateGraph(n).vertices.copy()
    v[:, 2] = np.linspace(0, 0.1, n * n) ** 2
    return v


def test_l1_and_mve_of_a_constant_offset():
    true = lifted_grid()[None]
    pred = true + np.array([0.01, 0.02, -0.02], np.float32)
    assert l1(pred, true) == pytest.approx(0.05, abs=1e-6)
    assert mve_cm(pred, true) == pytest.approx(3.0, abs=1e-4)   # |(1, 2, -2)| cm = 3 cm
    assert float(l1_loss(torch.from_numpy(pred), torch.from_numpy(true))) == pytest.approx(0.05, abs=1e-6)


def test_mve_sym_of_a_mirrored_or_rotated_grid_is_zero():
    n = 5
    true = lifted_grid(n)
    idx = np.arange(n * n).reshape(n, n)
    for relabel in (idx[::-1].ravel(), idx.T.ravel(), np.rot90(idx).ravel()):
        pred = true[relabel]
        assert mve_cm(pred, true) > 1.0
        assert mve_sym_cm(pred, true) == pytest.approx(0.0, abs=1e-6)


def test_mve_sym_never_exceeds_mve_and_is_per_sample():
    rng = np.random.default_rng(0)
    true = rng.normal(size=(4, 16, 3)).astype(np.float32)
    pred = true + rng.normal(scale=0.1, size=true.shape).astype(np.float32)
    pred[1] = true[1][np.arange(16).reshape(4, 4).T.ravel()]  # only sample 1 is relabelled
    per = per_sample_mve_sym(pred, true)
    assert per.shape == (4,) and per[1] == pytest.approx(0.0, abs=1e-7)
    assert mve_sym_cm(pred, true) <= mve_cm(pred, true)


def test_per_vertex_errors_are_those_of_the_best_symmetry():
    rng = np.random.default_rng(1)
    true = rng.normal(size=(3, 16, 3)).astype(np.float32)
    pred = true + rng.normal(scale=0.1, size=true.shape).astype(np.float32)
    pred[2] = true[2][np.arange(16).reshape(4, 4)[::-1].ravel()]  # sample 2: exact up to a mirror
    errors = per_vertex_error_sym(pred, true)
    assert errors.shape == (3, 16)
    assert np.allclose(errors.mean(1), per_sample_mve_sym(pred, true))
    assert np.allclose(errors[2], 0.0, atol=1e-7)
    assert np.allclose(errors[0], np.linalg.norm(pred[0] - true[0], axis=-1), atol=1e-6)  # noise: identity wins
    best = best_symmetry(pred, true)
    assert best[0] == 0 and best[1] == 0
    assert np.allclose(pred[2][grid_symmetries(4)[best[2]]], true[2])  # the mirror that undoes sample 2's


def test_summary_keys_and_single_mesh_input():
    v = lifted_grid()
    assert summary(v, v) == pytest.approx({"l1": 0.0, "mve_cm": 0.0, "mve_sym_cm": 0.0, "p2s_cm": 0.0}, abs=1e-12)


def test_edge_strain_is_zero_at_rest_and_measures_shrinkage():
    side = 0.5
    flat = TemplateGraph(5, side).vertices
    assert edge_strain(flat, side) == pytest.approx(0.0, abs=1e-6)
    shrunk = 0.75 * flat  # every edge a quarter short
    np.testing.assert_allclose(per_sample_edge_strain(np.stack([flat, shrunk]), side), [0.0, 0.25], atol=1e-6)
    turned = flat @ np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], dtype=np.float32) + 0.3  # an isometry
    assert edge_strain(turned, side) == pytest.approx(0.0, abs=1e-6)
    assert summary(shrunk, flat, surface=False, cloth_side=side)["edge_strain"] == pytest.approx(0.25, abs=1e-6)
    assert edge_strain(np.stack([flat, shrunk, shrunk]), side) == pytest.approx(0.25, abs=1e-6)  # the median


def test_point_to_mesh_distance_of_one_triangle():
    tri = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2]])
    points = torch.tensor([[[0.2, 0.2, 0.3],     # above the interior: its height
                            [0.5, -0.4, 0.0],    # beside the edge y = 0
                            [-0.3, -0.4, 0.0],   # beyond the corner (0, 0, 0)
                            [1.0, 1.0, 0.0]]],   # beyond the hypotenuse
                          dtype=torch.float64)
    d = point_to_mesh_distance(points, tri, faces)[0]
    assert d.tolist() == pytest.approx([0.3, 0.4, 0.5, np.sqrt(0.5)])
    flat = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]], dtype=torch.float64)  # collapsed to a segment
    assert point_to_mesh_distance(points[:, 1:2], flat, faces)[0, 0] == pytest.approx(0.4)


def closest_point_on_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Reference: the closest point by Voronoi regions (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = ab @ ap, ac @ ap
    if d1 <= 0 and d2 <= 0:
        return a
    bp = p - b
    d3, d4 = ab @ bp, ac @ bp
    if d3 >= 0 and d4 <= d3:
        return b
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        return a + d1 / (d1 - d3) * ab
    cp = p - c
    d5, d6 = ab @ cp, ac @ cp
    if d6 >= 0 and d5 <= d6:
        return c
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        return a + d2 / (d2 - d6) * ac
    va = d3 * d6 - d5 * d4
    if va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
    denom = 1 / (va + vb + vc)
    return a + ab * vb * denom + ac * vc * denom


def test_point_to_mesh_distance_matches_a_reference_on_random_triangles():
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(2, 12, 3))
    faces = np.stack([rng.permutation(12)[:3] for _ in range(9)])  # 9 triangles of distinct vertices
    points = rng.normal(scale=1.5, size=(2, 25, 3))
    got = point_to_mesh_distance(torch.from_numpy(points), torch.from_numpy(vertices), torch.from_numpy(faces))
    for s in range(2):
        for i, q in enumerate(points[s]):
            best = min(np.linalg.norm(q - closest_point_on_triangle(q, *vertices[s, f])) for f in faces)
            assert got[s, i].item() == pytest.approx(best, rel=1e-6, abs=1e-9)


def test_p2s_scores_the_surface_not_the_labels():
    true = lifted_grid(6)[None].astype(np.float64)
    rng = np.random.default_rng(2)
    relabelled = true[:, rng.permutation(36)]  # the same points under other labels: another "mesh"
    assert per_sample_p2s(relabelled, true)[0] == pytest.approx(0.0, abs=1e-8)  # every vertex lies on both
    assert mve_cm(relabelled, true) > 1.0
    flat = TemplateGraph(6).vertices[None].astype(np.float64)
    assert p2s_cm(flat + [0, 0, 0.01], flat) == pytest.approx(1.0)  # lifted 1 cm: 1 cm from either surface
    noisy = true + rng.normal(scale=0.01, size=true.shape)
    assert p2s_cm(noisy, true) <= mve_sym_cm(noisy, true) + 1e-9


def test_shape_mismatch_is_refused():
    with pytest.raises(ValueError, match="shape"):
        l1(np.zeros((2, 9, 3)), np.zeros((2, 16, 3)))
    with pytest.raises(ValueError, match="square"):
        mve_sym_cm(np.zeros((1, 8, 3)), np.zeros((1, 8, 3)))


def test_rasterize_by_triangle_windows_covers_what_testing_every_pixel_covers():
    from clothlift.core.grid import grid_faces
    from estimator.evaluation.metrics import _rasterize_box, rasterize

    rng = np.random.default_rng(3)
    faces = grid_faces(9)
    for scale, noise in ((6.0, 0.0), (6.0, 2.0), (20.0, 8.0)):  # tidy, ragged and long triangles
        xy = np.stack(np.meshgrid(np.arange(9.0), np.arange(9.0)), -1).reshape(-1, 2) * scale + 20.0
        tri = (xy + rng.normal(0.0, noise, xy.shape))[faces]
        tri[0, 1] = np.nan  # a corner behind the camera: the triangle is left out
        windows = rasterize(tri, (128, 128))
        assert windows.any() and np.array_equal(windows, _rasterize_box(tri[1:], (128, 128)))
        assert np.array_equal(rasterize(tri, (128, 128), max_candidates=0), windows)  # the other path
