"""Ellipsoidal body boundaries and their placement on the virtual plane (SPEC §7, Eqs. 13-21).

Each locomotion mode's body extents give an ellipsoid (a, b, c) = size / 2 centred on the
middle of the extents; its projection on the virtual plane is the ellipse (b, c).
Placements are centred on the plane's cell centres. One is a **candidate** when it is

1. *valid*: no projected point inside the ellipse (Eq. 14), and (``unknown_policy =
   "block"``) it covers no unknown cell centre and stays inside the plane (outside it
   nothing was analysed);
2. *supported*: some projected point lies beneath it (``|y - y_C| <= b`` and
   ``z <= z_C - c``) and its ground gap ``G`` is at most ``max_ground_gap``;
3. *reachable*: it lies in an 8-connected region of valid, supported placements that
   contains a seed, a placement whose ground is within ``max_step`` of the robot's own
   ground (the mode's lowest extent). This is Eq. 15's neighbour-shift search made
   precise: the region grows from where the robot stands.

Score (Eq. 16) ``S = F - A - G`` with the fit ``F = max(0.1, 1 + D / L)`` (the worked
example's form, SPEC §7), ``D = (min(y_max - y_C, y_C - y_min) - b) + (min(z_max - z_C,
z_C - z_min) - c)``, ``L = b + c``; the avoidance ``A`` = number of projected points whose
disc of radius δ (``safety_margin``) overlaps the ellipse, not counting the points beneath
it (its ground: a standing robot's feet touch it); and ``G = (z_C - c) - z_ground`` with
``z_ground`` the highest point beneath, or ``z_min`` when there is none.

The paper's worked example (§4.9):

>>> pts = np.array([[0.0, 0.299], [0.2, 0.1], [1.5, 3.0]])
>>> s = score_ellipse((0.0, 1.44), (0.36, 0.86), (-1.78, 1.78, 0.06, 3.51), pts, 0.1)
>>> round(s.F, 3), round(s.A, 3), round(s.G, 3), round(s.S, 3)
(2.59, 0.0, 0.281, 2.309)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from .errors import InvalidInputError
from .params import Params
from .plane import UNKNOWN, VirtualPlane
from .robot import Mode, RobotProfile

__all__ = ["EllipseScore", "Placement", "ModeResult", "score_ellipse", "place_mode", "place_modes",
           "distance_to_ellipse"]

_BISECTION_STEPS = 64


@dataclass(frozen=True, slots=True)
class EllipseScore:
    """Score of one placement (Eqs. 16-21). Lengths [m]."""

    S: float
    F: float
    A: float
    G: float
    D: float
    L: float
    z_ground: float


@dataclass(frozen=True, slots=True)
class Placement:
    """A candidate ellipse: centre (y, z) and semi-axes (b, c) [m] on the plane, and its score."""

    y: float
    z: float
    b: float
    c: float
    S: float
    F: float
    A: float
    G: float

    def to_dict(self) -> dict[str, float]:
        return {"y": self.y, "z": self.z, "b": self.b, "c": self.c}


@dataclass(frozen=True, slots=True)
class ModeResult:
    """Placement search of one mode (SPEC §7)."""

    name: str
    semi_axes: tuple[float, float]               # (b, c) [m]
    start: tuple[float, float]                   # C_0 = (y, z) [m]
    candidates: tuple[Placement, ...] = field(default_factory=tuple)  # nearest to C_0 first
    best: Placement | None = None

    @property
    def feasible(self) -> bool:
        return self.best is not None


def distance_to_ellipse(points: NDArray[np.float64], b: float, c: float) -> NDArray[np.float64]:
    """Euclidean distance [m] from (N, 2) points (relative to the centre) to the filled ellipse (b, c).

    0 inside. Outside, the exact distance to the boundary by bisection on the normal
    parameter (D. Eberly, "Distance from a point to an ellipse", Geometric Tools, 2013).
    """
    q = np.abs(np.asarray(points, dtype=np.float64))
    if b >= c:
        e0, e1, y0, y1 = b, c, q[:, 0], q[:, 1]
    else:
        e0, e1, y0, y1 = c, b, q[:, 1], q[:, 0]
    z0, z1 = y0 / e0, y1 / e1
    g = z0 ** 2 + z1 ** 2 - 1.0
    out = np.zeros(len(q))
    outside = g > 0
    if not outside.any():
        return out
    y0, y1, z0, z1 = y0[outside], y1[outside], z0[outside], z1[outside]
    r0 = (e0 / e1) ** 2
    n0 = r0 * z0
    s0 = z1 - 1.0
    s1 = np.hypot(n0, z1) - 1.0
    for _ in range(_BISECTION_STEPS):
        s = 0.5 * (s0 + s1)
        gs = (n0 / (s + r0)) ** 2 + (z1 / (s + 1.0)) ** 2 - 1.0
        s0 = np.where(gs > 0, s, s0)
        s1 = np.where(gs > 0, s1, s)
    s = 0.5 * (s0 + s1)
    x0 = r0 * y0 / (s + r0)
    x1 = y1 / (s + 1.0)
    out[outside] = np.hypot(x0 - y0, x1 - y1)
    return out


def _ground_below(centres: NDArray[np.float64], b: float, c: float, pts: NDArray[np.float64],
                  z_min: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(z_ground, has_ground) for (K, 2) centres: highest point with |y - y_C| <= b and z <= z_C - c."""
    z_ground = np.full(len(centres), z_min, dtype=np.float64)
    has = np.zeros(len(centres), dtype=bool)
    if len(pts) == 0 or len(centres) == 0:
        return z_ground, has
    order = np.argsort(pts[:, 0])
    ys, zs = pts[order, 0], pts[order, 1]
    for yc in np.unique(centres[:, 0]):
        sel = np.flatnonzero(centres[:, 0] == yc)
        lo = np.searchsorted(ys, yc - b - 1e-12, side="left")
        hi = np.searchsorted(ys, yc + b + 1e-12, side="right")
        if hi <= lo:
            continue
        column = np.sort(zs[lo:hi])
        k = np.searchsorted(column, centres[sel, 1] - c + 1e-12, side="right")
        found = k > 0
        z_ground[sel[found]] = column[k[found] - 1]
        has[sel[found]] = True
    return z_ground, has


def _fit(centres: NDArray[np.float64], b: float, c: float, bounds: tuple[float, float, float, float]
         ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    y_min, y_max, z_min, z_max = bounds
    yc, zc = centres[:, 0], centres[:, 1]
    D = (np.minimum(y_max - yc, yc - y_min) - b) + (np.minimum(z_max - zc, zc - z_min) - c)
    L = b + c
    return np.maximum(0.1, 1.0 + D / L), D, L


def _avoidance(centres: NDArray[np.float64], b: float, c: float, pts: NDArray[np.float64],
               delta: float) -> NDArray[np.float64]:
    """A for each centre: points not beneath whose δ-disc overlaps the ellipse (Eq. 20)."""
    A = np.zeros(len(centres))
    if len(pts) == 0 or len(centres) == 0:
        return A
    scale = np.array([b, c])
    reach = 1.0 + delta / min(b, c) + 1e-9
    tree = cKDTree(pts / scale)
    near = tree.query_ball_point(centres / scale, reach)
    lengths = np.fromiter((len(n) for n in near), dtype=np.int64, count=len(centres))
    if lengths.sum() == 0:
        return A
    flat = np.concatenate([np.asarray(n, dtype=np.int64) for n in near if len(n)])
    owner = np.repeat(np.arange(len(centres)), lengths)
    rel = pts[flat] - centres[owner]
    beneath = (np.abs(rel[:, 0]) <= b + 1e-12) & (rel[:, 1] <= -c + 1e-12)
    close = (distance_to_ellipse(rel, b, c) <= delta) & ~beneath
    return np.bincount(owner, weights=close, minlength=len(centres))


def score_ellipse(center: ArrayLike, semi_axes: ArrayLike, plane: ArrayLike, points: ArrayLike,
                  safety_margin: float = 0.1) -> EllipseScore:
    """Score one placement: ``S = F - A - G`` (Eqs. 16-21, SPEC §7).

    Parameters
    ----------
    center : (y_C, z_C) [m] on the virtual plane.
    semi_axes : (b, c) [m], > 0.
    plane : (y_min, y_max, z_min, z_max) [m].
    points : (M, 2) projected points (y, z) [m].
    safety_margin : δ [m], >= 0.
    """
    ctr = np.asarray(center, dtype=np.float64).reshape(-1)
    ax = np.asarray(semi_axes, dtype=np.float64).reshape(-1)
    bounds = np.asarray(plane, dtype=np.float64).reshape(-1)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2) if np.size(points) else np.empty((0, 2))
    if ctr.shape != (2,) or ax.shape != (2,) or bounds.shape != (4,):
        raise InvalidInputError("`center` is (y, z), `semi_axes` (b, c), `plane` (y_min, y_max, z_min, z_max)")
    if not (np.all(np.isfinite(ctr)) and np.all(np.isfinite(bounds)) and np.all(np.isfinite(pts))):
        raise InvalidInputError("inputs must be finite")
    if not np.all(ax > 0) or not np.all(np.isfinite(ax)):
        raise InvalidInputError(f"`semi_axes` must be > 0, got {ax.tolist()}", field="semi_axes")
    if not (math.isfinite(safety_margin) and safety_margin >= 0):
        raise InvalidInputError(f"`safety_margin` must be >= 0, got {safety_margin!r}", field="safety_margin")
    b, c = float(ax[0]), float(ax[1])
    centres = ctr[None]
    F, D, L = _fit(centres, b, c, tuple(bounds))
    z_ground, _ = _ground_below(centres, b, c, pts, float(bounds[2]))
    G = (ctr[1] - c) - z_ground[0]
    A = _avoidance(centres, b, c, pts, safety_margin)[0]
    return EllipseScore(S=float(F[0] - A - G), F=float(F[0]), A=float(A), G=float(G), D=float(D[0]), L=float(L),
                        z_ground=float(z_ground[0]))


def _any_inside(points: NDArray[np.float64], centres: NDArray[np.float64]) -> NDArray[np.bool_]:
    """For each centre: is some point within distance 1 of it (the unit disc, boundary included)?

    Coordinates already divided by the semi-axes, so the disc is the ellipse. The nearest
    point decides (a k-d tree stops at it), rather than counting every point inside.
    """
    dist, nearest = cKDTree(points).query(centres, k=1, distance_upper_bound=np.nextafter(1.0, 2.0))
    found = np.isfinite(dist)
    inside = np.zeros(len(centres), dtype=bool)
    # the squared distance as a ball query takes it, so that a point on the boundary decides alike
    d2 = ((points[nearest[found]] - centres[found]) ** 2).sum(axis=1)
    inside[found] = d2 <= 1.0
    return inside


def place_mode(plane: VirtualPlane, mode: Mode, params: Params) -> ModeResult:
    """Search one mode's candidate placements on the plane (SPEC §7).

    ``params.implementation``: 'fast' tests the points in numba (:mod:`sre._placement`), 'reference'
    with k-d trees and numpy (:func:`_any_inside`, :func:`_ground_below`, :func:`_avoidance`); the
    results are the same exactly.
    """
    _, b, c = mode.semi_axes
    _, y0, z0 = mode.center
    ground0 = mode.extents_min[2]
    rows, cols = plane.rows, plane.cols
    zz, yy = np.meshgrid(plane.cell_z, plane.cell_y, indexing="ij")
    centres = np.stack([yy.ravel(), zz.ravel()], axis=1)  # row-major over (row = z, col = y)
    pts = plane.projected
    scale = np.array([b, c])
    valid = np.ones(len(centres), dtype=bool)
    blocking = [pts]                      # a placement covers none of these (Eq. 14; unknown cells)
    if params.unknown_policy == "block":
        um, un = np.nonzero(plane.state == UNKNOWN)
        blocking.append(np.stack([plane.cell_y[un], plane.cell_z[um]], axis=1))
        eps = 1e-9
        valid &= ((centres[:, 0] - b >= plane.y_min - eps) & (centres[:, 0] + b <= plane.y_max + eps)
                  & (centres[:, 1] - c >= plane.z_min - eps) & (centres[:, 1] + c <= plane.z_max + eps))
    blocking = np.concatenate([np.reshape(q, (-1, 2)) for q in blocking])
    fast = params.implementation == "fast"
    if fast:   # numba: compiled on first use
        from ._placement import any_inside, avoidance, ground_below_grid
    if len(blocking):
        valid &= ~(any_inside if fast else _any_inside)(blocking / scale, centres / scale)
    if fast:
        z_ground, has_ground = ground_below_grid(pts, plane.cell_y, plane.cell_z, b, c, plane.z_min)
    else:
        z_ground, has_ground = _ground_below(centres, b, c, pts, plane.z_min)
    G = (centres[:, 1] - c) - z_ground
    supported = has_ground & (G <= params.max_ground_gap + 1e-9)
    ok = (valid & supported).reshape(rows, cols)
    seeds = ok & (np.abs(z_ground - ground0) <= params.max_step + 1e-9).reshape(rows, cols)
    labels, _ = ndimage.label(ok, structure=np.ones((3, 3), dtype=bool))
    reach_labels = np.unique(labels[seeds])
    reachable = np.isin(labels, reach_labels[reach_labels > 0]).ravel()
    idx = np.flatnonzero(reachable)
    start = (float(y0), float(z0))
    if len(idx) == 0:
        return ModeResult(name=mode.name, semi_axes=(b, c), start=start)
    cand = centres[idx]
    F, _, _ = _fit(cand, b, c, plane.bounds)
    if fast:
        A = avoidance(cand, b, c, pts, params.safety_margin, _BISECTION_STEPS)
    else:
        A = _avoidance(cand, b, c, pts, params.safety_margin)
    S = F - A - G[idx]
    g = plane.cell
    ring = np.maximum(np.abs(np.round((cand[:, 0] - y0) / g)), np.abs(np.round((cand[:, 1] - z0) / g)))
    dist = np.hypot(cand[:, 0] - y0, cand[:, 1] - z0)
    order = np.lexsort((dist, ring))
    ys, zs, Ss, Fs, As, Gs = (v[order].tolist() for v in (cand[:, 0], cand[:, 1], S, F, A, G[idx]))
    placements = tuple(Placement(y=y, z=z, b=b, c=c, S=s, F=f, A=a, G=gg)
                       for y, z, s, f, a, gg in zip(ys, zs, Ss, Fs, As, Gs))
    best = max(placements, key=lambda p: p.S)  # first of equal scores = nearest to C_0
    return ModeResult(name=mode.name, semi_axes=(b, c), start=start, candidates=placements, best=best)


def place_modes(plane: VirtualPlane, robot: RobotProfile, params: Params) -> list[ModeResult]:
    """Search every mode's candidate placements on the plane (SPEC §7)."""
    return [place_mode(plane, mode, params) for mode in robot.modes]
