"""Fixed-radius neighbourhood sums (numba), the fast path of the §3 normal averaging.

``radius_sum(p, v, r)[i] = sum of v[j] over all j with |p_i - p_j| <= r`` (i itself
included). Points are bucketed in cubic cells of edge r (sorted once, CSR layout, with a
dense cell table when the bounding grid is small enough, else a binary search); each cell
visits its 3 x 3 x 3 neighbours, and the distance test is exact, so the result equals the k-d-tree pair sum of the reference path
up to floating-point summation order. Cells are processed in parallel (``numba.prange``).
"""

from __future__ import annotations

import os

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["radius_sum"]

if "NUMBA_THREADING_LAYER" not in os.environ:
    # OpenMP (libgomp) is thread-safe for calls from several threads at once, unlike
    # 'workqueue'; numba's TBB layer needs a newer TBB than open3d's wheel ships.
    numba.config.THREADING_LAYER = "omp"


_DENSE_TABLE_MAX_CELLS = 16_000_000  # int64 table of at most 128 MB


@numba.njit(cache=True, parallel=True, nogil=True)
def _sum(points: NDArray[np.float64], values: NDArray[np.float64], r2: float, cell_keys: NDArray[np.int64],
         cell_start: NDArray[np.int64], order: NDArray[np.int64], cell_ijk: NDArray[np.int64],
         table: NDArray[np.int64], span: NDArray[np.int64]) -> NDArray[np.float64]:
    n_cells = cell_keys.shape[0]
    k = values.shape[1]
    out = np.zeros((points.shape[0], k))
    for c in numba.prange(n_cells):
        a0 = cell_start[c]
        a1 = cell_start[c + 1]
        ci = cell_ijk[c, 0]
        cj = cell_ijk[c, 1]
        ck = cell_ijk[c, 2]
        for s in range(27):
            ni = ci + s // 9 - 1
            nj = cj + (s // 3) % 3 - 1
            nk = ck + s % 3 - 1
            if ni < 0 or nj < 0 or nk < 0 or ni >= span[0] or nj >= span[1] or nk >= span[2]:
                continue
            key = (ni * span[1] + nj) * span[2] + nk
            if table.shape[0] > 0:
                b = table[key]
                if b < 0:
                    continue
            else:
                b = np.searchsorted(cell_keys, key)
                if b >= n_cells or cell_keys[b] != key:
                    continue
            b0 = cell_start[b]
            b1 = cell_start[b + 1]
            for ia in range(a0, a1):
                i = order[ia]
                px = points[i, 0]
                py = points[i, 1]
                pz = points[i, 2]
                for jb in range(b0, b1):
                    j = order[jb]
                    dx = points[j, 0] - px
                    dy = points[j, 1] - py
                    dz = points[j, 2] - pz
                    if dx * dx + dy * dy + dz * dz <= r2:
                        for q in range(k):
                            out[i, q] += values[j, q]
    return out


def radius_sum(points: NDArray[np.float64], values: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """Sum of ``values`` (N, k) over the points within ``radius`` [m] of each point (N, 3), itself included."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    v = np.ascontiguousarray(values, dtype=np.float64)
    if len(p) == 0:
        return np.zeros_like(v)
    cell = radius
    ijk = np.floor((p - p.min(axis=0)) / cell).astype(np.int64)
    span = ijk.max(axis=0) + 1
    keys = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    cell_keys, first = np.unique(sorted_keys, return_index=True)
    cell_start = np.append(first, len(p)).astype(np.int64)
    cell_ijk = ijk[order[first]]
    n_table = int(span[0]) * int(span[1]) * int(span[2])
    if n_table <= _DENSE_TABLE_MAX_CELLS:
        table = np.full(n_table, -1, dtype=np.int64)
        table[cell_keys] = np.arange(len(cell_keys))
    else:
        table = np.empty(0, dtype=np.int64)
    return _sum(p, v, radius * radius, cell_keys, cell_start, order.astype(np.int64), cell_ijk, table, span)
