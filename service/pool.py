"""The bounded work queue in front of the worker pool.

``workers`` jobs run at once (an :class:`asyncio.Semaphore` guards the executor) and at most
``queue_size`` more wait for a slot; a request beyond that is refused at once with 429
(:class:`api.errors.QueueFullError`), before its body is read where possible. A job holds
its slot until it really ends, even when its request timed out (504): a slot is never
handed out while the executor is still busy with an abandoned job, so the bound is honest.

Executor choice (measured in ``service/README.md``): the default is a pool of worker
*processes* started with ``spawn`` (never ``fork``: the parent runs threads and an event
loop). Parts of the pipeline hold the GIL (pure-Python steps, msgpack / JSON, pydantic), so
threads lose parallelism when there are free cores (1.58x vs 1.97x for 2 workers on an idle
2-core box); a crash in native code kills one worker process, not the server (the pool is
rebuilt). The cost is copying the body and the answer through a pipe (a few ms) and each
worker's memory and start-up. ``executor="thread"`` is kept for 1-core or memory-tight hosts.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import logging
import multiprocessing
import time
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Literal, TypeVar

from api.errors import InternalServerError, NotReadyError, QueueFullError, ServerTimeoutError

__all__ = ["WorkPool"]

logger = logging.getLogger(__name__)
T = TypeVar("T")

SHUTDOWN_TIMEOUT_S = 10.0
"""How long closing waits for running jobs before terminating worker processes."""


class WorkPool:
    """A fixed-size executor with a bounded wait queue.

    Examples
    --------
    ::

        pool = WorkPool(workers=2, queue_size=8, executor="process")
        await pool.start()
        result = await pool.submit(run_job, job_factory, timeout_s=60.0)  # may raise QueueFullError
        await pool.close()
    """

    def __init__(self, *, workers: int, queue_size: int, executor: Literal["process", "thread"]) -> None:
        if workers < 1 or queue_size < 0:
            raise ValueError(f"need workers >= 1 and queue_size >= 0, got {workers}, {queue_size}")
        if executor not in ("process", "thread"):
            raise ValueError(f"executor must be 'process' or 'thread', got {executor!r}")
        self.workers = workers
        self.queue_size = queue_size
        self.kind = executor
        self._executor: cf.Executor | None = None
        self._slots: asyncio.Semaphore | None = None
        self._admitted = 0      # running + waiting
        self._running = 0
        self._closing = False

    # ------------------------------------------------------------------ state
    @property
    def admitted(self) -> int:
        """Requests holding a place: running plus waiting."""
        return self._admitted

    @property
    def running(self) -> int:
        return self._running

    @property
    def waiting(self) -> int:
        return self._admitted - self._running

    @property
    def capacity(self) -> int:
        return self.workers + self.queue_size

    @property
    def started(self) -> bool:
        return self._executor is not None and not self._closing

    def _new_executor(self) -> cf.Executor:
        if self.kind == "process":
            return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))
        return cf.ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="sre-worker")

    # ------------------------------------------------------------------ life cycle
    async def start(self) -> None:
        """Create the executor (workers start on first use; see :meth:`broadcast`)."""
        self._slots = asyncio.Semaphore(self.workers)
        self._executor = self._new_executor()
        self._closing = False

    async def broadcast(self, fn: Callable[[], T]) -> list[T]:
        """Run ``fn`` once per worker slot at the same time (the warm-up: starts every process)."""
        if self._executor is None:
            raise NotReadyError("the worker pool is not started")
        loop = asyncio.get_running_loop()
        return list(await asyncio.gather(*(loop.run_in_executor(self._executor, fn) for _ in range(self.workers))))

    async def close(self) -> None:
        """Stop taking work, wait up to :data:`SHUTDOWN_TIMEOUT_S` for running jobs, then stop the workers."""
        self._closing = True
        ex, self._executor = self._executor, None
        if ex is None:
            return
        try:
            await asyncio.wait_for(asyncio.to_thread(ex.shutdown, wait=True, cancel_futures=True),
                                   SHUTDOWN_TIMEOUT_S)
        except TimeoutError:
            logger.warning("worker pool did not stop within %.0f s; terminating workers", SHUTDOWN_TIMEOUT_S)
            # ProcessPoolExecutor has no public way to stop a running job; its processes are in _processes.
            for proc in list(getattr(ex, "_processes", {}).values()):
                proc.terminate()

    # ------------------------------------------------------------------ work
    def check_capacity(self) -> None:
        """Raise :class:`QueueFullError` now if a new request would not be admitted (before reading its body)."""
        if not self.started:
            raise NotReadyError("the server is not ready (starting or shutting down)")
        if self._admitted >= self.capacity:
            raise QueueFullError(f"all {self.workers} workers are busy and {self.queue_size} requests are waiting; "
                                 "retry later")

    async def submit(self, fn: Callable[..., T], make_args: Callable[[float], tuple[Any, ...]], *,
                     timeout_s: float) -> T:
        """Run ``fn(*make_args(queued_ms))`` on a worker; ``queued_ms`` is the wait for a slot.

        Raises
        ------
        QueueFullError
            Every worker busy and the queue full.
        ServerTimeoutError
            No result within `timeout_s` (waiting included); the job's slot stays taken until it ends.
        InternalServerError
            A worker process died (the pool is rebuilt).
        """
        self.check_capacity()
        assert self._slots is not None
        self._admitted += 1
        t0 = time.perf_counter()
        try:
            await asyncio.wait_for(self._slots.acquire(), timeout_s)
        except TimeoutError:
            self._admitted -= 1
            raise ServerTimeoutError(f"no worker became free within {timeout_s:g} s") from None
        except BaseException:
            self._admitted -= 1
            raise
        queued_ms = (time.perf_counter() - t0) * 1e3
        self._running += 1
        try:
            executor = self._executor
            if executor is None:
                raise NotReadyError("the server is shutting down")
            future = asyncio.get_running_loop().run_in_executor(executor, fn, *make_args(queued_ms))
        except BaseException:
            self._release()
            raise
        future.add_done_callback(self._done)
        remaining = max(0.0, timeout_s - (time.perf_counter() - t0))
        try:
            return await asyncio.wait_for(asyncio.shield(future), remaining)
        except TimeoutError:
            raise ServerTimeoutError(f"the analysis did not finish within {timeout_s:g} s") from None
        except BrokenProcessPool as exc:
            logger.error("a worker process died; rebuilding the pool")
            self._rebuild(executor)
            raise InternalServerError("a worker process died while analysing this request") from exc

    def _done(self, future: asyncio.Future[Any]) -> None:
        self._release()
        if not future.cancelled():
            future.exception()  # retrieved: an abandoned (timed-out) job's error is not logged as "never retrieved"

    def _release(self) -> None:
        self._running -= 1
        self._admitted -= 1
        assert self._slots is not None
        self._slots.release()

    def _rebuild(self, broken: cf.Executor) -> None:
        if self._executor is broken and not self._closing:
            broken.shutdown(wait=False, cancel_futures=True)
            self._executor = self._new_executor()
