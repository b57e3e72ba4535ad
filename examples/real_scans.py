"""Real vehicle scans through ``sre.analyze`` with the sensor named, checked without the SRE layers.

::

    python examples/real_scans.py [--data ../shared/data] [--json]

Frames (``../shared/data``; non-commercial licences, not part of this repository): KITTI
``kitti_000008.bin`` (Velodyne HDL-64E, 1.73 m above the road, cropped to the camera's view)
and nuScenes ``nuscenes_lidar_top.pcd.bin`` (Velodyne HDL-32E, about 1.8 m up, 360°). Each is
analysed on a 40 m x 40 m grid at 0.1 m around the vehicle, with ``sensor=`` named, without a
name (estimated from the returns) and with the paper's single α (``mesh_rule="alpha"``).

The cells are classified by a check of our own from the raw returns, using neither the mesh
nor the layers. A **ground plane** is fitted by RANSAC (seeded; normal within 10° of
vertical, inliers within 8 cm, refined by least squares on them). A **road cell** holds
returns only within ±0.1 m of that plane, spanning less than 0.1 m in height, and its 3 x 3
block of cells holds nothing 0.25 m or more above the block's lowest return (no vertical
structure next to it). An **obstacle cell** (cars, walls, poles, vegetation) holds a return
0.25 m to 1.5 m above the lowest return of its 3 x 3 block (0.3 m x 0.3 m): something
vertical, low enough that a walking body (1.72 m) cannot pass under it. Flat ground that
is raised above the plane (a sidewalk, a slope) is neither. Reported: the share of road
cells that the layers call known (``known``) and walk-traversable (``feasible/walk`` at some
heading), and the share of obstacle cells that are *not* walk-traversable.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

import sre
from sre.io import read_scan
from sre.layers import world_to_cell

FRAMES = (("kitti_000008.bin", 4, 1.73, "hdl64"), ("nuscenes_lidar_top.pcd.bin", 5, 1.8, "hdl32"))
GRID = {"size": [40.0, 40.0], "resolution": 0.1}
ROAD_BAND_M = 0.1                 # a road return lies within this of the ground plane
OBSTACLE_BAND_M = (0.25, 1.5)     # an obstacle return lies this far above it


def ground_plane(points: np.ndarray, sensor_height: float, seed: int = 0, iterations: int = 400
                 ) -> tuple[np.ndarray, float]:
    """(n, d) of the plane ``n . p + d = 0`` (n up, unit) fitted by RANSAC to points in the base frame [m]."""
    rng = np.random.default_rng(seed)
    low = points[(points[:, 2] < 0.6 * sensor_height) & (np.hypot(points[:, 0], points[:, 1]) < 30.0)]
    best, best_count = (np.array([0.0, 0.0, 1.0]), 0.0), -1
    for _ in range(iterations):
        a, b, c = low[rng.choice(len(low), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-9:
            continue
        n = n / np.linalg.norm(n) * np.sign(n[2] or 1.0)
        if n[2] < np.cos(np.radians(10.0)):
            continue
        d = -float(n @ a)
        count = int((np.abs(low @ n + d) < 0.08).sum())
        if count > best_count:
            best, best_count = (n, d), count
    n, d = best
    inl = low[np.abs(low @ n + d) < 0.08]
    centre = inl.mean(axis=0)
    n = np.linalg.svd(inl - centre)[2][-1]
    n = n * np.sign(n[2])
    return n, -float(n @ centre)


def classify(points_base: np.ndarray, grid: dict[str, Any], sensor_height: float
             ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """(road, obstacle) boolean (rows, cols) masks of the grid from the raw points (module docstring)."""
    from scipy.ndimage import maximum_filter, minimum_filter

    n, d = ground_plane(points_base, sensor_height)
    h = points_base @ n + d                                        # height above the ground plane [m]
    ij = world_to_cell(grid, points_base[:, :2])
    inside = ij[:, 0] >= 0
    rows, cols = grid["shape"]
    flat = ij[inside, 0] * cols + ij[inside, 1]
    h = h[inside]
    lo = np.full(rows * cols, np.inf)
    hi = np.full(rows * cols, -np.inf)
    np.minimum.at(lo, flat, h)
    np.maximum.at(hi, flat, h)
    lo, hi = lo.reshape(rows, cols), hi.reshape(rows, cols)
    block_lo = minimum_filter(lo, size=3, mode="constant", cval=np.inf)      # the cell and its 8 neighbours
    block_hi = maximum_filter(hi, size=3, mode="constant", cval=-np.inf)
    has = np.isfinite(lo)
    vertical = block_hi - block_lo >= OBSTACLE_BAND_M[0]
    road = has & (np.abs(lo) <= ROAD_BAND_M) & (hi - lo < ROAD_BAND_M) & ~vertical
    above = np.zeros((rows, cols), dtype=bool)             # a return 0.25 .. 1.5 m above the block's lowest
    rel = h - block_lo.reshape(-1)[flat]
    np.logical_or.at(above.reshape(-1), flat, (rel >= OBSTACLE_BAND_M[0]) & (rel <= OBSTACLE_BAND_M[1]))
    obstacle = has & vertical & above
    tilt = float(np.degrees(np.arccos(min(1.0, abs(n[2])))))
    return road, obstacle, {"plane_tilt_deg": tilt, "plane_z_m": -d / n[2]}


def check_frame(points: np.ndarray, sensor_height: float, sensor: str | None, params: dict[str, Any] | None = None
                ) -> dict[str, Any]:
    """Analyse one frame and score its layers against :func:`classify`."""
    mount = {"position": [0.0, 0.0, sensor_height], "rpy": [0.0, 0.0, 0.0]}
    a = sre.analyze(points, sensor_to_base=mount, sensor=sensor, params=params, grid=GRID)
    base = points[:, :3] + np.array([0.0, 0.0, sensor_height])
    road, obstacle, plane = classify(base[np.isfinite(base).all(axis=1)], a.grid, sensor_height)
    known = a.layers["known"] == 1
    walk = a.layers["feasible/walk"].any(axis=0)
    return {"sensor_model": a.sensor.summary(), "road_cells": int(road.sum()), "obstacle_cells": int(obstacle.sum()),
            "road_known": float(known[road].mean()), "road_walkable": float(walk[road].mean()),
            "obstacle_not_walkable": float(1.0 - walk[obstacle].mean()),
            "ground_area_lt10": a.report["slope"]["area_fraction"]["lt10"],
            "total_ms": a.report["timings_ms"]["total"], **plane}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared" / "data")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    results = {}
    for fname, columns, height, name in FRAMES:
        path = args.data / fname
        if not path.is_file():
            print(f"skipped: {path} absent", file=sys.stderr)
            continue
        pts = read_scan(path, bin_columns=columns).points
        for label, sensor, params in ((f"sensor={name}", name, None), ("no name", None, None),
                                      ("paper alpha 0.2", None, {"mesh_rule": "alpha"})):
            results[f"{fname} [{label}]"] = check_frame(pts, height, sensor, params)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"{'frame [analysis]':<48}{'road cells':>11}{'known':>8}{'walk':>8}{'obstacle':>10}{'not walk':>10}")
    for key, r in results.items():
        print(f"{key:<48}{r['road_cells']:>11d}{r['road_known']:>8.1%}{r['road_walkable']:>8.1%}"
              f"{r['obstacle_cells']:>10d}{r['obstacle_not_walkable']:>10.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
