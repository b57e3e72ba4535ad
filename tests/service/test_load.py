"""Overload: 4x the sustainable rate for 30 s against a real server (loopback), with /v1/health probed throughout.

The hard figures (the issue's: admitted p99 <= 2x the unloaded p99, /v1/health < 100 ms) are
measured by ``python -m tests.bench.bench_load`` and kept in BENCHMARKS.md; this machine is
shared, so the bounds here are generous but still fail for a server that queues without
bound (latency grows with the 30 s of backlog), stalls its event loop, or answers anything
but 200 and 429. The load client also measures the machine (``LoadReport.disturbed``): its own event loop's
lateness (22-94 ms in good runs here, 471 ms in a CI run that failed on a host pause), the
hypervisor's steal from each vCPU, and the CPU time of processes other than the server's and
its own. The server runs in another process, so a stall of the vCPU it runs on does not show in
the client's lateness (a CI run: client 65 ms late, yet /v1/health took 3.4 s once and the
admitted p99 was 2.5 s). A run so disturbed measures nothing and is repeated, up to three times.
"""

from __future__ import annotations

import gc

import msgpack
import pytest

from api import codec

from ._server import running_server
from .conftest import SMALL_GRID, doorway_scan
from .load import run_load

LATENCY_RATIO_BOUND = 3.0       # the target is 2 (BENCHMARKS.md); a backlog would reach ~100
HEALTH_P99_BOUND_S = 0.25       # the target is 0.1; a stalled loop takes seconds
HEALTH_MAX_BOUND_S = 1.0
ATTEMPTS = 3


def test_four_times_the_sustainable_rate_gives_only_200_and_429_with_bounded_latency():
    scan = doorway_scan()
    body = msgpack.packb({"points": codec.encode_array(scan.points, binary=True),
                          "pose": {"matrix": scan.base_pose.tolist()},
                          "sensor_to_base": {"matrix": scan.sensor_to_base.tolist()}, "grid": SMALL_GRID})
    disturbed = []
    for _ in range(ATTEMPTS):
        # The client runs in pytest's process, whose heap the earlier tests have grown: frozen, so that a
        # full garbage collection of it cannot stall the client's loop in the middle of a run.
        gc.collect()
        gc.freeze()
        try:
            with running_server(workers=2, request_timeout_s=30) as s:   # queue: the default (1 for 2 workers)
                rep = run_load(s.url, body, unloaded=10, concurrency=2, sustain_s=8.0, factor=4.0, overload_s=30.0,
                               server_group=s.proc.pid)
        finally:
            gc.unfreeze()
        fig = rep.summary()
        print(f"\nload: {fig}")
        why = rep.disturbed()
        if why is None:
            break
        disturbed.append(why)                       # the machine, not the server, set the figures
    else:
        pytest.skip(f"the machine was busy or stalled in all {ATTEMPTS} runs ({'; '.join(disturbed)}): "
                    "no latency measured here is the server's")
    assert set(rep.statuses) <= {200, 429}, fig
    assert rep.statuses[429] > rep.statuses[200] > 0, fig                # overloaded, and still serving
    assert set(rep.codes) <= {"queue_full", "memory_full"}, fig
    assert fig["admitted_p99_over_unloaded_p99"] <= LATENCY_RATIO_BOUND, fig
    assert rep.health_failures == 0 and len(rep.health_s) > 100, fig
    assert fig["health_p99_ms"] / 1e3 < HEALTH_P99_BOUND_S and fig["health_max_ms"] / 1e3 < HEALTH_MAX_BOUND_S, fig


def test_a_run_is_disturbed_by_a_late_client_a_stolen_vcpu_or_other_processes():
    from .load import LoadReport

    assert LoadReport(client_lag_max_s=0.05, steal_max_s=0.02, foreign_cpu_share=0.03).disturbed() is None
    assert LoadReport().disturbed() is None                              # not measurable: not disturbed
    assert "client" in LoadReport(client_lag_max_s=0.5).disturbed()
    assert "hypervisor" in LoadReport(steal_max_s=0.6).disturbed()
    assert "other processes" in LoadReport(foreign_cpu_share=0.4).disturbed()
