"""Roughness on the centroid-based mesh (SPEC §4, Eq. 7).

The centroids of the refined faces become the vertices of a second mesh, built by the
same view-sphere α-mesh as §2 (:func:`sre.mesh.view_sphere_mesh`). Each centroid vertex
carries the unit normal its face's slope uses (the noise-smoothed normal of §3), so sensor
noise does not masquerade as roughness. For a centroid-mesh face with vertex normals
n1, n2, n3:

- ``roughness_paper = std(n1·n2, n2·n3, n3·n1)`` (population std; range 0..0.943, and 0
  for three normals that deviate equally, e.g. a symmetric cone tip: a known flaw);
- ``roughness = mean over the three pairs of (1 - ni·nj) / 2``: 0 flat, 1 opposite; the
  default index used in costs.

>>> n = np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [0.0, -0.6, 0.8]])
>>> r, rp = face_roughness(n, np.array([[0, 1, 2]]))
>>> float(np.round(r[0], 4)), float(np.round(rp[0], 4))
(0.1867, 0.2451)
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["face_roughness"]


def face_roughness(vertex_normals: NDArray[np.float64], faces: NDArray[np.int64],
                   implementation: Literal["fast", "reference"] = "fast") -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(roughness, roughness_paper) per face, from unit vertex normals (C, 3) and faces (G, 3).

    ``implementation``: 'fast' is one numba pass (:mod:`sre._face_roughness`), 'reference'
    the numpy expression below; they agree to rounding (about 1e-16).
    """
    if len(faces) == 0:
        return np.empty(0), np.empty(0)
    if implementation == "fast":
        from ._face_roughness import face_roughness_kernel  # numba: imported (and compiled) on first use

        return face_roughness_kernel(np.ascontiguousarray(vertex_normals, dtype=np.float64),
                                     np.ascontiguousarray(faces, dtype=np.int64))
    if implementation != "reference":
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
    n1, n2, n3 = vertex_normals[faces[:, 0]], vertex_normals[faces[:, 1]], vertex_normals[faces[:, 2]]
    dots = np.stack([np.einsum("ij,ij->i", n1, n2), np.einsum("ij,ij->i", n2, n3),
                     np.einsum("ij,ij->i", n3, n1)], axis=1).clip(-1.0, 1.0)
    return ((1.0 - dots) / 2.0).mean(axis=1), dots.std(axis=1)
