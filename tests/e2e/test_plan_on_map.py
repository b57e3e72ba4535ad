"""Planning on a terrain map: back to a goal only earlier scans saw (behind the robot, in its blind zone).

The robot drives 6 m down a corridor scanning every 0.5 m; the goal is 1 m from where it
started. The last scan sees nothing of the floor within 2.9 m of the robot and nothing
near the goal, so one scan cannot plan there; the map can, through cells it knows.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from planner_adapters.planning import path_is_feasible, plan
from sre.layers import world_to_cell
from sre.mapping import TerrainMap
from tests.courses import corridor, drive, straight_poses

needs_ompl = pytest.mark.skipif(importlib.util.find_spec("ompl") is None,
                                reason="the `ompl` Python bindings are not installed")
START = (6.0, 0.0, math.pi)            # the final pose, turned round
GOAL = (1.0, 0.0, math.pi)


@pytest.fixture(scope="module")
def drove():
    m = TerrainMap(size=(16.0, 16.0), resolution=0.1, yaw_bins=16)
    last = None
    for points, kw in drive(corridor(), straight_poses(0.0, 6.0, 0.5)).updates():
        last = m.update(points, **kw)
    return m, last


def _known_along(grid, layers, waypoints) -> bool:
    ij = world_to_cell(grid, waypoints[:, :2])
    return bool(np.all(ij >= 0) and layers["known"][ij[:, 0], ij[:, 1]].all())


def test_one_scan_cannot_plan_back_to_the_goal(drove):
    _, last = drove
    p = plan(last, START, GOAL, planner="astar")
    assert not p.solved and p.status in ("invalid_start", "invalid_goal")


@pytest.mark.parametrize("planner", ["astar", pytest.param("ompl:RRTstar", marks=needs_ompl)])
def test_the_map_plans_back_through_known_cells(drove, planner):
    m, _ = drove
    p = plan(m, START, GOAL, planner=planner, time_limit=2.0)
    assert p.solved, p.status
    assert path_is_feasible(m, p.waypoints, p.modes)
    assert _known_along(m.grid, m.layers, p.waypoints)
    assert np.abs(p.waypoints[:, 1]).max() < 1.5 - 0.36        # between the walls, the body inside them
    assert p.length_m == pytest.approx(5.0, rel=0.25 if planner != "astar" else 0.05)
