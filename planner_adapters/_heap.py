"""An indexed binary min-heap for the numba searches (:mod:`._lattice_kernels`, :mod:`._dstar_kernels`).

Entries are nodes keyed lexicographically by two floats. The heap is four arrays and a
size: ``hk1``, ``hk2`` (keys), ``hv`` (nodes), ``pos[u]`` (index of node ``u`` in the heap,
-1 when absent) and ``hn[0]`` (the size). :func:`heap_set` inserts a node or moves it to a
new key, :func:`heap_remove` drops one; the top is ``hv[0]`` with key ``(hk1[0], hk2[0])``.
Callers keep the capacity (:func:`grow`) and ``pos`` of absent nodes at -1.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def less(a1, a2, b1, b2):
    """Whether key (a1, a2) is below key (b1, b2)."""
    return a1 < b1 or (a1 == b1 and a2 < b2)


@numba.njit(cache=True, nogil=True)
def grow(a, need):
    """`a`, or a copy at least twice as long when it is shorter than `need`."""
    if a.shape[0] >= need:
        return a
    b = np.empty(max(need, 2 * a.shape[0]), a.dtype)
    b[:a.shape[0]] = a
    return b


@numba.njit(cache=True, nogil=True)
def _put(hk1, hk2, hv, pos, p, k1, k2, v):
    hk1[p] = k1
    hk2[p] = k2
    hv[p] = v
    pos[v] = p


@numba.njit(cache=True, nogil=True)
def sift_up(hk1, hk2, hv, pos, p):
    """Move entry `p` up to its place."""
    k1, k2, v = hk1[p], hk2[p], hv[p]
    while p > 0:
        q = (p - 1) >> 1
        if not less(k1, k2, hk1[q], hk2[q]):
            break
        _put(hk1, hk2, hv, pos, p, hk1[q], hk2[q], hv[q])
        p = q
    _put(hk1, hk2, hv, pos, p, k1, k2, v)


@numba.njit(cache=True, nogil=True)
def sift_down(hk1, hk2, hv, pos, p, n):
    """Move entry `p` down to its place in the heap of the first `n` entries."""
    k1, k2, v = hk1[p], hk2[p], hv[p]
    while True:
        c = 2 * p + 1
        if c >= n:
            break
        if c + 1 < n and less(hk1[c + 1], hk2[c + 1], hk1[c], hk2[c]):
            c += 1
        if not less(hk1[c], hk2[c], k1, k2):
            break
        _put(hk1, hk2, hv, pos, p, hk1[c], hk2[c], hv[c])
        p = c
    _put(hk1, hk2, hv, pos, p, k1, k2, v)


@numba.njit(cache=True, nogil=True)
def heap_set(hk1, hk2, hv, pos, hn, u, k1, k2):
    """Insert node `u` with key (k1, k2), or move it to that key (capacity must allow)."""
    p = pos[u]
    if p < 0:
        p = hn[0]
        hn[0] = p + 1
        _put(hk1, hk2, hv, pos, p, k1, k2, u)
        sift_up(hk1, hk2, hv, pos, p)
        return
    lower = less(k1, k2, hk1[p], hk2[p])
    hk1[p] = k1
    hk2[p] = k2
    if lower:
        sift_up(hk1, hk2, hv, pos, p)
    else:
        sift_down(hk1, hk2, hv, pos, p, hn[0])


@numba.njit(cache=True, nogil=True)
def heap_remove(hk1, hk2, hv, pos, hn, u):
    """Drop node `u` (it must be in the heap)."""
    p = pos[u]
    pos[u] = -1
    n = hn[0] - 1
    hn[0] = n
    if p == n:
        return
    _put(hk1, hk2, hv, pos, p, hk1[n], hk2[n], hv[n])
    if p > 0 and less(hk1[p], hk2[p], hk1[(p - 1) >> 1], hk2[(p - 1) >> 1]):
        sift_up(hk1, hk2, hv, pos, p)
    else:
        sift_down(hk1, hk2, hv, pos, p, n)


@numba.njit(cache=True, nogil=True)
def heapify(hk1, hk2, hv, pos, n):
    """Restore the heap order of the first `n` entries (their keys set in place; Floyd's method)."""
    for p in range(n // 2 - 1, -1, -1):
        sift_down(hk1, hk2, hv, pos, p, n)
