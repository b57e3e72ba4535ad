"""Fast 2-D Delaunay triangulation in numba: incremental insertion in BRIO order (qhull as the fallback).

The main path (:func:`_incremental_structure`) inserts the points one by one in a
*biased randomised insertion order* (Amenta, Choi and Rote 2003: rounds growing about eightfold,
drawn by a fixed hash of the point index, each round along a Hilbert curve), locates
each point by a visibility walk from the previous one, splits its triangle in three and
restores the Delaunay condition by Lawson flips. The convex hull is closed by one symbolic
vertex at infinity (as in CGAL): a hull edge's infinite triangle has the open half-plane
beyond the edge as its "circumdisk", so points outside the hull need no special case.
Expected O(n log n) and, unlike a radial sweep, insensitive to the input's structure: on
lidar rings (circles of equally spaced directions) it did 3 flips per point with doubling rounds
(3.1-3.6 with the eightfold ones of :func:`_brio_order`, which walk less) where a port of mapbox's
Delaunator sweep did about 15 (measured on a VLP-16 sweep: 0.45 against 0.76 µs per point; qhull
is about 8x slower still). The order is fixed, so results are reproducible.
A triangle is one 64-byte block of vertices and neighbours, indexed unsigned (the comment at
:func:`_next`; :mod:`sre._numba`): the same triangles, in the same order, as the two-array
layout they replaced, in 72-75 % of its time (2026-12-21, alternated in one process: 20.3 ->
14.7 ms for the 27k directions of the VLP-16 sweep, 38.8 -> 28.4 ms for its 48.7k centroids).

Two threads (:func:`_triangulate_split`, for ``threads >= 2`` and at least
:data:`SPLIT_MIN_POINTS` points): the points are split at the median x into A and B, and
DT(A) and DT(B) are built at once. A triangle of DT(A) whose circumdisk lies strictly left
of the split line ("safe") has no point of B inside it, so it belongs to DT(A ∪ B); so do
the safe triangles of DT(B). The others, and the hull vertices of A and B, give a small
set S (a strip along the line, plus concave borders); every missing triangle has its
vertices in S and is a triangle of DT(S), and the boundary of the safe region U is made of
DT(S) edges, so the missing triangles are exactly the DT(S) triangles outside U (tested by
locating a centroid in DT(A) or DT(B)). An Euler count checks the result; any failure
falls back to one thread. The triangles are the same as with one thread in general
position (tested); at exact ties (four cocircular points: lidar rings, pixel grids) an
equally valid diagonal may be chosen.

When a walk or the flips exceed their budget (never observed; possible only on
near-degenerate input with floating-point predicates) the points go to qhull
(``scipy.spatial.Delaunay``) instead.

For points in general position the Delaunay triangulation is unique, so all paths equal
``scipy.spatial.Delaunay``'s (tests compare them); at exact ties they may pick different,
equally valid diagonals. Predicates are plain floating point; inputs here are viewing
directions of noisy voxel centroids, far from the degenerate configurations that would
need exact arithmetic.

:func:`delaunay_2d` is the entry point; it compiles on first use (a few seconds, then cached
on disk by numba when the package directory is writable).
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._numba import borrow, kernel, parallel_for, trailing_zeros
from .allocator import scratch

__all__ = ["delaunay_2d"]

_EPSILON = 2.0 ** -52


# The triangulation is one int64 array ``tri`` of 8 slots per triangle (64 bytes, a cache line):
# triangle t holds its vertices, counter-clockwise, at 8t, 8t+1, 8t+2 and at 8t+4+r the slot of the
# twin of its edge r (the edge from vertex r to vertex r+1 mod 3; the twin runs the other way in the
# neighbouring triangle); slots 8t+3 and 8t+7 are unused. An edge is named by its
# vertex slot e; its triangle's first slot is ``e & ~7``. A walk or a flip reads a triangle's
# vertices and neighbours from one line instead of from two arrays (measured on the view-sphere
# directions of a VLP-16 sweep: 7-15 % less time than vertices and twins in two arrays; the
# unsigned indices of `_u` as much again).

@kernel(cache=True, inline="always")
def _next(e: int) -> int:
    """The slot of the edge after e in its triangle."""
    r = e & 7
    return (e - r) + (0 if r == 2 else r + 1)


@kernel(cache=True, inline="always")
def _prev(e: int) -> int:
    """The slot of the edge before e in its triangle."""
    r = e & 7
    return (e - r) + (2 if r == 0 else r - 1)


@kernel(cache=True, inline="always")
def _u(i: int) -> np.uint64:
    """An index as unsigned: numba then indexes without its negative-index wraparound (a compare
    and a select at every access; on the two triangulations of a VLP-16 sweep about 15 % of
    their time). Every index here is >= 0."""
    return np.uint64(i)


@kernel(cache=True, inline="always")
def _link(tri: NDArray[np.int64], a: int, b: int) -> None:
    """Make edges a and b twins (b = -1: a is on no other triangle yet)."""
    tri[_u(a + 4)] = b
    if b != -1:
        tri[_u(b + 4)] = a


# --------------------------------------------------------------------------- incremental insertion (BRIO)

@kernel(cache=True, inline="always")
def _ccw(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@kernel(cache=True, inline="always")
def _incircle(ax, ay, bx, by, cx, cy, dx, dy):
    adx = ax - dx
    ady = ay - dy
    bdx = bx - dx
    bdy = by - dy
    cdx = cx - dx
    cdy = cy - dy
    ad = adx * adx + ady * ady
    bd = bdx * bdx + bdy * bdy
    cd = cdx * cdx + cdy * cdy
    return ad * (bdx * cdy - cdx * bdy) - bd * (adx * cdy - cdx * ady) + cd * (adx * bdy - bdx * ady)


@kernel(cache=True, nogil=True, inline="always")
def _in_disk(c, a, b, t, d, inf):
    """Is point d strictly inside the circumdisk of the CCW triangle (a, b, t) across its edge a -> b?

    One of a, b, t, d may be the infinite vertex ``inf``: the disk of an infinite triangle is
    the open half-plane beyond its hull edge (plus the open edge itself); ``inf`` is inside
    the disk of a flat triangle whose t lies strictly inside the edge a -> b (a point
    inserted on a hull edge then becomes a hull vertex).
    """
    if a != inf and b != inf and t != inf:
        ax, ay, bx, by, tx, ty = c[_u(a), 0], c[_u(a), 1], c[_u(b), 0], c[_u(b), 1], c[_u(t), 0], c[_u(t), 1]
        if d != inf:
            return _incircle(ax, ay, bx, by, tx, ty, c[_u(d), 0], c[_u(d), 1]) > 0.0
        return _ccw(ax, ay, bx, by, tx, ty) == 0.0 and (tx - ax) * (tx - bx) + (ty - ay) * (ty - by) < 0.0
    if d == inf:
        return False
    if t == inf:  # infinite triangle (x, y, inf): the exterior of hull edge x -> y is on its left
        x = a
        y = b
    elif a == inf:
        x = b
        y = t
    else:
        x = t
        y = a
    xx, xy, yx, yy, dx, dy = c[_u(x), 0], c[_u(x), 1], c[_u(y), 0], c[_u(y), 1], c[_u(d), 0], c[_u(d), 1]
    o = _ccw(xx, xy, yx, yy, dx, dy)
    if o > 0.0:
        return True
    if o < 0.0:
        return False
    return (dx - xx) * (dx - yx) + (dy - xy) * (dy - yy) < 0.0


@kernel(cache=True, nogil=True)
def _mix(i):
    z = (np.uint64(i) + np.uint64(0x9E3779B97F4A7C15))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@kernel(cache=True, nogil=True)
def _hilbert_cells(k: int, g: int) -> NDArray[np.int64]:
    """(g * g,) the index along a Hilbert curve of side 2^k of each grid cell, row-major (y * g + x).

    Wikipedia's ``xy2d``, one level at a time for a whole row of cells, with the rotation written
    without branches (so the row loop vectorises): the same indices as walking the curve's 4^k
    positions with ``d2xy`` and keeping those inside the g x g grid, at 0.14 against 1.85 ms for
    the 48.7k centroid directions of the VLP-16 sweep (156^2 cells on a curve of side 256).
    """
    d_of = np.empty(g * g, dtype=np.int64)
    xs = np.empty(g, dtype=np.int64)
    ys = np.empty(g, dtype=np.int64)
    ds = np.empty(g, dtype=np.int64)
    for y0 in range(g):
        for x0 in range(g):
            xs[x0] = x0
            ys[x0] = y0
            ds[x0] = 0
        for lev in range(k - 1, -1, -1):
            s = 1 << lev
            m = s - 1
            for j in range(g):
                x = xs[j]
                y = ys[j]
                rx = (x >> lev) & 1
                ry = (y >> lev) & 1
                ds[j] += (s * s) * ((3 * rx) ^ ry)
                x &= m
                y &= m
                flip = (rx & (ry ^ 1)) * m       # rx = 1, ry = 0: reflect within the quadrant
                x ^= flip
                y ^= flip
                sw = (ry ^ 1) * (x ^ y)          # ry = 0: swap x and y
                xs[j] = x ^ sw
                ys[j] = y ^ sw
        for x0 in range(g):
            d_of[y0 * g + x0] = ds[x0]
    return d_of


#: log2 of the growth factor of BRIO's rounds (:func:`_brio_order`): each round about 8x the one before.
_ROUND_BITS = 3


@kernel(cache=True, nogil=True)
def _brio_order(c):
    """Biased randomised insertion order: rounds growing about eightfold, each along a Hilbert curve.

    The points are binned on a g x g grid (about 2 a cell), ordered by their cell's Hilbert index
    (a counting sort), then, stably, by round: a point is in the last round with probability 7/8,
    the one before with 7/64, ..., drawn by a fixed hash of its index (:data:`_ROUND_BITS` trailing
    bits of the hash per round). Rounds of eight times the size, against the textbook doubling
    (2026-12-25, the same triangles up to the diagonal at exact ties, alternated in one process):
    more flips (3.0 -> 3.3-3.6 a point on lidar directions) but shorter walks along each round's
    curve and fewer passes over the triangles, 0.90-0.94x the time at 16k-49k points and 0.77-0.81x
    at 233k-443k (fourfold rounds: 0.90-0.92x and 0.82-0.86x; sixteenfold: 0.89-0.98x and 0.74-0.78x;
    sixteenfold against eightfold head to head: 1.02-1.03x at 27k-49k points, 0.99x at 233k and 0.955x
    only at 443k, so eightfold at every size; BENCHMARKS.md, "a sixth session").
    """
    n = c.shape[0]
    lo_x = c[:, 0].min()
    hi_x = c[:, 0].max()
    lo_y = c[:, 1].min()
    hi_y = c[:, 1].max()
    g = max(1, int(math.sqrt(n / 2.0)))
    k = 0
    while (1 << k) < g:
        k += 1
    n_keys = 1 << (2 * k)
    d_of = _hilbert_cells(k, g)
    sx = g / max(hi_x - lo_x, 1e-300)
    sy = g / max(hi_y - lo_y, 1e-300)
    key = np.empty(n, dtype=np.int64)
    n_rounds = 1
    while (1 << (_ROUND_BITS * n_rounds)) < n:
        n_rounds += 1
    rnd = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx = min(int((c[_u(i), 0] - lo_x) * sx), g - 1)
        cy = min(int((c[_u(i), 1] - lo_y) * sy), g - 1)
        key[i] = d_of[_u(cy * g + cx)]
        # rounds from the end: 0 with probability 7/8, 1 with 7/64, ... (the hash's trailing zeros)
        rnd[i] = n_rounds - 1 - min(trailing_zeros(_mix(i)) // _ROUND_BITS, n_rounds - 1)
    # counting sort by Hilbert index, then stable by round
    start = np.zeros(n_keys + 1, dtype=np.int64)
    for i in range(n):
        start[_u(key[i] + 1)] += 1
    for j in range(n_keys):
        start[j + 1] += start[j]
    by_key = np.empty(n, dtype=np.int64)
    for i in range(n):
        kk = _u(key[i])
        by_key[_u(start[kk])] = i
        start[kk] += 1
    rs = np.zeros(n_rounds + 1, dtype=np.int64)
    for i in range(n):
        rs[rnd[i] + 1] += 1
    for j in range(n_rounds):
        rs[j + 1] += rs[j]
    order = np.empty(n, dtype=np.int64)
    for q in range(n):
        i = by_key[q]
        r = rnd[_u(i)]
        order[_u(rs[r])] = i
        rs[r] += 1
    return order


@kernel(cache=True, nogil=True, inline="always")
def _is_infinite(tri: NDArray[np.int64], b0: int, inf: int) -> bool:
    """Has the triangle whose first slot is b0 the infinite vertex?"""
    return tri[_u(b0)] == inf or tri[_u(b0 + 1)] == inf or tri[_u(b0 + 2)] == inf


@kernel(cache=True, nogil=True)
def _locate(c: NDArray[np.float64], tri: NDArray[np.int64], inf: int, px: float, py: float, b0: int,
            max_steps: int) -> int:
    """First slot of the triangle holding (px, py), by a visibility walk from the triangle at slot ``b0``.

    -1 if the walk exceeds ``max_steps``. An infinite triangle is returned when the point lies
    strictly beyond its hull edge (or inside that edge): the point is outside the convex hull.
    """
    steps = 0
    prev = -1
    while True:
        steps += 1
        if steps > max_steps:
            return -1
        if _is_infinite(tri, b0, inf):
            e = b0
            for r in range(3):  # its real edge x -> y
                e = b0 + r
                if tri[_u(e)] != inf and tri[_u(b0 + (r + 1) % 3)] != inf:
                    break
            x = tri[_u(e)]
            y = tri[_u(_next(e))]
            xx, xy, yx, yy = c[_u(x), 0], c[_u(x), 1], c[_u(y), 0], c[_u(y), 1]
            o = _ccw(xx, xy, yx, yy, px, py)
            if o > 0.0 or (o == 0.0 and (px - xx) * (px - yx) + (py - xy) * (py - yy) < 0.0):
                return b0
            prev = b0
            b0 = tri[_u(e + 4)] & ~7
            continue
        moved = False
        off = steps % 3
        for r in range(3):
            e = b0 + (r + off) % 3
            u = tri[_u(e)]
            v = tri[_u(b0 + (r + off + 1) % 3)]
            if _ccw(c[_u(u), 0], c[_u(u), 1], c[_u(v), 0], c[_u(v), 1], px, py) < 0.0:
                nxt = tri[_u(e + 4)] & ~7
                if nxt == prev and r < 2:
                    continue  # prefer another exit than the way we came
                prev = b0
                b0 = nxt
                moved = True
                break
        if not moved:
            return b0


@kernel(cache=True, nogil=True)
def _incremental_structure(c: NDArray[np.float64], work: NDArray[np.int64]):
    """Delaunay triangulation of (N, 2) points closed by the infinite vertex N.

    Returns (tri, nt, status): the triangles in the 8-slot layout above, their count, and the
    number of flips (>= 0), or 0 with nt = 0 when all points are collinear, or < 0 when a walk
    or the flips exceeded their budget (only possible on near-degenerate input with
    floating-point predicates). ``tri`` is the start of ``work`` when that holds the
    :func:`work_size` of N entries (a buffer used again: :func:`_triangulate_any`), else new.
    """
    n = c.shape[0]
    inf = n
    tri = np.empty(0, dtype=np.int64)
    if n < 3:
        return tri, 0, 0
    order = _brio_order(c)
    # seed: first point, first distinct, first not collinear
    p0 = order[0]
    p1 = -1
    p2 = -1
    for q in range(1, n):
        i = order[q]
        if p1 < 0:
            if abs(c[_u(i), 0] - c[_u(p0), 0]) > _EPSILON or abs(c[_u(i), 1] - c[_u(p0), 1]) > _EPSILON:
                p1 = i
        elif _ccw(c[_u(p0), 0], c[_u(p0), 1], c[_u(p1), 0], c[_u(p1), 1], c[_u(i), 0], c[_u(i), 1]) != 0.0:
            p2 = i
            break
    if p2 < 0:
        return tri, 0, 0
    if _ccw(c[_u(p0), 0], c[_u(p0), 1], c[_u(p1), 0], c[_u(p1), 1], c[_u(p2), 0], c[_u(p2), 1]) < 0.0:
        p1, p2 = p2, p1
    cap = 2 * n + 8
    # Not filled: every slot read is written first (a new triangle's vertices and twins at its split
    # or flip; slots 8t+3 and 8t+7 are never read). Without writing -1 over it first (6 MB for the
    # 48.7k centroids) the triangulation took 0.93-1.0x the time (2026-12-24, five runs alternated
    # in one process).
    tri = work[:8 * cap] if work.shape[0] >= 8 * cap else np.empty(8 * cap, dtype=np.int64)
    tri[_u(0)] = p0; tri[_u(1)] = p1; tri[_u(2)] = p2  # noqa: E702
    tri[_u(8)] = p1; tri[_u(9)] = p0; tri[_u(10)] = inf  # noqa: E702
    tri[_u(16)] = p2; tri[_u(17)] = p1; tri[_u(18)] = inf  # noqa: E702
    tri[_u(24)] = p0; tri[_u(25)] = p2; tri[_u(26)] = inf  # noqa: E702
    _link(tri, 0, 8)
    _link(tri, 1, 16)
    _link(tri, 2, 24)
    _link(tri, 9, 26)
    _link(tri, 17, 10)
    _link(tri, 25, 18)
    nt = 4
    # The flip stack, never reassigned (a variable redefined in the loop costs numba a reference count
    # increment and decrement per use). Each flip raises p's degree by one, so a valid triangulation
    # never holds more than 3 + (n - 2) edges on it; deeper only on near-degenerate input with
    # floating-point predicates, reported like an exceeded budget.
    stack = np.empty(n + 8, dtype=np.int64)
    last = 0
    flips = 0
    max_steps = 4 * n + 64
    out = tri                          # returned; the loop works on count-free views (sre._numba.borrow)
    c = borrow(c)
    tri = borrow(tri)
    for q in range(n):
        p = order[q]
        if p == p0 or p == p1 or p == p2:
            continue
        px = c[_u(p), 0]
        py = c[_u(p), 1]
        b0 = _locate(c, tri, inf, px, py, last, max_steps)
        if b0 < 0:
            return out, nt, -1
        a = tri[_u(b0)]
        b = tri[_u(b0 + 1)]
        d_ = tri[_u(b0 + 2)]
        dup = False
        for v in (a, b, d_):
            if v != inf and abs(c[_u(v), 0] - px) <= _EPSILON and abs(c[_u(v), 1] - py) <= _EPSILON:
                dup = True
        if dup:
            continue
        # split (a, b, d_) into (a, b, p), (b, d_, p), (d_, a, p)
        b1 = 8 * nt
        b2 = b1 + 8
        nt += 2
        h0 = tri[_u(b0 + 4)]
        h1 = tri[_u(b0 + 5)]
        h2 = tri[_u(b0 + 6)]
        tri[_u(b0 + 2)] = p
        tri[_u(b1)] = b; tri[_u(b1 + 1)] = d_; tri[_u(b1 + 2)] = p  # noqa: E702
        tri[_u(b2)] = d_; tri[_u(b2 + 1)] = a; tri[_u(b2 + 2)] = p  # noqa: E702
        _link(tri, b0, h0)
        _link(tri, b1, h1)
        _link(tri, b2, h2)
        _link(tri, b0 + 1, b1 + 2)
        _link(tri, b0 + 2, b2 + 1)
        _link(tri, b1 + 1, b2 + 2)
        # Lawson flips of the edges opposite p
        sp = 3
        stack[0] = b0
        stack[1] = b1
        stack[2] = b2
        while sp > 0:
            sp -= 1
            e = stack[sp]
            f = tri[_u(e + 4)]
            en = _next(e)
            ep = _prev(e)
            fn = _next(f)
            fp = _prev(f)
            u = tri[_u(e)]
            v = tri[_u(en)]
            w = tri[_u(ep)]
            d = tri[_u(fp)]
            if not _in_disk(c, u, v, w, d, inf):
                continue
            flips += 1
            if flips > 64 * n + 1024:
                return out, nt, -2
            ten = tri[_u(en + 4)]
            tep = tri[_u(ep + 4)]
            tfn = tri[_u(fn + 4)]
            tfp = tri[_u(fp + 4)]
            tri[_u(e)] = d; tri[_u(en)] = w; tri[_u(ep)] = u  # noqa: E702
            tri[_u(f)] = w; tri[_u(fn)] = d; tri[_u(fp)] = v  # noqa: E702
            _link(tri, e, f)
            _link(tri, en, tep)
            _link(tri, ep, tfn)
            _link(tri, fn, tfp)
            _link(tri, fp, ten)
            if sp + 2 > stack.shape[0]:
                return out, nt, -2
            stack[sp] = ep
            stack[sp + 1] = fn
            sp += 2
        last = b0
    return out, nt, flips


@kernel(cache=True, nogil=True)
def _real_triangles(tri: NDArray[np.int64], nt: int, inf: int) -> NDArray[np.int64]:
    """The finite triangles (T, 3), ordered by their smallest vertex index (stable: by slot within one).

    A counting sort over the ``inf`` vertices, in the two passes that count and copy them anyway.
    Points in a spatially coherent order (voxel keys; face centroids in the faces' order) then give
    triangles whose vertices the next triangles reuse: the lift reads each vertex's rows while they
    are cached (2026-12-24, alternated in one process, one thread, the VLP-16 sweep: the centroid
    mesh's lift 9.6 -> 7.5 ms, the surface mesh's 5.3 -> 4.4 ms).
    """
    start = np.zeros(inf + 1, dtype=np.int64)
    for t in range(nt):
        b0 = 8 * t
        if not _is_infinite(tri, b0, inf):
            start[min(tri[_u(b0)], tri[_u(b0 + 1)], tri[_u(b0 + 2)]) + 1] += 1
    for v in range(inf):
        start[v + 1] += start[v]
    out = np.empty((start[inf], 3), dtype=np.int64)
    for t in range(nt):
        b0 = 8 * t
        if not _is_infinite(tri, b0, inf):
            v0 = tri[_u(b0)]
            v1 = tri[_u(b0 + 1)]
            v2 = tri[_u(b0 + 2)]
            k = min(v0, v1, v2)
            r = start[k]
            start[k] = r + 1
            out[r, 0] = v0
            out[r, 1] = v1
            out[r, 2] = v2
    return out


@kernel(cache=True, nogil=True)
def _triangulate_incremental(c: NDArray[np.float64]) -> tuple[NDArray[np.int64], int]:
    """Delaunay triangles (T, 3) of (N, 2) points by incremental insertion, and the flip count (< 0: failed)."""
    return _triangulate_in(c, np.empty(0, dtype=np.int64))


@kernel(cache=True, nogil=True)
def _triangulate_in(c: NDArray[np.float64], work: NDArray[np.int64]) -> tuple[NDArray[np.int64], int]:
    """:func:`_triangulate_incremental` with its working triangles in ``work`` (:func:`work_size` entries)."""
    tri, nt, status = _incremental_structure(c, work)
    return _real_triangles(tri, nt, c.shape[0]), status


def work_size(n: int) -> int:
    """Entries of the incremental triangulation's working array for n points (8 slots per triangle)."""
    return 8 * (2 * n + 8)


# --------------------------------------------------------------------------- two halves on two threads

@kernel(cache=True, inline="always")
def _circle(c, gidx, a, b, d):
    """Circumcentre x and radius of triangle (a, b, d) (local rows of c), in the order of their global ids."""
    # sort the three by global index so every caller computes bit-identical values
    i0, i1, i2 = a, b, d
    if gidx[i0] > gidx[i1]:
        i0, i1 = i1, i0
    if gidx[i1] > gidx[i2]:
        i1, i2 = i2, i1
    if gidx[i0] > gidx[i1]:
        i0, i1 = i1, i0
    ax = c[_u(i0), 0]
    ay = c[_u(i0), 1]
    bx = c[_u(i1), 0] - ax
    by = c[_u(i1), 1] - ay
    cx = c[_u(i2), 0] - ax
    cy = c[_u(i2), 1] - ay
    den = 2.0 * (bx * cy - by * cx)
    if den == 0.0:
        return 0.0, math.inf
    b2 = bx * bx + by * by
    c2 = cx * cx + cy * cy
    ux = (cy * b2 - by * c2) / den
    uy = (bx * c2 - cx * b2) / den
    return ax + ux, math.sqrt(ux * ux + uy * uy)


@kernel(cache=True, nogil=True)
def _half(c, gidx, m, side, tol):
    """DT of one half, then per triangle: safe (circumdisk strictly on its own side of x = m, by tol);
    per vertex: in S (a vertex of an unsafe or infinite triangle) and one incident triangle;
    and the safe triangles in global ids."""
    tri, nt, status = _incremental_structure(c, np.empty(0, dtype=np.int64))
    n = c.shape[0]
    inf = n
    safe = np.zeros(nt, dtype=np.bool_)
    in_s = np.zeros(n, dtype=np.bool_)
    vt = np.full(n, -1, dtype=np.int64)
    n_safe = 0
    limit = m - tol if side < 0 else m + tol
    for t in range(nt):
        a = tri[_u(8 * t)]
        b = tri[_u(8 * t + 1)]
        d = tri[_u(8 * t + 2)]
        if a == inf or b == inf or d == inf:
            for v in (a, b, d):
                if v != inf:
                    in_s[v] = True
                    vt[v] = t
            continue
        vt[a] = t
        vt[b] = t
        vt[d] = t
        cx, r = _circle(c, gidx, a, b, d)
        gap = (limit - cx) if side < 0 else (cx - limit)
        if gap > r:
            safe[t] = True
            n_safe += 1
        else:
            in_s[a] = True
            in_s[b] = True
            in_s[d] = True
    out = np.empty((n_safe, 3), dtype=np.int64)
    k = 0
    for t in range(nt):
        if safe[t]:
            out[k, 0] = gidx[tri[_u(8 * t)]]
            out[k, 1] = gidx[tri[_u(8 * t + 1)]]
            out[k, 2] = gidx[tri[_u(8 * t + 2)]]
            k += 1
    return tri, nt, status, safe, in_s, vt, out


@kernel(cache=True, nogil=True)
def _in_safe_half(c, g, tri, safe, vt, ga, gb, gd, px, py, max_steps):
    """(inside, ok): does (px, py) lie in a safe triangle of one half (rows ``g``, sorted global ids)?

    The walk starts at a triangle of the first of the global vertices ga, gb, gd in that half.
    ok is False when none is in the half or the walk fails.
    """
    start = -1
    for v in (ga, gb, gd):
        row = np.searchsorted(g, v)
        if row < g.shape[0] and g[row] == v:
            start = vt[row]
            break
    if start < 0:
        return False, False
    u = _locate(c, tri, g.shape[0], px, py, 8 * start, max_steps)
    if u < 0:
        return False, False
    return (not _is_infinite(tri, u, g.shape[0])) and safe[u >> 3], True


@kernel(cache=True, nogil=True)
def _stitch(c, cA, gA, triA, safeA, vtA, cB, gB, triB, safeB, vtB, gS, triS, ntS, m, tol):
    """The triangles of DT(S) outside the safe region U (global ids), the hull size of DT(S), success.

    A DT(S) triangle whose circumdisk would be safe lies in U; any other is located by the
    centroid of its vertices in the half's triangulation on that side: it lies in U iff that
    triangle is safe.
    """
    cS = c[gS]
    nS = gS.shape[0]
    out = np.empty((ntS, 3), dtype=np.int64)
    k = 0
    hull = 0
    max_steps = 4 * (gA.shape[0] + gB.shape[0]) + 64
    for t in range(ntS):
        a = triS[_u(8 * t)]
        b = triS[_u(8 * t + 1)]
        d = triS[_u(8 * t + 2)]
        if a == nS or b == nS or d == nS:
            hull += 1
            continue
        cx, r = _circle(cS, gS, a, b, d)
        if (m - tol) - cx > r or cx - (m + tol) > r:
            continue  # would be safe: inside U
        ga = gS[a]
        gb = gS[b]
        gd = gS[d]
        px = (c[_u(ga), 0] + c[_u(gb), 0] + c[_u(gd), 0]) / 3.0
        py = (c[_u(ga), 1] + c[_u(gb), 1] + c[_u(gd), 1]) / 3.0
        if px < m:
            inside, ok = _in_safe_half(cA, gA, triA, safeA, vtA, ga, gb, gd, px, py, max_steps)
        else:
            inside, ok = _in_safe_half(cB, gB, triB, safeB, vtB, ga, gb, gd, px, py, max_steps)
        if not ok:
            return out[:0], 0, False
        if not inside:
            out[k, 0] = ga
            out[k, 1] = gb
            out[k, 2] = gd
            k += 1
    return out[:k], hull, True


@kernel(cache=True, nogil=True)
def _halves(c: NDArray[np.float64], m: float):
    """Rows of (N, 2) ``c`` with x < m (A) and x >= m (B): their indices and coordinates, and the larger
    side of the bounding box (one pass; numpy's ``ptp`` and fancy indexing took 5 ms at 48.7k points)."""
    n = c.shape[0]
    na = 0
    lo0 = hi0 = c[0, 0]
    lo1 = hi1 = c[0, 1]
    for i in range(n):
        if c[i, 0] < m:
            na += 1
        lo0 = min(lo0, c[i, 0])
        hi0 = max(hi0, c[i, 0])
        lo1 = min(lo1, c[i, 1])
        hi1 = max(hi1, c[i, 1])
    gA = np.empty(na, dtype=np.int64)
    gB = np.empty(n - na, dtype=np.int64)
    cA = np.empty((na, 2))
    cB = np.empty((n - na, 2))
    a = 0
    b = 0
    for i in range(n):
        if c[i, 0] < m:
            gA[a] = i
            cA[a, 0] = c[i, 0]
            cA[a, 1] = c[i, 1]
            a += 1
        else:
            gB[b] = i
            cB[b, 0] = c[i, 0]
            cB[b, 1] = c[i, 1]
            b += 1
    return gA, gB, cA, cB, max(hi0 - lo0, hi1 - lo1)


def _triangulate_split(c: NDArray[np.float64]) -> NDArray[np.int64]:
    """Delaunay triangles of (N, 2) points on two threads (see the module docstring).

    The same triangles as one thread in general position, in another order.
    """
    n = len(c)
    m = float(np.partition(np.ascontiguousarray(c[:, 0]), n // 2)[n // 2])
    gA, gB, cA, cB, span = _halves(c, m)
    if len(gA) < 3 or len(gB) < 3:
        return _triangulate_any(c)
    tol = 1e-9 * span
    res: dict[str, Any] = {}
    th = threading.Thread(target=lambda: res.__setitem__("A", _half(cA, gA, m, -1, tol)), name="sre-delaunay")
    th.start()
    triB, ntB, stB, safeB, sB, vtB, outB = _half(cB, gB, m, 1, tol)
    th.join()
    triA, ntA, stA, safeA, sA, vtA, outA = res["A"]
    if stA < 0 or stB < 0 or ntA == 0 or ntB == 0:
        return _triangulate_any(c)
    gS = np.concatenate([gA[sA], gB[sB]])
    gS.sort()
    triS, ntS, stS = _incremental_structure(np.ascontiguousarray(c[gS]), np.empty(0, dtype=np.int64))
    if stS < 0:
        return _triangulate_any(c)
    X, hull, ok = _stitch(c, cA, gA, triA, safeA, vtA, cB, gB, triB, safeB, vtB, gS, triS, ntS, m, tol)
    # Euler: a triangulation of V points with H on the hull has 2V - 2 - H triangles; a gap or
    # an overlap between the parts (possible only at rounding-level ties) changes the count.
    n_used = int((vtA >= 0).sum() + (vtB >= 0).sum())
    if not ok or len(outA) + len(outB) + len(X) != 2 * n_used - 2 - hull:
        return _triangulate_any(c)
    return np.concatenate([outA, outB, X])


def delaunay_2d(points: NDArray[np.float64], threads: int = 1) -> NDArray[np.int64]:
    """Delaunay triangles of (N, 2) points, as (T, 3) row indices (empty when all are collinear).

    On one thread (the incremental path) each is counter-clockwise and they come by their smallest
    index (:func:`_real_triangles`).
    ``threads`` >= 2 triangulates two halves at once when there are at least
    :data:`SPLIT_MIN_POINTS` points: the same triangles in another order (at exact ties,
    four cocircular points, possibly the other, equally valid, diagonal).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"`points` must have shape (N, 2), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("`points` must be finite")
    return _triangulate_threads(pts, threads)


#: Fewest points for which :func:`delaunay_2d` splits the work between two threads.
SPLIT_MIN_POINTS = 20_000


def _triangulate_threads(pts: NDArray[np.float64], threads: int) -> NDArray[np.int64]:
    if threads >= 2 and len(pts) >= SPLIT_MIN_POINTS:
        return _triangulate_split(pts)
    return _triangulate_any(pts)


def _triangulate_any(pts: NDArray[np.float64]) -> NDArray[np.int64]:
    """Incremental insertion (its working triangles in a reused buffer: :func:`sre.allocator.scratch`);
    qhull (scipy) if it reports a failure."""
    with scratch(work_size(len(pts))) as work:
        tri, flips = _triangulate_in(pts, work)
    return tri if flips >= 0 else _triangulate_qhull(pts)


def _triangulate_qhull(pts: NDArray[np.float64]) -> NDArray[np.int64]:
    """``scipy.spatial.Delaunay`` (qhull, exact-enough and slower): the fallback; empty if degenerate."""
    from scipy.spatial import Delaunay, QhullError

    try:
        return Delaunay(pts).simplices.astype(np.int64)
    except (QhullError, ValueError):
        return np.empty((0, 3), dtype=np.int64)


def view_sphere_triangles(directions: NDArray[np.float64], threads: int = 1) -> NDArray[np.int64]:
    """Spherical Delaunay triangles of (N, 3) unit vectors, via a stereographic projection.

    Stereographic projection maps circles on the sphere to circles in the plane, so the
    planar Delaunay triangulation of the projected points is the spherical one, less the
    triangles whose circumcircle holds the projection pole. The pole is put where the
    directions are sparsest among a few candidates (opposite their mean, and the six axis
    directions): there the missing triangles are the wide "lid" ones that the α test drops.
    ``threads``: as in :func:`delaunay_2d`.
    """
    u = np.asarray(directions, dtype=np.float64)
    if len(u) < 3:
        return np.empty((0, 3), dtype=np.int64)
    u = np.ascontiguousarray(u)
    candidates = [np.eye(3)[k] * s for k in range(3) for s in (1.0, -1.0)]
    mean = _column_means(u)
    if np.linalg.norm(mean) > 1e-3:
        candidates.insert(0, -mean / np.linalg.norm(mean))
    cand = np.array(candidates)
    pole = cand[_sparsest(u, cand)]
    helper = np.array([1.0, 0.0, 0.0]) if abs(pole[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(pole, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pole, e1)
    plane, idx = _stereographic(u, pole, e1, e2)
    tri = _triangulate_threads(plane, threads)
    return tri if len(idx) == len(u) else idx[tri]


@kernel(cache=True, nogil=True)
def _column_means(u: NDArray[np.float64]) -> NDArray[np.float64]:
    m = np.zeros(3)
    for i in range(u.shape[0]):
        for q in range(3):
            m[q] += u[i, q]
    return m / u.shape[0]


@kernel(cache=True, nogil=True)
def _sparsest(u: NDArray[np.float64], cand: NDArray[np.float64]) -> int:
    """``argmin_k max_i u_i . cand_k`` (the first of equal ones): the candidate farthest from every direction.

    A candidate stops at the first direction as close to it as the best earlier candidate's closest:
    it can no longer be strictly better. The first candidate (opposite the mean) usually wins, so the
    others stop after a few directions: about 2 passes over ``u`` instead of one per candidate.
    """
    best = np.inf
    best_k = 0
    for k in range(cand.shape[0]):
        cx = cand[k, 0]
        cy = cand[k, 1]
        cz = cand[k, 2]
        m = -np.inf
        for i in range(u.shape[0]):
            d = u[i, 0] * cx + u[i, 1] * cy + u[i, 2] * cz
            if d > m:
                m = d
                if m >= best:
                    break
        if m < best:
            best = m
            best_k = k
    return best_k


@kernel(cache=True, nogil=True)
def _stereographic(u: NDArray[np.float64], pole: NDArray[np.float64], e1: NDArray[np.float64],
                   e2: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Stereographic projection of unit vectors from ``pole`` onto the plane spanned by e1, e2.

    Returns the (M, 2) plane points and the rows of ``u`` they come from (all but the pole itself).
    """
    n = u.shape[0]
    plane = np.empty((n, 2))
    idx = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        denom = 1.0 - (u[i, 0] * pole[0] + u[i, 1] * pole[1] + u[i, 2] * pole[2])
        if denom > 1e-12:
            plane[m, 0] = (u[i, 0] * e1[0] + u[i, 1] * e1[1] + u[i, 2] * e1[2]) / denom
            plane[m, 1] = (u[i, 0] * e2[0] + u[i, 1] * e2[1] + u[i, 2] * e2[2]) / denom
            idx[m] = i
            m += 1
    return plane[:m], idx[:m]


@kernel(cache=True, nogil=True)
def unit_directions(points: NDArray[np.float64], origin: NDArray[np.float64], min_range: float = 1e-9
                    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Unit vectors from ``origin`` to the points farther than ``min_range`` [m], and their rows."""
    n = points.shape[0]
    u = np.empty((n, 3))
    idx = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        dx = points[i, 0] - origin[0]
        dy = points[i, 1] - origin[1]
        dz = points[i, 2] - origin[2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        if r > min_range:
            u[m, 0] = dx / r
            u[m, 1] = dy / r
            u[m, 2] = dz / r
            idx[m] = i
            m += 1
    return u[:m], idx[:m]


#: Columns of the per-vertex table of the range rule (:func:`edge_rule_table`).
VX_RANGE, VX_GROUND_RANGE, VX_UX, VX_UY, VX_UZ, VX_INV_STEP_AZ, VX_INV_STEP_EL, VX_ON_GROUND = range(8)
VX_COLUMNS = 8
#: Entries of the range rule's scalar array ``rp``: steps^2, ground factor, noise (constant, per r^2),
#: tan(max incidence), ground height h, top of the ground band above the sensor origin (z - z_sensor).
RP_STEPS2, RP_GROUND, RP_NOISE0, RP_NOISE2, RP_TAN0, RP_HEIGHT, RP_BAND_TOP, RP_TAN_EDGE = range(8)


@kernel(cache=True, nogil=True, inline="always")
def _edge_ok(vx, rp, i, j) -> bool:
    """The range rule for the edge (i, j) (sre.mesh): neighbouring samples, and a range step a surface can give.

    The chord c = u_i - u_j of the sensor-frame unit vectors is split along the azimuth and elevation
    directions at their mean, e_az = (-m_y, m_x, 0) / h and e_el = (-m_z m_x, -m_z m_y, h^2) / (h |m|)
    (m = u_i + u_j, h = |(m_x, m_y)|): to first order ``c . e_az = Δaz cos(el)`` and ``c . e_el = Δel``.
    Both tests are written without roots or divisions (the table holds the steps' reciprocals).
    """
    cx = vx[i, VX_UX] - vx[j, VX_UX]
    cy = vx[i, VX_UY] - vx[j, VX_UY]
    cz = vx[i, VX_UZ] - vx[j, VX_UZ]
    chord2 = cx * cx + cy * cy + cz * cz
    ia = min(vx[i, VX_INV_STEP_AZ], vx[j, VX_INV_STEP_AZ])     # 1 / the larger step of the two ends
    ie = min(vx[i, VX_INV_STEP_EL], vx[j, VX_INV_STEP_EL])
    k2 = rp[RP_STEPS2]
    if ia == ie:                      # isotropic sampling (or both floored by the voxel): the chord in steps
        if chord2 * ia * ia > k2:
            return False
    else:
        mx = vx[i, VX_UX] + vx[j, VX_UX]
        my = vx[i, VX_UY] + vx[j, VX_UY]
        mz = vx[i, VX_UZ] + vx[j, VX_UZ]
        h2 = mx * mx + my * my
        if h2 < 1e-24:                # straight up or down: no azimuth there
            im = max(ia, ie)
            if chord2 * im * im > k2:
                return False
        else:                         # (c.e_az ia)^2 + (c.e_el ie)^2 <= k2, times h2 |m|^2
            m2 = h2 + mz * mz
            na = my * cx - mx * cy
            nb = h2 * cz - mz * (mx * cx + my * cy)
            if na * na * ia * ia * m2 + nb * nb * ie * ie > k2 * h2 * m2:
                return False
    ri = vx[i, VX_RANGE]
    rj = vx[j, VX_RANGE]
    rb = 0.5 * (ri + rj)
    excess = abs(ri - rj) - (rp[RP_NOISE0] + rp[RP_NOISE2] * rb * rb)   # beyond the noise allowance
    if excess <= 0.0:
        return True
    if vx[i, VX_ON_GROUND] > 0.0 and vx[j, VX_ON_GROUND] > 0.0 \
            and excess <= rp[RP_GROUND] * abs(vx[i, VX_GROUND_RANGE] - vx[j, VX_GROUND_RANGE]):
        return True
    t = rb * rp[RP_TAN_EDGE]
    return excess * excess <= t * t * chord2


@kernel(cache=True, nogil=True, inline="always")
def _lift_one(points, tri, t, origin, alpha, cos_max_incidence, max_area, max_edge, rule, faces, normal, area,
              centroid, edges, k, vx, rp) -> bool:
    """Test triangle t and, when kept, write it at row k of the outputs (``vx`` empty: no range rule;
    ``area`` empty: its face only)."""
    j0 = tri[_u(t), 0]
    j1 = tri[_u(t), 1]
    j2 = tri[_u(t), 2]
    i0 = _u(j0)                    # unsigned: no negative-index select at each of the ~40 accesses below
    i1 = _u(j1)
    i2 = _u(j2)
    e0x = points[i1, 0] - points[i0, 0]
    e0y = points[i1, 1] - points[i0, 1]
    e0z = points[i1, 2] - points[i0, 2]
    e1x = points[i2, 0] - points[i0, 0]
    e1y = points[i2, 1] - points[i0, 1]
    e1z = points[i2, 2] - points[i0, 2]
    e2x = points[i2, 0] - points[i1, 0]
    e2y = points[i2, 1] - points[i1, 1]
    e2z = points[i2, 2] - points[i1, 2]
    l0 = e0x * e0x + e0y * e0y + e0z * e0z  # |v1v2|^2, |v1v3|^2, |v2v3|^2
    l1 = e1x * e1x + e1y * e1y + e1z * e1z
    l2 = e2x * e2x + e2y * e2y + e2z * e2z
    longest = max(l0, l1, l2)
    nx = e0y * e1z - e0z * e1y
    ny = e0z * e1x - e0x * e1z
    nz = e0x * e1y - e0y * e1x
    n2 = nx * nx + ny * ny + nz * nz   # |n|^2 = (2 A)^2
    if longest > 4.0 * alpha * alpha or not n2 > 0.0:
        return False
    # The smallest enclosing ball: on the longest side of an obtuse or right triangle (radius^2 =
    # longest / 4 <= alpha^2, tested above); else the circumscribed one, radius^2 = (abc / 4A)^2,
    # tested without the division (and without waiting for the root of |n|^2).
    if alpha != math.inf and 2.0 * longest < l0 + l1 + l2 and l0 * l1 * l2 > 4.0 * alpha * alpha * n2:
        return False
    twice_area = math.sqrt(n2)
    use_range = vx.shape[0] > 0
    gx = (points[i0, 0] + points[i1, 0] + points[i2, 0]) / 3.0
    gy = (points[i0, 1] + points[i1, 1] + points[i2, 1]) / 3.0
    gz = (points[i0, 2] + points[i1, 2] + points[i2, 2]) / 3.0
    sx = origin[0] - gx
    sy = origin[1] - gy
    sz = origin[2] - gz
    towards = nx * sx + ny * sy + nz * sz
    if use_range:
        # The veil test, as oblique as the level ground plane would be seen in that direction:
        # |towards| >= cos(limit) |n| |sight|, i.e. towards^2 (1 + tan^2 limit) >= |n|^2 |sight|^2, with
        # tan^2 limit = max(tan0^2, g^2 (1 - s^2) / s^2) where the sight's depression has sine s = sz / |sight|
        # > 1e-9. Multiplied out by sz^2: no root and no division, whose latency the lift waited on
        # (2026-12-24: the lift 0.86-0.87x, every output the same).
        dist2 = max(sx * sx + sy * sy + sz * sz, 1e-24)
        tan0_2 = rp[RP_TAN0] * rp[RP_TAN0]
        t2 = towards * towards
        sz2 = sz * sz
        if rp[RP_HEIGHT] > 0.0 and sz > 0.0 and sz2 > 1e-18 * dist2 and rp[RP_GROUND] > 0.0 \
                and gz - origin[2] <= rp[RP_BAND_TOP]:
            g2 = rp[RP_GROUND] * rp[RP_GROUND]
            if t2 * (sz2 + max(tan0_2 * sz2, g2 * max(dist2 - sz2, 0.0))) < n2 * dist2 * sz2:
                return False
        elif t2 * (1.0 + tan0_2) < n2 * dist2:
            return False
        if not (_edge_ok(vx, rp, i0, i1) and _edge_ok(vx, rp, i0, i2) and _edge_ok(vx, rp, i1, i2)):
            return False
    elif abs(towards) < cos_max_incidence * twice_area * max(math.sqrt(sx * sx + sy * sy + sz * sz), 1e-12):
        return False
    a = 0.5 * twice_area
    s0 = math.sqrt(l0)                 # the sides; the root is monotone and correctly rounded, so the
    s1 = math.sqrt(l1)                 # root of the longest (shortest) side is the largest (smallest) root
    s2 = math.sqrt(l2)
    if rule == 1 and not (a <= max_area and max(s0, s1, s2) <= max_edge):
        return False
    if rule == 2 and not (a <= max_area or min(s0, s1, s2) <= max_edge):
        return False
    sign = 1.0
    r = _u(k)
    faces[r, 0] = j0
    faces[r, 1] = j1
    faces[r, 2] = j2
    if towards < 0.0:  # wind towards the sensor: swap v2 and v3
        faces[r, 1] = j2
        faces[r, 2] = j1
        sign = -1.0
    if area.shape[0] == 0:             # the faces only (no geometry asked for)
        return True
    edges[r, 0] = s0 if sign > 0.0 else s1
    edges[r, 1] = s1 if sign > 0.0 else s0
    edges[r, 2] = s2
    normal[r, 0] = sign * nx / twice_area
    normal[r, 1] = sign * ny / twice_area
    normal[r, 2] = sign * nz / twice_area
    area[r] = a
    centroid[r, 0] = gx
    centroid[r, 1] = gy
    centroid[r, 2] = gz
    return True


#: Triangles per block of the parallel lift (each block is compacted on its own, then concatenated).
_LIFT_BLOCK = 8192


@kernel(cache=True, nogil=True)
def _lift_blocks(points: NDArray[np.float64], tri: NDArray[np.int64], origin: NDArray[np.float64], alpha: float,
                 cos_max_incidence: float, max_area: float, max_edge: float, rule: int, vx: NDArray[np.float64],
                 rp: NDArray[np.float64], faces: NDArray[np.int64], normal: NDArray[np.float64],
                 area: NDArray[np.float64], centroid: NDArray[np.float64], edges: NDArray[np.float64],
                 kept: NDArray[np.int64], lo: int, hi: int) -> None:
    """Blocks [lo, hi) of :func:`_lift`: each writes its kept faces from its own first row, and their count."""
    points, tri, origin, vx, rp = borrow(points), borrow(tri), borrow(origin), borrow(vx), borrow(rp)
    faces, normal, area, centroid, edges = borrow(faces), borrow(normal), borrow(area), borrow(centroid), borrow(edges)
    n = tri.shape[0]
    for blk in range(lo, hi):
        k = blk * _LIFT_BLOCK
        for t in range(blk * _LIFT_BLOCK, min(n, (blk + 1) * _LIFT_BLOCK)):
            if _lift_one(points, tri, t, origin, alpha, cos_max_incidence, max_area, max_edge, rule, faces, normal,
                         area, centroid, edges, k, vx, rp):
                k += 1
        kept[blk + 1] = k - blk * _LIFT_BLOCK


@kernel(cache=True, nogil=True)
def _lift_concatenate(faces: NDArray[np.int64], normal: NDArray[np.float64], area: NDArray[np.float64],
                      centroid: NDArray[np.float64], edges: NDArray[np.float64], kept: NDArray[np.int64]) -> int:
    """Move the blocks' kept faces together, in order; return their number."""
    n_blocks = kept.shape[0] - 1
    for blk in range(n_blocks):
        kept[blk + 1] += kept[blk]
    # Concatenate the blocks in place, in order: a row only moves down (dst <= src), so copying
    # block by block, row by row, never overwrites a row not yet copied. No second set of
    # arrays: the largest mesh (the centroid mesh at 1M points) peaked here at twice its size.
    geometry = area.shape[0] > 0
    for blk in range(1, n_blocks):
        src = blk * _LIFT_BLOCK
        for r in range(kept[blk + 1] - kept[blk]):
            dst = kept[blk] + r
            for q in range(3):
                faces[dst, q] = faces[src + r, q]
            if geometry:
                area[dst] = area[src + r]
                for q in range(3):
                    normal[dst, q] = normal[src + r, q]
                    centroid[dst, q] = centroid[src + r, q]
                    edges[dst, q] = edges[src + r, q]
    return kept[n_blocks]


def _lift(points: NDArray[np.float64], tri: NDArray[np.int64], origin: NDArray[np.float64], alpha: float,
          cos_max_incidence: float, max_area: float, max_edge: float, rule: int, vx: NDArray[np.float64],
          rp: NDArray[np.float64], geometry: bool = True):
    """Lift and filter the triangles in blocks of :data:`_LIFT_BLOCK` on the kernel threads, then concatenate
    (``geometry`` False: the faces only, the other four arrays empty)."""
    n = tri.shape[0]
    g = n if geometry else 0
    faces = np.empty((n, 3), dtype=np.int64)
    normal = np.empty((g, 3))
    area = np.empty(g)
    centroid = np.empty((g, 3))
    edges = np.empty((g, 3))
    n_blocks = (n + _LIFT_BLOCK - 1) // _LIFT_BLOCK
    kept = np.zeros(n_blocks + 1, dtype=np.int64)
    parallel_for(_lift_blocks, n_blocks, points, tri, origin, float(alpha), float(cos_max_incidence), float(max_area),
                 float(max_edge), int(rule), vx, rp, faces, normal, area, centroid, edges, kept, grain=1)
    m = _lift_concatenate(faces, normal, area, centroid, edges, kept)
    g = m if geometry else 0
    return faces[:m], normal[:g], area[:g], centroid[:g], edges[:g]


#: ``rule`` codes of :func:`lift_and_filter`: no refinement, SPEC §2 'strict', the paper's literal rule.
REFINE_RULES = {None: 0, "strict": 1, "paper": 2}


def edge_rule_table(points: NDArray[np.float64], origin: NDArray[np.float64], world_to_sensor: NDArray[np.float64],
                    ground_height: float, max_range: float, band_top: float, voxel: float, rings: NDArray[np.float64],
                    gaps: NDArray[np.float64], step: float, vertex_step: NDArray[np.float64]) -> NDArray[np.float64]:
    """The range rule's per-vertex table (``VX_*`` columns; :meth:`sre.mesh.EdgeRule.table` is the reference).

    ``rings`` (R,) sines of the ring elevations, ascending, and ``gaps`` (R,) their larger adjacent gaps
    [rad]: each vertex takes the gap of its nearest ring (nearest in sine) and ``step`` along azimuth;
    no rings: ``step`` both ways;
    ``vertex_step`` (N,) given: each vertex its own step both ways (the angles are then not needed: 0).
    Rows on the kernel threads.
    """
    out = np.empty((points.shape[0], VX_COLUMNS))
    parallel_for(_edge_rule_rows, points.shape[0], points, origin, world_to_sensor, float(ground_height),
                 float(max_range), float(band_top), float(voxel), rings, gaps, float(step), vertex_step, out,
                 grain=8192)
    return out


@kernel(cache=True, nogil=True)
def _edge_rule_rows(points: NDArray[np.float64], origin: NDArray[np.float64], world_to_sensor: NDArray[np.float64],
                    ground_height: float, max_range: float, band_top: float, voxel: float, rings: NDArray[np.float64],
                    gaps: NDArray[np.float64], step: float, vertex_step: NDArray[np.float64],
                    out: NDArray[np.float64], row_lo: int, row_hi: int) -> None:
    """Rows [row_lo, row_hi) of :func:`edge_rule_table`."""
    nr = rings.shape[0]
    own = vertex_step.shape[0] > 0
    inv_2v = 1.0 / (2.0 * voxel) if voxel > 0.0 else math.inf
    inv_step = 1.0 / step if step > 0.0 else math.inf
    inv_gaps = np.empty(nr)
    for q in range(nr):
        inv_gaps[q] = 1.0 / gaps[q] if gaps[q] > 0.0 else math.inf
    for i in range(np.uint64(row_lo), np.uint64(row_hi)):
        dx = points[i, 0] - origin[0]
        dy = points[i, 1] - origin[1]
        dz = points[i, 2] - origin[2]
        r = max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
        inv_r = 1.0 / r
        ux = dx * inv_r
        uy = dy * inv_r
        uz = dz * inv_r
        inv_floor = r * inv_2v                 # 1 / (2 v / r): steps are floored at two voxels
        out[i, VX_RANGE] = r
        if ground_height > 0.0:
            s = -uz
            out[i, VX_GROUND_RANGE] = min(ground_height / s, max_range) if s > 0.0 else max_range
            out[i, VX_ON_GROUND] = 1.0 if dz <= band_top else 0.0
        else:
            out[i, VX_GROUND_RANGE] = 0.0
            out[i, VX_ON_GROUND] = 0.0
        sx = world_to_sensor[0, 0] * ux + world_to_sensor[0, 1] * uy + world_to_sensor[0, 2] * uz
        sy = world_to_sensor[1, 0] * ux + world_to_sensor[1, 1] * uy + world_to_sensor[1, 2] * uz
        sz = world_to_sensor[2, 0] * ux + world_to_sensor[2, 1] * uy + world_to_sensor[2, 2] * uz
        out[i, VX_UX] = sx
        out[i, VX_UY] = sy
        out[i, VX_UZ] = sz
        if own:
            inv = min(1.0 / vertex_step[i], inv_floor) if vertex_step[i] > 0.0 else inv_floor
            out[i, VX_INV_STEP_AZ] = inv
            out[i, VX_INV_STEP_EL] = inv
            continue
        if nr > 0:
            lo = 0
            hi = nr
            while lo < hi:                     # first ring at or above: rings are given as sin(elevation)
                mid = (lo + hi) >> 1
                if rings[mid] < sz:
                    lo = mid + 1
                else:
                    hi = mid
            k = min(lo, nr - 1)
            k0 = max(k - 1, 0)
            nearest = k0 if abs(rings[k0] - sz) < abs(rings[k] - sz) else k
            inv_de = inv_gaps[nearest]
        else:
            inv_de = inv_step
        out[i, VX_INV_STEP_AZ] = min(inv_step, inv_floor)
        out[i, VX_INV_STEP_EL] = min(inv_de, inv_floor)


def face_angular_size(points: NDArray[np.float64], faces: NDArray[np.int64],
                      origin: NDArray[np.float64]) -> NDArray[np.float64]:
    """(F,) the longest side of each face as seen from ``origin``: the chord of its vertices' unit vectors [rad]."""
    u = np.empty((points.shape[0], 3))
    parallel_for(_unit_rows_from, points.shape[0], points, origin, u, grain=16384)
    out = np.empty(faces.shape[0])
    parallel_for(_longest_chord_rows, faces.shape[0], u, faces, out, grain=16384)
    return out


@kernel(cache=True, nogil=True)
def _unit_rows_from(points: NDArray[np.float64], origin: NDArray[np.float64], u: NDArray[np.float64],
                    lo: int, hi: int) -> None:
    """Rows [lo, hi) of the unit vectors from ``origin`` to ``points`` (ranges floored at 1e-12 m)."""
    for i in range(np.uint64(lo), np.uint64(hi)):
        dx = points[i, 0] - origin[0]
        dy = points[i, 1] - origin[1]
        dz = points[i, 2] - origin[2]
        inv_r = 1.0 / max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
        u[i, 0] = dx * inv_r
        u[i, 1] = dy * inv_r
        u[i, 2] = dz * inv_r


@kernel(cache=True, nogil=True)
def _longest_chord_rows(u: NDArray[np.float64], faces: NDArray[np.int64], out: NDArray[np.float64],
                        lo: int, hi: int) -> None:
    """Rows [lo, hi) of :func:`face_angular_size`."""
    for f in range(np.uint64(lo), np.uint64(hi)):
        best = 0.0
        for e in range(3):
            a = faces[f, e]
            b = faces[f, (e + 1) % 3]
            c = (u[a, 0] - u[b, 0]) ** 2 + (u[a, 1] - u[b, 1]) ** 2 + (u[a, 2] - u[b, 2]) ** 2
            best = max(best, c)
        out[f] = math.sqrt(best)


_NO_TABLE = np.empty((0, VX_COLUMNS))
_NO_RULE = np.zeros(8)


def lift_and_filter(points: NDArray[np.float64], tri: NDArray[np.int64], origin: NDArray[np.float64],
                    alpha: float, cos_max_incidence: float, max_area: float = math.inf, max_edge: float = math.inf,
                    rule: str | None = None, table: NDArray[np.float64] | None = None,
                    rule_params: NDArray[np.float64] | None = None, geometry: bool = True):
    """One pass over view-sphere triangles lifted to 3-D: keep, orient, measure and refine (see sre.mesh).

    A triangle is kept when its area is > 0, the radius of its smallest enclosing ball is
    <= ``alpha``, ``|cos(normal, line of sight)| >= cos_max_incidence`` and, with a ``rule``,
    it passes :func:`sre.mesh.refine_faces` for ``max_area`` [m^2] and ``max_edge`` [m]; kept
    triangles are wound so that their normal faces ``origin``. With the range rule's per-vertex
    ``table`` (:data:`VX_COLUMNS` columns) and ``rule_params`` (``RP_*`` entries), each edge
    must also pass it and the incidence limit follows the ground plane (sre.mesh). Returns
    (faces, normal, area, centroid, edges) of the kept triangles, as
    :func:`sre.mesh.face_geometry` defines them; with ``geometry`` False the faces alone (the
    other four empty, never written: the centroid mesh needs only its faces).
    """
    if rule not in REFINE_RULES:
        raise ValueError(f"`refine_rule` must be 'strict' or 'paper', got {rule!r}")
    vx = _NO_TABLE if table is None else np.ascontiguousarray(table, dtype=np.float64)
    rp = _NO_RULE if rule_params is None else np.ascontiguousarray(rule_params, dtype=np.float64)
    return _lift(points, tri, origin, alpha, cos_max_incidence, float(max_area), float(max_edge), REFINE_RULES[rule],
                 vx, rp, geometry)
