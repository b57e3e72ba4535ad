"""Lines of sight of one scan (SPEC §6): which returns lie in a cone around a direction, and where.

Both the virtual plane (a cell is *hidden* when most returns in the cone towards its centre
are nearer than it) and the terrain map (overhead content is *seen through* when most
returns in the cone towards it are farther than it) ask the same question of a scan.

The counts come from one numba pass over the targets (no list of pairs is built); the numpy
path over :func:`_pairs_within` is kept as the reference (``implementation="reference"``) and
the two are compared in ``tests/sre/test_visibility.py``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._delaunay import unit_directions
from ._numba import kernel

__all__ = ["cone_counts", "ConeCounter"]


def cone_counts(points: NDArray[np.float64], origin: NDArray[np.float64], targets: NDArray[np.float64],
                cone_deg: float, tolerance: float, implementation: str = "fast"
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """For each target, count the returns within ``cone_deg`` (half-angle) of its direction from ``origin``.

    Parameters
    ----------
    points : (K, 3) ndarray
        Returns [m], in the same frame as ``origin`` and ``targets``.
    origin : (3,) ndarray
        The sensor origin [m].
    targets : (T, 3) ndarray
        Points whose line of sight is asked [m].
    cone_deg : float
        Half-angle of the cone [deg].
    tolerance : float
        A return is *nearer* than a target when its range is below the target's minus this,
        *farther* when above the target's plus this [m].
    implementation : {'fast', 'reference'}
        The numba pass, or numpy over the explicit pairs (same counts).

    Returns
    -------
    in_cone, nearer, farther : (T,) ndarray of int64
        Returns in the cone, and how many of them are nearer / farther than the target.
    directions : (T, 3) ndarray
        Unit directions from ``origin`` to each target.

    Examples
    --------
    >>> pts = np.array([[2.0, 0.0, 0.0], [4.0, 0.01, 0.0], [0.0, 3.0, 0.0]])
    >>> n, near, far, _ = cone_counts(pts, np.zeros(3), np.array([[3.0, 0.0, 0.0]]), 2.0, 0.1)
    >>> n.tolist(), near.tolist(), far.tolist()
    ([2], [1], [1])
    """
    return ConeCounter(points, origin, cone_deg, tolerance, implementation)(targets)


class ConeCounter:
    """:func:`cone_counts` of one scan for several sets of targets: the returns are hashed once.

    Same arguments as :func:`cone_counts` but the targets; calling it with (T, 3) targets gives
    what :func:`cone_counts` gives for them.
    """

    def __init__(self, points: NDArray[np.float64], origin: NDArray[np.float64], cone_deg: float, tolerance: float,
                 implementation: str = "fast") -> None:
        self.origin = np.asarray(origin, dtype=np.float64)
        self.chord = 2.0 * math.sin(math.radians(cone_deg) / 2.0)
        self.span = int(math.floor(2.0 / self.chord)) + 3
        self.tolerance = float(tolerance)
        self.implementation = implementation
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if implementation == "fast" and self.chord > 0 and 0 < self.span ** 3 <= _MAX_CUBES:
            # one numba pass: the directions, their cubes and a stable counting sort by cube (not when a
            # range overflowed to inf, rows of NaN: numpy's sort below takes those)
            *hashed, ok = _hashed_kernel(np.ascontiguousarray(pts), self.origin, self.chord, self.span)
            if ok:
                self.sorted = tuple(hashed)
                self.r_pts = self.sorted[2]
                return
        d_pts = pts - self.origin
        r_pts = np.linalg.norm(d_pts, axis=1)
        ok = r_pts > 1e-9
        self.r_pts = r_pts[ok]
        self.u_pts = d_pts[ok] / self.r_pts[:, None]
        if implementation == "fast" and len(self.r_pts):
            key_p = _cube_keys(self.u_pts, self.chord, self.span)
            order = np.argsort(key_p, kind="stable")
            self.sorted = (key_p[order], np.ascontiguousarray(self.u_pts[order]), np.ascontiguousarray(self.r_pts[order]))

    def __call__(self, targets: NDArray[np.float64]
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        d_t = np.asarray(targets, dtype=np.float64).reshape(-1, 3) - self.origin
        r_t = np.linalg.norm(d_t, axis=1)
        u_t = d_t / np.maximum(r_t, 1e-12)[:, None]
        n_t = len(u_t)
        in_cone = np.zeros(n_t, dtype=np.int64)
        nearer = np.zeros(n_t, dtype=np.int64)
        farther = np.zeros(n_t, dtype=np.int64)
        if len(self.r_pts) == 0 or n_t == 0:
            return in_cone, nearer, farther, u_t
        if self.implementation == "fast":   # (the returns sorted by cube, hashed at construction)
            _counts_kernel(*self.sorted, _cube_keys(u_t, self.chord, self.span), np.ascontiguousarray(u_t),
                           np.ascontiguousarray(r_t), float(self.chord), self.tolerance, self.span, in_cone, nearer,
                           farther)
            return in_cone, nearer, farther, u_t
        owner, flat = _pairs_within(self.u_pts, u_t, self.chord)
        in_cone = np.bincount(owner, minlength=n_t).astype(np.int64)
        if in_cone.sum():
            r_hit, r_own = self.r_pts[flat], r_t[owner]
            nearer = np.bincount(owner, weights=r_hit < r_own - self.tolerance, minlength=n_t).astype(np.int64)
            farther = np.bincount(owner, weights=r_hit > r_own + self.tolerance, minlength=n_t).astype(np.int64)
        return in_cone, nearer, farther, u_t


#: Most cubes (``span ** 3``) for the counting sort of :func:`_hashed_py` (one int64 each); narrower
#: cones fall back to numpy's sort. A 2-degree cone has 61^3 = 227k.
_MAX_CUBES = 1 << 24


def _hashed_py(points, origin, chord, span):  # pragma: no cover - compiled by numba
    """(keys, u, r, True) of the returns more than 1e-9 m from ``origin``, sorted by cube key (stable):
    the numpy expressions of the reference path term for term (norm, then division, floor, key);
    (empty, empty, empty, False) when a direction is not finite (a range that overflowed)."""
    u, rows = unit_directions(points, origin, 1e-9)
    m = u.shape[0]
    r = np.empty(m)
    for i in range(m):
        dx = points[rows[i], 0] - origin[0]
        dy = points[rows[i], 1] - origin[1]
        dz = points[rows[i], 2] - origin[2]
        r[i] = math.sqrt(dx * dx + dy * dy + dz * dz)    # the range unit_directions divided by
    half = span // 2
    key = np.empty(m, dtype=np.int64)
    start = np.zeros(span * span * span + 1, dtype=np.int64)
    for i in range(m):
        ux = u[i, 0]
        uy = u[i, 1]
        uz = u[i, 2]
        fx = math.floor(ux / chord) + half
        fy = math.floor(uy / chord) + half
        fz = math.floor(uz / chord) + half
        if not (0.0 <= fx < span and 0.0 <= fy < span and 0.0 <= fz < span):   # an overflowed range: NaN
            return np.empty(0, dtype=np.int64), u[:0], r[:0], False
        k = (int(fx) * span + int(fy)) * span + int(fz)
        key[i] = k
        start[k + 1] += 1
    for c in range(span * span * span):
        start[c + 1] += start[c]
    keys = np.empty(m, dtype=np.int64)
    u_sorted = np.empty((m, 3))
    r_sorted = np.empty(m)
    for i in range(m):
        k = key[i]
        j = start[k]
        start[k] = j + 1
        keys[j] = k
        u_sorted[j, 0] = u[i, 0]
        u_sorted[j, 1] = u[i, 1]
        u_sorted[j, 2] = u[i, 2]
        r_sorted[j] = r[i]
    return keys, u_sorted, r_sorted, True


_hashed_kernel = kernel(cache=True, nogil=True)(_hashed_py)


def _cube_keys(u: NDArray[np.float64], chord: float, span: int) -> NDArray[np.int64]:
    """Flat index of the cube of edge `chord` holding each unit vector (`span` cubes per axis)."""
    cell = np.floor(u / chord).astype(np.int64) + (span // 2)
    return (cell[:, 0] * span + cell[:, 1]) * span + cell[:, 2]


def _counts_py(sorted_keys, u_sorted, r_sorted, key_t, u_t, r_t, chord, tolerance, span, in_cone, nearer,
               farther):  # pragma: no cover - compiled by numba
    c2 = chord * chord
    for t in range(u_t.shape[0]):
        n = 0
        near = 0
        far = 0
        tx, ty, tz, rt = u_t[t, 0], u_t[t, 1], u_t[t, 2], r_t[t]
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                mid = key_t[t] + (dx * span + dy) * span        # the three cubes dz = -1, 0, 1 are consecutive keys
                lo = np.searchsorted(sorted_keys, mid - 1)
                hi = np.searchsorted(sorted_keys, mid + 2)
                for k in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no negative-index wraparound
                    ex = u_sorted[k, 0] - tx
                    ey = u_sorted[k, 1] - ty
                    ez = u_sorted[k, 2] - tz
                    if ex * ex + ey * ey + ez * ez <= c2:
                        n += 1
                        if r_sorted[k] < rt - tolerance:
                            near += 1
                        elif r_sorted[k] > rt + tolerance:
                            far += 1
        in_cone[t] = n
        nearer[t] = near
        farther[t] = far


_counts_kernel = kernel(cache=True, nogil=True)(_counts_py)


def _pairs_within(u_pts: NDArray[np.float64], u_t: NDArray[np.float64],
                  chord: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(target, point) index pairs with ``|u_pts[point] - u_t[target]| <= chord``, sorted by target, then point.

    The unit vectors are hashed into cubes of edge `chord`: a point within `chord` of a target
    lies in one of the 27 cubes around the target's, so only those are compared (the same
    pairs as a k-d tree's ball query, without building one per scan).

    >>> u = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [np.cos(0.01), np.sin(0.01), 0.0]])
    >>> [a.tolist() for a in _pairs_within(u, np.array([[1.0, 0.0, 0.0]]), 0.02)]
    [[0, 0], [0, 2]]
    """
    if len(u_pts) == 0 or len(u_t) == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    span = int(math.floor(2.0 / chord)) + 3                      # cube coordinates of the unit sphere, offset
    key_p = _cube_keys(u_pts, chord, span)
    order = np.argsort(key_p, kind="stable")
    sorted_keys = key_p[order]
    d = np.arange(-1, 2)
    offsets = ((d[:, None, None] * span + d[None, :, None]) * span + d[None, None, :]).ravel()   # (27,)
    key_t = _cube_keys(u_t, chord, span)[:, None] + offsets[None, :]
    lo = np.searchsorted(sorted_keys, key_t, side="left").ravel()
    hi = np.searchsorted(sorted_keys, key_t, side="right").ravel()
    counts = hi - lo
    owner = np.repeat(np.repeat(np.arange(len(u_t)), offsets.size), counts)
    starts = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    cand = order[np.arange(counts.sum()) + starts]
    diff = u_pts[cand] - u_t[owner]
    keep = np.einsum("ij,ij->i", diff, diff) <= chord * chord
    owner, cand = owner[keep], cand[keep]
    by = np.lexsort((cand, owner))
    return owner[by], cand[by]
