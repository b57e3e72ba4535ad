"""Range filter and voxel filter (SPEC §0-1, Eq. 2).

Voxel (i, j, k) is centred on (i, j, k)·v (Eq. 2: ``round(p / v) * v``). Voxels are keyed
by their integer indices packed into one int64, so one 1-D sort does the work (about 10x
faster than ``np.unique(axis=0)``): the stably sorted keys are grouped in one numba pass
(``np.unique`` and ``np.bincount`` remain as the reference, bit for bit the same). A voxel's
representative is the centroid of its points (``"centroid"``, default) or the lattice point
(``"round"``, the paper's).

>>> r = voxel_filter(np.array([[0.1, 0.1, 0.0], [0.3, 0.1, 0.0], [1.7, 0.0, 0.0]]), voxel_size=1.0)
>>> r.counts
array([2, 1])
>>> r.points
array([[0.2, 0.1, 0. ],
       [1.7, 0. , 0. ]])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ._numba import kernel
from .errors import EmptyCloudError, InvalidInputError

__all__ = ["VoxelResult", "voxel_filter", "range_mask"]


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
    r = np.sqrt(np.einsum("ij,ij->i", xyz, xyz))
    kept = finite & (r >= r_min) & (r <= r_max)
    return finite, kept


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
    idx = np.floor(pts / voxel_size + 0.5).astype(np.int64)
    lo = idx.min(axis=0)
    idx -= lo
    span = idx.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= 2.0 ** 62:
        raise InvalidInputError("the cloud spans too many voxels for this voxel size", field="voxel_size")
    key = (idx[:, 0] * span[1] + idx[:, 1]) * span[2] + idx[:, 2]
    if implementation == "fast":
        order = np.argsort(key, kind="stable")        # numpy's is faster than numba's here
        rep, counts, inverse, distance = _group_kernel(np.ascontiguousarray(pts), key, order,
                                                       np.ascontiguousarray(lo, dtype=np.float64),
                                                       np.asarray(span, dtype=np.int64), float(voxel_size),
                                                       mode == "centroid")
        return VoxelResult(points=rep, counts=counts, voxel_of_point=inverse.astype(np.intp, copy=False),
                           distance=distance)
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
