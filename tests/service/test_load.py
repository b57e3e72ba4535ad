"""Overload: 4x the sustainable rate for 30 s against a real server (loopback), with /v1/health probed throughout.

The hard figures (the issue's: admitted p99 <= 2x the unloaded p99, /v1/health < 100 ms) are
measured by ``python -m tests.bench.bench_load`` and kept in BENCHMARKS.md; this machine is
shared, so the bounds here are looser but still fail for a server that queues without bound
(latency grows with the 30 s of backlog), stalls its event loop, or answers anything but 200
and 429 (checked in every run).

The latency bounds must hold in one of up to three runs: on this 2-core VM the load client,
the server and two workers share the cores and the hypervisor takes up to 560 ms of one vCPU
in the worst second of some runs. The load client also measures the machine
(``LoadReport.disturbed``: its own loop's lateness, the hypervisor's steal from each vCPU,
other processes' CPU time); where every run was so disturbed the test is skipped with the
reasons. The client is :mod:`tests.service.loopback_client`, not httpx: httpx's pool, not
the server, stalled runs at about 150 requests/s (that module says how).
"""

from __future__ import annotations

import gc

import msgpack
import pytest

from api import codec

from ._server import running_server
from .conftest import SMALL_GRID, doorway_scan
from .load import run_load

LATENCY_RATIO_BOUND = 3.0       # the target is 2 (BENCHMARKS.md: 1.76-2.2); a backlog would reach ~100
HEALTH_P99_BOUND_S = 0.1        # the target (BENCHMARKS.md: 10-18 ms); a stalled loop takes seconds
HEALTH_MAX_BOUND_S = 1.0
OVERLOAD_S = 30.0
OVERLOAD_OVERRUN = 1.2          # the overload phase's wall time over its schedule (a stall: 54 s of 30)
ATTEMPTS = 3


def test_four_times_the_sustainable_rate_gives_only_200_and_429_with_bounded_latency():
    scan = doorway_scan()
    body = msgpack.packb({"points": codec.encode_array(scan.points, binary=True),
                          "pose": {"matrix": scan.base_pose.tolist()},
                          "sensor_to_base": {"matrix": scan.sensor_to_base.tolist()}, "grid": SMALL_GRID})
    runs = []
    for _ in range(ATTEMPTS):
        # The client runs in pytest's process, whose heap the earlier tests have grown: frozen, so that a
        # full garbage collection of it cannot stall the client's loop in the middle of a run.
        gc.collect()
        gc.freeze()
        try:
            with running_server(workers=2, request_timeout_s=30) as s:   # queue: the default (1 for 2 workers)
                rep = run_load(s.url, body, unloaded=10, concurrency=2, sustain_s=8.0, factor=4.0,
                               overload_s=OVERLOAD_S, server_group=s.proc.pid)
        finally:
            gc.unfreeze()
        fig = rep.summary()
        print(f"\nload: {fig}")
        assert set(rep.statuses) <= {200, 429}, fig
        assert rep.statuses[429] > rep.statuses[200] > 0, fig                # overloaded, and still serving
        assert set(rep.codes) <= {"queue_full", "memory_full"}, fig
        assert rep.health_failures == 0 and len(rep.health_s) > 100, fig
        why = rep.disturbed()
        runs.append((why, fig))
        if _latency_bounded(fig):
            return
    if all(why is not None for why, _ in runs):
        pytest.skip(f"the machine was busy or stalled in all {ATTEMPTS} runs ({'; '.join(w for w, _ in runs)}): "
                    "no latency measured here is the server's")
    pytest.fail("admitted or health latency out of bounds in every undisturbed run: " + "; ".join(
        f"{why or 'undisturbed'}: ratio {fig['admitted_p99_over_unloaded_p99']}, health p99 {fig['health_p99_ms']} ms, "
        f"max {fig['health_max_ms']} ms, overload {fig['overload_seconds']} s of {OVERLOAD_S:.0f}"
        for why, fig in runs))


def _latency_bounded(fig: dict) -> bool:
    return (fig["admitted_p99_over_unloaded_p99"] <= LATENCY_RATIO_BOUND
            and fig["health_p99_ms"] / 1e3 < HEALTH_P99_BOUND_S and fig["health_max_ms"] / 1e3 < HEALTH_MAX_BOUND_S
            and fig["overload_seconds"] <= OVERLOAD_S * OVERLOAD_OVERRUN)


def test_a_run_is_disturbed_by_a_late_client_a_stolen_vcpu_or_other_processes():
    from .load import LoadReport

    assert LoadReport(client_lag_max_s=0.05, steal_max_s=0.02, foreign_cpu_share=0.03).disturbed() is None
    assert LoadReport().disturbed() is None                              # not measurable: not disturbed
    assert "client" in LoadReport(client_lag_max_s=0.5).disturbed()
    assert "hypervisor" in LoadReport(steal_max_s=0.6).disturbed()
    assert "other processes" in LoadReport(foreign_cpu_share=0.4).disturbed()


def test_the_latency_bounds_pass_a_bounded_run_and_fail_a_backlog_or_a_stalled_loop():
    ok = {"admitted_p99_over_unloaded_p99": 1.8, "health_p99_ms": 45.0, "health_max_ms": 120.0,
          "overload_seconds": 30.1}
    assert _latency_bounded(ok)
    assert not _latency_bounded(dict(ok, overload_seconds=54.5))                     # requests stuck in the client
    assert not _latency_bounded(dict(ok, admitted_p99_over_unloaded_p99=90.0))     # 30 s of backlog
    assert not _latency_bounded(dict(ok, health_max_ms=3400.0))                      # the event loop stalled
