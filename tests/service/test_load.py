"""Overload: 4x the sustainable rate for 30 s against a real server (loopback), with /v1/health probed throughout.

The hard figures (the issue's: admitted p99 <= 2x the unloaded p99, /v1/health < 100 ms) are
measured by ``python -m tests.bench.bench_load`` and kept in BENCHMARKS.md; this machine is
shared, so the bounds here are generous but still fail for a server that queues without
bound (latency grows with the 30 s of backlog), stalls its event loop, or answers anything
but 200 and 429. The load client measures its own event loop's lateness too: a run in which
the machine stalled the client itself (over 0.4 s late; 22-94 ms in good runs here, 471 ms in
the CI run that failed on a host pause) measures nothing and is repeated, up to three times.
The server runs in another process, so its own stalls do not show in the client's lateness.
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
CLIENT_LAG_BOUND_S = 0.4        # the client this late: the host stalled (22-94 ms in good runs, 471 ms in a bad one)
ATTEMPTS = 3


def test_four_times_the_sustainable_rate_gives_only_200_and_429_with_bounded_latency():
    scan = doorway_scan()
    body = msgpack.packb({"points": codec.encode_array(scan.points, binary=True),
                          "pose": {"matrix": scan.base_pose.tolist()},
                          "sensor_to_base": {"matrix": scan.sensor_to_base.tolist()}, "grid": SMALL_GRID})
    stalled = []
    for _ in range(ATTEMPTS):
        # The client runs in pytest's process, whose heap the earlier tests have grown: frozen, so that a
        # full garbage collection of it cannot stall the client's loop in the middle of a run.
        gc.collect()
        gc.freeze()
        try:
            with running_server(workers=2, request_timeout_s=30) as s:   # queue: the default (1 for 2 workers)
                rep = run_load(s.url, body, unloaded=10, concurrency=2, sustain_s=8.0, factor=4.0, overload_s=30.0)
        finally:
            gc.unfreeze()
        fig = rep.summary()
        print(f"\nload: {fig}")
        if rep.client_lag_max_s < CLIENT_LAG_BOUND_S:
            break
        stalled.append(fig["client_lag_max_ms"])     # the measuring client itself stalled: no figure is valid
    else:
        pytest.skip(f"the machine stalled the load client itself in {ATTEMPTS} runs (its event loop up to "
                    f"{max(stalled):.0f} ms late): no latency measured here is the server's")
    assert set(rep.statuses) <= {200, 429}, fig
    assert rep.statuses[429] > rep.statuses[200] > 0, fig                # overloaded, and still serving
    assert set(rep.codes) <= {"queue_full", "memory_full"}, fig
    assert fig["admitted_p99_over_unloaded_p99"] <= LATENCY_RATIO_BOUND, fig
    assert rep.health_failures == 0 and len(rep.health_s) > 100, fig
    assert fig["health_p99_ms"] / 1e3 < HEALTH_P99_BOUND_S and fig["health_max_ms"] / 1e3 < HEALTH_MAX_BOUND_S, fig
