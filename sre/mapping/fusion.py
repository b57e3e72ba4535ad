"""Fusion of one scan's per-cell observation with the terrain map's state (SPEC §9, made exact).

Every rule below works cell by cell on arrays of the map's grid (row = y, column = x, flat
index ``i * cols + j``). The observation comes from :func:`sre.analyze` run on the map's own
grid (same origin, resolution and yaw bins), so no cell is ever resampled.

State of a cell
---------------
``elevation`` z [m] and its ``variance`` [m²] (NaN / +inf: unknown); ``overhead_z`` [m], the
height of the lowest overhead content (+inf: nothing overhead; NaN: unknown); the surface's
``slope_deg``, ``slope_max_deg``, ``roughness``, ``roughness_paper``; the in-cell terms of
``step``, ``relief`` and ``rise`` [m] (:mod:`sre.layers`, (b) and (c)); ``observed_count``
(scans that saw the cell) and ``last_seen`` (the stamp of the newest) [s].

1. Observation and its variance
-------------------------------
A cell *holds an observation* when the scan's ``known`` layer is 1 there. Its height is the
scan's ``elevation`` ``z_o``, with the variance of the sensor's noise model along the ray from
the sensor origin ``s`` to the cell's centre at that height (as elevation_mapping does [1]_)::

    sigma_z^2 = sigma_r^2 * sin^2(e) + (r * sigma_a)^2 * cos^2(e)

``r`` = the range from ``s`` to ``(x_c, y_c, z_o)``, ``e`` = the ray's angle below the horizon
(``sin e = |s_z - z_o| / r``), ``sigma_r`` = ``Params.range_noise`` [m], ``sigma_a`` =
``Params.angular_noise_deg`` in radians. A cell right under the sensor reads ``sigma_r^2``
(floored at (1 mm)²).

2. What the scan saw without a return
-------------------------------------
- ``below`` (the scan's rays, :mod:`sre.mapping._rays`): every return of the voxel-filtered
  cloud defines a ray from ``s``, cut ``ray_end_margin`` short of the return; a cell is
  ``below`` when a ray passed its column lower than ``elevation - ray_clear_margin``: the
  fused surface is not there any more.
- ``through`` (the scan's lines of sight, SPEC §6): a known cell's overhead content, taken as
  the point ``(x_c, y_c, overhead_z)`` and the four points half-way from the centre to the
  cell's corners at that height, is *seen through* when, for each of the five, the returns
  within ``visibility_cone_deg`` of its direction are not empty and most of them (more than
  half) lie farther than it by more than ``visibility_tolerance``: the sensor looked at
  where the content was and saw past it. This is §6's "hidden" test turned around; a
  direction without returns proves nothing (a lidar's gap between rings).

3. Elevation
------------
With the prior variance ``v_m = variance + q * (stamp - last_seen)`` (``q`` =
``height_process_noise`` [m²/s]: old heights grow uncertain and can yield) and the gate
``|z_o - elevation| > g * sqrt(v_m + v_o)`` (``g`` = ``change_gate``, default 3):

- unknown cell with an observation: it takes the observation (``elevation = z_o``,
  ``variance = v_o``);
- known cell with an observation, ``below`` or outside the gate: **replaced** by the
  observation (change beats history where the newest scan sees clearly: a box put down or
  taken away);
- known cell with an observation inside the gate: the 1-D Kalman update
  ``variance = 1 / (1/v_m + 1/v_o)``, ``elevation = variance * (elevation/v_m + z_o/v_o)``;
- known cell without an observation but ``below``: **dropped** (every field unknown): the
  surface that was there is gone and the scan did not see what replaced it;
- any other cell keeps its state unchanged (variance included: process noise is applied
  only when the cell is next observed).

4. The other fields
-------------------
- ``slope_deg``, ``slope_max_deg``, ``roughness``, ``roughness_paper``, ``relief``, ``rise``:
  a cell with an observation takes the scan's value where the scan has one (not averaged:
  a mean of two slopes is no slope either view saw); where the scan's value is NaN (no
  centroid-mesh face in the cell, say) the map keeps its own, unless the cell was replaced
  (then it is the scan's, NaN included).
- ``overhead_z``: a cell with an observation whose ``clearance`` is finite takes
  ``z_o + clearance`` (what the scan sees overhead now). Where the observation's clearance
  is +inf ("nothing seen overhead up to ``max_clearance``"), a cell that was unknown or was
  replaced takes +inf; a cell that keeps its state takes +inf only when ``through`` (a
  ray passed where the overhead content was), else keeps its ``overhead_z``: a scan that
  did not look up (a lidar's top ring, a camera's frame) does not erase a table it did not
  see. Without an observation, ``through`` sets +inf on a known cell.
- ``observed_count`` += 1 (saturating at 65535) and ``last_seen = stamp`` where the cell
  holds an observation or is ``below`` or ``through``.

5. Derived layers (recomputed, never fused)
-------------------------------------------
``clearance = overhead_z - elevation`` (+inf when that exceeds ``max_clearance``, 0 at
least); ``step`` by :func:`sre.layers.step_layer` from the fused elevations and the cell's
``relief`` and ``rise``; then ``known``, ``feasible/<m>``, ``cost/<m>``, ``cost`` and ``mode``
by :func:`sre.layers.mode_layers`, exactly as for one scan.

References
----------
.. [1] P. Fankhauser, M. Bloesch, C. Gehring, M. Hutter and R. Siegwart, "Robot-centric
   elevation mapping with uncertainty estimates", CLAWAR 2014.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from .._numba import kernel
from ..layers import GridSpec, mode_layers, step_layer
from ..params import Params
from ..robot import RobotProfile

__all__ = ["MapState", "Observation", "observation_variance", "fuse", "derived_layers", "MAX_OBSERVED_COUNT",
           "MIN_HEIGHT_VARIANCE_M2"]

MAX_OBSERVED_COUNT = np.iinfo(np.uint16).max
"""``observed_count`` saturates here."""

MIN_HEIGHT_VARIANCE_M2 = 1e-6
"""Floor of an observation's height variance [m²] ((1 mm)²)."""

_SURFACE_FIELDS = ("slope_deg", "slope_max_deg", "roughness", "roughness_paper", "relief", "rise")


@dataclass(slots=True, eq=False)
class MapState:
    """The fused state of every cell, (rows, cols) arrays (see the module docstring)."""

    elevation: NDArray[np.float64]
    variance: NDArray[np.float64]
    overhead_z: NDArray[np.float64]
    slope_deg: NDArray[np.float32]
    slope_max_deg: NDArray[np.float32]
    roughness: NDArray[np.float32]
    roughness_paper: NDArray[np.float32]
    relief: NDArray[np.float32]
    rise: NDArray[np.float32]
    observed_count: NDArray[np.uint16]
    last_seen: NDArray[np.float64]

    @classmethod
    def unknown(cls, shape: tuple[int, int]) -> "MapState":
        """Every cell unknown, never seen."""
        f8 = lambda v: np.full(shape, v, dtype=np.float64)  # noqa: E731
        f4 = lambda: np.full(shape, np.nan, dtype=np.float32)  # noqa: E731
        return cls(elevation=f8(np.nan), variance=f8(np.inf), overhead_z=f8(np.nan), slope_deg=f4(),
                   slope_max_deg=f4(), roughness=f4(), roughness_paper=f4(), relief=f4(), rise=f4(),
                   observed_count=np.zeros(shape, dtype=np.uint16), last_seen=f8(np.nan))

    @property
    def shape(self) -> tuple[int, int]:
        return self.elevation.shape  # type: ignore[return-value]

    def arrays(self) -> dict[str, NDArray[Any]]:
        """Field name -> array (views, not copies)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]]) -> "MapState":
        """From :meth:`arrays` (copied, dtypes checked)."""
        ref = cls.unknown((1, 1))
        out = {}
        for f in fields(cls):
            a = np.array(arrays[f.name], dtype=getattr(ref, f.name).dtype, copy=True)
            out[f.name] = a
        shapes = {a.shape for a in out.values()}
        if len(shapes) != 1 or len(next(iter(shapes))) != 2:
            raise ValueError(f"map state arrays must share one (rows, cols) shape, got {sorted(shapes)}")
        return cls(**out)

    def shifted(self, di: int, dj: int) -> "MapState":
        """The state moved by ``di`` rows and ``dj`` columns: new cell (i, j) is old cell (i + di, j + dj).

        Cells that leave are dropped; cells that enter are unknown. Nothing is resampled.
        """
        rows, cols = self.shape
        out = MapState.unknown((rows, cols))
        if abs(di) >= rows or abs(dj) >= cols:
            return out
        dst_i = slice(max(0, -di), rows - max(0, di))
        dst_j = slice(max(0, -dj), cols - max(0, dj))
        src_i = slice(max(0, di), rows - max(0, -di))
        src_j = slice(max(0, dj), cols - max(0, -dj))
        for name, a in self.arrays().items():
            getattr(out, name)[dst_i, dst_j] = a[src_i, src_j]
        return out


@dataclass(frozen=True, slots=True)
class Observation:
    """One scan's per-cell observation on the map's grid, (rows, cols) arrays.

    ``known``: the scan's support was seen; ``elevation``, ``variance``, ``clearance`` and the
    surface fields of :data:`_SURFACE_FIELDS` as the scan's layers give them; ``below`` and
    ``through`` from its rays and lines of sight (module docstring, 2).
    """

    known: NDArray[np.bool_]
    elevation: NDArray[np.float64]
    variance: NDArray[np.float64]
    clearance: NDArray[np.float64]
    surface: dict[str, NDArray[np.float32]]
    below: NDArray[np.bool_]
    through: NDArray[np.bool_]


def observation_variance(grid: Mapping[str, Any], elevation: NDArray[np.floating], sensor_origin: NDArray[np.float64],
                         params: Params) -> NDArray[np.float64]:
    """Height variance [m²] of each cell's observed ``elevation`` (module docstring, 1); NaN where unknown.

    >>> g = {"origin": [0.0, -0.05], "resolution": 0.1, "shape": [1, 2]}
    >>> v = observation_variance(g, np.array([[0.0, 0.0]]), np.array([0.05, 0.0, 1.0]),
    ...                          Params(range_noise=0.02, angular_noise_deg=0.0))
    >>> v.round(6)                 # under the sensor: sigma_r^2; 0.1 m away: 0.02^2 * sin^2(e)
    array([[0.0004  , 0.000396]])
    """
    rows, cols = (int(v) for v in grid["shape"])
    r = float(grid["resolution"])
    ox, oy = (float(v) for v in grid["origin"])
    xc = ox + (np.arange(cols) + 0.5) * r
    yc = oy + (np.arange(rows) + 0.5) * r
    horiz2 = (xc[None, :] - sensor_origin[0]) ** 2 + (yc[:, None] - sensor_origin[1]) ** 2
    dz = np.asarray(elevation, dtype=np.float64) - sensor_origin[2]
    range2 = horiz2 + dz * dz
    sigma_a = math.radians(params.angular_noise_deg)
    with np.errstate(invalid="ignore", divide="ignore"):
        sin2 = np.where(range2 > 0, dz * dz / range2, 1.0)
    var = params.range_noise ** 2 * sin2 + range2 * sigma_a ** 2 * (1.0 - sin2)
    return np.maximum(var, MIN_HEIGHT_VARIANCE_M2)


def fuse(state: MapState, obs: Observation, stamp: float, params: Params) -> MapState:
    """The new state after one scan (module docstring, 3-4). ``state`` is not modified.

    ``params.implementation``: 'fast' (one numba pass over the cells) or 'reference' (numpy, the
    rules written out array by array); the same bytes (tested).
    """
    if params.implementation == "reference":
        return _fuse_numpy(state, obs, stamp, params)
    if params.implementation != "fast":
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {params.implementation!r}")
    flat = lambda a, dt: np.ascontiguousarray(a, dtype=dt).reshape(-1)  # noqa: E731
    surf_m = np.stack([flat(getattr(state, n), np.float32) for n in _SURFACE_FIELDS])
    surf_o = np.stack([flat(obs.surface[n], np.float32) for n in _SURFACE_FIELDS])
    surf_new = np.empty_like(surf_m)                      # the new surface fields: views of its rows
    new = MapState(**{f.name: surf_new[_SURFACE_FIELDS.index(f.name)].reshape(state.shape) if f.name in _SURFACE_FIELDS
                      else np.empty(state.shape, dtype=getattr(state, f.name).dtype) for f in fields(MapState)})
    _fuse_cells(flat(state.elevation, np.float64), flat(state.variance, np.float64), flat(state.overhead_z, np.float64),
                surf_m, flat(state.observed_count, np.uint16), flat(state.last_seen, np.float64),
                flat(obs.known, np.bool_), flat(obs.elevation, np.float64), flat(obs.variance, np.float64),
                flat(obs.clearance, np.float64), surf_o, flat(obs.below, np.bool_), flat(obs.through, np.bool_),
                float(stamp), float(params.height_process_noise), float(params.change_gate),
                new.elevation.reshape(-1), new.variance.reshape(-1), new.overhead_z.reshape(-1), surf_new,
                new.observed_count.reshape(-1), new.last_seen.reshape(-1))
    return new


@kernel(cache=True, nogil=True, error_model="numpy")     # divisions as numpy's (a zero variance: inf, not an error)
def _fuse_cells(e_m, v_m0, over_m, surf_m, count_m, seen_m, has_o, e_o, v_o, clear_o, surf_o, below, through,
                stamp, q, gate, e_n, v_n, over_n, surf_n, count_n, seen_n):  # pragma: no cover - numba
    """:func:`_fuse_numpy` cell by cell (flat arrays; the surface fields as rows of (6, cells) arrays)."""
    for c in range(e_m.shape[0]):
        known_m = math.isfinite(e_m[c])
        has = has_o[c]
        age = max(stamp - seen_m[c], 0.0) if math.isfinite(seen_m[c]) else 0.0
        vm = v_m0[c] + q * age
        take = False
        kalman = False
        if has:
            take = (not known_m) or below[c] or abs(e_o[c] - e_m[c]) > gate * math.sqrt(vm + v_o[c])
            kalman = known_m and not take
        drop = (not has) and known_m and below[c]
        if take:
            e = e_o[c]
            v = v_o[c]
        elif kalman:
            v = 1.0 / (1.0 / vm + 1.0 / v_o[c])
            e = v * (e_m[c] / vm + e_o[c] / v_o[c])
        elif drop:
            e = np.nan
            v = np.inf
        else:
            e = e_m[c]
            v = v_m0[c]
        e_n[c] = e
        v_n[c] = v
        for k in range(surf_m.shape[0]):
            o = surf_o[k, c]
            if drop:
                surf_n[k, c] = np.nan
            elif take or (kalman and math.isfinite(o)):
                surf_n[k, c] = o
            else:
                surf_n[k, c] = surf_m[k, c]
        fresh = take or (has and not known_m)
        if has and math.isfinite(clear_o[c]):
            over = e_o[c] + clear_o[c]
        elif has and fresh:
            over = np.inf
        elif through[c] and (known_m or has):
            over = np.inf
        else:
            over = over_m[c]
        if drop or not math.isfinite(e):
            over = np.nan
        over_n[c] = over
        seen = has or below[c] or through[c]
        count_n[c] = count_m[c] + 1 if seen and count_m[c] < MAX_OBSERVED_COUNT else count_m[c]
        seen_n[c] = stamp if seen else seen_m[c]


def _fuse_numpy(state: MapState, obs: Observation, stamp: float, params: Params) -> MapState:
    """:func:`fuse` in numpy, rule by rule over whole arrays (the reference)."""
    known_m = np.isfinite(state.elevation)
    has = obs.known
    age = np.where(np.isfinite(state.last_seen), np.maximum(stamp - state.last_seen, 0.0), 0.0)
    v_m = state.variance + params.height_process_noise * age
    with np.errstate(invalid="ignore"):
        outside = np.abs(obs.elevation - state.elevation) > params.change_gate * np.sqrt(v_m + obs.variance)
    take = has & (~known_m | obs.below | outside)           # the observation replaces the cell
    kalman = has & known_m & ~take
    drop = ~has & known_m & obs.below                        # the surface is gone, nothing seen instead
    keep = ~(take | kalman | drop)

    new = MapState.unknown(state.shape)
    # Elevation and variance.
    with np.errstate(invalid="ignore", divide="ignore"):
        v_k = 1.0 / (1.0 / v_m + 1.0 / obs.variance)
        z_k = v_k * (state.elevation / v_m + obs.elevation / obs.variance)
    new.elevation = np.select([take, kalman, keep], [obs.elevation, z_k, state.elevation], np.nan)
    new.variance = np.select([take, kalman, keep], [obs.variance, v_k, state.variance], np.inf)
    # Surface fields: the newest finite value; a replaced cell takes the scan's as is.
    for name in _SURFACE_FIELDS:
        o, m = obs.surface[name], getattr(state, name)
        value = np.where(take, o, np.where(kalman & np.isfinite(o), o, m))
        value = np.where(drop, np.nan, value)
        setattr(new, name, value.astype(np.float32))
    # Overhead content.
    o_over = obs.elevation + obs.clearance                   # +inf where nothing is seen overhead
    seen_over = has & np.isfinite(obs.clearance)
    fresh = take | (has & ~known_m)
    over = np.where(seen_over, o_over,
                    np.where(has & fresh, np.inf,
                             np.where(obs.through & (known_m | has), np.inf, state.overhead_z)))
    over = np.where(drop, np.nan, over)
    new.overhead_z = np.where(np.isfinite(new.elevation), over, np.nan)
    # Bookkeeping.
    seen = has | obs.below | obs.through
    count = state.observed_count.astype(np.int64) + seen
    new.observed_count = np.minimum(count, MAX_OBSERVED_COUNT).astype(np.uint16)
    new.last_seen = np.where(seen, stamp, state.last_seen)
    return new


def derived_layers(state: MapState, robot: RobotProfile, spec: GridSpec,
                   stamp_origin: float, implementation: str = "fast") -> dict[str, NDArray[Any]]:
    """Every layer of the map from its state (module docstring, 5); ``implementation``: :func:`mode_layers`'.

    ``observed_count`` (uint16) and ``last_seen`` (float32, ``last_seen - stamp_origin`` [s],
    NaN where never seen) follow the base layers, before the per-mode ones.
    """
    elev = state.elevation
    known = np.isfinite(elev)
    with np.errstate(invalid="ignore"):
        clear = np.maximum(state.overhead_z - elev, 0.0)
    clear = np.where(clear > spec.max_clearance, np.inf, clear)
    clear[~known] = np.nan
    base = {
        "elevation": elev.astype(np.float32),
        "slope_deg": state.slope_deg, "slope_max_deg": state.slope_max_deg,
        "roughness": state.roughness, "roughness_paper": state.roughness_paper,
        "step": step_layer(elev, state.relief, state.rise).astype(np.float32),
        "clearance": clear.astype(np.float32),
    }
    layers = mode_layers(base, robot, spec, implementation)
    names = list(layers)
    split = next(i for i, n in enumerate(names) if "/" in n) if any("/" in n for n in names) else len(names)
    out = {n: layers[n] for n in names[:split]}
    out["observed_count"] = state.observed_count.copy()
    out["last_seen"] = (state.last_seen - stamp_origin).astype(np.float32)
    out.update({n: layers[n] for n in names[split:]})
    return out
