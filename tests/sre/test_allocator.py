"""sre.allocator: a kept pad of freed memory means re-allocating touches no fresh page (glibc)."""

from __future__ import annotations

import resource

import numpy as np
import pytest

from sre.allocator import DEFAULT_PAD_BYTES, release_freed_memory, retain_freed_memory

glibc = pytest.mark.skipif(not retain_freed_memory(0), reason="not glibc: mallopt(M_TOP_PAD) unavailable")


ARRAYS, KIB = 80, 100     # 8,000 KiB in arrays below glibc's mmap threshold: from the heap, as a stage's are


def _faults_per_cycle(pad: int, cycles: int = 6) -> float:
    """Minor page faults per cycle of allocating, writing and freeing the arrays, the heap trimmed to `pad`
    between cycles (as the service's workers trim between jobs)."""
    retain_freed_memory(pad)
    try:
        counts = []
        for _ in range(cycles + 1):
            release_freed_memory(pad)
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            arrays = [np.ones(KIB * 1024 // 8) for _ in range(ARRAYS)]     # every page written
            del arrays
            counts.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
        return float(np.median(counts[1:]))
    finally:
        retain_freed_memory(0)


@glibc
def test_a_kept_pad_is_reused_without_page_faults_and_none_is_not():
    touched_pages = ARRAYS * KIB // 4
    assert _faults_per_cycle(0) > 0.5 * touched_pages                 # returned each time, touched afresh
    assert _faults_per_cycle(DEFAULT_PAD_BYTES) < 0.05 * touched_pages


def test_the_pad_must_fit_the_c_int_mallopt_takes():
    with pytest.raises(ValueError):
        retain_freed_memory(-1)
    with pytest.raises(ValueError):
        retain_freed_memory(2**31)
