"""Fixed-radius neighbourhood sums (numba), the fast path of the §3 normal averaging.

``radius_sum(p, v, r)[i] = sum of v[j] over all j with |p_i - p_j| <= r`` (i itself
included). Points are bucketed in cubic cells of edge r and sorted by cell key
``(i * nj + j) * nk + k``, so the cells of one (i, j) column are consecutive and the
3 x 3 x 3 neighbourhood of a cell is 9 contiguous runs of the sorted points (found by a
binary search in each neighbouring column). The distance test is exact, so the result
equals the k-d-tree pair sum of the reference path up to floating-point summation order.
Each pair is tested once (a cell meets only the cells after it in key order: half the
tests), on the calling thread with the GIL released: the pipeline runs it beside the
centroid mesh. The inner loop over a run is vectorised (unsigned indices, :mod:`sre._numba`):
measured 2026-12-21, old and new alternated in one process, the 260k sweep's 443k faces
(about 110 neighbours each within 0.1 m, 72M pair tests) 505 -> 208 ms, the 30k sweep's
48.7k faces 23.8 -> 14.2 ms; the sums agree with the old ones to 1e-15 (summation order).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._numba import numba

__all__ = ["radius_sum"]

#: Largest (i, j) column table of the cell grid (two int64 arrays of this length).
_MAX_COLUMNS = 16_000_000


def _kd_tree_sum(p: NDArray[np.float64], v: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(radius, output_type="ndarray")
    acc = v.copy()
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        for axis in range(v.shape[1]):
            acc[:, axis] += np.bincount(i, weights=v[j, axis], minlength=len(acc))
            acc[:, axis] += np.bincount(j, weights=v[i, axis], minlength=len(acc))
    return acc


@numba.njit(cache=True, nogil=True, inline="always")
def _lower_bound_k(cell_k: NDArray[np.int64], lo: int, hi: int, k: int) -> int:
    """First index in [lo, hi) with cell_k >= k (cell_k ascending there)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if cell_k[mid] < k:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True, inline="always")
def _add_run(cell_k: NDArray[np.int64], cell_start: NDArray[np.int64], col_start: NDArray[np.int64], col: int, ck: int,
             run_lo: NDArray[np.int64], run_hi: NDArray[np.int64], n_runs: int) -> int:
    """Append the points of cells k - 1 .. k + 1 of column ``col`` (one contiguous run) if any; new run count."""
    c0 = col_start[col]
    c1 = col_start[col + 1]
    if c1 <= c0:
        return n_runs
    first = _lower_bound_k(cell_k, c0, c1, ck - 1)
    last = _lower_bound_k(cell_k, first, c1, ck + 2)
    if last > first:
        run_lo[n_runs] = cell_start[first]
        run_hi[n_runs] = cell_start[last]
        n_runs += 1
    return n_runs


# 'reassoc' lets LLVM vectorise the three running sums; the distance test itself is exact.
@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _sum3(x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64], vx: NDArray[np.float64],
                vy: NDArray[np.float64], vz: NDArray[np.float64], r2: float, cell_start: NDArray[np.int64],
                cell_ijk: NDArray[np.int64], col_start: NDArray[np.int64], n_i: int, n_j: int,
                order: NDArray[np.int64]) -> NDArray[np.float64]:
    """Sums of three value columns over (x, y, z) points sorted by cell; each pair tested once.

    Row ``order[i]`` of the (N, 3) result is sorted point i's: the rows of the unsorted input.
    """
    n = x.shape[0]
    ox = vx.copy()  # every point counts itself
    oy = vy.copy()
    oz = vz.copy()
    cell_k = np.ascontiguousarray(cell_ijk[:, 2])
    run_lo = np.empty(6, dtype=np.int64)
    run_hi = np.empty(6, dtype=np.int64)
    for c in range(cell_ijk.shape[0]):
        ci = cell_ijk[c, 0]
        cj = cell_ijk[c, 1]
        ck = cell_ijk[c, 2]
        a1 = cell_start[c + 1]
        # later cells of the own column (k + 1 only), then the four later columns (k - 1 .. k + 1)
        n_runs = 0
        if c + 1 < cell_ijk.shape[0] and cell_ijk[c + 1, 0] == ci and cell_ijk[c + 1, 1] == cj \
                and cell_k[c + 1] == ck + 1:
            run_lo[0] = cell_start[c + 1]
            run_hi[0] = cell_start[c + 2]
            n_runs = 1
        for q in range(4):
            ni = ci + (0 if q == 0 else 1)
            nj = cj + (1 if q == 0 else q - 2)
            if ni >= n_i or nj < 0 or nj >= n_j:
                continue
            n_runs = _add_run(cell_k, cell_start, col_start, ni * n_j + nj, ck, run_lo, run_hi, n_runs)
        for i in range(cell_start[c], a1):
            px = x[i]
            py = y[i]
            pz = z[i]
            wx = vx[i]
            wy = vy[i]
            wz = vz[i]
            sx = 0.0
            sy = 0.0
            sz = 0.0
            for q in range(-1, n_runs):
                lo = i + 1 if q < 0 else run_lo[q]  # q = -1: the rest of the own cell
                hi = a1 if q < 0 else run_hi[q]
                for j in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no negative-index wraparound
                    dx = x[j] - px
                    dy = y[j] - py
                    dz = z[j] - pz
                    w = 1.0 if dx * dx + dy * dy + dz * dz <= r2 else 0.0
                    sx += w * vx[j]
                    sy += w * vy[j]
                    sz += w * vz[j]
                    ox[j] += w * wx
                    oy[j] += w * wy
                    oz[j] += w * wz
            ox[i] += sx
            oy[i] += sy
            oz[i] += sz
    out = np.empty((n, 3))
    for i in range(n):
        o = order[i]
        out[o, 0] = ox[i]
        out[o, 1] = oy[i]
        out[o, 2] = oz[i]
    return out


@numba.njit(cache=True, nogil=True)
def _sorted_columns(a: NDArray[np.float64], order: NDArray[np.int64], first: int
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Columns first .. first + 2 of (N, k) ``a`` in the row order ``order``, each contiguous (zeros past k)."""
    n = order.shape[0]
    cols = np.zeros((3, n))
    for q in range(min(3, a.shape[1] - first)):
        for i in range(n):
            cols[q, i] = a[order[i], first + q]
    return cols[0], cols[1], cols[2]


@numba.njit(cache=True, nogil=True)
def _bounds(p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-axis min and max of (N, 3) points (N >= 1)."""
    lo = p[0].copy()
    hi = p[0].copy()
    for t in range(1, p.shape[0]):
        for q in range(3):
            v = p[t, q]
            if v < lo[q]:
                lo[q] = v
            if v > hi[q]:
                hi[q] = v
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _bucket(p: NDArray[np.float64], lo: NDArray[np.float64], cell: float):
    """Sort points by cell key (stable): counting sort by (i, j) column, then by k within a column.

    ``lo`` (3,) is the points' per-axis minimum (:func:`_bounds`), ``cell`` the cell edge [m].

    Returns (order, cell_start, cell_ijk, col_start, n_i, n_j).
    """
    n = p.shape[0]
    ijk = np.empty((n, 3), dtype=np.int64)
    span = np.zeros(3, dtype=np.int64)
    for t in range(n):
        for q in range(3):
            v = np.int64(np.floor((p[t, q] - lo[q]) / cell))
            ijk[t, q] = v
            if v + 1 > span[q]:
                span[q] = v + 1
    n_i, n_j = span[0], span[1]
    col_count = np.zeros(n_i * n_j + 1, dtype=np.int64)
    for t in range(n):
        col_count[ijk[t, 0] * n_j + ijk[t, 1] + 1] += 1
    point_col_start = np.cumsum(col_count)
    fill = point_col_start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for t in range(n):
        col = ijk[t, 0] * n_j + ijk[t, 1]
        order[fill[col]] = t
        fill[col] += 1
    kk = np.empty(n, dtype=np.int64)
    for c in range(n_i * n_j):  # stable sort by k inside each column
        a = point_col_start[c]
        b = point_col_start[c + 1]
        if b - a > 1:
            for t in range(a, b):
                kk[t] = ijk[order[t], 2]
            seg = np.argsort(kk[a:b], kind="mergesort")
            order[a:b] = order[a:b][seg]
    n_cells = 0
    for t in range(n):
        if t == 0 or ijk[order[t], 0] != ijk[order[t - 1], 0] or ijk[order[t], 1] != ijk[order[t - 1], 1] \
                or ijk[order[t], 2] != ijk[order[t - 1], 2]:
            n_cells += 1
    cell_start = np.empty(n_cells + 1, dtype=np.int64)
    cell_ijk = np.empty((n_cells, 3), dtype=np.int64)
    col_start = np.zeros(n_i * n_j + 1, dtype=np.int64)  # first cell of each column
    c = -1
    for t in range(n):
        o = order[t]
        if t == 0 or ijk[o, 0] != cell_ijk[c, 0] or ijk[o, 1] != cell_ijk[c, 1] or ijk[o, 2] != cell_ijk[c, 2]:
            c += 1
            cell_start[c] = t
            for q in range(3):
                cell_ijk[c, q] = ijk[o, q]
            col_start[ijk[o, 0] * n_j + ijk[o, 1] + 1] += 1
    cell_start[n_cells] = n
    col_start = np.cumsum(col_start)
    return order, cell_start, cell_ijk, col_start, n_i, n_j


def radius_sum(points: NDArray[np.float64], values: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """Sum of ``values`` (N, k) over the points within ``radius`` [m] of each point (N, 3), itself included.

    One thread, with the GIL released (the pipeline runs it beside the centroid mesh); deterministic.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        return radius_sum(p, v[:, None], radius)[:, 0]
    if len(p) == 0 or v.shape[1] == 0:
        return np.zeros_like(v)
    lo, hi = _bounds(p)
    extent = np.floor((hi - lo) / radius) + 1
    if extent[0] * extent[1] > _MAX_COLUMNS:  # a sparse cloud kilometres wide: k-d tree pairs instead
        return _kd_tree_sum(p, v, radius)
    order, cell_start, cell_ijk, col_start, n_i, n_j = _bucket(p, lo, float(radius))
    xyz = _sorted_columns(p, order, 0)
    k = v.shape[1]
    v = np.ascontiguousarray(v)
    parts = [_sum3(*xyz, *_sorted_columns(v, order, g), radius * radius, cell_start, cell_ijk, col_start, int(n_i),
                   int(n_j), order) for g in range(0, k, 3)]  # three value columns per pass
    return parts[0] if k == 3 else np.concatenate(parts, axis=1)[:, :k]


@numba.njit(cache=True, nogil=True)
def _query_sum3(qx: NDArray[np.float64], qy: NDArray[np.float64], qz: NDArray[np.float64],
                ref: NDArray[np.float64], cos_gate: float, x: NDArray[np.float64], y: NDArray[np.float64],
                z: NDArray[np.float64], vx: NDArray[np.float64], vy: NDArray[np.float64], vz: NDArray[np.float64],
                gate: NDArray[np.float64], lo: NDArray[np.float64], cell: float, cell_start: NDArray[np.int64],
                cell_ijk: NDArray[np.int64], col_start: NDArray[np.int64], n_i: int,
                n_j: int) -> NDArray[np.float64]:
    """For each query q: the sum of (vx, vy, vz)[j] over the sorted points j within ``cell`` of q whose gate
    vector lies within the gate of ``ref[q]`` (``g_j . ref_q >= cos_gate * |g_j|``)."""
    nq = qx.shape[0]
    out = np.zeros((nq, 3))
    cell_k = np.ascontiguousarray(cell_ijk[:, 2])
    r2 = cell * cell
    for q in range(nq):
        px = qx[q]
        py = qy[q]
        pz = qz[q]
        ci = np.int64(np.floor((px - lo[0]) / cell))
        cj = np.int64(np.floor((py - lo[1]) / cell))
        ck = np.int64(np.floor((pz - lo[2]) / cell))
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for ni in range(ci - 1, ci + 2):
            if ni < 0 or ni >= n_i:
                continue
            for nj in range(cj - 1, cj + 2):
                if nj < 0 or nj >= n_j:
                    continue
                col = ni * n_j + nj
                c0 = col_start[col]
                c1 = col_start[col + 1]
                if c1 <= c0:
                    continue
                first = _lower_bound_k(cell_k, c0, c1, ck - 1)
                last = _lower_bound_k(cell_k, first, c1, ck + 2)
                for j in range(np.uint64(cell_start[first]), np.uint64(cell_start[last])):  # unsigned: see _sum3
                    dx = x[j] - px
                    dy = y[j] - py
                    dz = z[j] - pz
                    if dx * dx + dy * dy + dz * dz > r2:
                        continue
                    g0 = gate[j, 0]
                    g1 = gate[j, 1]
                    g2 = gate[j, 2]
                    if g0 * ref[q, 0] + g1 * ref[q, 1] + g2 * ref[q, 2] < cos_gate * math.sqrt(g0 * g0 + g1 * g1
                                                                                               + g2 * g2):
                        continue
                    sx += vx[j]
                    sy += vy[j]
                    sz += vz[j]
        out[q, 0] = sx
        out[q, 1] = sy
        out[q, 2] = sz
    return out


def gated_radius_sum(points: NDArray[np.float64], values: NDArray[np.float64], queries: NDArray[np.int64],
                     reference: NDArray[np.float64], radius: float, cos_gate: float,
                     gate: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """For the rows ``queries`` of ``points`` (N, 3): the sum of the 3-vectors ``values`` (N, 3) over the
    points within ``radius`` [m] whose ``gate`` vector (N, 3; default ``values``) lies within the gate of
    ``reference`` (Q, 3): ``g . ref >= cos_gate |g|``. One thread, GIL released; deterministic."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    g = v if gate is None else np.asarray(gate, dtype=np.float64)
    q = np.asarray(queries, dtype=np.int64)
    if len(q) == 0 or len(p) == 0:
        return np.zeros((len(q), 3))
    lo, hi = _bounds(p)
    extent = np.floor((hi - lo) / radius) + 1
    if extent[0] * extent[1] > _MAX_COLUMNS:
        return _kd_tree_gated_sum(p, v, q, np.asarray(reference, dtype=np.float64), radius, cos_gate, g)
    order, cell_start, cell_ijk, col_start, n_i, n_j = _bucket(p, lo, float(radius))
    xyz = _sorted_columns(p, order, 0)
    vv = _sorted_columns(np.ascontiguousarray(v), order, 0)
    qp = p[q]
    return _query_sum3(np.ascontiguousarray(qp[:, 0]), np.ascontiguousarray(qp[:, 1]), np.ascontiguousarray(qp[:, 2]),
                       np.ascontiguousarray(reference, dtype=np.float64), float(cos_gate), *xyz, *vv,
                       np.ascontiguousarray(g[order]), lo, float(radius), cell_start, cell_ijk, col_start, int(n_i),
                       int(n_j))


def _kd_tree_gated_sum(p: NDArray[np.float64], v: NDArray[np.float64], q: NDArray[np.int64],
                       ref: NDArray[np.float64], radius: float, cos_gate: float,
                       gate: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """:func:`gated_radius_sum` by k-d tree (the reference path, and kilometre-wide sparse clouds)."""
    from scipy.spatial import cKDTree

    g = v if gate is None else gate
    out = np.zeros((len(q), 3))
    hits = cKDTree(p).query_ball_point(p[q], radius)
    norm = np.linalg.norm(g, axis=1)
    for row, h in enumerate(hits):
        h = np.asarray(h, dtype=np.int64)
        if h.size == 0:
            continue
        use = h[g[h] @ ref[row] >= cos_gate * norm[h]]
        out[row] = v[use].sum(axis=0)
    return out
