"""The layer truths of the issue, end to end: ray-cast scenes -> ``sre.analyze`` -> layers.

Each scene knows its truth (``scene.truth``); each sensor pose is picked so that the feature
is densely seen (a depth camera over or in front of it). "Interior" cells are known cells
whose 8 neighbours are known too: a cell at the border of what was seen holds a sliver of
mesh and is always covered, with its unknown neighbours, by any footprint larger than a cell.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import sre
from planner_adapters import to_nav2_costmap, to_occupancy_grid
from sre.layers import world_to_cell
from sre.robot import Mode, RobotProfile, default_robot

scenes = pytest.importorskip("sre.scenes")
if not hasattr(sre, "analyze"):
    pytest.skip("sre.analyze is not available", allow_module_level=True)


def analyse(scene, eye, target, *, up=(0.0, 0.0, 1.0), camera=None, robot=None, seed=0):
    scan = scene.scan(camera or scenes.DepthCamera(), sensor_to_base=scenes.look_at(eye, target, up), seed=seed,
                      with_seen_area=False)
    return sre.analyze(scan.points, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base, robot=robot)


def centres(a):
    rows, cols = a.grid["shape"]
    ox, oy = a.grid["origin"]
    r = a.grid["resolution"]
    return np.meshgrid(ox + (np.arange(cols) + 0.5) * r, oy + (np.arange(rows) + 0.5) * r, indexing="xy")


def interior(a):
    return ndimage.binary_erosion(a.layers["known"] == 1, np.ones((3, 3)), border_value=0)


def test_ramp_20_deg_slope_within_1_deg():
    scene = scenes.ramp(20.0, start_x=1.0, length=4.0, width=4.0)
    a = analyse(scene, (3.0, 0.0, 3.0), (3.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))   # straight down, wide axis along x
    x, y = centres(a)
    t = scene.truth
    on_ramp = interior(a) & (x > t["start_x"] + 0.2) & (x < t["start_x"] + t["length"] - 0.2) \
        & (np.abs(y) < t["width"] / 2 - 0.2)
    assert on_ramp.sum() > 500
    assert np.all(np.abs(a.layers["slope_deg"][on_ramp] - 20.0) < 1.0)


def test_flat_floor_step_below_1_cm():
    a = analyse(scenes.flat_floor(), (2.0, 0.0, 2.0), (2.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    inner = interior(a)
    assert inner.sum() > 500
    assert np.all(a.layers["step"][inner] < 0.01)
    assert np.all(a.layers["slope_deg"][inner] < 1.0)
    assert np.all(np.abs(a.layers["elevation"][inner]) < 0.01)


def test_step_015_reads_its_height_and_blocks_a_low_stepper():
    scene = scenes.step(0.15, x=2.0)
    low = Mode("low", (-0.15, -0.15, 0.0), (0.15, 0.15, 0.5), max_step=0.1)
    a = analyse(scene, (0.8, 0.0, 1.2), (2.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),        # the riser in view
                robot=RobotProfile((low,) + default_robot().modes))
    x, y = centres(a)
    inner = interior(a)
    j_lo, j_hi = (int(np.argmin(np.abs(x[0] - c))) for c in (1.95, 2.05))   # the columns meeting at x = 2.0
    rows = inner[:, j_lo] & inner[:, j_hi]
    assert rows.sum() > 10
    at_edge = np.maximum(a.layers["step"][rows, j_lo], a.layers["step"][rows, j_hi])
    assert np.all(np.abs(at_edge - 0.15) < 0.02)
    # "low" (max step 0.1 m, footprint radius 0.15 m) stands nowhere across the edge ...
    near = (a.layers["known"] == 1) & (np.abs(x - scene.truth["x"]) < 0.2)
    assert not a.layers["feasible/low"][:, near].any()
    # ... and on both levels away from it.
    for side in (1.6, 2.4):
        i, j = world_to_cell(a.grid, [[side + 0.05, 0.05]])[0]
        assert a.layers["feasible/low"][:, i, j].all(), side


def test_table_floor_under_it_clearance_walk_and_crawl():
    scene = scenes.table(height=0.75, size=(2.0, 1.6), center=(2.5, 0.0))
    a = analyse(scene, (0.5, 0.0, 0.35), (2.5, 0.0, 0.2),                       # low: floor and underside in view
                camera=scenes.DepthCamera(width=240, height=180))
    L = a.layers
    x, y = centres(a)
    under = (np.abs(x - 2.5) < 0.85) & (np.abs(y) < 0.65)                   # inside the legs
    assert np.all(L["known"][under] == 1)
    assert np.all(np.abs(L["elevation"][under]) < 0.01)                      # the floor, not the top
    clearance = scene.truth["clearance"]                                      # top 0.75 m, 0.04 m thick
    assert np.all(np.abs(L["clearance"][under] - clearance) < a.params.voxel_size)
    assert not L["feasible/walk"][:, under].any()                             # 1.72 m body
    i, j = world_to_cell(a.grid, [[2.55, 0.05]])[0]
    assert L["feasible/crawl"][:, i, j].any() and L["mode"][i, j] == 1        # 0.6 m body, below 0.7 m
    # Cells never seen (behind the camera) stay unknown in every form.
    behind = x < 0.0
    assert np.all(L["known"][behind] == 0) and np.isnan(L["cost"][behind]).all()
    assert np.all(to_nav2_costmap(L["cost"], L["known"])[behind] == 255)
    assert np.all(to_occupancy_grid(L["cost"], L["known"])[behind] == -1)


def test_corridor_09_yaw_bins_matter():
    scene = scenes.corridor(width=0.9, length=6.0, start_x=0.5)
    narrow = Mode("narrow", (-0.6, -0.25, 0.0), (0.6, 0.25, 1.0))              # 1.2 m long, 0.5 m wide
    a = analyse(scene, (2.5, 0.0, 2.5), (2.5, 0.0, 0.0), up=(0.0, 1.0, 0.0), robot=RobotProfile((narrow,)))
    F = a.layers["feasible/narrow"]
    n = a.grid["yaw_bins"]
    x, y = centres(a)
    middle = (np.abs(y) < 0.2) & (x > 1.0) & (x < 4.0)
    assert F[0][middle].all() and F[n // 2][middle].all()                   # along the corridor
    assert not F[n // 4].any() and not F[3 * n // 4].any()                  # across it
    assert not F[:, np.abs(y) > 0.2].any()
