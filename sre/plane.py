"""Virtual box, virtual plane and its occupied / free / unknown cells (SPEC §5-6, Eqs. 8-12).

The box lives in the heading frame H (origin at the base, z up, x along the motion):
x in ``[d_box, d_box + l_box]``, y in ``[-w_box/2, w_box/2]``, z in ``[z_s - h_box/2,
z_s + h_box/2]`` with z_s the sensor origin's height in H and ``h_box`` from Eq. 8.
Points of the voxel-filtered cloud inside it are projected onto its front face as
(y, z). The plane is cut into G x G cells: row m spans ``z_min + m·G``, column n spans
``y_min + n·G`` (rows = ceil(h/G), cols = ceil(w/G)).

A cell holding a projected point is **occupied**. An empty cell is **unknown** (never
seen) rather than **free** when (SPEC §6 decision):

- most returns within ``visibility_cone_deg`` (half-angle) of the sensor's line of sight
  to the cell's centre on the front face are nearer than that centre by more than
  ``visibility_tolerance``: something in front hides it; or
- no return lies in that cone and the direction is outside the field of view the sensor
  scanned (above the top ring, beyond the camera frame). Inside the scanned field of view
  a direction without returns is free space (drivers drop no-return beams).

The field of view is the sensor model's when given (``{"elevation_deg": (lo, hi),
"azimuth_deg": (lo, hi)}`` in the sensor frame), else the angular span of the scan's own
returns: a spinning sensor (returns all around the sensor's z axis) is bounded in
elevation only; any other sensor by the azimuth/elevation span of its returns around
their mean direction (with "up" as near world z as possible).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .errors import InvalidParameterError
from .params import Params
from .transform import transform_points

__all__ = ["VirtualPlane", "FieldOfView", "virtual_plane", "FREE", "OCCUPIED", "UNKNOWN"]

FREE, OCCUPIED, UNKNOWN = 0, 1, 2
_FOV_MARGIN_DEG = 0.5
_SPINNING_BINS = 72          # 5° azimuth bins; a spinning sensor fills at least 68 of them
_SPINNING_MIN_FILLED = 68


@dataclass(frozen=True, slots=True)
class FieldOfView:
    """Angular limits [deg] in a frame given by ``rotation`` (maps sensor-frame vectors into it)."""

    rotation: NDArray[np.float64]           # (3, 3)
    azimuth_deg: tuple[float, float] | None  # None: all around
    elevation_deg: tuple[float, float]

    def contains(self, directions_sensor: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which (N, 3) sensor-frame directions lie inside the field of view."""
        d = directions_sensor @ self.rotation.T
        az, el = _az_el(d)
        inside = (el >= self.elevation_deg[0] - _FOV_MARGIN_DEG) & (el <= self.elevation_deg[1] + _FOV_MARGIN_DEG)
        if self.azimuth_deg is not None:
            inside &= (az >= self.azimuth_deg[0] - _FOV_MARGIN_DEG) & (az <= self.azimuth_deg[1] + _FOV_MARGIN_DEG)
        return inside

    @classmethod
    def from_mapping(cls, fov: Mapping[str, Any]) -> "FieldOfView":
        try:
            el = tuple(float(v) for v in fov["elevation_deg"])
            az = fov.get("azimuth_deg")
            az = None if az is None else tuple(float(v) for v in az)
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidParameterError("`sensor_fov` needs `elevation_deg` (lo, hi) and optionally `azimuth_deg`",
                                        field="sensor_fov") from exc
        if az is not None and az[1] - az[0] >= 359.0:
            az = None
        return cls(rotation=np.eye(3), azimuth_deg=az, elevation_deg=el)  # type: ignore[arg-type]

    @classmethod
    def from_returns(cls, directions_sensor: NDArray[np.float64], up_sensor: NDArray[np.float64]) -> "FieldOfView":
        """Estimate from the (N, 3) directions of the returns in the sensor frame."""
        az, el = _az_el(directions_sensor)
        filled = np.unique(np.floor((az + 180.0) / (360.0 / _SPINNING_BINS)).astype(int)).size
        if filled >= _SPINNING_MIN_FILLED:
            return cls(rotation=np.eye(3), azimuth_deg=None, elevation_deg=(float(el.min()), float(el.max())))
        x = directions_sensor.mean(axis=0)
        x /= max(np.linalg.norm(x), 1e-12)
        z = up_sensor - np.dot(up_sensor, x) * x
        if np.linalg.norm(z) < 1e-6:  # looking straight up or down: any perpendicular will do
            z = np.cross(x, [1.0, 0.0, 0.0] if abs(x[0]) < 0.9 else [0.0, 1.0, 0.0])
        z /= np.linalg.norm(z)
        rot = np.stack([x, np.cross(z, x), z])
        az, el = _az_el(directions_sensor @ rot.T)
        return cls(rotation=rot, azimuth_deg=(float(az.min()), float(az.max())),
                   elevation_deg=(float(el.min()), float(el.max())))


def _az_el(d: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    el = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    return az, el


@dataclass(frozen=True, slots=True)
class VirtualPlane:
    """The virtual plane ahead (SPEC §5-6). Lengths [m] in the heading frame H."""

    y_min: float
    y_max: float
    z_min: float
    z_max: float
    cell: float
    box_x: tuple[float, float]          # the box's depth range along H's x [m]
    projected: NDArray[np.float64]      # (M, 2) (y, z) of the points inside the box
    state: NDArray[np.uint8]            # (rows, cols): FREE, OCCUPIED or UNKNOWN; row = z, col = y

    @property
    def rows(self) -> int:
        return int(self.state.shape[0])

    @property
    def cols(self) -> int:
        return int(self.state.shape[1])

    @property
    def cell_y(self) -> NDArray[np.float64]:
        """(cols,) y of the cell centres [m]."""
        return self.y_min + (np.arange(self.cols) + 0.5) * self.cell

    @property
    def cell_z(self) -> NDArray[np.float64]:
        """(rows,) z of the cell centres [m]."""
        return self.z_min + (np.arange(self.rows) + 0.5) * self.cell

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (self.y_min, self.y_max, self.z_min, self.z_max)


def virtual_plane(cloud_world: NDArray[np.float64], T_world_heading: NDArray[np.float64],
                  T_world_sensor: NDArray[np.float64], params: Params, fov: FieldOfView) -> VirtualPlane:
    """Build the virtual box and plane, and classify its cells (SPEC §5-6).

    Parameters
    ----------
    cloud_world : (K, 3) ndarray
        Voxel-filtered points [m], world frame.
    T_world_heading, T_world_sensor : (4, 4) ndarray
        The heading frame and the sensor in the world.
    params : Params
    fov : FieldOfView
        The scanned field of view, in the sensor frame.
    """
    T_hw = np.linalg.inv(T_world_heading)
    p = transform_points(T_hw, cloud_world)
    sensor_h = transform_points(T_hw, T_world_sensor[:3, 3][None])[0]
    h, w, g = params.h_box_m, params.w_box_m, params.plane_cell
    x0, x1 = params.d_box, params.d_box + params.l_box
    y_min, y_max = -w / 2.0, w / 2.0
    z_min, z_max = sensor_h[2] - h / 2.0, sensor_h[2] + h / 2.0
    inside = ((p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y_min) & (p[:, 1] <= y_max)
              & (p[:, 2] >= z_min) & (p[:, 2] <= z_max))
    proj = p[inside][:, 1:3].copy()
    rows, cols = max(1, math.ceil(round(h / g, 9))), max(1, math.ceil(round(w / g, 9)))
    state = np.zeros((rows, cols), dtype=np.uint8)
    if len(proj):
        m = np.clip(((proj[:, 1] - z_min) / g).astype(np.int64), 0, rows - 1)
        n = np.clip(((proj[:, 0] - y_min) / g).astype(np.int64), 0, cols - 1)
        state[m, n] = OCCUPIED
    empty_m, empty_n = np.nonzero(state == FREE)
    if len(empty_m):
        centres_h = np.stack([np.full(len(empty_m), x0), y_min + (empty_n + 0.5) * g, z_min + (empty_m + 0.5) * g], 1)
        unknown = _hidden_or_unscanned(centres_h, p, sensor_h, T_world_heading, T_world_sensor, params, fov)
        state[empty_m[unknown], empty_n[unknown]] = UNKNOWN
    return VirtualPlane(y_min=y_min, y_max=y_max, z_min=float(z_min), z_max=float(z_max), cell=g,
                        box_x=(x0, x1), projected=proj, state=state)


def _hidden_or_unscanned(centres_h: NDArray[np.float64], points_h: NDArray[np.float64], sensor_h: NDArray[np.float64],
                         T_world_heading: NDArray[np.float64], T_world_sensor: NDArray[np.float64],
                         params: Params, fov: FieldOfView) -> NDArray[np.bool_]:
    """Which cell centres (on the front face, in H) are unknown (see the module docstring)."""
    d_pts = points_h - sensor_h
    r_pts = np.linalg.norm(d_pts, axis=1)
    ok = r_pts > 1e-9
    d_pts, r_pts = d_pts[ok], r_pts[ok]
    d_cells = centres_h - sensor_h
    r_cells = np.linalg.norm(d_cells, axis=1)
    u_cells = d_cells / np.maximum(r_cells, 1e-12)[:, None]
    half = math.radians(params.visibility_cone_deg)
    chord = 2.0 * math.sin(half / 2.0)
    n_cells = len(centres_h)
    if len(r_pts):
        tree = cKDTree(d_pts / r_pts[:, None])
        hits = tree.query_ball_point(u_cells, chord)
        lengths = np.fromiter((len(hh) for hh in hits), dtype=np.int64, count=n_cells)
    else:
        lengths = np.zeros(n_cells, dtype=np.int64)
    nearer = np.zeros(n_cells, dtype=np.int64)
    if lengths.sum():
        flat = np.concatenate([np.asarray(hh, dtype=np.int64) for hh in hits if len(hh)])
        owner = np.repeat(np.arange(n_cells), lengths)
        is_nearer = r_pts[flat] < r_cells[owner] - params.visibility_tolerance
        nearer = np.bincount(owner, weights=is_nearer, minlength=n_cells)
    hidden = (lengths > 0) & (nearer > 0.5 * lengths)
    # Directions without any return: free inside the scanned field of view, unknown outside.
    R_sh = T_world_sensor[:3, :3].T @ T_world_heading[:3, :3]
    in_fov = fov.contains(u_cells @ R_sh.T)
    return hidden | ((lengths == 0) & ~in_fov)
