"""The server's side of one worker: a spawned process and its pipe, or a thread (see :mod:`service.pool`).

A handle sends one job and waits for its reply on a pipe thread (:meth:`ProcessHandle.exchange`,
which raises EOFError / OSError when the worker dies), kills its worker, and says how it ended.
The event loop watches :attr:`ProcessHandle.sentinel` (readable once the process has exited).
"""

from __future__ import annotations

import os
import pickle
import signal
from multiprocessing import reduction
from typing import Any, Callable

from . import frames
from . import worker as worker_process

__all__ = ["ProcessHandle", "ThreadHandle"]


class ProcessHandle:
    """One spawned worker process, the parent's end of its pipe and their shared-memory arena
    (:mod:`service.frames`: a job's and a reply's large arrays cross there, not through the pipe)."""

    kind = "process"

    def __init__(self, ctx: Any, index: int, arena_bytes: int = frames.ARENA_HALF_BYTES) -> None:
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        self.arena = frames.Arena.create(arena_bytes) if arena_bytes > 0 else None
        half = 0 if self.arena is None else self.arena.half_bytes
        self.proc = ctx.Process(target=worker_process.main, args=(child_conn, os.getpid(), half),
                                name=f"sre-worker-{index}", daemon=True)
        try:
            self.proc.start()
            if self.arena is not None:   # the worker maps it first thing (worker.main)
                reduction.send_handle(parent_conn, self.arena.fd, self.proc.pid)
        except BaseException:
            if self.proc.pid is not None:    # started, but without its arena it would wait for it forever
                self.proc.kill()
                self.proc.join(5.0)
            for end in (parent_conn, child_conn):
                end.close()
            if self.arena is not None:
                self.arena.close()
            raise
        child_conn.close()            # the child holds the only other end: its death is EOF here
        self.conn = parent_conn
        self.pid = self.proc.pid
        self.sentinel = self.proc.sentinel

    def exchange(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[dict[str, Any], Any]:
        """Send one job and wait for its reply (runs on a pipe thread). Raises EOFError / OSError if the worker dies."""
        self.conn.send_bytes(frames.dumps((fn, args), self.arena, frames.TO_WORKER))
        info = pickle.loads(self.conn.recv_bytes())
        return info, frames.loads(self.conn.recv_bytes(), self.arena, frames.TO_SERVER)

    def kill(self) -> None:
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    def describe_exit(self) -> str:
        self.proc.join(1.0)             # the sentinel fires as the process closes its files, just before it is reaped
        code = self.proc.exitcode
        if code is None:
            return "stopped answering"
        if code < 0:
            try:
                return f"was killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"was killed by signal {-code}"
        return f"exited with status {code}"

    def close(self) -> None:
        self.conn.close()
        if self.arena is not None:
            self.arena.close()


class ThreadHandle:
    """A worker 'slot' in the server process: jobs run on a pipe thread directly (no process)."""

    kind = "thread"
    pid = None
    sentinel = None

    def exchange(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[dict[str, Any], Any]:
        try:
            return {"ok": True, "peak_bytes": None, "idle_anon_bytes": 0}, fn(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller as in a process worker
            return {"ok": False, "peak_bytes": None, "idle_anon_bytes": 0, "traceback": None}, exc

    def kill(self) -> None:           # a thread cannot be stopped; its job keeps its place until it ends
        pass

    def describe_exit(self) -> str:
        return "stopped"

    def close(self) -> None:
        pass
