"""The supervisor and its admission: real spawned workers killed, stopped and failing, bounded in time.

Jobs are the small functions of :mod:`tests.service._jobs` (no analysis), so each test takes
about a second or two: a worker spawn is the dominant cost.
"""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time

import pytest

from api.errors import (
    MemoryFullError,
    NotReadyError,
    PayloadTooLargeError,
    QueueFullError,
    ServerTimeoutError,
    WorkerLostError,
)
from service import pool as pool_module
from service.pool import MAX_START_FAILURES, WorkPool

from . import _jobs

WAIT_S = 20.0   # bound on every wait in these tests (a worker spawn takes ~0.3 s on an idle machine)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


async def _until(predicate, timeout_s: float = WAIT_S, step_s: float = 0.01) -> float:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(step_s)
    return time.monotonic() - t0


def run(coro_fn, **pool_kw):
    """Run ``coro_fn(pool)`` with a started process pool (closed afterwards, bounded)."""
    async def main():
        kw = {"workers": 1, "queue_size": 2, "executor": "process", "warm_up": _jobs.warm_up} | pool_kw
        events = []
        pool = WorkPool(on_restart=events.append, **kw)
        pool.events = events
        await pool.start()
        try:
            assert await pool.wait_ready(WAIT_S), pool.not_ready_reason
            return await coro_fn(pool)
        finally:
            await asyncio.wait_for(pool.close(grace_s=1.0), 10.0)

    return asyncio.run(main())


async def _pid_of_job(pool) -> int:
    return await pool.submit(_jobs.pid, lambda q: (), timeout_s=WAIT_S)


def test_jobs_run_in_a_warm_worker_and_the_warm_up_result_is_kept():
    async def body(pool):
        assert pool.ready and pool.warm == 1 and pool.not_ready_reason is None
        assert pool.warm_up_result == f"warm {pool.worker_pids[0]}"
        assert await pool.submit(_jobs.echo, lambda q: ("x", q), timeout_s=WAIT_S) == ("x", pytest.approx(0, abs=50))
        assert await _pid_of_job(pool) == pool.worker_pids[0] != os.getpid()
        with pytest.raises(ValueError, match="bad input"):     # the job's own error, with its type
            await pool.submit(_jobs.raise_value_error, lambda q: ("bad input",), timeout_s=WAIT_S)
        assert pool.admitted == 0 and pool.reserved_bytes == 0

    run(body)


def test_kill_9_of_an_idle_worker_is_seen_and_replaced():
    async def body(pool):
        old = pool.worker_pids[0]
        os.kill(old, signal.SIGKILL)
        seen = await _until(lambda: not pool.ready)
        assert seen < 1.0                                        # the sentinel, not a poll
        assert "restarting: the previous worker was killed by SIGKILL" in pool.not_ready_reason
        await _until(lambda: pool.ready)
        assert pool.events == ["died"] and pool.restarts["died"] == 1
        new = await _pid_of_job(pool)                            # no BrokenProcessPool: a fresh worker answers
        assert new != old and not _alive(old)

    run(body)


def test_kill_9_of_a_busy_worker_is_503_worker_lost_then_answers():
    async def body(pool):
        victim = pool.worker_pids[0]
        task = asyncio.create_task(pool.submit(_jobs.sleep_then, lambda q: (30.0, "never"), timeout_s=WAIT_S))
        await _until(lambda: pool.running == 1)
        t0 = time.monotonic()
        os.kill(victim, signal.SIGKILL)
        with pytest.raises(WorkerLostError, match="killed by SIGKILL"):
            await task
        assert time.monotonic() - t0 < 1.0
        assert pool.admitted == 0 and pool.running == 0
        await _until(lambda: pool.ready)
        assert await pool.submit(_jobs.echo, lambda q: ("after", 0), timeout_s=WAIT_S) == ("after", 0)

    run(body)


def test_a_worker_that_exits_during_a_job_is_worker_lost():
    async def body(pool):
        with pytest.raises(WorkerLostError, match="exited with status 3"):
            await pool.submit(_jobs.die, lambda q: (3,), timeout_s=WAIT_S)
        await _until(lambda: pool.ready)
        assert pool.restarts == {"died": 1}

    run(body)


def test_sigstop_of_a_busy_worker_is_504_and_the_worker_is_replaced():
    async def body(pool):
        victim = pool.worker_pids[0]
        task = asyncio.create_task(pool.submit(_jobs.sleep_then, lambda q: (0.5, "late"), timeout_s=1.5))
        await _until(lambda: pool.running == 1)
        os.kill(victim, signal.SIGSTOP)                          # hung: no progress, no exit
        with pytest.raises(ServerTimeoutError, match="did not finish within 1.5 s"):
            await task
        await _until(lambda: not _alive(victim), 5.0)           # SIGKILL ends a stopped process too
        await _until(lambda: pool.ready)
        assert pool.events == ["timeout"] and pool.admitted == 0
        assert await pool.submit(_jobs.echo, lambda q: (1, 0), timeout_s=WAIT_S) == (1, 0)

    run(body)


def test_a_worker_that_cannot_import_is_reported_within_seconds_then_recovers(tmp_path, monkeypatch, caplog):
    marker = tmp_path / "fail"
    marker.touch()
    monkeypatch.setenv(_jobs.MARKER_ENV, str(marker))      # the spawned workers inherit it

    async def main():
        pool = WorkPool(workers=1, queue_size=0, warm_up=_jobs.warm_up_or_fail)
        await pool.start()
        try:
            took = await _until(lambda: "ModuleNotFoundError" in (pool.not_ready_reason or ""), 10.0)
            assert took < 5.0 and not pool.ready
            assert "attempt 1 of 5" in pool.not_ready_reason and "retrying in 0.5 s" in pool.not_ready_reason
            with pytest.raises(NotReadyError, match="no worker is warm"):
                pool.check_capacity()
            marker.unlink()                                  # the cause fixed: the next attempt starts
            await _until(lambda: pool.ready, 10.0)
            assert await pool.submit(_jobs.echo, lambda q: ("ok", 0), timeout_s=WAIT_S) == ("ok", 0)
            assert pool.restarts["start_failed"] >= 1
        finally:
            await pool.close(grace_s=1.0)

    with caplog.at_level("ERROR", logger="service.pool"):
        asyncio.run(main())
    text = caplog.text
    assert "failed to start (attempt 1 of 5): ModuleNotFoundError" in text
    assert "sre_test_module_that_does_not_exist" in text     # the worker's traceback is in the log


def test_start_failures_are_bounded_then_the_pool_gives_up(tmp_path, monkeypatch):
    marker = tmp_path / "fail"
    marker.touch()
    monkeypatch.setenv(_jobs.MARKER_ENV, str(marker))
    monkeypatch.setattr(pool_module, "START_BACKOFF_S", (0.05,))

    async def main():
        pool = WorkPool(workers=1, queue_size=0, warm_up=_jobs.warm_up_or_fail)
        await pool.start()
        try:
            await _until(lambda: pool.failed, 30.0)
            assert pool.restarts["start_failed"] == MAX_START_FAILURES
            await asyncio.sleep(0.3)
            assert pool.restarts["start_failed"] == MAX_START_FAILURES    # no more attempts: no busy loop
            assert "not retrying" in pool.not_ready_reason and pool.worker_pids == [None]
            with pytest.raises(NotReadyError, match="cannot start"):
                pool.check_capacity()
        finally:
            t0 = time.monotonic()
            await pool.close(grace_s=1.0)
            assert time.monotonic() - t0 < 3.0

    asyncio.run(main())


def test_close_kills_a_stopped_busy_worker_after_the_grace_period():
    async def main():
        pool = WorkPool(workers=1, queue_size=1, warm_up=_jobs.warm_up)
        await pool.start()
        assert await pool.wait_ready(WAIT_S)
        victim = pool.worker_pids[0]
        task = asyncio.create_task(pool.submit(_jobs.sleep_then, lambda q: (60.0, 0), timeout_s=120.0))
        await _until(lambda: pool.running == 1)
        waiter = asyncio.create_task(pool.submit(_jobs.echo, lambda q: (0, 0), timeout_s=120.0))
        await _until(lambda: pool.waiting == 1)
        os.kill(victim, signal.SIGSTOP)
        t0 = time.monotonic()
        await pool.close(grace_s=0.5)
        assert time.monotonic() - t0 < 4.0 and not _alive(victim)
        for t in (task, waiter):
            with pytest.raises(NotReadyError, match="shut"):
                await t

    asyncio.run(main())


def test_memory_admission_413_when_it_never_fits_429_while_the_budget_is_taken():
    async def body(pool):
        with pytest.raises(PayloadTooLargeError, match="memory budget of 1 MiB") as exc:
            pool.admit(2 * 2**20)
        assert exc.value.code == "too_many_points"
        first = pool.admit(700 * 1024)
        with pytest.raises(MemoryFullError, match="retry later") as exc:
            pool.admit(400 * 1024)
        assert isinstance(exc.value, QueueFullError) and exc.value.status == 429
        small = pool.admit(300 * 1024)                      # fits beside the first
        with pytest.raises(MemoryFullError):
            small.require(400 * 1024)                       # growing past the budget is refused ...
        assert pool.reserved_bytes == 1000 * 1024           # ... and keeps the old reservation
        first.release()
        small.require(600 * 1024)
        small.release()
        assert pool.reserved_bytes == 0 and pool.admitted == 0

    run(body, memory_budget_bytes=2**20)


def test_the_worker_measures_each_jobs_peak_memory():
    async def body(pool):
        seen = []
        await pool.submit(_jobs.allocate, lambda q: (64 * 2**20,), timeout_s=WAIT_S, memory_bytes=10,
                          on_stats=seen.append)
        (stats,) = seen
        assert stats.memory_bytes == 10 and stats.idle_anon_bytes > 1_000_000
        assert 60 * 2**20 < stats.peak_bytes < 200 * 2**20     # the 64 MiB block, plus the pickles

    run(body, memory_budget_bytes=2**30)


def _blocking(started: threading.Event, release: threading.Event, value: object) -> object:
    started.set()
    if not release.wait(WAIT_S):
        raise RuntimeError("never released")
    return value


def test_capacity_is_workers_plus_queue_and_the_rest_get_queue_full():
    async def main():
        pool = WorkPool(workers=1, queue_size=1, executor="thread")
        await pool.start()
        assert await pool.wait_ready(WAIT_S)
        started, release = threading.Event(), threading.Event()
        first = asyncio.create_task(pool.submit(_blocking, lambda q: (started, release, "a"), timeout_s=WAIT_S))
        await asyncio.to_thread(started.wait, WAIT_S)
        second = asyncio.create_task(pool.submit(_jobs.echo, lambda q: ("b", q), timeout_s=WAIT_S))
        await asyncio.sleep(0.05)
        assert (pool.running, pool.waiting, pool.admitted) == (1, 1, 2)
        with pytest.raises(QueueFullError, match="1 workers are busy and 1 requests are waiting"):
            pool.check_capacity()
        release.set()
        assert await first == "a"
        value, queued_ms = await second
        assert value == "b" and queued_ms >= 40.0        # it waited for the first job
        assert pool.admitted == 0
        await pool.close()

    asyncio.run(main())


def test_thread_timeout_is_504_and_the_place_stays_taken_until_the_job_ends():
    async def main():
        pool = WorkPool(workers=1, queue_size=0, executor="thread")
        await pool.start()
        assert await pool.wait_ready(WAIT_S)
        started, release = threading.Event(), threading.Event()
        with pytest.raises(ServerTimeoutError, match="within 0.2 s"):
            await pool.submit(_blocking, lambda q: (started, release, "x"), timeout_s=0.2)
        assert pool.running == 1 and pool.admitted == 1     # a thread cannot be killed: the job still runs
        with pytest.raises(QueueFullError):
            pool.check_capacity()
        release.set()
        await _until(lambda: pool.admitted == 0)
        assert await pool.submit(_jobs.echo, lambda q: ("y", 0), timeout_s=WAIT_S) == ("y", 0)
        await pool.close()

    asyncio.run(main())


def test_waiting_past_the_timeout_is_504_and_frees_the_place():
    async def main():
        pool = WorkPool(workers=1, queue_size=1, executor="thread")
        await pool.start()
        assert await pool.wait_ready(WAIT_S)
        started, release = threading.Event(), threading.Event()
        first = asyncio.create_task(pool.submit(_blocking, lambda q: (started, release, 1), timeout_s=WAIT_S))
        await asyncio.to_thread(started.wait, WAIT_S)
        with pytest.raises(ServerTimeoutError, match="no worker became free"):
            await pool.submit(_jobs.echo, lambda q: (2, q), timeout_s=0.1)
        assert pool.waiting == 0 and pool.running == 1
        release.set()
        assert await first == 1
        await pool.close()

    asyncio.run(main())


def test_not_started_or_closed_is_not_ready():
    async def main():
        pool = WorkPool(workers=1, queue_size=0, executor="thread", warm_up=_jobs.warm_up)
        with pytest.raises(NotReadyError):
            pool.check_capacity()
        await pool.start()
        assert await pool.wait_ready(WAIT_S) and pool.warm_up_result.startswith("warm ")
        await pool.close()
        with pytest.raises(NotReadyError, match="shutting down"):
            await pool.submit(_jobs.echo, lambda q: (1, q), timeout_s=1.0)

    asyncio.run(main())


@pytest.mark.parametrize("kw", [{"workers": 0, "queue_size": 1, "executor": "thread"},
                                {"workers": 1, "queue_size": -1, "executor": "thread"},
                                {"workers": 1, "queue_size": 1, "executor": "fork"}])
def test_bad_configuration(kw):
    with pytest.raises(ValueError):
        WorkPool(**kw)
