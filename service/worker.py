"""The worker process's side of :mod:`service.pool`: a loop that runs one job at a time from a pipe.

A worker is a ``spawn``-ed Python process started by the pool with one end of a duplex pipe.
It never outlives the server:

- ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (Linux): the kernel kills the worker when the thread
  that spawned it (the server's event-loop thread) dies, SIGKILL included;
- a watchdog thread polls ``os.getppid()`` once a second (any POSIX; covers a parent that
  died before the prctl took effect);
- end of file on the pipe (the server closed it, or died) ends the loop.

It ignores SIGINT (a Ctrl-C in a terminal reaches the whole process group: the server decides
when its workers stop), keeps SIGTERM's default (terminate), and runs at a lower priority
(:data:`WORKER_NICE`) than the server.

Wire protocol (``multiprocessing.connection`` frames, pickle protocol 5; the large buffers of a
job and of a result cross in the shared-memory arena of :mod:`service.frames`, whose descriptor
the server sends first, over the pipe, when ``main`` is given an arena size):

- request: one frame, ``(fn, args)``; the worker runs ``fn(*args)``;
- reply: two frames, ``pickle(info)`` then the result, where ``info`` is a dict with
  ``ok`` (False: ``result`` is the exception), ``traceback`` (text, for errors), ``rss_bytes``
  (the worker's resident set before the job), ``idle_anon_bytes`` (its anonymous memory then)
  and ``peak_bytes`` (its peak resident set during the job above ``rss_bytes``, None where
  the kernel cannot reset the peak).

Between jobs the worker keeps freed memory for the next job (:func:`sre.allocator.retain_freed_memory`,
a pad of :data:`sre.allocator.DEFAULT_PAD_BYTES` per heap, and the triangulations' lent buffers) and
hands it back to the system (glibc ``malloc_trim``, but for the pad) only when its anonymous memory
has grown by more than :data:`SETTLE_SLACK_BYTES` since it last did, after a large job
(:class:`JobMemory`): so its idle memory, which the next job's estimate is added to, stays within
that slack of its own. Trimming before every job and dropping the lent buffers with it, as it did
until 2026-12-24, made each job fault its working memory in again: a terrain-map update of the 30k
sweep took 99 ms that way against 72-77 ms with neither (alternating processes; BENCHMARKS.md,
"Round two, continued (2026-12-24, night)").
"""

from __future__ import annotations

import ctypes
import os
import pickle
import signal
import sys
import threading
import time
import traceback
from multiprocessing import reduction
from typing import Any

from sre.allocator import DEFAULT_PAD_BYTES, release_freed_memory, retain_freed_memory

from . import frames
from .memory import read_status

__all__ = ["main", "PARENT_POLL_S", "SETTLE_SLACK_BYTES", "JobMemory", "die_with_parent"]

PARENT_POLL_S = 1.0
"""How often the watchdog checks that the server still lives [s]."""
WORKER_NICE = 5
"""Added to a worker's nice value: when the CPUs are all taken, the server's event loop (health
probes, 429s, reading bodies) runs before the analyses; with a free CPU it changes nothing."""
SETTLE_SLACK_BYTES = DEFAULT_PAD_BYTES
"""Growth of a worker's anonymous memory [bytes] above its level after the last trim that makes it
trim again before the next job (:class:`JobMemory`)."""
_PR_SET_PDEATHSIG = 1
_EXIT_ORPHANED = 70


def die_with_parent(parent_pid: int) -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies; exit now if it already has.

    Returns True where ``PR_SET_PDEATHSIG`` was set (Linux with a C library that has ``prctl``).
    """
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:      # the parent died before the prctl: nobody would kill us
        os._exit(_EXIT_ORPHANED)
    return armed


def _watch_parent(parent_pid: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent_pid:
            os._exit(_EXIT_ORPHANED)


class JobMemory:
    """This process's resident memory from ``/proc/self`` (Linux; zeros elsewhere), and what it does
    with freed memory between jobs (:meth:`settle`). Making one keeps freed memory in this process
    from then on (:func:`sre.allocator.retain_freed_memory`, a process-wide setting)."""

    def __init__(self) -> None:
        self.can_reset_peak = True
        self.settled: int | None = None     # anonymous memory after the last trim [bytes]
        retain_freed_memory(DEFAULT_PAD_BYTES)

    status = staticmethod(read_status)

    def reset_peak(self) -> None:
        """Reset VmHWM to the current RSS (``/proc/self/clear_refs`` = 5, Linux >= 4.0)."""
        if not self.can_reset_peak:
            return
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
        except OSError:
            self.can_reset_peak = False

    def settle(self) -> bool:
        """Before a job: trim the heap to the pad (keeping the lent buffers) at the first job and
        whenever the anonymous memory has grown by more than :data:`SETTLE_SLACK_BYTES` since the last
        trim; otherwise keep the freed memory for this job. Returns whether it trimmed."""
        anon = self.status().get("RssAnon", 0)
        if self.settled is not None and anon <= self.settled + SETTLE_SLACK_BYTES:
            return False
        release_freed_memory(DEFAULT_PAD_BYTES, scratch=False)
        self.settled = self.status().get("RssAnon", 0)
        return True


def _run(data: bytes, arena: frames.Arena | None = None) -> tuple[bool, Any, str | None]:
    try:
        fn, args = frames.loads(data, arena, frames.TO_WORKER)
        return True, fn(*args), None
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to the server, which decides
        return False, exc, traceback.format_exc()


def _dump(ok: bool, value: Any, tb: str | None, arena: frames.Arena | None = None) -> tuple[bool, bytes, str | None]:
    try:
        return ok, frames.dumps(value, arena, frames.TO_SERVER), tb
    except Exception as exc:  # noqa: BLE001 - an unpicklable result or exception is reported as one
        err = RuntimeError(f"the worker could not send its {'result' if ok else 'error'} back: "
                           f"{type(exc).__name__}: {exc}")
        return False, pickle.dumps(err), (tb or "") + traceback.format_exc()


def serve(conn: Any, arena: frames.Arena | None = None) -> None:
    """Answer jobs from `conn` until it closes (large buffers through `arena`, if any)."""
    mem = JobMemory()                  # freed pages kept for the next stage and job (sre.allocator)
    while True:
        mem.settle()
        before = mem.status()
        mem.reset_peak()
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            return
        ok, value, tb = _run(data, arena)
        del data
        ok, payload, tb = _dump(ok, value, tb, arena)
        del value
        after = mem.status()
        peak = after.get("VmHWM", 0) - before.get("VmRSS", 0) if mem.can_reset_peak and before else None
        info = {"ok": ok, "traceback": tb, "rss_bytes": before.get("VmRSS", 0),
                "idle_anon_bytes": before.get("RssAnon", 0), "peak_bytes": peak}
        try:
            conn.send_bytes(pickle.dumps(info))
            conn.send_bytes(payload)
        except OSError:
            return
        del payload


def main(conn: Any, parent_pid: int, arena_bytes: int = 0) -> None:
    """Entry point of a spawned worker (``multiprocessing.Process(target=main, args=(conn, os.getpid(), n))``);
    ``arena_bytes`` > 0: the server sends the descriptor of a :class:`service.frames.Arena` of halves of that size
    first."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(WORKER_NICE)
    except OSError:
        pass
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="sre-parent-watchdog", daemon=True).start()
    arena = frames.Arena.attach(reduction.recv_handle(conn), arena_bytes) if arena_bytes > 0 else None
    try:
        serve(conn, arena)
    finally:
        conn.close()
        if arena is not None:
            arena.close()
