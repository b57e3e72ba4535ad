"""The fast paths (numba Delaunator, cell-bucketed neighbourhood sums) against the reference ones."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

import sre
from sre import scenes
from sre._delaunay import delaunay_2d, view_sphere_triangles
from sre._neighbourhood import radius_sum
from sre.mesh import face_geometry, view_sphere_mesh
from sre.slope import smooth_normals


def _canon(tri):
    return set(map(tuple, np.sort(np.asarray(tri), axis=1)))


@pytest.mark.parametrize("n", [3, 10, 1000, 20000])
def test_delaunator_equals_qhull_on_points_in_general_position(n):
    p = np.random.default_rng(n).uniform(-1, 1, size=(n, 2))
    assert _canon(delaunay_2d(p)) == _canon(Delaunay(p).simplices)


def test_delaunator_degenerate_inputs():
    assert delaunay_2d(np.zeros((2, 2))).shape == (0, 3)
    line = np.stack([np.linspace(0, 1, 20), np.linspace(0, 2, 20)], 1)
    assert delaunay_2d(line).shape == (0, 3)
    dup = np.vstack([np.random.default_rng(1).uniform(size=(50, 2))] * 2)  # every point twice
    tri = delaunay_2d(dup)
    assert len(tri) == len(Delaunay(dup[:50]).simplices)
    # A regular grid (all quads cocircular): a valid triangulation covering the square once.
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2)
    tri = delaunay_2d(g)
    a = g[tri]
    e1, e2 = a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert len(tri) == 2 * 29 * 29 and area.sum() == pytest.approx(29.0 ** 2)
    with pytest.raises(ValueError, match="shape"):
        delaunay_2d(np.zeros((5, 3)))


def test_view_sphere_triangles_equal_the_convex_hull():
    from scipy.spatial import ConvexHull

    u = np.random.default_rng(3).normal(size=(3000, 3))
    u = u[u[:, 2] < 0.5]  # a sensor's view: directions missing around the zenith
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    hull = _canon(ConvexHull(u).simplices)
    fast = _canon(view_sphere_triangles(u))
    assert fast <= hull  # only the triangles around the projection pole are missing
    assert len(hull - fast) < 0.01 * len(hull)


@pytest.mark.parametrize("make_sensor", [lambda: scenes.SpinningLidar(noise_m=0.01, tilts_deg=(0.0, 20.0, 40.0)),
                                         lambda: scenes.DepthCamera()])
def test_fast_mesh_matches_reference_on_scans(make_sensor):
    scan = scenes.mixed().scan(make_sensor(), sensor_to_base=scenes.pose_matrix((0, 0, 1.7), (0, 0.5, 0)),
                               with_seen_area=False)
    a = sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base, grid=False)
    rng = np.random.default_rng(0)
    d = a.cloud_world - a.sensor_origin
    r = np.linalg.norm(d, axis=1, keepdims=True)
    # Lidar rings and pixel rows put directions on exact circles (ties between equally valid diagonals):
    # a 1 µrad jitter makes the configuration generic, then both paths agree face for face.
    pts = a.sensor_origin + (d / r + rng.normal(0, 1e-6, d.shape)) * r
    fast = view_sphere_mesh(pts, a.sensor_origin, 0.2, 85.0, "fast")
    ref = view_sphere_mesh(pts, a.sensor_origin, 0.2, 85.0, "reference")
    f, g = _canon(fast.faces), _canon(ref.faces)
    assert len(f ^ g) <= 1e-3 * len(g)
    area = lambda m: face_geometry(m.vertices, m.faces).area.sum()
    assert area(fast) == pytest.approx(area(ref), rel=1e-3)
    # Unjittered, the reports agree within 0.1 % of area and 0.1° of median slope.
    b = sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base, grid=False, params={"implementation": "reference"})
    assert a.report["mesh"]["area_m2"] == pytest.approx(b.report["mesh"]["area_m2"], rel=1e-3)
    assert a.report["slope"]["deg"]["median"] == pytest.approx(b.report["slope"]["deg"]["median"], abs=0.1)


def test_radius_sum_equals_kd_tree_pairs():
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 2, size=(5000, 3)) * [1, 1, 0.1]
    v = rng.normal(size=(5000, 3))
    r = 0.1
    from scipy.spatial import cKDTree

    ref = np.array([v[idx].sum(axis=0) for idx in cKDTree(p).query_ball_point(p, r)])
    np.testing.assert_allclose(radius_sum(p, v, r), ref, rtol=1e-12, atol=1e-12)
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    area = rng.uniform(0, 1, 5000)
    np.testing.assert_allclose(smooth_normals(p, n, area, r, "fast"), smooth_normals(p, n, area, r, "reference"),
                               atol=1e-12)


def test_threads_do_not_change_the_result():
    scan = scenes.doorway().scan(scenes.SpinningLidar(noise_m=0.01, tilts_deg=(0.0, 20.0, 40.0)),
                                 sensor_to_base=scenes.pose_matrix((0, 0, 1.7)), with_seen_area=False)
    runs = [sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base, params={"threads": t},
                        grid={"size": [6, 6], "resolution": 0.2, "yaw_bins": 8}) for t in (1, 2, 1)]
    for other in runs[1:]:
        r0 = {k: v for k, v in runs[0].report.items() if k != "timings_ms"}
        r1 = {k: v for k, v in other.report.items() if k != "timings_ms"}
        assert r0 == r1
        assert runs[0].layers.keys() == other.layers.keys()
        for name, layer in runs[0].layers.items():
            assert layer.tobytes() == other.layers[name].tobytes(), name
