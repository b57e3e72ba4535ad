"""Planning on SRE layers: one entry point (:func:`plan`), the grid lookups, and the cost model.

A planner reads the answer of one analysed scan (an :class:`sre.Analysis`, the service's
decoded response dict, or :class:`api.client.AnalyzeResult`) and never re-derives a layer:

- ``feasible/<m>`` (yaw_bins, rows, cols) uint8: 1 = mode ``m`` can stand on cell (i, j)
  facing yaw bin k. Everything else (0, unknown, outside the grid) is invalid.
- ``cost/<m>`` (rows, cols) float32 in 0..1 (1 lethal, NaN unknown): the cost rate of mode
  ``m`` on the cell.

Grid convention (``sre.layers``): row ``i`` covers y in ``[oy + i*r, oy + (i+1)*r)``, column
``j`` covers x in ``[ox + j*r, ox + (j+1)*r)``, origin = the outer corner of cell (0, 0); yaw
bin ``k`` of ``n`` is centred on ``2*pi*k/n`` (bin 0 faces +x), ``k = floor(yaw*n/(2*pi) + 1/2) mod n``.

The robot moves omnidirectionally in x-y (a humanoid side-steps); its heading matters
through the footprint, i.e. through the yaw bin of ``feasible/<m>``.

Cost model (one function for every planner, :class:`CostModel`)
-----------------------------------------------------------------
A path is a list of waypoints ``(x, y, yaw, mode)`` joined by straight segments. A segment
from ``(p_a, yaw_a, m_a)`` to ``(p_b, yaw_b, m_b)``, of length ``d = |p_b - p_a|`` [m] and
turn ``dyaw = wrap(yaw_b - yaw_a)`` in ``(-pi, pi]``, costs::

    length_weight * d
    + cost_weight * d * mean(c_{m(t_s)}(p(t_s)), s = 1..n)       # the integral of cost/<m>
    + turn_cost * |dyaw| / (2*pi / yaw_bins)                    # per yaw bin turned
    + switch_cost * [m_a != m_b]

with ``n = 2 * ceil(d / r)`` midpoint samples ``t_s = (s - 1/2) / n`` (spacing <= r/2) and the
mode switching half-way: ``m(t) = m_a`` for ``t < 1/2``, ``m_b`` after. For a move between
the centres of two 8-neighbours (A*'s edges) this is exactly
``length_weight*d + cost_weight*d*(c_u + c_v)/2``; a one-bin turn in place costs
``turn_cost``; a switch in place ``switch_cost`` (``inf`` forbids switching). A segment is
valid when every sample at spacing <= r/2 in x-y and <= half a yaw bin in heading, both
ends included, is feasible in its mode; at a switch (``t = 1/2``) both modes must be.

Examples
--------
A 1 x 3 corridor, one mode, two yaw bins; walking from the first to the last cell:

>>> import numpy as np
>>> grid = {"frame": "map", "resolution": 1.0, "origin": [0.0, 0.0], "shape": [1, 3], "yaw_bins": 2}
>>> layers = {"feasible/walk": np.ones((2, 1, 3), np.uint8),
...           "cost/walk": np.array([[0.0, 0.5, 0.0]], np.float32)}
>>> p = plan({"grid": grid, "layers": layers}, start=(0.5, 0.5, 0.0), goal=(2.5, 0.5, 0.0),
...          cost_weight=2.0)
>>> p.solved, p.cost, p.modes
(True, 3.0, ('walk', 'walk', 'walk'))
>>> p.waypoints[:, 0]
array([0.5, 1.5, 2.5])
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sre.errors import InvalidInputError, InvalidParameterError

__all__ = [
    "CostModel", "Plan", "PlanningGrid", "read_answer", "plan", "path_cost", "path_is_feasible",
    "segment_samples", "segment_cost", "wrap_angle", "PLANNERS", "DEFAULT_TIME_LIMIT_S", "DEFAULT_LENGTH_WEIGHT",
    "DEFAULT_COST_WEIGHT", "DEFAULT_TURN_COST", "DEFAULT_SWITCH_COST", "TWO_PI",
]

TWO_PI = 2.0 * math.pi
DEFAULT_TIME_LIMIT_S = 1.0
"""OMPL's solve time [s] when :func:`plan` gets ``time_limit=None`` (A* then has no limit)."""
DEFAULT_LENGTH_WEIGHT = 1.0
"""Cost per metre travelled."""
DEFAULT_COST_WEIGHT = 4.0
"""Extra cost per metre on a cell of cost 1."""
DEFAULT_TURN_COST = 0.05
"""Cost per yaw bin turned (22.5 deg with 16 bins: 5 cm of level walking)."""
DEFAULT_SWITCH_COST = 1.0
"""Cost of one mode switch (1 m of level walking)."""
PLANNERS = ("astar", "ompl:<name>")
"""Forms of the ``planner`` argument of :func:`plan`; see ``planner_adapters.ompl_adapter.PLANNERS``."""


# --------------------------------------------------------------------------- cost model

@dataclass(frozen=True, slots=True)
class CostModel:
    """Weights of the path cost (module docstring). Costs are in "metres of flat walking".

    Attributes
    ----------
    length_weight : float
        Cost per metre travelled, > 0 (1.0: cost is metres).
    cost_weight : float
        Extra cost per metre on a cell of ``cost/<m>`` = 1, >= 0; 0 = a length-only objective.
        The default 4.0 makes a cell of cost 0.5 three times as expensive as level ground.
    turn_cost : float
        Cost per yaw bin turned (``2*pi/yaw_bins`` rad), >= 0.
    switch_cost : float
        Cost of one mode switch, >= 0; ``math.inf`` forbids switching.

    Examples
    --------
    >>> CostModel(switch_cost=math.inf).allows_switching
    False
    >>> CostModel(cost_weight=-1.0)
    Traceback (most recent call last):
    ...
    sre.errors.InvalidParameterError: `cost_weight` must be a finite number >= 0, got -1.0
    """

    length_weight: float = DEFAULT_LENGTH_WEIGHT
    cost_weight: float = DEFAULT_COST_WEIGHT
    turn_cost: float = DEFAULT_TURN_COST
    switch_cost: float = DEFAULT_SWITCH_COST

    def __post_init__(self) -> None:
        for name in ("length_weight", "cost_weight", "turn_cost", "switch_cost"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise InvalidParameterError(f"`{name}` must be a number, got {v!r}", field=name)
            v = float(v)
            ok = v > 0 if name == "length_weight" else v >= 0
            if not ok or math.isnan(v) or (math.isinf(v) and name != "switch_cost"):
                what = "a finite number > 0" if name == "length_weight" else (
                    "a number >= 0 (inf forbids switching)" if name == "switch_cost" else "a finite number >= 0")
                raise InvalidParameterError(f"`{name}` must be {what}, got {getattr(self, name)!r}", field=name)
            object.__setattr__(self, name, v)

    @property
    def allows_switching(self) -> bool:
        """False when ``switch_cost`` is infinite."""
        return math.isfinite(self.switch_cost)


# --------------------------------------------------------------------------- the grid

@dataclass(frozen=True, eq=False)
class PlanningGrid:
    """The layers a planner reads, checked once, with fast lookups.

    Attributes
    ----------
    frame : str
        Frame of the grid (x, y, yaw are in it).
    resolution : float
        Cell edge r [m].
    origin : (2,) tuple of float
        (x, y) of the outer corner of cell (0, 0) [m].
    shape : (2,) tuple of int
        (rows, cols); row = y, column = x.
    yaw_bins : int
        Number K of yaw bins; bin k is centred on ``2*pi*k/K``.
    modes : tuple of str
        Mode names, in the robot's order.
    feasible : (M, K, rows, cols) ndarray of bool
        ``feasible/<m>`` stacked in ``modes`` order (a feasible cell with an unknown cost is
        made infeasible).
    cost : (M, rows, cols) ndarray of float64
        ``cost/<m>`` stacked; NaN unknown.
    """

    frame: str
    resolution: float
    origin: tuple[float, float]
    shape: tuple[int, int]
    yaw_bins: int
    modes: tuple[str, ...]
    feasible: NDArray[np.bool_] = field(repr=False)
    cost: NDArray[np.float64] = field(repr=False)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid [m]."""
        ox, oy = self.origin
        rows, cols = self.shape
        return ox, ox + cols * self.resolution, oy, oy + rows * self.resolution

    @property
    def bin_width(self) -> float:
        """Width of a yaw bin [rad]."""
        return TWO_PI / self.yaw_bins

    def mode_index(self, name: str) -> int:
        """Index of mode `name` in :attr:`modes` (InvalidInputError if absent)."""
        try:
            return self.modes.index(name)
        except ValueError:
            raise InvalidInputError(f"unknown mode {name!r}; the answer has modes {list(self.modes)}",
                                    field="mode") from None

    def cells(self, xy: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Cells (i, j) of points ``xy`` ((P, 2) [m]); (-1, -1) outside the grid."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        r = self.resolution
        i = np.floor((p[:, 1] - self.origin[1]) / r)
        j = np.floor((p[:, 0] - self.origin[0]) / r)
        rows, cols = self.shape
        inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        i = np.where(inside, i, -1).astype(np.int64)
        j = np.where(inside, j, -1).astype(np.int64)
        return i, j

    def centres(self, i: ArrayLike, j: ArrayLike) -> NDArray[np.float64]:
        """(P, 2) world (x, y) of the centres of cells (i, j) [m]."""
        r = self.resolution
        x = self.origin[0] + (np.asarray(j, dtype=np.float64) + 0.5) * r
        y = self.origin[1] + (np.asarray(i, dtype=np.float64) + 0.5) * r
        return np.column_stack([np.ravel(x), np.ravel(y)])

    def bins(self, yaw: ArrayLike) -> NDArray[np.int64]:
        """Yaw bin of each heading [rad] (any real angle)."""
        k = np.floor(np.asarray(yaw, dtype=np.float64) * (self.yaw_bins / TWO_PI) + 0.5).astype(np.int64)
        return np.mod(k, self.yaw_bins)

    def bin_yaw(self, k: ArrayLike) -> NDArray[np.float64]:
        """Centre heading of bins ``k``, wrapped to (-pi, pi] [rad]."""
        return wrap_angle(np.asarray(k, dtype=np.float64) * self.bin_width)

    def feasible_at(self, xy: ArrayLike, yaw: ArrayLike, mode: ArrayLike) -> NDArray[np.bool_]:
        """Whether mode index ``mode`` can stand at each pose; False outside the grid."""
        i, j = self.cells(xy)
        k = self.bins(np.broadcast_to(yaw, i.shape))
        m = np.broadcast_to(np.asarray(mode, dtype=np.int64), i.shape)
        inside = i >= 0
        out = np.zeros(i.shape, dtype=bool)
        out[inside] = self.feasible[m[inside], k[inside], i[inside], j[inside]]
        return out

    def cost_at(self, xy: ArrayLike, mode: ArrayLike) -> NDArray[np.float64]:
        """``cost/<mode>`` at each point; NaN outside the grid or unknown."""
        i, j = self.cells(xy)
        m = np.broadcast_to(np.asarray(mode, dtype=np.int64), i.shape)
        inside = i >= 0
        out = np.full(i.shape, np.nan)
        out[inside] = self.cost[m[inside], i[inside], j[inside]]
        return out


def _get(answer: Any, key: str) -> Any:
    if isinstance(answer, Mapping):
        return answer.get(key)
    return getattr(answer, key, None)


def _mode_order(answer: Any, layers: Mapping[str, Any]) -> list[str]:
    robot = None if isinstance(answer, Mapping) else getattr(answer, "robot", None)
    names = getattr(robot, "names", None)
    if names:
        return [str(n) for n in names]
    modes = _get(answer, "modes")
    if modes:
        out = []
        for m in modes:
            name = m.get("name") if isinstance(m, Mapping) else getattr(m, "name", None)
            if isinstance(name, str):
                out.append(name)
        if out:
            return out
    return sorted(k.split("/", 1)[1] for k in layers if k.startswith("feasible/"))


def read_answer(answer: Any, modes: Iterable[str] | None = None) -> PlanningGrid:
    """Read the grid and per-mode layers of an analysis answer.

    Parameters
    ----------
    answer : sre.Analysis or mapping or object
        Has ``grid`` (``frame``, ``resolution``, ``origin``, ``shape``, ``yaw_bins``) and
        ``layers`` (``feasible/<m>``, ``cost/<m>`` numpy arrays), as attributes or keys. A
        :class:`PlanningGrid` is returned as is (or restricted to `modes`).
    modes : iterable of str, optional
        Modes to plan with; default every mode with both layers, in the robot's order
        (``answer.robot.names``, else the ``name`` of each entry of ``answer["modes"]``,
        else sorted layer names).

    Returns
    -------
    PlanningGrid

    Raises
    ------
    InvalidInputError
        If the grid or a layer is missing or malformed, or a requested mode has no layers.
    """
    if isinstance(answer, PlanningGrid):
        if modes is None:
            return answer
        idx = [answer.mode_index(m) for m in modes]
        return PlanningGrid(answer.frame, answer.resolution, answer.origin, answer.shape, answer.yaw_bins,
                            tuple(answer.modes[i] for i in idx), answer.feasible[idx], answer.cost[idx])
    grid, layers = _get(answer, "grid"), _get(answer, "layers")
    if not isinstance(grid, Mapping):
        raise InvalidInputError("`answer` has no `grid` (analyse with a grid to plan on it)", field="grid")
    if not isinstance(layers, Mapping) or not layers:
        raise InvalidInputError("`answer` has no `layers`", field="layers")
    try:
        r = float(grid["resolution"])
        ox, oy = (float(v) for v in grid["origin"])
        rows, cols = (int(v) for v in grid["shape"])
        n = int(grid["yaw_bins"])
        frame = str(grid.get("frame", "world"))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError(f"`grid` must have resolution, origin [x, y], shape [rows, cols] and yaw_bins: "
                                f"{exc!r}", field="grid") from exc
    if not (math.isfinite(r) and r > 0 and math.isfinite(ox) and math.isfinite(oy) and rows > 0 and cols > 0
            and n > 0):
        raise InvalidInputError(f"`grid` values out of range: {dict(grid)!r}", field="grid")
    available = [m for m in _mode_order(answer, layers) if f"feasible/{m}" in layers and f"cost/{m}" in layers]
    if modes is None:
        chosen = available
        if not chosen:
            raise InvalidInputError("`answer.layers` has no `feasible/<mode>` with its `cost/<mode>`",
                                    field="layers")
    else:
        chosen = list(modes)
        missing = [m for m in chosen if f"feasible/{m}" not in layers or f"cost/{m}" not in layers]
        if missing or not chosen:
            raise InvalidInputError(f"no `feasible/<m>` and `cost/<m>` layers for mode(s) {missing or chosen}; "
                                    f"the answer has {available}", field="modes")
    feas, cost = [], []
    for m in chosen:
        f = np.asarray(layers[f"feasible/{m}"])
        c = np.asarray(layers[f"cost/{m}"], dtype=np.float64)
        if f.shape != (n, rows, cols):
            raise InvalidInputError(f"`feasible/{m}` must have shape {(n, rows, cols)}, got {f.shape}",
                                    field=f"layers.feasible/{m}")
        if c.shape != (rows, cols):
            raise InvalidInputError(f"`cost/{m}` must have shape {(rows, cols)}, got {c.shape}",
                                    field=f"layers.cost/{m}")
        ok = np.isfinite(c) & (c >= 0) & (c < 1.0)
        feas.append((f == 1) & ok[None])
        cost.append(np.where(np.isfinite(c), c, np.nan))
    return PlanningGrid(frame, r, (ox, oy), (rows, cols), n, tuple(chosen), np.stack(feas), np.stack(cost))


# --------------------------------------------------------------------------- segments, cost, validity

def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped to (-pi, pi] [rad].

    >>> wrap_angle([np.pi, -np.pi, 3 * np.pi / 2]).round(4).tolist()
    [3.1416, 3.1416, -1.5708]
    """
    a = np.asarray(a, dtype=np.float64)
    return np.pi - np.mod(np.pi - a, TWO_PI)


def segment_samples(grid: PlanningGrid, a: Sequence[float], b: Sequence[float]) -> tuple[NDArray[np.float64], ...]:
    """Poses at which a segment is checked for validity (module docstring).

    Parameters
    ----------
    a, b : (x, y, yaw) and (x, y, yaw)
        Ends of the segment.

    Returns
    -------
    t, x, y, yaw : (N + 1,) ndarrays
        Fractions ``q / N`` (q = 0..N) and the poses there, spaced <= r/2 in x-y and <= half
        a bin in yaw.
    """
    dx, dy = b[0] - a[0], b[1] - a[1]
    dyaw = float(wrap_angle(b[2] - a[2]))
    n = max(1, math.ceil(math.hypot(dx, dy) / (0.5 * grid.resolution) - 1e-9),
            math.ceil(abs(dyaw) / (0.5 * grid.bin_width) - 1e-9))
    t = np.arange(n + 1) / n
    return t, a[0] + t * dx, a[1] + t * dy, a[2] + t * dyaw


def _segment_ok(grid: PlanningGrid, a: Sequence[float], b: Sequence[float], ma: int, mb: int) -> bool:
    t, x, y, yaw = segment_samples(grid, a, b)
    xy = np.column_stack([x, y])
    mode = np.where(t < 0.5, ma, mb)
    if not grid.feasible_at(xy, yaw, mode).all():
        return False
    if ma != mb:   # the switch at t = 1/2: both modes stand there
        mid = [(0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]))]
        yaw_mid = a[2] + 0.5 * float(wrap_angle(b[2] - a[2]))
        return bool(grid.feasible_at(mid, yaw_mid, ma)[0] and grid.feasible_at(mid, yaw_mid, mb)[0])
    return True


def _as_path(grid: PlanningGrid, waypoints: ArrayLike, modes: Sequence[str] | ArrayLike
             ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
        raise InvalidInputError(f"`waypoints` must be a finite (N, 3) array of x, y, yaw, got {w.shape}",
                                field="waypoints")
    m = [grid.mode_index(v) if isinstance(v, str) else int(v) for v in modes]
    if len(m) != w.shape[0]:
        raise InvalidInputError(f"`modes` must have one entry per waypoint ({w.shape[0]}), got {len(m)}",
                                field="modes")
    return w, np.asarray(m, dtype=np.int64)


def segment_cost(grid: PlanningGrid, model: CostModel, a: Sequence[float], b: Sequence[float],
                 ma: int, mb: int) -> float:
    """Cost of one segment under `model` (module docstring); inf where a sample is unknown."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    d = math.hypot(dx, dy)
    total = model.length_weight * d + model.turn_cost * abs(float(wrap_angle(b[2] - a[2]))) / grid.bin_width
    if ma != mb:
        total += model.switch_cost
    if d > 0 and model.cost_weight > 0:
        n = 2 * max(1, math.ceil(d / grid.resolution - 1e-9))
        t = (np.arange(n) + 0.5) / n
        xy = np.column_stack([a[0] + t * dx, a[1] + t * dy])
        c = grid.cost_at(xy, np.where(t < 0.5, ma, mb))
        if not np.all(np.isfinite(c)):
            return math.inf
        total += model.cost_weight * d * float(c.mean())
    return float(total)


def path_cost(grid: PlanningGrid | Any, waypoints: ArrayLike, modes: Sequence[str] | ArrayLike,
              model: CostModel | None = None) -> float:
    """Cost of a path under `model` (the sum of its segments' costs; module docstring).

    Parameters
    ----------
    grid : PlanningGrid or answer
    waypoints : (N, 3) array_like of float
        x, y [m], yaw [rad] in the grid's frame.
    modes : (N,) sequence of str or int
        Mode (name or index in ``grid.modes``) at each waypoint.
    model : CostModel, optional

    Returns
    -------
    float
        inf where the path crosses an unknown cell or leaves the grid.
    """
    g = read_answer(grid)
    model = model or CostModel()
    w, m = _as_path(g, waypoints, modes)
    return float(sum(_segment_costs(g, model, w, m).tolist()))


def _segment_costs(grid: PlanningGrid, model: CostModel, w: NDArray[np.float64], m: NDArray[np.int64]
                   ) -> NDArray[np.float64]:
    """:func:`segment_cost` of every segment of the path ``w`` (N, 3), ``m`` (N,), without a loop."""
    if w.shape[0] < 2:
        return np.zeros(0)
    a, b, ma, mb = w[:-1], w[1:], m[:-1], m[1:]
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    d = np.hypot(dx, dy)
    total = model.length_weight * d + model.turn_cost * np.abs(wrap_angle(b[:, 2] - a[:, 2])) / grid.bin_width
    total = total + np.where(ma != mb, model.switch_cost, 0.0)
    if model.cost_weight > 0:
        seg = np.flatnonzero(d > 0)
        n = 2 * np.maximum(1, np.ceil(d[seg] / grid.resolution - 1e-9).astype(np.int64))
        starts = np.concatenate([[0], np.cumsum(n)[:-1]])
        owner = np.repeat(np.arange(seg.size), n)
        t = (np.arange(int(n.sum())) - starts[owner] + 0.5) / n[owner]
        s = seg[owner]
        xy = np.column_stack([a[s, 0] + t * dx[s], a[s, 1] + t * dy[s]])
        c = grid.cost_at(xy, np.where(t < 0.5, ma[s], mb[s]))
        if seg.size:
            mean = np.add.reduceat(c, starts) / n            # NaN (unknown, outside) -> NaN
            total[seg] += model.cost_weight * d[seg] * mean
            total[seg[~np.isfinite(mean)]] = math.inf
    return total


def path_is_feasible(grid: PlanningGrid | Any, waypoints: ArrayLike, modes: Sequence[str] | ArrayLike) -> bool:
    """Whether every waypoint and every segment between them is valid (module docstring)."""
    g = read_answer(grid)
    w, m = _as_path(g, waypoints, modes)
    if w.shape[0] == 0:
        return False
    if not g.feasible_at(w[:, :2], w[:, 2], m).all():
        return False
    return all(_segment_ok(g, w[q], w[q + 1], int(m[q]), int(m[q + 1])) for q in range(len(w) - 1))


# --------------------------------------------------------------------------- result and entry point

@dataclass(frozen=True, eq=False)
class Plan:
    """The answer of a planner.

    Attributes
    ----------
    solved : bool
        True when a path joins start and goal exactly (no approximate solutions).
    waypoints : (N, 3) ndarray of float64
        x, y [m], yaw [rad, (-pi, pi]] in the grid's frame; (0, 3) when not solved. The
        first is the start, the last the goal.
    modes : tuple of str
        The mode at each waypoint. Consecutive waypoints with different modes switch
        half-way between them (in place for A*).
    cost : float
        ``path_cost(grid, waypoints, modes, model)``: the cost of the returned path under
        :class:`CostModel`; inf when not solved. (A*'s lattice optimum between cell centres
        is ``stats["lattice_cost"]``; they are equal when start and goal are cell centres.)
    planner : str
        ``"astar"``, ``"ompl:<name>"`` or ``"dstar_lite"`` (:class:`planner_adapters.Replanner`).
    status : str
        ``"solved"``, ``"no_path"`` (the search proved there is none), ``"timeout"`` (none
        found within the time limit), ``"invalid_start"`` or ``"invalid_goal"`` (the pose
        is not feasible in any allowed mode).
    frame : str
        Frame of the waypoints.
    time_s : float
        Wall time of planning [s].
    stats : dict
        Planner-specific counts and timings.
    """

    solved: bool
    waypoints: NDArray[np.float64] = field(repr=False)
    modes: tuple[str, ...] = field(repr=False)
    cost: float
    planner: str
    status: str
    frame: str = "world"
    time_s: float = 0.0
    stats: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def length_m(self) -> float:
        """x-y length of the path [m]."""
        if self.waypoints.shape[0] < 2:
            return 0.0
        return float(np.hypot(*np.diff(self.waypoints[:, :2], axis=0).T).sum())

    @property
    def mode_switches(self) -> int:
        """Number of mode changes along the path."""
        return int(sum(a != b for a, b in zip(self.modes[:-1], self.modes[1:])))

    @staticmethod
    def failed(planner: str, status: str, frame: str, time_s: float, stats: dict[str, Any] | None = None) -> "Plan":
        """A plan with no path."""
        return Plan(False, np.zeros((0, 3)), (), math.inf, planner, status, frame, time_s, stats or {})


def _pose(name: str, value: Any) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"`{name}` must be (x, y, yaw) [m, m, rad], got {value!r}", field=name) from exc
    if len(v) != 3 or not all(map(math.isfinite, v)):
        raise InvalidInputError(f"`{name}` must be 3 finite numbers (x, y, yaw) [m, m, rad], got {value!r}",
                                field=name)
    return v  # type: ignore[return-value]


@dataclass(frozen=True)
class _Problem:
    grid: PlanningGrid
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    start_modes: tuple[int, ...]     # allowed at the start, feasible there
    goal_modes: tuple[int, ...]
    model: CostModel


def _problem(answer: Any, start: Any, goal: Any, model: CostModel, start_mode: str | None,
             goal_mode: str | None, modes: Iterable[str] | None) -> tuple[_Problem, str | None]:
    """Check the inputs; return the problem and a failure status (or None)."""
    grid = read_answer(answer, modes)
    s, g = _pose("start", start), _pose("goal", goal)
    x0, x1, y0, y1 = grid.bounds
    for name, p in (("start", s), ("goal", g)):
        if not (x0 <= p[0] < x1 and y0 <= p[1] < y1):
            raise InvalidInputError(f"`{name}` ({p[0]:.3f}, {p[1]:.3f}) lies outside the grid "
                                    f"x in [{x0:.3f}, {x1:.3f}), y in [{y0:.3f}, {y1:.3f})", field=name)
    allowed_s = [grid.mode_index(start_mode)] if start_mode is not None else list(range(len(grid.modes)))
    allowed_g = [grid.mode_index(goal_mode)] if goal_mode is not None else list(range(len(grid.modes)))
    sm = tuple(m for m in allowed_s if grid.feasible_at([s[:2]], s[2], m)[0])
    gm = tuple(m for m in allowed_g if grid.feasible_at([g[:2]], g[2], m)[0])
    if not model.allows_switching and sm and gm:    # no switch: start and goal must share a mode
        common = tuple(m for m in sm if m in gm)
        if not common:
            return _Problem(grid, s, g, sm, gm, model), "no_path"
        sm = gm = common
    status = None if sm else "invalid_start"
    if status is None and not gm:
        status = "invalid_goal"
    return _Problem(grid, s, g, sm, gm, model), status


def plan(answer: Any, start: Sequence[float], goal: Sequence[float], planner: str = "astar", *,
         time_limit: float | None = None, switch_cost: float = DEFAULT_SWITCH_COST,
         turn_cost: float = DEFAULT_TURN_COST, length_weight: float = DEFAULT_LENGTH_WEIGHT,
         cost_weight: float = DEFAULT_COST_WEIGHT, start_mode: str | None = None,
         goal_mode: str | None = None, modes: Iterable[str] | None = None,
         options: Mapping[str, Any] | None = None) -> Plan:
    """Plan from `start` to `goal` on the layers of one analysed scan.

    Parameters
    ----------
    answer : sre.Analysis, mapping or object
        The service's decoded response (``{"grid", "layers", "modes", ...}``), an
        :class:`api.client.AnalyzeResult`, an :class:`sre.Analysis` with layers, or a
        :class:`PlanningGrid`.
    start, goal : (x, y, yaw)
        Poses [m, m, rad] in the grid's frame, inside the grid.
    planner : {'astar', 'ompl:<name>'}
        ``"astar"``: optimal search on the (x, y, yaw bin, mode) lattice
        (:mod:`planner_adapters.astar`). ``"ompl:RRTstar"`` (or another name of
        ``planner_adapters.ompl_adapter.PLANNERS``): OMPL over SE2 x mode
        (:mod:`planner_adapters.ompl_adapter`; needs the ``ompl`` package).
    time_limit : float, optional
        Budget [s], > 0: OMPL's solve time (default :data:`DEFAULT_TIME_LIMIT_S`); A* stops
        with ``"timeout"`` past it (the fast search reads the clock every 16384 expansions,
        the reference between rounds; default no limit: A* always ends, the lattice is finite).
    switch_cost, turn_cost, length_weight, cost_weight : float
        The :class:`CostModel` (``switch_cost=math.inf`` forbids mode switches).
    start_mode, goal_mode : str, optional
        Mode at the start / goal; default any mode feasible there.
    modes : iterable of str, optional
        Modes to plan with; default all in the answer.
    options : mapping, optional
        Planner options: A* ``{"max_nodes", "implementation"}`` (``"fast"``, the default, or
        ``"reference"``: :mod:`planner_adapters.astar`); OMPL ``{"range_m", "motion_resolution",
        "goal_bias", "rewire_factor", "simplify", "seed"}`` (see
        :func:`planner_adapters.ompl_adapter.build_setup` and ``OmplProblem.solve``).

    Returns
    -------
    Plan
        ``solved``, ``waypoints`` (N x 3), ``modes`` (one name per waypoint), ``cost``.
        A start or goal that no allowed mode can stand on gives ``solved=False`` with
        status ``"invalid_start"`` / ``"invalid_goal"``; no path gives ``"no_path"`` or
        ``"timeout"``.

    Raises
    ------
    InvalidInputError
        Malformed answer, a pose outside the grid, an unknown mode or planner name.
    InvalidParameterError
        A cost weight or option out of range.
    ImportError
        An ``ompl:`` planner without the ``ompl`` package installed.
    """
    t0 = time.perf_counter()
    if not isinstance(planner, str):
        raise InvalidInputError(f"`planner` must be 'astar' or 'ompl:<name>', got {planner!r}", field="planner")
    if time_limit is not None and (isinstance(time_limit, bool) or not isinstance(time_limit, (int, float))
                                   or not (math.isfinite(time_limit) and time_limit > 0)):
        raise InvalidParameterError(f"`time_limit` must be a finite number > 0 [s], got {time_limit!r}",
                                    field="time_limit")
    model = CostModel(length_weight=length_weight, cost_weight=cost_weight, turn_cost=turn_cost,
                      switch_cost=switch_cost)
    opts = dict(options or {})
    if planner == "astar":
        from . import astar as backend
        kind = "astar"
    elif planner.startswith("ompl:"):
        from . import ompl_adapter as backend  # type: ignore[no-redef]
        kind = planner
        backend.check_planner(planner[len("ompl:"):])
    else:
        raise InvalidInputError(f"`planner` must be 'astar' or 'ompl:<name>', got {planner!r}", field="planner")
    problem, status = _problem(answer, start, goal, model, start_mode, goal_mode, modes)
    if status is not None:
        return Plan.failed(kind, status, problem.grid.frame, time.perf_counter() - t0)
    result = backend.solve(problem, kind, None if time_limit is None else float(time_limit), opts)
    return Plan(result.solved, result.waypoints, result.modes, result.cost, result.planner, result.status,
                result.frame, time.perf_counter() - t0, result.stats)
