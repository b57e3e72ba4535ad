"""Drive down a corridor past a box, fuse the scans into a terrain map, plan back to the start.

Start a server first (``make run``, ``sre serve`` or ``python -m service``), then::

    python examples/map_example.py --url http://127.0.0.1:8000 --out map-example

Without a server, ``--local`` fuses in-process with ``sre.TerrainMap`` instead. A 32-ring lidar
1.7 m up sees the floor only from 2.9 m out, so one scan never sees where the robot stands
or where it came from; the map does. The script prints what the last scan and the map know
around the robot, plans from the final pose back to the start (behind the robot), and writes
``map-example/scan_cost.png`` (the last scan alone), ``map_cost.png`` and ``map_seen.png``
(``observed_count``) with the plan drawn on the map.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from sre import scenes

from planner_adapters.planning import plan
from planner_adapters.render import render_layer_png

GRID = {"size": [16.0, 16.0], "resolution": 0.1, "yaw_bins": 16}
LIDAR = scenes.SpinningLidar(rings=32, fov_down_deg=-30.0, fov_up_deg=10.0, azimuth_step_deg=0.4, noise_m=0.02)


def course() -> list[scenes.Scan]:
    """Scans every 0.5 m from x = 0 to 6 m down a 3 m corridor with a 0.5 m box at x = 3.5 m, y = 0.8 m."""
    hall = scenes.corridor(width=3.0, length=30.0, wall_height=2.0, start_x=-6.0, floor_size=80.0)
    scene = hall.with_box("box", (3.5, 0.5, 0.0), (4.1, 1.1, 0.5))
    return [scene.scan(LIDAR, base_pose=scenes.pose_matrix((x, 0.0, 0.0)), seed=k, with_seen_area=False)
            for k, x in enumerate(np.arange(0.0, 6.01, 0.5))]


def near_robot(answer, x: float, radius: float = 2.0) -> float:
    """The share of cells within `radius` of (x, 0) that are known."""
    g = answer.grid
    r = g["resolution"]
    xs = g["origin"][0] + (np.arange(g["shape"][1]) + 0.5) * r
    ys = g["origin"][1] + (np.arange(g["shape"][0]) + 0.5) * r
    near = np.hypot(xs[None, :] - x, ys[:, None]) <= radius
    return float(answer.layers["known"][near].mean())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000", help="the service's base URL")
    ap.add_argument("--local", action="store_true", help="fuse in-process (sre.TerrainMap), no server")
    ap.add_argument("--out", default="map-example", help="folder for the PNGs")
    args = ap.parse_args()

    scans = course()
    if args.local:
        import sre

        m = sre.TerrainMap.from_spec(GRID)
        for k, s in enumerate(scans):
            last = m.update(s.points, pose=s.base_pose, sensor_to_base=s.sensor_to_base, stamp=0.1 * k)
        answer = m
    else:
        from api.client import Client

        with Client(args.url, timeout=60.0) as client:
            made = client.create_map(grid=GRID)                   # POST /v1/maps
            for k, s in enumerate(scans):                         # POST /v1/maps/{id}/scans, in stamp order
                client.add_scan(made.id, s.points, pose=s.base_pose, sensor_to_base=s.sensor_to_base, stamp=0.1 * k)
            answer = client.get_map(made.id)                      # GET /v1/maps/{id}: every layer
            last = client.analyze(scans[-1].points, pose=scans[-1].base_pose,
                                  sensor_to_base=scans[-1].sensor_to_base, grid=GRID)
            client.delete_map(made.id)
    x_end = float(scans[-1].base_pose[0, 3])
    print(f"known within 2 m of the robot: last scan {near_robot(last, x_end):.0%}, map {near_robot(answer, x_end):.0%}")

    start, goal = (x_end, 0.0, math.pi), (0.5, 0.0, math.pi)       # turn round and go back
    p = plan(answer, start, goal, planner="astar")
    print(f"plan back to the start on the map: solved={p.solved} length={p.length_m:.2f} m cost={p.cost:.3f}")
    one = plan(last, start, goal, planner="astar")
    print(f"the same on the last scan alone:   solved={one.solved} ({one.status})")

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = p.waypoints[:, :2] if p.solved else None
    for name, src, layer in (("scan_cost", last, "cost"), ("map_cost", answer, "cost"),
                             ("map_seen", answer, "observed_count")):
        arr = np.asarray(src.layers[layer], dtype=np.float32)
        if layer == "observed_count":
            arr = np.where(arr > 0, arr, np.nan)
        png = render_layer_png(out / f"{name}.png", src.grid, arr, layer, title=name.replace("_", " "),
                               path_xy=path if src is answer else None)
        print(f"  -> {png}")
    return 0 if p.solved else 1


if __name__ == "__main__":
    sys.exit(main())
