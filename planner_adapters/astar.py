"""A* on the SRE lattice: states (x, y, yaw bin, mode), optimal under :class:`~planner_adapters.planning.CostModel`.

The lattice
-----------
A state is ``(m, k, i, j)``: mode ``m`` standing on cell (i, j) facing yaw bin ``k``; it
exists when ``feasible/<m>[k, i, j] == 1`` (and ``cost/<m>`` is known). Moves:

- **translate** to one of the 8 neighbours in the same mode and bin (the robot side-steps;
  the heading only shapes the footprint). A diagonal move also needs both cells it cuts
  between to be feasible (no corner cutting). Cost ``length_weight*d + cost_weight*d*(c_u
  + c_v)/2`` with ``d = r`` or ``r*sqrt(2)`` [m];
- **turn** in place to the next or previous yaw bin (cyclic), both bins feasible: ``turn_cost``;
- **switch** in place to another mode, same bin, both modes feasible: ``switch_cost``
  (no switch edges when it is infinite).

This is the segment cost of :mod:`planner_adapters.planning` evaluated on these moves, so
OMPL's objective scores an A* path at the same cost.

The search (``implementation="fast"``, the default)
-------------------------------------------------
A* with a binary heap in one numba kernel (:mod:`planner_adapters._lattice_kernels`) that
generates the moves of a state when it expands it: nothing is built per lattice state, and
the kernel touches only the states it reaches (a few hundred to a few thousand of the
1.28 M of a 200 x 200 x 16 x 2 lattice). Ties on ``g + h`` go to the larger ``g``. The
heuristic (:func:`relaxed_heuristic`) is ``h = h_m(i, j) + turn_cost * bins(k)``: ``h_m``
the exact cost to the goal on the grid relaxed over headings only, nodes (mode, cell),
translations in a mode and switches between modes at ``switch_cost`` (one Dijkstra run
with a bucket queue, a few ms), ``bins`` the yaw bins left to turn. Each move lowers it by
at most its cost, so it is consistent (hence admissible): A* settles each state once and
stops at the first goal state it settles, with the optimum. Counting the switches keeps
it tight where the modes' costs differ (crawling cheaper here, walking there): relaxed
over modes too, such a map cost 166k expansions (120 ms) instead of 535.

The reference (``implementation="reference"``)
---------------------------------------------
The lattice is built as a ``scipy.sparse`` CSR matrix with vectorised numpy (no Python
loop over cells), and searched with ``scipy.sparse.csgraph.dijkstra`` (C code). A* is
Dijkstra on reduced costs ``w'(u, v) = w(u, v) - h(u) + h(v)`` for a consistent potential
``h`` (Johnson's reweighting): ``w' >= 0``, every path from s to t changes cost by the
constant ``h(t) - h(s)``, so the shortest paths are the same, and a Dijkstra run with
``limit=L`` settles exactly the states with ``g + h <= h(s) + L``, which is the set A*
expands. ``L`` grows by a factor of 4 until a goal state is settled (then it is optimal:
every goal state has ``h = 0``) or no edge leaves the settled set (then no path exists).
Its heuristic (:func:`heuristic`) relaxes over modes as well as headings (``h_xy``). It
takes 0.6-1.1 s on the 200 x 200 x 16 x 2 lattice (building 10 M edges), the fast path
5-10 ms (BENCHMARKS.md); the tests prove both optimal against an independent loop-built
lattice searched by ``scipy.sparse.csgraph.shortest_path``.

States either heuristic proves cut off from the goal (``h = inf``) are left out.

>>> import numpy as np
>>> from planner_adapters.planning import CostModel, read_answer
>>> grid = {"frame": "map", "resolution": 0.5, "origin": [0.0, 0.0], "shape": [3, 3], "yaw_bins": 4}
>>> feas = np.ones((4, 3, 3), np.uint8); feas[:, 1, 1] = 0          # a post in the middle
>>> g = read_answer({"grid": grid, "layers": {"feasible/walk": feas, "cost/walk": np.zeros((3, 3))}})
>>> graph = build_graph(g, CostModel())
>>> graph.shape, graph.matrix.nnz     # 8 cells x 4 bins x (2 side-steps + 2 turns)
((1, 4, 3, 3), 128)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import breadth_first_order, dijkstra

from sre.errors import InvalidParameterError

from . import _lattice_kernels as _kernels
from .planning import CostModel, Plan, PlanningGrid, _Problem, path_cost, wrap_angle

__all__ = ["StateGraph", "SearchResult", "build_graph", "relaxed_layers", "heuristic", "relaxed_heuristic", "search",
           "lattice_path_cost", "lattice_plan", "solve", "MAX_NODES", "MOVES", "IMPLEMENTATIONS"]

MAX_NODES = 20_000_000
"""Largest lattice (modes x yaw bins x rows x cols) A* builds; beyond, coarsen the grid."""
MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))
"""The 8 translations (di, dj): row = y, column = x."""
_LIMIT_GROWTH = 4.0
_FIRST_LIMIT_FRACTION = 0.1   # first round's limit, in units of the largest reduced edge weight
_MAX_ROUNDS = 12              # then one unlimited Dijkstra run
_NO_PRED = -9999          # scipy's "no predecessor"
IMPLEMENTATIONS = ("fast", "reference")
"""Values of the ``implementation`` option: the numba search (default) or the csgraph one."""
_STATUS = {_kernels.SOLVED: "solved", _kernels.NO_PATH: "no_path", _kernels.TIMEOUT: "timeout"}


@dataclass(frozen=True, eq=False)
class StateGraph:
    """The lattice of a grid under a cost model.

    Attributes
    ----------
    matrix : scipy.sparse.csr_matrix, (N, N)
        Edge weights (the move costs); explicit zeros are edges.
    shape : (M, K, rows, cols)
        State ``(m, k, i, j)`` is node ``((m*K + k)*rows + i)*cols + j``.
    """

    matrix: sp.csr_matrix
    shape: tuple[int, int, int, int]

    def node(self, m: Any, k: Any, i: Any, j: Any) -> Any:
        """Node index of state(s) (m, k, i, j)."""
        return np.ravel_multi_index((m, k, i, j), self.shape)

    def state(self, node: Any) -> tuple[NDArray[np.intp], ...]:
        """(m, k, i, j) of node(s)."""
        return np.unravel_index(node, self.shape)


def build_graph(grid: PlanningGrid, model: CostModel, potential: NDArray[np.float64] | None = None) -> StateGraph:
    """The lattice of the module docstring as a sparse matrix, built without loops over cells.

    Parameters
    ----------
    grid : PlanningGrid
    model : CostModel
    potential : (K, rows, cols) ndarray of float, optional
        A consistent potential ``h`` (:func:`heuristic`): the weights are then the reduced
        costs ``w - h(u) + h(v)``, and states with ``h = inf`` (that cannot reach the goal)
        are left out. None = the move costs.

    Returns
    -------
    StateGraph

    Raises
    ------
    InvalidParameterError
        If the lattice has more than :data:`MAX_NODES` states.
    """
    F = grid.feasible
    M, K, R, C = F.shape
    n = M * K * R * C
    if n > MAX_NODES:
        raise InvalidParameterError(f"the lattice has {n} states (> {MAX_NODES}); use fewer modes, yaw bins or a "
                                    f"coarser grid", field="grid")
    if potential is not None:
        F = F & np.isfinite(potential)[None]
        h = np.where(np.isfinite(potential), potential, 0.0)
        hp = np.pad(h, ((0, 0), (1, 1), (1, 1)))
    r = grid.resolution
    cost = np.where(np.isfinite(grid.cost), grid.cost, 0.0)
    Fp = np.pad(F, ((0, 0), (0, 0), (1, 1), (1, 1)))
    cp = np.pad(cost, ((0, 0), (1, 1), (1, 1)))
    # One slot per move: (valid (M, K, R, C), target offset per (m, k) or scalar, weight array or scalar).
    slots: list[tuple[NDArray[np.bool_], Any, Any]] = []
    for di, dj in MOVES:
        rs, cs = slice(1 + di, 1 + di + R), slice(1 + dj, 1 + dj + C)
        v = F & Fp[:, :, rs, cs]
        if di and dj:
            v &= Fp[:, :, rs, 1:1 + C] & Fp[:, :, 1:1 + R, cs]
        d = r * math.hypot(di, dj)
        w = (model.length_weight * d + (0.5 * model.cost_weight * d) * (cost + cp[:, rs, cs]))[:, None]
        if potential is not None:
            w = w + (hp[:, rs, cs] - h)[None]
        slots.append((v, di * C + dj, np.broadcast_to(w, (M, K, R, C))))
    kk = np.arange(K)
    for s in ((1, -1) if K > 2 else ((1,) if K == 2 else ())):
        dk = (np.mod(kk + s, K) - kk) * (R * C)
        w = model.turn_cost if potential is None else np.broadcast_to(
            (model.turn_cost + np.roll(h, -s, axis=0) - h)[None], (M, K, R, C))
        slots.append((F & np.roll(F, -s, axis=1), np.broadcast_to(dk[None, :], (M, K)), w))
    if model.allows_switching:
        mm = np.arange(M)
        for q in range(1, M):
            dm = (np.mod(mm + q, M) - mm) * (K * R * C)
            slots.append((F & np.roll(F, -q, axis=0), np.broadcast_to(dm[:, None], (M, K)), model.switch_cost))
    # CSR without sorting: count edges per node, then scatter each move's edges into place.
    counts = np.zeros(n, dtype=np.int64)
    for v, _, _ in slots:
        counts += v.ravel()
    indptr = np.concatenate([[0], np.cumsum(counts)])
    itype = np.int32 if max(n, int(indptr[-1])) < 2**31 - 1 else np.int64
    indices = np.empty(int(indptr[-1]), dtype=itype)
    data = np.empty(int(indptr[-1]), dtype=np.float64)
    fill = indptr[:-1].copy()
    plane = R * C
    for v, offset, w in slots:
        u = np.flatnonzero(v.ravel())
        pos = fill[u]
        if np.ndim(offset) == 0:
            indices[pos] = u + offset
        else:
            indices[pos] = u + np.asarray(offset).ravel()[u // plane]      # per (m, k) plane
        data[pos] = w if np.ndim(w) == 0 else np.asarray(w).reshape(-1)[u] if w.flags.c_contiguous \
            else np.ascontiguousarray(w).reshape(-1)[u]
        fill[u] += 1
    if potential is not None:
        np.maximum(data, 0.0, out=data)               # rounding below 0 of a consistent h
    matrix = sp.csr_matrix((data, indices, indptr.astype(itype)), shape=(n, n))
    return StateGraph(matrix, (M, K, R, C))


def relaxed_layers(grid: PlanningGrid) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The x-y grid relaxed over modes and headings: ``open`` (rows, cols) bool (some mode stands
    on the cell in some bin) and ``cheapest`` (rows, cols) float64 (the cheapest such mode's
    ``cost/<m>``; NaN where not open)."""
    standing = grid.feasible.any(axis=1)                                  # (M, R, C)
    open_xy = standing.any(axis=0)
    cheapest = np.where(standing, np.where(np.isfinite(grid.cost), grid.cost, np.inf), np.inf).min(axis=0)
    return open_xy, np.where(open_xy, cheapest, np.nan)


def heuristic(grid: PlanningGrid, model: CostModel, goal_cell: tuple[int, int], goal_bin: int) -> NDArray[np.float64]:
    """The consistent potential ``h`` of every (k, i, j), shape (K, rows, cols); inf = cannot reach the goal.

    ``h = h_xy(i, j) + turn_cost * bins(k, goal_bin)``: ``h_xy`` is the exact cost to the goal
    cell on the *relaxed* x-y grid (:func:`relaxed_layers`: a cell is open when some mode
    stands on it in some bin, its cost the cheapest such mode's; 8-connected, no corner
    cutting), found by one Dijkstra run from the goal; ``bins`` counts the yaw bins between
    ``k`` and the goal's. Every lattice move maps to a relaxed move costing no more (or to
    staying put), and a turn changes ``bins`` by one, so ``h`` is consistent. This is the
    reference (``scipy.sparse.csgraph``); the fast path computes ``h_xy`` with
    :func:`relaxed_heuristic`.
    """
    _, K, R, C = grid.feasible.shape
    open_xy, cheapest = relaxed_layers(grid)
    relaxed = PlanningGrid(grid.frame, grid.resolution, grid.origin, grid.shape, 1, ("relaxed",),
                           open_xy[None, None], cheapest[None])
    g2 = build_graph(relaxed, CostModel(model.length_weight, model.cost_weight, 0.0, math.inf))
    h_xy = dijkstra(g2.matrix, directed=True, indices=int(goal_cell[0]) * C + int(goal_cell[1])).reshape(R, C)
    dk = np.abs(np.arange(K) - goal_bin)
    bins = np.minimum(dk, K - dk)
    return h_xy[None] + model.turn_cost * bins[:, None, None]


def relaxed_heuristic(grid: PlanningGrid, model: CostModel, cell: tuple[int, int],
                      modes: Sequence[int] | None = None) -> NDArray[np.float64]:
    """The fast path's ``h_m(i, j)``, (M, rows, cols): the exact cost to (or from: the graph is
    symmetric) `cell` in one of `modes` (default all) on the grid relaxed over headings.

    Nodes are (mode, cell) where the mode stands in some bin, moves the 8-connected
    translations of the lattice (no corner cutting) and the switches (``switch_cost``)
    where both modes stand; a numba Dijkstra run. Every lattice move maps to a relaxed move
    costing no more, so ``h = h_m(i, j) + turn_cost * bins(k, goal_bin)`` is consistent, and
    tighter than :func:`heuristic` where the modes' costs differ (it pays for switching).
    When switching costs less than 1/16 of a level step (``length_weight * resolution``),
    it relaxes over modes too, as :func:`heuristic` (the bucket queue would need too many
    buckets).
    """
    M, _, R, C = grid.feasible.shape
    i, j = int(cell[0]), int(cell[1])
    r, lw, cw = grid.resolution, model.length_weight, model.cost_weight
    if M == 1 or model.switch_cost < lw * r / 16:
        open_xy, cheapest = relaxed_layers(grid)
        h = _kernels.relaxed_costs(open_xy[None], cheapest[None], lw, cw, r, math.inf, np.array([i * C + j]))
        return np.repeat(h, M, axis=0)
    standing = grid.feasible.any(axis=1)
    cheapest = np.where(standing, np.where(np.isfinite(grid.cost), grid.cost, np.nan), np.nan)
    chosen = range(M) if modes is None else modes
    sources = np.array([(m * R + i) * C + j for m in chosen], dtype=np.int64)
    return _kernels.relaxed_costs(standing, cheapest, lw, cw, r, model.switch_cost, sources)


@dataclass(frozen=True)
class SearchResult:
    """Nodes of the best path (source first), and how the search went."""

    nodes: NDArray[np.int64] | None
    status: str
    rounds: int
    settled: int


def search(graph: StateGraph, sources: NDArray[np.int64], targets: NDArray[np.int64],
           deadline: float = math.inf) -> SearchResult:
    """Cheapest path from any source to any target on the graph's weights.

    With reduced weights (``build_graph(..., potential=h)``, ``h = 0`` on every target) this
    is A*: each Dijkstra round with ``limit=L`` settles the states with ``g + h <= h(s) + L``.
    A breadth-first pass first proves whether any target is reachable.

    Parameters
    ----------
    graph : StateGraph
    sources, targets : (S,) and (T,) int arrays of node indices
    deadline : float
        ``time.perf_counter()`` value after which no new round starts.

    Returns
    -------
    SearchResult
        ``status`` is ``"solved"``, ``"no_path"`` or ``"timeout"``.
    """
    G = graph.matrix
    sources = np.unique(np.asarray(sources, dtype=np.int64))
    targets = np.unique(np.asarray(targets, dtype=np.int64))
    reachable = np.zeros(G.shape[0], dtype=bool)
    for s in sources:
        reachable[breadth_first_order(G, int(s), directed=True, return_predecessors=False)] = True
    if not reachable[targets].any():
        return SearchResult(None, "no_path", 0, int(reachable.sum()))
    limit = _FIRST_LIMIT_FRACTION * max(float(G.data.max()) if G.nnz else 1.0, 1e-9)
    for rounds in range(1, _MAX_ROUNDS + 2):
        if rounds > _MAX_ROUNDS:
            limit = math.inf
        dist, pred, _ = dijkstra(G, directed=True, indices=sources, return_predecessors=True, min_only=True,
                                 limit=limit)
        dt = dist[targets]
        if np.isfinite(dt).any():
            path = [int(targets[np.argmin(dt)])]
            while pred[path[-1]] != _NO_PRED:
                path.append(int(pred[path[-1]]))
            return SearchResult(np.asarray(path[::-1], dtype=np.int64), "solved", rounds,
                                int(np.isfinite(dist).sum()))
        if time.perf_counter() > deadline:
            return SearchResult(None, "timeout", rounds, int(np.isfinite(dist).sum()))
        limit *= _LIMIT_GROWTH
    raise AssertionError("unreachable")  # pragma: no cover


def lattice_path_cost(grid: PlanningGrid, model: CostModel, m: NDArray[np.intp], k: NDArray[np.intp],
                      i: NDArray[np.intp], j: NDArray[np.intp]) -> float:
    """Cost of a sequence of lattice states under `model` (the sum of its moves' costs)."""
    moved = (np.diff(i) != 0) | (np.diff(j) != 0)
    d = grid.resolution * np.hypot(np.diff(i), np.diff(j))
    c = grid.cost[m, i, j]
    trans = model.length_weight * d + model.cost_weight * d * 0.5 * (c[:-1] + c[1:])
    dk = np.abs(np.diff(k))
    turns = np.minimum(dk, grid.yaw_bins - dk)
    switches = np.diff(m) != 0
    total = np.where(moved, trans, 0.0).sum() + model.turn_cost * turns.sum()
    if switches.any():
        total += model.switch_cost * switches.sum()
    return float(total)


def solve(problem: _Problem, kind: str, time_limit: float | None, options: Mapping[str, Any]) -> Plan:
    """Run A* on a checked problem (called by :func:`planner_adapters.planning.plan`).

    Options: ``max_nodes`` (int, default :data:`MAX_NODES`); ``implementation``
    (:data:`IMPLEMENTATIONS`, default ``"fast"``: the numba search of the module docstring;
    ``"reference"``: the ``scipy.sparse.csgraph`` one). ``time_limit`` None = no limit (the
    search always ends: the lattice is finite).
    """
    t0 = time.perf_counter()
    unknown = sorted(set(options) - {"max_nodes", "implementation"})
    if unknown:
        raise InvalidParameterError(f"unknown A* option(s): {', '.join(unknown)}; known: max_nodes, implementation",
                                    field="options")
    impl = options.get("implementation", "fast")
    if impl not in IMPLEMENTATIONS:
        raise InvalidParameterError(f"`implementation` must be one of {IMPLEMENTATIONS}, got {impl!r}",
                                    field="options.implementation")
    grid, model = problem.grid, problem.model
    M, K, R, C = grid.feasible.shape
    max_nodes = int(options.get("max_nodes", MAX_NODES))
    if M * K * R * C > max_nodes:
        raise InvalidParameterError(f"the lattice has {M * K * R * C} states (> max_nodes={max_nodes})",
                                    field="options.max_nodes")
    deadline = math.inf if time_limit is None else t0 + time_limit
    (si,), (sj,) = grid.cells([problem.start[:2]])
    (gi,), (gj,) = grid.cells([problem.goal[:2]])
    sk, gk = int(grid.bins(problem.start[2])), int(grid.bins(problem.goal[2]))
    stats: dict[str, Any] = {"states": M * K * R * C, "implementation": impl}
    shape = (M, K, R, C)
    sources = np.atleast_1d(np.ravel_multi_index((list(problem.start_modes), sk, si, sj), shape)).astype(np.int64)
    if impl == "reference":
        h = heuristic(grid, model, (int(gi), int(gj)), gk)
        stats["heuristic_s"] = time.perf_counter() - t0
        if not np.isfinite(h[sk, si, sj]):
            stats["edges"] = 0
            return Plan.failed(kind, "no_path", grid.frame, time.perf_counter() - t0, stats)
        t1 = time.perf_counter()
        graph = build_graph(grid, model, potential=h)
        stats.update(edges=int(graph.matrix.nnz), build_s=time.perf_counter() - t1)
        t2 = time.perf_counter()
        targets = np.atleast_1d(graph.node(list(problem.goal_modes), gk, gi, gj))
        res = search(graph, sources, targets, deadline=deadline)
        stats.update(search_s=time.perf_counter() - t2, rounds=res.rounds, settled=res.settled)
        nodes, status = res.nodes, res.status
    else:
        hmrc = relaxed_heuristic(grid, model, (int(gi), int(gj)), problem.goal_modes)
        stats["heuristic_s"] = time.perf_counter() - t0
        if not np.isfinite(hmrc[list(problem.start_modes), si, sj]).any():
            return Plan.failed(kind, "no_path", grid.frame, time.perf_counter() - t0, stats)
        t2 = time.perf_counter()
        goal_modes = np.zeros(M, dtype=bool)
        goal_modes[list(problem.goal_modes)] = True
        code, path, settled = _kernels.astar(np.ascontiguousarray(grid.feasible), _finite_cost(grid), hmrc, gk,
                                             int(gi), int(gj), goal_modes, sources, model.length_weight,
                                             model.cost_weight, grid.resolution, model.turn_cost, model.switch_cost,
                                             deadline)
        stats.update(search_s=time.perf_counter() - t2, settled=int(settled))
        nodes, status = (path if code == _kernels.SOLVED else None), _STATUS[code]
    if nodes is None:
        return Plan.failed(kind, status, grid.frame, time.perf_counter() - t0, stats)
    return lattice_plan(problem, kind, np.unravel_index(nodes, shape), stats, t0)


def lattice_plan(problem: _Problem, kind: str, states: tuple[NDArray[np.intp], ...], stats: dict[str, Any],
                 t0: float) -> Plan:
    """The :class:`Plan` of a lattice path ``states = (m, k, i, j)`` (start state first).

    Waypoints are the cell centres and bin headings of the states, except that the states
    on the start (goal) cell take the start (goal) x-y, and the first (last) the start
    (goal) heading. ``stats["lattice_cost"]`` is the lattice cost of the states.
    """
    grid, model = problem.grid, problem.model
    m, k, i, j = (np.asarray(a, dtype=np.intp) for a in states)
    (si,), (sj,) = grid.cells([problem.start[:2]])
    (gi,), (gj,) = grid.cells([problem.goal[:2]])
    stats["lattice_cost"] = lattice_path_cost(grid, model, m, k, i, j)
    xy = grid.centres(i, j)
    yaw = grid.bin_yaw(k)
    lead = _run_length(i, j, si, sj)
    tail = _run_length(i[::-1], j[::-1], gi, gj)
    xy[:lead] = problem.start[:2]
    xy[len(xy) - tail:] = problem.goal[:2]
    yaw[0], yaw[-1] = problem.start[2], problem.goal[2]
    waypoints = np.column_stack([xy, wrap_angle(yaw)])
    modes = tuple(grid.modes[q] for q in m)
    cost = path_cost(grid, waypoints, m, model)       # = lattice_cost when start and goal are cell centres
    return Plan(True, waypoints, modes, cost, kind, "solved", grid.frame, time.perf_counter() - t0, stats)


def _finite_cost(grid: PlanningGrid) -> NDArray[np.float64]:
    """``grid.cost`` with NaN (never read: those states are infeasible) as 0, C-contiguous."""
    return np.ascontiguousarray(np.where(np.isfinite(grid.cost), grid.cost, 0.0))


def _run_length(i: NDArray[np.intp], j: NDArray[np.intp], ci: int, cj: int) -> int:
    """How many leading entries of (i, j) are the cell (ci, cj)."""
    off = np.flatnonzero((i != ci) | (j != cj))
    return int(off[0]) if off.size else len(i)
