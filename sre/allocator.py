"""How much freed memory the C allocator keeps: fewer page faults between analyses (glibc only).

An analysis allocates and frees arrays of a few MB at every stage (numpy's and numba's go
through ``malloc``). glibc hands the free memory at the top of a heap back to the system as
soon as it exceeds its trim threshold, so the next stage, or the next scan, touches fresh
pages again and the kernel zero-fills each one: about 3,700 minor page faults per 30k-point
analysis here (6,300 when the previous result is dropped first), 9,600 when the heap is
trimmed before each (as the service's workers did until 2026-12-24; now only after a job
that grew them, :class:`service.worker.JobMemory`). Keeping a pad of freed memory per heap
(``M_TOP_PAD``) lets it be reused instead.

Measured 2026-12-21, 2 cores, one process alternating the settings (30k sweep ``vlp16_30k``,
``python -m tests.bench.bench_allocator``, three runs; BENCHMARKS.md): with the heap trimmed
to the pad before each analysis, 0.86-0.93x the time with the heap trimmed to nothing (idle
anonymous memory about 10 MB more); without trims 111 -> 101 ms (CPU 177 -> 163 ms); the 260k
sweep -4 %, 1M points no change; peak RSS at 1M unchanged (1037 vs 1033 MB above the start).

It is a process-wide setting, so the library never makes it on import: ``sre``'s command
line and the service's workers call :func:`retain_freed_memory` at start; a program that
analyses many scans can do the same (or set ``MALLOC_TOP_PAD_`` in its environment).

Without it, the largest working arrays still need not be faulted in afresh for every scan:
:func:`scratch` lends a buffer that the next caller gets again (the triangulations' working
triangles, 64 bytes per triangle: 9.7 MB for the 30k sweep's two meshes; measured 2026-12-24,
alternating processes, 4,750 page faults per analysis against 6,550-6,950 before). At most
:data:`SCRATCH_KEEP` buffers of up to :data:`SCRATCH_MAX_BYTES` each stay between calls;
:func:`release_freed_memory` drops them.
"""

from __future__ import annotations

import ctypes
import sys
import threading
from contextlib import contextmanager
from typing import Any, Iterator

import numpy as np

__all__ = ["DEFAULT_PAD_BYTES", "MMAP_THRESHOLD_BYTES", "SCRATCH_KEEP", "SCRATCH_MAX_BYTES", "retain_freed_memory",
           "release_freed_memory", "scratch"]

DEFAULT_PAD_BYTES = 64 * 2**20
"""Freed memory kept per heap [bytes]: more than one 30k-point analysis churns through."""

MMAP_THRESHOLD_BYTES = 32 * 2**20
"""Blocks of this size or more [bytes] are mapped on their own (and unmapped when freed) under
:func:`retain_freed_memory`; smaller ones come from the heap and its pad. glibc's own, dynamic
threshold starts at 128 KiB and rises to the size of each large block freed, up to this value; but
setting ``M_TOP_PAD`` turns the dynamic threshold off and freezes it wherever the process's history
had left it (128 KiB in a fresh interpreter). Frozen low, every array above it was mapped and
zero-filled afresh: measured 2026-12-25, the 260k sweep (443k faces, arrays of 3-11 MB) faulted in
28k pages per analysis without trims (34-37k with the workers' trims), and 10k (21k) with this
threshold; what is left are its triangulations' working arrays, 57 MB each, above it."""

_M_TOP_PAD = -2     # glibc malloc.h
_M_MMAP_THRESHOLD = -3
_libc: Any = None


def _glibc() -> Any:
    global _libc
    if _libc is None:
        _libc = False
        try:   # the process's own symbols hold the C library's (no ctypes.util.find_library: it runs ldconfig)
            lib = ctypes.CDLL(None) if sys.platform.startswith("linux") else None
            if lib is not None and hasattr(lib, "mallopt") and hasattr(lib, "malloc_trim"):
                lib.mallopt.argtypes, lib.malloc_trim.argtypes = [ctypes.c_int, ctypes.c_int], [ctypes.c_size_t]
                _libc = lib
        except OSError:
            pass
    return _libc or None


def retain_freed_memory(pad_bytes: int = DEFAULT_PAD_BYTES) -> bool:
    """Keep up to `pad_bytes` [bytes] of freed memory per heap instead of returning it at once, and (a pad
    > 0) take blocks below :data:`MMAP_THRESHOLD_BYTES` from the heap: a fixed threshold, since the pad
    turns glibc's dynamic one off. A pad of 0 keeps nothing and leaves the threshold where it is.

    Returns True where the C library took the settings (glibc), False elsewhere (nothing changes).
    """
    if not 0 <= pad_bytes < 2**31:
        raise ValueError(f"`pad_bytes` must be in [0, 2**31), got {pad_bytes}")
    lib = _glibc()
    return bool(lib is not None and lib.mallopt(_M_TOP_PAD, int(pad_bytes)) == 1
                and (pad_bytes == 0 or lib.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1))


#: Buffers :func:`scratch` keeps between calls (one per mesh of an analysis).
SCRATCH_KEEP = 2
#: Largest buffer :func:`scratch` keeps [bytes] (a 125k-point triangulation's; larger ones are freed).
SCRATCH_MAX_BYTES = 16 * 2**20
_scratch_lock = threading.Lock()
_scratch: list[np.ndarray] = []


@contextmanager
def scratch(n: int) -> Iterator[np.ndarray]:
    """An int64 working array of at least `n` entries (contents undefined), for the ``with`` block only.

    The smallest kept buffer that is large enough, else a new one (an eighth larger, so that the
    next, slightly larger scan fits it too); given back for the next caller at the end of the block.
    Thread-safe: concurrent blocks get different buffers. Nothing of it may outlive the block.
    """
    buf = None
    with _scratch_lock:
        fits = [i for i, b in enumerate(_scratch) if b.shape[0] >= n]
        if fits:
            buf = _scratch.pop(min(fits, key=lambda i: _scratch[i].shape[0]))
    if buf is None:
        buf = np.empty(max(n + n // 8, 1), dtype=np.int64)
    try:
        yield buf
    finally:
        if buf.nbytes <= SCRATCH_MAX_BYTES:
            with _scratch_lock:
                _scratch.append(buf)
                _scratch.sort(key=lambda b: b.shape[0])
                del _scratch[:-SCRATCH_KEEP]        # keep the largest


def release_freed_memory(keep_bytes: int = 0, *, scratch: bool = True) -> bool:
    """Return freed memory to the system now, keeping `keep_bytes` [bytes] at the top of the heap.

    glibc's ``malloc_trim`` also returns the whole free pages of chunks below the top (memory
    freed beneath a block still in use), pad or not: how much of a job's freed memory stays
    mapped therefore depends on the heap's layout.

    ``scratch`` (default): also drop the buffers :func:`scratch` keeps; False keeps them for the
    next scan (the service's workers between jobs).

    Returns True where some memory was released (glibc ``malloc_trim``), False otherwise.
    """
    if scratch:
        with _scratch_lock:
            _scratch.clear()
    lib = _glibc()
    return bool(lib is not None and lib.malloc_trim(max(0, int(keep_bytes))) == 1)
