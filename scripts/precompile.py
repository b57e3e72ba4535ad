"""Compile (or load) every numba kernel once, so that no test, worker or first request compiles one.

numba compiles a kernel on its first call and caches the machine code next to the source
(``__pycache__``, or ``NUMBA_CACHE_DIR``). ``make setup`` runs this after installing, and the
container build does the same, so that a fresh clone's test run and a worker's warm-up load
machine code instead of compiling for tens of seconds in the middle of a measurement (a
compile inside a load test starves everything else on a 2-core machine). A second run only
loads the caches (a couple of seconds). Every path a request can take is exercised: the
analysis with and without a named sensor, on one and on two threads, a terrain-map update,
A* and the replanner.

    python scripts/precompile.py
"""

from __future__ import annotations

import sys
import time


def main() -> int:
    t0 = time.perf_counter()
    import numpy as np

    import sre
    from api.example_scan import example_points
    from planner_adapters import Replanner, plan
    from service.work import warm_up

    warm_up()                                              # what a worker runs before it is ready
    points = example_points().astype(np.float64)
    mount = {"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]}
    grid = {"size": [6.0, 6.0], "resolution": 0.1, "yaw_bins": 8}
    for kw in ({}, {"sensor": "vlp16"}, {"sensor": "kinect_v1"}, {"params": {"threads": 1}},
               {"params": {"mesh_rule": "alpha", "alpha": 0.2}}):
        sre.analyze(points, sensor_to_base=mount, grid=grid, **kw)
    m = sre.TerrainMap.from_spec(grid)
    for k in range(2):
        m.update(points, pose={"position": [0.1 * k, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}, sensor_to_base=mount,
                 stamp=0.1 * k)
    from sre.layers import cell_to_world

    cells = np.argwhere(m.layers["feasible/walk"][0] == 1)        # facing +x; the first and last such cells
    (x0, y0), (x1, y1) = cell_to_world(m.grid, cells[[0, -1]])
    start, goal = (x0, y0, 0.0), (x1, y1, 0.0)
    solved = [plan(m, start, goal).solved]
    replanner = Replanner(m, goal)
    solved.append(replanner.plan(start).solved)
    replanner.update(m)
    solved.append(replanner.plan(start).solved)
    sys.stdout.write(f"precompile: numba kernels ready in {time.perf_counter() - t0:.1f} s (plans: {solved})\n")
    return 0 if all(solved) else 1


if __name__ == "__main__":
    sys.exit(main())
