"""Lines of sight of one scan (SPEC §6): which returns lie in a cone around a direction, and where.

Both the virtual plane (a cell is *hidden* when most returns in the cone towards its centre
are nearer than it) and the terrain map (overhead content is *seen through* when most
returns in the cone towards it are farther than it) ask the same question of a scan.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = ["cone_counts"]

_BRUTE_FORCE_TARGETS = 64
"""Up to this many targets the cone is found by a dot product with every return, beyond by a k-d tree."""


def cone_counts(points: NDArray[np.float64], origin: NDArray[np.float64], targets: NDArray[np.float64],
                cone_deg: float, tolerance: float) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                                                            NDArray[np.float64]]:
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
    d_pts = np.asarray(points, dtype=np.float64) - origin
    r_pts = np.linalg.norm(d_pts, axis=1)
    ok = r_pts > 1e-9
    d_pts, r_pts = d_pts[ok], r_pts[ok]
    d_t = np.asarray(targets, dtype=np.float64).reshape(-1, 3) - origin
    r_t = np.linalg.norm(d_t, axis=1)
    u_t = d_t / np.maximum(r_t, 1e-12)[:, None]
    n_t = len(u_t)
    in_cone = np.zeros(n_t, dtype=np.int64)
    nearer = np.zeros(n_t, dtype=np.int64)
    farther = np.zeros(n_t, dtype=np.int64)
    if len(r_pts) == 0 or n_t == 0:
        return in_cone, nearer, farther, u_t
    u_pts = d_pts / r_pts[:, None]
    chord = 2.0 * math.sin(math.radians(cone_deg) / 2.0)
    if n_t <= _BRUTE_FORCE_TARGETS:      # a few targets: one matrix product beats building a k-d tree
        owner, flat = np.nonzero(u_t @ u_pts.T >= 1.0 - 0.5 * chord * chord)
        in_cone = np.bincount(owner, minlength=n_t).astype(np.int64)
    else:
        hits = cKDTree(u_pts).query_ball_point(u_t, chord)
        in_cone = np.fromiter((len(h) for h in hits), dtype=np.int64, count=n_t)
        flat = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits if len(h)]) if in_cone.sum() else None
        owner = np.repeat(np.arange(n_t), in_cone)
    if in_cone.sum():
        r_hit, r_own = r_pts[flat], r_t[owner]
        nearer = np.bincount(owner, weights=r_hit < r_own - tolerance, minlength=n_t).astype(np.int64)
        farther = np.bincount(owner, weights=r_hit > r_own + tolerance, minlength=n_t).astype(np.int64)
    return in_cone, nearer, farther, u_t
