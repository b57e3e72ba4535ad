"""scan -> service -> layers -> plan, on synthetic terrain whose truth we know (tests/e2e/terrains.py).

Each scene is scanned once by a depth camera high above it, analysed through a live server
(or ``sre.analyze`` when the service cannot be imported, see conftest.py), and planned on
with A* and with OMPL's RRT* (2 s). Plans are checked against the layers (every waypoint
feasible in its mode and yaw bin) and against the scene's truth (ground slope, where the
rough patch and the roof are), never against a previous run.
"""

from __future__ import annotations

import importlib.util
import math
from types import SimpleNamespace

import numpy as np
import pytest

from planner_adapters.planning import plan
from sre.layers import world_to_cell, yaw_to_bin

from . import terrains

HAS_OMPL = importlib.util.find_spec("ompl") is not None
needs_ompl = pytest.mark.skipif(not HAS_OMPL, reason="the `ompl` Python bindings are not installed")
OMPL_BUDGET_S = 2.0
OMPL = "ompl:RRTstar"
WALK_MAX_SLOPE_DEG, CRAWL_MAX_SLOPE_DEG = 30.0, 20.0     # sre.robot.default_robot()
TUNNEL_MODES = {"start_mode": "walk", "goal_mode": "walk"}


def _get(answer, key):
    return answer[key] if isinstance(answer, dict) else getattr(answer, key)


def feasible_in_layers(answer, p) -> np.ndarray:
    """Per waypoint: ``feasible/<mode>[bin(yaw), cell(x, y)] == 1``, read straight from the answer."""
    grid, layers = _get(answer, "grid"), _get(answer, "layers")
    ij = world_to_cell(grid, p.waypoints[:, :2])
    k = yaw_to_bin(p.waypoints[:, 2], grid["yaw_bins"])
    return np.array([ij[q, 0] >= 0 and layers[f"feasible/{m}"][k[q], ij[q, 0], ij[q, 1]] == 1
                     for q, m in enumerate(p.modes)])


def dense(p, step=0.02):
    """Points every `step` m along a plan, with the mode of the segment's half they lie in."""
    pts, modes = [], []
    for q in range(len(p.waypoints) - 1):
        a, b = p.waypoints[q, :2], p.waypoints[q + 1, :2]
        n = max(1, math.ceil(np.hypot(*(b - a)) / step))
        t = np.arange(n) / n
        pts.append(a + t[:, None] * (b - a))
        modes += [p.modes[q] if s < 0.5 else p.modes[q + 1] for s in t]
    pts.append(p.waypoints[-1:, :2])
    modes.append(p.modes[-1])
    return np.concatenate(pts), np.asarray(modes)


def length_where(p, mask_fn) -> float:
    pts, _ = dense(p)
    inside = mask_fn(pts)
    return float(np.hypot(*np.diff(pts, axis=0).T)[inside[:-1] & inside[1:]].sum())


def plans(analyze_terrain, terrain, **kw):
    answer = analyze_terrain(terrain)
    astar = plan(answer, terrain.start, terrain.goal, **kw)
    ompl = plan(answer, terrain.start, terrain.goal, planner=OMPL, time_limit=OMPL_BUDGET_S, **kw) if HAS_OMPL \
        else None
    return SimpleNamespace(terrain=terrain, answer=answer, astar=astar, ompl=ompl)


@pytest.fixture(scope="module")
def ramps(analyze_terrain):
    return plans(analyze_terrain, terrains.ramps())


@pytest.fixture(scope="module")
def rough(analyze_terrain):
    return plans(analyze_terrain, terrains.rough())


@pytest.fixture(scope="module")
def tunnel(analyze_terrain):
    return plans(analyze_terrain, terrains.tunnel(), **TUNNEL_MODES)


def planners(case):
    return [p for p in (case.astar, case.ompl) if p is not None]


# --------------------------------------------------------------------------- the scenes

def test_the_answer_comes_through_the_live_server_when_there_is_one(analyze_terrain, ramps):
    served = importlib.util.find_spec("service") is not None and analyze_terrain.via.startswith("http")
    assert type(ramps.answer).__name__ == ("AnalyzeResult" if served else "Analysis")
    grid = _get(ramps.answer, "grid")
    assert grid["shape"] == [74, 84] and grid["yaw_bins"] == 16


def test_steep_ramp_both_planners_detour_over_the_gentle_one(ramps):
    ter = ramps.terrain
    straight = np.linspace(ter.start[:2], ter.goal[:2], 500)
    assert terrains.ground_slope_deg(ter, straight).max() > WALK_MAX_SLOPE_DEG        # the short way is too steep
    x0, x1, y0, y1 = ter.scene.truth["gentle"]
    for p in planners(ramps):
        assert p.solved, (p.planner, p.status)
        assert feasible_in_layers(ramps.answer, p).all(), p.planner
        pts, modes = dense(p)
        slope = terrains.ground_slope_deg(ter, pts)
        limit = np.where(modes == "crawl", CRAWL_MAX_SLOPE_DEG, WALK_MAX_SLOPE_DEG)
        assert np.all(slope <= limit), (p.planner, slope.max())                       # the truth, not the layers
        on_gentle = (pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)
        assert on_gentle.sum() * 0.02 > 1.0, p.planner                                # it climbs the gentle ramp


def test_rough_patch_cost_aware_plans_avoid_it_length_only_ones_cross(rough):
    ter, answer = rough.terrain, rough.answer
    inside = lambda pts: terrains.in_rough_patch(ter, pts)  # noqa: E731
    for p in planners(rough):
        assert p.solved and feasible_in_layers(answer, p).all(), p.planner
        # A* is exact; RRT* is randomised and anytime (its 2 s budget): over 54 runs here its path
        # spent 0 m on the 2 m patch in 28 of them, up to 0.42 m in the rest (3 of 30 over 0.3 m on
        # an idle machine, 2026-12-24), against more than 1.5 m for the length-only plans below.
        limit = 0.3 if p.planner == "astar" else 0.8
        assert length_where(p, inside) < limit, (p.planner, length_where(p, inside))
    length_only = [plan(answer, ter.start, ter.goal, cost_weight=0.0)]
    if HAS_OMPL:
        length_only.append(plan(answer, ter.start, ter.goal, planner=OMPL, time_limit=1.0, cost_weight=0.0))
    for p in length_only:
        assert p.solved and feasible_in_layers(answer, p).all(), p.planner
        assert length_where(p, inside) > 1.5, (p.planner, length_where(p, inside))   # straight through
    assert rough.astar.length_m > 1.05 * length_only[0].length_m                     # the detour is longer


def test_low_tunnel_switches_to_crawl_inside_and_back_to_walk(tunnel):
    ter, answer = tunnel.terrain, tunnel.answer
    roof = lambda pts: terrains.under_roof(ter, pts)  # noqa: E731
    for p in planners(tunnel):
        assert p.solved and feasible_in_layers(answer, p).all(), p.planner
        pts, modes = dense(p)
        assert set(modes[roof(pts)]) == {"crawl"}, p.planner
        assert roof(pts).sum() * 0.02 > 1.0, p.planner                  # it goes under the roof
        assert p.modes[0] == p.modes[-1] == "walk" and p.mode_switches % 2 == 0 and p.mode_switches >= 2
    assert tunnel.astar.mode_switches == 2


def test_low_tunnel_with_a_prohibitive_switch_cost_takes_the_long_way(tunnel):
    ter, answer = tunnel.terrain, tunnel.answer
    wall_end = ter.scene.truth["wall"][2]
    runs = [plan(answer, ter.start, ter.goal, switch_cost=math.inf, **TUNNEL_MODES)]
    if HAS_OMPL:
        runs.append(plan(answer, ter.start, ter.goal, planner=OMPL, time_limit=1.5, switch_cost=math.inf,
                         **TUNNEL_MODES))
    for p in runs:
        assert p.solved, (p.planner, p.status)
        assert set(p.modes) == {"walk"} and feasible_in_layers(answer, p).all(), p.planner
        assert np.abs(p.waypoints[:, 1]).max() > wall_end, p.planner       # round the end of the wall
        assert length_where(p, lambda pts: terrains.under_roof(ter, pts)) == 0.0
    assert runs[0].cost > tunnel.astar.cost


def test_low_tunnel_in_a_wall_across_the_grid_has_no_walk_only_way(analyze_terrain):
    ter = terrains.tunnel(wall_half_length=5.0)        # beyond the grid's |y| <= 4.2
    answer = analyze_terrain(ter)
    assert plan(answer, ter.start, ter.goal, **TUNNEL_MODES).mode_switches == 2
    blocked = plan(answer, ter.start, ter.goal, switch_cost=math.inf, **TUNNEL_MODES)
    assert (blocked.solved, blocked.status) == (False, "no_path")
    if HAS_OMPL:
        p = plan(answer, ter.start, ter.goal, planner=OMPL, time_limit=0.5, switch_cost=math.inf, **TUNNEL_MODES)
        assert (p.solved, p.status) == (False, "timeout")


def test_wall_without_a_gap_no_path_within_the_time_limit(analyze_terrain):
    ter = terrains.full_wall()
    answer = analyze_terrain(ter)
    a = plan(answer, ter.start, ter.goal, time_limit=1.0)
    assert (a.solved, a.status, a.cost, a.waypoints.shape) == (False, "no_path", math.inf, (0, 3))
    assert a.time_s < 1.0
    if HAS_OMPL:
        o = plan(answer, ter.start, ter.goal, planner=OMPL, time_limit=0.5)
        assert (o.solved, o.status, o.cost) == (False, "timeout", math.inf)
        assert o.time_s < 1.5


@needs_ompl
@pytest.mark.parametrize("scene", ["ramps", "rough", "tunnel"])
def test_ompl_is_within_15_percent_of_the_astar_optimum(scene, request):
    case = request.getfixturevalue(scene)
    assert case.astar.solved and case.ompl.solved
    ratio = case.ompl.cost / case.astar.cost
    assert ratio <= 1.15, (f"{scene}: A* {case.astar.cost:.3f}, RRT* {case.ompl.cost:.3f} in {OMPL_BUDGET_S} s",
                           case.ompl.stats)
