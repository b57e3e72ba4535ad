"""``python -m tests.bench.bench_timeline``: which thread runs which stage when, in one ``sre.analyze``.

The main benchmark gives each stage's summed wall time; the critical path needs the order: when each
stage starts and ends on the calling thread (``Main``) and on the pipeline's worker (``sre_0``), and
where a thread waits. This tool records the intervals of :class:`sre.pipeline._Clock`'s stages and of
the steps inside the two meshes (``.triangulation``: :func:`sre._delaunay.view_sphere_triangles`;
``.lift``: :func:`sre._delaunay.lift_and_filter`) by wrapping them in this process, runs ``--runs``
analyses (after three untimed ones, each with ``gc.collect()`` and the served allocator's settle
before it, as the main benchmark's children do), and prints the run with the median wall time:

    thread  stage            start ->   end   (ms)

then each thread's time in stages and outside them (waiting, mostly) over the call. A developer's tool (it wraps private names; a
test keeps it working), not a target: the intervals add a few microseconds each.
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import threading
import time
from contextlib import contextmanager
from typing import Any, Iterator

__all__ = ["main", "record", "render"]

Event = tuple[str, str, float, float]      # (thread, stage, start ms, end ms) from the call's start


def _thread() -> str:
    name = threading.current_thread().name
    return "Main" if name == "MainThread" else name


@contextmanager
def _recording() -> Iterator[list[tuple[str, str, float, float]]]:
    """Wrap the pipeline's stage clock and the meshes' steps; yield the list the intervals go to."""
    import sre._delaunay as delaunay
    import sre.pipeline as pipeline

    events: list[tuple[str, str, float, float]] = []
    stage = pipeline._Clock.stage

    @contextmanager
    def timed_stage(self: Any, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        with stage(self, name):
            yield
        events.append((_thread(), name, t0, time.perf_counter()))

    def timed(fn: Any, label: str) -> Any:
        def call(*args: Any, **kw: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                events.append((_thread(), label, t0, time.perf_counter()))
        return call

    steps = {"view_sphere_triangles": ".triangulation", "lift_and_filter": ".lift"}
    saved = {name: getattr(delaunay, name) for name in steps}
    pipeline._Clock.stage = timed_stage
    for name, label in steps.items():
        setattr(delaunay, name, timed(saved[name], label))
    try:
        yield events
    finally:
        pipeline._Clock.stage = stage
        for name, fn in saved.items():
            setattr(delaunay, name, fn)


def record(points: Any, kwargs: dict[str, Any], runs: int, warmup: int = 3) -> list[tuple[float, list[Event]]]:
    """``runs`` timed analyses of ``points``: each run's wall time [ms] and its intervals, ms from its start."""
    import sre
    from service.worker import JobMemory

    settle = JobMemory().settle
    for _ in range(warmup):
        sre.analyze(points, **kwargs)
    out = []
    with _recording() as events:
        for _ in range(runs):
            gc.collect()
            settle()
            events.clear()
            t0 = time.perf_counter()
            sre.analyze(points, **kwargs)
            wall = (time.perf_counter() - t0) * 1e3
            out.append((wall, sorted(((th, name, (a - t0) * 1e3, (b - t0) * 1e3) for th, name, a, b in events),
                                     key=lambda e: e[2])))
    return out


def _busy(events: list[Event], thread: str) -> float:
    """Time [ms] the thread spends in its top-level stages (steps inside stages are not added twice)."""
    spans = sorted((a, b) for th, name, a, b in events if th == thread and not name.startswith("."))
    total, end = 0.0, -1.0
    for a, b in spans:
        if b > end:
            total += b - max(a, end)
            end = b
    return total


def render(name: str, runs: list[tuple[float, list[Event]]]) -> str:
    walls = sorted(w for w, _ in runs)
    wall, events = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
    lines = [f"{name}: wall median {statistics.median(walls):.1f} ms [{walls[0]:.1f}..{walls[-1]:.1f}] over "
             f"{len(runs)} runs; the median run ({wall:.1f} ms):"]
    for th, stage, a, b in events:
        lines.append(f"  {th:6s}  {stage:15s} {a:6.1f} -> {b:6.1f}  ({b - a:5.1f})")
    for th in sorted({e[0] for e in events}):
        busy = _busy(events, th)
        lines.append(f"  {th}: {busy:.1f} ms in stages, {wall - busy:.1f} ms outside them (waiting, or work no stage "
                     "times)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from .bench_child import _analyze_kwargs
    from .bench_probe import memory_probe
    from .bench_workloads import select_workloads, synthetic_workloads

    known = {w.name: w for w in synthetic_workloads()}
    ap = argparse.ArgumentParser(prog="python -m tests.bench.bench_timeline", description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="vlp16_30k,ring32_16k",
                    help=f"comma-separated substrings of workload names, as for python -m tests.bench (of {', '.join(known)})")
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--params", default=None, help="JSON dict of sre.Params, for every run")
    args = ap.parse_args(argv)
    names, unknown = select_workloads(args.only, known)
    if unknown or args.runs < 1:
        ap.error(f"no workload matches {unknown}" if unknown else "--runs must be >= 1")
    for n in names:
        inp = known[n].build()
        kw = _analyze_kwargs(inp, json.loads(args.params) if args.params else None)
        before = memory_probe()
        runs = record(inp.points, kw, args.runs)
        print(render(n, runs))
        print(f"  memory probe {before:.0f} ns before, {memory_probe():.0f} ns after (tests/bench/bench_probe.py)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
