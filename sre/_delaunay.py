"""Fast 2-D Delaunay triangulation (a numba port of mapbox/Delaunator's sweep-hull algorithm).

Delaunator (V. Agafonkin, ISC licence, https://github.com/mapbox/delaunator) builds the
triangulation by sorting the points by distance from a seed circumcentre, growing a convex
hull with an angular hash, and restoring the Delaunay condition by edge flips. It runs in
about O(n log n) and is several times faster than qhull on the same points; for points in
general position the Delaunay triangulation is unique, so the result equals
``scipy.spatial.Delaunay``'s (tests compare them). Predicates are plain floating point, as in
Delaunator before v5; inputs here are viewing directions of noisy voxel centroids, far from
the degenerate configurations that would need exact arithmetic.

:func:`delaunay_2d` is the entry point; it compiles on first use (about 2 s, then cached on
disk by numba when the package directory is writable).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["delaunay_2d"]

_EPSILON = 2.0 ** -52
_STACK_SIZE = 1 << 16


@numba.njit(cache=True, inline="always")
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    # Delaunator's orient2d: negative for counter-clockwise (a, b, c) in standard axes.
    return (ay - cy) * (bx - cx) - (ax - cx) * (by - cy)


@numba.njit(cache=True, inline="always")
def _in_circle(ax: float, ay: float, bx: float, by: float, cx: float, cy: float, px: float, py: float) -> bool:
    dx = ax - px
    dy = ay - py
    ex = bx - px
    ey = by - py
    fx = cx - px
    fy = cy - py
    ap = dx * dx + dy * dy
    bp = ex * ex + ey * ey
    cp = fx * fx + fy * fy
    return dx * (ey * cp - bp * fy) - dy * (ex * cp - bp * fx) + ap * (ex * fy - ey * fx) < 0.0


@numba.njit(cache=True, inline="always")
def _circumradius2(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    dx = bx - ax
    dy = by - ay
    ex = cx - ax
    ey = cy - ay
    bl = dx * dx + dy * dy
    cl = ex * ex + ey * ey
    den = dx * ey - dy * ex
    if den == 0.0:
        return math.inf
    d = 0.5 / den
    x = (ey * bl - dy * cl) * d
    y = (dx * cl - ex * bl) * d
    return x * x + y * y


@numba.njit(cache=True, inline="always")
def _pseudo_angle(dx: float, dy: float) -> float:
    s = abs(dx) + abs(dy)
    if s == 0.0:
        return 0.0
    p = dx / s
    return (3.0 - p) / 4.0 if dy > 0.0 else (1.0 + p) / 4.0


@numba.njit(cache=True, inline="always")
def _hash_key(x: float, y: float, cx: float, cy: float, size: int) -> int:
    return int(math.floor(_pseudo_angle(x - cx, y - cy) * size)) % size


@numba.njit(cache=True, inline="always")
def _link(halfedges: NDArray[np.int64], a: int, b: int) -> None:
    halfedges[a] = b
    if b != -1:
        halfedges[b] = a


@numba.njit(cache=True, nogil=True)
def _legalize(a: int, coords: NDArray[np.float64], triangles: NDArray[np.int64], halfedges: NDArray[np.int64],
              hull_tri: NDArray[np.int64], hull_prev: NDArray[np.int64], hull_start: int,
              stack: NDArray[np.int64]) -> int:
    i = 0
    ar = 0
    while True:
        b = halfedges[a]
        a0 = a - a % 3
        ar = a0 + (a + 2) % 3
        if b == -1:
            if i == 0:
                break
            i -= 1
            a = stack[i]
            continue
        b0 = b - b % 3
        al = a0 + (a + 1) % 3
        bl = b0 + (b + 2) % 3
        p0 = triangles[ar]
        pr = triangles[a]
        pl = triangles[al]
        p1 = triangles[bl]
        illegal = _in_circle(coords[p0, 0], coords[p0, 1], coords[pr, 0], coords[pr, 1],
                             coords[pl, 0], coords[pl, 1], coords[p1, 0], coords[p1, 1])
        if illegal:
            triangles[a] = p1
            triangles[b] = p0
            hbl = halfedges[bl]
            if hbl == -1:  # edge swapped on the other side of the hull (rare): fix the reference
                e = hull_start
                while True:
                    if hull_tri[e] == bl:
                        hull_tri[e] = a
                        break
                    e = hull_prev[e]
                    if e == hull_start:
                        break
            _link(halfedges, a, hbl)
            _link(halfedges, b, halfedges[ar])
            _link(halfedges, ar, bl)
            br = b0 + (b + 1) % 3
            if i < stack.shape[0]:
                stack[i] = br
                i += 1
        else:
            if i == 0:
                break
            i -= 1
            a = stack[i]
    return ar


@numba.njit(cache=True, nogil=True)
def _add_triangle(t: int, i0: int, i1: int, i2: int, a: int, b: int, c: int,
                  triangles: NDArray[np.int64], halfedges: NDArray[np.int64]) -> int:
    triangles[t] = i0
    triangles[t + 1] = i1
    triangles[t + 2] = i2
    _link(halfedges, t, a)
    _link(halfedges, t + 1, b)
    _link(halfedges, t + 2, c)
    return t


@numba.njit(cache=True, nogil=True)
def _triangulate(coords: NDArray[np.float64]) -> NDArray[np.int64]:
    n = coords.shape[0]
    empty = np.empty((0, 3), dtype=np.int64)
    if n < 3:
        return empty
    max_triangles = max(2 * n - 5, 0)
    triangles = np.empty(max_triangles * 3, dtype=np.int64)
    halfedges = np.empty(max_triangles * 3, dtype=np.int64)
    hash_size = int(math.ceil(math.sqrt(n)))
    hull_prev = np.zeros(n, dtype=np.int64)
    hull_next = np.zeros(n, dtype=np.int64)
    hull_tri = np.zeros(n, dtype=np.int64)
    hull_hash = np.full(hash_size, -1, dtype=np.int64)
    stack = np.empty(_STACK_SIZE, dtype=np.int64)

    min_x = math.inf
    min_y = math.inf
    max_x = -math.inf
    max_y = -math.inf
    for i in range(n):
        x = coords[i, 0]
        y = coords[i, 1]
        min_x = min(min_x, x)
        min_y = min(min_y, y)
        max_x = max(max_x, x)
        max_y = max(max_y, y)
    cx = (min_x + max_x) / 2.0
    cy = (min_y + max_y) / 2.0

    i0 = 0
    best = math.inf
    for i in range(n):
        d = (cx - coords[i, 0]) ** 2 + (cy - coords[i, 1]) ** 2
        if d < best:
            i0 = i
            best = d
    i0x = coords[i0, 0]
    i0y = coords[i0, 1]
    i1 = -1
    best = math.inf
    for i in range(n):
        if i == i0:
            continue
        d = (i0x - coords[i, 0]) ** 2 + (i0y - coords[i, 1]) ** 2
        if d < best and d > 0.0:
            i1 = i
            best = d
    if i1 < 0:
        return empty
    i1x = coords[i1, 0]
    i1y = coords[i1, 1]
    i2 = -1
    min_radius = math.inf
    for i in range(n):
        if i == i0 or i == i1:
            continue
        r = _circumradius2(i0x, i0y, i1x, i1y, coords[i, 0], coords[i, 1])
        if r < min_radius:
            i2 = i
            min_radius = r
    if i2 < 0 or min_radius == math.inf:
        return empty  # all points collinear: no triangle
    i2x = coords[i2, 0]
    i2y = coords[i2, 1]
    if _orient(i0x, i0y, i1x, i1y, i2x, i2y) < 0.0:
        i1, i2 = i2, i1
        i1x, i2x = i2x, i1x
        i1y, i2y = i2y, i1y

    dx = i1x - i0x
    dy = i1y - i0y
    ex = i2x - i0x
    ey = i2y - i0y
    bl = dx * dx + dy * dy
    cl = ex * ex + ey * ey
    d = 0.5 / (dx * ey - dy * ex)
    ccx = i0x + (ey * bl - dy * cl) * d
    ccy = i0y + (dx * cl - ex * bl) * d

    dists = np.empty(n)
    for i in range(n):
        dists[i] = (coords[i, 0] - ccx) ** 2 + (coords[i, 1] - ccy) ** 2
    ids = np.argsort(dists, kind="mergesort")

    hull_start = i0
    hull_next[i0] = i1
    hull_prev[i2] = i1
    hull_next[i1] = i2
    hull_prev[i0] = i2
    hull_next[i2] = i0
    hull_prev[i1] = i0
    hull_tri[i0] = 0
    hull_tri[i1] = 1
    hull_tri[i2] = 2
    hull_hash[_hash_key(i0x, i0y, ccx, ccy, hash_size)] = i0
    hull_hash[_hash_key(i1x, i1y, ccx, ccy, hash_size)] = i1
    hull_hash[_hash_key(i2x, i2y, ccx, ccy, hash_size)] = i2
    t_len = 0
    _add_triangle(t_len, i0, i1, i2, -1, -1, -1, triangles, halfedges)
    t_len += 3

    xp = 0.0
    yp = 0.0
    for k in range(n):
        i = ids[k]
        x = coords[i, 0]
        y = coords[i, 1]
        if k > 0 and abs(x - xp) <= _EPSILON and abs(y - yp) <= _EPSILON:
            continue  # near-duplicate point
        xp = x
        yp = y
        if i == i0 or i == i1 or i == i2:
            continue
        start = 0
        key = _hash_key(x, y, ccx, ccy, hash_size)
        for j in range(hash_size):
            start = hull_hash[(key + j) % hash_size]
            if start != -1 and start != hull_next[start]:
                break
        start = hull_prev[start]
        e = start
        while True:
            q = hull_next[e]
            if _orient(x, y, coords[e, 0], coords[e, 1], coords[q, 0], coords[q, 1]) >= 0.0:
                e = q
                if e == start:
                    e = -1
                    break
            else:
                break
        if e == -1:
            continue  # likely a near-duplicate point
        t = _add_triangle(t_len, e, i, hull_next[e], -1, -1, hull_tri[e], triangles, halfedges)
        t_len += 3
        hull_tri[i] = _legalize(t + 2, coords, triangles, halfedges, hull_tri, hull_prev, hull_start, stack)
        hull_tri[e] = t
        nn = hull_next[e]
        while True:
            q = hull_next[nn]
            if _orient(x, y, coords[nn, 0], coords[nn, 1], coords[q, 0], coords[q, 1]) < 0.0:
                t = _add_triangle(t_len, nn, i, q, hull_tri[i], -1, hull_tri[nn], triangles, halfedges)
                t_len += 3
                hull_tri[i] = _legalize(t + 2, coords, triangles, halfedges, hull_tri, hull_prev, hull_start, stack)
                hull_next[nn] = nn  # removed from the hull
                nn = q
            else:
                break
        if e == start:
            while True:
                q = hull_prev[e]
                if _orient(x, y, coords[q, 0], coords[q, 1], coords[e, 0], coords[e, 1]) < 0.0:
                    t = _add_triangle(t_len, q, i, e, -1, hull_tri[e], hull_tri[q], triangles, halfedges)
                    t_len += 3
                    _legalize(t + 2, coords, triangles, halfedges, hull_tri, hull_prev, hull_start, stack)
                    hull_tri[q] = t
                    hull_next[e] = e
                    e = q
                else:
                    break
        hull_start = e
        hull_prev[i] = e
        hull_next[e] = i
        hull_prev[nn] = i
        hull_next[i] = nn
        hull_hash[_hash_key(x, y, ccx, ccy, hash_size)] = i
        hull_hash[_hash_key(coords[e, 0], coords[e, 1], ccx, ccy, hash_size)] = e
    return triangles[:t_len].reshape(-1, 3).copy()


def delaunay_2d(points: NDArray[np.float64]) -> NDArray[np.int64]:
    """Delaunay triangles of (N, 2) points, as (T, 3) row indices (empty when all are collinear)."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"`points` must have shape (N, 2), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("`points` must be finite")
    return _triangulate(pts)


def view_sphere_triangles(directions: NDArray[np.float64]) -> NDArray[np.int64]:
    """Spherical Delaunay triangles of (N, 3) unit vectors, via a stereographic projection.

    Stereographic projection maps circles on the sphere to circles in the plane, so the
    planar Delaunay triangulation of the projected points is the spherical one, less the
    triangles whose circumcircle holds the projection pole. The pole is put where the
    directions are sparsest among a few candidates (opposite their mean, and the six axis
    directions): there the missing triangles are the wide "lid" ones that the α test drops.
    """
    u = np.asarray(directions, dtype=np.float64)
    if len(u) < 3:
        return np.empty((0, 3), dtype=np.int64)
    candidates = [np.eye(3)[k] * s for k in range(3) for s in (1.0, -1.0)]
    mean = u.mean(axis=0)
    if np.linalg.norm(mean) > 1e-3:
        candidates.insert(0, -mean / np.linalg.norm(mean))
    # Dot products as explicit column sums, not `@`: BLAS calls here contend with open3d's threads.
    dot = lambda v: u[:, 0] * v[0] + u[:, 1] * v[1] + u[:, 2] * v[2]  # noqa: E731
    nearest = [float(np.max(dot(c))) for c in candidates]
    pole = candidates[int(np.argmin(nearest))]
    helper = np.array([1.0, 0.0, 0.0]) if abs(pole[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(pole, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pole, e1)
    denom = 1.0 - dot(pole)
    keep = denom > 1e-12
    idx = np.flatnonzero(keep)
    plane = np.stack([dot(e1)[keep], dot(e2)[keep]], axis=1) / denom[keep, None]
    return idx[_triangulate(np.ascontiguousarray(plane))]


@numba.njit(cache=True, nogil=True)
def _lift(points: NDArray[np.float64], tri: NDArray[np.int64], origin: NDArray[np.float64], alpha: float,
          cos_max_incidence: float):
    n = tri.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    faces = tri.copy()
    normal = np.empty((n, 3))
    area = np.empty(n)
    centroid = np.empty((n, 3))
    edges = np.empty((n, 3))
    e = np.empty((3, 3))  # scratch: v2 - v1, v3 - v1, v3 - v2
    l2 = np.empty(3)
    for t in range(n):
        i0 = tri[t, 0]
        i1 = tri[t, 1]
        i2 = tri[t, 2]
        for q in range(3):
            e[0, q] = points[i1, q] - points[i0, q]
            e[1, q] = points[i2, q] - points[i0, q]
            e[2, q] = points[i2, q] - points[i1, q]
            centroid[t, q] = (points[i0, q] + points[i1, q] + points[i2, q]) / 3.0
        for k in range(3):
            l2[k] = e[k, 0] * e[k, 0] + e[k, 1] * e[k, 1] + e[k, 2] * e[k, 2]
        longest = l2.max()
        nx = e[0, 1] * e[1, 2] - e[0, 2] * e[1, 1]
        ny = e[0, 2] * e[1, 0] - e[0, 0] * e[1, 2]
        nz = e[0, 0] * e[1, 1] - e[0, 1] * e[1, 0]
        twice_area = math.sqrt(nx * nx + ny * ny + nz * nz)
        if longest > 4.0 * alpha * alpha or not twice_area > 0.0:
            continue
        if 2.0 * longest >= l2.sum():  # obtuse or right: the smallest ball sits on the longest side
            radius2 = longest / 4.0
        else:
            radius2 = l2[0] * l2[1] * l2[2] / (4.0 * twice_area * twice_area)  # (abc / 4A)^2, 2A = |n|
        sx = origin[0] - centroid[t, 0]
        sy = origin[1] - centroid[t, 1]
        sz = origin[2] - centroid[t, 2]
        towards = nx * sx + ny * sy + nz * sz
        dist = max(math.sqrt(sx * sx + sy * sy + sz * sz), 1e-12)
        if radius2 > alpha * alpha or abs(towards) < cos_max_incidence * twice_area * dist:
            continue
        keep[t] = True
        sign = 1.0
        edges[t, 0] = math.sqrt(l2[0])
        edges[t, 1] = math.sqrt(l2[1])
        if towards < 0.0:  # wind towards the sensor: swap v2 and v3
            faces[t, 1] = i2
            faces[t, 2] = i1
            sign = -1.0
            edges[t, 0] = math.sqrt(l2[1])
            edges[t, 1] = math.sqrt(l2[0])
        edges[t, 2] = math.sqrt(l2[2])
        normal[t, 0] = sign * nx / twice_area
        normal[t, 1] = sign * ny / twice_area
        normal[t, 2] = sign * nz / twice_area
        area[t] = 0.5 * twice_area
    return keep, faces, normal, area, centroid, edges


def lift_and_filter(points: NDArray[np.float64], tri: NDArray[np.int64], origin: NDArray[np.float64],
                    alpha: float, cos_max_incidence: float):
    """One pass over view-sphere triangles lifted to 3-D: keep, orient and measure (see sre.mesh).

    A triangle is kept when its area is > 0, the radius of its smallest enclosing ball is
    <= ``alpha`` and ``|cos(normal, line of sight)| >= cos_max_incidence``; kept triangles are
    wound so that their normal faces ``origin``. Returns (faces, normal, area, centroid, edges)
    of the kept triangles, as :func:`sre.mesh.face_geometry` defines them.
    """
    keep, faces, normal, area, centroid, edges = _lift(points, tri, origin, alpha, cos_max_incidence)
    return faces[keep], normal[keep], area[keep], centroid[keep], edges[keep]
