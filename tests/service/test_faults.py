"""Fault injection against a real server: kill -9 of an idle and a busy worker, SIGSTOP of a busy one, a
worker that cannot import, SIGKILL of the server itself, SIGTERM while a worker hangs.

Each fault must give the answer the README's "Failure behaviour" promises, and be followed by
correct answers (byte-identical to ``sre.analyze``) within seconds. Every wait is bounded.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from functools import lru_cache

import httpx
import msgpack
import numpy as np
import pytest

import sre
from api import codec

from . import _jobs
from ._server import alive, children_of, running_server
from .conftest import SMALL_GRID, doorway_scan

MSGPACK = {"Content-Type": codec.MSGPACK}
RECOVER_S = 30.0    # a replacement worker warms up in 1-3 s on an idle 2-core machine; generous when loaded
TIMEOUT_S = 4.0     # the servers' request_timeout_s


@lru_cache
def _small() -> tuple[bytes, dict[str, bytes]]:
    """The doorway scan's request and the cost layer sre.analyze gives for it (the truth)."""
    scan = doorway_scan()
    kw = {"pose": {"matrix": scan.base_pose.tolist()}, "sensor_to_base": {"matrix": scan.sensor_to_base.tolist()},
          "grid": SMALL_GRID}
    body = msgpack.packb({"points": codec.encode_array(scan.points, binary=True), **kw, "layers": ["cost", "known"]})
    local = sre.analyze(scan.points, **kw)
    return body, {n: local.layers[n].tobytes() for n in ("cost", "known")}


@lru_cache
def _heavy() -> bytes:
    """A seeded 300 000-point open terrain: one to three seconds of analysis (time to hit the busy worker)."""
    rng = np.random.default_rng(3)
    xy = rng.uniform(-15.0, 15.0, size=(300_000, 2))
    z = -1.7 + 0.1 * np.sin(xy[:, 0]) + rng.normal(0.0, 0.01, len(xy))
    pts = np.column_stack([xy, z])
    return msgpack.packb({"points": codec.encode_array(pts, binary=True), "layers": ["cost"]})


def _assert_correct(server) -> None:
    """A correct answer arrives within RECOVER_S (a 503 while the replacement warms up is retried)."""
    body, truth = _small()
    deadline = time.monotonic() + RECOVER_S
    with server.client(30.0) as c:
        while True:
            r = c.post("/v1/analyze", content=body, headers=MSGPACK)
            if r.status_code == 200:
                break
            assert r.status_code == 503 and r.headers["retry-after"] == "1", (r.status_code, r.content[:300])
            assert time.monotonic() < deadline, "no correct answer within RECOVER_S"
            time.sleep(0.1)
    layers = msgpack.unpackb(r.content)["layers"]
    for name, data in truth.items():
        assert layers[name]["data"] == data, name


def _wait(predicate, timeout_s: float = RECOVER_S, what: str = "condition") -> float:
    t0 = time.monotonic()
    while not predicate():
        assert time.monotonic() - t0 < timeout_s, f"{what} not met within {timeout_s} s"
        time.sleep(0.02)
    return time.monotonic() - t0


def _ready(server) -> httpx.Response:
    with server.client(5.0) as c:
        return c.get("/v1/ready")


def _metric(server, name: str) -> float:
    with server.client(5.0) as c:
        text = c.get("/metrics").text
    m = re.search(rf"^{re.escape(name)} ([0-9.e+-]+)$", text, re.M)
    return float(m.group(1)) if m else 0.0


def _workers(server) -> list[int]:
    """The server's worker processes (its other child is multiprocessing's resource tracker)."""
    out = []
    for p in children_of(server.proc.pid):
        try:
            with open(f"/proc/{p}/cmdline") as f:
                if "spawn_main" in f.read():
                    out.append(p)
        except OSError:
            pass
    return out


def _worker(server) -> int:
    (pid,) = _workers(server)
    return pid


def _post_in_background(server, body: bytes, path: str = "/v1/analyze") -> subprocess.Popen:
    """curl in its own process: the request runs while the test injects the fault."""
    return subprocess.Popen(["python3", "-c", (
        "import sys, urllib.request, urllib.error, json\n"
        f"req = urllib.request.Request('{server.url}{path}', data=sys.stdin.buffer.read(), "
        "headers={'Content-Type': 'application/msgpack', 'Accept': 'application/json'})\n"
        "try:\n    r = urllib.request.urlopen(req, timeout=60); print(json.dumps([r.status, None, None]))\n"
        "except urllib.error.HTTPError as e:\n"
        "    print(json.dumps([e.code, e.headers.get('Retry-After'), json.loads(e.read())]))\n")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=False)


def _start_busy(server, path: str = "/v1/analyze", body: bytes | None = None) -> subprocess.Popen:
    proc = _post_in_background(server, b"", path)
    proc.stdin.write(_heavy() if body is None else body)
    proc.stdin.close()
    _wait(lambda: _metric(server, "sre_queue_running") == 1.0, 30.0, "a running job")
    return proc


def _result(proc: subprocess.Popen) -> tuple[int, str | None, dict | None]:
    proc.wait(90)                      # bounded: the client's own timeout is 60 s
    with proc.stdout:
        return tuple(json.loads(proc.stdout.read()))


@pytest.fixture(scope="module")
def one_worker():
    with running_server(workers=1, queue_size=2, request_timeout_s=TIMEOUT_S, memory_budget_bytes=0) as s:
        yield s


def test_kill_9_of_the_idle_worker_is_seen_at_once_and_replaced(one_worker):
    victim = _worker(one_worker)
    before = _metric(one_worker, 'sre_worker_restarts_total{reason="died"}')
    os.kill(victim, signal.SIGKILL)
    _wait(lambda: _ready(one_worker).status_code == 503, 5.0, "/v1/ready 503")
    reason = _ready(one_worker).json()["error"]["message"]
    assert "restarting: the previous worker was killed by SIGKILL" in reason
    took = _wait(lambda: _ready(one_worker).status_code == 200, RECOVER_S, "ready again")
    _assert_correct(one_worker)
    assert _metric(one_worker, 'sre_worker_restarts_total{reason="died"}') == before + 1
    assert _worker(one_worker) != victim and not alive(victim)
    assert took < RECOVER_S
    assert "killed by SIGKILL while idle; starting a replacement" in one_worker.log()


def test_kill_9_of_the_busy_worker_is_503_worker_lost_then_correct_answers(one_worker):
    victim = _worker(one_worker)
    proc = _start_busy(one_worker)
    os.kill(victim, signal.SIGKILL)
    status, retry_after, body = _result(proc)
    assert (status, retry_after, body["error"]["code"]) == (503, "1", "worker_lost")
    assert "killed by SIGKILL" in body["error"]["message"]
    _assert_correct(one_worker)


def test_a_worker_killed_mid_scan_loses_no_accepted_scan(one_worker):
    """A map scan whose worker dies is a retryable 503 and leaves the map exactly as it was: every 200 is in it."""
    from api.client import Client
    from sre.mapping import TerrainMap
    from tests.courses import corridor, drive, straight_poses

    grid = {"size": [8.0, 8.0], "resolution": 0.2, "yaw_bins": 4}
    scans = list(drive(corridor(), straight_poses(0.0, 1.5, 0.5)).updates())
    lib = TerrainMap.from_spec(grid)
    for points, u in scans:
        lib.update(points, **u)
    with Client(one_worker.url, timeout=60.0) as c:
        m = c.create_map(grid=grid)
        for points, u in scans[:2]:
            c.add_scan(m.id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp=u["stamp"])
        before = c.get_map(m.id)
        heavy = msgpack.unpackb(_heavy())
        heavy = msgpack.packb({"points": heavy["points"], "stamp": 10.0})
        victim = _worker(one_worker)
        proc = _start_busy(one_worker, f"/v1/maps/{m.id}/scans", heavy)
        os.kill(victim, signal.SIGKILL)
        status, retry_after, body = _result(proc)
        assert (status, retry_after, body["error"]["code"]) == (503, "1", "worker_lost")
        _wait(lambda: _ready(one_worker).status_code == 200, RECOVER_S, "ready again")
        after = c.get_map(m.id)
        assert after.scans == 2 and after.stamp == before.stamp
        assert all(after.layers[n].tobytes() == before.layers[n].tobytes() for n in before.layers)
        for points, u in scans[2:]:                   # the stamp 10 scan was never applied: older ones still fit
            c.add_scan(m.id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp=u["stamp"])
        final = c.get_map(m.id)
        c.delete_map(m.id)
    assert all(final.layers[n].tobytes() == lib.layers[n].tobytes() for n in lib.layers)


def test_sigstop_of_the_busy_worker_is_504_then_it_is_replaced(one_worker):
    victim = _worker(one_worker)
    before = _metric(one_worker, 'sre_worker_restarts_total{reason="timeout"}')
    proc = _start_busy(one_worker)
    os.kill(victim, signal.SIGSTOP)
    t0 = time.monotonic()
    status, _, body = _result(proc)
    assert (status, body["error"]["code"]) == (504, "timeout")
    assert time.monotonic() - t0 < TIMEOUT_S + 2.0
    _wait(lambda: not alive(victim), 5.0, "the stopped worker killed")
    _assert_correct(one_worker)
    assert _metric(one_worker, 'sre_worker_restarts_total{reason="timeout"}') == before + 1


def test_a_worker_that_cannot_import_is_reported_within_seconds_then_recovers(tmp_path):
    marker = tmp_path / "fail"
    marker.touch()
    with running_server(module="tests.service._fault_server", wait_ready=False, allow_tracebacks=True,
                        extra_env={_jobs.MARKER_ENV: str(marker)}, workers=1) as s:
        took = _wait(lambda: "ModuleNotFoundError" in _ready(s).text, 15.0, "the reason in /v1/ready")
        assert took < 10.0
        r = _ready(s)
        assert r.status_code == 503 and "failed to start (attempt" in r.json()["error"]["message"]
        assert "sre_test_module_that_does_not_exist" in s.log()          # the worker's traceback, in the log
        with s.client(5.0) as c:
            assert c.get("/v1/health").status_code == 200                  # alive, retrying
            r = c.post("/v1/analyze", content=_small()[0], headers=MSGPACK)
        assert r.status_code == 503 and msgpack.unpackb(r.content)["error"]["code"] == "not_ready"
        marker.unlink()
        _wait(lambda: _ready(s).status_code == 200, RECOVER_S, "ready after the fix")
        _assert_correct(s)


def test_workers_die_with_a_sigkilled_server():
    with running_server(workers=2) as s:
        workers, children = _workers(s), children_of(s.proc.pid)
        assert len(workers) == 2
        os.kill(s.proc.pid, signal.SIGKILL)
        s.proc.wait(5)
        _wait(lambda: not any(alive(p) for p in children), 5.0, "no orphaned worker (nor resource tracker)")


def test_sigterm_while_a_worker_hangs_exits_within_the_bounds():
    with running_server(workers=1, request_timeout_s=TIMEOUT_S, shutdown_grace_s=1) as s:
        victim = _worker(s)
        proc = _start_busy(s)
        os.kill(victim, signal.SIGSTOP)
        t0 = time.monotonic()
        os.kill(s.proc.pid, signal.SIGTERM)
        code = s.proc.wait(TIMEOUT_S + 15.0)
        assert time.monotonic() - t0 < TIMEOUT_S + 10.0
        assert code in (0, -signal.SIGTERM)   # uvicorn re-raises the SIGTERM it handled (tini maps 143 to 0)
        assert "Application shutdown complete" in s.log()
        assert _result(proc)[0] in (503, 504)
        _wait(lambda: not alive(victim), 5.0, "the hung worker killed")
