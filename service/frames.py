"""Frames between the server and a worker process: pickle protocol 5, large buffers in shared memory.

A terrain-map scan sends the map's state to a worker (2.3 MB for 20 x 20 m at 0.1 m) and gets
the new state and layers back (5.3 MB). Inside the pickle, over the worker's pipe, 5 MB took
9-12 ms on the 2-core VM (socket copies, page faults of fresh buffers); copied through shared
memory, 0.8 ms (BENCHMARKS.md, "a seventh session: the service's own time"). So each process worker has an
:class:`Arena`: one anonymous shared-memory file (Linux ``memfd_create``, handed to the worker
over its pipe) that both processes map, in two halves: :data:`TO_WORKER` and :data:`TO_SERVER`.

A frame is an object pickled with protocol 5. Every contiguous buffer of at least
:data:`MIN_BUFFER_BYTES` (a numpy array's data, and a ``bytes`` field of a dataclass: a job's
request body, an encoded answer) that fits in the sender's half is copied there instead of
into the pickle; the frame is then ``b"A" + pickle((spans, data))``, ``spans`` the buffers'
(offset, length) in the arena. The receiver copies them out at once, so what it gets
owns its memory. Jobs and replies alternate on one pipe, so a half is written by one side and
read by the other, one message at a time. Anything else (small or non-contiguous buffers,
buffers that do not fit, no arena: a thread worker, or a system without ``memfd_create``) goes
in the pickle, as a plain pickle frame. A half's pages past :data:`KEEP_BYTES` are handed back
to the system after the message that used them (``MADV_REMOVE``), so an arena stays small
between large messages.
"""

from __future__ import annotations

import dataclasses
import io
import mmap
import os
import pickle
from typing import Any

__all__ = ["Arena", "dumps", "loads", "ARENA_HALF_BYTES", "KEEP_BYTES", "MIN_BUFFER_BYTES", "TO_SERVER",
           "TO_WORKER"]

ARENA_HALF_BYTES = 64 << 20
"""Size of each direction's half [bytes] (address space; pages are taken as they are written)."""
KEEP_BYTES = 8 << 20
"""Pages of a half kept after a message [bytes]; those past it are released (a 20 x 20 m map's reply fits)."""
MIN_BUFFER_BYTES = 64 << 10
"""Smallest buffer [bytes] that goes through the arena; smaller ones stay in the pickle."""
TO_WORKER, TO_SERVER = 0, 1
"""The halves: jobs (server -> worker) and replies (worker -> server)."""

_ARENA_FRAME = b"A"      # a plain pickle frame starts with b"\x80"
_ALIGN = 64


def _bytes(buffer: Any) -> bytes:
    return buffer if type(buffer) is bytes else bytes(buffer)


class _Blob:
    """A large ``bytes`` value pickled as an out-of-band buffer (pickle never offers ``bytes`` themselves)."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def __reduce__(self) -> Any:
        return _bytes, (pickle.PickleBuffer(self.data),)


def _dataclass(cls: type, names: tuple[str, ...], values: tuple[Any, ...]) -> Any:
    obj = cls.__new__(cls)
    for name, value in zip(names, values):
        object.__setattr__(obj, name, value)      # frozen and slotted dataclasses alike
    return obj


class _Pickler(pickle.Pickler):
    """Protocol 5; a dataclass with a large ``bytes`` field has that field as an out-of-band buffer, as numpy
    arrays have their data (the fields are set back as pickle's default does, without ``__init__``)."""

    def reducer_override(self, obj: Any) -> Any:
        if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
            return NotImplemented
        names = tuple(f.name for f in dataclasses.fields(obj))
        values = tuple(getattr(obj, n) for n in names)
        if not any(type(v) is bytes and len(v) >= MIN_BUFFER_BYTES for v in values):
            return NotImplemented
        return _dataclass, (type(obj), names, tuple(_Blob(v) if type(v) is bytes and len(v) >= MIN_BUFFER_BYTES
                                                    else v for v in values))


class Arena:
    """A shared-memory file of two halves of ``half_bytes``, mapped in this process.

    The server makes one per worker (:meth:`create`), sends its descriptor with
    :func:`multiprocessing.reduction.send_handle` and keeps the descriptor until the worker is
    gone; the worker maps the one it receives (:meth:`attach`).
    """

    def __init__(self, fd: int, half_bytes: int) -> None:
        self.fd = -1                     # owned once mapped (a failed mapping leaves `fd` to the caller)
        self.half_bytes = int(half_bytes)
        self._map = mmap.mmap(fd, 2 * self.half_bytes)
        self._view = memoryview(self._map)
        self.fd = fd

    @classmethod
    def create(cls, half_bytes: int = ARENA_HALF_BYTES) -> "Arena | None":
        """A new arena, or None where the system has no ``memfd_create`` (or refuses one)."""
        make = getattr(os, "memfd_create", None)
        if make is None:
            return None
        try:
            fd = make("sre-worker-arena", getattr(os, "MFD_CLOEXEC", 0))
        except OSError:
            return None
        try:
            os.ftruncate(fd, 2 * half_bytes)
            return cls(fd, half_bytes)
        except (OSError, ValueError):
            os.close(fd)
            return None

    @classmethod
    def attach(cls, fd: int, half_bytes: int) -> "Arena":
        """The arena of the descriptor `fd` (received from the server); this object closes it."""
        return cls(fd, half_bytes)

    def close(self) -> None:
        """Close the descriptor (idempotent). The mapping goes with this object: a pipe thread may still be
        copying a reply out of it when the event loop closes the handle of a worker that just exited."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __del__(self) -> None:
        try:
            self.close()
        except OSError:
            pass

    def dumps(self, obj: Any, half: int) -> bytes:
        """`obj` as a frame whose large buffers are in `half` (:data:`TO_WORKER` or :data:`TO_SERVER`)."""
        start = half * self.half_bytes
        end = start + self.half_bytes
        spans: list[tuple[int, int]] = []
        at = start

        def place(buffer: pickle.PickleBuffer) -> bool:
            nonlocal at
            try:
                raw = buffer.raw()
            except BufferError:          # not contiguous: in the pickle
                return True
            n = raw.nbytes
            if n < MIN_BUFFER_BYTES or at + n > end:
                return True
            self._view[at:at + n] = raw
            spans.append((at, n))
            at = (at + n + _ALIGN - 1) // _ALIGN * _ALIGN
            return False

        out = io.BytesIO()
        _Pickler(out, protocol=5, buffer_callback=place).dump(obj)
        data = out.getvalue()
        if not spans:
            return data
        return _ARENA_FRAME + pickle.dumps((spans, data), protocol=5)

    def loads(self, frame: bytes, half: int) -> Any:
        """The object of a frame made by :meth:`dumps` for `half` (in the other process)."""
        if frame[:1] != _ARENA_FRAME:
            return pickle.loads(frame)
        spans, data = pickle.loads(memoryview(frame)[1:])
        start = half * self.half_bytes
        buffers = []
        for offset, n in spans:
            if not start <= offset <= offset + n <= start + self.half_bytes:
                raise ValueError(f"a frame's buffer ({offset}, {n}) is outside half {half} of the arena")
            buffers.append(bytearray(self._view[offset:offset + n]))
        used = max(offset + n for offset, n in spans) - start
        if used > KEEP_BYTES:
            self._release(start + KEEP_BYTES, used - KEEP_BYTES)
        return pickle.loads(data, buffers=buffers)

    def _release(self, offset: int, length: int) -> None:
        remove = getattr(mmap, "MADV_REMOVE", None)
        if remove is None:
            return
        page = mmap.PAGESIZE
        first = (offset + page - 1) // page * page
        length = (offset + length + page - 1) // page * page - first
        if length > 0:
            try:
                self._map.madvise(remove, first, length)
            except OSError:
                pass


def dumps(obj: Any, arena: Arena | None, half: int) -> bytes:
    """A frame of `obj` (:meth:`Arena.dumps`; a plain pickle without an arena)."""
    return pickle.dumps(obj, protocol=5) if arena is None else arena.dumps(obj, half)


def loads(frame: bytes, arena: Arena | None, half: int) -> Any:
    """The object of a frame (:meth:`Arena.loads`); an arena frame without an arena is an error."""
    if arena is None:
        if frame[:1] == _ARENA_FRAME:
            raise ValueError("a frame refers to a shared-memory arena this process does not have")
        return pickle.loads(frame)
    return arena.loads(frame, half)
