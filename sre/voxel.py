"""Range filter and voxel filter (SPEC §0-1, Eq. 2).

Voxel (i, j, k) is centred on (i, j, k)·v (Eq. 2: ``round(p / v) * v``). Voxels are keyed
by their integer indices packed into one int64, so one 1-D sort does the work (about 10x
faster than ``np.unique(axis=0)``): numba passes compute the keys, sort them stably (a radix
sort of 11 bits a pass: 0.4 ms for the 28.8k points of a VLP-16 sweep, numpy's stable
``argsort`` 1.2 ms) and group them (``np.unique`` and ``np.bincount`` remain as the reference,
bit for bit the same). A voxel's representative is the centroid of its points
(``"centroid"``, default) or the lattice point (``"round"``, the paper's).

:func:`range_filter` drops the non-finite and out-of-range rows and takes the rest into the
world frame in one pass (SPEC §0), :func:`range_mask` the same rows as masks.

>>> r = voxel_filter(np.array([[0.1, 0.1, 0.0], [0.3, 0.1, 0.0], [1.7, 0.0, 0.0]]), voxel_size=1.0)
>>> r.counts
array([2, 1])
>>> r.points
array([[0.2, 0.1, 0. ],
       [1.7, 0. , 0. ]])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ._numba import kernel
from .errors import EmptyCloudError, InvalidInputError

__all__ = ["VoxelResult", "voxel_filter", "range_mask", "range_filter"]


@dataclass(frozen=True, slots=True)
class VoxelResult:
    """A voxel-filtered cloud P_vfc."""

    points: NDArray[np.float64]       # (K, 3) [m], same frame as the input, sorted by voxel key
    counts: NDArray[np.int64]         # (K,) input points per voxel
    voxel_of_point: NDArray[np.intp]  # (N,) row of `points` each input point fell into
    distance: NDArray[np.float64]     # (N,) [m] from each input point to its voxel's representative


def range_mask(points_sensor: NDArray[np.float64], r_min: float, r_max: float) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(finite, kept): rows with finite x, y, z, and those also within [r_min, r_max] of the sensor origin [m]."""
    finite = np.isfinite(points_sensor[:, :3]).all(axis=1)
    xyz = np.where(finite[:, None], points_sensor[:, :3], 0.0)
    r = np.sqrt(xyz[:, 0] * xyz[:, 0] + xyz[:, 1] * xyz[:, 1] + xyz[:, 2] * xyz[:, 2])  # the kernels' order
    kept = finite & (r >= r_min) & (r <= r_max)
    return finite, kept


def range_filter(points_sensor: NDArray[np.float64], r_min: float, r_max: float, T_world_sensor: NDArray[np.float64],
                 implementation: Literal["fast", "reference"] = "fast"
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """The rows of :func:`range_mask`'s ``kept`` and the same rows in the world frame.

    Parameters
    ----------
    points_sensor : (N, 3) ndarray of float64
        x, y, z [m] in the sensor frame, C-contiguous; non-finite rows allowed.
    r_min, r_max : float
        Range limits [m] from the sensor origin (both inclusive).
    T_world_sensor : (4, 4) ndarray
        The transform of the kept rows into the world frame.
    implementation : {'fast', 'reference'}
        'fast': one numba pass; 'reference': :func:`range_mask`, a boolean index and the
        transform in numpy. Bit for bit the same: both sum R·p as ((x·R_0 + y·R_1) + z·R_2) + t
        (:func:`sre.transform.transform_points`' ``einsum`` may sum in another order: the
        last bit can differ from it).

    Returns
    -------
    (K, 3) kept rows (sensor frame), (K, 3) the same in the world frame, and the number of
    finite rows.
    """
    if implementation == "reference":
        finite, kept = range_mask(points_sensor, r_min, r_max)
        pts_s = points_sensor[kept]
        R, t = T_world_sensor[:3, :3], T_world_sensor[:3, 3]
        pts_w = pts_s[:, 0:1] * R[:, 0] + pts_s[:, 1:2] * R[:, 1] + pts_s[:, 2:3] * R[:, 2] + t
        return pts_s, pts_w, int(finite.sum())
    if implementation != "fast":
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
    return _range_filter_kernel(np.ascontiguousarray(points_sensor, dtype=np.float64), float(r_min), float(r_max),
                                np.ascontiguousarray(T_world_sensor, dtype=np.float64))


def _range_filter_py(pts, r_min, r_max, T):  # pragma: no cover - compiled by numba
    """:func:`range_filter`'s pass (the reference's order of the sums)."""
    n = pts.shape[0]
    out_s = np.empty((n, 3))
    out_w = np.empty((n, 3))
    m = 0
    finite = 0
    for i in range(n):
        x = pts[i, 0]
        y = pts[i, 1]
        z = pts[i, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        finite += 1
        r = math.sqrt(x * x + y * y + z * z)
        if r < r_min or r > r_max:
            continue
        out_s[m, 0] = x
        out_s[m, 1] = y
        out_s[m, 2] = z
        for q in range(3):
            out_w[m, q] = T[q, 0] * x + T[q, 1] * y + T[q, 2] * z + T[q, 3]
        m += 1
    return out_s[:m], out_w[:m], finite


_range_filter_kernel = kernel(cache=True, nogil=True)(_range_filter_py)


def voxel_filter(points: NDArray[np.float64], voxel_size: float,
                 mode: Literal["centroid", "round"] = "centroid",
                 implementation: Literal["fast", "reference"] = "fast") -> VoxelResult:
    """Down-sample a point cloud on a regular voxel grid.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        XYZ in metres, all finite (filter first), any frame.
    voxel_size : float
        Edge length v of a cubic voxel [m], > 0.
    mode : {'centroid', 'round'}
        'centroid': mean of the points in each voxel (default, SPEC §1);
        'round': the paper's Eq. 2, the lattice point.
    implementation : {'fast', 'reference'}
        'fast': the keys sorted and grouped in one numba pass; 'reference': ``np.unique``
        and ``np.bincount``. The same result, bit for bit (each voxel's points are summed in
        input order either way).

    Returns
    -------
    VoxelResult

    Raises
    ------
    InvalidInputError
        If `points` is not (N, 3) finite, `voxel_size` <= 0 or `mode` is unknown.
    EmptyCloudError
        If `points` is empty.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidInputError(f"`points` must have shape (N, 3), got {pts.shape}", field="points")
    if not voxel_size > 0:
        raise InvalidInputError(f"`voxel_size` must be > 0 m, got {voxel_size!r}", field="voxel_size")
    if mode not in ("centroid", "round"):
        raise InvalidInputError(f"`mode` must be 'centroid' or 'round', got {mode!r}", field="voxel_mode")
    if implementation not in ("fast", "reference"):
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
    if len(pts) == 0:
        raise EmptyCloudError("no point to voxel-filter", field="points")
    if not np.isfinite(pts).all():
        raise InvalidInputError("`points` must be finite", field="points")
    if float(np.abs(pts).max()) / voxel_size + 1.0 >= MAX_VOXEL_KEYS:
        raise _too_many_voxels()          # a voxel index would not fit an int64 (it wrapped before)
    if implementation == "fast":
        pts = np.ascontiguousarray(pts)
        key, lo, span = _keys_kernel(pts, float(voxel_size))
        if key.shape[0] == 0:
            raise _too_many_voxels()
        order = _stable_order_kernel(key, int(span[0] * span[1] * span[2]))
        rep, counts, inverse, distance = _group_kernel(pts, key, order, lo, span, float(voxel_size),
                                                       mode == "centroid")
        return VoxelResult(points=rep, counts=counts, voxel_of_point=inverse.astype(np.intp, copy=False),
                           distance=distance)
    idx = np.floor(pts / voxel_size + 0.5).astype(np.int64)
    lo = idx.min(axis=0)
    idx -= lo
    span = idx.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= MAX_VOXEL_KEYS:
        raise _too_many_voxels()
    key = (idx[:, 0] * span[1] + idx[:, 1]) * span[2] + idx[:, 2]
    ukey, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    if mode == "centroid":
        rep = np.empty((len(ukey), 3))
        for axis in range(3):
            rep[:, axis] = np.bincount(inverse, weights=pts[:, axis], minlength=len(ukey))
        rep /= counts[:, None]
    else:
        iz = ukey % span[2]
        iy = (ukey // span[2]) % span[1]
        ix = ukey // (span[2] * span[1])
        rep = (np.stack([ix, iy, iz], axis=1) + lo) * voxel_size
    distance = np.linalg.norm(pts - rep[inverse], axis=1)
    return VoxelResult(points=rep, counts=counts.astype(np.int64), voxel_of_point=inverse.astype(np.intp),
                       distance=distance)


#: The voxel indices' magnitudes and the keys (i·span_y + j)·span_z + k stay below this (int64 arithmetic).
MAX_VOXEL_KEYS = 2.0 ** 62


def _too_many_voxels() -> InvalidInputError:
    return InvalidInputError("the cloud spans too many voxels for this voxel size", field="voxel_size")


def _keys_py(pts, voxel_size):  # pragma: no cover - compiled by numba
    """Voxel keys of the points, the lowest voxel index per axis (as float64) and the span per axis.

    The indices are ``floor(p / v + 0.5)`` (Eq. 2), as the reference computes them; no key
    (an empty array) when the span's product reaches :data:`MAX_VOXEL_KEYS`.
    """
    n = pts.shape[0]
    idx = np.empty((n, 3), dtype=np.int64)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for i in range(n):
        for q in range(3):
            v = np.int64(math.floor(pts[i, q] / voxel_size + 0.5))
            idx[i, q] = v
            if i == 0 or v < lo[q]:
                lo[q] = v
            if i == 0 or v > hi[q]:
                hi[q] = v
    span = np.empty(3, dtype=np.int64)
    for q in range(3):
        span[q] = hi[q] - lo[q] + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= MAX_VOXEL_KEYS:
        return np.empty(0, dtype=np.int64), lo.astype(np.float64), span
    key = np.empty(n, dtype=np.int64)
    for i in range(n):
        key[i] = ((idx[i, 0] - lo[0]) * span[1] + (idx[i, 1] - lo[1])) * span[2] + (idx[i, 2] - lo[2])
    return key, lo.astype(np.float64), span


_keys_kernel = kernel(cache=True, nogil=True)(_keys_py)

#: Bits per pass of the keys' radix sort (2048 buckets: the counts stay in L1).
RADIX_BITS = 11


def _stable_order_py(key, n_keys):  # pragma: no cover - compiled by numba
    """The permutation that sorts ``key`` (all in [0, n_keys)) stably: a least-significant-digit
    radix sort, :data:`RADIX_BITS` per pass (as many passes as ``n_keys`` needs), so equal keys
    keep their input order, as ``np.argsort(kind="stable")`` keeps them."""
    n = key.shape[0]
    order = np.arange(n)
    buf = np.empty(n, dtype=np.int64)
    radix = 1 << RADIX_BITS
    mask = np.int64(radix - 1)
    count = np.empty(radix + 1, dtype=np.int64)
    shift = 0
    while shift == 0 or (n_keys - 1) >> shift > 0:
        count[:] = 0
        for t in range(n):
            count[((key[t] >> shift) & mask) + 1] += 1
        for b in range(radix):
            count[b + 1] += count[b]
        for t in range(n):
            i = order[t]
            d = (key[i] >> shift) & mask
            buf[count[d]] = i
            count[d] += 1
        order, buf = buf, order
        shift += RADIX_BITS
    return order


_stable_order_kernel = kernel(cache=True, nogil=True)(_stable_order_py)


def _group_py(pts, key, order, lo, span, voxel_size, centroid):  # pragma: no cover - compiled by numba
    """The voxels of the keys: (representatives sorted by key, counts, voxel of each point, distances).

    ``order`` sorts the keys stably; one pass per voxel then sums its points in input order, as
    ``np.bincount`` sums them, so the centroids equal the reference's.
    """
    n = key.shape[0]
    m = 0
    for t in range(n):
        if t == 0 or key[order[t]] != key[order[t - 1]]:
            m += 1
    rep = np.zeros((m, 3))
    counts = np.zeros(m, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    g = -1
    for t in range(n):
        i = order[t]
        if t == 0 or key[i] != key[order[t - 1]]:
            g += 1
            if not centroid:
                k = key[i]
                iz = k % span[2]
                iy = (k // span[2]) % span[1]
                ix = k // (span[2] * span[1])
                rep[g, 0] = (ix + lo[0]) * voxel_size
                rep[g, 1] = (iy + lo[1]) * voxel_size
                rep[g, 2] = (iz + lo[2]) * voxel_size
        inverse[i] = g
        counts[g] += 1
        if centroid:
            for q in range(3):
                rep[g, q] += pts[i, q]
    if centroid:
        for g in range(m):
            for q in range(3):
                rep[g, q] /= counts[g]
    distance = np.empty(n)
    for i in range(n):
        g = inverse[i]
        dx = pts[i, 0] - rep[g, 0]
        dy = pts[i, 1] - rep[g, 1]
        dz = pts[i, 2] - rep[g, 2]
        distance[i] = np.sqrt(dx * dx + dy * dy + dz * dz)
    return rep, counts, inverse, distance


_group_kernel = kernel(cache=True, nogil=True)(_group_py)
