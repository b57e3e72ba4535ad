"""Single-sheet surface mesh of one scan (SPEC §2, Eqs. 3-5).

Construction: a **view-sphere α-mesh**. Every point of one scan is visible from the
sensor origin ``o``, so the sensed surface is a height field over the sphere of viewing
directions. We

1. project the points on the unit sphere around ``o`` (``u_i = (p_i - o) / |p_i - o|``);
2. triangulate the ``u_i`` on the sphere (spherical Delaunay: the facets of their convex
   hull; computed as the planar Delaunay triangulation of their stereographic projection,
   :mod:`sre._delaunay`, with qhull's hull kept as the reference). It is one sheet by construction (each
   viewing direction is covered at most once), it wraps around 360° sweeps without a
   seam, and it has no trouble with coplanar voxel lattices, on which a 3-D Delaunay of
   the points themselves fails (a flat floor is coplanar in 3-D, never on the sphere);
3. lift each triangle back to its 3-D points and keep it when the radius of its smallest
   enclosing ball is at most α (the circumradius for acute triangles, half the longest
   side for obtuse ones). That is the filtration value of a triangle in the α-complex:
   the paper's α-complex keeps a triangle whose empty α-ball exists; here emptiness is
   taken from the view-sphere Delaunay property instead of the 3-D one, which is what
   removes the second (hidden) side that a 3-D α-shape of a thin sample returns
   (SPEC §2: about 2x the true area). A triangle that bridges two objects spans their
   depth gap, so gaps wider than 2α are never bridged; narrower gaps are caught by the
   line of sight: a triangle across a depth discontinuity is seen almost edge-on, so
   triangles whose normal is more than ``max_incidence_deg`` (default 85°) from the line
   of sight are dropped (the "veil" test of range-image meshing; measured: a 0.25 m gap
   behind a board is never bridged at 2 cm voxels). Real surfaces seen that
   obliquely are sampled too sparsely to mesh anyway (a floor 19 m from a sensor 1.7 m up);
4. refine faces by area and side length (Eqs. 4-5, SPEC §2's decision): ``"strict"`` keeps
   a face iff ``A <= T_A`` and ``max(L) <= T_L``; ``"paper"`` is the literal
   ``A <= T_A or min(L) <= T_L``.

Cost: the hull is O(n log n); everything else is vectorised O(n). Clouds fused from
several viewpoints are outside this construction's guarantees (any origin still gives a
single sheet, but surfaces hidden from it are lost).

Faces are wound so that their normal ``(v2 - v1) x (v3 - v1)`` points towards the sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError


__all__ = ["Mesh", "view_sphere_mesh", "view_sphere_mesh_geometry", "refine_faces", "face_geometry", "FaceGeometry"]


@dataclass(frozen=True, slots=True)
class Mesh:
    """A triangle mesh."""

    vertices: NDArray[np.float64]  # (V, 3) [m], world frame
    faces: NDArray[np.int64]       # (F, 3) rows of `vertices`, wound so the normal faces the sensor

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))


@dataclass(frozen=True, slots=True)
class FaceGeometry:
    """Per-face quantities (Eqs. 4-6)."""

    normal: NDArray[np.float64]    # (F, 3) unit normals, towards the sensor
    area: NDArray[np.float64]      # (F,) [m^2]
    centroid: NDArray[np.float64]  # (F, 3) [m]
    edges: NDArray[np.float64]     # (F, 3) side lengths |v1v2|, |v1v3|, |v2v3| [m]


def face_geometry(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> FaceGeometry:
    """Normals, areas, centroids and side lengths of the faces (Eqs. 4-6)."""
    v1, v2, v3 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    e12, e13, e23 = v2 - v1, v3 - v1, v3 - v2
    cross = np.cross(e12, e13)
    twice_area = np.linalg.norm(cross, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = np.where(twice_area[:, None] > 0, cross / twice_area[:, None], 0.0)
    edges = np.stack([np.linalg.norm(e12, axis=1), np.linalg.norm(e13, axis=1), np.linalg.norm(e23, axis=1)], axis=1)
    return FaceGeometry(normal=normal, area=0.5 * twice_area, centroid=(v1 + v2 + v3) / 3.0, edges=edges)


def _enclosing_radius(edges: NDArray[np.float64], area: NDArray[np.float64]) -> NDArray[np.float64]:
    """Radius of the smallest ball enclosing each triangle [m]."""
    a2 = edges ** 2
    longest2 = a2.max(axis=1)
    obtuse = 2.0 * longest2 >= a2.sum(axis=1)  # longest^2 >= sum of the other two squares
    with np.errstate(invalid="ignore", divide="ignore"):
        circum = edges.prod(axis=1) / (4.0 * area)
    return np.where(obtuse | ~(area > 0), 0.5 * np.sqrt(longest2), circum)


def view_sphere_mesh(points: NDArray[np.float64], origin: NDArray[np.float64], alpha: float,
                     max_incidence_deg: float = 90.0, implementation: Literal["fast", "reference"] = "fast") -> Mesh:
    """Single-sheet mesh of points seen from ``origin`` (see :func:`view_sphere_mesh_geometry`)."""
    return view_sphere_mesh_geometry(points, origin, alpha, max_incidence_deg, implementation)[0]


def view_sphere_mesh_geometry(points: NDArray[np.float64], origin: NDArray[np.float64], alpha: float,
                              max_incidence_deg: float = 90.0, implementation: Literal["fast", "reference"] = "fast",
                              refine: tuple[float, float, Literal["strict", "paper"]] | None = None,
                              threads: int = 1) -> tuple[Mesh, FaceGeometry]:
    """Single-sheet mesh of points seen from ``origin``, keeping triangles of enclosing radius <= alpha.

    Parameters
    ----------
    points : (K, 3) ndarray
        Distinct points [m] (e.g. voxel centroids), world frame.
    origin : (3,) array
        The sensor origin [m] in the same frame.
    alpha : float
        Largest enclosing-ball radius of a kept triangle [m].
    max_incidence_deg : float
        Largest angle between a kept triangle's normal and its line of sight [deg]; 90 keeps all.
    implementation : {'fast', 'reference'}
        'fast': a numba Delaunay triangulation (incremental insertion) of a stereographic
        projection of the directions (:mod:`sre._delaunay`); 'reference': qhull's convex hull
        of the directions. Both give the spherical Delaunay triangulation, so the kept faces
        are the same (up to ties between equally valid diagonals).
    refine : (max_area, max_edge, rule), optional
        Also apply :func:`refine_faces` (in the same pass on the fast path).
    threads : int
        Threads for the fast path's triangulation (>= 2: two halves at once, the same faces up
        to ties). The face pass always uses numba's threads.

    Returns
    -------
    Mesh
        ``vertices`` is ``points`` itself (unused points have no face); faces point at ``origin``.
    FaceGeometry
        Of the returned faces (normals towards ``origin``).
    """
    pts = np.asarray(points, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    no_face = np.empty((0, 3), dtype=np.int64)
    empty = (Mesh(vertices=pts, faces=no_face), face_geometry(pts, no_face))
    if implementation == "fast":
        from ._delaunay import unit_directions, view_sphere_triangles  # numba: compiled on first use

        pts = np.ascontiguousarray(pts)
        u, idx = unit_directions(pts, o)
        if len(u) < 4:
            return empty
        tri = view_sphere_triangles(u, threads)
        tri = tri if len(idx) == len(pts) else idx[tri]
    elif implementation == "reference":
        d = pts - o
        r = np.linalg.norm(d, axis=1)
        ok = r > 1e-9
        if ok.sum() < 4:
            return empty
        idx = np.flatnonzero(ok)
        u = d[ok] / r[ok, None]
        try:
            hull = ConvexHull(u)
        except QhullError:
            return empty  # all directions on one great circle (e.g. one lidar ring): no surface
        tri = idx[hull.simplices.astype(np.int64)]
    else:
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
    if implementation == "fast":
        from ._delaunay import lift_and_filter

        cos_inc = float(np.cos(np.radians(max_incidence_deg))) if max_incidence_deg < 90.0 else 0.0
        max_area, max_edge, rule = (np.inf, np.inf, None) if refine is None else refine
        faces, normal, area, centroid, edges = lift_and_filter(pts, np.ascontiguousarray(tri), o, float(alpha),
                                                               cos_inc, max_area, max_edge, rule)
        return Mesh(vertices=pts, faces=faces), FaceGeometry(normal=normal, area=area, centroid=centroid,
                                                             edges=edges)
    # Cheap pre-filter: a triangle within an α-ball has no side longer than 2α.
    v = pts[tri]
    longest2 = np.maximum(np.maximum(((v[:, 1] - v[:, 0]) ** 2).sum(1), ((v[:, 2] - v[:, 0]) ** 2).sum(1)),
                          ((v[:, 2] - v[:, 1]) ** 2).sum(1))
    tri = tri[longest2 <= 4.0 * alpha * alpha]
    if len(tri) == 0:
        return empty
    geo = face_geometry(pts, tri)
    keep = (geo.area > 0) & (_enclosing_radius(geo.edges, geo.area) <= alpha)
    sight = o - geo.centroid
    towards = np.einsum("ij,ij->i", geo.normal, sight)
    if max_incidence_deg < 90.0:
        cos_incidence = np.abs(towards) / np.maximum(np.linalg.norm(sight, axis=1), 1e-12)
        keep &= cos_incidence >= np.cos(np.radians(max_incidence_deg))
    tri, towards = tri[keep], towards[keep]
    flip = towards < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    normal = geo.normal[keep]
    normal[flip] *= -1.0
    edges = geo.edges[keep]
    edges[flip] = edges[flip][:, [1, 0, 2]]
    kept = FaceGeometry(normal=normal, area=geo.area[keep], centroid=geo.centroid[keep], edges=edges)
    if refine is not None:
        ok = refine_faces(kept, *refine)
        tri = tri[ok]
        kept = FaceGeometry(normal=kept.normal[ok], area=kept.area[ok], centroid=kept.centroid[ok],
                            edges=kept.edges[ok])
    return Mesh(vertices=pts, faces=np.ascontiguousarray(tri)), kept


def refine_faces(geo: FaceGeometry, max_area: float, max_edge: float,
                 rule: Literal["strict", "paper"] = "strict") -> NDArray[np.bool_]:
    """Mask of the faces kept by the refinement of Eqs. 4-5 (SPEC §2 decision for 'strict')."""
    if rule == "strict":
        return (geo.area <= max_area) & (geo.edges.max(axis=1) <= max_edge)
    if rule == "paper":
        return (geo.area <= max_area) | (geo.edges.min(axis=1) <= max_edge)
    raise ValueError(f"`refine_rule` must be 'strict' or 'paper', got {rule!r}")
