"""Fixtures: synthetic scans and real servers (uvicorn subprocesses on free loopback ports)."""

from __future__ import annotations

from functools import lru_cache

import pytest

from ._server import running_server

TOKEN = "test-token-1"
SMALL_GRID = {"size": [4.0, 4.0], "resolution": 0.2, "yaw_bins": 4}


@lru_cache
def doorway_scan():
    """A doorway 2.3 m ahead seen by a 16-beam lidar 1.7 m up (sre.scenes), about 5 000 points."""
    from sre import scenes

    return scenes.doorway().scan(scenes.SpinningLidar(azimuth_step_deg=0.4), seed=0, with_seen_area=False)


@pytest.fixture(scope="session")
def scan():
    return doorway_scan()


@pytest.fixture(scope="session")
def server():
    """Defaults except 2 process workers and a queue of 4 (the default limits: 64 MiB, 2 M points)."""
    with running_server(workers=2, queue_size=4, request_timeout_s=30) as s:
        yield s


@pytest.fixture(scope="session")
def tight_server():
    """Auth on, 1 thread worker, a queue of 1, 2 MB bodies, 100 000 points."""
    with running_server(workers=1, queue_size=1, executor="thread", auth_tokens=f"{TOKEN},other-token",
                        max_body_bytes=2_000_000, max_points=100_000, request_timeout_s=30) as s:
        yield s
