"""Which cells the rays of one scan pass under (one numba pass over the rays).

Each ray runs from the sensor origin towards its return and stops ``end_margin`` [m] short
of it (noise at the hit must not clear the hit's own cell). Its 2-D trace is walked cell by
cell over the grid (Amanatides & Woo's traversal [1]_); in each cell the ray spans the
heights ``[z_lo, z_hi]`` between its entry and its exit, and the cell is flagged **below**
when ``z_lo < below_z[cell]``: the ray passed under the cell's fused surface, so that surface
is not there any more (a box taken away, a person gone). Cells with ``below_z = -inf`` are
not tested. The flags are ORs over rays, so they do not depend on the order of the rays.

References
----------
.. [1] J. Amanatides and A. Woo, "A fast voxel traversal algorithm for ray tracing",
   Eurographics 1987.

Examples
--------
A ray from 1 m up at x = 0.05 to the floor at x = 0.95 over a 1 x 10 grid of 0.1 m cells
(end margin 0): it passes under a surface at 0.45 m in cell 5 (its height there is 0.39-0.50 m),
not under one at 0.25 m in cell 6 (0.28-0.39 m).

>>> below = np.full(10, -np.inf); below[5], below[6] = 0.45, 0.25
>>> b = rays_below(np.array([0.05, 0.05, 1.0]), np.array([[0.95, 0.05, 0.0]]), (0.0, 0.0), 0.1, (1, 10), below, 0.0)
>>> np.flatnonzero(b).tolist()
[5]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .._numba import kernel

__all__ = ["rays_below"]


def _rays_below_py(origin, points, ox, oy, r, rows, cols, below_z, end_margin,
                   below):  # pragma: no cover - compiled by numba
    gx0, gy0 = ox, oy
    gx1, gy1 = ox + cols * r, oy + rows * r
    x0, y0, z0 = origin[0], origin[1], origin[2]
    for k in range(points.shape[0]):
        dx = points[k, 0] - x0
        dy = points[k, 1] - y0
        dz = points[k, 2] - z0
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not length > end_margin:
            continue
        s = (length - end_margin) / length
        dx *= s
        dy *= s
        dz *= s
        # Clip t in [0, 1] to the grid rectangle (Liang-Barsky).
        t0, t1 = 0.0, 1.0
        ok = True
        for p, q in ((-dx, x0 - gx0), (dx, gx1 - x0), (-dy, y0 - gy0), (dy, gy1 - y0)):
            if p == 0.0:
                if q < 0.0:
                    ok = False
            else:
                u = q / p
                if p < 0.0:
                    if u > t0:
                        t0 = u
                else:
                    if u < t1:
                        t1 = u
        if not ok or t0 >= t1:
            continue
        xs, ys = x0 + t0 * dx, y0 + t0 * dy
        j = int(math.floor((xs - ox) / r))
        i = int(math.floor((ys - oy) / r))
        if j < 0 or j >= cols or i < 0 or i >= rows:
            j = min(max(j, 0), cols - 1)
            i = min(max(i, 0), rows - 1)
        if dx > 0.0:
            step_j = 1
            t_max_x = ((ox + (j + 1) * r) - x0) / dx
            t_dx = r / dx
        elif dx < 0.0:
            step_j = -1
            t_max_x = ((ox + j * r) - x0) / dx
            t_dx = -r / dx
        else:
            step_j = 0
            t_max_x = math.inf
            t_dx = math.inf
        if dy > 0.0:
            step_i = 1
            t_max_y = ((oy + (i + 1) * r) - y0) / dy
            t_dy = r / dy
        elif dy < 0.0:
            step_i = -1
            t_max_y = ((oy + i * r) - y0) / dy
            t_dy = -r / dy
        else:
            step_i = 0
            t_max_y = math.inf
            t_dy = math.inf
        t = t0
        while True:
            t_exit = min(t_max_x, t_max_y, t1)
            za = z0 + t * dz
            zb = z0 + t_exit * dz
            z_lo = min(za, zb)
            c = i * cols + j
            if z_lo < below_z[c]:
                below[c] = 1
            if t_exit >= t1:
                break
            if t_max_x < t_max_y:
                j += step_j
                t = t_max_x
                t_max_x += t_dx
            else:
                i += step_i
                t = t_max_y
                t_max_y += t_dy
            if j < 0 or j >= cols or i < 0 or i >= rows:
                break


_kernel = kernel(cache=True, nogil=True)(_rays_below_py)


def rays_below(origin: NDArray[np.float64], points: NDArray[np.float64], grid_origin: tuple[float, float],
               resolution: float, shape: tuple[int, int], below_z: NDArray[np.float64],
               end_margin: float) -> NDArray[np.bool_]:
    """Flag the cells some ray passes under (module docstring).

    Parameters
    ----------
    origin : (3,) ndarray
        Sensor origin in the grid's (world) frame [m].
    points : (K, 3) ndarray
        Returns in the same frame [m]; each defines the ray origin -> point.
    grid_origin : (2,) tuple of float
        Outer (min x, min y) corner of cell (0, 0) [m].
    resolution : float
        Cell edge [m].
    shape : (rows, cols)
    below_z : (rows * cols,) ndarray
        Per flat cell ``i * cols + j``, the height [m] under which a ray flags it (-inf: never).
    end_margin : float
        Length [m] cut from the end of each ray.

    Returns
    -------
    (rows * cols,) ndarray of bool
    """
    rows, cols = int(shape[0]), int(shape[1])
    below = np.zeros(rows * cols, dtype=np.uint8)
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0]:
        _kernel(np.ascontiguousarray(origin, dtype=np.float64), pts, float(grid_origin[0]), float(grid_origin[1]),
                float(resolution), rows, cols, np.ascontiguousarray(below_z, dtype=np.float64), float(end_margin),
                below)
    return below.view(np.bool_)
