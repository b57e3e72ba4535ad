"""Which cells the rays of one scan pass under (one numba pass over the rays).

Each ray runs from the sensor origin towards its return and stops ``end_margin`` [m] short
of it (noise at the hit must not clear the hit's own cell). Its 2-D trace is walked cell by
cell over the grid (Amanatides & Woo's traversal [1]_); in each cell the ray spans the
heights ``[z_lo, z_hi]`` between its entry and its exit, and the cell is flagged **below**
when ``z_lo < below_z[cell]``: the ray passed under the cell's fused surface, so that surface
is not there any more (a box taken away, a person gone). Cells with ``below_z = -inf`` are
not tested. The flags are ORs over rays, so they do not depend on the order of the rays.

The walk's crossing times are affine in the cell index (the ray leaves column ``j`` at
``t = a + j b``, ``a`` and ``b`` fixed per ray), computed at every step rather than accumulated,
so that a cell's times are the same however the walk got there. The fast path
(``implementation="fast"``) looks at blocks of :data:`BLOCK` x :data:`BLOCK` cells first: a block
whose highest ``below_z`` is not above the ray's lowest height inside it holds no cell the ray
could flag, and the ray jumps to the cell where the cell walk would leave the block (the next
crossing in time order, ties to y as in the cell walk, after the rows or columns it crosses on
the way, found by the walk's own comparisons). Floors, cells never seen
(``-inf``) and anything lower than the ray are jumped over: the same flags as walking every cell
(``implementation="reference"``; tested on random grids and rays, grid-aligned ones included).
Measured 2026-12-24 on the map benchmark's updates (28.8k rays over a 20 m map at 0.1 m, one
thread, the two alternated): 4.2 ms against 6.5 ms for the cell walk before it (accumulated
times) and 7.0 ms for the reference.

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

import itertools
import math
import threading
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .._numba import kernel

__all__ = ["BLOCK", "RAYS_PER_CHUNK", "RayWork", "rays_below"]

#: Edge of the fast path's blocks [cells] (a power of two).
BLOCK = 8
_SHIFT = BLOCK.bit_length() - 1
#: Rays per chunk of :class:`RayWork` (a few hundred microseconds of work).
RAYS_PER_CHUNK = 2048


@kernel(cache=True, inline="always")
def _crossing(step, o, r, p0, d):
    """(a, b): the t at which a ray p0 + t d leaves cell k of an axis whose cells start at ``o`` (edge ``r``)
    is ``a + k b``, stepping ``step`` (+1 or -1; 0: never, a = inf, b = 0)."""
    if step > 0:
        return ((o + r) - p0) / d, r / d
    if step < 0:
        return (o - p0) / d, r / d
    return math.inf, 0.0


@kernel(cache=True, inline="always")
def _clip(x0, y0, dx, dy, gx0, gy0, gx1, gy1):
    """The ray's t range [t0, t1] within [0, 1] over the grid rectangle (Liang-Barsky); t0 >= t1: misses."""
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, x0 - gx0), (dx, gx1 - x0), (-dy, y0 - gy0), (dy, gy1 - y0)):
        if p == 0.0:
            if q < 0.0:
                return 1.0, 0.0
        else:
            u = q / p
            if p < 0.0:
                if u > t0:
                    t0 = u
            else:
                if u < t1:
                    t1 = u
    return t0, t1


@kernel(cache=True, inline="always")
def _start(x0, y0, dx, dy, t0, ox, oy, r, rows, cols):
    """The cell (i, j) where the clipped ray starts (clamped onto the grid) and the steps (si, sj)."""
    j = int(math.floor(((x0 + t0 * dx) - ox) / r))
    i = int(math.floor(((y0 + t0 * dy) - oy) / r))
    j = min(max(j, 0), cols - 1)
    i = min(max(i, 0), rows - 1)
    sj = 1 if dx > 0.0 else (-1 if dx < 0.0 else 0)
    si = 1 if dy > 0.0 else (-1 if dy < 0.0 else 0)
    return i, j, si, sj


@kernel(cache=True, inline="always")
def _ray(px, py, pz, x0, y0, z0, end_margin, ox, oy, r, rows, cols):
    """The ray from (x0, y0, z0) to the return (px, py, pz), cut ``end_margin`` short and clipped to the grid:
    (ok, dz, t0, t1, i, j, si, sj, ax, bx, ay, by): its height change, its t range, the cell it starts in and
    its steps, and the crossing times of its columns (``ax + j bx``) and rows; ok False: no cell to walk."""
    dx = px - x0
    dy = py - y0
    dz = pz - z0
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not length > end_margin:
        return False, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0
    s = (length - end_margin) / length
    dx *= s
    dy *= s
    dz *= s
    t0, t1 = _clip(x0, y0, dx, dy, ox, oy, ox + cols * r, oy + rows * r)
    if t0 >= t1:
        return False, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0
    i, j, si, sj = _start(x0, y0, dx, dy, t0, ox, oy, r, rows, cols)
    ax, bx = _crossing(sj, ox, r, x0, dx)
    ay, by = _crossing(si, oy, r, y0, dy)
    return True, dz, t0, t1, i, j, si, sj, ax, bx, ay, by


def _rays_cells_py(origin, points, ox, oy, r, rows, cols, below_z, end_margin,
                   below):  # pragma: no cover - compiled by numba
    """The reference: every ray walked cell by cell.

    The cell step is written out here and in the fast path's loop rather than called: an inlined
    helper taking the two arrays made the walk 2.1x slower (numba counted the arrays' references at
    every call; measured 2026-12-24)."""
    x0, y0, z0 = origin[0], origin[1], origin[2]
    for k in range(points.shape[0]):
        ok, dz, t0, t1, i, j, si, sj, ax, bx, ay, by = _ray(points[k, 0], points[k, 1], points[k, 2], x0, y0, z0,
                                                            end_margin, ox, oy, r, rows, cols)
        if not ok:
            continue
        tx = ax + j * bx
        ty = ay + i * by
        t = t0
        while True:
            t_exit = min(tx, ty, t1)
            c = i * cols + j
            if min(z0 + t * dz, z0 + t_exit * dz) < below_z[c]:
                below[c] = 1
            if t_exit >= t1:
                break
            if tx < ty:
                t = tx
                j += sj
                tx = ax + j * bx
            else:
                t = ty
                i += si
                ty = ay + i * by
            if j < 0 or j >= cols or i < 0 or i >= rows:
                break


def _block_tops_py(below_z, rows, cols):  # pragma: no cover - compiled by numba
    """The highest ``below_z`` of each :data:`BLOCK` x :data:`BLOCK` block (-inf: none; NaN cells ignored),
    flat by block row, as :func:`_rays_blocks_py` reads them."""
    n_bj = (cols + BLOCK - 1) >> _SHIFT
    top = np.full(((rows + BLOCK - 1) >> _SHIFT) * n_bj, -np.inf)
    for i in range(rows):
        for j in range(cols):
            b = (i >> _SHIFT) * n_bj + (j >> _SHIFT)
            v = below_z[i * cols + j]
            if v > top[b]:
                top[b] = v
    return top


def _rays_blocks_py(origin, points, ox, oy, r, rows, cols, below_z, end_margin, below,
                    top):  # pragma: no cover - compiled by numba
    """The fast path: blocks without a surface above the ray (``top``: :func:`_block_tops_py`) are jumped
    (module docstring)."""
    n_bj = (cols + BLOCK - 1) >> _SHIFT
    x0, y0, z0 = origin[0], origin[1], origin[2]
    for k in range(points.shape[0]):
        ok, dz, t0, t1, i, j, si, sj, ax, bx, ay, by = _ray(points[k, 0], points[k, 1], points[k, 2], x0, y0, z0,
                                                            end_margin, ox, oy, r, rows, cols)
        if not ok:
            continue
        tx = ax + j * bx
        ty = ay + i * by
        t = t0
        block = -1
        while True:
            b = (i >> _SHIFT) * n_bj + (j >> _SHIFT)
            if b != block:                    # a new block: can the ray pass under anything in it?
                block = b
                jl = j if sj == 0 else (min(j | (BLOCK - 1), cols - 1) if sj > 0 else j & ~(BLOCK - 1))
                il = i if si == 0 else (min(i | (BLOCK - 1), rows - 1) if si > 0 else i & ~(BLOCK - 1))
                txl = ax + jl * bx
                tyl = ay + il * by
                # Every t the cell walk evaluates in this block lies in [lo, hi]; z is monotone in t.
                lo = min(t, tx, ty, t1)
                hi = max(t, min(txl, tyl, t1))
                if not min(z0 + lo * dz, z0 + hi * dz) < top[b]:
                    if min(txl, tyl) >= t1:
                        break
                    if txl < tyl:             # leaves through its x side: the rows crossed before that
                        t = txl
                        while ty <= txl:      # (ty = inf when the ray does not step in y)
                            i += si
                            ty = ay + i * by
                        j = jl + sj
                        tx = ax + j * bx
                    else:                     # through its y side (ties to y, as the cell walk)
                        t = tyl
                        while tx < tyl:
                            j += sj
                            tx = ax + j * bx
                        i = il + si
                        ty = ay + i * by
                    if j < 0 or j >= cols or i < 0 or i >= rows:
                        break
                    continue
            t_exit = min(tx, ty, t1)
            c = i * cols + j
            if min(z0 + t * dz, z0 + t_exit * dz) < below_z[c]:
                below[c] = 1
            if t_exit >= t1:
                break
            if tx < ty:
                t = tx
                j += sj
                tx = ax + j * bx
            else:
                t = ty
                i += si
                ty = ay + i * by
            if j < 0 or j >= cols or i < 0 or i >= rows:
                break


_KERNELS = {"fast": kernel(cache=True, nogil=True, error_model="numpy")(_rays_blocks_py),
            "reference": kernel(cache=True, nogil=True, error_model="numpy")(_rays_cells_py)}
_block_tops = kernel(cache=True, nogil=True)(_block_tops_py)


class RayWork:
    """The rays of :func:`rays_below` in chunks that any number of threads take in turn.

    Each call of :meth:`work` (on its own thread) takes chunks until none is left, flagging its
    own array; :meth:`result`, after every :meth:`work` call has returned, ORs them (the same
    flags however the chunks were shared). A thread that has something else to do first (the map's
    lines of sight) joins in when it is done, so the rays are shared in proportion to the time
    each thread has. Arguments as :func:`rays_below`.
    """

    def __init__(self, origin: NDArray[np.float64], points: NDArray[np.float64], grid_origin: tuple[float, float],
                 resolution: float, shape: tuple[int, int], below_z: NDArray[np.float64], end_margin: float,
                 implementation: Literal["fast", "reference"] = "fast") -> None:
        if implementation not in _KERNELS:
            raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
        self._run = _KERNELS[implementation]
        rows, cols = int(shape[0]), int(shape[1])
        self._cells = rows * cols
        self._points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        self._args = (float(grid_origin[0]), float(grid_origin[1]), float(resolution), rows, cols,
                      np.ascontiguousarray(below_z, dtype=np.float64), float(end_margin))
        self._origin = np.ascontiguousarray(origin, dtype=np.float64)
        # the blocks' tops once for every chunk (the fast walk's last argument)
        self._extra = (_block_tops(self._args[5], rows, cols),) if implementation == "fast" else ()
        n = self._points.shape[0]
        self._cut = np.linspace(0, n, max(1, -(-n // RAYS_PER_CHUNK)) + 1).astype(np.int64)
        self._next = itertools.count()    # next() is atomic under the GIL: each chunk goes to one thread
        self._flags: list[NDArray[np.uint8]] = []

    def work(self) -> None:
        """Flag the cells of chunks until none is left (call it on each thread that helps)."""
        flags = np.zeros(self._cells, dtype=np.uint8)
        pts, cut = self._points, self._cut
        while True:
            k = next(self._next)
            if k + 1 >= cut.shape[0]:
                break
            if cut[k + 1] > cut[k]:
                self._run(self._origin, pts[cut[k]:cut[k + 1]], *self._args, flags, *self._extra)
        self._flags.append(flags)

    def result(self) -> NDArray[np.bool_]:
        """The (rows * cols,) flags of every ray (after every :meth:`work` has returned)."""
        if not self._flags:
            self.work()
        out = self._flags[0]
        for flags in self._flags[1:]:
            out |= flags
        return out.view(np.bool_)


def rays_below(origin: NDArray[np.float64], points: NDArray[np.float64], grid_origin: tuple[float, float],
               resolution: float, shape: tuple[int, int], below_z: NDArray[np.float64],
               end_margin: float, implementation: Literal["fast", "reference"] = "fast",
               threads: int = 1) -> NDArray[np.bool_]:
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
    implementation : {'fast', 'reference'}
        'fast': blocks above the rays jumped; 'reference': every cell walked. The same flags.
    threads : int
        Threads that share the rays (:class:`RayWork`; the same flags), at most one per
        :data:`RAYS_PER_CHUNK` rays.

    Returns
    -------
    (rows * cols,) ndarray of bool
    """
    job = RayWork(origin, points, grid_origin, resolution, shape, below_z, end_margin, implementation)
    helpers = [threading.Thread(target=job.work, name="sre-rays")
               for _ in range(min(int(threads), len(job._cut) - 1) - 1)]
    for h in helpers:
        h.start()
    job.work()
    for h in helpers:
        h.join()
    return job.result()
