"""Compile (or load) every numba kernel once, so that no test, worker or first request compiles one.

numba compiles a kernel on its first call and caches the machine code next to the source
(``__pycache__``, or ``NUMBA_CACHE_DIR``). ``make setup`` runs this after installing, and the
container build does the same, so that a fresh clone's test run and a worker's warm-up load
machine code instead of compiling for tens of seconds in the middle of a measurement (a
compile inside a load test starves everything else on a 2-core machine). A second run only
loads the caches (a couple of seconds). Every path a request can take is exercised: the
analysis with and without a named sensor, on one and on two threads, a terrain-map update,
A* and the replanner.

It runs that workload on numba's JIT (``SRE_KERNELS=jit``) and records which kernels were
called with which argument types; then, unless ``sre/_aot_index.json`` already holds every one
for this checkout and machine, it builds them ahead of time (``scripts/build_kernels.py``, in a
child process, a minute or two) so that a fresh process's first analysis does not import numba
(:mod:`sre._numba`). Without a C compiler or Python's headers, or with ``SRE_BUILD_KERNELS=0``,
it says so and leaves the JIT in use.

    python scripts/precompile.py
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path


def _missing_toolchain() -> str | None:
    """Why the ahead-of-time build cannot run here (None if it can)."""
    if os.environ.get("SRE_BUILD_KERNELS", "1") == "0":
        return "SRE_BUILD_KERNELS=0"
    compiler = os.environ.get("CC", "cc").split()[0]
    if shutil.which(compiler) is None:
        return f"no C compiler ({compiler!r} not on PATH)"
    include = sysconfig.get_paths().get("include", "")
    if not (Path(include) / "Python.h").is_file():
        return f"no Python headers ({include}/Python.h; Debian: python3-dev)"
    return None


def build_kernels(calls: set[tuple[str, tuple]]) -> str:
    """Build the recorded calls ahead of time unless the current build already has them; say what happened."""
    from sre import _numba as kn

    try:
        index = json.loads(kn.AOT_INDEX.read_text())
    except (OSError, ValueError):
        index = {}
    have = {(name, kn._tuplify(key)) for name, entries in index.get("kernels", {}).items() for key, _ in entries}
    if calls <= have and kn.index_mismatch(index) is None:
        return "ahead-of-time kernels up to date"
    why = _missing_toolchain()
    if why is not None:
        return f"ahead-of-time kernels not built ({why}): numba's JIT is used, a first call pays its import"
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(sorted(calls, key=repr), f)
    try:
        env = {**os.environ, "SRE_KERNELS_NO_CACHE": "1"}
        env.pop("SRE_KERNELS_RECORD", None)
        script = Path(__file__).with_name("build_kernels.py")
        run = subprocess.run([sys.executable, str(script), f.name], env=env, capture_output=True, text=True)
    finally:
        os.unlink(f.name)
    if run.returncode != 0:
        return f"ahead-of-time kernels NOT built (build_kernels exit {run.returncode}):\n{run.stderr[-3000:]}"
    return run.stdout.strip()


def _wire_requests(points, mount, grid) -> None:
    """A scan as the service's workers get it: decoded from msgpack and JSON (read-only arrays, a signature
    of their own), for /v1/analyze and for a map's scans."""
    import numpy as np

    import sre
    from api import codec
    from service.map_work import MapScanJob, run_map_scan
    from service.work import Job, run_job

    for media in (codec.MSGPACK, codec.JSON):
        scan = {"points": codec.encode_array(np.asarray(points, dtype="<f8"), binary=media == codec.MSGPACK),
                "sensor_to_base": mount}
        run_job(Job(codec.dumps({**scan, "grid": grid}, media), media, media, 10**7, 1 << 30, 0.0))
        state = sre.TerrainMap.from_spec(grid).to_state()
        run_map_scan(MapScanJob("precompile", state, codec.dumps({**scan, "stamp": 0.0}, media), media, media, 10**7,
                                1 << 30, 0.0))


def main() -> int:
    t0 = time.perf_counter()
    if "sre" in sys.modules:
        raise RuntimeError("run precompile.py as a script: sre must be imported after SRE_KERNELS is set")
    os.environ["SRE_KERNELS"] = "jit"           # before sre is imported: warm numba's cache, record the calls
    os.environ["SRE_KERNELS_RECORD"] = "1"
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
    rng = np.random.default_rng(0)              # clutter without rings: the paths a lidar sweep does not take
    for n in (300, 2500):
        cloud = rng.uniform(-10.0, 10.0, size=(n, 3))
        cloud[: n // 3, 2] = rng.normal(-1.5, 0.05, n // 3)
        sre.analyze(cloud, grid={"size": [8.0, 8.0], "resolution": 0.2, "yaw_bins": 4})
    m = sre.TerrainMap.from_spec(grid)
    for k in range(2):
        m.update(points, pose={"position": [0.1 * k, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}, sensor_to_base=mount,
                 stamp=0.1 * k)
    _wire_requests(points, mount, grid)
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
    from sre import _numba as kn

    sys.stdout.write(f"precompile: {build_kernels(set(kn.JIT_CALLS))}\n")
    return 0 if all(solved) else 1


if __name__ == "__main__":
    sys.exit(main())
