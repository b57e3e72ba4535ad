"""Slopeness (SPEC §3, Eq. 6): noise-robust face normals and the angle to world z.

``α_s = arccos(n · z)`` in degrees, 0..180, with ``n`` oriented towards the sensor:
below 90° a surface that can support the robot, near 90° a wall, above 90° an overhang
seen from below. Sensor noise tilts small faces at random and an angle cannot be
negative, so raw face slopes of a level floor read several degrees; the slope of a face
therefore uses the **area-weighted mean normal of the faces whose centroids lie within
``normal_radius``** of its centroid (SPEC §3 decision; ``normal_radius = 0`` gives the
paper's raw face normal). Normals are averaged as vectors, then the angle is taken.

>>> n = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
>>> slope_deg(n)
array([  0.,  90., 180.])
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray


__all__ = ["smooth_normals", "slope_deg"]


def smooth_normals(centroids: NDArray[np.float64], normals: NDArray[np.float64], areas: NDArray[np.float64],
                   radius: float, implementation: Literal["fast", "reference"] = "fast") -> NDArray[np.float64]:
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
    """
    if radius <= 0 or len(centroids) == 0:
        return np.array(normals, dtype=np.float64, copy=True)
    weighted = normals * areas[:, None]
    if implementation == "fast":
        from ._neighbourhood import radius_sum  # numba: imported (and compiled) on first use

        acc = radius_sum(centroids, weighted, radius)
    elif implementation == "reference":
        from ._neighbourhood import _kd_tree_sum

        acc = _kd_tree_sum(centroids, weighted, radius)
    else:
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
    norm = np.linalg.norm(acc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(norm[:, None] > 0, acc / norm[:, None], normals)
    return out


def slope_deg(normals: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle between unit normals and world +z [deg], 0..180 (Eq. 6)."""
    return np.degrees(np.arccos(np.clip(normals[:, 2], -1.0, 1.0)))
