"""sre.allocator: a kept pad of freed memory means re-allocating touches no fresh page (glibc)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sre.allocator import DEFAULT_PAD_BYTES, _glibc, retain_freed_memory

glibc = pytest.mark.skipif(_glibc() is None, reason="not glibc: mallopt(M_TOP_PAD) unavailable")


ARRAYS, KIB = 80, 100     # 8,000 KiB in arrays below glibc's mmap threshold: from the heap, as a stage's are

# Each setting in its own fresh interpreter, so that the heap holds nothing of earlier tests (or
# of another setting's cycles) above the arrays. glibc keeps the pad at the top of the heap only,
# and ``malloc_trim`` also returns the whole free pages of chunks *below* the top: how much of the
# arrays a trim to the pad returns depends on where the interpreter's own allocations landed
# (measured 2026-12-21, kernel 6.18, glibc 2.36: 0 faults a cycle in one build of the package,
# 200-450 in the next, with the arrays unchanged). So the pad is tested without trims (freed memory
# stays for the next allocation), and the trim by what it must do whatever the layout: trimmed to
# nothing, the memory is returned even with a pad.
_CYCLES = f"""
import json, resource, sys
import numpy as np
from sre.allocator import release_freed_memory, retain_freed_memory

def faults_per_cycle(pad, trim, kib, arrays, cycles=6):
    retain_freed_memory(pad)
    # numpy's shape arrays first, from small chunks below the arrays: made while the arrays are held,
    # some came from the heap's top between them and stayed in numpy's cache of freed shapes, holding
    # the top above the freed arrays (pad 0 then returned nothing: 0 faults in 10 of 121 hash seeds)
    warm = [np.ones(1) for _ in range(arrays)]
    del warm
    counts = []
    for _ in range(cycles + 1):
        if trim:
            release_freed_memory(0)
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        held = [np.ones(kib * 1024 // 8) for _ in range(arrays)]     # every page written
        del held
        counts.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    return float(np.median(counts[1:]))

print(json.dumps(faults_per_cycle(int(sys.argv[1]), sys.argv[2] == "trim", int(sys.argv[3]), int(sys.argv[4]))))
"""


def _faults(pad: int, trim: bool, kib: int = KIB, arrays: int = ARRAYS) -> float:
    out = subprocess.run([sys.executable, "-c", _CYCLES, str(pad), "trim" if trim else "keep", str(kib), str(arrays)],
                         capture_output=True, text=True, timeout=60, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    return json.loads(out.stdout)


@glibc
def test_a_kept_pad_is_reused_without_page_faults_and_none_is_not():
    touched_pages = ARRAYS * KIB // 4
    assert _faults(0, trim=False) > 0.4 * touched_pages               # returned at each free, touched afresh
    assert _faults(DEFAULT_PAD_BYTES, trim=False) < 0.05 * touched_pages
    assert _faults(DEFAULT_PAD_BYTES, trim=True) > 0.4 * touched_pages  # a trim to nothing returns it all


@glibc
@pytest.mark.parametrize("kib", [1024, 8 * 1024])
def test_arrays_above_glibcs_initial_mmap_threshold_are_reused_too(kib):
    # 1 and 8 MiB arrays (a large sweep's stages): above the 128 KiB that the pad would freeze glibc's
    # mmap threshold at in a fresh interpreter, below MMAP_THRESHOLD_BYTES. Frozen at 128 KiB, each
    # was mapped afresh: every page faulted in again at every cycle.
    from sre.allocator import MMAP_THRESHOLD_BYTES

    arrays = min(8, DEFAULT_PAD_BYTES // 2 // (kib * 1024))          # half the pad in all
    assert kib * 1024 * arrays < DEFAULT_PAD_BYTES and kib * 1024 < MMAP_THRESHOLD_BYTES
    touched_pages = arrays * kib // 4
    assert _faults(DEFAULT_PAD_BYTES, trim=False, kib=kib, arrays=arrays) < 0.05 * touched_pages


def test_the_pad_must_fit_the_c_int_mallopt_takes():
    with pytest.raises(ValueError):
        retain_freed_memory(-1)
    with pytest.raises(ValueError):
        retain_freed_memory(2**31)


def test_scratch_lends_the_same_buffer_again_and_keeps_only_a_few_small_ones():
    import threading

    from sre import allocator

    allocator.release_freed_memory()
    with allocator.scratch(1000) as a:
        assert a.dtype == np.int64 and a.shape[0] >= 1000
        with allocator.scratch(1000) as b:            # in use: another buffer
            assert b is not a
    with allocator.scratch(900) as c, allocator.scratch(900) as d:
        assert {id(c), id(d)} == {id(a), id(b)}      # both lent again, no new one
    with allocator.scratch(5000) as e:                # none large enough: a new one
        assert e.shape[0] >= 5000 and e is not a and e is not b
    assert len(allocator._scratch) == allocator.SCRATCH_KEEP   # the largest kept
    with allocator.scratch(allocator.SCRATCH_MAX_BYTES // 8 + 1) as big:
        pass
    assert all(x is not big for x in allocator._scratch)       # too large to keep
    seen = []
    def lend():
        with allocator.scratch(100) as x:
            seen.append(id(x))
            barrier.wait()
    barrier = threading.Barrier(3)
    threads = [threading.Thread(target=lend) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(seen)) == 3                         # concurrent blocks never share one
    allocator.release_freed_memory()
    assert allocator._scratch == []


def test_a_triangulation_in_a_lent_buffer_equals_a_fresh_one():
    from sre import allocator
    from sre._delaunay import _triangulate_any, _triangulate_incremental

    rng = np.random.default_rng(4)
    allocator.release_freed_memory()
    for n in (5000, 300, 5000, 20):                   # the buffer holds the last, larger triangulation's slots
        pts = rng.uniform(0, 1, size=(n, 2))
        assert _triangulate_any(pts).tobytes() == _triangulate_incremental(pts)[0].tobytes()
    assert allocator._scratch


@pytest.mark.parametrize("fill", ["zeros", "minus_one", "garbage"])
def test_a_triangulation_reads_no_slot_of_its_buffer_before_writing_it(fill):
    # The working triangles are not cleared before use: whatever a lent buffer held (another scan's
    # triangles, zeros, noise) must not change one triangle, also on rings with cocircular ties.
    from sre._delaunay import _triangulate_in, _triangulate_incremental, work_size

    rng = np.random.default_rng(5)
    az = np.radians(np.arange(0.0, 360.0, 0.4))
    ring = np.concatenate([np.c_[r * np.cos(az), r * np.sin(az)] for r in (1.0, 1.3, 1.7)])
    for pts in (rng.uniform(0, 1, size=(3000, 2)), ring, rng.normal(size=(7, 2))):
        fresh = _triangulate_incremental(pts)[0]
        size = work_size(len(pts)) + 64
        work = {"zeros": np.zeros(size, dtype=np.int64), "minus_one": np.full(size, -1, dtype=np.int64),
                "garbage": rng.integers(-2**62, 2**62, size=size)}[fill]
        tri, status = _triangulate_in(pts, work)
        assert status >= 0 and tri.tobytes() == fresh.tobytes()
