"""``python -m tests.bench.bench_memory``: measure one analysis's peak memory and check the admission model.

Each case is a real ``POST /v1/analyze`` job (:func:`service.work.run_job`: decode, analyse,
encode) run by a real spawned worker of :class:`service.pool.WorkPool`, which measures its own
peak resident memory during the job above its resident set before it (``/proc/self/clear_refs``
resets the high-water mark; :mod:`service.worker`). The table compares each measurement with
:data:`service.memory.MODEL` and prints a refit of its coefficients: the tightest linear upper
bound of the measurements (a linear programme: the model that is at least every measured peak
and overestimates least, in ratio, summed over the cases).
The model is an upper bound when every ratio measured / model is below 1; the process exits 1
otherwise. The coefficients in ``service/memory.py`` are this refit times :data:`SAFETY`, rounded.

Cases (seeded): the benchmark's enclosed mixed room swept by the scaling lidars (voxel filter
removes some points at high density), an open terrain whose points all fall in distinct voxels
(the worst case per point), grids from the default 100 x 100 to sre's largest (10^6 cells), both
answer encodings. About 2 minutes on 2 cores.

    python -m tests.bench.bench_memory [--quick] [--out bench-results/memory.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

SAFETY = 1.25
"""Margin on the refit coefficients."""


def _open_terrain(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) sensor frame [m]: a gently rolling floor 1.7 m below the sensor, 30 x 30 m, every point its own voxel."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-15.0, 15.0, size=(n, 2))
    z = -1.7 + 0.1 * np.sin(xy[:, 0]) * np.cos(0.7 * xy[:, 1]) + rng.normal(0.0, 0.01, n)
    return np.column_stack([xy, z])


def _room(n: int) -> np.ndarray:
    from .bench_workloads import _scan_input, scaling_lidar

    return np.asarray(_scan_input(scaling_lidar(n), "memory bench").points)


def cases(quick: bool) -> list[dict[str, Any]]:
    grid_big = {"size": [100.0, 100.0], "resolution": 0.1, "yaw_bins": 16}
    out = [
        {"name": "room_30k", "points": ("room", 30_000)},
        {"name": "room_100k", "points": ("room", 100_000)},
        {"name": "room_300k", "points": ("room", 300_000)},
        {"name": "open_100k", "points": ("open", 100_000)},
        {"name": "open_300k", "points": ("open", 300_000)},
        {"name": "open_100k_json", "points": ("open", 100_000), "json": True},
        {"name": "room_300k_json", "points": ("room", 300_000), "json": True},
        {"name": "room_30k_grid_250k", "points": ("room", 30_000),
         "grid": {"size": [50.0, 50.0], "resolution": 0.1, "yaw_bins": 16}},
        {"name": "room_30k_grid_1M_cost", "points": ("room", 30_000), "grid": grid_big, "layers": ["cost"]},
        {"name": "room_30k_grid_1M_all", "points": ("room", 30_000), "grid": grid_big},
        {"name": "room_30k_grid_1M_36bins", "points": ("room", 30_000), "layers": ["cost"],
         "grid": {"size": [100.0, 100.0], "resolution": 0.1, "yaw_bins": 36}},
    ]
    if not quick:
        out += [{"name": "room_1M", "points": ("room", 1_000_000)},
                {"name": "open_1M", "points": ("open", 1_000_000)}]
    return out


def _body(case: dict[str, Any], pts: np.ndarray) -> tuple[bytes, str]:
    from api import codec

    binary = not case.get("json")
    req: dict[str, Any] = {"points": codec.encode_array(pts, binary=binary),
                           "sensor_to_base": {"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]}}
    for key in ("grid", "layers"):
        if key in case:
            req[key] = case[key]
    mt = codec.MSGPACK if binary else codec.JSON
    return (msgpack.packb(req) if binary else codec.dumps(req, codec.JSON)), mt


FEATURES = ("base", "per_point", "per_cell", "per_feasible", "per_json_byte", "per_answer_byte")


def _features(points: int, cells: int, yaw_bins: int, modes: int, json_body: int, answer: int) -> list[float]:
    return [1.0, points, cells, cells * yaw_bins * modes, json_body, answer]


async def measure(quick: bool) -> list[dict[str, Any]]:
    from api import codec
    from service.memory import MODEL
    from service.pool import WorkPool
    from service.work import Job, estimate_job_bytes, run_job, warm_up
    from sre.layers import GridSpec

    pool = WorkPool(workers=1, queue_size=0, warm_up=warm_up)
    await pool.start()
    rows = []
    try:
        if not await pool.wait_ready(300.0):
            raise RuntimeError(f"worker did not start: {pool.not_ready_reason}")
        clouds: dict[tuple[str, int], np.ndarray] = {}
        for case in cases(quick):
            kind, n = case["points"]
            if (kind, n) not in clouds:
                clouds[(kind, n)] = _room(n) if kind == "room" else _open_terrain(n)
            pts = clouds[(kind, n)]
            body, mt = _body(case, pts)
            stats: list[Any] = []
            t0 = time.perf_counter()
            points, estimate = estimate_job_bytes(body, mt, mt, max_points=10**8)
            result = await pool.submit(run_job, lambda q: (Job(body, mt, mt, 10**8, 10**9, q),), timeout_s=900.0,
                                       memory_bytes=estimate, on_stats=stats.append)
            spec = GridSpec.from_mapping(case.get("grid"))
            rows_, cols = spec.shape
            answer = len(result.body)
            layers_bytes = answer  # encoded answer size, as the estimate's answer term
            server = MODEL.server_copies * (len(body) + layers_bytes)
            json_body = len(body) if mt == codec.JSON else 0
            feats = _features(points, rows_ * cols, spec.yaw_bins, 2, json_body, layers_bytes)
            model_worker = MODEL.worker_bytes(points=points, cells=rows_ * cols, yaw_bins=spec.yaw_bins, modes=2,
                                              json_body_bytes=json_body, answer_bytes=layers_bytes)
            peak = stats[0].peak_bytes
            rows.append({"case": case["name"], "points": points, "cells": rows_ * cols, "yaw_bins": spec.yaw_bins,
                         "body_bytes": len(body), "answer_bytes": answer, "format": "json" if mt == codec.JSON
                         else "msgpack", "peak_bytes": peak, "model_worker_bytes": model_worker,
                         "estimate_bytes": estimate, "server_share_bytes": server, "features": feats,
                         "seconds": round(time.perf_counter() - t0, 2)})
            r = rows[-1]
            print(f"[memory {time.strftime('%H:%M:%S')}] {r['case']}: peak {peak / 1e6:.0f} MB, model "
                  f"{model_worker / 1e6:.0f} MB ({peak / model_worker:.2f}), {r['seconds']} s",
                  file=sys.stderr, flush=True)
    finally:
        await pool.close()
    return rows


def refit(rows: list[dict[str, Any]]) -> dict[str, float]:
    """The tightest linear upper bound: coefficients >= 0 that minimise the summed relative overestimate
    (model / measured over the cases) subject to model >= measured peak in every case (a linear programme)."""
    from scipy.optimize import linprog

    a = np.array([r["features"] for r in rows], dtype=float)
    b = np.array([r["peak_bytes"] for r in rows], dtype=float)
    scale = a.max(axis=0)
    scale[scale == 0] = 1.0
    a_s = a / scale
    res = linprog(c=(a_s / b[:, None]).sum(axis=0), A_ub=-a_s, b_ub=-b, bounds=[(0, None)] * a.shape[1],
                  method="highs")
    if not res.success:
        raise RuntimeError(f"no upper-bound fit: {res.message}")
    return dict(zip(FEATURES, (res.x / scale).tolist()))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.bench.bench_memory", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="no 1M-point cases")
    p.add_argument("--out", type=Path, default=None, help="write the rows and the refit as JSON")
    args = p.parse_args(argv)
    from service.memory import MODEL

    rows = asyncio.run(measure(args.quick))
    fit = refit(rows)
    print(f"{'case':28s} {'points':>9s} {'cells':>9s} {'body MB':>8s} {'answer MB':>9s} {'peak MB':>8s} "
          f"{'model MB':>8s} {'ratio':>6s}")
    worst = 0.0
    for r in rows:
        ratio = r["peak_bytes"] / r["model_worker_bytes"]
        worst = max(worst, ratio)
        print(f"{r['case']:28s} {r['points']:9d} {r['cells']:9d} {r['body_bytes'] / 1e6:8.1f} "
              f"{r['answer_bytes'] / 1e6:9.1f} {r['peak_bytes'] / 1e6:8.0f} {r['model_worker_bytes'] / 1e6:8.0f} "
              f"{ratio:6.2f}")
    print("model:", {k: getattr(MODEL, k) for k in FEATURES})
    print("refit (tightest upper bound):", {k: round(v, 3) for k, v in fit.items()})
    print(f"refit x {SAFETY}:", {k: round(v * SAFETY, 3) for k, v in fit.items()})
    print(f"worst measured / model: {worst:.2f} ({'the model bounds every case' if worst < 1 else 'MODEL TOO LOW'})")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"rows": rows, "refit": fit, "model": {k: getattr(MODEL, k) for k in FEATURES}},
                                       indent=1))
    return 0 if worst < 1 else 1


if __name__ == "__main__":
    sys.exit(main())
