"""The fast paths (numba Delaunay, cell-bucketed neighbourhood sums, numba kernels) against the reference ones."""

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
def test_delaunay_equals_qhull_on_points_in_general_position(n):
    p = np.random.default_rng(n).uniform(-1, 1, size=(n, 2))
    assert _canon(delaunay_2d(p)) == _canon(Delaunay(p).simplices)


def test_delaunay_degenerate_inputs():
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


def test_threads_do_not_change_the_result(monkeypatch):
    import sre._delaunay as dl

    monkeypatch.setattr(dl, "SPLIT_MIN_POINTS", 1000)  # threads >= 3 also split both triangulations
    scan = scenes.doorway().scan(scenes.SpinningLidar(noise_m=0.01, tilts_deg=(0.0, 20.0, 40.0)),
                                 sensor_to_base=scenes.pose_matrix((0, 0, 1.7)), with_seen_area=False)
    runs = {t: sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base, params={"threads": t},
                           grid={"size": [6, 6], "resolution": 0.2, "yaw_bins": 8}) for t in (1, 2, 3)}
    again = sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base, params={"threads": 1},
                        grid={"size": [6, 6], "resolution": 0.2, "yaw_bins": 8})
    strip = lambda a: {k: v for k, v in a.report.items() if k != "timings_ms"}  # noqa: E731
    for other in (runs[2], again):  # bit for bit
        assert strip(runs[1]) == strip(other)
        assert runs[1].layers.keys() == other.layers.keys()
        for name, layer in runs[1].layers.items():
            assert layer.tobytes() == other.layers[name].tobytes(), name
    # The pieces the pipeline takes early (the report's surface part, the centroid mesh's cell
    # samples) give what the one-shot functions give.
    from sre.layers import compute_layers
    from sre.report import build_report

    for a in (runs[1], runs[2]):
        assert strip(a) == {k: v for k, v in build_report(a).items() if k != "timings_ms"}
        one_shot = compute_layers(a, a.robot, {"size": [6, 6], "resolution": 0.2, "yaw_bins": 8},
                                  (float(a.base_pose[0, 3]), float(a.base_pose[1, 3])))
        assert one_shot.layers.keys() == a.layers.keys()
        for name, layer in a.layers.items():
            assert layer.tobytes() == one_shot.layers[name].tobytes(), name
    # Three threads split each triangulation in two halves: the same triangles but at exact
    # ties (cocircular lidar directions), where an equally valid diagonal may be chosen.
    a, b = runs[1].report, runs[3].report
    assert b["mesh"]["faces"] == pytest.approx(a["mesh"]["faces"], rel=1e-3)
    assert b["mesh"]["area_m2"] == pytest.approx(a["mesh"]["area_m2"], rel=1e-3)
    assert b["slope"]["deg"]["median"] == pytest.approx(a["slope"]["deg"]["median"], abs=0.1)
    assert [m["feasible"] for m in b["modes"]] == [m["feasible"] for m in a["modes"]]


def test_face_roughness_kernel_equals_numpy_reference():
    from sre.roughness import face_roughness

    rng = np.random.default_rng(9)
    n = rng.normal(size=(400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    faces = rng.integers(0, 400, size=(1500, 3))
    fast, fast_p = face_roughness(n, faces, "fast")
    ref, ref_p = face_roughness(n, faces, "reference")
    np.testing.assert_allclose(fast, ref, atol=1e-14)
    np.testing.assert_allclose(fast_p, ref_p, atol=1e-14)
    # the module's worked example: n1 = z, n2, n3 tilted by ±36.87° in y-z
    r, rp = face_roughness(np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [0.0, -0.6, 0.8]]), np.array([[0, 1, 2]]))
    assert (round(float(r[0]), 4), round(float(rp[0]), 4)) == (0.1867, 0.2451)


@pytest.mark.parametrize("columns", [None, 0, 1, 2, 4, 7])
def test_radius_sum_of_any_number_of_value_columns(columns):
    # Three columns per pass: fewer, more, and a 1-D array come back in their own shape and order.
    from sre._neighbourhood import _kd_tree_sum

    rng = np.random.default_rng(columns or 0)
    p = rng.uniform(0, 1, size=(2000, 3))
    v = rng.normal(size=2000 if columns is None else (2000, columns))
    got = radius_sum(p, v, 0.1)
    assert got.shape == v.shape
    ref = _kd_tree_sum(p, v.reshape(len(p), -1), 0.1).reshape(v.shape)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_radius_sum_far_apart_points_use_the_kd_tree_fallback(monkeypatch):
    import sre._neighbourhood as nb

    rng = np.random.default_rng(2)
    p = np.r_[rng.uniform(0, 1, (300, 3)), rng.uniform(0, 1, (300, 3)) + [5000.0, 0, 0]]
    v = rng.normal(size=(600, 2))
    grid = radius_sum(p, v, 0.2)
    monkeypatch.setattr(nb, "_MAX_COLUMNS", 10)
    np.testing.assert_allclose(radius_sum(p, v, 0.2), grid, atol=1e-12)
    assert np.abs(grid - v).max() > 0  # neighbours were summed


def _assert_triangulates_hull(pts, tri, exact=True):
    from scipy.spatial import ConvexHull

    a = pts[tri]
    e1, e2 = a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]
    signed = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    if exact:  # exactly representable input: no flat triangle (rounded input may have true slivers on the hull)
        assert (np.abs(signed) > 0).all(), "flat triangle"
    assert np.abs(signed).sum() == pytest.approx(ConvexHull(pts).volume, rel=1e-9)  # covers the hull once
    assert len(np.unique(tri)) == len(np.unique(pts, axis=0))  # every distinct point is a vertex


@pytest.mark.parametrize("case", ["grid", "rotated_grid", "circle", "rings", "collinear_rows"])
def test_incremental_triangulates_degenerate_point_sets(case):
    from sre._delaunay import _triangulate_incremental

    rng = np.random.default_rng(3)
    if case == "grid":
        pts = np.stack(np.meshgrid(np.arange(13.0), np.arange(7.0)), -1).reshape(-1, 2)
    elif case == "rotated_grid":
        g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0)), -1).reshape(-1, 2)
        c, s = np.cos(0.3), np.sin(0.3)
        pts = g @ np.array([[c, -s], [s, c]])
    elif case == "circle":  # every point cocircular
        t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        pts = np.stack([np.cos(t), np.sin(t)], 1)
    elif case == "rings":  # lidar-like: concentric rings of equally spaced directions
        t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
        pts = np.concatenate([np.stack([r * np.cos(t), r * np.sin(t)], 1) for r in (1.0, 1.05, 1.1, 1.15)])
    else:
        pts = np.concatenate([np.stack([np.linspace(0, 1, 40), np.full(40, y)], 1) for y in (0.0, 0.1, 0.3)])
    pts = pts[rng.permutation(len(pts))]
    tri, flips = _triangulate_incremental(np.ascontiguousarray(pts))
    assert flips >= 0
    exact = case in ("grid", "collinear_rows")
    _assert_triangulates_hull(pts, tri, exact)
    if case == "rings":  # Delaunay: no point strictly inside a triangle's circumcircle (up to rounding)
        from scipy.spatial import cKDTree

        a = pts[tri]
        d = 2 * (a[:, 0, 0] * (a[:, 1, 1] - a[:, 2, 1]) + a[:, 1, 0] * (a[:, 2, 1] - a[:, 0, 1])
                 + a[:, 2, 0] * (a[:, 0, 1] - a[:, 1, 1]))
        sq = (a ** 2).sum(axis=2)
        ux = (sq[:, 0] * (a[:, 1, 1] - a[:, 2, 1]) + sq[:, 1] * (a[:, 2, 1] - a[:, 0, 1])
              + sq[:, 2] * (a[:, 0, 1] - a[:, 1, 1])) / d
        uy = (sq[:, 0] * (a[:, 2, 0] - a[:, 1, 0]) + sq[:, 1] * (a[:, 0, 0] - a[:, 2, 0])
              + sq[:, 2] * (a[:, 1, 0] - a[:, 0, 0])) / d
        centre = np.stack([ux, uy], 1)
        radius = np.linalg.norm(a[:, 0] - centre, axis=1)
        nearest = cKDTree(pts).query(centre)[0]
        assert (nearest >= radius * (1 - 1e-9)).all()


def test_incremental_wheel_one_insertion_flips_thousands_of_edges():
    """A circle and its centre: the Delaunay triangles are the fan around the centre (every circle
    triangle's circumcircle, the circle itself, holds the centre). The centre comes late in the
    insertion order, so its one insertion flips an edge to each circle point inserted before it
    (the flip stack is sized for the most flips one insertion can make)."""
    from sre._delaunay import _brio_order, _triangulate_incremental

    n = 6000
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = np.r_[np.stack([np.cos(t), np.sin(t)], 1), [[0.0, 0.0]]]
    order = _brio_order(np.ascontiguousarray(pts))
    late = order[-1]                                   # put the centre where the last point is inserted
    pts[[late, n]] = pts[[n, late]]
    order = _brio_order(np.ascontiguousarray(pts))
    assert np.flatnonzero(order == late)[0] > n // 4   # the centre meets thousands of circle points (1,842)
    tri, flips = _triangulate_incremental(np.ascontiguousarray(pts))
    assert flips > n // 3
    assert len(tri) == n and (tri == late).any(axis=1).all()
    _assert_triangulates_hull(pts, tri, exact=False)


@pytest.mark.parametrize("case", ["uniform", "annulus", "clustered"])
def test_two_thread_triangulation_equals_one_thread(case, monkeypatch):
    import sre._delaunay as dl

    rng = np.random.default_rng(11)
    n = 30_000
    if case == "uniform":
        p = rng.uniform(-1, 1, (n, 2))
    elif case == "annulus":  # a 360° lidar's directions: a ring with a hole, projected
        t, r = rng.uniform(0, 2 * np.pi, n), rng.uniform(1.0, 1.4, n)
        p = np.stack([r * np.cos(t), r * np.sin(t)], 1)
    else:  # dense clusters and sparse background: very unequal halves' hulls
        p = np.concatenate([rng.normal(0, 0.01, (n // 2, 2)), rng.uniform(-3, 3, (n // 2, 2))])
    one = dl.delaunay_2d(p, threads=1)

    def no_fallback(pts):
        raise AssertionError("the split path fell back to the serial triangulation")

    monkeypatch.setattr(dl, "_triangulate_any", no_fallback)
    two = dl.delaunay_2d(p, threads=2)
    assert len(two) == len(one) and _canon(two) == _canon(one)


def test_qhull_fallback_gives_the_same_triangulation(monkeypatch):
    import sre._delaunay as dl

    p = np.random.default_rng(4).uniform(-1, 1, (3000, 2))
    normal = dl.delaunay_2d(p)
    monkeypatch.setattr(dl, "_triangulate_incremental", lambda pts: (np.empty((0, 3), dtype=np.int64), -1))
    assert _canon(dl.delaunay_2d(p)) == _canon(normal)


def _weighted_median_cases():
    rng = np.random.default_rng(13)
    for t in range(400):
        n = int(rng.integers(2049, 30000))      # above SORT_BELOW: the binned path
        kind = t % 6
        if kind == 0:
            v = rng.uniform(0, 180, n)
        elif kind == 1:
            v = rng.integers(0, 5, n).astype(float)          # ties across bins
        elif kind == 2:
            v = np.round(rng.normal(10, 3, n), 1)
        elif kind == 3:
            v = rng.exponential(1, n) ** 3                   # most values in the first bins
        elif kind == 4:
            v = np.full(n, 7.5)
            v[: n // 3] = rng.uniform(0, 1e-300, n // 3)     # a range of 7.5 with a subnormal cluster
        else:
            v = -rng.uniform(0, 90, n)                       # negative values
        w = rng.uniform(0, 1, n) if t % 3 else rng.integers(0, 3, n).astype(float)
        if t % 7 == 0:
            w[:] = 0.0                                       # no weight at all: the smallest value
        yield v, w


def test_weighted_median_equals_the_sorted_reference():
    from sre.report import SORT_BELOW, weighted_median, weighted_median_sorted

    for v, w in _weighted_median_cases():
        assert len(v) > SORT_BELOW
        assert weighted_median(v, w) == weighted_median_sorted(v, w)
    # Hand-computed: 0 .. 9999 with equal weights, half the weight is reached at 4999; one heavy last value.
    v = np.arange(10000.0)
    assert weighted_median(v, np.ones(10000)) == 4999.0
    assert weighted_median(v[::-1].copy(), np.ones(10000)) == 4999.0
    w = np.ones(10000)
    w[-1] = 10001.0
    assert weighted_median(v, w) == 9999.0
    assert weighted_median(np.full(5000, 3.0), np.ones(5000)) == 3.0
    # The sort takes what bins cannot: a NaN, an infinite value, a negative weight; and short inputs.
    for bad_v, bad_w in ((np.r_[v, np.nan], np.r_[np.ones(10000), 1.0]), (np.r_[v, np.inf], np.ones(10001)),
                         (v, np.r_[-np.ones(1), np.ones(9999)])):
        assert weighted_median(bad_v, bad_w) == weighted_median_sorted(bad_v, bad_w)
    assert weighted_median(np.array([0.0, 10.0, 20.0]), np.array([1.0, 1.0, 5.0])) == 20.0
    assert np.isnan(weighted_median(np.array([]), np.array([])))


@pytest.mark.parametrize("stage", ["smooth_normals", "prepare_layers", "for_centroids"])
def test_an_error_before_the_layers_are_staged_does_not_hang_the_worker(stage, monkeypatch):
    # The worker waits for the support layer to sample the centroid mesh: an error on the calling
    # thread before it is staged must reach the caller, not leave the worker waiting for ever. The
    # centroid mesh's rule is prepared by whichever thread needs it first (the worker's lift, or the
    # calling thread once its stages are done): an error there reaches the caller too.
    import threading

    import sre.layers
    import sre.mesh
    import sre.pipeline

    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    owner = {"smooth_normals": sre.pipeline, "prepare_layers": sre.layers, "for_centroids": sre.mesh.EdgeRule}[stage]
    monkeypatch.setattr(owner, stage, boom)
    scan = scenes.doorway().scan(scenes.SpinningLidar(noise_m=0.01), sensor_to_base=scenes.pose_matrix((0, 0, 1.7)),
                                 with_seen_area=False)
    caught = []

    def run():
        try:
            sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base, params={"threads": 2},
                        grid={"size": [6, 6], "resolution": 0.2, "yaw_bins": 8})
        except RuntimeError as exc:
            caught.append(str(exc))

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout=60)
    assert not t.is_alive(), "analyze did not return"
    assert caught == ["boom"]


def test_the_worker_samples_the_centroid_mesh_before_it_searches(monkeypatch):
    # The last layer step waits for the worker's samples of the centroid mesh, not for the ellipse
    # searches (the calling thread runs those while it waits): the worker must take the sampling
    # first. A slow slope stage on the calling thread leaves the worker done with the centroid mesh
    # and free to take either; the same layers as one thread.
    import threading
    import time

    import sre.layers
    import sre.pipeline

    events: list[tuple[str, str]] = []
    lock = threading.Lock()

    def log(what: str) -> None:
        with lock:
            events.append((threading.current_thread().name, what))

    place_mode, smooth_normals, prepare_layers = sre.pipeline.place_mode, sre.pipeline.smooth_normals, sre.layers.prepare_layers

    def logged_place_mode(*args, **kwargs):
        log("search")
        return place_mode(*args, **kwargs)

    def slow_smooth_normals(*args, **kwargs):
        time.sleep(0.3)
        return smooth_normals(*args, **kwargs)

    def logged_prepare_layers(*args, on_support=None, **kwargs):
        def hand_out(sampler):
            def logged_sampler(*a, **k):
                log("sample")
                return sampler(*a, **k)
            on_support(logged_sampler)
        return prepare_layers(*args, on_support=hand_out if on_support is not None else None, **kwargs)

    scan = scenes.doorway().scan(scenes.SpinningLidar(noise_m=0.01), sensor_to_base=scenes.pose_matrix((0, 0, 1.7)),
                                 with_seen_area=False)
    kw = dict(sensor_to_base=scan.sensor_to_base, grid={"size": [6, 6], "resolution": 0.2, "yaw_bins": 8})
    one = sre.analyze(scan.points, params={"threads": 1}, **kw)
    monkeypatch.setattr(sre.pipeline, "place_mode", logged_place_mode)
    monkeypatch.setattr(sre.pipeline, "smooth_normals", slow_smooth_normals)
    monkeypatch.setattr(sre.layers, "prepare_layers", logged_prepare_layers)
    two = sre.analyze(scan.points, params={"threads": 2}, **kw)
    on_worker = [what for name, what in events if name.startswith("sre_")]
    assert sorted(what for _, what in events) == ["sample"] + ["search"] * len(two.modes)
    assert on_worker[:1] == ["sample"], events     # the worker's first job after the centroid mesh
    for k in one.layers:
        np.testing.assert_array_equal(one.layers[k], two.layers[k], err_msg=k)
