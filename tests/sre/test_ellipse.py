import numpy as np
import pytest

import sre
from sre._placement import any_inside, avoidance, ground_below_grid
from sre.ellipse import (_BISECTION_STEPS, _any_inside, _avoidance, _ground_below, distance_to_ellipse, place_mode,
                         score_ellipse)
from sre.errors import InvalidInputError

WORKED_PLANE = (-1.78, 1.78, 0.06, 3.51)


def test_paper_worked_example_exactly():
    # SPEC §7 / paper §4.9: b = 0.36, c = 0.86 at (0, 1.44); highest point beneath z = 0.299.
    rng = np.random.default_rng(0)
    ground = np.stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(0.06, 0.299, 50)], 1)
    ground[0] = (0.1, 0.299)
    far = np.array([[1.6, 3.0], [-1.5, 0.5], [1.2, 1.44]])  # all farther than δ from the ellipse
    s = sre.score_ellipse((0.0, 1.44), (0.36, 0.86), WORKED_PLANE, np.vstack([ground, far]), 0.1)
    assert s.D == pytest.approx(1.94, abs=1e-9)
    assert s.L == pytest.approx(1.22, abs=1e-12)
    assert round(s.F, 3) == 2.590
    assert s.A == 0
    assert round(s.G, 3) == 0.281
    assert round(s.S, 3) == 2.309


def test_avoidance_counts_points_within_the_safety_margin_only():
    b, c, d = 0.36, 0.86, 0.1
    centre = np.array([0.0, 1.44])
    pts = np.array([
        [0.36 + 0.09, 1.44],   # 0.09 m right of the ellipse: inside the halo
        [0.36 + 0.11, 1.44],   # 0.11 m: outside
        [0.0, 1.44 + 0.86 + 0.05],  # above the top, 0.05 m: inside the halo
        [0.0, 1.44 - 0.86 - 0.05],  # beneath: ground, never penalised
    ])
    s = score_ellipse(centre, (b, c), WORKED_PLANE, pts, d)
    assert s.A == 2
    assert s.z_ground == pytest.approx(1.44 - 0.86 - 0.05)
    assert s.G == pytest.approx(0.05)


def test_fit_floor_and_no_ground():
    # An ellipse centred on the plane's corner: 1 + D/L = 0, so F is floored at 0.1; no point beneath: z_ground = z_min.
    s = score_ellipse((1.78, 3.51), (0.36, 0.86), WORKED_PLANE, np.empty((0, 2)), 0.1)
    assert s.F == 0.1
    assert s.z_ground == 0.06
    assert s.G == pytest.approx(3.51 - 0.86 - 0.06)


def test_distance_to_ellipse_against_dense_sampling():
    rng = np.random.default_rng(7)
    b, c = 0.36, 0.86
    q = rng.uniform(-2, 2, size=(500, 2))
    t = np.linspace(0, 2 * np.pi, 200_001)
    boundary = np.stack([b * np.cos(t), c * np.sin(t)], 1)
    inside = (q[:, 0] / b) ** 2 + (q[:, 1] / c) ** 2 <= 1
    brute = np.array([np.min(np.hypot(*(boundary - p).T)) for p in q])
    brute[inside] = 0
    np.testing.assert_allclose(distance_to_ellipse(q, b, c), brute, atol=1e-5)
    # And with the axes swapped (b > c).
    np.testing.assert_allclose(distance_to_ellipse(q[:, ::-1], c, b), brute, atol=1e-5)


@pytest.mark.parametrize("inside", [_any_inside, any_inside], ids=["reference", "fast"])
def test_a_placement_is_blocked_by_a_point_inside_or_on_its_ellipse(inside):
    # Scaled coordinates (the ellipse is the unit disc): a point on the boundary blocks it
    # (Eq. 14's "inside" includes the boundary); one just outside does not.
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0], [40.0, 0.0]])
    pts = np.array([[0.5, 0.5],               # inside the first
                    [11.0, 0.0],              # on the second's boundary
                    [20.0, -1.0],             # on the third's
                    [31.0 + 1e-9, 0.0],       # just outside the fourth
                    [45.0, 0.0]])
    assert inside(pts, centres).tolist() == [True, True, True, False, False]
    # Against counting the points of each unit ball (what the search did before), on random clouds.
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    for n in (1, 40, 2000):
        p = rng.uniform(-5, 5, size=(n, 2))
        q = np.concatenate([rng.uniform(-5, 5, size=(300, 2)), p[:20] + [1.0, 0.0]])  # some exactly 1 away
        counts = cKDTree(p).query_ball_point(q, 1.0, return_length=True)
        assert np.array_equal(inside(p, q), counts > 0)
    # Points spread far wider than their number of unit cells (the fast path's cells grow), centres
    # far outside all points, and no points or no centres.
    p = np.r_[rng.uniform(-1e6, 1e6, size=(50, 2)), [[0.0, 0.0], [3e5, 0.0]]]
    q = np.r_[p[:10] + [0.0, 0.999], p[10:20] + [0.0, 1.001], [[0.6, 0.8], [3e5 + 1.0, 0.0], [-5e6, 0.0]]]
    counts = cKDTree(p).query_ball_point(q, 1.0, return_length=True)
    assert np.array_equal(inside(p, q), counts > 0) and counts[:10].all() and not counts[10:20].any()
    assert inside(np.empty((0, 2)), q).tolist() == [False] * len(q)
    assert inside(p, np.empty((0, 2))).shape == (0,)


def test_ground_below_grid_equals_the_reference_column_by_column():
    # The highest point beneath each placement: |y - y_C| <= b and z <= z_C - c (1e-12 m allowance),
    # against the reference's per-column sort, with points exactly on the band's edges and the thresholds.
    rng = np.random.default_rng(7)
    cell = 0.1
    cell_y = -1.0 + (np.arange(20) + 0.5) * cell
    cell_z = 0.0 + (np.arange(15) + 0.5) * cell
    zz, yy = np.meshgrid(cell_z, cell_y, indexing="ij")
    centres = np.stack([yy.ravel(), zz.ravel()], axis=1)
    for b, c in ((0.36, 0.86), (0.4, 0.3), (0.05, 0.05)):
        edges = np.stack([rng.choice(cell_y, 200) + rng.choice([-b - 5e-13, -b, b, b + 5e-13, b + 2e-12], 200),
                          rng.choice(cell_z, 200) - c + rng.choice([0.0, 5e-13, 2e-12], 200)], 1)
        for pts in (rng.uniform([-1.2, 0.1], [1.2, 1.6], size=(3000, 2)), edges, edges[:3], np.empty((0, 2))):
            got = ground_below_grid(pts, cell_y, cell_z, b, c, 0.0)
            ref = _ground_below(centres, b, c, pts, 0.0)
            assert np.array_equal(got[1], ref[1]) and np.array_equal(got[0], ref[0])
            if len(pts) == 3000:
                assert ref[1].any() and not ref[1].all()


@pytest.mark.parametrize("b, c", [(0.36, 0.86), (0.4, 0.3), (0.5, 0.5)])
@pytest.mark.parametrize("delta", [0.1, 0.0, 0.35])
def test_avoidance_kernel_equals_the_reference(b, c, delta):
    # Eq. 20's count per centre against the k-d tree and vectorised bisection, with points placed at
    # distance delta (+- 1e-6) from the ellipse, on it, inside it, beneath it and on the edge of "beneath".
    rng = np.random.default_rng(int(100 * (b + c + delta)))
    centres = rng.uniform([-1.0, 0.5], [1.0, 2.0], size=(40, 2))
    t = rng.uniform(0, 2 * np.pi, 600)
    on = np.stack([b * np.cos(t), c * np.sin(t)], 1)
    normal = np.stack([c * np.cos(t), b * np.sin(t)], 1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    off = rng.choice([0.0, delta - 1e-6, delta, delta + 1e-6, -0.05, 2 * delta + 0.01], len(t))
    near = on + normal * off[:, None] + centres[rng.integers(0, len(centres), len(t))]
    edge = centres[:20] + np.stack([rng.choice([-b, b], 20), np.full(20, -c - 0.01)], 1)
    pts = np.r_[rng.uniform([-2.0, 0.0], [2.0, 3.0], size=(3000, 2)), near, edge]
    got = avoidance(centres, b, c, pts, delta, _BISECTION_STEPS)
    ref = _avoidance(centres, b, c, pts, delta)
    assert np.array_equal(got, ref) and ref.sum() > len(centres)
    assert avoidance(centres, b, c, np.empty((0, 2)), delta, _BISECTION_STEPS).tolist() == [0.0] * len(centres)


@pytest.mark.parametrize("scene", ["doorway", "tunnel", "flat_floor", "mixed"])
def test_place_mode_fast_equals_the_reference(scene):
    # Every candidate, score and best placement the same on scans of the scenes (the ellipse
    # search's numba paths against its numpy and k-d tree ones).
    import dataclasses

    from sre import scenes

    make = {"doorway": lambda: scenes.doorway(width=1.0, height=2.0), "tunnel": lambda: scenes.tunnel(clearance=0.8),
            "flat_floor": scenes.flat_floor, "mixed": scenes.mixed}[scene]
    head = scenes.pose_matrix((0.0, 0.0, 1.7))
    scan = make().scan(scenes.SpinningLidar(noise_m=0.01, tilts_deg=(0.0, 15.0, 30.0)), sensor_to_base=head,
                       with_seen_area=False)
    a = sre.analyze(scan.points, sensor_to_base=head)
    ref = dataclasses.replace(a.params, implementation="reference")
    found = 0
    for mode in a.robot.modes:
        fast = place_mode(a.plane, mode, a.params)
        assert fast == place_mode(a.plane, mode, ref)
        found += len(fast.candidates)
    assert found > 0 or scene == "mixed"


def test_bad_input():
    with pytest.raises(InvalidInputError, match="semi_axes"):
        score_ellipse((0, 1), (0, 0.5), WORKED_PLANE, [[0, 0]], 0.1)
    with pytest.raises(InvalidInputError):
        score_ellipse((0, np.nan), (0.3, 0.5), WORKED_PLANE, [[0, 0]], 0.1)


def test_the_fast_tests_survive_coordinates_that_overflow():
    # Scaled by semi-axes, coordinates can reach inf (or NaN from inf - inf); the grid then has one
    # cell and every pair is tested: the definitions' answers, no out-of-bounds cell.
    rng = np.random.default_rng(12)
    p = np.r_[rng.uniform(-3, 3, size=(200, 2)), [[np.inf, 0.0], [1e305, -1e305], [np.nan, 1.0]]]
    q = np.r_[p[:30] + [0.5, 0.0], rng.uniform(-3, 3, size=(30, 2)), [[np.inf, 0.0], [-1e305, 1e305]]]
    with np.errstate(all="ignore"):
        d2 = ((p[None, :, :] - q[:, None, :]) ** 2).sum(axis=2)
        want = (d2 <= 1.0).any(axis=1)
        assert np.array_equal(any_inside(p, q), want) and want[:30].all()
        a = avoidance(q[:60], 0.3, 0.4, p, 0.1, _BISECTION_STEPS)
    assert np.array_equal(a, _avoidance(q[:60], 0.3, 0.4, p[:200], 0.1))


def test_a_body_too_small_or_too_large_for_the_search_is_refused():
    from sre.errors import InvalidParameterError
    from sre.robot import Mode

    for lo, hi in (([0, -1e-310, 0], [0.5, 1e-310, 0.5]), ([0, 0, 0], [0.5, 0.0005, 0.5]), ([0, 0, 0], [2e3, 1, 1])):
        with pytest.raises(InvalidParameterError, match="0.001 to 1000 m") as e:
            Mode(name="m", extents_min=lo, extents_max=hi)
        assert e.value.field == "robot.modes.extents"
    Mode(name="m", extents_min=[0, 0, 0], extents_max=[0.001, 1000.0, 0.5])     # the limits themselves pass
