"""numba, configured once for every sre kernel (import numba from here).

The threading layer is OpenMP (libgomp): it is thread-safe for parallel loops launched
from several threads at once (the pipeline runs stages on two threads), unlike
'workqueue'; numba's TBB layer needs a newer TBB than open3d's wheel ships. Set
``NUMBA_THREADING_LAYER`` to choose another.

Indexing habit of the kernels: numba gives a *signed* index Python's meaning, so every
``a[i]`` with an ``int64`` ``i`` it cannot prove >= 0 (a loop from a run's start, an index
read from an array) costs a compare and a select, and in an inner loop over a contiguous
run that select stops LLVM from vectorising it. Where an index is >= 0 by construction, the
kernels index with it as unsigned (``range(np.uint64(lo), np.uint64(hi))``, ``a[np.uint64(i)]``,
or a slice that starts at the offset). Measured 2026-12-21 (one process, old and new
alternated): a masked sum over a run of 53 points 7.3 -> 1.1 ns per point; the normal
averaging of the 260k sweep's 443k faces 505 -> 208 ms; the two triangulations of the 30k
sweep about 15 % (with their 8-slot layout, :mod:`sre._delaunay`, 20.3 -> 14.7 and 38.8 ->
28.4 ms); a terrain map's feasibility erosion 15 -> 6 ms per update. Mixing ``uint64`` and
``int64`` in arithmetic gives ``float64`` in numba: cast at the index, not the variable.
"""

from __future__ import annotations

import os

import numba

if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "omp"

__all__ = ["numba"]
