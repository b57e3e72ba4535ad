"""Slopeness (SPEC §3, Eq. 6): noise-robust face normals and the angle to world z.

``α_s = arccos(n · z)`` in degrees, 0..180, with ``n`` oriented towards the sensor:
below 90° a surface that can support the robot, near 90° a wall, above 90° an overhang
seen from below. Sensor noise tilts small faces at random and an angle cannot be
negative, so raw face slopes of a level floor read several degrees; the slope of a face
therefore uses the **area-weighted mean normal of the faces whose centroids lie within
``normal_radius``** of its centroid (SPEC §3 decision; ``normal_radius = 0`` gives the
paper's raw face normal). Normals are averaged as vectors, then the angle is taken.

Footprint (decision beyond the paper, for sparse far samples): a face much larger than
``normal_radius`` (a lidar's ring gap on the road, metres long and a few centimetres wide)
has a normal set by its short side, where the range noise is as large as the side; a
0.1 m neighbourhood holds only a few such faces. The radius of face i is therefore
``R_i = max(normal_radius, normal_scale * longest edge_i)``, rounded up to
``normal_radius * 2^k``; in an enlarged neighbourhood (k >= 1) only faces whose
``normal_radius`` mean normal lies within :data:`FOOTPRINT_GATE_DEG` of face i's count
(their raw normals are what is averaged), so that a wall metres away does not tilt the
ground. Faces no longer than ``2 normal_radius / normal_scale`` (0.8 m by default) keep the
plain rule.

>>> n = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
>>> slope_deg(n)
array([  0.,  90., 180.])
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray


__all__ = ["smooth_normals", "slope_deg", "FOOTPRINT_GATE_DEG", "MAX_FOOTPRINT_DOUBLINGS"]

#: In an enlarged (footprint) neighbourhood, only faces within this angle of the face's own mean normal count [deg].
FOOTPRINT_GATE_DEG = 45.0
#: Largest k of an enlarged radius normal_radius * 2^k.
MAX_FOOTPRINT_DOUBLINGS = 6


def smooth_normals(centroids: NDArray[np.float64], normals: NDArray[np.float64], areas: NDArray[np.float64],
                   radius: float, implementation: Literal["fast", "reference"] = "fast", scale: float = 0.0,
                   longest: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Unit area-weighted mean of the normals of the faces within ``radius`` [m] of each face's centroid.

    Parameters
    ----------
    centroids : (F, 3) ndarray
        Face centroids [m].
    normals : (F, 3) ndarray
        Unit face normals (all oriented the same way, e.g. towards the sensor).
    areas : (F,) ndarray
        Face areas [m^2], the weights.
    radius : float
        Neighbourhood radius [m]; 0 returns ``normals`` unchanged.
    implementation : {'fast', 'reference'}
        'fast': cell-bucketed sums in numba (:mod:`sre._neighbourhood`); 'reference': k-d tree
        pairs. Same neighbourhoods; sums differ only in floating-point order.
    scale : float
        ``normal_scale``: the footprint radius factor (module docstring); 0 = ``radius`` everywhere.
    longest : (F,) or (F, 3) ndarray, optional
        Longest edge of each face, or its three side lengths [m]; needed when ``scale > 0``.
    """
    if radius <= 0 or len(centroids) == 0:
        return np.array(normals, dtype=np.float64, copy=True)
    weighted = normals * areas[:, None]
    if implementation == "fast":
        # numba: compiled on first use
        from ._neighbourhood import bucket_cells, gated_radius_sum, radius_sum, unit_rows

        cells = bucket_cells(centroids, radius)  # shared by the plain and the enlarged neighbourhoods
        acc = radius_sum(centroids, weighted, radius, cells)

        def gated(*args):
            return gated_radius_sum(*args, cells=cells)
    elif implementation == "reference":
        from ._neighbourhood import _kd_tree_gated_sum as gated, _kd_tree_sum

        acc = _kd_tree_sum(centroids, weighted, radius)
    else:
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
    unit = _unit if implementation == "reference" else unit_rows
    out = unit(acc, normals)
    if scale > 0 and longest is not None and len(longest) and float(np.max(longest)) * scale > radius:
        longest = np.asarray(longest)
        if longest.ndim == 2:   # the longest of the three sides (numpy's max(axis=1) of (F, 3) is 10x slower)
            longest = np.maximum(np.maximum(longest[:, 0], longest[:, 1]), longest[:, 2])
        k = np.ceil(np.log2(np.maximum(scale * longest / radius, 1.0)) - 1e-9)
        k = np.clip(k, 0, MAX_FOOTPRINT_DOUBLINGS).astype(np.int64)
        cos_gate = float(np.cos(np.radians(FOOTPRINT_GATE_DEG)))
        base = out.copy()
        for level in np.unique(k[k > 0]):
            rows = np.flatnonzero(k == level)
            part = gated(centroids, weighted, rows, base[rows], radius * 2.0 ** level, cos_gate, base)
            out[rows] = unit(part, base[rows])
    return out


def _unit(acc: NDArray[np.float64], fallback: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows of ``acc`` over their norms, ``fallback``'s where 0 (numpy; the fast path's is ``unit_rows``)."""
    norm = np.linalg.norm(acc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm[:, None] > 0, acc / norm[:, None], fallback)


def slope_deg(normals: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle between unit normals and world +z [deg], 0..180 (Eq. 6)."""
    return np.degrees(np.arccos(np.clip(normals[:, 2], -1.0, 1.0)))
