"""The OMPL adapter (planner_adapters.ompl_adapter) on hand-made layers.

The validity checker, motion validator and objective are checked, through the OMPL
objects, against the reference rules of planner_adapters.planning; the objective is shown
to drive RRT* (a costly band is avoided, a length-only objective crosses it); the guards
against the ompl 2.0.1 traps are exercised. Time limits are small (<= 1 s per solve).
"""

from __future__ import annotations

import doctest
import math
import sys
import time

import numpy as np
import pytest

from planner_adapters.planning import (CostModel, _segment_ok, path_cost, path_is_feasible, plan, read_answer,
                                       segment_cost)
from sre.errors import InvalidInputError, InvalidParameterError

from .test_astar import DOCTEST_FLAGS, answer, crawl_gap_answer, random_answer

ompl = pytest.importorskip("ompl")
from planner_adapters import ompl_adapter  # noqa: E402
from planner_adapters.ompl_adapter import (COST_AWARE, PLANNERS, REFUSED, ObjectiveIgnoredError,  # noqa: E402
                                           build_setup, check_planner)


def band_answer(K=8):
    """10 x 6 m at 0.2 m: open floor, a costly band (cost 0.9) across the middle with no way round
    inside x in [4, 6] except a cheap lane at the top rows, a few cells longer."""
    rows, cols = 30, 50
    f = np.ones((K, rows, cols), bool)
    f[:, [0, -1]] = f[:, :, [0, -1]] = False
    cost = np.full((rows, cols), 0.02)
    cost[:, 20:30] = 0.9
    cost[24:29, 20:30] = 0.02                    # the cheap lane (y in [4.8, 5.8])
    return answer({"walk": f}, {"walk": cost}, resolution=0.2)


def pose_states(op, poses, modes):
    return [op._state(p, m) for p, m in zip(poses, modes)]


# --------------------------------------------------------------------------- names and guards

def test_planner_names_are_checked_and_hanging_ones_refused():
    assert check_planner("RRTstar") == "RRTstar"
    for name in ("PRM", "PRMstar", "LazyPRMstar", "AORRTC", "KPIECE1"):
        with pytest.raises(InvalidInputError, match=f"'{name}' is refused"):
            check_planner(name)
    with pytest.raises(InvalidInputError, match="unknown OMPL planner 'Foo'"):
        check_planner("Foo")
    assert set(COST_AWARE) <= set(PLANNERS) and not set(REFUSED) & set(PLANNERS)


def test_without_the_bindings_ompl_planners_raise_import_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ompl", None)
    with pytest.raises(ImportError, match="pip install ompl"):
        plan(crawl_gap_answer(), (0.5, 0.5, 0.0), (6.5, 0.5, 0.0), planner="ompl:RRTstar")
    assert plan(crawl_gap_answer(), (0.5, 0.5, 0.0), (6.5, 0.5, 0.0)).solved      # A* needs no OMPL


def test_unknown_options_are_refused():
    with pytest.raises(InvalidParameterError, match="unknown OMPL option"):
        plan(crawl_gap_answer(), (0.5, 0.5, 0.0), (6.5, 0.5, 0.0), planner="ompl:RRT", options={"max_nodes": 3})
    with pytest.raises(InvalidParameterError, match="motion_resolution"):
        plan(crawl_gap_answer(), (0.5, 0.5, 0.0), (6.5, 0.5, 0.0), planner="ompl:RRT",
             options={"motion_resolution": 0.8})


def test_a_planner_that_ignores_the_objective_is_caught():
    """The trap of ompl 2.0.1: a path that silently ignores cost/<m>. Simulated by swapping in a
    C++ objective, so the Python motionCost is never called."""
    op = build_setup(band_answer(), (1.0, 3.0, 0.0), (9.0, 3.0, 0.0), "RRTstar")
    op.ss.setOptimizationObjective(op._ob.PathLengthOptimizationObjective(op.si))
    with pytest.raises(ObjectiveIgnoredError, match="never called the objective"):
        op.solve(0.1)


def test_the_objective_is_not_a_state_cost_integral_objective():
    op = build_setup(band_answer(), (1.0, 3.0, 0.0), (9.0, 3.0, 0.0))
    assert isinstance(op.objective, op._ob.OptimizationObjective)
    assert not isinstance(op.objective, op._ob.StateCostIntegralObjective)


# --------------------------------------------------------------------------- the setup

def test_state_space_has_the_grid_bounds_and_the_modes():
    ans = answer({"walk": np.ones((8, 6, 9)), "crawl": np.ones((8, 6, 9))},
                 {"walk": np.zeros((6, 9)), "crawl": np.zeros((6, 9))}, resolution=0.25, origin=(-1.0, 2.0),
                 modes=["walk", "crawl"])
    op = build_setup(ans, (-0.5, 2.5, 0.0), (1.0, 3.0, 0.0))
    assert op.compound and op.space.getSubspaceCount() == 2
    b = op.space.getSubspace(0).getBounds()
    assert (b.low[0], b.high[0], b.low[1], b.high[1]) == pytest.approx((-1.0, 1.25, 2.0, 3.5))
    assert op.ss.getProblemDefinition().getStartStateCount() == 2          # both modes stand at the start
    single = build_setup(ans, (-0.5, 2.5, 0.0), (1.0, 3.0, 0.0), modes=["crawl"])
    assert not single.compound and single.grid.modes == ("crawl",)
    no_switch = build_setup(ans, (-0.5, 2.5, 0.0), (1.0, 3.0, 0.0), start_mode="walk", switch_cost=math.inf)
    assert no_switch.grid.modes == ("walk",)                                  # nothing to switch to


@pytest.mark.parametrize("seed", range(3))
def test_validity_checker_matches_the_layers(seed):
    rng = np.random.default_rng(seed)
    ans = random_answer(seed, rows=8, cols=10, K=16, resolution=0.1)
    g = read_answer(ans)
    s, t = np.argwhere(g.feasible[0])[[0, -1]]
    op = build_setup(ans, (*g.centres([s[1]], [s[2]])[0], s[0] * g.bin_width),
                     (*g.centres([t[1]], [t[2]])[0], t[0] * g.bin_width), start_mode="walk", goal_mode="walk")
    x0, x1, y0, y1 = g.bounds
    poses = np.column_stack([rng.uniform(x0 - 0.1, x1 + 0.1, 400), rng.uniform(y0 - 0.1, y1 + 0.1, 400),
                             rng.uniform(-4, 4, 400)])
    modes = rng.integers(0, 2, 400)
    states = pose_states(op, poses, modes)
    got = [op.si.isValid(st) for st in states]
    want = g.feasible_at(poses[:, :2], poses[:, 2], modes)
    assert got == want.tolist()
    assert all(type(op._is_valid(st)) is bool for st in states[:10])         # np.bool_ would raise bad_cast


@pytest.mark.parametrize("seed", range(3))
def test_motion_validator_and_objective_match_the_reference_rules(seed):
    rng = np.random.default_rng(10 + seed)
    ans = random_answer(seed, rows=10, cols=12, K=8, p_open=0.9, resolution=0.1)
    g = read_answer(ans)
    model = CostModel(cost_weight=3.0, turn_cost=0.2, switch_cost=0.7)
    s, t = np.argwhere(g.feasible[0])[[0, -1]]
    op = build_setup(ans, (*g.centres([s[1]], [s[2]])[0], 0.0 + s[0] * g.bin_width),
                     (*g.centres([t[1]], [t[2]])[0], t[0] * g.bin_width), start_mode="walk", goal_mode="walk",
                     cost_weight=3.0, turn_cost=0.2, switch_cost=0.7)
    x0, x1, y0, y1 = g.bounds
    n = 300
    a = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), rng.uniform(-np.pi, np.pi, n)])
    step = rng.uniform(0, 0.6, n)[:, None] * np.column_stack([np.cos(ang := rng.uniform(0, 6.3, n)), np.sin(ang)])
    b = np.column_stack([np.clip(a[:, :2] + step, [x0, y0], [x1 - 1e-9, y1 - 1e-9]), rng.uniform(-np.pi, np.pi, n)])
    b[: n // 5, :2] = a[: n // 5, :2]                                              # turns and switches in place
    ma, mb = rng.integers(0, 2, n), rng.integers(0, 2, n)
    sa, sb = pose_states(op, a, ma), pose_states(op, b, mb)
    valid = [op.motion_validator.checkMotion(p, q) for p, q in zip(sa, sb)]
    assert valid == [_segment_ok(g, p, q, int(u), int(v)) for p, q, u, v in zip(a, b, ma, mb)]
    assert 0 < sum(valid) < n
    got = np.array([op.objective.motionCost(p, q).value() for p, q in zip(sa, sb)])
    want = np.array([segment_cost(g, model, p, q, int(u), int(v)) for p, q, u, v in zip(a, b, ma, mb)])
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
    lower = np.array([op.objective.motionCostHeuristic(p, q).value() for p, q in zip(sa, sb)])
    assert np.all(lower <= got + 1e-12)
    rate = op.objective.stateCost(sa[0]).value()
    c = g.cost_at(a[:1, :2], ma[:1])[0]
    assert rate == pytest.approx(1.0 + 3.0 * c) if np.isfinite(c) else math.isinf(rate)


def test_objective_scores_an_astar_path_at_its_cost():
    """The same cost function: OMPL's motionCost summed along A*'s path is A*'s cost."""
    ans = band_answer()
    g = read_answer(ans)
    start, goal = (1.1, 3.1, 0.0), (9.1, 3.1, math.pi / 2)          # cell centres, bin centres
    a = plan(ans, start, goal)
    op = build_setup(ans, start, goal)
    m = [g.mode_index(x) for x in a.modes]
    states = pose_states(op, a.waypoints, m)
    total = sum(op.objective.motionCost(p, q).value() for p, q in zip(states[:-1], states[1:]))
    assert total == pytest.approx(a.cost, rel=1e-9)
    assert all(op.motion_validator.checkMotion(p, q) for p, q in zip(states[:-1], states[1:]))


def test_callbacks_per_second():
    op = build_setup(band_answer(), (1.0, 3.0, 0.0), (9.0, 3.0, 0.0))
    rates = op.measure_rates(n=3000)
    assert rates["validity_per_s"] > 50_000, rates
    assert rates["motion_per_s"] > 5_000 and rates["cost_per_s"] > 5_000, rates


# --------------------------------------------------------------------------- planning

def lane_length(p):
    """Length [m] of a plan's waypoints inside the costly band."""
    x, y = p.waypoints[:, 0], p.waypoints[:, 1]
    inside = (x > 4.0) & (x < 6.0) & (y < 4.8)
    seg = np.hypot(np.diff(x), np.diff(y))
    return float(seg[inside[:-1] & inside[1:]].sum())


def test_the_cost_objective_drives_rrtstar():
    ans = band_answer()
    start, goal = (1.0, 3.0, 0.0), (9.0, 3.0, 0.0)
    a_cost, a_len = plan(ans, start, goal), plan(ans, start, goal, cost_weight=0.0)
    aware = plan(ans, start, goal, planner="ompl:RRTstar", time_limit=1.0)
    length_only = plan(ans, start, goal, planner="ompl:RRTstar", time_limit=0.5, cost_weight=0.0)
    assert lane_length(a_cost) == 0.0 and lane_length(a_len) > 1.5                # what the lattice says
    assert aware.solved and lane_length(aware) < 0.3, aware.stats
    assert length_only.solved and lane_length(length_only) > 1.5, length_only.stats
    assert aware.stats["cost_calls"] > 1000
    assert aware.cost <= 1.15 * a_cost.cost
    assert path_is_feasible(ans, aware.waypoints, aware.modes)
    assert path_cost(ans, aware.waypoints, aware.modes) == pytest.approx(aware.cost, rel=1e-9)


def test_rrtstar_switches_modes_through_a_crawl_only_gap():
    walk = np.ones((8, 5, 21), bool)
    walk[:, :, 8:13] = False
    walk[:, [0, -1]] = walk[:, :, [0, -1]] = False
    crawl = walk.copy()
    crawl[:, 1:4, 8:13] = True
    cost = {"walk": np.full((5, 21), 0.05), "crawl": np.full((5, 21), 0.1)}
    ans = answer({"walk": walk, "crawl": crawl}, cost, resolution=0.25, modes=["walk", "crawl"])
    start, goal = (0.6, 0.6, 0.0), (4.6, 0.6, 0.0)
    p = plan(ans, start, goal, planner="ompl:RRTstar", time_limit=0.5, start_mode="walk", goal_mode="walk")
    assert p.solved and p.modes[0] == p.modes[-1] == "walk" and p.mode_switches >= 2
    x = p.waypoints[:, 0]
    assert set(np.asarray(p.modes)[(x > 2.0) & (x < 3.25)]) == {"crawl"}
    assert path_is_feasible(ans, p.waypoints, p.modes)
    g = read_answer(ans)
    steps = np.hypot(*np.diff(p.waypoints[:, :2], axis=0).T)
    assert steps.max() <= g.resolution + 1e-9                                  # densified to <= one cell
    switch = [q for q in range(len(p.modes) - 1) if p.modes[q] != p.modes[q + 1]]
    assert all(steps[q] == 0.0 for q in switch)                                # the switch point twice
    blocked = plan(ans, start, goal, planner="ompl:RRTstar", time_limit=0.3, start_mode="walk", goal_mode="walk",
                   switch_cost=math.inf)
    assert not blocked.solved and blocked.status == "timeout"


@pytest.mark.parametrize("planner", ["RRT", "RRTConnect", "BITstar", "InformedRRTstar"])
def test_other_planners_run(planner):
    ans = band_answer()
    p = plan(ans, (1.0, 3.0, 0.0), (9.0, 3.0, 0.0), planner=f"ompl:{planner}", time_limit=1.0)
    assert p.solved and p.planner == f"ompl:{planner}" and path_is_feasible(ans, p.waypoints, p.modes)
    assert p.cost == pytest.approx(path_cost(ans, p.waypoints, p.modes), rel=1e-9)


def test_a_wall_gives_no_solution_within_the_time_limit():
    f = np.ones((8, 10, 10), bool)
    f[:, :, 5] = False
    ans = answer({"walk": f}, {"walk": np.zeros((10, 10))}, resolution=0.2)
    t0 = time.perf_counter()
    p = plan(ans, (0.3, 1.0, 0.0), (1.7, 1.0, 0.0), planner="ompl:RRTstar", time_limit=0.3)
    assert (p.solved, p.status, p.cost, p.waypoints.shape) == (False, "timeout", math.inf, (0, 3))
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize("yaw", [math.pi, -math.pi, 3 * math.pi])
def test_a_start_and_goal_facing_minus_x_are_valid(yaw):
    """Yaw pi (facing -x) is a valid heading: OMPL's SO2 range is [-pi, pi), so pi must be sent as -pi."""
    ans = band_answer()
    p = plan(ans, (9.0, 3.0, yaw), (1.0, 3.0, yaw), planner="ompl:RRTstar", time_limit=1.0)   # seeded; 0.3 s timed out once on a slow CI VM
    assert p.solved and path_is_feasible(ans, p.waypoints, p.modes)
    assert abs(math.remainder(p.waypoints[0, 2] - math.pi, 2 * math.pi)) < 1e-9


def test_build_setup_refuses_a_start_no_mode_stands_on():
    f = np.ones((4, 3, 3))
    f[:, 0, 0] = 0
    with pytest.raises(InvalidInputError, match="invalid start"):
        build_setup(answer({"walk": f}, {"walk": np.zeros((3, 3))}, resolution=1.0), (0.5, 0.5, 0.0), (2.5, 2.5, 0.0))


def test_doctests():
    result = doctest.testmod(ompl_adapter, optionflags=DOCTEST_FLAGS)
    assert result.failed == 0 and result.attempted > 0
