"""OMPL on SRE layers: a ready ``SimpleSetup`` over SE2 x mode, and a cost objective that drives it.

Needs the ``ompl`` Python bindings (``pip install ompl==2.0.1``), imported on first use;
without them :func:`build_setup` and ``plan(..., planner="ompl:...")`` raise ImportError.

The setup (:func:`build_setup`)
-------------------------------
- **State space**: ``SE2StateSpace`` with x, y bounds = the grid's extent, times a
  ``DiscreteStateSpace`` of mode indices when there is more than one mode (plain SE2
  otherwise). ``state[0]`` is the SE2 part, ``state[1].value`` the mode.
- **State validity**: ``feasible/<mode>`` at the state's cell and yaw bin; outside the grid
  or unknown is invalid. A scalar lookup in a flat byte table (returns a Python ``bool``).
- **Motion validation** (a Python ``MotionValidator``): the segment's samples at <= r/2 in
  x-y and <= half a yaw bin in heading, ends included, checked in one vectorised lookup;
  the mode switches half-way (both modes must stand there). This is the validity rule of
  :mod:`planner_adapters.planning`, so A* paths pass it.
- **Objective** (a Python subclass of ``ob.OptimizationObjective``): ``motionCost`` is the
  segment cost of :class:`~planner_adapters.planning.CostModel`: length, the integral of
  ``cost/<mode>`` along the segment (midpoint rule, <= r/2), turn and switch costs: the
  same function A* minimises, so costs compare. ``stateCost`` is the cost rate at the state
  (``length_weight + cost_weight * cost/<m>`` per metre); ``motionCostHeuristic`` is the
  admissible ``length_weight * d`` plus the turn and switch costs (a Python cost-to-go
  heuristic cannot be set: ``setCostToGoHeuristic`` takes no Python callable in 2.0.1).
- **Start and goal**: one start state per allowed start mode (``addStartState``), a
  ``GoalStates`` with the goal pose in every allowed goal mode.

Pitfalls of the ompl 2.0.1 bindings this module guards against
----------------------------------------------------------------
- A ``stateCost`` override on a Python ``StateCostIntegralObjective`` is silently ignored
  (the plan then minimises length): the objective subclasses ``OptimizationObjective`` and
  integrates in ``motionCost`` (RRT* never calls ``stateCost``). After each solve of a
  cost-aware planner, a ``motionCost`` call count of zero raises :class:`ObjectiveIgnoredError`.
- Roadmap planners (PRM, PRM*, LazyPRM*, SPARS) hang with Python objectives; AORRTC never
  calls a Python ``motionCost``; KPIECE-family planners need ``checkMotion(s1, s2,
  lastValid)``, which the Python ``MotionValidator`` cannot override. They are refused
  (:data:`REFUSED`) before anything is built.
- Validity functions must return a Python ``bool`` (``np.bool_`` raises ``bad_cast``).
- Path states are views into the planner's memory: numbers are copied out at once.
- ``solve()`` holds the GIL; :func:`planner_adapters.planning.plan` is a top-level
  function of picklable arguments, so callers can run it in a process pool.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from sre.errors import InvalidInputError, InvalidParameterError

from .planning import (DEFAULT_COST_WEIGHT, DEFAULT_LENGTH_WEIGHT, DEFAULT_SWITCH_COST, DEFAULT_TIME_LIMIT_S,
                       DEFAULT_TURN_COST, TWO_PI, CostModel, Plan, PlanningGrid, _problem, _Problem, read_answer,
                       wrap_angle)

__all__ = [
    "PLANNERS", "COST_AWARE", "REFUSED", "OmplProblem", "ObjectiveIgnoredError", "build_setup", "check_planner",
    "solve", "shortcut", "ompl_modules", "DEFAULT_MOTION_RESOLUTION", "State",
]

PLANNERS = ("RRTstar", "InformedRRTstar", "SORRTstar", "BITstar", "FMT", "BFMT", "RRT", "RRTConnect")
"""OMPL geometric planners this adapter runs (``planner="ompl:<name>"``)."""
COST_AWARE = frozenset({"RRTstar", "InformedRRTstar", "SORRTstar", "BITstar", "FMT", "BFMT"})
"""Planners that minimise the objective; the others return the first path found (its cost is reported)."""
REFUSED = {
    **{name: "roadmap planners hang with a Python optimization objective in ompl 2.0.1"
       for name in ("PRM", "PRMstar", "LazyPRM", "LazyPRMstar", "SPARS", "SPARStwo")},
    "AORRTC": "it never calls a Python objective's motionCost in ompl 2.0.1 (it would minimise length)",
    **{name: "it needs MotionValidator.checkMotion(s1, s2, lastValid), which ompl 2.0.1's Python bindings "
             "cannot override" for name in ("KPIECE1", "BKPIECE1", "LBKPIECE1", "EST", "BiEST", "ProjEST",
                                            "SBL", "LazyRRT", "STRIDE", "PDST")},
}
"""Planner names refused, with the reason."""
DEFAULT_MOTION_RESOLUTION = 0.5
"""Spacing of motion-validation samples, in cells (and in yaw bins); at most 0.5."""
_OPTIONS = {"range_m", "motion_resolution", "goal_bias", "rewire_factor", "simplify", "seed"}
_SMALL_SEGMENT = 20       # samples up to which a Python loop beats numpy
_SOLVE_SHARE = 0.9        # of the time limit given to the planner when the path is shortcut after
_SHORTCUT_SPACING_CELLS = 3.0
_SHORTCUT_TRIALS = 2000


class ObjectiveIgnoredError(RuntimeError):
    """A cost-aware planner finished without ever calling the Python objective's ``motionCost``."""


def ompl_modules() -> tuple[Any, Any, Any]:
    """``(ompl.base, ompl.geometric, ompl.util)``, imported on first use.

    Raises
    ------
    ImportError
        If the ``ompl`` Python bindings are not installed (``pip install ompl==2.0.1``).
    """
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:
        raise ImportError("OMPL planners need the `ompl` Python bindings: pip install ompl==2.0.1 "
                          "(or use planner='astar')") from exc
    return ob, og, ou


def check_planner(name: str) -> str:
    """Validate an OMPL planner name (without the ``ompl:`` prefix); return it.

    >>> check_planner("RRTstar")
    'RRTstar'
    >>> check_planner("PRM")
    Traceback (most recent call last):
    ...
    sre.errors.InvalidInputError: OMPL planner 'PRM' is refused: roadmap planners hang ...
    """
    if name in REFUSED:
        raise InvalidInputError(f"OMPL planner {name!r} is refused: {REFUSED[name]}; use one of {list(PLANNERS)}",
                                field="planner")
    if name not in PLANNERS:
        raise InvalidInputError(f"unknown OMPL planner {name!r}; use one of {list(PLANNERS)}", field="planner")
    return name


@contextmanager
def _log_level(ou: Any, level: Any) -> Iterator[None]:
    previous = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


# --------------------------------------------------------------------------- fast lookups

class _Lookup:
    """Flat tables and the validity / cost rules of one grid, on plain numbers (the hot paths)."""

    def __init__(self, grid: PlanningGrid, model: CostModel, motion_resolution: float) -> None:
        M, K, R, C = grid.feasible.shape
        self.M, self.K, self.R, self.C = M, K, R, C
        self.ox, self.oy = grid.origin
        self.r = grid.resolution
        self.inv_r = 1.0 / grid.resolution
        self.kscale = K / TWO_PI
        self.bin_width = TWO_PI / K
        self.model = model
        self.switching = model.allows_switching
        self.feasible = np.ascontiguousarray(grid.feasible.reshape(-1), dtype=bool)
        self.feasible_bytes = bytes(self.feasible.astype(np.uint8))
        self.cost = np.ascontiguousarray(np.where(np.isfinite(grid.cost), grid.cost, np.nan).reshape(-1))
        self.cost_list = self.cost.tolist()
        self.step = motion_resolution * grid.resolution          # x-y spacing of validity samples [m]
        self.yaw_step = motion_resolution * self.bin_width
        self._frac_cache: dict[int, NDArray[np.float64]] = {}
        self._mid_cache: dict[int, NDArray[np.float64]] = {}

    # ---- scalar
    def cell(self, x: float, y: float) -> int:
        """Flat cell index i*C + j, or -1 outside."""
        fj = (x - self.ox) * self.inv_r
        fi = (y - self.oy) * self.inv_r
        if fj < 0.0 or fi < 0.0 or fj >= self.C or fi >= self.R:
            return -1
        return int(fi) * self.C + int(fj)

    def valid(self, x: float, y: float, yaw: float, m: int) -> bool:
        c = self.cell(x, y)
        if c < 0:
            return False
        k = int(math.floor(yaw * self.kscale + 0.5)) % self.K
        return self.feasible_bytes[(m * self.K + k) * self.R * self.C + c] == 1

    def rate(self, x: float, y: float, m: int) -> float:
        """Cost per metre at a point; inf outside or unknown."""
        c = self.cell(x, y)
        if c < 0:
            return math.inf
        v = float(self.cost[m * self.R * self.C + c])
        return self.model.length_weight + self.model.cost_weight * v if v == v else math.inf

    # ---- segments
    def samples_count(self, d: float, dyaw: float) -> int:
        """Validity samples n of a segment: q/n for q = 0..n, <= r/2 and <= half a bin apart."""
        return max(1, math.ceil(d / self.step - 1e-9), math.ceil(abs(dyaw) / self.yaw_step - 1e-9))

    def _fractions(self, n: int, mid: bool) -> NDArray[np.float64]:
        cache = self._mid_cache if mid else self._frac_cache
        t = cache.get(n)
        if t is None:
            t = cache[n] = (np.arange(n) + 0.5) / n if mid else np.arange(n + 1) / n
        return t

    def _inside(self, x: float, y: float) -> bool:
        fj = (x - self.ox) * self.inv_r
        fi = (y - self.oy) * self.inv_r
        return 0.0 <= fj < self.C and 0.0 <= fi < self.R

    def motion_valid(self, x1: float, y1: float, t1: float, m1: int,
                     x2: float, y2: float, t2: float, m2: int) -> bool:
        """The validity rule of planning.py: samples q/n, mode m1 before the middle, m2 after, both at it."""
        if not (self._inside(x1, y1) and self._inside(x2, y2)):     # a segment of the grid's convex box
            return False
        dx, dy = x2 - x1, y2 - y1
        dyaw = (t2 - t1 + math.pi) % TWO_PI - math.pi
        n = self.samples_count(math.hypot(dx, dy), dyaw)
        if m1 != m2:
            if not self.switching:
                return False
            xm, ym, tm = x1 + 0.5 * dx, y1 + 0.5 * dy, t1 + 0.5 * dyaw
            if not (self.valid(xm, ym, tm, m1) and self.valid(xm, ym, tm, m2)):
                return False
        K, plane, C = self.K, self.R * self.C, self.C
        ax, ay = (x1 - self.ox) * self.inv_r, (y1 - self.oy) * self.inv_r
        sx, sy = dx * self.inv_r / n, dy * self.inv_r / n
        ak, sk = t1 * self.kscale + 0.5, dyaw * self.kscale / n
        half = n / 2.0
        if n <= _SMALL_SEGMENT:
            table = self.feasible_bytes
            for q in range(n + 1):
                m = m1 if q < half else m2
                k = int(math.floor(ak + q * sk)) % K
                if table[(m * K + k) * plane + int(ay + q * sy) * C + int(ax + q * sx)] != 1:
                    return False
            return True
        q = self._fractions(n, False) * n
        idx = (np.floor(ak + q * sk).astype(np.intp) % K)
        if m1 != m2:
            idx[q >= half] += (m2 - m1) * K
        idx += m1 * K
        idx *= plane
        idx += (ay + q * sy).astype(np.intp) * C
        idx += (ax + q * sx).astype(np.intp)
        return bool(self.feasible.take(idx).all())

    def motion_cost(self, x1: float, y1: float, t1: float, m1: int,
                    x2: float, y2: float, t2: float, m2: int) -> float:
        """The segment cost of planning.CostModel (midpoint rule, n = 2*ceil(d/r)); inf off the known grid."""
        mdl = self.model
        dx, dy = x2 - x1, y2 - y1
        d = math.hypot(dx, dy)
        dyaw = (t2 - t1 + math.pi) % TWO_PI - math.pi
        total = mdl.length_weight * d + mdl.turn_cost * abs(dyaw) / self.bin_width
        if m1 != m2:
            total += mdl.switch_cost
        if d == 0.0 or mdl.cost_weight == 0.0:
            return total
        if not (self._inside(x1, y1) and self._inside(x2, y2)):
            return math.inf
        n = 2 * max(1, math.ceil(d * self.inv_r - 1e-9))
        plane, C = self.R * self.C, self.C
        sx, sy = dx * self.inv_r / n, dy * self.inv_r / n
        ax, ay = (x1 - self.ox) * self.inv_r + 0.5 * sx, (y1 - self.oy) * self.inv_r + 0.5 * sy
        h = n // 2
        if n <= _SMALL_SEGMENT:
            table = self.cost_list
            b1, b2 = m1 * plane, m2 * plane
            acc = 0.0
            for s in range(n):
                acc += table[(b1 if s < h else b2) + int(ay + s * sy) * C + int(ax + s * sx)]
            integral = acc / n
        else:
            s = self._fractions(n, True) * n - 0.5
            idx = (ay + s * sy).astype(np.intp)
            idx *= C
            idx += (ax + s * sx).astype(np.intp)
            if m1 != m2:
                idx[h:] += (m2 - m1) * plane
            if m1:
                idx += m1 * plane
            integral = float(self.cost.take(idx).sum()) / n
        if integral != integral:        # an unknown cell on the way
            return math.inf
        return total + mdl.cost_weight * d * integral


# --------------------------------------------------------------------------- the problem

@dataclass
class _Counters:
    validity: int = 0
    motion: int = 0
    cost: int = 0


class OmplProblem:
    """A ready OMPL ``SimpleSetup`` on one grid (build it with :func:`build_setup`).

    Attributes
    ----------
    ss : ompl.geometric.SimpleSetup
        Space, validity checker, motion validator, objective, start, goal and planner set.
    space, si, objective, motion_validator, planner
        The OMPL objects (kept alive here: the setup only holds references).
    grid : PlanningGrid
        The modes planned with are ``grid.modes``; a state's mode value indexes them.
    counters : object
        Calls of the validity checker, motion validator and ``motionCost`` so far.
    """

    def __init__(self, problem: _Problem, planner: str = "RRTstar", *,
                 motion_resolution: float = DEFAULT_MOTION_RESOLUTION, range_m: float | None = None,
                 goal_bias: float | None = None, rewire_factor: float | None = None) -> None:
        ob, og, ou = ompl_modules()
        self._ob, self._og, self._ou = ob, og, ou
        self.planner_name = check_planner(planner)
        if not (isinstance(motion_resolution, (int, float)) and 0.0 < motion_resolution <= 0.5):
            raise InvalidParameterError(f"`motion_resolution` must be in (0, 0.5] cells, got {motion_resolution!r}",
                                        field="options.motion_resolution")
        if not problem.model.allows_switching:        # plan only in the modes start and goal share
            keep = sorted(set(problem.start_modes) | set(problem.goal_modes))
            names = [problem.grid.modes[m] for m in keep]
            problem = _Problem(read_answer(problem.grid, names), problem.start, problem.goal,
                               tuple(keep.index(m) for m in problem.start_modes),
                               tuple(keep.index(m) for m in problem.goal_modes), problem.model)
        self.problem = problem
        self.grid = grid = problem.grid
        self.model = problem.model
        self.lookup = lk = _Lookup(grid, problem.model, float(motion_resolution))
        self.counters = counters = _Counters()
        self.compound = compound = len(grid.modes) > 1

        se2 = ob.SE2StateSpace()
        x0, x1, y0, y1 = grid.bounds
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, x0)
        bounds.setHigh(0, x1)
        bounds.setLow(1, y0)
        bounds.setHigh(1, y1)
        se2.setBounds(bounds)
        if compound:
            space = ob.CompoundStateSpace()
            space.addSubspace(se2, 1.0)
            space.addSubspace(ob.DiscreteStateSpace(0, len(grid.modes) - 1), grid.resolution)
        else:
            space = se2
        self.space, self._se2, self._bounds = space, se2, bounds
        si = ob.SpaceInformation(space)
        self.si = si

        if compound:
            def read(s: Any) -> tuple[float, float, float, int]:
                p = s[0]
                return p.getX(), p.getY(), p.getYaw(), s[1].value
        else:
            def read(s: Any) -> tuple[float, float, float, int]:
                return s.getX(), s.getY(), s.getYaw(), 0
        self._read = read

        def is_valid(s: Any) -> bool:
            counters.validity += 1
            x, y, yaw, m = read(s)
            return lk.valid(x, y, yaw, m)

        self._is_valid = is_valid
        si.setStateValidityChecker(is_valid)

        class MotionValidator(ob.MotionValidator):
            def checkMotion(self, s1: Any, s2: Any) -> bool:  # noqa: N802 (OMPL's name)
                counters.motion += 1
                return lk.motion_valid(*read(s1), *read(s2))

        class Objective(ob.OptimizationObjective):
            """Length + integrated ``cost/<mode>`` + turns + switches (planning.CostModel)."""

            def stateCost(self, s: Any) -> Any:  # noqa: N802
                x, y, _, m = read(s)
                return ob.Cost(lk.rate(x, y, m))

            def motionCost(self, s1: Any, s2: Any) -> Any:  # noqa: N802
                counters.cost += 1
                return ob.Cost(lk.motion_cost(*read(s1), *read(s2)))

            def motionCostHeuristic(self, s1: Any, s2: Any) -> Any:  # noqa: N802
                x1, y1, t1, m1 = read(s1)
                x2, y2, t2, m2 = read(s2)
                return ob.Cost(_lower_bound(lk, x1, y1, t1, m1, x2, y2, t2, m2))

        self.motion_validator = MotionValidator(si)
        si.setMotionValidator(self.motion_validator)
        si.setStateValidityCheckingResolution(min(1.0, lk.step / max(space.getMaximumExtent(), 1e-9)))
        si.setup()
        self.objective = Objective(si)
        ss = og.SimpleSetup(si)
        self.ss = ss
        self._states = []
        for m in problem.start_modes:
            ss.addStartState(self._state(problem.start, m))
        goal = ob.GoalStates(si)
        for m in problem.goal_modes:
            goal.addState(self._state(problem.goal, m))
        goal.setThreshold(1e-9)
        self.goal = goal
        ss.setGoal(goal)
        ss.setOptimizationObjective(self.objective)
        pl = getattr(og, self.planner_name)(si)
        if range_m is not None and hasattr(pl, "setRange"):
            pl.setRange(float(range_m))
        if goal_bias is not None and hasattr(pl, "setGoalBias"):
            pl.setGoalBias(float(goal_bias))
        if rewire_factor is not None and hasattr(pl, "setRewireFactor"):
            pl.setRewireFactor(float(rewire_factor))
        self.planner = pl
        ss.setPlanner(pl)

    def _state(self, pose: Sequence[float], mode: int) -> Any:
        s = self.space.allocState()
        self._states.append(s)
        p = s[0] if self.compound else s
        p.setXY(float(pose[0]), float(pose[1]))
        yaw = float(wrap_angle(pose[2]))
        p.setYaw(-math.pi if yaw >= math.pi else yaw)   # OMPL's SO2 bounds are [-pi, pi): pi itself is invalid
        if self.compound:
            s[1].value = int(mode)
        return s

    # ---- solving
    def solve(self, time_limit: float = DEFAULT_TIME_LIMIT_S, *, simplify: bool = True, seed: int = 0) -> Plan:
        """Run the planner; only an exact solution counts.

        Parameters
        ----------
        time_limit : float
            Total budget [s]. With `simplify`, the planner gets 90 % of it and the
            shortcutting the rest.
        simplify : bool
            Shortcut the planner's path under the objective (:func:`shortcut`): a random
            pair of its vertices is joined straight when that motion is valid and cheaper.
        seed : int
            Seed of the shortcut's random pairs.

        Returns
        -------
        Plan
            Waypoints densified to <= one cell and one yaw bin apart (each one a validated
            sample), the switch point repeated in both modes; ``cost`` is the objective's
            cost of these waypoints (``path_cost``; ``stats["planner_cost"]`` and
            ``stats["shortcut_cost"]``: of the planner's own path and of the shortcut one,
            over their longer segments; the quadratures differ by a fraction of a cell).

        Raises
        ------
        ObjectiveIgnoredError
            A cost-aware planner never called ``motionCost``.
        """
        kind = f"ompl:{self.planner_name}"
        t0 = time.perf_counter()
        before = (self.counters.validity, self.counters.motion, self.counters.cost)
        with _log_level(self._ou, self._ou.LOG_ERROR):    # informed samplers warn on every solve
            status = self.ss.solve(float(time_limit) * (_SOLVE_SHARE if simplify else 1.0))
        solve_s = time.perf_counter() - t0
        calls = {"validity_calls": self.counters.validity - before[0], "motion_calls": self.counters.motion - before[1],
                 "cost_calls": self.counters.cost - before[2]}
        stats: dict[str, Any] = {"solve_s": solve_s, "status": status.asString(), **calls}
        if self.planner_name in COST_AWARE and calls["cost_calls"] == 0 and calls["motion_calls"] > 1:
            raise ObjectiveIgnoredError(f"{self.planner_name} never called the objective's motionCost; its path "
                                        f"would ignore cost/<mode>")
        if not self.ss.haveExactSolutionPath():
            return Plan.failed(kind, "timeout", self.grid.frame, solve_s, stats)
        raw = self.path_states()
        lk = self.lookup
        planner_cost = sum(lk.motion_cost(*a, *b) for a, b in zip(raw[:-1], raw[1:]))
        stats.update(raw_waypoints=len(raw), planner_cost=float(planner_cost))
        path, cost = raw, planner_cost
        if simplify:
            t1 = time.perf_counter()
            path, cost, accepted = shortcut(lk, raw, deadline=t0 + time_limit, seed=seed)
            stats.update(shortcut_s=time.perf_counter() - t1, shortcuts=accepted)
        if simplify:
            stats["shortcut_cost"] = float(cost)
        waypoints, modes = self._densify(path)
        cost = sum(lk.motion_cost(*a, ma, *b, mb) for a, b, ma, mb
                   in zip(waypoints[:-1], waypoints[1:], modes[:-1], modes[1:]))
        return Plan(True, waypoints, tuple(self.grid.modes[m] for m in modes), float(cost), kind, "solved",
                    self.grid.frame, time.perf_counter() - t0, stats)

    def path_states(self) -> list[tuple[float, float, float, int]]:
        """(x, y, yaw, mode index) of the solution path's states, copied out of OMPL."""
        path = self.ss.getSolutionPath()
        return [self._read(path.getState(q)) for q in range(path.getStateCount())]

    def _densify(self, raw: list[tuple[float, float, float, int]]) -> tuple[NDArray[np.float64], list[int]]:
        lk = self.lookup
        pts: list[tuple[float, float, float]] = [raw[0][:3]]
        modes = [raw[0][3]]
        for (x1, y1, t1, m1), (x2, y2, t2, m2) in zip(raw[:-1], raw[1:]):
            dx, dy = x2 - x1, y2 - y1
            dyaw = float(wrap_angle(t2 - t1))
            if dx == 0.0 and dy == 0.0 and dyaw == 0.0:     # a switch in place (or a repeated state)
                if m1 != m2:
                    pts.append((x2, y2, t2))
                    modes.append(m2)
                continue
            n = lk.samples_count(math.hypot(dx, dy), dyaw)
            ts = [q / n for q in range(2, n, 2)] + [1.0]     # every other validated sample, and the end
            if m1 != m2:                                     # the switch: the midpoint in both modes
                ts = [t for t in ts if t < 0.5] + [0.5, 0.5] + [t for t in ts if t > 0.5]
            for q, t in enumerate(ts):
                # The segment's end exactly (not x1 + 1.0 * dx): a switch in place repeats it bit for bit.
                pts.append((x2, y2, t1 + dyaw) if t == 1.0 else (x1 + t * dx, y1 + t * dy, t1 + t * dyaw))
                modes.append(m1 if t < 0.5 or (t == 0.5 and ts[q + 1] == 0.5) else m2)
        w = np.asarray(pts, dtype=np.float64)
        w[:, 2] = wrap_angle(w[:, 2])
        return w, modes

    def measure_rates(self, n: int = 20_000, seed: int = 0) -> dict[str, float]:
        """Calls per second of the validity checker, motion validator and motionCost.

        Called the way OMPL calls them (through the bound OMPL objects) on `n` random
        states in the grid and `n` random motions of up to a tenth of the grid's extent.
        """
        rng = np.random.default_rng(seed)
        x0, x1, y0, y1 = self.grid.bounds
        reach = 0.1 * max(x1 - x0, y1 - y0)
        a = [self._state((rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-np.pi, np.pi)),
                         int(rng.integers(len(self.grid.modes)))) for _ in range(min(n, 2000))]
        b = []
        for s in a:
            x, y, yaw, m = self._read(s)
            ang = rng.uniform(-np.pi, np.pi)
            d = rng.uniform(0, reach)
            b.append(self._state((min(max(x + d * math.cos(ang), x0), x1 - 1e-9),
                                  min(max(y + d * math.sin(ang), y0), y1 - 1e-9), rng.uniform(-np.pi, np.pi)),
                                 int(rng.integers(len(self.grid.modes)))))
        svc, mv, obj = self.si.getStateValidityChecker(), self.motion_validator, self.objective
        out = {}
        for name, fn in (("validity_per_s", lambda q: svc.isValid(a[q])),
                         ("motion_per_s", lambda q: mv.checkMotion(a[q], b[q])),
                         ("cost_per_s", lambda q: obj.motionCost(a[q], b[q]))):
            t0 = time.perf_counter()
            for q in range(n):
                fn(q % len(a))
            out[name] = n / (time.perf_counter() - t0)
        return out


def _lower_bound(lk: _Lookup, x1: float, y1: float, t1: float, m1: int, x2: float, y2: float, t2: float,
                 m2: int) -> float:
    """Admissible cost of any motion between two states: length, turn and switch at their least."""
    mdl = lk.model
    dyaw = (t2 - t1 + math.pi) % TWO_PI - math.pi
    extra = mdl.switch_cost if m1 != m2 else 0.0
    return mdl.length_weight * math.hypot(x2 - x1, y2 - y1) + mdl.turn_cost * abs(dyaw) / lk.bin_width + extra


State = tuple[float, float, float, int]
"""(x, y, yaw, mode index) of a path state, copied out of OMPL."""


def _subdivide(lk: _Lookup, path: Sequence[State], spacing: float) -> list[State]:
    """The same path with vertices <= `spacing` apart and every switch made explicit (in place)."""
    out = [path[0]]
    for (x1, y1, t1, m1), (x2, y2, t2, m2) in zip(path[:-1], path[1:]):
        dx, dy = x2 - x1, y2 - y1
        dyaw = (t2 - t1 + math.pi) % TWO_PI - math.pi
        n = max(1, math.ceil(math.hypot(dx, dy) / spacing))
        if m1 != m2 and n % 2:
            n += 1                                      # a vertex at the switch point
        for q in range(1, n + 1):
            t = q / n
            p = (x1 + t * dx, y1 + t * dy, t1 + t * dyaw)
            if m1 != m2 and 2 * q == n:
                out.append((*p, m1))
                out.append((*p, m2))
            else:
                out.append((*p, m1 if 2 * q < n else m2))
    return out


def shortcut(lk: _Lookup, path: Sequence[State], *, deadline: float, seed: int = 0,
             max_trials: int = _SHORTCUT_TRIALS) -> tuple[list[State], float, int]:
    """Random shortcutting under the objective: never worse, always valid.

    The path is subdivided (vertices <= :data:`_SHORTCUT_SPACING_CELLS` cells apart, switches
    explicit); then, until `max_trials` or `deadline`, two random vertices i < j - 1 are
    joined straight when that motion is valid and cheaper than the path between them. If a
    piece of the result fails the validity rule (its samples differ from the original
    segment's), the input path is returned.

    Returns
    -------
    path, cost, accepted
        The new states, their total cost, and the number of shortcuts taken.
    """
    raw_cost = sum(lk.motion_cost(*a, *b) for a, b in zip(path[:-1], path[1:]))
    pts = _subdivide(lk, path, _SHORTCUT_SPACING_CELLS * lk.r)
    costs = [lk.motion_cost(*a, *b) for a, b in zip(pts[:-1], pts[1:])]
    rng = np.random.default_rng(seed)
    accepted = 0
    for trial in range(max_trials):
        if len(pts) < 3 or (trial % 16 == 0 and time.perf_counter() > deadline):
            break
        i, j = sorted(int(v) for v in rng.choice(len(pts), size=2, replace=False))
        if j - i < 2:
            continue
        new = lk.motion_cost(*pts[i], *pts[j])
        if new < sum(costs[i:j]) - 1e-9 and lk.motion_valid(*pts[i], *pts[j]):
            pts[i + 1:j] = []
            costs[i:j] = [new]
            accepted += 1
    if not all(lk.motion_valid(*a, *b) for a, b in zip(pts[:-1], pts[1:])):
        return list(path), float(raw_cost), 0
    cost = float(sum(costs))
    if cost > raw_cost:                                 # subdivision changed the quadrature: keep the better
        return list(path), float(raw_cost), 0
    return pts, cost, accepted


def build_setup(answer: Any, start: Sequence[float], goal: Sequence[float], planner: str = "RRTstar", *,
                switch_cost: float = DEFAULT_SWITCH_COST, turn_cost: float = DEFAULT_TURN_COST,
                length_weight: float = DEFAULT_LENGTH_WEIGHT, cost_weight: float = DEFAULT_COST_WEIGHT,
                start_mode: str | None = None, goal_mode: str | None = None, modes: Iterable[str] | None = None,
                motion_resolution: float = DEFAULT_MOTION_RESOLUTION, range_m: float | None = None,
                goal_bias: float | None = None, rewire_factor: float | None = None) -> OmplProblem:
    """A ready OMPL ``SimpleSetup`` (``.ss``) for one answer, start and goal.

    Parameters are those of :func:`planner_adapters.planning.plan` (`planner` without the
    ``ompl:`` prefix), plus the planner settings: ``motion_resolution`` (validation
    spacing in cells, <= 0.5), ``range_m`` (the steering range [m]; default OMPL's, a fifth
    of the space's extent), ``goal_bias`` and ``rewire_factor`` (where the planner has them).

    Returns
    -------
    OmplProblem
        ``problem.ss.solve(t)`` works as usual; ``problem.solve(t)`` returns a
        :class:`~planner_adapters.planning.Plan`.

    Raises
    ------
    InvalidInputError
        Bad answer, poses, mode or planner name; a start or goal no allowed mode can
        stand on (OMPL needs valid ones).
    ImportError
        Without the ``ompl`` package.
    """
    check_planner(planner)
    model = CostModel(length_weight=length_weight, cost_weight=cost_weight, turn_cost=turn_cost,
                      switch_cost=switch_cost)
    problem, status = _problem(answer, start, goal, model, start_mode, goal_mode, modes)
    if status is not None:
        raise InvalidInputError(f"cannot build an OMPL problem: {status.replace('_', ' ')}", field="start"
                                if status == "invalid_start" else "goal")
    return OmplProblem(problem, planner, motion_resolution=motion_resolution, range_m=range_m, goal_bias=goal_bias,
                       rewire_factor=rewire_factor)


def solve(problem: _Problem, kind: str, time_limit: float | None, options: Mapping[str, Any]) -> Plan:
    """Run an OMPL planner on a checked problem (called by :func:`planner_adapters.planning.plan`)."""
    unknown = sorted(set(options) - _OPTIONS)
    if unknown:
        raise InvalidParameterError(f"unknown OMPL option(s): {', '.join(unknown)}; known: "
                                    f"{', '.join(sorted(_OPTIONS))}", field="options")
    t0 = time.perf_counter()
    opts = dict(options)
    simplify, seed = bool(opts.pop("simplify", True)), int(opts.pop("seed", 0))
    op = OmplProblem(problem, kind[len("ompl:"):], **opts)
    setup_s = time.perf_counter() - t0
    result = op.solve(DEFAULT_TIME_LIMIT_S if time_limit is None else time_limit, simplify=simplify, seed=seed)
    result.stats["setup_s"] = setup_s
    return result
