"""``python -m tests.bench.bench_load``: the overload figures of BENCHMARKS.md, against the issue's targets.

Starts a server (2 workers, the default queue: 1) on loopback and runs
:func:`tests.service.load.run_load` `--runs` times: 20 requests one at a time, 10 s at the
sustainable rate (2 clients in a closed loop: the unloaded reference), then 30 s at 4x that
rate (open loop) with ``/v1/health`` probed every 50 ms. Prints each run and the medians, and
whether they meet: only 200 / 429; admitted p99 <= 2 x unloaded p99; health p99 and max < 100 ms.
The load client runs on the same machine as the server (it takes CPU from it).

    python -m tests.bench.bench_load [--runs 3] [--out bench-results/load.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.bench.bench_load")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--overload-s", type=float, default=30.0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)

    import msgpack

    from api import codec
    from tests.service._server import running_server
    from tests.service.conftest import SMALL_GRID, doorway_scan
    from tests.service.load import run_load

    scan = doorway_scan()
    body = msgpack.packb({"points": codec.encode_array(scan.points, binary=True),
                          "pose": {"matrix": scan.base_pose.tolist()},
                          "sensor_to_base": {"matrix": scan.sensor_to_base.tolist()}, "grid": SMALL_GRID})
    runs = []
    with running_server(workers=args.workers, request_timeout_s=30) as s:
        for i in range(args.runs):
            fig = run_load(s.url, body, unloaded=20, concurrency=args.workers, sustain_s=10.0, factor=4.0,
                           server_group=s.proc.pid,
                           overload_s=args.overload_s).summary()
            fig["loadavg_1min"] = round(os.getloadavg()[0], 2)
            runs.append(fig)
            print(json.dumps(fig), flush=True)
    keys = ("sequential_p99_s", "unloaded_p99_s", "sustainable_rps", "offered_rps", "admitted_p99_s",
            "admitted_p99_over_unloaded_p99", "admitted_p99_over_sequential_p99", "health_p99_ms", "health_max_ms",
            "loadavg_1min")
    med = {k: statistics.median(r[k] for r in runs) for k in keys}
    med["requests"] = sum(r["requests"] for r in runs)
    med["statuses"] = {str(c): sum(r["statuses"].get(c, 0) for r in runs) for c in {c for r in runs for c in r["statuses"]}}
    ok = {"only_200_429": set(med["statuses"]) <= {"200", "429"},
          "admitted_p99_within_2x": med["admitted_p99_over_unloaded_p99"] <= 2.0,
          "health_p99_under_100ms": med["health_p99_ms"] < 100.0,
          "health_max_under_100ms": all(r["health_max_ms"] < 100.0 for r in runs)}
    print("median over runs:", json.dumps(med))
    print("targets:", json.dumps(ok))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"runs": runs, "median": med, "targets": ok}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
