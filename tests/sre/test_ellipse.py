import numpy as np
import pytest

import sre
from sre.ellipse import _any_inside, distance_to_ellipse, score_ellipse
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


def test_a_placement_is_blocked_by_a_point_inside_or_on_its_ellipse():
    # Scaled coordinates (the ellipse is the unit disc): a point on the boundary blocks it
    # (Eq. 14's "inside" includes the boundary); one just outside does not.
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0], [40.0, 0.0]])
    pts = np.array([[0.5, 0.5],               # inside the first
                    [11.0, 0.0],              # on the second's boundary
                    [20.0, -1.0],             # on the third's
                    [31.0 + 1e-9, 0.0],       # just outside the fourth
                    [45.0, 0.0]])
    assert _any_inside(pts, centres).tolist() == [True, True, True, False, False]
    # Against counting the points of each unit ball (what the search did before), on random clouds.
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    for n in (1, 40, 2000):
        p = rng.uniform(-5, 5, size=(n, 2))
        q = np.concatenate([rng.uniform(-5, 5, size=(300, 2)), p[:20] + [1.0, 0.0]])  # some exactly 1 away
        counts = cKDTree(p).query_ball_point(q, 1.0, return_length=True)
        assert np.array_equal(_any_inside(p, q), counts > 0)


def test_bad_input():
    with pytest.raises(InvalidInputError, match="semi_axes"):
        score_ellipse((0, 1), (0, 0.5), WORKED_PLANE, [[0, 0]], 0.1)
    with pytest.raises(InvalidInputError):
        score_ellipse((0, np.nan), (0.3, 0.5), WORKED_PLANE, [[0, 0]], 0.1)
