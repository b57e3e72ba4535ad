"""Planner adapters: SRE layers in the forms planners read (nav2, OccupancyGrid, grid_map, PNG).

Adapters read an ``Analysis`` (or a decoded answer with the same layer names) and never
re-derive a layer. They may import :mod:`sre`, never ``service`` or ``api``.

- :mod:`planner_adapters.exports`: nav2 ``costmap_2d`` values, ``nav_msgs/OccupancyGrid``
  data and message dicts, ``grid_map_msgs/GridMap`` message dicts (and back).
- :mod:`planner_adapters.render`: PNG pictures of layers (imports matplotlib on first use).
- :mod:`planner_adapters.planning`: ``plan(answer, start, goal, planner="astar" | "ompl:<name>")``,
  A* on the (x, y, yaw bin, mode) lattice (:mod:`.astar`) or OMPL over SE2 x mode
  (:mod:`.ompl_adapter`), one cost model for both.
- :mod:`planner_adapters.replan`: ``Replanner(answer, goal)``, ``.plan(start)``,
  ``.update(new_answer)``: the same optimum on a changing map, reusing the previous search
  (D* Lite).
"""

from __future__ import annotations

from typing import Any

from .planning import CostModel, Plan, PlanningGrid, path_cost, path_is_feasible, plan, read_answer
from .replan import MapChange, Replanner
from .exports import (NAV2_FREE_SPACE, NAV2_INSCRIBED, NAV2_LETHAL, NAV2_MAX_NON_OBSTACLE, NAV2_NO_INFORMATION,
                      NAV2_TO_OCCUPANCY, OCCUPANCY_UNKNOWN, from_grid_map_msg, nav2_to_cost, to_grid_map_msg,
                      to_nav2_costmap, to_occupancy_grid, to_occupancy_grid_msg)

__all__ = [
    "plan", "Plan", "CostModel", "PlanningGrid", "read_answer", "path_cost", "path_is_feasible",
    "Replanner", "MapChange",
    "NAV2_FREE_SPACE", "NAV2_MAX_NON_OBSTACLE", "NAV2_INSCRIBED", "NAV2_LETHAL", "NAV2_NO_INFORMATION",
    "OCCUPANCY_UNKNOWN", "NAV2_TO_OCCUPANCY", "to_nav2_costmap", "nav2_to_cost", "to_occupancy_grid",
    "to_occupancy_grid_msg", "to_grid_map_msg", "from_grid_map_msg", "render_layer_png", "render_layers",
]

_RENDER = {"render_layer_png", "render_layers"}


def __getattr__(name: str) -> Any:
    """``render_layer_png`` / ``render_layers`` are imported lazily (matplotlib is slow to import)."""
    if name in _RENDER:
        from . import render
        return getattr(render, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
