"""The worker supervisor and the bounded, memory-aware admission in front of it.

The job API (any router may use it)::

    pool = WorkPool(workers=2, queue_size=8, warm_up=warm_up, memory_budget_bytes=2**30)
    await pool.start()                      # spawns the workers; each runs warm_up() once
    result = await pool.submit(fn, make_args, timeout_s=60.0, memory_bytes=estimate)
    await pool.close()                      # bounded: grace period, then SIGKILL

``fn`` is a picklable top-level function; the worker runs ``fn(*make_args(queued_ms))``
(``queued_ms``: the wait for a free worker) and ``submit`` returns its result or raises what
it raised (pickled back: the :mod:`api.errors` classes keep their fields). ``submit`` itself
raises, as :mod:`api.errors` types:

=========================  ======  ==============================================================
error                      status  when
=========================  ======  ==============================================================
``NotReadyError``          503     not started, closing, no warm worker, or workers cannot start
``QueueFullError``         429     ``workers + queue_size`` requests already admitted
``MemoryFullError``        429     ``memory_bytes`` does not fit beside the admitted jobs' estimates
``PayloadTooLargeError``   413     ``too_many_points``: ``memory_bytes`` exceeds the whole budget
``ServerTimeoutError``     504     no result within ``timeout_s`` (waiting included); the worker
                                   running it is killed (SIGKILL) and replaced
``WorkerLostError``        503     the worker died while running the job (any signal, a crash)
=========================  ======  ==============================================================

The job either ran to the end in the worker and its result reached the caller, or the
caller gets one of those errors: a caller that commits state from a result (a map update)
commits only on success, so a worker death loses nothing the client was told was accepted.

Two-step admission, for a router that must reserve before it reads a body::

    with pool.admit(memory_bytes=declared_length) as ticket:   # 503 / 429 now
        body = await read(...)
        ticket.require(estimate(body))                          # 413 / 429
        result = await pool.run(ticket, fn, make_args, timeout_s=60.0)

Supervision (``executor="process"``, the default): one ``spawn``-ed process per worker, each
with its own pipe (:mod:`service.worker`), so the pool knows which worker runs which job.
Every process's sentinel is watched by the event loop: a death, idle or busy, by any signal,
is seen at once; the job it ran fails with ``WorkerLostError``, ``on_restart("died")`` is
called and a replacement starts (it must run ``warm_up`` before it takes work). A worker
that cannot start (its ``warm_up`` raises, e.g. an ImportError, or it exits or does not
answer within ``start_timeout_s``) is logged with the worker's traceback and reported by
:attr:`WorkPool.not_ready_reason` at once; it is retried after 0.5, 1, 2, 4 s, and after
:data:`MAX_START_FAILURES` failures in a row the pool gives up (:attr:`WorkPool.failed`). Workers
die with the server, even a SIGKILLed one (``PR_SET_PDEATHSIG`` + a watchdog, see
:mod:`service.worker`): start the pool from the thread that lives as long as the server (the
event loop's).

Memory: each admitted request reserves ``memory_bytes`` (its estimated peak, see
:mod:`service.memory`) until it ends; the sum of the reservations never exceeds the budget
(``memory_budget_bytes``: a number, or a callable re-evaluated at each admission), so
everything that runs, and everything that waits, fits at once.

``executor="thread"`` runs jobs on threads of the server process instead (1-core or
memory-tight hosts): no pickling, but a crash takes the server down and a timed-out job
cannot be stopped; it keeps its place until it ends, so the bounds stay honest.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures as cf
import logging
import multiprocessing
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, TypeVar

from api.errors import (
    MemoryFullError,
    NotReadyError,
    PayloadTooLargeError,
    QueueFullError,
    ServerTimeoutError,
    WorkerLostError,
)

from .frames import ARENA_HALF_BYTES
from .worker_handles import ProcessHandle, ThreadHandle

__all__ = ["WorkPool", "Ticket", "MAX_START_FAILURES", "SHUTDOWN_GRACE_S", "START_TIMEOUT_S", "JobStats"]

logger = logging.getLogger(__name__)
T = TypeVar("T")

SHUTDOWN_GRACE_S = 10.0
"""How long :meth:`WorkPool.close` lets running jobs finish before it kills their workers [s]."""
START_TIMEOUT_S = 120.0
"""Longest start of one worker: spawn, imports, ``warm_up`` [s]; then it counts as failed."""
MAX_START_FAILURES = 5
"""Start failures in a row of one worker after which the pool stops retrying."""
START_BACKOFF_S = (0.5, 1.0, 2.0, 4.0)
"""Waits before the 2nd, 3rd, ... start attempt of a worker that failed to start [s]."""
_EXIT_WAIT_S = 2.0   # after closing a worker's pipe (or SIGKILL), how long to wait for it to go


@dataclass(frozen=True, slots=True)
class JobStats:
    """What a worker measured about one job."""

    peak_bytes: int | None      # peak resident memory above the worker's resident set before it [bytes]
    idle_anon_bytes: int        # the worker's anonymous memory before the job [bytes]
    memory_bytes: int           # the job's reservation (its estimate) [bytes]
    seconds: float              # dispatch to result [s]


class Ticket:
    """An admitted request: one place in the queue bound and a memory reservation, until released."""

    def __init__(self, pool: "WorkPool", memory_bytes: int) -> None:
        self._pool = pool
        self.memory_bytes = memory_bytes
        self._released = False
        self._jobs_running = 0
        self._release_pending = False

    def require(self, memory_bytes: int) -> None:
        """Grow (or shrink) the reservation to `memory_bytes`; 413 / 429 as :meth:`WorkPool.admit`."""
        self._pool._check_memory(memory_bytes, held=self.memory_bytes)
        self._pool._reserved += memory_bytes - self.memory_bytes
        self.memory_bytes = memory_bytes

    def release(self) -> None:
        """Give the place and the memory back (deferred while a job of this ticket still runs)."""
        if self._released:
            return
        if self._jobs_running:
            self._release_pending = True
            return
        self._released = True
        self._pool._admitted -= 1
        self._pool._reserved -= self.memory_bytes

    def __enter__(self) -> "Ticket":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@dataclass(eq=False)
class _Job:
    fn: Callable[..., Any]
    make_args: Callable[[float], tuple[Any, ...]]
    ticket: Ticket
    queued_at: float
    future: asyncio.Future[Any]
    on_stats: Callable[[JobStats], None] | None
    abandoned: bool = False


@dataclass(eq=False)
class _Slot:
    """One worker place: its current process (or thread), state and start history."""

    index: int
    state: Literal["starting", "idle", "busy", "stopping", "backoff", "failed", "stopped"] = "stopped"
    handle: Any = None
    job: _Job | None = None
    failures: int = 0
    reason: str | None = None          # why it is not warm
    idle_anon_bytes: int = 0
    started_at: float = 0.0
    failure: str | None = None         # why the pool killed a starting worker (reported when it is gone)
    timer: asyncio.TimerHandle | None = field(default=None, repr=False)


class WorkPool:
    """``workers`` supervised workers behind a queue of ``queue_size`` and a memory budget.

    Parameters
    ----------
    workers : int
        Jobs run at once, >= 1.
    queue_size : int
        Admitted requests that may wait for a worker, >= 0.
    executor : {'process', 'thread'}
        Spawned worker processes (default) or threads of this process.
    warm_up : callable, optional
        Picklable top-level function each new worker runs once before it takes work; the
        first result is :attr:`warm_up_result`. A worker whose warm-up raises failed to start.
    memory_budget_bytes : int or callable, optional
        The sum of the reservations of admitted requests may not exceed it [bytes]; None: no
        memory admission. A callable is asked at each admission (a budget that follows the
        workers' measured idle memory).
    on_restart : callable, optional
        Called with ``"died"``, ``"timeout"`` or ``"start_failed"`` each time a worker is replaced.
    start_timeout_s : float
        See :data:`START_TIMEOUT_S`.
    arena_bytes : int
        Each process worker's shared memory per direction (:mod:`service.frames`); 0: the pipe only.
    """

    def __init__(self, *, workers: int, queue_size: int, executor: Literal["process", "thread"] = "process",
                 warm_up: Callable[[], Any] | None = None,
                 memory_budget_bytes: int | Callable[[], int] | None = None,
                 on_restart: Callable[[str], None] | None = None,
                 start_timeout_s: float = START_TIMEOUT_S, arena_bytes: int = ARENA_HALF_BYTES) -> None:
        if workers < 1 or queue_size < 0:
            raise ValueError(f"need workers >= 1 and queue_size >= 0, got {workers}, {queue_size}")
        if executor not in ("process", "thread"):
            raise ValueError(f"executor must be 'process' or 'thread', got {executor!r}")
        self.workers = workers
        self.queue_size = queue_size
        self.kind = executor
        self.warm_up = warm_up
        self.memory_budget_bytes = memory_budget_bytes
        self.on_restart = on_restart
        self.start_timeout_s = start_timeout_s
        self.arena_bytes = arena_bytes
        self.warm_up_result: Any = None
        self.restarts: collections.Counter[str] = collections.Counter()
        self._slots = [_Slot(i) for i in range(workers)]
        self._waiting: collections.deque[_Job] = collections.deque()
        self._admitted = 0
        self._reserved = 0
        self._started = False
        self._closing = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._threads: cf.ThreadPoolExecutor | None = None
        self._ctx = multiprocessing.get_context("spawn")
        self._ever_warm = False

    # ------------------------------------------------------------------ state
    @property
    def admitted(self) -> int:
        """Requests holding a place: running plus waiting (plus abandoned jobs still running in threads)."""
        return self._admitted

    @property
    def running(self) -> int:
        return sum(1 for s in self._slots if s.state == "busy")

    @property
    def waiting(self) -> int:
        return len(self._waiting)

    @property
    def capacity(self) -> int:
        return self.workers + self.queue_size

    @property
    def warm(self) -> int:
        """Workers that have warmed up and are alive (idle or busy)."""
        return sum(1 for s in self._slots if s.state in ("idle", "busy"))

    @property
    def reserved_bytes(self) -> int:
        """Sum of the memory reservations of admitted requests [bytes]."""
        return self._reserved

    @property
    def idle_anon_bytes(self) -> int:
        """The workers' anonymous memory between jobs, as they last measured it [bytes]."""
        return sum(s.idle_anon_bytes for s in self._slots)

    @property
    def idle_anon_per_worker(self) -> list[int]:
        """Each worker's anonymous memory between jobs, as it last measured it (0: not measured yet) [bytes]."""
        return [s.idle_anon_bytes for s in self._slots]

    @property
    def worker_pids(self) -> list[int | None]:
        return [s.handle.pid if s.handle is not None and s.state in ("starting", "idle", "busy") else None
                for s in self._slots]

    @property
    def started(self) -> bool:
        return self._started and not self._closing

    @property
    def failed(self) -> bool:
        """True once a worker failed to start :data:`MAX_START_FAILURES` times in a row (no more retries)."""
        return any(s.state == "failed" for s in self._slots)

    @property
    def ready(self) -> bool:
        """Every worker warm, and not closing."""
        return self.started and all(s.state in ("idle", "busy") for s in self._slots)

    @property
    def not_ready_reason(self) -> str | None:
        """Why :attr:`ready` is False (None when ready)."""
        if not self._started:
            return "the worker pool is not started"
        if self._closing:
            return "the server is shutting down"
        reasons = [f"worker {s.index}: {s.reason}" for s in self._slots if s.state not in ("idle", "busy")]
        return "; ".join(reasons) if reasons else None

    def budget(self) -> int | None:
        b = self.memory_budget_bytes
        return b() if callable(b) else b

    # ------------------------------------------------------------------ life cycle
    async def start(self) -> None:
        """Spawn every worker (each warms up in the background; see :attr:`ready`)."""
        if self._started:
            return
        self._loop = asyncio.get_running_loop()
        self._threads = cf.ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="sre-pipe")
        self._started = True
        self._closing = False
        for slot in self._slots:
            self._spawn(slot)

    async def wait_ready(self, timeout_s: float) -> bool:
        """Wait until :attr:`ready` (True) or :attr:`failed`, closing or `timeout_s` (False)."""
        deadline = time.monotonic() + timeout_s
        while not self.ready:
            if self.failed or not self.started or time.monotonic() > deadline:
                return False
            await asyncio.sleep(0.02)
        return True

    async def close(self, grace_s: float = SHUTDOWN_GRACE_S) -> None:
        """Refuse new work, fail waiting jobs, give running ones `grace_s`, then stop (and kill) every worker."""
        if not self._started or self._closing:
            return
        self._closing = True
        while self._waiting:
            job = self._waiting.popleft()
            if not job.future.done():
                job.future.set_exception(NotReadyError("the server is shutting down"))
        deadline = time.monotonic() + grace_s
        while any(s.state in ("busy", "stopping") for s in self._slots) and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        handles = []
        for slot in self._slots:
            if slot.timer is not None:
                slot.timer.cancel()
            if slot.handle is None:
                continue
            handle, state, job = slot.handle, slot.state, slot.job
            self._forget(slot)
            slot.job = None
            if job is not None:
                self._job_ended(job)
                if not job.future.done():
                    job.future.set_exception(NotReadyError("the server shut down before this job finished"))
            slot.state, slot.reason = "stopped", "the server is shutting down"
            if state in ("busy", "stopping"):
                logger.warning("worker %d (pid %s) still busy after %.0f s of shutdown: killing it",
                               slot.index, handle.pid, grace_s)
                handle.kill()
            elif state == "starting":
                handle.kill()
            else:
                handle.close()           # end of file: the worker's loop ends
            handles.append(handle)
        await asyncio.to_thread(self._reap, handles)
        if self._threads is not None:
            self._threads.shutdown(wait=False, cancel_futures=True)

    @staticmethod
    def _reap(handles: list[Any]) -> None:
        deadline = time.monotonic() + _EXIT_WAIT_S
        for h in handles:
            proc = getattr(h, "proc", None)
            if proc is None:
                continue
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.exitcode is None:
                h.kill()
                proc.join(_EXIT_WAIT_S)
            h.close()

    # ------------------------------------------------------------------ supervision
    def _spawn(self, slot: _Slot) -> None:
        slot.timer = None
        if self._closing:
            return
        assert self._loop is not None
        slot.state = "starting"
        slot.reason = slot.reason or "warming up"
        slot.started_at = time.monotonic()
        try:
            handle = (ProcessHandle(self._ctx, slot.index, self.arena_bytes) if self.kind == "process"
                      else ThreadHandle())
        except OSError as exc:
            self._start_failed(slot, None, f"could not spawn a process: {exc}", None)
            return
        slot.handle = handle
        if handle.sentinel is not None:
            self._loop.add_reader(handle.sentinel, self._on_exit, slot, handle)
        slot.timer = self._loop.call_later(self.start_timeout_s, self._start_timed_out, slot, handle)
        fut = self._loop.run_in_executor(self._threads, handle.exchange, self.warm_up or _nothing, ())
        fut.add_done_callback(lambda f: self._warmed(slot, handle, f))

    def _warmed(self, slot: _Slot, handle: Any, f: "asyncio.Future[Any]") -> None:
        _retrieve(f)
        if slot.handle is not handle or slot.state != "starting":
            return                      # already handled (exit, timeout, close)
        try:
            info, value = f.result()
        except (EOFError, OSError):
            handle.kill()               # the sentinel reports it
            return
        except BaseException as exc:  # noqa: BLE001 - e.g. a warm-up function that cannot be pickled
            info, value = {"ok": False, "traceback": None}, exc
        if not info["ok"]:
            self._drop_starting(slot, handle, f"{type(value).__name__}: {value}", info.get("traceback"))
            return
        if slot.timer is not None:
            slot.timer.cancel()
            slot.timer = None
        if self.warm_up_result is None:
            self.warm_up_result = value
        slot.failures = 0
        slot.state, slot.reason = "idle", None
        slot.idle_anon_bytes = int(info.get("idle_anon_bytes") or 0)
        first = not self._ever_warm
        self._ever_warm = True
        logger.log(logging.DEBUG if first else logging.INFO, "worker %d (pid %s) is warm after %.1f s",
                   slot.index, handle.pid, time.monotonic() - slot.started_at)
        self._dispatch()

    def _start_timed_out(self, slot: _Slot, handle: Any) -> None:
        slot.timer = None
        if slot.handle is handle and slot.state == "starting":
            self._drop_starting(slot, handle, f"no answer within {self.start_timeout_s:g} s", None)

    def _drop_starting(self, slot: _Slot, handle: Any, why: str, tb: str | None) -> None:
        """A starting worker failed: kill it; its exit (the sentinel) records the failure."""
        if handle.sentinel is None:     # a thread: nothing to wait for
            self._forget(slot)
            self._start_failed(slot, handle, why, tb)
            return
        slot.failure = why + (f"\n{tb.rstrip()}" if tb else "")
        handle.kill()

    def _start_failed(self, slot: _Slot, handle: Any, why: str, tb: str | None) -> None:
        slot.failures += 1
        slot.idle_anon_bytes = 0
        self.restarts["start_failed"] += 1
        if self.on_restart is not None:
            self.on_restart("start_failed")
        pid = handle.pid if handle is not None else None
        why, _, rest = why.partition("\n")
        detail = "\n" + "\n".join(x.rstrip() for x in (rest, tb) if x) if (rest or tb) else ""
        if slot.failures >= MAX_START_FAILURES:
            slot.state = "failed"
            slot.reason = (f"failed to start {slot.failures} times in a row (last: {why}); not retrying: "
                           "fix the cause (see the server log) and restart the server")
            logger.critical("worker %d (pid %s) %s%s", slot.index, pid, slot.reason, detail)
            if not any(s.state in ("starting", "idle", "busy", "backoff") for s in self._slots):
                self._fail_waiting(NotReadyError(f"the workers cannot start: worker {slot.index} {slot.reason}"))
            return
        wait = START_BACKOFF_S[min(slot.failures - 1, len(START_BACKOFF_S) - 1)]
        slot.state = "backoff"
        slot.reason = f"failed to start (attempt {slot.failures} of {MAX_START_FAILURES}): {why}; retrying in {wait:g} s"
        logger.error("worker %d (pid %s) %s%s", slot.index, pid, slot.reason, detail)
        assert self._loop is not None
        slot.timer = self._loop.call_later(wait, self._spawn, slot)

    def _forget(self, slot: _Slot) -> None:
        """Detach the slot's handle (no more callbacks for it); the slot is not warm."""
        h = slot.handle
        if h is not None and h.sentinel is not None and self._loop is not None:
            self._loop.remove_reader(h.sentinel)
        if slot.timer is not None:
            slot.timer.cancel()
            slot.timer = None
        slot.handle = None

    def _on_exit(self, slot: _Slot, handle: Any) -> None:
        """The event loop saw `handle`'s process end (its sentinel became readable)."""
        if self._loop is not None and handle.sentinel is not None:
            self._loop.remove_reader(handle.sentinel)
        if slot.handle is not handle:
            return
        how = handle.describe_exit()
        job, state = slot.job, slot.state
        self._forget(slot)
        slot.job = None
        handle.close()
        if state == "starting":
            why, slot.failure = slot.failure or f"the process {how}", None
            self._start_failed(slot, handle, why, None)
            return
        timed_out = state == "stopping" or (job is not None and job.abandoned)
        reason = "timeout" if timed_out else "died"
        if job is not None:
            self._job_ended(job)
            if not job.future.done():
                job.future.set_exception(WorkerLostError(
                    "the worker running this request died (it " + how + "); a replacement is starting: retry"))
        self.restarts[reason] += 1
        if self.on_restart is not None:
            self.on_restart(reason)
        if timed_out:
            logger.warning("worker %d (pid %s) killed after its job timed out; starting a replacement",
                           slot.index, handle.pid)
        else:
            logger.error("worker %d (pid %s) %s while %s; starting a replacement", slot.index, handle.pid, how,
                         "running a job" if job is not None else "idle")
        slot.state = "stopped"
        slot.reason = f"restarting: the previous worker {how}" if not timed_out else \
            "restarting: the previous worker was killed after a job timed out"
        slot.idle_anon_bytes = 0
        if not self._closing:
            self._spawn(slot)

    def _fail_waiting(self, err: Exception) -> None:
        while self._waiting:
            job = self._waiting.popleft()
            if not job.future.done():
                job.future.set_exception(err)

    # ------------------------------------------------------------------ admission
    def _check_accepting(self) -> None:
        if not self.started:
            raise NotReadyError(self.not_ready_reason or "the server is not ready")
        if self.failed:
            raise NotReadyError(f"the workers cannot start: {self.not_ready_reason}")
        if self.warm == 0:
            raise NotReadyError(f"no worker is warm yet ({self.not_ready_reason})")

    def _check_memory(self, memory_bytes: int, held: int = 0) -> None:
        budget = self.budget()
        if budget is None:
            return
        if memory_bytes > budget:
            raise PayloadTooLargeError(
                f"this request needs an estimated {memory_bytes / 2**20:.0f} MiB, more than this server's "
                f"memory budget of {max(budget, 0) / 2**20:.0f} MiB for analyses: send fewer points (a cropped "
                "or down-sampled scan) or a smaller `grid`", field="points", code="too_many_points")
        if self._reserved - held + memory_bytes > budget:
            raise MemoryFullError(
                f"the analyses admitted now hold {(self._reserved - held) / 2**20:.0f} MiB of this server's "
                f"{budget / 2**20:.0f} MiB memory budget and this one needs {memory_bytes / 2**20:.0f} MiB; "
                "retry later")

    def check_capacity(self) -> None:
        """Raise now (503 / 429) if a new request would not be admitted (before reading its body)."""
        self._check_accepting()
        if self._admitted >= self.capacity:
            raise QueueFullError(f"all {self.workers} workers are busy and {self.queue_size} requests are "
                                 "waiting; retry later")

    def admit(self, memory_bytes: int = 0) -> Ticket:
        """A :class:`Ticket` for one request, or the error that refuses it (503, 429, 413)."""
        self.check_capacity()
        self._check_memory(memory_bytes)
        self._admitted += 1
        self._reserved += memory_bytes
        return Ticket(self, memory_bytes)

    async def submit(self, fn: Callable[..., T], make_args: Callable[[float], tuple[Any, ...]], *,
                     timeout_s: float, memory_bytes: int = 0,
                     on_stats: Callable[[JobStats], None] | None = None) -> T:
        """Admit and run one job: ``fn(*make_args(queued_ms))`` on a worker (see the module docstring)."""
        with self.admit(memory_bytes) as ticket:
            return await self.run(ticket, fn, make_args, timeout_s=timeout_s, on_stats=on_stats)

    async def run(self, ticket: Ticket, fn: Callable[..., T], make_args: Callable[[float], tuple[Any, ...]], *,
                  timeout_s: float, on_stats: Callable[[JobStats], None] | None = None) -> T:
        """Run one job for an admitted `ticket`; errors as :meth:`submit` (504, 503)."""
        if ticket._released:
            raise RuntimeError("this ticket was released")
        self._check_accepting()
        assert self._loop is not None
        job = _Job(fn, make_args, ticket, time.perf_counter(), self._loop.create_future(), on_stats)
        job.future.add_done_callback(_retrieve)
        self._waiting.append(job)
        self._dispatch()
        try:
            return await asyncio.wait_for(asyncio.shield(job.future), timeout_s)
        except TimeoutError:
            self._abandon(job, kill=True)
            where = "the job did not finish" if self._is_running(job) or job.abandoned else "no worker became free"
            raise ServerTimeoutError(f"{where} within {timeout_s:g} s") from None
        except asyncio.CancelledError:
            self._abandon(job, kill=False)
            raise

    def _is_running(self, job: _Job) -> bool:
        return any(s.job is job for s in self._slots)

    def _abandon(self, job: _Job, *, kill: bool) -> None:
        if job in self._waiting:
            self._waiting.remove(job)
            return
        for slot in self._slots:
            if slot.job is job:
                job.abandoned = True
                if kill and slot.handle is not None and slot.handle.sentinel is not None:
                    slot.state, slot.reason = "stopping", "killing the worker of a job that timed out"
                    slot.handle.kill()      # SIGKILL works on a SIGSTOPped process too; the sentinel reports it
                return

    # ------------------------------------------------------------------ dispatch
    def _dispatch(self) -> None:
        if self._closing:
            return
        for slot in self._slots:
            if not self._waiting:
                return
            if slot.state != "idle":
                continue
            job = self._waiting.popleft()
            if job.future.done():
                continue
            self._start_job(slot, job)

    def _start_job(self, slot: _Slot, job: _Job) -> None:
        assert self._loop is not None
        queued_ms = (time.perf_counter() - job.queued_at) * 1e3
        try:
            args = job.make_args(queued_ms)
        except BaseException as exc:  # noqa: BLE001 - the caller's error, raised to the caller
            job.future.set_exception(exc)
            return
        slot.state, slot.job = "busy", job
        job.ticket._jobs_running += 1
        handle, t0 = slot.handle, time.perf_counter()
        fut = self._loop.run_in_executor(self._threads, handle.exchange, job.fn, args)
        fut.add_done_callback(lambda f: self._job_done(slot, handle, job, f, t0))

    def _job_done(self, slot: _Slot, handle: Any, job: _Job, f: "asyncio.Future[Any]", t0: float) -> None:
        _retrieve(f)
        if slot.handle is not handle or slot.job is not job:
            return                      # the worker's exit was handled first
        try:
            info, value = f.result()
        except (EOFError, OSError):
            handle.kill()               # died mid-exchange: the sentinel reports it
            return
        except BaseException as exc:  # noqa: BLE001 - e.g. unpicklable arguments: the caller's error
            info, value = {"ok": False, "idle_anon_bytes": slot.idle_anon_bytes, "peak_bytes": None}, exc
        slot.job = None
        if slot.state != "stopping":    # a worker being killed (its job timed out) stays out of use
            slot.state = "idle"
        slot.idle_anon_bytes = int(info.get("idle_anon_bytes") or 0)
        self._job_ended(job)
        stats = JobStats(info.get("peak_bytes"), slot.idle_anon_bytes, job.ticket.memory_bytes,
                         time.perf_counter() - t0)
        if job.on_stats is not None:
            job.on_stats(stats)
        if not job.future.done():
            if info["ok"]:
                job.future.set_result(value)
            else:
                if info.get("traceback") and not _is_expected(value):
                    logger.error("job %s failed in worker %d:\n%s", getattr(job.fn, "__qualname__", job.fn),
                                 slot.index, info["traceback"].rstrip())
                job.future.set_exception(value)
        self._dispatch()

    def _job_ended(self, job: _Job) -> None:
        t = job.ticket
        t._jobs_running -= 1
        if t._release_pending and not t._jobs_running:
            t._release_pending = False
            t.release()


def _expected_types() -> tuple[type[BaseException], ...]:
    from api.errors import APIError
    from sre.errors import InvalidInputError
    return APIError, InvalidInputError


def _is_expected(exc: Any) -> bool:
    """Errors that are answers (4xx), not bugs: not logged with their traceback."""
    return isinstance(exc, _expected_types())


def _retrieve(f: "asyncio.Future[Any]") -> None:
    if not f.cancelled():
        f.exception()   # an abandoned job's error is not reported as "never retrieved"


def _nothing() -> None:
    return None

