"""The chain under test: scan -> (live server | sre.analyze) -> layers -> plan.

``analyze_terrain`` analyses a :class:`~tests.e2e.terrains.Terrain`'s drone scan. When the
``service`` and ``api`` packages import, it goes through a real server: ``python -m
service`` in a subprocess on a free loopback port (one per test session, started with a
timeout and stopped after, by ``tests/service/_server.py``), the scan POSTed as msgpack by ``api.client``; otherwise
it calls ``sre.analyze`` directly. Either way the test gets an answer with ``grid``,
``layers`` and ``modes`` (``SRE_E2E_DIRECT=1`` forces the direct path). Answers are cached
per terrain for the session.
"""

from __future__ import annotations

import importlib.util
import os
from contextlib import contextmanager
from typing import Any, Callable, Iterator

import pytest

from . import terrains

REQUEST_TIMEOUT_S = 120.0


@contextmanager
def live_server() -> Iterator[str]:
    """``python -m service`` on a free 127.0.0.1 port (the service tests' launcher); yields its URL when ready."""
    from tests.service._server import running_server

    with running_server(workers=1, queue_size=4, request_timeout_s=REQUEST_TIMEOUT_S) as server:
        yield server.url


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
