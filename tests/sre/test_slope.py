"""Slope normals (SPEC §3): the footprint radius of large faces, and the gated neighbourhood sum."""

import numpy as np
import pytest

from sre._neighbourhood import _kd_tree_gated_sum, gated_radius_sum
from sre.mesh import face_geometry
from sre.slope import slope_deg, smooth_normals


def _ring_strip(r0, r1, step_m, noise_m, seed, width_m=6.0):
    """Two lidar rings on level ground, r0 and r1 [m] ahead, points every step_m along them with vertical
    noise, triangulated as the view sphere does: slivers from one ring to the next."""
    rng = np.random.default_rng(seed)
    y = np.arange(-width_m / 2, width_m / 2, step_m)
    a = np.stack([np.full(y.size, r0), y, rng.normal(0, noise_m, y.size)], 1)
    b = np.stack([np.full(y.size, r1), y + step_m / 2, rng.normal(0, noise_m, y.size)], 1)
    v = np.vstack([a, b])
    n = y.size
    i = np.arange(n - 1)
    faces = np.concatenate([np.stack([i, i + 1, n + i], 1), np.stack([i + 1, n + i + 1, n + i], 1)])
    return v, faces


def test_gated_sum_equals_the_k_d_tree_reference():
    rng = np.random.default_rng(4)
    p = rng.uniform(-2, 2, (3000, 3))
    v = rng.normal(size=(3000, 3))
    q = rng.choice(3000, 200, replace=False)
    ref = rng.normal(size=(200, 3))
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    g = rng.normal(size=(3000, 3))
    for radius, cos_gate in ((0.3, 0.7), (0.8, 0.0), (0.5, -1.0)):
        np.testing.assert_allclose(gated_radius_sum(p, v, q, ref, radius, cos_gate),
                                   _kd_tree_gated_sum(p, v, q, ref, radius, cos_gate), atol=1e-12)
        np.testing.assert_allclose(gated_radius_sum(p, v, q, ref, radius, cos_gate, g),
                                   _kd_tree_gated_sum(p, v, q, ref, radius, cos_gate, g), atol=1e-12)


def test_the_gate_keeps_what_points_within_it():
    p = np.zeros((3, 3))
    v = np.array([[0.0, 0.0, 2.0], [2.0, 0.0, 0.0], [0.0, 0.0, -1.0]])       # up, sideways, down
    cos45 = np.cos(np.radians(45.0))
    got = gated_radius_sum(p, v, np.array([0]), np.array([[0.0, 0.0, 1.0]]), 1.0, cos45)
    np.testing.assert_allclose(got, [[0.0, 0.0, 2.0]])
    # Gated by other vectors (the faces' mean normals) than the ones summed (their raw normals):
    gate = np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [1.0, 0.0, 0.0]])
    got = gated_radius_sum(p, v, np.array([0]), np.array([[0.0, 0.0, 1.0]]), 1.0, cos45, gate)
    np.testing.assert_allclose(got, [[2.0, 0.0, 2.0]])


@pytest.mark.parametrize("implementation", ["fast", "reference"])
def test_sparse_ring_gaps_are_levelled_by_their_footprint(implementation):
    # Ring gaps 1.1 m long, 2.3 cm apart along the rings, 8 mm of noise: a 0.1 m neighbourhood holds a
    # few slivers whose normals roll by several degrees; their footprint (0.5 x 1.1 m) averages it out.
    v, f = _ring_strip(6.3, 7.4, 0.023, 0.008, seed=2)
    g = face_geometry(v, f)
    up = g.normal * np.sign(g.normal[:, 2:3])                     # towards a sensor above the ground
    plain = slope_deg(smooth_normals(g.centroid, up, g.area, 0.1, implementation))
    wide = slope_deg(smooth_normals(g.centroid, up, g.area, 0.1, implementation, 0.5, g.edges.max(axis=1)))
    inner = np.abs(g.centroid[:, 1]) < 2.0
    assert np.median(plain[inner]) > 2.0
    assert np.percentile(wide[inner], 95) < 1.0


def test_the_footprint_does_not_tilt_the_ground_towards_a_wall():
    # The same slivers beside a 2 m wall 0.3 m beyond the far ring: within the footprint, but outside the gate.
    v, f = _ring_strip(6.3, 7.4, 0.023, 0.0, seed=0)
    z = np.arange(0.0, 2.0, 0.05)
    y = np.arange(-3.0, 3.0, 0.05)
    Y, Z = np.meshgrid(y, z)
    wall = np.stack([np.full(Y.size, 7.7), Y.ravel(), Z.ravel()], 1)
    nz, ny = z.size, y.size
    k = (np.arange(nz - 1)[:, None] * ny + np.arange(ny - 1)[None, :]).ravel()
    wf = np.concatenate([np.stack([k, k + 1, k + ny], 1), np.stack([k + 1, k + ny + 1, k + ny], 1)]) + len(v)
    g = face_geometry(np.vstack([v, wall]), np.vstack([f, wf]))
    normal = g.normal * np.sign(g.normal[:, 2:3] + g.normal[:, 0:1] * -1e-3)        # up, or towards -x (sensor)
    s = slope_deg(smooth_normals(g.centroid, normal, g.area, 0.1, "fast", 0.5, g.edges.max(axis=1)))
    assert np.all(s[: len(f)] < 0.5)


@pytest.mark.parametrize("block_cost", [0.0, 1e9])
def test_gated_sum_over_shared_finer_cells_equals_the_reference(monkeypatch, block_cost):
    # The enlarged footprints scan the normal radius's cells (block_cost large) or bucket again (0): both
    # must find the same neighbours as the k-d tree, for radii 2^k times the cell edge and between them.
    import sre._neighbourhood as nb

    monkeypatch.setattr(nb, "BLOCK_COST", block_cost)
    rng = np.random.default_rng(8)
    p = rng.uniform(-1.5, 1.5, (4000, 3)) * [1.0, 1.0, 0.3]
    v = rng.normal(size=(4000, 3))
    q = rng.choice(4000, 300, replace=False)
    ref = rng.normal(size=(300, 3))
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    cells = nb.bucket_cells(p, 0.1)
    for radius in (0.1, 0.2, 0.4, 0.8, 0.33):
        got = gated_radius_sum(p, v, q, ref, radius, 0.5, cells=cells)
        np.testing.assert_allclose(got, _kd_tree_gated_sum(p, v, q, ref, radius, 0.5), atol=1e-12)
        assert np.abs(got).max() > 0


def test_cells_are_sorted_by_column_then_layer_then_input_order():
    import sre._neighbourhood as nb

    rng = np.random.default_rng(3)
    p = np.round(rng.uniform(0, 1, (3000, 3)), 1) + 0.05  # many points per cell: ties keep the input order
    c = nb.bucket_cells(p, 0.2)
    ijk = np.floor((p - p.min(axis=0)) / 0.2).astype(np.int64)
    want = np.lexsort((np.arange(len(p)), ijk[:, 2], ijk[:, 1], ijk[:, 0]))
    np.testing.assert_array_equal(c.order, want)
    np.testing.assert_array_equal(c.x, p[want, 0])
    s = ijk[want]
    starts = np.flatnonzero(np.r_[True, np.any(s[1:] != s[:-1], axis=1)])
    np.testing.assert_array_equal(c.cell_start, np.r_[starts, len(p)])
    np.testing.assert_array_equal(c.cell_ijk, s[starts])


def test_unit_rows_equals_the_numpy_reference_bit_for_bit():
    from sre._neighbourhood import unit_rows
    from sre.slope import _unit

    rng = np.random.default_rng(6)
    a = rng.normal(size=(5000, 3)) * rng.uniform(0, 10, (5000, 1))
    a[::7] = 0.0
    a[3] = np.nan
    f = rng.normal(size=a.shape)
    got = unit_rows(a, f)
    assert got.tobytes() == _unit(a, f).tobytes()
    np.testing.assert_array_equal(got[::7], f[::7])  # a zero sum falls back
