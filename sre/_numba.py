"""numba, configured once for every sre kernel (import numba from here).

The threading layer is OpenMP (libgomp): it is thread-safe for parallel loops launched
from several threads at once (the pipeline runs stages on two threads), unlike
'workqueue'; numba's TBB layer needs a newer TBB than open3d's wheel ships. Set
``NUMBA_THREADING_LAYER`` to choose another.
"""

from __future__ import annotations

import os

import numba

if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "omp"

__all__ = ["numba"]
