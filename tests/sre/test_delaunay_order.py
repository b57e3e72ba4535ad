"""The triangulation's insertion order (BRIO along a Hilbert curve) and the order of its triangles,
against plain-Python statements of their definitions (sre._delaunay)."""

import math

import numpy as np
import pytest
from scipy.spatial import Delaunay

import sre._delaunay as dl
from sre._numba import trailing_zeros

_M64 = (1 << 64) - 1


def _d2xy(side: int, d: int) -> tuple[int, int]:
    """Wikipedia's Hilbert ``d2xy``: position d along the curve of side ``side`` -> (x, y)."""
    x = y = 0
    s, t = 1, d
    while s < side:
        rx = 1 & (t // 2)
        ry = 1 & (t ^ rx)
        if ry == 0:
            if rx == 1:
                x, y = s - 1 - x, s - 1 - y
            x, y = y, x
        x, y = x + s * rx, y + s * ry
        t //= 4
        s *= 2
    return x, y


def _mix(i: int) -> int:
    """splitmix64's finaliser of i + golden ratio, as ``sre._delaunay._mix``."""
    z = (i + 0x9E3779B97F4A7C15) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def _reference_order(c: np.ndarray) -> np.ndarray:
    """The insertion order by its definition: by round, then the cell's position on the curve, then index."""
    n = len(c)
    g = max(1, int(math.sqrt(n / 2.0)))
    k = max(0, math.ceil(math.log2(g))) if g > 1 else 0
    d_of = {_d2xy(1 << k, d): d for d in range(1 << (2 * k))}
    lo, hi = c.min(axis=0), c.max(axis=0)
    scale = g / np.maximum(hi - lo, 1e-300)
    cells = np.minimum(((c - lo) * scale).astype(np.int64), g - 1)
    key = np.array([d_of[(int(x), int(y))] for x, y in cells])
    bits = dl._ROUND_BITS                      # rounds growing 2^bits-fold: the fewest with 2^(bits r) >= n
    n_rounds = 1
    while 2 ** (bits * n_rounds) < n:
        n_rounds += 1
    rnd = np.array([n_rounds - 1 - min(trailing_zeros(_mix(i)) // bits, n_rounds - 1) for i in range(n)])
    return np.lexsort((np.arange(n), key, rnd))


@pytest.mark.parametrize(("k", "g"), [(0, 1), (1, 2), (2, 3), (3, 5), (4, 16), (7, 117), (8, 156)])
def test_hilbert_index_of_each_cell_is_the_curves(k, g):
    want = np.full(g * g, -1)
    for d in range(1 << (2 * k)):
        x, y = _d2xy(1 << k, d)
        if x < g and y < g:
            want[y * g + x] = d
    assert np.array_equal(dl._hilbert_cells(k, g), want)


@pytest.mark.parametrize("n", [3, 4, 17, 100, 2000])
def test_insertion_order_is_its_definition(n):
    c = np.random.default_rng(n).normal(size=(n, 2))
    got = dl._brio_order(c)
    assert np.array_equal(np.sort(got), np.arange(n))
    assert np.array_equal(got, _reference_order(c))


def test_trailing_zeros_in_python_and_in_a_kernel():
    values = [0, 1, 2, 3, 8, 12, 1 << 40, 1 << 63, _M64] + [_mix(i) for i in range(50)]
    want = [64 if v == 0 else (v & -v).bit_length() - 1 for v in values]
    assert [trailing_zeros(v) for v in values] == want
    # in a kernel (the insertion order's rounds, eightfold: 4 for 4096 = 8^4 points): the last round holds
    # about 7/8 of the points, the one before about 7/64
    assert dl._ROUND_BITS == 3
    n = 4096
    order = dl._brio_order(np.random.default_rng(0).random((n, 2)))
    rounds = np.array([4 - 1 - min(tz // 3, 3) for tz in (trailing_zeros(_mix(i)) for i in range(n))])
    assert np.array_equal(np.sort(rounds), rounds[order])
    assert 0.85 < np.mean(rounds == 3) < 0.90 and 0.08 < np.mean(rounds == 2) < 0.14


@pytest.mark.parametrize("n", [10, 500, 20_000])
def test_triangles_come_by_smallest_vertex_and_are_delaunays(n):
    p = np.random.default_rng(n + 1).random((n, 2))
    tri = dl.delaunay_2d(p)
    first = tri.min(axis=1)
    assert np.all(np.diff(first) >= 0)
    canon = {tuple(sorted(t)) for t in tri.tolist()}
    assert canon == {tuple(sorted(t)) for t in Delaunay(p).simplices.tolist()}
    # counter-clockwise, as the lift expects them
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    assert np.all((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) > 0)


def _max_dots(u, cand):
    """max_i u_i . c for each candidate c, by its definition."""
    return (np.asarray(u) @ np.asarray(cand).T).max(axis=0)


def test_sparsest_candidate_is_the_argmin_of_the_closest_directions():
    rng = np.random.default_rng(7)
    axes = np.array([np.eye(3)[k] * s for k in range(3) for s in (1.0, -1.0)])
    for n, spread in ((1, 1.0), (50, 1.0), (3000, 0.3), (3000, 1.0)):
        d = rng.normal(size=(n, 3)) * [1.0, 1.0, spread] + [2.0, 0.0, 0.0]
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        m = u.mean(axis=0)
        cand = np.vstack([-m / np.linalg.norm(m), axes])
        assert dl._sparsest(u, cand) == int(np.argmin(_max_dots(u, cand)))
    # ties go to the first candidate, as with argmin
    u = axes[:4]
    cand = np.vstack([axes[4], axes[5], axes[4]])
    assert _max_dots(u, cand).tolist() == [0.0, 0.0, 0.0] and dl._sparsest(u, cand) == 0
    assert dl._sparsest(u, cand[::-1].copy()) == 0
