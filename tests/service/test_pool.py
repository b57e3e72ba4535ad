"""The bounded work queue, with jobs that block on events: deterministic, no analysis involved."""

from __future__ import annotations

import asyncio
import os
import threading

import pytest

from api.errors import InternalServerError, NotReadyError, QueueFullError, ServerTimeoutError
from service.pool import WorkPool

WAIT_S = 10.0   # bound on every blocking wait in these tests


def _blocking(started: threading.Event, release: threading.Event, value: object) -> object:
    started.set()
    if not release.wait(WAIT_S):
        raise RuntimeError("never released")
    return value


def _echo(value: object, queued_ms: float) -> tuple[object, float]:
    return value, queued_ms


def _die() -> None:          # a native crash in a worker process, as open3d could have
    os._exit(3)


def test_capacity_is_workers_plus_queue_and_the_rest_get_queue_full():
    async def main():
        pool = WorkPool(workers=1, queue_size=1, executor="thread")
        await pool.start()
        started, release = threading.Event(), threading.Event()
        first = asyncio.create_task(pool.submit(_blocking, lambda q: (started, release, "a"), timeout_s=WAIT_S))
        await asyncio.to_thread(started.wait, WAIT_S)
        second = asyncio.create_task(pool.submit(_echo, lambda q: ("b", q), timeout_s=WAIT_S))
        await asyncio.sleep(0.05)
        assert (pool.running, pool.waiting, pool.admitted) == (1, 1, 2)
        with pytest.raises(QueueFullError, match="1 workers are busy and 1 requests are waiting"):
            pool.check_capacity()
        with pytest.raises(QueueFullError):
            await pool.submit(_echo, lambda q: ("c", q), timeout_s=WAIT_S)
        release.set()
        assert await first == "a"
        value, queued_ms = await second
        assert value == "b" and queued_ms >= 40.0        # it waited for the first job
        assert pool.admitted == 0
        await pool.close()

    asyncio.run(main())


def test_timeout_is_504_and_the_slot_stays_taken_until_the_job_ends():
    async def main():
        pool = WorkPool(workers=1, queue_size=0, executor="thread")
        await pool.start()
        started, release = threading.Event(), threading.Event()
        with pytest.raises(ServerTimeoutError, match="within 0.2 s"):
            await pool.submit(_blocking, lambda q: (started, release, "x"), timeout_s=0.2)
        assert pool.running == 1                          # the abandoned job still runs
        with pytest.raises(QueueFullError):
            pool.check_capacity()
        release.set()
        for _ in range(200):
            if pool.admitted == 0:
                break
            await asyncio.sleep(0.01)
        assert pool.admitted == 0
        assert await pool.submit(_echo, lambda q: ("y", q), timeout_s=WAIT_S) == ("y", pytest.approx(0, abs=50))
        await pool.close()

    asyncio.run(main())


def test_waiting_past_the_timeout_is_504_and_frees_the_place():
    async def main():
        pool = WorkPool(workers=1, queue_size=1, executor="thread")
        await pool.start()
        started, release = threading.Event(), threading.Event()
        first = asyncio.create_task(pool.submit(_blocking, lambda q: (started, release, 1), timeout_s=WAIT_S))
        await asyncio.to_thread(started.wait, WAIT_S)
        with pytest.raises(ServerTimeoutError, match="no worker became free"):
            await pool.submit(_echo, lambda q: (2, q), timeout_s=0.1)
        assert pool.waiting == 0 and pool.running == 1
        release.set()
        assert await first == 1
        await pool.close()

    asyncio.run(main())


def test_not_started_or_closed_is_not_ready():
    async def main():
        pool = WorkPool(workers=1, queue_size=0, executor="thread")
        with pytest.raises(NotReadyError):
            pool.check_capacity()
        await pool.start()
        assert await pool.broadcast(lambda: "warm") == ["warm"]
        await pool.close()
        with pytest.raises(NotReadyError):
            await pool.submit(_echo, lambda q: (1, q), timeout_s=1.0)

    asyncio.run(main())


def test_a_dead_worker_process_is_a_500_and_the_pool_recovers():
    async def main():
        pool = WorkPool(workers=1, queue_size=0, executor="process")
        await pool.start()
        with pytest.raises(InternalServerError, match="worker process died"):
            await pool.submit(_die, lambda q: (), timeout_s=60.0)
        assert pool.admitted == 0
        assert await pool.submit(_echo, lambda q: ("alive", 0.0), timeout_s=60.0) == ("alive", 0.0)
        await pool.close()

    asyncio.run(main())


@pytest.mark.parametrize("kw", [{"workers": 0, "queue_size": 1, "executor": "thread"},
                                {"workers": 1, "queue_size": -1, "executor": "thread"},
                                {"workers": 1, "queue_size": 1, "executor": "fork"}])
def test_bad_configuration(kw):
    with pytest.raises(ValueError):
        WorkPool(**kw)
