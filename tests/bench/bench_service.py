"""``python -m tests.bench.bench_service``: what the service adds to an analysis and to a map update, all in.

The main benchmark's ``service`` row times the wire codec in one process; this times what a robot
sees. Two real servers (``python -m service`` on loopback ports, one process worker each, as
``make run`` serves) take the same requests, alternated request by request: ``arena``, the default
(a job's and an answer's large arrays cross between server and worker in shared memory,
:mod:`service.frames`), and the peer ``pipe`` (``SRE_WORKER_ARENA_MB=0``: everything through the
worker's pipe, as before 2026-12-25). The api :class:`~api.client.Client` (msgpack, keep-alive)
posts:

- ``analyze``: the 30k sweep (``vlp16_30k``) to ``/v1/analyze`` with only the ``cost`` layer back;
- ``analyze, all layers``: the same with every layer of the 10 x 10 m grid back (0.74 MB);
- ``map scan``: :mod:`tests.bench.bench_map`'s scans (the 30k sweep from poses 0.2 m apart) into a
  20 x 20 m map at 0.1 m with 16 yaw bins, no layer back.

Per request: the client's round trip (encode, HTTP, server, worker, decode) and the worker's own
time (the answer's ``timings_ms["total"]``: the analysis, or analysis and fusion); the service's
overhead is their difference. Medians after ``--warmup`` untimed requests of each kind; the first
request of each kind, on servers just ready, is reported apart (a worker's first request must not
load or compile what its warm-up did not, see ``service.work.warm_up``). Targets:
the map update all in <= 80 ms (issue 14: "Map update ... <= 80 ms median, all in"), the overhead
<= 10 % of the worker's time (the main benchmark's ``service`` target, here all in).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from contextlib import ExitStack
from typing import Any

import numpy as np

__all__ = ["main", "measure", "render", "MAP_TARGET_MS", "OVERHEAD_TARGET_PCT"]

MAP_TARGET_MS = 80.0
OVERHEAD_TARGET_PCT = 10.0
KINDS = ("analyze", "analyze, all layers", "map scan")
PEERS = ("arena", "pipe")
ANALYZE_GRID = {"size": [10.0, 10.0], "resolution": 0.1, "yaw_bins": 16}


def measure(runs: int = 10, warmup: int = 2) -> dict[str, Any]:
    """``runs`` timed requests of each kind on each server (after ``warmup``), alternated."""
    from api.client import Client
    from tests.service._server import running_server

    from .bench_map import GRID, _scans
    from .bench_workloads import synthetic_workloads

    sweep = next(w for w in synthetic_workloads() if w.name == "vlp16_30k").build()
    scans = _scans(runs + warmup)
    rows: dict[str, dict[str, list[dict[str, float]]]] = {p: {k: [] for k in KINDS} for p in PEERS}
    answer_bytes: dict[str, int] = {}
    first: dict[str, dict[str, dict[str, float]]] = {p: {} for p in PEERS}
    with ExitStack() as stack:
        servers = {"arena": stack.enter_context(running_server(workers=1)),
                   "pipe": stack.enter_context(running_server(workers=1, worker_arena_mb=0))}
        clients = {p: stack.enter_context(Client(s.url, timeout=120.0)) for p, s in servers.items()}
        maps = {p: c.create_map(grid=GRID).id for p, c in clients.items()}

        def timed(peer: str, kind: str, k: int) -> dict[str, float]:
            c = clients[peer]
            t0 = time.perf_counter()
            if kind == "map scan":
                s = scans[k]
                r = c.add_scan(maps[peer], s.points, pose=s.base_pose, sensor_to_base=s.sensor_to_base, stamp=0.1 * k)
            else:
                layers = ["cost"] if kind == "analyze" else None
                r = c.analyze(sweep.points, pose=sweep.pose, sensor_to_base=sweep.sensor_to_base, grid=ANALYZE_GRID,
                              layers=layers)
                answer_bytes[kind] = int(sum(np.asarray(a).nbytes for a in r.layers.values()))
            wall = (time.perf_counter() - t0) * 1e3
            worker = float(r.timings_ms["total"])
            return {"round_trip": wall, "worker": worker, "overhead": wall - worker}

        for k in range(runs + warmup):
            for kind in KINDS:
                for peer in (PEERS if k % 2 == 0 else PEERS[::-1]):
                    row = timed(peer, kind, k)
                    if k == 0:
                        first[peer][kind] = row
                    if k >= warmup:
                        rows[peer][kind].append(row)
    med = {p: {k: {q: statistics.median(r[q] for r in rows[p][k]) for q in ("round_trip", "worker", "overhead")}
               for k in KINDS} for p in PEERS}
    return {"runs": runs, "points": int(len(sweep.points)), "map_grid": GRID, "analyze_grid": ANALYZE_GRID,
            "layer_bytes": answer_bytes, "median_ms": med, "first_ms": first,
            "targets": {"map_ms": MAP_TARGET_MS, "overhead_pct": OVERHEAD_TARGET_PCT}}


def render(r: dict[str, Any]) -> str:
    med = r["median_ms"]
    ok = lambda good: "met" if good else "NOT met"  # noqa: E731
    lines = [f"Service, all in: {r['points']} points, one process worker per server, medians of {r['runs']} requests "
             "(two servers alternated request by request; 'pipe' is the peer, SRE_WORKER_ARENA_MB=0)",
             "| request | round trip | worker | overhead | overhead, peer 'pipe' | round trip, peer |",
             "| --- | --- | --- | --- | --- | --- |"]
    for kind in KINDS:
        a, p = med["arena"][kind], med["pipe"][kind]
        lines.append(f"| {kind} | {a['round_trip']:.1f} | {a['worker']:.1f} | {a['overhead']:.1f} "
                     f"({100 * a['overhead'] / a['worker']:.0f} %) | {p['overhead']:.1f} "
                     f"({100 * p['overhead'] / p['worker']:.0f} %) | {p['round_trip']:.1f} ms |")
    f = r["first_ms"]["arena"]
    lines.append("first request of each kind on a server just ready: " + ", ".join(
        f"{kind} {f[kind]['round_trip']:.1f} ms (worker {f[kind]['worker']:.1f})" for kind in KINDS if kind in f))
    m, an = med["arena"]["map scan"], med["arena"]["analyze"]
    limit_pct = r["targets"]["overhead_pct"]
    lines.append(f"map update all in {m['round_trip']:.1f} ms (target <= {r['targets']['map_ms']:g}: "
                 f"{ok(m['round_trip'] <= r['targets']['map_ms'])}); overhead of the 30k analysis "
                 f"{100 * an['overhead'] / an['worker']:.1f} % (target <= {limit_pct:g} %: "
                 f"{ok(an['overhead'] <= limit_pct / 100 * an['worker'])})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench.bench_service", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="timed requests of each kind per server (default 10)")
    ap.add_argument("--warmup", type=int, default=2, help="untimed requests of each kind first (default 2)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON instead of the table")
    a = ap.parse_args(argv)
    if a.runs < 1 or a.warmup < 0:
        ap.error("--runs must be >= 1 and --warmup >= 0")
    r = measure(a.runs, a.warmup)
    sys.stdout.write((json.dumps(r) if a.json else render(r)) + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
