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

Step 3 with one α is ``mesh_rule = "alpha"`` (the paper's behaviour, α = 0.2 m). The default
``mesh_rule = "range"`` replaces it by the range-adaptive rule below.

Range-adaptive edges (``mesh_rule = "range"``, the default)
-----------------------------------------------------------
A level vehicle lidar samples the road in rings metres apart beyond ~10 m, while a depth
camera samples a table top every few millimetres: no single α fits both. What separates
a surface from a gap is the **sensor's own sampling**: two adjacent beams, at a range and
an incidence, can only produce samples so far apart. The rule (decisions beyond the paper):

- **Sampling model.** At each direction u (sensor frame) the sensor's angular steps are
  ``δ_a(u)`` along its scan lines and ``δ_e(u)`` across them (:mod:`sre.sensors`: a spinning
  lidar's azimuth step and ring gap, a camera's pixel pitch, or a local spacing measured
  from the returns). Voxel centroids are at most about two voxels apart whatever the
  sensor, so both are floored at ``2 v / r`` (v = ``voxel_size``, r = the sample's range).
- **Neighbouring samples.** An edge p-q of a view-sphere triangle is kept only if it spans
  at most ``edge_steps`` (κ_n, default 2.5) sampling steps:
  ``(Δaz · cos(el) / δ_a)² + (Δel / δ_e)² <= κ_n²`` (sensor-frame azimuth and elevation, to
  first order: the chord of the two unit vectors split along the azimuth and elevation
  directions at their mean; steps the larger of the two ends'; for an isotropic pattern
  ``chord(u_p, u_q) / δ``).
  Triangles across a hole in the returns (sky, glass, a black car, out of range) span
  more steps and are dropped.
- **A range step a surface can give.** With ``r_p, r_q`` the ranges, ``r̄`` their mean and
  ``φ = chord(u_p, u_q)`` their angle, a continuous surface seen at incidence θ changes the
  range by about ``r̄ φ tan θ`` between them. The edge is kept iff ::

      |r_p - r_q| <= max(r̄ φ tan θ_e,  κ_g |ρ(u_p) - ρ(u_q)|)
                     + n_σ √2 σ_r(r̄) + √3 v

  θ_e = ``edge_incidence_deg`` (80°): the steepest an edge may run along the line of sight on
  any surface. (An edge runs at most as steeply as its face is seen, so this also keeps
  faces seen more obliquely than 80° from taking steep edges; the faces' own limit θ_0 is
  below. 80° rather than 85°: the two samples either side of an occluding edge, a post 3 m
  away and the floor behind it, are adjacent beams whose edge runs at 80-85°; a surface
  seen that obliquely off the ground is rare and sampled too sparsely to mesh anyway.)
  ρ(u) = ``h / sin(d)``
  is the range at which direction u meets the **level ground plane** h below the sensor
  (d the depression of u below the horizon; capped at ``r_max``, and ``r_max`` above the
  horizon): the most oblique surface a sensor above ground samples is the ground, and
  there the range grows by ``|ρ(u_p) - ρ(u_q)|`` from one ring to the next (at 20 m, about
  3 m for a VLP-16's 2° rings). This ground allowance applies only when both samples lie in
  the ground band, at most β h above the ground plane (β = ``edge_ground_band``, 0.5): a
  nearly horizontal strip at the sensor's own height, seen edge-on, is as consistent with a
  table top as with a board edge joined to the wall behind it, and only the ground is
  expected there. κ_g = ``edge_ground_factor`` (1.5) leaves room for ground
  that falls away gently; h = ``sensor_height`` (default: the sensor origin above the base
  origin, which stands on the ground, SPEC §0); σ_r(r) = ``range_noise`` +
  ``range_noise_quadratic`` r² (the sensor's noise), n_σ = ``edge_noise_sigmas`` (3); √3 v:
  how far two voxel centroids can move a range. Along a ring the ground's range does not
  change, so a jump between a car's side and the ground beyond it is not excused there.
- **Veils.** The face test of step 3 stays, with the limit following the ground: a face in
  the ground band may be seen as obliquely as ``tan θ <= max(tan θ_0, κ_g · tan θ_ground)``,
  θ_ground the ground plane's incidence along the face's line of sight (``cos θ_ground =
  sin d``); any other face as step 3 says (θ_0 = ``max_incidence_deg``, 85°).
- **α** is then an optional hard cap (``alpha``, default None = none): with it, a triangle
  must also pass the enclosing-ball test of step 3. The refinement thresholds T_A and T_L
  default to no limit under this rule (``max_face_area``, ``max_face_edge`` set them).
- **The centroid mesh** (SPEC §4) follows the same rule, its vertices being the faces'
  centroids: a centroid's step (both ways) is the angular size of its face seen from the
  sensor (the chord of its longest side, :meth:`EdgeRule.for_centroids`), the spacing of
  the centroids there; neighbouring faces' centroids are less than one such step apart.

What it gives (tests in ``tests/sre/test_range_mesh.py``): flat ground seen by a ray-cast
HDL-64E, VLP-16 or OS1-128 at its mounting height is meshed ring to ring out to 30 m and
beyond, a wall or a car-sized box is never joined to the ground across its depth jump,
and the close-range cases of the paper mesh as they did with α = 0.2 m. Its limits: a
sensor mounted below the base origin, or ground falling away faster than κ_g allows,
gets no ground allowance (those faces are dropped, as with α); a jump smaller than the
allowance (at 30 m along a ring, about 0.7 m for a 0.2° step) is joined.

Cost: the hull is O(n log n); everything else is vectorised O(n). Clouds fused from
several viewpoints are outside this construction's guarantees (any origin still gives a
single sheet, but surfaces hidden from it are lost).

Faces are wound so that their normal ``(v2 - v1) x (v3 - v1)`` points towards the sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError


__all__ = ["Mesh", "EdgeRule", "view_sphere_mesh", "view_sphere_mesh_geometry", "refine_faces", "face_geometry",
           "FaceGeometry"]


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


@dataclass(frozen=True)
class EdgeRule:
    """The range-adaptive edge rule's inputs (module docstring, "Range-adaptive edges").

    ``sampling`` has ``angular_steps(directions_sensor (N, 3), triangles (T, 3)) -> (δ_a, δ_e)``
    [rad] (a :class:`sre.sensors.SensorModel`); ``world_to_sensor`` (3, 3) rotates world
    directions into the sensor frame (``R_world_sensor.T``). Lengths in metres.
    """

    sampling: Any
    world_to_sensor: NDArray[np.float64]
    ground_height: float            # h: the sensor origin above the level ground plane [m]; <= 0: no ground
    steps: float = 2.5              # κ_n
    ground_factor: float = 1.5      # κ_g
    ground_band: float = 0.5        # β: ground-like when at most β·h above the ground plane
    noise_sigmas: float = 3.0       # n_σ
    edge_incidence_deg: float = 80.0  # θ_e: steepest range step of an edge off the ground [deg]
    range_noise: float = 0.0        # σ_r at zero range [m]
    range_noise_quadratic: float = 0.0  # σ_r grows by this * r**2 [1/m]
    voxel_size: float = 0.0         # v [m]
    max_range: float = 100.0        # cap of the ground range ρ [m]
    vertex_steps: NDArray[np.float64] | None = None   # (N,) each vertex's own step [rad] instead of `sampling`
    prepared: NDArray[np.float64] | None = None       # (N, 8) the table of the N points it was prepared for

    def prepare(self, points: NDArray[np.float64], origin: NDArray[np.float64]) -> "EdgeRule":
        """This rule with the fast table of ``points`` computed now (so that it can be computed beside
        the triangulation); unchanged when the sampling needs the triangles (an unstructured pattern)."""
        from dataclasses import replace

        if self.vertex_steps is None and getattr(self.sampling, "needs_triangles", True):
            return self
        return replace(self, prepared=self.table(points, origin, None, fast=True))

    def for_centroids(self, mesh: "Mesh", origin: NDArray[np.float64]) -> "EdgeRule":
        """The rule for the centroid mesh (SPEC §4) of ``mesh``: each centroid's step is the angular size
        of its face (the longest side's chord seen from ``origin``), the spacing of the centroids there."""
        from dataclasses import replace

        from ._delaunay import face_angular_size

        size = face_angular_size(np.ascontiguousarray(mesh.vertices, dtype=np.float64),
                                 np.ascontiguousarray(mesh.faces, dtype=np.int64), np.asarray(origin, dtype=np.float64))
        return replace(self, vertex_steps=size)

    def table(self, points: NDArray[np.float64], origin: NDArray[np.float64],
              triangles: NDArray[np.int64] | None, fast: bool = False) -> NDArray[np.float64]:
        """(N, 8) per-sample columns of the kernel: range, ground range ρ, the unit vector in the sensor
        frame (3), 1/δ_a, 1/δ_e (the steps floored at 2 v / r), in the ground band (1/0) [m, 1/rad].

        ``fast``: the numba kernel ``sre._delaunay.edge_rule_table`` (the same columns, to rounding);
        a table :meth:`prepare` computed for as many points is returned as is."""
        if fast and self.prepared is not None and len(self.prepared) == len(points):
            return self.prepared
        if fast:
            from ._delaunay import edge_rule_table

            pts = np.ascontiguousarray(points, dtype=np.float64)
            if self.vertex_steps is not None:
                rings, gaps, step, own = np.empty(0), np.empty(0), 0.0, self.vertex_steps
            else:
                rel = pts - origin if getattr(self.sampling, "needs_triangles", True) else pts   # only a pattern's
                rings, gaps, step = self.sampling.sampling_spec(rel, triangles)                  # step needs them
                own = np.empty(0)
            return edge_rule_table(pts, np.asarray(origin, dtype=np.float64),
                                   np.ascontiguousarray(self.world_to_sensor, dtype=np.float64),
                                   float(self.ground_height), float(self.max_range), float(self.band_top),
                                   float(self.voxel_size), np.ascontiguousarray(rings, dtype=np.float64),
                                   np.ascontiguousarray(gaps, dtype=np.float64), float(step),
                                   np.ascontiguousarray(own, dtype=np.float64))
        from ._delaunay import (VX_COLUMNS, VX_GROUND_RANGE, VX_INV_STEP_AZ, VX_INV_STEP_EL, VX_ON_GROUND, VX_RANGE,
                                VX_UX, VX_UY, VX_UZ)

        d = np.asarray(points, dtype=np.float64) - origin
        r = np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), 1e-12)
        u = d / r[:, None]
        us = u @ np.asarray(self.world_to_sensor, dtype=np.float64).T
        if self.vertex_steps is not None:
            da = de = np.asarray(self.vertex_steps, dtype=np.float64)
        else:
            da, de = self.sampling.angular_steps(us, triangles)
        floor = 2.0 * self.voxel_size / r
        out = np.empty((len(r), VX_COLUMNS))
        out[:, VX_RANGE] = r
        s = -u[:, 2]
        if self.ground_height > 0:
            with np.errstate(divide="ignore"):
                out[:, VX_GROUND_RANGE] = np.where(s > 0, np.minimum(self.ground_height / s, self.max_range),
                                                   self.max_range)
        else:
            out[:, VX_GROUND_RANGE] = 0.0
        out[:, VX_UX], out[:, VX_UY], out[:, VX_UZ] = us[:, 0], us[:, 1], us[:, 2]
        out[:, VX_INV_STEP_AZ] = 1.0 / np.maximum(da, floor)
        out[:, VX_INV_STEP_EL] = 1.0 / np.maximum(de, floor)
        out[:, VX_ON_GROUND] = (d[:, 2] <= self.band_top) if self.ground_height > 0 else 0.0
        return out

    @property
    def band_top(self) -> float:
        """Top of the ground band relative to the sensor origin, along world z [m]: ``-(1 - β) h``."""
        return -(1.0 - self.ground_band) * self.ground_height

    def params(self, max_incidence_deg: float) -> NDArray[np.float64]:
        """The kernel's scalars (``sre._delaunay.RP_*``) for the faces' base incidence limit θ_0 [deg]."""
        tan0 = math.tan(math.radians(max_incidence_deg)) if max_incidence_deg < 90.0 else 1e300
        root2 = math.sqrt(2.0)
        return np.array([self.steps ** 2, self.ground_factor,
                         self.noise_sigmas * root2 * self.range_noise + math.sqrt(3.0) * self.voxel_size,
                         self.noise_sigmas * root2 * self.range_noise_quadratic, tan0, self.ground_height,
                         self.band_top, math.tan(math.radians(min(self.edge_incidence_deg, 89.999)))])


def _edge_rule_reference(pts: NDArray[np.float64], o: NDArray[np.float64], tri: NDArray[np.int64],
                         vx: NDArray[np.float64], rp: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Which triangles pass the range rule on all three edges (numpy; the kernel's ``_edge_ok``)."""
    from ._delaunay import (RP_GROUND, RP_NOISE0, RP_NOISE2, RP_STEPS2, RP_TAN_EDGE, VX_GROUND_RANGE, VX_ON_GROUND,
                            VX_INV_STEP_AZ, VX_INV_STEP_EL, VX_RANGE, VX_UX, VX_UZ)

    u = vx[:, VX_UX:VX_UZ + 1]
    ok = np.ones(len(tri), dtype=bool)
    for a, b in ((0, 1), (0, 2), (1, 2)):
        i, j = tri[:, a], tri[:, b]
        c, m = u[i] - u[j], u[i] + u[j]
        chord = np.linalg.norm(c, axis=1)
        da = 1.0 / np.minimum(vx[i, VX_INV_STEP_AZ], vx[j, VX_INV_STEP_AZ])
        de = 1.0 / np.minimum(vx[i, VX_INV_STEP_EL], vx[j, VX_INV_STEP_EL])
        h2 = m[:, 0] ** 2 + m[:, 1] ** 2
        h = np.sqrt(h2)
        with np.errstate(invalid="ignore", divide="ignore"):
            along = (m[:, 1] * c[:, 0] - m[:, 0] * c[:, 1]) / (h * da)                     # Δaz cos(el) / δ_a
            up = (h2 * c[:, 2] - m[:, 2] * (m[:, 0] * c[:, 0] + m[:, 1] * c[:, 1])) / (
                h * np.sqrt(h2 + m[:, 2] ** 2) * de)                                         # Δel / δ_e
        n2 = np.where(da == de, (chord / da) ** 2,
                      np.where(h < 1e-12, (chord / np.minimum(da, de)) ** 2, along ** 2 + up ** 2))
        rb = 0.5 * (vx[i, VX_RANGE] + vx[j, VX_RANGE])
        ground = (vx[i, VX_ON_GROUND] > 0) & (vx[j, VX_ON_GROUND] > 0)
        allow = np.maximum(rb * chord * rp[RP_TAN_EDGE], np.where(
            ground, rp[RP_GROUND] * np.abs(vx[i, VX_GROUND_RANGE] - vx[j, VX_GROUND_RANGE]), 0.0))
        ok &= (n2 <= rp[RP_STEPS2]) & (np.abs(vx[i, VX_RANGE] - vx[j, VX_RANGE])
                                       <= allow + rp[RP_NOISE0] + rp[RP_NOISE2] * rb * rb)
    return ok


def _enclosing_radius(edges: NDArray[np.float64], area: NDArray[np.float64]) -> NDArray[np.float64]:
    """Radius of the smallest ball enclosing each triangle [m]."""
    a2 = edges ** 2
    longest2 = a2.max(axis=1)
    obtuse = 2.0 * longest2 >= a2.sum(axis=1)  # longest^2 >= sum of the other two squares
    with np.errstate(invalid="ignore", divide="ignore"):
        circum = edges.prod(axis=1) / (4.0 * area)
    return np.where(obtuse | ~(area > 0), 0.5 * np.sqrt(longest2), circum)


def view_sphere_mesh(points: NDArray[np.float64], origin: NDArray[np.float64], alpha: float,
                     max_incidence_deg: float = 90.0, implementation: Literal["fast", "reference"] = "fast",
                     edge_rule: EdgeRule | Callable[[], EdgeRule | None] | None = None, *,
                     refine: tuple[float, float, Literal["strict", "paper"]] | None = None, threads: int = 1) -> Mesh:
    """Single-sheet mesh of points seen from ``origin``: :func:`view_sphere_mesh_geometry`'s mesh, the
    same faces, without their geometry (the fast path then never computes it: the centroid mesh's
    lift writes 3 of its 13 numbers per face)."""
    return _mesh(points, origin, alpha, max_incidence_deg, implementation, refine, threads, edge_rule, False)[0]


def view_sphere_mesh_geometry(points: NDArray[np.float64], origin: NDArray[np.float64], alpha: float,
                              max_incidence_deg: float = 90.0, implementation: Literal["fast", "reference"] = "fast",
                              refine: tuple[float, float, Literal["strict", "paper"]] | None = None,
                              threads: int = 1, edge_rule: EdgeRule | Callable[[], EdgeRule | None] | None = None
                              ) -> tuple[Mesh, FaceGeometry]:
    """Single-sheet mesh of points seen from ``origin``, keeping triangles of enclosing radius <= alpha.

    Parameters
    ----------
    points : (K, 3) ndarray
        Distinct points [m] (e.g. voxel centroids), world frame.
    origin : (3,) array
        The sensor origin [m] in the same frame.
    alpha : float
        Largest enclosing-ball radius of a kept triangle [m]; ``math.inf``: no cap.
    max_incidence_deg : float
        Largest angle between a kept triangle's normal and its line of sight [deg]; 90 keeps all.
        With ``edge_rule``, the base limit θ_0 that the ground plane may widen (module docstring).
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
    edge_rule : EdgeRule or callable, optional
        The range-adaptive rule (module docstring); every edge of a kept triangle passes it. A
        callable returning the rule (or None) is called after the triangulation (the pipeline
        prepares the rule meanwhile).

    Returns
    -------
    Mesh
        ``vertices`` is ``points`` itself (unused points have no face); faces point at ``origin``.
    FaceGeometry
        Of the returned faces (normals towards ``origin``).
    """
    mesh, geo = _mesh(points, origin, alpha, max_incidence_deg, implementation, refine, threads, edge_rule, True)
    assert geo is not None
    return mesh, geo


def _mesh(points: NDArray[np.float64], origin: NDArray[np.float64], alpha: float, max_incidence_deg: float,
          implementation: str, refine: tuple[float, float, Literal["strict", "paper"]] | None, threads: int,
          edge_rule: EdgeRule | Callable[[], EdgeRule | None] | None, geometry: bool
          ) -> tuple[Mesh, FaceGeometry | None]:
    """:func:`view_sphere_mesh_geometry`; ``geometry`` False: the fast path's geometry not computed (None)."""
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
    if callable(edge_rule):
        edge_rule = edge_rule()
    if refine is not None and refine[0] == math.inf and refine[1] == math.inf and refine[2] == "strict":
        refine = None                    # no limit either way: nothing to refine
    if implementation == "fast":
        from ._delaunay import lift_and_filter

        cos_inc = float(np.cos(np.radians(max_incidence_deg))) if max_incidence_deg < 90.0 else 0.0
        max_area, max_edge, rule = (np.inf, np.inf, None) if refine is None else refine
        table = rp = None
        if edge_rule is not None:
            table, rp = edge_rule.table(pts, o, tri, fast=True), edge_rule.params(max_incidence_deg)
        faces, normal, area, centroid, edges = lift_and_filter(pts, np.ascontiguousarray(tri), o, float(alpha),
                                                               cos_inc, max_area, max_edge, rule, table, rp, geometry)
        return Mesh(vertices=pts, faces=faces), (FaceGeometry(normal=normal, area=area, centroid=centroid, edges=edges)
                                                 if geometry else None)
    # Cheap pre-filter: a triangle within an α-ball has no side longer than 2α.
    v = pts[tri]
    longest2 = np.maximum(np.maximum(((v[:, 1] - v[:, 0]) ** 2).sum(1), ((v[:, 2] - v[:, 0]) ** 2).sum(1)),
                          ((v[:, 2] - v[:, 1]) ** 2).sum(1))
    tri = tri[longest2 <= 4.0 * alpha * alpha]
    if edge_rule is not None:
        rp = edge_rule.params(max_incidence_deg)
        tri = tri[_edge_rule_reference(pts, o, tri, edge_rule.table(pts, o, tri), rp)]
    if len(tri) == 0:
        return empty
    geo = face_geometry(pts, tri)
    keep = (geo.area > 0) & (_enclosing_radius(geo.edges, geo.area) <= alpha)
    sight = o - geo.centroid
    towards = np.einsum("ij,ij->i", geo.normal, sight)
    dist = np.maximum(np.linalg.norm(sight, axis=1), 1e-12)
    if edge_rule is not None:
        from ._delaunay import RP_BAND_TOP, RP_GROUND, RP_HEIGHT, RP_TAN0

        s = sight[:, 2] / dist
        tan_lim = np.full(len(s), rp[RP_TAN0])
        if rp[RP_HEIGHT] > 0 and rp[RP_GROUND] > 0:
            down = (s > 1e-9) & (geo.centroid[:, 2] - o[2] <= rp[RP_BAND_TOP])
            tan_lim[down] = np.maximum(tan_lim[down], rp[RP_GROUND] * np.sqrt(np.maximum(1.0 - s[down] ** 2, 0.0))
                                       / s[down])
        keep &= np.abs(towards) / dist >= 1.0 / np.sqrt(1.0 + tan_lim ** 2)
    elif max_incidence_deg < 90.0:
        keep &= np.abs(towards) / dist >= np.cos(np.radians(max_incidence_deg))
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
