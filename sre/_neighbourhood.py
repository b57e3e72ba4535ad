"""Fixed-radius neighbourhood sums (numba), the fast path of the §3 normal averaging.

``radius_sum(p, v, r)[i] = sum of v[j] over all j with |p_i - p_j| <= r`` (i itself
included). Points are bucketed in cubic cells of edge r (:func:`bucket_cells`: two counting
sorts, by layer k then stably by (i, j) column, so the order is (column, k, input index)),
so the cells of one (i, j) column are consecutive and the 3 x 3 x 3 neighbourhood of a cell
is 9 contiguous runs of the sorted points (found by a binary search in each neighbouring
column). The distance test is exact, so the result equals the k-d-tree pair sum of the
reference path up to floating-point summation order. Each pair is tested once (a cell meets
only the cells after it in key order: half the tests), on the calling thread with the GIL
released: the pipeline runs it beside the centroid mesh. The inner loop over a run is
vectorised (unsigned indices, :mod:`sre._numba`): measured 2026-12-21, old and new alternated
in one process, the 260k sweep's 443k faces (about 110 neighbours each within 0.1 m, 72M pair
tests) 505 -> 208 ms, the 30k sweep's 48.7k faces 23.8 -> 14.2 ms; the sums agree with the old
ones to 1e-15 (summation order).

``gated_radius_sum`` (the enlarged footprints of far faces) scans the same cells: a query at
radius ``2^k r`` visits the cells within ``2^k`` of its own, so one bucketing serves every
doubling level (:func:`sre.slope.smooth_normals` builds it once); it buckets again at its own
radius only when there are so many queries that the scan would cost more (:data:`BLOCK_COST`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._numba import kernel

__all__ = ["Cells", "bucket_cells", "gated_radius_sum", "radius_sum", "unit_rows"]

#: Largest (i, j) column table of the cell grid (two int64 arrays of this length).
_MAX_COLUMNS = 16_000_000
#: :func:`gated_radius_sum` scans the given finer cells while queries x (2m + 1)^2 columns <= this x points,
#: else buckets the points again at its radius. Measured on the 16k sweep's 29k faces (2026-12-21): the scan
#: costs the same at a ratio of about 3 (level 1) to 10 (level 3) and at most 15 % more up to 160, since
#: the distance tests, not the columns, dominate.
BLOCK_COST = 4.0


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


@kernel(cache=True, nogil=True, inline="always")
def _lower_bound_k(cell_k: NDArray[np.int64], lo: int, hi: int, k: int) -> int:
    """First index in [lo, hi) with cell_k >= k (cell_k ascending there)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if cell_k[mid] < k:
            lo = mid + 1
        else:
            hi = mid
    return lo


@kernel(cache=True, nogil=True, inline="always")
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
@kernel(cache=True, nogil=True, fastmath={"reassoc", "contract"})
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


@kernel(cache=True, nogil=True)
def _sorted_columns(a: NDArray[np.float64], order: NDArray[np.int64], first: int
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Columns first .. first + 2 of (N, k) ``a`` in the row order ``order``, each contiguous (zeros past k)."""
    n = order.shape[0]
    cols = np.zeros((3, n))
    for q in range(min(3, a.shape[1] - first)):
        for i in range(n):
            cols[q, i] = a[order[i], first + q]
    return cols[0], cols[1], cols[2]


@kernel(cache=True, nogil=True)
def unit_rows(acc: NDArray[np.float64], fallback: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows of (N, 3) ``acc`` divided by their norms; ``fallback``'s row where the norm is 0 (or NaN)."""
    out = np.empty_like(acc)
    for i in range(acc.shape[0]):
        norm = math.sqrt(acc[i, 0] * acc[i, 0] + acc[i, 1] * acc[i, 1] + acc[i, 2] * acc[i, 2])
        for q in range(3):
            out[i, q] = acc[i, q] / norm if norm > 0 else fallback[i, q]
    return out


@kernel(cache=True, nogil=True)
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


@kernel(cache=True, nogil=True)
def _bucket(p: NDArray[np.float64], lo: NDArray[np.float64], cell: float):
    """Sort points by cell key, stably: a counting sort by k, then a stable one by (i, j) column.

    ``lo`` (3,) is the points' per-axis minimum (:func:`_bounds`), ``cell`` the cell edge [m]. Two
    counting passes, O(N + columns + layers): the order is (column, k, input index).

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
    n_i, n_j, n_k = span[0], span[1], span[2]
    fill = np.zeros(n_k + 1, dtype=np.int64)
    for t in range(n):
        fill[ijk[t, 2] + 1] += 1
    for c in range(n_k):
        fill[c + 1] += fill[c]
    by_k = np.empty(n, dtype=np.int64)
    for t in range(n):
        by_k[fill[ijk[t, 2]]] = t
        fill[ijk[t, 2]] += 1
    col_fill = np.zeros(n_i * n_j + 1, dtype=np.int64)
    for t in range(n):
        col_fill[ijk[t, 0] * n_j + ijk[t, 1] + 1] += 1
    for c in range(n_i * n_j):
        col_fill[c + 1] += col_fill[c]
    order = np.empty(n, dtype=np.int64)
    for s in range(n):
        t = by_k[s]
        col = ijk[t, 0] * n_j + ijk[t, 1]
        order[col_fill[col]] = t
        col_fill[col] += 1
    n_cells = 0
    for s in range(n):
        t = order[s]
        if s == 0 or ijk[t, 0] != ijk[order[s - 1], 0] or ijk[t, 1] != ijk[order[s - 1], 1] \
                or ijk[t, 2] != ijk[order[s - 1], 2]:
            n_cells += 1
    cell_start = np.empty(n_cells + 1, dtype=np.int64)
    cell_ijk = np.empty((n_cells, 3), dtype=np.int64)
    col_start = np.zeros(n_i * n_j + 1, dtype=np.int64)  # first cell of each column
    c = -1
    for s in range(n):
        o = order[s]
        if s == 0 or ijk[o, 0] != cell_ijk[c, 0] or ijk[o, 1] != cell_ijk[c, 1] or ijk[o, 2] != cell_ijk[c, 2]:
            c += 1
            cell_start[c] = s
            for q in range(3):
                cell_ijk[c, q] = ijk[o, q]
            col_start[ijk[o, 0] * n_j + ijk[o, 1] + 1] += 1
    cell_start[n_cells] = n
    for c in range(n_i * n_j):
        col_start[c + 1] += col_start[c]
    return order, cell_start, cell_ijk, col_start, n_i, n_j


class Cells(NamedTuple):
    """Points bucketed in cubic cells of edge ``cell`` [m] and sorted by cell (:func:`_bucket`); ``x, y, z`` are
    the sorted coordinates. Built once by :func:`bucket_cells` and shared by the sums over one point set."""

    lo: NDArray[np.float64]
    cell: float
    order: NDArray[np.int64]
    cell_start: NDArray[np.int64]
    cell_ijk: NDArray[np.int64]
    col_start: NDArray[np.int64]
    n_i: int
    n_j: int
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    z: NDArray[np.float64]


def bucket_cells(points: NDArray[np.float64], cell: float) -> Cells | None:
    """(N >= 1, 3) points in cells of edge ``cell`` [m]; None where the cell grid would exceed
    :data:`_MAX_COLUMNS` columns or layers (a sparse cloud kilometres wide: the k-d tree does it instead)."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    lo, hi = _bounds(p)
    extent = np.floor((hi - lo) / cell) + 1
    if extent[0] * extent[1] > _MAX_COLUMNS or extent[2] > _MAX_COLUMNS:
        return None
    order, cell_start, cell_ijk, col_start, n_i, n_j = _bucket(p, lo, float(cell))
    return Cells(lo, float(cell), order, cell_start, cell_ijk, col_start, int(n_i), int(n_j),
                 *_sorted_columns(p, order, 0))


def radius_sum(points: NDArray[np.float64], values: NDArray[np.float64], radius: float,
               cells: Cells | None = None) -> NDArray[np.float64]:
    """Sum of ``values`` (N, k) over the points within ``radius`` [m] of each point (N, 3), itself included.

    ``cells``: these points' :func:`bucket_cells` at edge ``radius``, if already built. One thread, with the
    GIL released (the pipeline runs it beside the centroid mesh); deterministic.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        return radius_sum(p, v[:, None], radius, cells)[:, 0]
    if len(p) == 0 or v.shape[1] == 0:
        return np.zeros_like(v)
    c = bucket_cells(p, radius) if cells is None else cells
    if c is None:
        return _kd_tree_sum(p, v, radius)
    if c.cell != radius:
        raise ValueError(f"`cells` are {c.cell} m, the radius {radius} m")
    k = v.shape[1]
    v = np.ascontiguousarray(v)
    parts = [_sum3(c.x, c.y, c.z, *_sorted_columns(v, c.order, g), radius * radius, c.cell_start, c.cell_ijk,
                   c.col_start, c.n_i, c.n_j, c.order) for g in range(0, k, 3)]  # three value columns per pass
    return parts[0] if k == 3 else np.concatenate(parts, axis=1)[:, :k]


@kernel(cache=True, nogil=True)
def _query_sum3(qx: NDArray[np.float64], qy: NDArray[np.float64], qz: NDArray[np.float64],
                ref: NDArray[np.float64], cos_gate: float, x: NDArray[np.float64], y: NDArray[np.float64],
                z: NDArray[np.float64], vx: NDArray[np.float64], vy: NDArray[np.float64], vz: NDArray[np.float64],
                gx: NDArray[np.float64], gy: NDArray[np.float64], gz: NDArray[np.float64], lo: NDArray[np.float64],
                cell: float, reach: int, r2: float,
                cell_start: NDArray[np.int64], cell_ijk: NDArray[np.int64], col_start: NDArray[np.int64], n_i: int,
                n_j: int) -> NDArray[np.float64]:
    """For each query q: the sum of (vx, vy, vz)[j] over the sorted points j with |p_j - q|^2 <= ``r2`` whose
    gate vector lies within the gate of ``ref[q]`` (``g_j . ref_q >= cos_gate * |g_j|``), searched in the
    cells within ``reach`` cells of q's (reach >= sqrt(r2) / cell)."""
    nq = qx.shape[0]
    out = np.zeros((nq, 3))
    cell_k = np.ascontiguousarray(cell_ijk[:, 2])
    for q in range(nq):
        px = qx[q]
        py = qy[q]
        pz = qz[q]
        ci = np.int64(np.floor((px - lo[0]) / cell))
        cj = np.int64(np.floor((py - lo[1]) / cell))
        ck = np.int64(np.floor((pz - lo[2]) / cell))
        j_lo = max(cj - reach, 0)
        j_hi = min(cj + reach, n_j - 1)
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for ni in range(max(ci - reach, 0), min(ci + reach + 1, n_i)):
            # the columns (ni, j_lo .. j_hi) are consecutive: scan their cells, keep layers k within reach
            for c in range(col_start[ni * n_j + j_lo], col_start[ni * n_j + j_hi + 1]):
                if abs(cell_k[c] - ck) > reach:
                    continue
                for j in range(np.uint64(cell_start[c]), np.uint64(cell_start[c + 1])):  # unsigned: see _sum3
                    dx = x[j] - px
                    dy = y[j] - py
                    dz = z[j] - pz
                    if dx * dx + dy * dy + dz * dz > r2:
                        continue
                    g0 = gx[j]
                    g1 = gy[j]
                    g2 = gz[j]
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
                     gate: NDArray[np.float64] | None = None, cells: Cells | None = None) -> NDArray[np.float64]:
    """For the rows ``queries`` of ``points`` (N, 3): the sum of the 3-vectors ``values`` (N, 3) over the
    points within ``radius`` [m] whose ``gate`` vector (N, 3; default ``values``) lies within the gate of
    ``reference`` (Q, 3): ``g . ref >= cos_gate |g|``.

    ``cells``: these points' :func:`bucket_cells` at a smaller edge (the normal radius, for the enlarged
    footprints of :func:`sre.slope.smooth_normals`). A query then scans the (2m + 1)^2 columns of cells within
    m = ceil(radius / edge) of its own, which for few queries costs less than bucketing all points again at
    edge ``radius`` (done otherwise: :data:`BLOCK_COST`). One thread, GIL released; deterministic.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    g = v if gate is None else np.asarray(gate, dtype=np.float64)
    q = np.asarray(queries, dtype=np.int64)
    if len(q) == 0 or len(p) == 0:
        return np.zeros((len(q), 3))
    reach = 1 if cells is None else max(1, math.ceil(radius / cells.cell))
    if cells is None or len(q) * (2 * reach + 1) ** 2 > BLOCK_COST * len(p):
        cells, reach = bucket_cells(p, radius), 1
    if cells is None:
        return _kd_tree_gated_sum(p, v, q, np.asarray(reference, dtype=np.float64), radius, cos_gate, g)
    c = cells
    qp = p[q]
    return _query_sum3(np.ascontiguousarray(qp[:, 0]), np.ascontiguousarray(qp[:, 1]), np.ascontiguousarray(qp[:, 2]),
                       np.ascontiguousarray(reference, dtype=np.float64), float(cos_gate), c.x, c.y, c.z,
                       *_sorted_columns(np.ascontiguousarray(v), c.order, 0),
                       *_sorted_columns(np.ascontiguousarray(g), c.order, 0), c.lo, c.cell, int(reach),
                       float(radius) ** 2, c.cell_start, c.cell_ijk, c.col_start, c.n_i, c.n_j)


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
