"""The README's real-scan figures (``examples/real_scans.py``): KITTI and nuScenes with the sensor named.

Skipped when ``../shared/data`` is absent (a fresh clone): the suite never needs the scans.
The check classifies road and obstacle cells from the raw returns (a RANSAC ground plane and
the height spread of 3 x 3 cell blocks), without the mesh or the layers.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from sre.io import read_scan

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "real_scans.py"


def _example():
    spec = importlib.util.spec_from_file_location("real_scans", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("fname,columns,height,sensor", [("kitti_000008.bin", 4, 1.73, "hdl64"),
                                                         ("nuscenes_lidar_top.pcd.bin", 5, 1.8, "hdl32")])
def test_named_sensor_knows_the_road_and_keeps_off_cars_and_walls(fname, columns, height, sensor):
    path = DATA / fname
    if not path.is_file():
        pytest.skip(f"{path} absent")
    rs = _example()
    pts = read_scan(path, bin_columns=columns).points
    named = rs.check_frame(pts, height, sensor)
    assert named["road_cells"] > 1000 and named["obstacle_cells"] > 1000
    assert named["road_known"] >= 0.97 and named["road_walkable"] >= 0.75
    assert named["obstacle_not_walkable"] >= 0.95
    assert named["plane_tilt_deg"] < 5.0
    paper = rs.check_frame(pts, height, None, {"mesh_rule": "alpha"})
    assert paper["road_known"] < 0.5                                # what a hand-set alpha was needed for
