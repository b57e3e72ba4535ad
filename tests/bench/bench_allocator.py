"""``python -m tests.bench.bench_allocator``: what keeping freed memory (:mod:`sre.allocator`) saves.

Workload: the 30k-point VLP-16-like sweep (``vlp16_30k`` of the main benchmark), analysed
``--rounds`` times under each of three settings in turn, in one process (so the VM's drift
hits all three alike): glibc's defaults with the heap trimmed before each analysis (as the
service's workers did), a 64 MiB pad with the heap still trimmed to nothing, and the pad kept
at each trim (what the workers do now). Per setting: wall-time median, minor page faults
per analysis, and the anonymous memory before the analysis (the idle footprint the service's
memory budget subtracts). glibc only.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from typing import Any

__all__ = ["main", "measure", "render"]

SETTINGS = (("defaults, trimmed to 0", 0, 0), ("64 MiB pad, trimmed to 0", 64 << 20, 0),
            ("64 MiB pad, trimmed to the pad", 64 << 20, 64 << 20))


def _rss_anon_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("RssAnon")) / 1024.0


def measure(rounds: int = 8) -> dict[str, Any]:
    import sre
    from sre.allocator import release_freed_memory, retain_freed_memory

    from .bench_workloads import _vlp16

    w = _vlp16()
    kw = {"pose": w.pose, "sensor_to_base": w.sensor_to_base, "sensor_fov": w.sensor_fov}
    for _ in range(3):
        sre.analyze(w.points, **kw)
    rows: dict[str, dict[str, list[float]]] = {n: {"ms": [], "faults": [], "idle_mb": []} for n, _, _ in SETTINGS}
    for _ in range(rounds):
        for name, pad, keep in SETTINGS:
            if not retain_freed_memory(pad):
                return {"error": "not glibc: mallopt(M_TOP_PAD) unavailable"}
            release_freed_memory(keep)
            rows[name]["idle_mb"].append(_rss_anon_mb())
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            t = time.perf_counter()
            sre.analyze(w.points, **kw)
            rows[name]["ms"].append((time.perf_counter() - t) * 1e3)
            rows[name]["faults"].append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    retain_freed_memory(0)
    return {"points": int(len(w.points)), "rounds": rounds,
            "settings": {n: {k: statistics.median(v) for k, v in r.items()} for n, r in rows.items()}}


def render(r: dict[str, Any]) -> str:
    if "error" in r:
        return f"Allocator: {r['error']}"
    base = r["settings"][SETTINGS[0][0]]["ms"]
    lines = [f"Allocator: {r['points']} points, {r['rounds']} rounds of each setting in one process (medians)",
             "| setting | analysis | vs defaults | minor faults | idle anonymous memory |", "| --- | --- | --- | --- | --- |"]
    for name, s in r["settings"].items():
        lines.append(f"| {name} | {s['ms']:.1f} ms | {s['ms'] / base:.2f}x | {s['faults']:.0f} | {s['idle_mb']:.0f} MB |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench.bench_allocator", description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    r = measure(a.rounds)
    print(json.dumps(r) if a.json else render(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
