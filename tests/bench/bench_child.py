"""One measurement in a fresh process: ``python -m tests.bench.bench_child <task> ...``.

Tasks
-----
ours     time ``sre.analyze`` (+ all layers) on one prepared input: a tiny warm-up, then
         ``--warmup`` full warm-up runs, then ``--runs`` timed runs; RSS high-water before
         and after; digests of the report and layers; optionally saves the voxel cloud.
peer     time ``open3d.geometry.TriangleMesh.create_from_point_cloud_alpha_shape`` on a
         saved voxel cloud.
service  decode + validate a msgpack request of the input and encode the answer (``api``).
planner  A* and OMPL on the layers of the input (``planner_adapters``).

The process pins itself to ``--cores`` CPUs *before* numpy is imported; the parent sets
the thread-count environment variables (``OMP_NUM_THREADS`` ...) for a 1-core child.
``--allocator served`` (the default) runs ``ours`` and ``service`` as the service's workers run
their jobs (:class:`service.worker.JobMemory`): freed memory kept for the next run, the heap
trimmed to the pad only after a run that grew it by more than the slack; ``glibc`` leaves the C
allocator's defaults (a library user who makes no such call).
Results go to ``--out`` as JSON; a failure is written there as ``{"error": ...}`` and the
process exits 1.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable

#: ``--allocator`` settings, the default first (module docstring), and how the benchmark's header names them.
ALLOCATORS = ("served", "glibc")
ALLOCATOR_NOTES = {
    "served": "served: as sre serve's workers run their jobs (service.worker.JobMemory): freed memory kept for the "
              "next run (a 64 MiB pad per heap, the lent buffers), trimmed after a run that grew it by more than 64 MiB",
    "glibc": "glibc defaults (a library user who keeps no freed memory: more page faults per analysis)",
}


def _pin(cores: str) -> list[int]:
    """Restrict this process to the first `cores` allowed CPUs ('all' keeps them all)."""
    allowed = sorted(os.sched_getaffinity(0))
    if cores != "all":
        allowed = allowed[:max(1, int(cores))]
        os.sched_setaffinity(0, set(allowed))
    return allowed


def _maxrss_mb() -> float:
    """RSS high-water mark of this process [MB = 10^6 bytes] (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0 / 1e6


def _o3d_threads(cores: str, *, load: bool) -> int | None:
    """Set open3d's thread count for a restricted child (where the build allows it).

    With ``load=False`` only an open3d that is already imported (by ``sre``) is touched, so
    that the benchmark does not load open3d into a pipeline that does not use it.
    """
    if not load and "open3d" not in sys.modules:
        return None
    try:
        import open3d as o3d
    except ImportError:
        return None
    util = o3d.utility
    if cores != "all" and hasattr(util, "set_max_threads"):
        util.set_max_threads(int(cores))
    return int(util.get_max_threads()) if hasattr(util, "get_max_threads") else None


def _source_digest() -> str:
    """sha256 (16 hex) of the ``sre/`` sources this child runs, to catch edits during a benchmark."""
    import hashlib

    root = Path(__file__).resolve().parents[2] / "sre"
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _plain(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _digests(analysis: Any) -> dict[str, str]:
    """sha256 of the layers (name, dtype, shape, bytes) and of the report without its timings."""
    import hashlib

    import numpy as np

    h = hashlib.sha256()
    for name in sorted(analysis.layers):
        a = np.ascontiguousarray(analysis.layers[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    report = {k: v for k, v in analysis.report.items() if k != "timings_ms"}
    r = hashlib.sha256(json.dumps(_plain(report), sort_keys=True, default=repr).encode()).hexdigest()
    return {"layers": h.hexdigest()[:16], "report": r[:16]}


def _analyze_kwargs(inp: Any, params: dict[str, Any] | None) -> dict[str, Any]:
    kw: dict[str, Any] = {"pose": inp.pose, "sensor_to_base": inp.sensor_to_base}
    if inp.sensor_fov is not None:
        kw["sensor_fov"] = inp.sensor_fov
    if params:
        kw["params"] = params
    return kw


def _tiny_warm_up(sre: Any, inp: Any, kw: dict[str, Any]) -> str | None:
    """One analysis on a ~3000-point stride sample: imports, JIT and caches before the RSS baseline."""
    pts = inp.points[:: max(1, inp.points.shape[0] // 3000)]
    try:
        sre.analyze(pts, **kw)
    except sre.SREError as exc:   # a degenerate sample; the full warm-up still runs
        return f"{type(exc).__name__}: {exc}"
    return None


def allocator_setting(name: str) -> Callable[[], Any]:
    """Apply ``--allocator`` ``name`` (:data:`ALLOCATORS`) to this process; returns the step to take before
    each run: for ``served``, what ``service.worker`` does before each job (:meth:`JobMemory.settle
    <service.worker.JobMemory.settle>`); nothing for ``glibc``."""
    if name not in ALLOCATORS:
        raise ValueError(f"allocator must be one of {ALLOCATORS}, got {name!r}")
    if name == "glibc":
        return lambda: None
    from service.worker import JobMemory

    return JobMemory().settle


def task_ours(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    import sre
    from tests.bench.bench_workloads import load_input

    between_runs = allocator_setting(args.allocator)
    inp = load_input(Path(args.input))
    kw = _analyze_kwargs(inp, json.loads(args.params) if args.params else None)
    tiny = _tiny_warm_up(sre, inp, kw)
    threads = _o3d_threads(args.cores, load=False)
    gc.collect()
    rss_base = _maxrss_mb()
    analysis = None
    for _ in range(args.warmup):
        analysis = sre.analyze(inp.points, **kw)
    runs = []
    for _ in range(args.runs):
        analysis = None
        gc.collect()
        between_runs()
        c0, t0 = time.process_time(), time.perf_counter()
        analysis = sre.analyze(inp.points, **kw)
        wall, cpu = (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3
        runs.append({**{k: float(v) for k, v in analysis.timings_ms.items()}, "wall": wall, "cpu": cpu})
    rss_peak = _maxrss_mb()
    assert analysis is not None
    if args.cloud_out:
        np.save(args.cloud_out, np.ascontiguousarray(analysis.cloud_world))
    return {
        "n_points": int(inp.points.shape[0]), "n_voxel": int(analysis.cloud_world.shape[0]),
        "counts": analysis.counts, "mesh_faces": int(analysis.mesh.faces.shape[0]),
        "recommended_mode": analysis.recommended_mode, "runs": runs,
        "rss_baseline_mb": rss_base, "rss_peak_mb": rss_peak, "rss_delta_mb": rss_peak - rss_base,
        "digest": _digests(analysis), "tiny_warm_up_error": tiny, "info": inp.info, "o3d_threads": threads,
        "allocator": args.allocator,
    }


def task_peer(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np
    import open3d as o3d

    threads = _o3d_threads(args.cores, load=True)
    pts = np.load(args.cloud)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(pts, dtype=np.float64)))
    gc.collect()
    rss_base = _maxrss_mb()
    times, faces = [], None
    for _ in range(args.runs):
        t0 = time.perf_counter()
        try:
            mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_alpha_shape(pcd, args.alpha)
        except (RuntimeError, ValueError, MemoryError) as exc:   # reported as the peer's result, not ours
            return {"failed": f"{type(exc).__name__}: {exc}"[:300], "n_points": int(pts.shape[0])}
        times.append((time.perf_counter() - t0) * 1e3)
        faces = len(mesh.triangles)
        del mesh
    if not faces:
        return {"failed": "empty mesh", "n_points": int(pts.shape[0]), "times_ms": times}
    return {"times_ms": times, "faces": faces, "n_points": int(pts.shape[0]), "alpha": args.alpha,
            "rss_delta_mb": _maxrss_mb() - rss_base, "o3d_threads": threads}


def task_service(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    import sre
    from api import codec, schema
    from sre.layers import GridSpec, layer_names
    from sre.robot import RobotProfile
    from tests.bench.bench_workloads import load_input

    between_runs = allocator_setting(args.allocator)
    inp = load_input(Path(args.input))
    request = {"points": codec.encode_array(np.asarray(inp.points, dtype="<f4"), binary=True),
               "pose": {"matrix": inp.pose.tolist()}, "sensor_to_base": {"matrix": inp.sensor_to_base.tolist()},
               "frame_id": "map"}
    body = codec.dumps(request, codec.MSGPACK)
    _tiny_warm_up(sre, inp, {"pose": inp.pose, "sensor_to_base": inp.sensor_to_base})

    def once() -> dict[str, float]:
        t0 = time.perf_counter()
        req = schema.parse_request(codec.loads(body, codec.MSGPACK), max_points=10**8)
        names = schema.check_layers(req.layers, layer_names(RobotProfile.from_any(req.robot)))
        GridSpec.from_mapping(req.grid)
        t1 = time.perf_counter()
        analysis = sre.analyze(req.points, **req.analyze_kwargs())
        t2 = time.perf_counter()
        answer = schema.build_response(version=sre.__version__, stamp=req.stamp, frame_id=req.frame_id,
                                       report=analysis.report, grid=analysis.grid,
                                       layers={n: analysis.layers[n] for n in names},
                                       timings_ms=analysis.report["timings_ms"], binary=True)
        out = codec.dumps(answer, codec.MSGPACK)
        t3 = time.perf_counter()
        schema.decode_response(codec.loads(out, codec.MSGPACK))   # client side, for information
        t4 = time.perf_counter()
        return {"decode": (t1 - t0) * 1e3, "compute": (t2 - t1) * 1e3, "encode": (t3 - t2) * 1e3,
                "client_decode": (t4 - t3) * 1e3, "response_bytes": float(len(out))}

    for _ in range(args.warmup):
        once()
    runs = []
    for _ in range(args.runs):
        gc.collect()
        between_runs()
        runs.append(once())
    return {"runs": runs, "request_bytes": len(body), "n_points": int(inp.points.shape[0]), "allocator": args.allocator,
            "point_dtype": "<f4", "info": "api.codec + api.schema (parse_request, check_layers, build_response, "
            "dumps); sensor_fov is not on the wire, so compute estimates the FOV from the returns"}


def _resolve_plan() -> tuple[Any, str]:
    """``planner_adapters.plan`` (function or module), else ``planner_adapters.planning.plan``."""
    import importlib

    import planner_adapters

    fn = getattr(planner_adapters, "plan", None)
    if callable(fn):
        return fn, "planner_adapters.plan"
    for mod_name in ("planner_adapters.plan", "planner_adapters.planning"):
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name != mod_name:
                raise
            continue
        if callable(getattr(mod, "plan", None)):
            return mod.plan, f"{mod_name}.plan"
    raise ModuleNotFoundError("planner_adapters.plan")


def _start_goal(analysis: Any) -> tuple[str, tuple[float, float, float], tuple[float, float, float], float]:
    """Mode and two feasible poses (x, y, yaw) in one 8-connected component, far apart; their distance [m]."""
    import math

    import numpy as np
    from scipy import ndimage

    from sre.layers import cell_to_world, world_to_cell

    mode = analysis.recommended_mode or analysis.robot.modes[0].name
    feas = np.asarray(analysis.layers[f"feasible/{mode}"]) > 0      # (K, rows, cols)
    anyk = feas.any(axis=0)
    if not anyk.any():
        raise RuntimeError(f"no feasible cell for mode {mode!r}")
    labels, _ = ndimage.label(anyk, structure=np.ones((3, 3), bool))
    grid = analysis.grid
    here = world_to_cell(grid, [analysis.base_pose[:2, 3]])[0]
    cells = np.argwhere(anyk)
    s = cells[np.argmin(np.hypot(*(cells - here).T))]
    comp = np.argwhere(labels == labels[tuple(s)])
    g = comp[np.argmax(np.hypot(*(comp - s).T))]
    k_bins = feas.shape[0]

    def pose(ij: np.ndarray) -> tuple[float, float, float]:
        ks = np.flatnonzero(feas[:, ij[0], ij[1]])
        k = int(ks[np.argmin(np.minimum(ks, k_bins - ks))])        # the bin nearest +x
        x, y = cell_to_world(grid, [ij])[0]
        return float(x), float(y), 2.0 * math.pi * k / k_bins

    a, b = pose(s), pose(g)
    return mode, a, b, float(math.hypot(b[0] - a[0], b[1] - a[1]))


def task_planner(args: argparse.Namespace) -> dict[str, Any]:
    import sre
    from tests.bench.bench_workloads import load_input

    plan, where = _resolve_plan()
    inp = load_input(Path(args.input))
    analysis = sre.analyze(inp.points, **_analyze_kwargs(inp, None))
    mode, start, goal, dist = _start_goal(analysis)
    out: dict[str, Any] = {"api": where, "mode": mode, "start": start, "goal": goal, "distance_m": dist,
                           "planners": {}}
    for name, limit in (("astar", args.astar_time_limit), (args.ompl_planner, args.ompl_time_limit)):
        rec: dict[str, Any] = {"time_limit_s": limit, "times_ms": []}
        try:
            for i in range(args.warmup + args.runs):
                t0 = time.perf_counter()
                p = plan(analysis, start=start, goal=goal, planner=name, time_limit=limit)
                ms = (time.perf_counter() - t0) * 1e3
                if i >= args.warmup:
                    rec["times_ms"].append(ms)
                rec.update(status=p.status, solved=bool(p.solved), cost=float(p.cost),
                           waypoints=int(p.waypoints.shape[0]))
        except ImportError as exc:
            rec["failed"] = f"{type(exc).__name__}: {exc}"
        except sre.SREError as exc:
            rec["failed"] = f"{type(exc).__name__}: {exc}"
        out["planners"][name] = rec
    return out


TASKS = {"ours": task_ours, "peer": task_peer, "service": task_service, "planner": task_planner}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench.bench_child")
    ap.add_argument("task", choices=sorted(TASKS))
    ap.add_argument("--out", required=True)
    ap.add_argument("--input")
    ap.add_argument("--cloud")
    ap.add_argument("--cloud-out")
    ap.add_argument("--cores", default="all")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--params", default=None, help="JSON dict of sre.Params")
    ap.add_argument("--alpha", type=float, default=0.2)
    ap.add_argument("--astar-time-limit", type=float, default=30.0)
    ap.add_argument("--ompl-planner", default="ompl:RRTstar")
    ap.add_argument("--ompl-time-limit", type=float, default=1.0)
    ap.add_argument("--allocator", choices=ALLOCATORS, default=ALLOCATORS[0])
    args = ap.parse_args(argv)
    cpus = _pin(args.cores)                       # before numpy / open3d start their pools
    load = list(os.getloadavg())
    source = _source_digest()
    result: dict[str, Any]
    try:
        result = TASKS[args.task](args)
        result["cpus"] = cpus
        result["loadavg_start"] = load
        result["sre_source"] = source
        rc = 0
    except Exception as exc:  # noqa: BLE001 - any failure is the row's result; the traceback is kept
        result = {"error": f"{type(exc).__name__}: {exc}"[:500], "traceback": traceback.format_exc()[-4000:]}
        rc = 1
    Path(args.out).write_text(json.dumps(result, default=repr))
    return rc


if __name__ == "__main__":
    sys.exit(main())
