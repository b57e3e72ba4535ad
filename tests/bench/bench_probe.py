"""The machine's memory latency as a benchmark child sees it: a pointer chase through 16 MB.

On the shared 2-core VMs this project runs on, the same code's times move by up to 1.6x from one
minute to the next while an ALU-bound loop keeps its time: how much of the shared last-level cache
the VM's cores get changes (BENCHMARKS.md, "a third session"). The benchmark's parent runs
:func:`memory_probe` just before each timing child (ours and the peer's) and just after it, and the
table prints both, so that a run in a slow minute shows as one. The probe runs in the parent, so it
touches neither the children's caches nor their memory figures.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["memory_probe"]

#: Slots of the chased cycle (int64: 16 MB, about half the L3 of the machines measured) and hops per probe.
PROBE_SLOTS = 1 << 21
PROBE_HOPS = 1_000_000

_CYCLE: np.ndarray | None = None
_CHASE = None


def _cycle(n: int) -> np.ndarray:
    """``nxt`` with ``nxt[perm[i]] = perm[i + 1]``: one random cycle through all n slots (seed 0)."""
    perm = np.random.default_rng(0).permutation(n)
    nxt = np.empty(n, dtype=np.int64)
    nxt[perm] = np.roll(perm, -1)
    return nxt


def _chase_kernel():
    import numba

    @numba.njit(cache=True, nogil=True)
    def chase(nxt: np.ndarray, hops: int) -> int:
        i = 0
        for _ in range(hops):
            i = nxt[i]
        return i

    return chase


def memory_probe(hops: int = PROBE_HOPS) -> float:
    """Nanoseconds per dependent load of a random walk through :data:`PROBE_SLOTS` int64 slots."""
    global _CYCLE, _CHASE
    if _CYCLE is None:
        _CYCLE = _cycle(PROBE_SLOTS)
        _CHASE = _chase_kernel()
        _CHASE(_CYCLE, 16)                      # compile (or load numba's cache) outside the timing
    t0 = time.perf_counter()
    _CHASE(_CYCLE, hops)
    return (time.perf_counter() - t0) * 1e9 / hops
