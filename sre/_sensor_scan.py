"""Numba kernels of :func:`sre.sensors.estimate_sensor`: gaps between consecutive returns in thin slices.

Both kernels bucket the returns by one angle (a counting sort on the slice index), sort each
slice by the other angle and report the consecutive differences: in elevation slices 0.05°
thin, the azimuth gaps along one ring; in azimuth slices one step wide, the elevation gaps
from ring to ring. O(n log n), one thread, GIL released.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._numba import kernel

__all__ = ["slice_gaps"]


@kernel(cache=True, nogil=True)
def _slice_gaps(key_angle: NDArray[np.float64], sort_angle: NDArray[np.float64], width: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = key_angle.shape[0]
    if n == 0:
        return np.empty(0), np.empty(0)
    lo = key_angle.min()
    k = np.empty(n, dtype=np.int64)
    n_bins = 0
    for i in range(n):
        k[i] = np.int64((key_angle[i] - lo) / width)
        if k[i] + 1 > n_bins:
            n_bins = k[i] + 1
    start = np.zeros(n_bins + 1, dtype=np.int64)
    for i in range(n):
        start[k[i] + 1] += 1
    for b in range(n_bins):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    vals = np.empty(n)
    for i in range(n):
        vals[fill[k[i]]] = sort_angle[i]
        fill[k[i]] += 1
    mid = np.empty(n)
    gap = np.empty(n)
    m = 0
    for b in range(n_bins):
        a = start[b]
        e = start[b + 1]
        if e - a < 2:
            continue
        s = np.sort(vals[a:e])
        for j in range(s.shape[0] - 1):
            mid[m] = 0.5 * (s[j] + s[j + 1])
            gap[m] = s[j + 1] - s[j]
            m += 1
    return mid[:m], gap[:m]


def slice_gaps(key_angle: NDArray[np.float64], sort_angle: NDArray[np.float64], width: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(mid, gap): for returns grouped in slices ``width`` wide of ``key_angle``, each slice sorted by
    ``sort_angle``: the middle of and the difference between consecutive ``sort_angle`` values [deg]."""
    return _slice_gaps(np.ascontiguousarray(key_angle, dtype=np.float64),
                       np.ascontiguousarray(sort_angle, dtype=np.float64), float(width))


@kernel(cache=True, nogil=True)
def _band_medians(band: NDArray[np.int64], value: NDArray[np.float64], n_bands: int, min_count: int
                  ) -> NDArray[np.float64]:
    count = np.zeros(n_bands + 1, dtype=np.int64)
    for i in range(band.shape[0]):
        count[band[i] + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    vals = np.empty(band.shape[0])
    for i in range(band.shape[0]):
        vals[fill[band[i]]] = value[i]
        fill[band[i]] += 1
    out = np.full(n_bands, np.nan)
    for b in range(n_bands):
        a = start[b]
        e = start[b + 1]
        if e - a >= min_count:
            s = np.sort(vals[a:e])
            m = e - a
            out[b] = 0.5 * (s[(m - 1) // 2] + s[m // 2])
    return out


def band_medians(band: NDArray[np.int64], value: NDArray[np.float64], n_bands: int, min_count: int
                 ) -> NDArray[np.float64]:
    """(n_bands,) median of ``value`` per band index 0 .. n_bands - 1 (NaN where fewer than ``min_count``)."""
    return _band_medians(np.ascontiguousarray(band, dtype=np.int64), np.ascontiguousarray(value, dtype=np.float64),
                         int(n_bands), int(min_count))


@kernel(cache=True, nogil=True)
def _longest_incident(d: NDArray[np.float64], tri: NDArray[np.int64]) -> NDArray[np.float64]:
    n = d.shape[0]
    u = np.empty((n, 3))
    for i in range(n):
        r = max(np.sqrt(d[i, 0] * d[i, 0] + d[i, 1] * d[i, 1] + d[i, 2] * d[i, 2]), 1e-300)
        for q in range(3):
            u[i, q] = d[i, q] / r
    out = np.zeros(n)
    for t in range(tri.shape[0]):
        for e in range(3):
            i = tri[t, e]
            j = tri[t, (e + 1) % 3]
            dx = u[i, 0] - u[j, 0]
            dy = u[i, 1] - u[j, 1]
            dz = u[i, 2] - u[j, 2]
            c = np.sqrt(dx * dx + dy * dy + dz * dz)
            if c > out[i]:
                out[i] = c
            if c > out[j]:
                out[j] = c
    return out


def longest_incident_chord(directions: NDArray[np.float64], triangles: NDArray[np.int64]) -> NDArray[np.float64]:
    """(N,) the longest edge (chord of the unit vectors) of the triangles at each direction; 0 without any.

    ``directions`` (N, 3) need not be unit vectors (positions relative to the sensor do)."""
    return _longest_incident(np.ascontiguousarray(directions, dtype=np.float64),
                             np.ascontiguousarray(triangles, dtype=np.int64))
