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
