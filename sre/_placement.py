"""The ellipse search's three point tests in numba (the fast path of :func:`sre.ellipse.place_mode`).

- :func:`any_inside`: for each centre, is some point within distance 1 (the unit disc, boundary
  included)? Coordinates already divided by the semi-axes, so the disc is the ellipse (Eq. 14).
  The points are bucketed in square cells of edge > 1, so a centre meets only the 3 x 3 cells
  around its own and stops at the first point inside. The reference is a k-d tree's nearest point.
- :func:`ground_below_grid`: for each cell centre of the plane, the highest point beneath the
  ellipse (``|y - y_C| <= b`` and ``z <= z_C - c``, with the reference's 1e-12 m allowance),
  in one pass over the points: each raises, in every column whose band holds it, the best height
  of the first row whose threshold it meets; a running maximum up each column's rows then gives
  every placement the highest point at or below its threshold (the reference sorts each
  column's band and searches it per row).
- :func:`avoidance`: Eq. 20's count for each candidate, over the points of the 3 x 3 cells of
  edge ``1 + delta / min(b, c)`` (scaled) around it, with the reference's distance arithmetic.

All three give the reference's booleans, heights and counts exactly (the same comparisons of the
same floating-point values; tests/sre/test_ellipse.py). Measured 2026-12-24, one process, the
reference and this alternated: ``place_mode`` per mode on the 30k sweep's plane (4,075 points, 972
unknown cells, 36 x 37 placements, no candidate) 3.8 -> 0.8 ms, on the 260k sweep's (32,618 points)
15 -> 3 ms; on a flat floor with 87 candidates 12.7 -> 1.2 ms (the avoidance's bisection was 9 ms).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._numba import kernel

__all__ = ["any_inside", "avoidance", "ground_below_grid"]

#: Most cells of :func:`any_inside`'s grid per point (the cells grow past edge 1 beyond it).
_CELLS_PER_POINT = 4


@kernel(cache=True, nogil=True, inline="always")
def _clamped_cell(f: float, n: int) -> int:
    """The cell [0, n) of a point f cells from the grid's corner (NaN or beyond: the nearest end)."""
    f = math.floor(f)
    if not f >= 0.0:
        return 0
    if f >= n - 1:
        return n - 1
    return int(f)


@kernel(cache=True, nogil=True)
def _buckets(px: NDArray[np.float64], py: NDArray[np.float64], edge: float):
    """(x0, y0, cell, nx, ny, start, rows): the points in square cells of edge >= ``edge``, row-major over
    (x cell, y cell); cell c holds rows[start[c]:start[c + 1]] (input order). The edge doubles while
    the grid would have more than :data:`_CELLS_PER_POINT` cells per point."""
    m = px.shape[0]
    x0 = px[0]
    x1 = x0
    y0 = py[0]
    y1 = y0
    for i in range(m):
        x0 = min(x0, px[i])
        x1 = max(x1, px[i])
        y0 = min(y0, py[i])
        y1 = max(y1, py[i])
    cell = edge
    limit = _CELLS_PER_POINT * m + 1024
    if not (x1 - x0 < 1e300 and y1 - y0 < 1e300):   # not finite (or near overflow): one cell holds all
        cell = math.inf
        nx = ny = 1
    else:
        while (math.floor((x1 - x0) / cell) + 1.0) * (math.floor((y1 - y0) / cell) + 1.0) > limit:
            cell *= 2.0
        nx = int(math.floor((x1 - x0) / cell)) + 1
        ny = int(math.floor((y1 - y0) / cell)) + 1
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    key = np.empty(m, dtype=np.int64)
    for i in range(m):
        ci = _clamped_cell((px[i] - x0) / cell, nx)
        cj = _clamped_cell((py[i] - y0) / cell, ny)
        key[i] = ci * ny + cj
        start[key[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    rows = np.empty(m, dtype=np.int64)
    fill = start[:-1].copy()
    for i in range(m):
        r = fill[key[i]]
        fill[key[i]] = r + 1
        rows[r] = i
    return x0, y0, cell, nx, ny, start, rows


@kernel(cache=True, nogil=True, inline="always")
def _cell_range(v: float, v0: float, cell: float, n: int) -> tuple[int, int]:
    """The cells [lo, hi) next to the one of coordinate v (empty when v is two cells or more outside)."""
    f = math.floor((v - v0) / cell)
    if not (f >= -1.0 and f <= n):           # (also NaN)
        return 0, 0
    i = int(f)
    return max(i - 1, 0), min(i + 2, n)


@kernel(cache=True, nogil=True)
def _any_inside_kernel(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.bool_]:
    k = q.shape[0]
    out = np.zeros(k, dtype=np.bool_)
    if p.shape[0] == 0 or k == 0:
        return out
    px = np.ascontiguousarray(p[:, 0])
    py = np.ascontiguousarray(p[:, 1])
    # cells over 1: a point within 1 of a centre is in a cell next to its own, rounding included
    x0, y0, cell, nx, ny, start, rows = _buckets(px, py, 1.0 + 2.0 ** -20)
    px = px[rows]                              # in cell order
    py = py[rows]
    for j in range(k):
        qx = q[j, 0]
        qy = q[j, 1]
        a0, a1 = _cell_range(qx, x0, cell, nx)
        b0, b1 = _cell_range(qy, y0, cell, ny)
        hit = False
        for a in range(a0, a1):
            for b in range(b0, b1):
                c = a * ny + b
                for r in range(start[c], start[c + 1]):
                    dx = px[r] - qx
                    dy = py[r] - qy
                    if dx * dx + dy * dy <= 1.0:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        out[j] = hit
    return out


def any_inside(points: NDArray[np.float64], centres: NDArray[np.float64]) -> NDArray[np.bool_]:
    """For each of (K, 2) ``centres``: is one of (M, 2) ``points`` within distance 1 (boundary included)?"""
    return _any_inside_kernel(np.ascontiguousarray(points, dtype=np.float64),
                              np.ascontiguousarray(centres, dtype=np.float64))


#: Relative margin of the avoidance's shortcuts: far beyond the bisection's error (about 1e-16).
_SURE = 1e-9


@kernel(cache=True, nogil=True, inline="always")
def _within(ry: float, rz: float, b: float, c: float, delta: float, r0: float, steps: int) -> bool:
    """Is (ry, rz) (relative to the centre) within ``delta`` of the ellipse (b, c)? The numpy
    reference's arithmetic (:func:`sre.ellipse.distance_to_ellipse`) operation for operation, with two
    shortcuts that cannot change the answer: its distance lies between ``min(b, c) (rho - 1)`` and the
    distance to the ellipse's point on the ray from the centre, ``|p| (1 - 1 / rho)`` (rho: the point's
    radius in coordinates scaled by the semi-axes), so a point clear of ``delta`` by ``_SURE`` on
    either side needs no bisection."""
    qy = abs(ry)
    qz = abs(rz)
    if b >= c:
        e0, e1, y0, y1 = b, c, qy, qz
    else:
        e0, e1, y0, y1 = c, b, qz, qy
    z0 = y0 / e0
    z1 = y1 / e1
    g = z0 * z0 + z1 * z1 - 1.0
    if g <= 0.0:
        return 0.0 <= delta
    rho = math.sqrt(g + 1.0)
    if e1 * (rho - 1.0) > delta * (1.0 + _SURE) + 1e-12:
        return False
    if math.hypot(qy, qz) * (1.0 - 1.0 / rho) <= delta * (1.0 - _SURE) - 1e-12:
        return True
    n0 = r0 * z0
    s0 = z1 - 1.0
    s1 = math.hypot(n0, z1) - 1.0
    for _ in range(steps):
        s = 0.5 * (s0 + s1)
        t0 = n0 / (s + r0)
        t1 = z1 / (s + 1.0)
        if t0 * t0 + t1 * t1 - 1.0 > 0.0:
            s0 = s
        else:
            s1 = s
    s = 0.5 * (s0 + s1)
    x0 = r0 * y0 / (s + r0)
    x1 = y1 / (s + 1.0)
    return math.hypot(x0 - y0, x1 - y1) <= delta


@kernel(cache=True, nogil=True)
def _avoidance_kernel(pts: NDArray[np.float64], cand: NDArray[np.float64], b: float, c: float, delta: float,
                      r0: float, steps: int) -> NDArray[np.float64]:
    k = cand.shape[0]
    out = np.zeros(k)
    if pts.shape[0] == 0 or k == 0:
        return out
    px = pts[:, 0] / b                          # the points scaled by the semi-axes: the ellipse is the unit disc
    py = pts[:, 1] / c
    reach = 1.0 + delta / min(b, c)             # the scaled radius beyond which no point is within delta
    x0, y0, cell, nx, ny, start, rows = _buckets(px, py, reach * (1.0 + _SURE))
    reach2 = (reach * (1.0 + _SURE)) ** 2
    for j in range(k):
        cy = cand[j, 0]
        cz = cand[j, 1]
        qx = cy / b
        qy = cz / c
        a0, a1 = _cell_range(qx, x0, cell, nx)
        b0, b1 = _cell_range(qy, y0, cell, ny)
        n = 0.0
        for a in range(a0, a1):
            for bb in range(b0, b1):
                cc = a * ny + bb
                for t in range(start[cc], start[cc + 1]):
                    r = rows[t]
                    dx = px[r] - qx
                    dy = py[r] - qy
                    if not dx * dx + dy * dy <= reach2:   # (NaN: not near)
                        continue
                    ry = pts[r, 0] - cy
                    rz = pts[r, 1] - cz
                    if abs(ry) <= b + 1e-12 and rz <= -c + 1e-12:   # beneath: its ground, not an obstacle
                        continue
                    if _within(ry, rz, b, c, delta, r0, steps):
                        n += 1.0
        out[j] = n
    return out


def avoidance(centres: NDArray[np.float64], b: float, c: float, pts: NDArray[np.float64], delta: float,
              bisection_steps: int) -> NDArray[np.float64]:
    """A of Eq. 20 for each of (K, 2) centres: how many of (M, 2) ``pts`` not beneath the ellipse
    (b, c) [m] lie within ``delta`` [m] of it (as :func:`sre.ellipse._avoidance`)."""
    e0, e1 = (b, c) if b >= c else (c, b)
    r0 = (e0 / e1) ** 2                         # as the reference computes it (a Python float power)
    return _avoidance_kernel(np.ascontiguousarray(pts, dtype=np.float64),
                             np.ascontiguousarray(centres, dtype=np.float64), float(b), float(c), float(delta),
                             float(r0), int(bisection_steps))


@kernel(cache=True, nogil=True)
def _ground_kernel(p: NDArray[np.float64], cell_y: NDArray[np.float64], cell_z: NDArray[np.float64], b: float,
                   c: float, z_ground: NDArray[np.float64], has: NDArray[np.bool_]) -> None:
    rows = cell_z.shape[0]
    cols = cell_y.shape[0]
    thr = np.empty(rows)                    # a point is beneath row i's placements when z <= thr[i]
    for i in range(rows):
        thr[i] = cell_z[i] - c + 1e-12      # ascending with cell_z (rounding is monotone), as lo_y and hi_y
    lo_y = np.empty(cols)                   # ... and in column j's band when lo_y[j] <= y <= hi_y[j]
    hi_y = np.empty(cols)
    for j in range(cols):
        lo_y[j] = cell_y[j] - b - 1e-12
        hi_y[j] = cell_y[j] + b + 1e-12
    best = np.full((rows, cols), -np.inf)   # the highest point of each column whose first row is i
    for r in range(p.shape[0]):
        y = p[r, 0]
        z = p[r, 1]
        i = np.searchsorted(thr, z, side="left")
        if i == rows:
            continue
        j0 = np.searchsorted(hi_y, y, side="left")
        j1 = np.searchsorted(lo_y, y, side="right")
        for j in range(j0, j1):
            if z > best[i, j]:
                best[i, j] = z
    for j in range(cols):                   # a running maximum up the rows: all points at or below thr[i]
        cur = -np.inf
        for i in range(rows):
            cur = max(cur, best[i, j])
            if cur > -np.inf:
                z_ground[i * cols + j] = cur
                has[i * cols + j] = True


def ground_below_grid(points: NDArray[np.float64], cell_y: NDArray[np.float64], cell_z: NDArray[np.float64],
                      b: float, c: float, z_min: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(z_ground, has_ground) of the placements centred on every cell (row-major over (z row, y column)).

    ``points`` (M, 2): projected (y, z) [m]; ``cell_y`` (cols,), ``cell_z`` (rows,) ascending
    cell centres [m]; (b, c) the ellipse's semi-axes [m]; ``z_min`` the height where nothing is beneath.
    """
    k = len(cell_y) * len(cell_z)
    z_ground = np.full(k, float(z_min))
    has = np.zeros(k, dtype=bool)
    if len(points) and k:
        _ground_kernel(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(cell_y, dtype=np.float64),
                       np.ascontiguousarray(cell_z, dtype=np.float64), float(b), float(c), z_ground, has)
    return z_ground, has
