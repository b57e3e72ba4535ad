"""The chain under test: scan -> (live server | sre.analyze) -> layers -> plan.

``analyze_terrain`` analyses a :class:`~tests.e2e.terrains.Terrain`'s drone scan. When the
``service`` and ``api`` packages import, it goes through a real server: ``uvicorn
service.app:app`` in a subprocess on a free loopback port (one per test session, started
with a timeout and stopped after), the scan POSTed as msgpack by ``api.client``; otherwise
it calls ``sre.analyze`` directly. Either way the test gets an answer with ``grid``,
``layers`` and ``modes`` (``SRE_E2E_DIRECT=1`` forces the direct path). Answers are cached
per terrain for the session.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

from . import terrains

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 120.0     # spawn + imports + the workers' warm-up analysis on a loaded 2-core box
STOP_TIMEOUT_S = 20.0
REQUEST_TIMEOUT_S = 120.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM the server's process group (it and its worker processes), SIGKILL if it lingers."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    try:
        os.killpg(proc.pid, signal.SIGKILL)          # stray workers of a killed server
    except ProcessLookupError:
        pass


@contextmanager
def live_server() -> Iterator[str]:
    """``uvicorn service.app:app`` on a free 127.0.0.1 port; yields its URL once ``/v1/ready`` says 200."""
    import httpx

    env = {k: v for k, v in os.environ.items() if not k.startswith("SRE_")}
    env.update(SRE_WORKERS="1", SRE_QUEUE_SIZE="4", SRE_REQUEST_TIMEOUT_S=str(REQUEST_TIMEOUT_S),
               SRE_LOG_LEVEL="warning", PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""))
    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="sre-e2e-") as tmp:
        log_path = Path(tmp) / "server.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "service.app:app", "--host", "127.0.0.1",
                                     "--port", str(port), "--log-level", "warning"], cwd=REPO, env=env, stdout=log,
                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            with httpx.Client(base_url=url, timeout=httpx.Timeout(5.0)) as c:
                while True:
                    try:
                        if c.get("/v1/ready").status_code == 200:
                            break
                    except httpx.TransportError:
                        pass
                    if proc.poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError(f"server did not get ready:\n{log_path.read_text(errors='replace')}")
                    time.sleep(0.2)
            yield url
        finally:
            _stop(proc)


def _direct(terrain: terrains.Terrain) -> Any:
    import sre

    scan, pose, mount = terrains.drone_scan(terrain)
    return sre.analyze(scan.points, pose=pose, sensor_to_base=mount, grid=terrain.grid,
                       sensor_fov=scan.sensor.directions())


def _service_available() -> bool:
    if os.environ.get("SRE_E2E_DIRECT") == "1":
        return False
    return all(importlib.util.find_spec(m) is not None for m in ("service", "api", "uvicorn", "httpx"))


@pytest.fixture(scope="session")
def analyze_terrain() -> Iterator[Callable[[terrains.Terrain], Any]]:
    """``f(terrain) -> answer`` (cached by scene name), through a live server when there is one."""
    cache: dict[str, Any] = {}
    if not _service_available():
        def direct(terrain: terrains.Terrain) -> Any:
            key = repr((terrain.scene.name, terrain.scene.truth, terrain.size, terrain.resolution))
            if key not in cache:
                cache[key] = _direct(terrain)
            return cache[key]

        direct.via = "sre.analyze"  # type: ignore[attr-defined]
        yield direct
        return

    from api.client import Client

    with live_server() as url, Client(url, timeout=REQUEST_TIMEOUT_S) as client:
        def served(terrain: terrains.Terrain) -> Any:
            key = repr((terrain.scene.name, terrain.scene.truth, terrain.size, terrain.resolution))
            if key not in cache:
                scan, pose, mount = terrains.drone_scan(terrain)
                cache[key] = client.analyze(scan.points, pose=pose, sensor_to_base=mount, grid=terrain.grid,
                                            dtype="<f4")
            return cache[key]

        served.via = url  # type: ignore[attr-defined]
        yield served
