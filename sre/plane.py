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

The field of view is the sensor model's when given (its ray directions, or
``{"elevation_deg": (lo, hi), "azimuth_deg": (lo, hi)}``, in the sensor frame), else
the angular span of the scan's own returns, per 1° of azimuth (see :class:`FieldOfView`).

Columns are laid out so that the robot's own line (y = 0 in H, where Eq. 15's search
starts) is a cell centre: the plane's width is rounded up to an odd number of cells,
``y_min = -(k + 1/2)·G`` (SPEC §6's cell formula then holds with that ``y_min``). Without
it, the default 3.57 m plane has no cell on the robot's line and a door's placements sit
off-centre by half a cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidParameterError
from ._visibility import cone_counts
from .params import Params
from .transform import transform_points

__all__ = ["VirtualPlane", "FieldOfView", "virtual_plane", "FREE", "OCCUPIED", "UNKNOWN"]

FREE, OCCUPIED, UNKNOWN = 0, 1, 2
_FOV_BIN_DEG = 1.0      # angular resolution of the field-of-view mask
_FOV_DILATE_BINS = 1    # closes the gaps between lidar rings (1.33°) and camera pixels


@dataclass(frozen=True, slots=True)
class FieldOfView:
    """The directions a sensor scanned: a mask over azimuth x elevation bins of 1° in the sensor frame.

    Azimuth ``atan2(y, x)`` in [-180, 180), elevation ``atan2(z, hypot(x, y))`` in [-90, 90].
    Built from the sensor model (its ray directions, or angular ranges), or estimated from
    the returns: then each azimuth column is filled between its lowest and highest return,
    so a spinning sensor's band and a tilting head's sweep are both followed.
    """

    mask: NDArray[np.bool_]  # (360, 180): [azimuth bin, elevation bin]

    def contains(self, directions_sensor: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which (N, 3) sensor-frame directions lie inside the field of view."""
        ia, ie = _bins(directions_sensor)
        return self.mask[ia, ie]

    @classmethod
    def from_directions(cls, directions_sensor: ArrayLike) -> "FieldOfView":
        """From the (R, 3) ray directions of the sensor model (every ray, hit or not)."""
        d = np.asarray(directions_sensor, dtype=np.float64).reshape(-1, 3)
        mask = np.zeros((360, 180), dtype=bool)
        ia, ie = _bins(d)
        mask[ia, ie] = True
        return cls(mask=_dilate(mask))

    @classmethod
    def from_mapping(cls, fov: Mapping[str, Any]) -> "FieldOfView":
        """From ``{"elevation_deg": (lo, hi), "azimuth_deg": (lo, hi)}`` (azimuth optional: all around)."""
        try:
            el = [float(v) for v in fov["elevation_deg"]]
            az = fov.get("azimuth_deg")
            az = [-180.0, 180.0] if az is None else [float(v) for v in az]
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidParameterError("`sensor_fov` needs `elevation_deg` (lo, hi) and optionally `azimuth_deg`",
                                        field="sensor_fov") from exc
        if len(el) != 2 or len(az) != 2 or not (el[0] <= el[1] and az[0] <= az[1]) \
                or not all(math.isfinite(v) for v in el + az):
            raise InvalidParameterError("`sensor_fov` ranges must be finite (lo, hi) pairs [deg]", field="sensor_fov")
        ac = np.arange(360) - 180.0 + 0.5
        ec = np.arange(180) - 90.0 + 0.5
        in_az = (ac >= az[0] - 0.5) & (ac <= az[1] + 0.5) if az[1] - az[0] < 359.0 else np.ones(360, bool)
        in_el = (ec >= el[0] - 0.5) & (ec <= el[1] + 0.5)
        return cls(mask=in_az[:, None] & in_el[None, :])

    @classmethod
    def from_returns(cls, directions_sensor: NDArray[np.float64]) -> "FieldOfView":
        """Estimate from the (N, 3) directions of the returns in the sensor frame."""
        ia, ie = _bins(directions_sensor)
        lo = np.full(360, 180, dtype=np.int64)
        hi = np.full(360, -1, dtype=np.int64)
        np.minimum.at(lo, ia, ie)
        np.maximum.at(hi, ia, ie)
        e = np.arange(180)
        mask = (e[None, :] >= lo[:, None]) & (e[None, :] <= hi[:, None])
        return cls(mask=_dilate(mask))


def _bins(d: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    el = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    ia = np.floor((az + 180.0) / _FOV_BIN_DEG).astype(np.intp) % 360
    ie = np.clip(np.floor((el + 90.0) / _FOV_BIN_DEG).astype(np.intp), 0, 179)
    return ia, ie


def _dilate(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    out = mask.copy()
    for k in range(1, _FOV_DILATE_BINS + 1):
        out |= np.roll(mask, k, axis=0) | np.roll(mask, -k, axis=0)
    grown = out.copy()
    for k in range(1, _FOV_DILATE_BINS + 1):
        grown[:, k:] |= out[:, :-k]
        grown[:, :-k] |= out[:, k:]
    return grown


@dataclass(frozen=True, slots=True)
class VirtualPlane:
    """The virtual plane ahead (SPEC §5-6). Lengths [m] in the heading frame H."""

    y_min: float
    y_max: float
    z_min: float
    z_max: float
    cell: float
    box_x: tuple[float, float]          # the box's depth range along H's x [m]
    box_points: NDArray[np.float64]     # (M, 3) points p_O inside the box, heading frame H [m]
    projected: NDArray[np.float64]      # (M, 2) (y, z) of the points inside the box (Eq. 8's p_proj)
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
    half_cols = max(0, math.ceil(round(w / (2.0 * g) - 0.5, 9)))
    y_min, y_max = -(half_cols + 0.5) * g, (half_cols + 0.5) * g
    z_min, z_max = sensor_h[2] - h / 2.0, sensor_h[2] + h / 2.0
    inside = ((p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y_min) & (p[:, 1] <= y_max)
              & (p[:, 2] >= z_min) & (p[:, 2] <= z_max))
    box_points = p[inside]
    proj = box_points[:, 1:3].copy()
    rows, cols = max(1, math.ceil(round(h / g, 9))), 2 * half_cols + 1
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
                        box_x=(x0, x1), box_points=box_points, projected=proj, state=state)


def _hidden_or_unscanned(centres_h: NDArray[np.float64], points_h: NDArray[np.float64], sensor_h: NDArray[np.float64],
                         T_world_heading: NDArray[np.float64], T_world_sensor: NDArray[np.float64],
                         params: Params, fov: FieldOfView) -> NDArray[np.bool_]:
    """Which cell centres (on the front face, in H) are unknown (see the module docstring)."""
    lengths, nearer, _, u_cells = cone_counts(points_h, sensor_h, centres_h, params.visibility_cone_deg,
                                              params.visibility_tolerance, params.implementation)
    hidden = (lengths > 0) & (nearer > 0.5 * lengths)
    # Directions without any return: free inside the scanned field of view, unknown outside.
    R_sh = T_world_sensor[:3, :3].T @ T_world_heading[:3, :3]
    in_fov = fov.contains(np.einsum("ij,nj->ni", R_sh, u_cells))
    return hidden | ((lengths == 0) & ~in_fov)
