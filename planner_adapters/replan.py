"""Replanning on a changing map: D* Lite on the SRE lattice, reusing the previous search.

A robot that replans on every map update keeps one :class:`Replanner` per goal. The first
:meth:`Replanner.plan` is a full search; after :meth:`Replanner.update` with the next map
(an :class:`sre.Analysis`, a decoded answer, a terrain map: anything :func:`plan` reads),
the next :meth:`~Replanner.plan` repairs the previous search instead of starting again: only
the states whose cost-to-goal the change can alter are expanded again. The result is the
same optimum as a fresh :func:`planner_adapters.plan` (A*) on the new map, on the same
lattice and cost model (:mod:`planner_adapters.astar`, :class:`~planner_adapters.CostModel`).

How
---
D* Lite (Koenig & Likhachev, "D* Lite", AAAI 2002) searches backwards from the goal, so
its values (the cost from each state to the goal) stay valid when the robot moves; the
start only shapes the heuristic, which is A*'s (:func:`planner_adapters.astar.relaxed_heuristic`,
the exact cost on the grid relaxed over headings) taken from the start, recomputed for
each plan (a few ms) together with the queued keys, in place of D* Lite's ``k_m``. A
start that several modes can stand on is one virtual state joined to each at cost 0. A
map update compares the new ``feasible/<m>`` and ``cost/<m>`` with the old (one numba
pass): every state on a changed cell or next to one (a diagonal move depends on the two
cells it passes between) has its one-step look-ahead recomputed and is requeued. D* Lite
needs moves of positive cost, so a free turn or switch (``turn_cost`` or ``switch_cost``
0) costs the search a few ulps of the largest cost (``Plan.cost`` is still the model's
cost of the path, within about 1e-10 of the optimum per free move on it). The kernels
are in :mod:`planner_adapters._dstar_kernels`.

When the window rolls
---------------------
A terrain map that follows the robot moves its origin by whole cells. The update then
re-anchors the search: new cell ``(i, j)`` is old cell ``(i + di, j + dj)``; the values
move with their cells, cells that left the window are dropped, cells that entered it are
new (unknown to the search), and the cells on the border that the old window extended
beyond are requeued (their moves out of the window are gone). The goal is a fixed pose
in the grid's frame.

When it starts afresh
---------------------
The next plan starts afresh (``MapChange.reused`` is False, with the reason) when the
frame, resolution, shape or yaw bins change (every map must have the replanner's modes),
when the origin moves by a fraction of a cell or by the whole window, when the goal's
cell leaves the grid (plans then fail with ``"invalid_goal"`` until it is back) or the
set of modes feasible on the goal changes, and when more than ``refresh_fraction`` of the
cells changed or neighbour a change (a fresh search is then cheaper than the repair).
After such a large change the next plan is a plain A* (:func:`planner_adapters.plan`,
``stats["search"] == "astar"``), cheaper than building D* Lite's search, and no search is
kept; the first update after it that changes less builds one again (``"dstar_lite
fresh"``), which the next repairs. So a map that changes everywhere on every update costs
about what ``plan`` costs. On the 20 x 20 m lattice of issue 14, a repair after a local
change costs about 10 ms, as much as a fresh A* give or take 2 ms (BENCHMARKS.md,
"Planning"): the search is the small part there.

Examples
--------
A 3 x 8 corridor at 1 m; a post appears in the middle row, then the window rolls one cell:

>>> import numpy as np
>>> grid = {"frame": "map", "resolution": 1.0, "origin": [0.0, 0.0], "shape": [3, 8], "yaw_bins": 1}
>>> free = {"feasible/walk": np.ones((1, 3, 8), np.uint8), "cost/walk": np.zeros((3, 8), np.float32)}
>>> rp = Replanner({"grid": grid, "layers": free}, goal=(7.5, 1.5, 0.0), cost_weight=0.0,
...                refresh_fraction=1.0)                     # a tiny map: repair whatever changes
>>> rp.plan((0.5, 1.5, 0.0)).cost
7.0
>>> post = {**free, "feasible/walk": free["feasible/walk"].copy()}
>>> post["feasible/walk"][0, 1, 3] = 0
>>> rp.update({"grid": grid, "layers": post})
MapChange(reused=True, reason='', shift_cells=(0, 0), changed_cells=1, touched_states=9)
>>> p = rp.plan((0.5, 1.5, 0.0))
>>> round(p.cost, 4), p.stats["reused"]                      # round the post: 5 + 2 sqrt(2)
(7.8284, True)
>>> rolled = {**grid, "origin": [1.0, 0.0]}                   # one cell towards +x
>>> rp.update({"grid": rolled, "layers": free}).shift_cells
(0, 1)
>>> rp.plan((1.5, 1.5, 0.0)).cost
6.0
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from sre.errors import InvalidInputError, InvalidParameterError

from . import _dstar_kernels as _dstar
from .astar import MAX_NODES, _finite_cost, lattice_plan, relaxed_heuristic, solve
from .planning import (DEFAULT_COST_WEIGHT, DEFAULT_LENGTH_WEIGHT, DEFAULT_SWITCH_COST, DEFAULT_TURN_COST, CostModel,
                       Plan, PlanningGrid, _pose, _problem, read_answer)

__all__ = ["Replanner", "MapChange", "DEFAULT_REFRESH_FRACTION", "PLANNER_NAME"]

DEFAULT_REFRESH_FRACTION = 0.02
"""Fraction of the cells that may change (with their neighbours) before an update starts afresh.

Requeueing a state costs about as much as a fresh search's expansion, and a fresh search
on the 200 x 200 x 16 x 2 lattice costs about as much as requeueing 1-2 % of the cells'
states (BENCHMARKS.md, "Planning")."""
PLANNER_NAME = "dstar_lite"
"""``Plan.planner`` of the replanner's plans."""
_ORIGIN_TOL_CELLS = 1e-6       # an origin shift within this of whole cells is whole cells


@dataclass(frozen=True)
class MapChange:
    """What :meth:`Replanner.update` found.

    Attributes
    ----------
    reused : bool
        True: the next plan repairs the previous search; False: it starts afresh.
    reason : str
        Why not reused ('' when reused).
    shift_cells : (2,) tuple of int
        (di, dj): the origin moved by ``di`` rows (y) and ``dj`` columns (x); new cell (i, j)
        is old cell (i + di, j + dj).
    changed_cells : int
        Cells whose feasibility (any mode, any bin) or cost (any mode) changed, cells that
        entered the window included.
    touched_states : int
        States requeued (on a changed cell, next to one, or on the border the old window
        extended beyond).
    time_s : float
        Wall time of the update [s].
    """

    reused: bool
    reason: str
    shift_cells: tuple[int, int]
    changed_cells: int
    touched_states: int
    time_s: float = field(default=0.0, repr=False)


class Replanner:
    """Plans to one goal on a map that changes, reusing the previous search (module docstring).

    Parameters
    ----------
    answer : sre.Analysis, mapping or object
        The first map: anything :func:`planner_adapters.plan` reads (``grid`` and
        ``layers`` with ``feasible/<m>``, ``cost/<m>``).
    goal : (x, y, yaw)
        Goal pose [m, m, rad] in the grid's frame, inside the grid.
    switch_cost, turn_cost, length_weight, cost_weight : float
        The :class:`~planner_adapters.CostModel`, fixed for the replanner's life.
    goal_mode : str, optional
        Mode at the goal; default any mode feasible there.
    modes : iterable of str, optional
        Modes to plan with (default all in the first map); every later map must have them.
    max_nodes : int
        Largest lattice accepted (the replanner holds about 25 bytes per state, 41 once the
        window has rolled).
    refresh_fraction : float
        In (0, 1]: an update that touches more than this fraction of the cells makes the
        next plan start afresh.

    Raises
    ------
    InvalidInputError
        Malformed answer, a goal outside the grid, an unknown mode.
    InvalidParameterError
        A cost weight out of range, a lattice larger than `max_nodes`, a bad `refresh_fraction`.
    """

    def __init__(self, answer: Any, goal: Sequence[float], *, switch_cost: float = DEFAULT_SWITCH_COST,
                 turn_cost: float = DEFAULT_TURN_COST, length_weight: float = DEFAULT_LENGTH_WEIGHT,
                 cost_weight: float = DEFAULT_COST_WEIGHT, goal_mode: str | None = None,
                 modes: Iterable[str] | None = None, max_nodes: int = MAX_NODES,
                 refresh_fraction: float = DEFAULT_REFRESH_FRACTION) -> None:
        self.model = CostModel(length_weight=length_weight, cost_weight=cost_weight, turn_cost=turn_cost,
                               switch_cost=switch_cost)
        if isinstance(refresh_fraction, bool) or not isinstance(refresh_fraction, (int, float)) \
                or not 0 < refresh_fraction <= 1:
            raise InvalidParameterError(f"`refresh_fraction` must be in (0, 1], got {refresh_fraction!r}",
                                        field="refresh_fraction")
        self.refresh_fraction = float(refresh_fraction)
        self.max_nodes = int(max_nodes)
        self.goal = _pose("goal", goal)
        grid = read_answer(answer, modes)
        if goal_mode is not None:
            grid.mode_index(goal_mode)
        self.goal_mode = goal_mode
        x0, x1, y0, y1 = grid.bounds
        if not (x0 <= self.goal[0] < x1 and y0 <= self.goal[1] < y1):
            raise InvalidInputError(f"`goal` ({self.goal[0]:.3f}, {self.goal[1]:.3f}) lies outside the grid "
                                    f"x in [{x0:.3f}, {x1:.3f}), y in [{y0:.3f}, {y1:.3f})", field="goal")
        self._adopt(grid)
        self._fresh_reason = "first plan"
        self._build = True           # whether a plan without a search to repair builds one (else runs A*)
        self._touched = 0

    # ------------------------------------------------------------------ public API

    @property
    def grid(self) -> PlanningGrid:
        """The current map's layers."""
        return self._grid

    def plan(self, start: Sequence[float], *, start_mode: str | None = None) -> Plan:
        """The optimal plan from `start` to the goal on the current map.

        Parameters
        ----------
        start : (x, y, yaw)
            Pose [m, m, rad] in the grid's frame, inside the grid.
        start_mode : str, optional
            Mode at the start; default any mode feasible there.

        Returns
        -------
        Plan
            As :func:`planner_adapters.plan` (``planner="dstar_lite"``); ``stats``: ``search``
            (``"dstar_lite repair"``, ``"dstar_lite fresh"`` or ``"astar"``), ``reused``
            (whether the previous search was repaired), ``fresh_reason``, ``pops`` (queue pops
            of this search), ``touched`` (states requeued by the updates since the last plan),
            ``heuristic_s``, ``search_s``, ``queue`` (states left queued), ``lattice_cost``.
            ``"invalid_goal"`` also when the goal's cell has left the grid.

        Raises
        ------
        InvalidInputError
            A malformed pose, a start outside the grid, an unknown mode.
        """
        t0 = time.perf_counter()
        grid, model = self._grid, self.model
        reused = self._fresh_reason == ""
        stats: dict[str, Any] = {"states": self._n, "reused": reused, "fresh_reason": self._fresh_reason,
                                 "touched": self._touched}
        if self._goal_at is None:
            _pose("start", start)
            return Plan.failed(PLANNER_NAME, "invalid_goal", grid.frame, time.perf_counter() - t0, stats)
        problem, status = _problem(grid, start, self.goal, model, start_mode, self.goal_mode, None)
        if status is not None:
            return Plan.failed(PLANNER_NAME, status, grid.frame, time.perf_counter() - t0, stats)
        if not reused and not self._build:          # after a large change: A*, no search kept
            p = solve(problem, PLANNER_NAME, None, {"max_nodes": self.max_nodes})
            stats.update(p.stats, search="astar")
            self._touched = 0
            return Plan(p.solved, p.waypoints, p.modes, p.cost, PLANNER_NAME, p.status, p.frame,
                        time.perf_counter() - t0, stats)
        stats["search"] = "dstar_lite repair" if reused else "dstar_lite fresh"
        if not reused:
            self._reset()
        (si,), (sj,) = grid.cells([problem.start[:2]])
        sk = int(grid.bins(problem.start[2]))
        gk, gi, gj = self._goal_at
        hxy = relaxed_heuristic(grid, model, (int(si), int(sj)), problem.start_modes)
        stats["heuristic_s"] = time.perf_counter() - t0
        if not np.isfinite(hxy[self._goal_modes, gi, gj]).any():
            return Plan.failed(PLANNER_NAME, "no_path", grid.frame, time.perf_counter() - t0, stats)
        self._hxy = hxy
        self._at = np.array([sk, si, sj, gk, gi, gj], dtype=np.int64)
        self._start_modes = np.zeros(len(grid.modes), dtype=bool)
        self._start_modes[list(problem.start_modes)] = True
        t1 = time.perf_counter()
        self._g[self._n] = math.inf                          # the virtual start, joined to the new start states
        self._touch(np.array([self._n], dtype=np.int64))
        _dstar.rekey(self._F, self._hxy, self._wts, self._at, self._g, self._rhs, self._pos, self._hk1, self._hk2,
                     self._hv, self._hn)
        self._hk1, self._hk2, self._hv, pops = _dstar.compute(
            self._F, self._cost, self._hxy, self._wts, self._at, self._start_modes, self._goal_modes, self._g,
            self._rhs, self._pos, self._hk1, self._hk2, self._hv, self._hn)
        self._fresh_reason, self._touched = "", 0
        stats.update(pops=int(pops), queue=int(self._hn[0]))
        if not math.isfinite(self._rhs[self._n]):
            stats["search_s"] = time.perf_counter() - t1
            return Plan.failed(PLANNER_NAME, "no_path", grid.frame, time.perf_counter() - t0, stats)
        path, cost = _dstar.extract_path(self._F, self._cost, self._wts, self._at, self._start_modes,
                                         self._goal_modes, self._g)
        stats["search_s"] = time.perf_counter() - t1
        if not math.isfinite(cost):
            raise RuntimeError("D* Lite: the path down the cost-to-goal values broke off (a bug; please report)")
        return lattice_plan(problem, PLANNER_NAME, np.unravel_index(path, self._F.shape), stats, t0)

    def update(self, answer: Any) -> MapChange:
        """Take the next map; the next :meth:`plan` repairs the search where it can (module docstring).

        Parameters
        ----------
        answer : sre.Analysis, mapping or object
            The new map, with the replanner's modes.

        Returns
        -------
        MapChange

        Raises
        ------
        InvalidInputError
            Malformed answer, or one without the replanner's modes.
        """
        t0 = time.perf_counter()
        old = self._grid
        new = read_answer(answer, old.modes)
        shift = (0, 0)

        def fresh(reason: str, changed: int = 0, build: bool = True) -> MapChange:
            self._fresh_reason = self._fresh_reason or reason
            self._build = build
            self._adopt(new)
            return MapChange(False, self._fresh_reason, shift, changed, 0, time.perf_counter() - t0)

        reason = _geometry_change(old, new)
        if reason:
            return fresh(reason)
        fy, fx = ((new.origin[1] - old.origin[1]) / old.resolution, (new.origin[0] - old.origin[0]) / old.resolution)
        if abs(fy - round(fy)) > _ORIGIN_TOL_CELLS or abs(fx - round(fx)) > _ORIGIN_TOL_CELLS:
            return fresh(f"the origin moved by a fraction of a cell ({fy:.3f}, {fx:.3f} cells)")
        shift = (int(round(fy)), int(round(fx)))
        R, C = old.shape
        if abs(shift[0]) >= R or abs(shift[1]) >= C:
            return fresh(f"the origin moved by the whole window ({shift[0]}, {shift[1]} cells)")
        goal_at, goal_modes = _goal_states(new, self.goal, self.goal_mode)
        if goal_at is None:
            return fresh("the goal is outside the grid")
        if self._goal_at is not None and goal_at[1:] != (self._goal_at[1] - shift[0], self._goal_at[2] - shift[1]):
            return fresh("the goal's cell is not where the shift puts it")
        if not np.array_equal(goal_modes, self._goal_modes):
            return fresh("the modes feasible on the goal changed")
        F_new = np.ascontiguousarray(new.feasible)
        cost_new = _finite_cost(new)
        changed = _dstar.changed_cells(self._F, self._cost, F_new, cost_new, shift[0], shift[1])
        n_changed = int(changed.sum())
        touched = _dilate(changed)
        # the border the old window extended beyond: its moves out of the window are gone
        if shift[0] > 0:
            touched[0, :] = True
        elif shift[0] < 0:
            touched[-1, :] = True
        if shift[1] > 0:
            touched[:, 0] = True
        elif shift[1] < 0:
            touched[:, -1] = True
        cells = np.flatnonzero(touched)
        large = cells.size > self.refresh_fraction * R * C
        if self._fresh_reason:                      # no search to repair: build one after a small change
            return fresh(self._fresh_reason, n_changed, build=not large)
        if large:
            return fresh(f"{cells.size / (R * C):.0%} of the cells changed or neighbour a change "
                         f"(> refresh_fraction {self.refresh_fraction:g})", n_changed, build=False)
        if shift != (0, 0):
            self._shift_search(shift)
        self._adopt(new, F_new, cost_new)
        M, K = F_new.shape[:2]
        nodes = (np.arange(M * K, dtype=np.int64)[:, None] * (R * C) + cells[None, :]).ravel()
        self._touch(nodes)
        self._touched += nodes.size
        return MapChange(True, "", shift, n_changed, int(nodes.size), time.perf_counter() - t0)

    # ------------------------------------------------------------------ internals

    def _adopt(self, grid: PlanningGrid, F: NDArray[np.bool_] | None = None,
               cost: NDArray[np.float64] | None = None) -> None:
        """Make `grid` the current map (without touching the search)."""
        M, K, R, C = grid.feasible.shape
        n = M * K * R * C
        if n > self.max_nodes:
            raise InvalidParameterError(f"the lattice has {n} states (> max_nodes={self.max_nodes})",
                                        field="max_nodes")
        self._grid = grid
        self._F = np.ascontiguousarray(grid.feasible) if F is None else F
        self._cost = _finite_cost(grid) if cost is None else cost
        self._n = n
        floor = _zero_cost_floor(self.model, grid)
        self._wts = np.array([self.model.length_weight, self.model.cost_weight, grid.resolution,
                              max(self.model.turn_cost, floor), max(self.model.switch_cost, floor)])
        self._goal_at, self._goal_modes = _goal_states(grid, self.goal, self.goal_mode)
        if self._goal_at is None:
            self._fresh_reason = self._fresh_reason or "the goal is outside the grid"
        elif getattr(self, "_at", None) is not None:
            self._at[3:] = self._goal_at              # where the kernels look for the goal states

    def _reset(self) -> None:
        """An empty search: every value unknown, the goal states queued."""
        n = self._n + 1
        if getattr(self, "_g", None) is None or self._g.shape[0] != n:
            self._g, self._rhs = np.empty(n), np.empty(n)
            self._pos = np.empty(n, dtype=np.int32)
            self._hk1, self._hk2, self._hv = np.empty(4096), np.empty(4096), np.empty(4096, dtype=np.int64)
            self._hn = np.zeros(1, dtype=np.int64)
            self._spare: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._g.fill(math.inf)
        self._rhs.fill(math.inf)
        self._pos.fill(-1)
        self._hn[0] = 0
        gk, gi, gj = self._goal_at
        M, K, R, C = self._F.shape
        self._at = np.array([0, 0, 0, gk, gi, gj], dtype=np.int64)
        self._start_modes = np.zeros(M, dtype=bool)
        goals = ((np.flatnonzero(self._goal_modes) * K + gk) * R + gi) * C + gj
        self._touch(goals.astype(np.int64))

    def _touch(self, nodes: NDArray[np.int64]) -> None:
        """Recompute the look-ahead of `nodes` and requeue them (the queue is rekeyed before each search)."""
        self._hk1, self._hk2, self._hv = _dstar.touch(
            nodes, self._F, self._cost, self._g, self._rhs, self._pos, self._hk1, self._hk2, self._hv, self._hn,
            self._wts, self._at, self._start_modes, self._goal_modes)

    def _shift_search(self, shift: tuple[int, int]) -> None:
        """Move the search's values and queue with their cells (new (i, j) = old (i + di, j + dj))."""
        M, K, R, C = self._F.shape
        n = self._n
        if self._spare is None:
            self._spare = (np.empty(n + 1), np.empty(n + 1))
        g2, rhs2 = self._spare
        for src, dst in ((self._g, g2), (self._rhs, rhs2)):
            dst[:n].reshape(M, K, R, C)[...] = _shifted(src[:n].reshape(M, K, R, C), shift, math.inf)
            dst[n] = src[n]
        self._spare = (self._g, self._rhs)
        self._g, self._rhs = g2, rhs2
        q = int(self._hn[0])
        hv = self._hv[:q]
        self._pos[hv] = -1
        virtual = hv == n
        m_k, i, j = np.divmod(hv, R * C)[0], (hv // C) % R - shift[0], hv % C - shift[1]
        keep = virtual | ((i >= 0) & (i < R) & (j >= 0) & (j < C))
        moved = np.where(virtual, n, (m_k * R + i) * C + j)[keep]
        self._hv[:moved.size] = moved
        self._hn[0] = moved.size
        self._pos[moved] = np.arange(moved.size, dtype=np.int32)    # keys and order: rekeyed before the search


def _zero_cost_floor(model: CostModel, grid: PlanningGrid) -> float:
    """The search's cost of a turn or switch that the model makes free [cost units].

    D* Lite needs every move to cost > 0: a cycle of free moves (turning in place when
    ``turn_cost`` is 0, switching when ``switch_cost`` is 0) can keep stale values up by
    resting on each other. 64 ulps of a bound on every cost-to-goal (every state visited
    at the dearest move) raises the value at every step of a path. On the 200 x 200 x 16
    x 2 lattice at 0.1 m with the default weights and a free switch this is 7e-9 per free
    move (1e-10 of a cross-map plan's cost); ``Plan.cost`` is the model's cost of the path.
    """
    M, K, R, C = grid.feasible.shape
    dearest = (model.length_weight + model.cost_weight) * grid.resolution * math.sqrt(2.0) + model.turn_cost + (
        model.switch_cost if model.allows_switching else 0.0)
    return 64.0 * math.ulp(dearest * M * K * R * C)


def _geometry_change(old: PlanningGrid, new: PlanningGrid) -> str:
    """Why the search cannot carry over from `old` to `new` ('' when it can, up to an origin shift)."""
    if new.frame != old.frame:
        return f"the frame changed ({old.frame!r} -> {new.frame!r})"
    if not math.isclose(new.resolution, old.resolution, rel_tol=1e-9):
        return f"the resolution changed ({old.resolution:g} -> {new.resolution:g} m)"
    if new.shape != old.shape or new.yaw_bins != old.yaw_bins:
        return f"the lattice changed (shape {old.shape} -> {new.shape}, yaw bins {old.yaw_bins} -> {new.yaw_bins})"
    return ""


def _goal_states(grid: PlanningGrid, goal: tuple[float, float, float], goal_mode: str | None
                 ) -> tuple[tuple[int, int, int] | None, NDArray[np.bool_]]:
    """(bin, row, col) of the goal (None outside the grid) and the modes that stand there."""
    (gi,), (gj,) = grid.cells([goal[:2]])
    modes = np.zeros(len(grid.modes), dtype=bool)
    if gi < 0:
        return None, modes
    allowed = [grid.mode_index(goal_mode)] if goal_mode is not None else range(len(grid.modes))
    for m in allowed:
        modes[m] = bool(grid.feasible_at([goal[:2]], goal[2], m)[0])
    return (int(grid.bins(goal[2])), int(gi), int(gj)), modes


def _shifted(a: NDArray[Any], shift: tuple[int, int], fill: Any) -> NDArray[Any]:
    """`a` (..., R, C) re-indexed so that out[..., i, j] = a[..., i + di, j + dj]; `fill` outside."""
    di, dj = shift
    R, C = a.shape[-2:]
    out = np.full(a.shape, fill, dtype=a.dtype)
    out[..., max(0, -di):R - max(0, di), max(0, -dj):C - max(0, dj)] = \
        a[..., max(0, di):R - max(0, -di), max(0, dj):C - max(0, -dj)]
    return out


def _dilate(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """`mask` (R, C) grown by one cell in the 8 directions."""
    p = np.pad(mask, 1)
    R, C = mask.shape
    out = np.zeros_like(mask)
    for di in range(3):
        for dj in range(3):
            out |= p[di:di + R, dj:dj + C]
    return out
