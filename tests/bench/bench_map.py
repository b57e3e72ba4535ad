"""``python -m tests.bench.bench_map``: the cost of one terrain-map update, split into analysis and fusion.

Workload (the mapping issue's): the 30k-point VLP-16-like sweep of the enclosed mixed scene
(as ``vlp16_30k`` in the main benchmark), cast from poses 0.2 m apart along x, each turned a
little, fused into a 20 m x 20 m map at 0.1 m with 16 yaw bins and the two default modes.
For every update it records ``TerrainMap.timings_ms``: ``analysis`` (``sre.analyze`` on the
map's grid, without the scan's own feasibility and costs: ``scan_layers=False``, as the service's
map endpoint updates), ``observe`` (the move, observation variances, the rays under surfaces and the
lines of sight), ``fuse`` and ``layers`` (clearance, step, feasibility and costs). The peer,
measured in the same process on the same scans, is ``sre.analyze`` alone on the same grid:
the ratio says what remembering costs on top of analysing. Memory: the map's state plus its
layers (``TerrainMap.nbytes``), its pickled size (what crosses to a worker), and the growth of
the process's peak RSS over the timed updates (after the warm-up ones: bounded memory).

Targets: fusion + feasibility (observe + fuse + layers) <= 30 ms median on 2 cores; memory
per map <= 64 MB.
"""

from __future__ import annotations

import argparse
import json
import pickle
import resource
import statistics
import sys
import time
from typing import Any

import numpy as np

from .bench_child import ALLOCATOR_NOTES, ALLOCATORS, allocator_setting

__all__ = ["main", "measure", "render", "FUSION_TARGET_MS", "MAP_MEMORY_TARGET_MB"]

FUSION_TARGET_MS = 30.0
MAP_MEMORY_TARGET_MB = 64.0
GRID = {"size": [20.0, 20.0], "resolution": 0.1, "yaw_bins": 16}
STEP_M = 0.2
TURN_RAD = 0.05


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _scans(n: int, ceiling_m: float | None = None) -> list[Any]:
    from sre import scenes

    from .bench_workloads import CEILING_HEIGHT_M, enclosed_mixed

    scene = enclosed_mixed(ceiling_m=CEILING_HEIGHT_M if ceiling_m is None else ceiling_m)
    lidar = scenes.SpinningLidar(rings=16, fov_up_deg=10.0, fov_down_deg=-10.0, azimuth_step_deg=0.2, noise_m=0.03)
    poses = [scenes.pose_matrix((-1.0 + STEP_M * k, 0.0, 0.0), (0.0, 0.0, TURN_RAD * (k % 4))) for k in range(n)]
    return [scene.scan(lidar, base_pose=p, seed=k, with_seen_area=False) for k, p in enumerate(poses)]


def measure(updates: int = 12, warmup: int = 2, ceiling_m: float | None = None,
            allocator: str = ALLOCATORS[0]) -> dict[str, Any]:
    """Time ``updates`` map updates (the first ``warmup`` untimed) and the peer on the same scans;
    ``ceiling_m`` lowers the room's ceiling (default 3.5 m, above ``max_clearance``: no overhead content);
    ``allocator``: :func:`tests.bench.bench_child.allocator_setting` (applied to this process)."""
    import sre
    from sre.mapping import TerrainMap

    between_runs = allocator_setting(allocator)
    scans = _scans(updates, ceiling_m)
    rss0 = None
    m = TerrainMap.from_spec(GRID)
    rows, peer = [], []
    for k, s in enumerate(scans):
        between_runs()
        m.update(s.points, pose=s.base_pose, sensor_to_base=s.sensor_to_base, stamp=0.1 * k, scan_layers=False)
        t = dict(m.timings_ms)
        t["fusion"] = t["observe"] + t["fuse"] + t["layers"]
        t0 = time.perf_counter()
        sre.analyze(s.points, pose=s.base_pose, sensor_to_base=s.sensor_to_base, grid=GRID)
        if k + 1 == warmup:
            rss0 = _maxrss_mb()              # the first analyses' working memory is not the map's
        if k >= warmup:
            rows.append(t)
            peer.append((time.perf_counter() - t0) * 1e3)
    med = {key: statistics.median(r[key] for r in rows) for key in rows[0]}
    return {
        "updates": len(rows), "points": int(np.median([len(s.points) for s in scans])), "grid": GRID,
        "median_ms": med, "peer_analyze_ms": statistics.median(peer),
        "fusion_over_analysis": med["fusion"] / statistics.median(peer),
        "map_mb": m.nbytes / 2**20, "pickled_mb": len(pickle.dumps(m)) / 2**20,
        "rss_growth_mb": _maxrss_mb() - (rss0 if rss0 is not None else 0.0), "known_cells": int(m.layers["known"].sum()),
        "overhead_cells": int(np.isfinite(m._state.overhead_z).sum()),     # remembered overhead content
        "ceiling_m": ceiling_m, "allocator": allocator,
        "targets": {"fusion_ms": FUSION_TARGET_MS, "map_mb": MAP_MEMORY_TARGET_MB},
    }


def render(r: dict[str, Any]) -> str:
    med = r["median_ms"]
    ok = lambda good: "met" if good else "NOT met"  # noqa: E731
    lines = [
        f"Terrain map update: {r['points']} points into a {r['grid']['size'][0]:g} x {r['grid']['size'][1]:g} m map at "
        f"{r['grid']['resolution']:g} m, {r['grid']['yaw_bins']} yaw bins, 2 modes (median of {r['updates']} updates"
        + (f"; ceiling at {r['ceiling_m']:g} m, {r['overhead_cells']} cells with overhead content" if r.get("ceiling_m")
           else "") + ")",
        "| analysis | observe | fuse | layers | **fusion** | total | peer: sre.analyze alone |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        f"| {med['analysis']:.1f} | {med['observe']:.1f} | {med['fuse']:.1f} | {med['layers']:.1f} | "
        f"**{med['fusion']:.1f}** | {med['total']:.1f} | {r['peer_analyze_ms']:.1f} ms |",
        f"fusion + feasibility {med['fusion']:.1f} ms (target <= {r['targets']['fusion_ms']:g}: "
        f"{ok(med['fusion'] <= r['targets']['fusion_ms'])}); {100 * r['fusion_over_analysis']:.0f} % of the analysis",
        f"memory per map {r['map_mb']:.1f} MB, {r['pickled_mb']:.1f} MB pickled (target <= {r['targets']['map_mb']:g}: "
        f"{ok(r['map_mb'] <= r['targets']['map_mb'])}); peak RSS growth over the updates {r['rss_growth_mb']:.0f} MB",
        "allocator: " + ALLOCATOR_NOTES[r.get("allocator", ALLOCATORS[0])],
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench.bench_map", description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=12, help="map updates (default 12; the first 2 are untimed)")
    ap.add_argument("--ceiling", type=float, default=None, metavar="M",
                    help="lower the room's ceiling to M metres (overhead content in the map; e.g. 2.5)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON instead of the table")
    ap.add_argument("--allocator", choices=ALLOCATORS, default=ALLOCATORS[0],
                    help="'served' (default): as the service's workers run (service.worker.JobMemory); 'glibc': its defaults")
    a = ap.parse_args(argv)
    if a.updates < 3:
        ap.error("--updates must be >= 3")
    r = measure(a.updates, ceiling_m=a.ceiling, allocator=a.allocator)
    sys.stdout.write((json.dumps(r) if a.json else render(r)) + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
