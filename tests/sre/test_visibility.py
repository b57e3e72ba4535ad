"""Lines of sight (sre._visibility): the cone neighbours equal a k-d tree's ball query; counts by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sre._visibility import ConeCounter, _pairs_within, cone_counts


def _unit(a):
    return a / np.linalg.norm(a, axis=1)[:, None]


@pytest.mark.parametrize("n, t, chord", [(5000, 300, 0.035), (300, 2000, 0.2), (40, 10, 1.5), (20000, 50, 0.003)])
def test_cone_pairs_equal_a_ball_query(n, t, chord):
    rng = np.random.default_rng(1234)
    pts = _unit(rng.normal(size=(n, 3)))
    near = pts[: min(n, t - t // 2)]                   # half of the targets right next to returns
    targets = _unit(np.concatenate([rng.normal(size=(t // 2, 3)), near + 1e-3 * rng.normal(size=near.shape)]))
    owner, flat = _pairs_within(pts, targets, chord)
    hits = cKDTree(pts).query_ball_point(targets, chord)
    assert owner.tolist() == np.repeat(np.arange(len(targets)), [len(h) for h in hits]).tolist()
    assert flat.tolist() == [i for h in hits for i in sorted(h)]


@pytest.mark.parametrize("implementation", ["fast", "reference"])
def test_cone_counts_by_hand(implementation):
    # From the origin, a target 3 m along +x; returns at 2 m and 4 m along +x (in the cone), one 1 degree off at
    # 3.05 m (in the cone, neither nearer nor farther by more than 0.1 m), one 5 degrees off (outside).
    off = lambda deg, r: [r * math.cos(math.radians(deg)), r * math.sin(math.radians(deg)), 0.0]  # noqa: E731
    pts = np.array([[2.0, 0, 0], [4.0, 0, 0], off(1.0, 3.05), off(5.0, 3.0)])
    n, near, far, u = cone_counts(pts, np.zeros(3), np.array([[3.0, 0, 0], [0, 0, 5.0]]), 2.0, 0.1, implementation)
    assert n.tolist() == [3, 0] and near.tolist() == [1, 0] and far.tolist() == [1, 0]
    assert u.tolist() == [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    empty = cone_counts(np.empty((0, 3)), np.zeros(3), np.array([[1.0, 0, 0]]), 2.0, 0.1, implementation)
    assert [a.tolist() for a in empty[:3]] == [[0], [0], [0]]


@pytest.mark.parametrize("n, t, cone_deg, seed", [(20000, 3000, 2.0, 1), (500, 4000, 10.0, 2), (3000, 200, 0.2, 3),
                                                  (50, 50, 60.0, 4)])
def test_the_fast_counts_equal_the_reference(n, t, cone_deg, seed):
    rng = np.random.default_rng(seed)
    origin = np.array([0.3, -0.2, 1.7])
    pts = origin + _unit(rng.normal(size=(n, 3))) * rng.uniform(0.5, 20.0, size=(n, 1))
    pts[: n // 10] = np.round(pts[: n // 10], 1)                  # lattice points: ties on cube faces and ranges
    targets = np.concatenate([origin + _unit(rng.normal(size=(t // 2, 3))) * rng.uniform(0.5, 20.0, (t // 2, 1)),
                              pts[rng.integers(0, n, t - t // 2)] + 0.01 * rng.normal(size=(t - t // 2, 3))])
    fast = cone_counts(pts, origin, targets, cone_deg, 0.1, "fast")
    ref = cone_counts(pts, origin, targets, cone_deg, 0.1, "reference")
    assert fast[0].sum() > 0 and fast[1].sum() + fast[2].sum() > 0                # the case is not empty
    for a, b in zip(fast, ref):
        assert a.dtype == b.dtype and np.array_equal(a, b)


@pytest.mark.parametrize("cone_deg", [2.0, 30.0])
def test_the_returns_hashed_in_one_pass_equal_numpys_sort(cone_deg):
    # The fast counter's returns (cube keys, directions, ranges) in one numba pass with a counting sort:
    # bit for bit numpy's norm, division, floor and stable argsort. A return at the origin is dropped.
    from sre._visibility import _MAX_CUBES, _cube_keys, _hashed_kernel

    rng = np.random.default_rng(5)
    origin = np.array([0.3, -0.2, 1.7])
    pts = origin + rng.normal(size=(50_000, 3)) * rng.uniform(0.1, 50.0, size=(50_000, 1))
    pts[:5000] = np.round(pts[:5000], 1)                     # ties on cube faces
    pts[7] = origin
    counter = ConeCounter(pts, origin, cone_deg, 0.1, "fast")
    assert counter.span ** 3 <= _MAX_CUBES
    d = pts - origin
    r = np.linalg.norm(d, axis=1)
    ok = r > 1e-9
    u = d[ok] / r[ok][:, None]
    key = _cube_keys(u, counter.chord, counter.span)
    order = np.argsort(key, kind="stable")
    *got, fine = _hashed_kernel(pts, origin, counter.chord, counter.span)
    assert fine and [a.tobytes() for a in got] == [a.tobytes() for a in (key[order], u[order], r[ok][order])]
    assert len(got[2]) == len(pts) - 1


def test_ranges_that_overflow_count_as_the_reference_counts_them():
    # A return 1.7e308 m out from an origin at -1e308 m: its offset overflows to inf and its direction
    # to NaN (inf / inf). The counting sort cannot place a NaN cube: the fast counter then sorts as
    # numpy does, and counts as the reference does.
    from sre._visibility import _hashed_kernel

    rng = np.random.default_rng(8)
    origin = np.array([-1e308, 0.0, 0.0])
    pts = np.r_[origin + _unit(rng.normal(size=(500, 3))) * 5.0, [[1.7e308, 0.0, 0.0]]]
    targets = np.r_[origin + (pts[:50] - origin) * 1.1, origin + [[1.0, 0.0, 0.0]]]
    with np.errstate(all="ignore"):                  # numpy's own overflow warnings
        counter = ConeCounter(pts, origin, 2.0, 0.1, "fast")
        assert _hashed_kernel(pts, origin, counter.chord, counter.span)[-1] is False
        got = cone_counts(pts, origin, targets, 2.0, 0.1, "fast")
        want = cone_counts(pts, origin, targets, 2.0, 0.1, "reference")
    assert got[0].sum() > 0 and all(np.array_equal(g, w) for g, w in zip(got[:3], want[:3]))


@pytest.mark.parametrize("implementation", ["fast", "reference"])
def test_one_counter_answers_several_target_sets_as_separate_counts_do(implementation):
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(3000, 3)) * [4.0, 4.0, 1.0]
    origin = np.array([0.2, -0.1, 1.0])
    counter = ConeCounter(pts, origin, 2.0, 0.1, implementation)
    for seed in (1, 2):
        targets = np.random.default_rng(seed).normal(size=(400, 3)) * 3.0
        got, want = counter(targets), cone_counts(pts, origin, targets, 2.0, 0.1, "reference")   # fresh, numpy
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
        assert got[0].sum() > 0                                     # the cones hold returns: not a vacuous match


@pytest.mark.parametrize("cone_deg", [500.0, 250.0, 359.0])
def test_a_cone_past_half_a_turn_counts_as_the_reference_does(cone_deg):
    # 2 sin(cone / 2) is negative past 360 degrees and the cubes' span with it: the counting sort
    # wrote outside its table there (a worker died of SIGSEGV in the schema fuzz test, visibility_cone_deg
    # 500); such a cone now takes numpy's sort. Params refuses a half-angle over 90 degrees.
    from sre.errors import InvalidParameterError
    from sre.params import Params

    rng = np.random.default_rng(int(cone_deg))
    pts = rng.normal(size=(3000, 3)) * 5
    targets = rng.normal(size=(200, 3))
    fast = cone_counts(pts, np.zeros(3), targets, cone_deg, 0.1, "fast")
    ref = cone_counts(pts, np.zeros(3), targets, cone_deg, 0.1, "reference")
    assert all(np.array_equal(a, b) for a, b in zip(fast, ref))
    with pytest.raises(InvalidParameterError, match="visibility_cone_deg"):
        Params(visibility_cone_deg=cone_deg)


def test_the_cone_is_bounded_where_its_cubes_stay_countable():
    # Under 0.01 degrees the cubes' span overflowed the keys (1e-300 degrees: an OverflowError, a 500);
    # the published schema says [0.01, 90].
    from api._schema_bounds import field_schemas
    from sre.errors import InvalidParameterError
    from sre.params import Params

    for bad in (1e-300, 0.0099, 90.5):
        with pytest.raises(InvalidParameterError, match=r"\[0.01, 90\]"):
            Params(visibility_cone_deg=bad)
    assert Params(visibility_cone_deg=0.01).visibility_cone_deg == 0.01
    assert field_schemas(lambda **kw: Params(**kw), Params)["visibility_cone_deg"] == {
        "type": "number", "minimum": 0.01, "maximum": 90.0}
