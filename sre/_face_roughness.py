"""Per-face roughness in one numba pass (the fast path of :func:`sre.roughness.face_roughness`).

Same arithmetic as the numpy reference: the three dot products, clipped to [-1, 1], their
mean of ``(1 - d) / 2`` and their population standard deviation.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._numba import kernel, parallel_for

__all__ = ["face_roughness_kernel"]


@kernel(cache=True, nogil=True)
def _rows(n: NDArray[np.float64], faces: NDArray[np.int64], rough: NDArray[np.float64], paper: NDArray[np.float64],
          lo: int, hi: int) -> None:
    for f in range(np.uint64(lo), np.uint64(hi)):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        d0 = min(max(n[a, 0] * n[b, 0] + n[a, 1] * n[b, 1] + n[a, 2] * n[b, 2], -1.0), 1.0)
        d1 = min(max(n[b, 0] * n[c, 0] + n[b, 1] * n[c, 1] + n[b, 2] * n[c, 2], -1.0), 1.0)
        d2 = min(max(n[c, 0] * n[a, 0] + n[c, 1] * n[a, 1] + n[c, 2] * n[a, 2], -1.0), 1.0)
        rough[f] = ((1.0 - d0) / 2.0 + (1.0 - d1) / 2.0 + (1.0 - d2) / 2.0) / 3.0
        mean = (d0 + d1 + d2) / 3.0
        paper[f] = math.sqrt(((d0 - mean) ** 2 + (d1 - mean) ** 2 + (d2 - mean) ** 2) / 3.0)


def face_roughness_kernel(n: NDArray[np.float64], faces: NDArray[np.int64]) -> tuple[NDArray[np.float64],
                                                                                 NDArray[np.float64]]:
    """(roughness, roughness_paper) of faces (G, 3) over unit vertex normals ``n`` (C, 3); rows on the kernel threads."""
    g = faces.shape[0]
    rough = np.empty(g)
    paper = np.empty(g)
    parallel_for(_rows, g, n, faces, rough, paper, grain=16384)
    return rough, paper
