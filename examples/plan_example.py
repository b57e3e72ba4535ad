"""POST a scan to the service, get its layers, plan on them with A* and with OMPL, draw both paths.

Start a server first (``make run``, ``sre serve`` or ``python -m service``), then::

    python examples/plan_example.py --url http://127.0.0.1:8000 --out plans

Without a server, ``--local`` analyses the scan in-process with ``sre.analyze`` instead.
The scene is a floor with a rough patch between start and goal (``sre.scenes.rough_patch``),
seen by a depth camera 20 m above it looking down; the plans go round the patch, and
``plans/plan_astar.png`` / ``plans/plan_ompl.png`` show them on the ``cost`` layer.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from sre import scenes

from planner_adapters.planning import plan
from planner_adapters.render import render_layer_png

GRID = {"size": [6.4, 5.2], "resolution": 0.1, "yaw_bins": 16}
START, GOAL = (-2.5, 0.0, 0.0), (2.5, 0.0, 0.0)


def drone_scan():
    """A rough patch at the origin, seen from 20 m above; returns (points, pose, sensor_to_base)."""
    scene = scenes.rough_patch(0.08, wavelength=0.6, size=2.0, center=(0.0, 0.0))
    height = 20.0
    fov = lambda extent: 2 * math.degrees(math.atan(0.55 * extent / height))  # noqa: E731
    camera = scenes.DepthCamera(width=190, height=230, hfov_deg=fov(GRID["size"][1]), vfov_deg=fov(GRID["size"][0]),
                                max_range_m=60.0)
    pose = scenes.pose_matrix((0.0, 0.0, 0.0))                     # the robot's base, at the grid centre
    mount = scenes.look_at((0.0, 0.0, height), (0.0, 0.0, 0.0))    # straight down
    scan = scene.scan(camera, base_pose=pose, sensor_to_base=mount, with_seen_area=False)
    return scan.points, pose, mount


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000", help="the service's base URL")
    ap.add_argument("--local", action="store_true", help="analyse in-process (sre.analyze), no server")
    ap.add_argument("--out", default="plans", help="folder for the PNGs")
    ap.add_argument("--planner", default="ompl:RRTstar", help="the OMPL planner, e.g. ompl:BITstar")
    ap.add_argument("--time-limit", type=float, default=2.0, help="OMPL budget [s]")
    args = ap.parse_args()

    points, pose, mount = drone_scan()
    if args.local:
        import sre
        answer = sre.analyze(points, pose=pose, sensor_to_base=mount, grid=GRID)
    else:
        from api.client import Client
        with Client(args.url) as client:                           # POST /v1/analyze (msgpack)
            answer = client.analyze(points, pose=pose, sensor_to_base=mount, grid=GRID)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, planner in (("astar", "astar"), ("ompl", args.planner)):
        p = plan(answer, START, GOAL, planner=planner, time_limit=args.time_limit, switch_cost=1.0)
        print(f"{planner:>14}: solved={p.solved} cost={p.cost:.3f} length={p.length_m:.2f} m "
              f"waypoints={len(p.waypoints)} modes={sorted(set(p.modes))} in {p.time_s:.2f} s")
        if p.solved:
            png = render_layer_png(out / f"plan_{name}.png", answer.grid, answer.layers["cost"], "cost",
                                   title=f"cost, {planner} plan (cost {p.cost:.2f})", path_xy=p.waypoints[:, :2])
            print(f"{'':>14}  -> {png}")


if __name__ == "__main__":
    main()
