"""Gridded layers: the SRE indices rasterised for planners (SPEC §8, the paper's §4.10).

One analysed scan becomes a stack of layers over a gravity-aligned, axis-aligned grid
in the world frame W (the pose's frame; REP-103, z up, metres). Planners read grids,
not meshes, and this module answers, for every cell, "how high is the ground, how steep
and rough is it, how much room is above it" and, per locomotion mode and heading,
"can mode m stand here, facing this way?" and "what does it cost?".

Grid convention (like ``nav_msgs/OccupancyGrid``)
-------------------------------------------------
- ``shape = (rows, cols)``; row ``i`` covers y in ``[origin_y + i*r, origin_y + (i+1)*r)``,
  column ``j`` covers x in ``[origin_x + j*r, origin_x + (j+1)*r)``; arrays are row-major,
  ``layer[i, j]``. ``origin`` is the outer corner of cell (0, 0) (its min x, min y).
- The grid is centred on the robot's position snapped to the resolution:
  ``centre = r * floor(p / r + 1/2)`` and ``origin = centre - (cols, rows) * r / 2``.
  ``cols = round(size_x / r)``, ``rows = round(size_y / r)``, so the covered size is a
  whole number of cells.
- Yaw bin ``k`` of ``n`` is centred on ``yaw_k = 2*pi*k / n`` (counter-clockwise from +x,
  about +z); bin 0 faces +x and bin ``n/4`` faces +y.
- Unknown is NaN in float layers, 0 in ``known`` and ``feasible/<m>``, 255 in ``mode``.

Layers (float32 unless noted; units in :data:`LAYER_UNITS`)
-----------------------------------------------------------
Every face of the sensed mesh is cut into ``k**2`` equal sub-triangles (``k`` = its longest
edge / ``sample_spacing``, at least 1) whose centroids, each carrying ``area / k**2`` and
its face's normal and slope, are binned to cells, so a face larger than a cell reaches
every cell it spans. A long thin face (a lidar's ring gap on the road, metres long and
centimetres wide) is instead cut into strips no longer than ``sample_spacing`` along it
(about ``k`` samples, not ``k**2``, each carrying its own area; :func:`_sliver_grid_py`). Per cell:

- **support samples**: samples of faces with ``face_slope_deg < 90`` (SPEC §3). ``z0`` is the
  lowest of them. The **support layer** is the support samples with ``z <= z0 + support_band``
  (``support_band`` defaults to ``sqrt(2) * r``, the height a 45° surface spans across a
  cell's diagonal): a table top far above the floor in the same cell is not part of it.
- ``known`` (uint8): 1 where the cell holds at least one support sample.
- ``elevation``: area-weighted mean z of the support layer [m].
- ``slope_deg``: angle to +z of the area-weighted mean *normal* of the support layer [deg];
  ``slope_max_deg``: the largest face slope in it.
- ``roughness`` / ``roughness_paper``: area-weighted means of the centroid-mesh faces
  (SPEC §4, sampled the same way) whose samples lie within ``support_band`` of ``z0``.
  NaN where no such face lies in a known cell (the cell is then infeasible).
- Content of a cell: every face sample (any slope) and every ``cloud_world`` point. Content
  whose centroid lies above ``z0 + clearance_gap`` is *overhead*. Content up to it is
  *terrain* (what a foot meets: the upper side of a curb, the foot of a wall or of a table
  leg) unless it is the support layer itself: it counts when its top (the highest corner of
  a face sample, the point itself) lies above ``z0 + support_band``, or when it belongs to a
  non-support face (slope >= 90°) and rises above ``z0`` at all.
- ``step``: the largest of (a) the elevation difference to each known 8-neighbour,
  (b) the *relief* of the support layer, twice the area-weighted standard deviation of its
  heights about its mean plane (the plane through its mean point, normal to its mean normal;
  a cell split half and half between two levels reads their full difference, a level or
  evenly sloped cell about 0 whatever its slope), and (c) the height of the cell's highest
  terrain above ``z0``, capped at ``clearance_gap`` [m]. (b) and (c) extend the neighbour
  difference to what lies inside one cell: a step edge, a curb or a thin post would otherwise
  be missed, or read at the fraction of its height that the cell's mean takes. Sensor noise
  enters only through (b), as about 2 sigma of the face-centroid heights.
- ``clearance``: lowest overhead content minus ``elevation`` [m]; +inf where nothing is
  overhead up to ``elevation + max_clearance``.

How walls make cells infeasible: a wall's samples are content. Its part from ``z0`` up to
``z0 + clearance_gap`` is terrain and sets ``step`` to about the wall's height up to the
gap (0.3 m by default, more than any default mode's ``max_step``); its part above is
overhead and sets ``clearance`` to about the gap (less than any body height). Faces just
under 90° also count as support and tilt the cell's mean normal. A wall lower than the gap
is a step of its height, which a mode may cross when it is within its ``max_step``.

Known limits of one scan: ``clearance`` = +inf means nothing was *seen* overhead, not that
nothing is there (a camera that misses a table's underside); and a wall thinner than two
cells seen only from above (its sides hidden) leaves floor and wall top in the same cell,
so it reads as an overhang with clearance = its height. Both need views the scan lacks;
planners should treat thin walls seen from above with the ``step``/``clearance`` they get.

Feasibility and cost per mode m
-------------------------------
A cell is *admissible* for m when it is known and ``slope_deg <= max_slope_deg``,
``roughness <= max_roughness``, ``step <= max_step`` and ``clearance >= m.height``
(the body height). ``feasible/<m>[k, i, j]`` (uint8) is 1 when every cell covered by the
body's footprint at cell (i, j) facing ``yaw_k`` is admissible; cells outside the grid are
not. The footprint is the ellipse with the mode's semi-axes ``(a, b)`` (``Mode.semi_axes``,
grown by ``footprint_inflation``), centred at the cell centre plus the mode's
``(center_x, center_y)`` offset rotated by ``yaw_k``, and rotated by ``yaw_k``; a cell is
covered when its centre is inside the ellipse (at least the cell nearest to its centre is
covered). Feasibility can thus be re-derived from the published layers.

``cost/<m>`` (float32): NaN where unknown; exactly 1.0 (lethal) where the cell is known but
no yaw bin is feasible; else, from the cell's own values::

    cost = (w_slope * min(slope_deg / max_slope_deg, 1)
            + w_roughness * min(roughness / max_roughness, 1)
            + w_step * min(step / max_step, 1)
            + w_clearance * (1 - clip((clearance - height) / clearance_margin, 0, 1)))
           / (w_slope + w_roughness + w_step + w_clearance)

(0 when every weight is 0; a NaN term counts as 1), capped just below 1 so that 1.0 means
lethal and nothing else. ``cost`` is the minimum over modes; ``mode`` (uint8) the index in
the robot profile of the mode that gives it (the earlier mode on ties), 255 where the cell
is unknown or lethal for every mode.

Default humanoid (``sre.robot.default_robot``): ``walk`` 0.4 x 0.72 x 1.72 m, max slope
30°, max roughness 0.2, max step 0.2 m; ``crawl`` 1.2 x 0.8 x 0.6 m, max slope 20°, max
roughness 0.3, max step 0.15 m; both weigh slope, roughness and step 1.0 and clearance 0.5.

Examples
--------
>>> spec = GridSpec.from_mapping({"size": [4, 2], "resolution": 0.5, "yaw_bins": 8})
>>> spec.shape
(4, 8)
>>> g = grid_metadata(spec, (1.2, -0.3))
>>> g["origin"], g["shape"]
([-1.0, -1.5], [4, 8])
>>> world_to_cell(g, [[1.0, -0.3]])
array([[2, 4]])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import lru_cache, partial
from typing import Any, Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._numba import kernel
from .errors import InvalidInputError, InvalidParameterError
from .robot import Mode, RobotProfile

__all__ = [
    "LAYER_NAMES_BASE", "LAYER_UNITS", "GridSpec", "LayerResult", "StagedLayers", "compute_layers", "prepare_layers",
    "grid_metadata", "layer_names", "footprint_kernels", "world_to_cell", "cell_to_world", "yaw_bin_centers",
    "yaw_to_bin", "UNKNOWN_MODE", "mode_layers", "step_layer", "SURFACE_LAYER_NAMES", "surface_layers",
]

LAYER_NAMES_BASE = ("elevation", "slope_deg", "slope_max_deg", "roughness", "roughness_paper", "step",
                    "clearance", "known", "cost", "mode")
"""Layers every result has; per mode ``m`` there are also ``feasible/<m>`` and ``cost/<m>``."""

LAYER_UNITS: dict[str, str] = {
    "elevation": "m", "slope_deg": "deg", "slope_max_deg": "deg", "roughness": "0..1",
    "roughness_paper": "0..0.943", "step": "m", "clearance": "m", "known": "0/1", "cost": "0..1 (1 lethal)",
    "mode": "mode index (255 none)", "feasible": "0/1", "cost/": "0..1 (1 lethal)",
}
"""Unit or range of each layer; ``feasible`` and ``cost/`` stand for the per-mode layers."""

_BASE_FLOAT_LAYERS = ("elevation", "slope_deg", "slope_max_deg", "roughness", "roughness_paper", "step", "clearance")
SURFACE_LAYER_NAMES = (*_BASE_FLOAT_LAYERS, "known")
"""The layers that need no locomotion mode: what ``sre.analyze(..., mode_layers=False)`` gives."""

UNKNOWN_MODE = 255
"""Value of the ``mode`` layer where no mode can stand (unknown or lethal for all)."""

SUPPORT_MAX_SLOPE_DEG = 90.0
"""Faces with a slope below this [deg] can support the robot (SPEC §3)."""

MAX_CELLS = 1_000_000
"""Largest rows * cols of a grid (e.g. 100 m x 100 m at 0.1 m)."""

MAX_YAW_BINS = 360
_MAX_SUBDIVISION = 256          # longest face / sample_spacing is capped at this many sub-edges
_FFT_CHUNK_ELEMENTS = 4_000_000  # yaw bins per FFT batch are limited to bound memory
_COST_MAX_TRAVERSABLE = float(np.nextafter(np.float32(1.0), np.float32(0.0)))


def _grid_field(default: Any, unit: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": unit, "doc": doc})


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


@dataclass(frozen=True, slots=True)
class GridSpec:
    """Geometry and thresholds of the layer grid. Lengths in metres.

    Attributes
    ----------
    size_x, size_y : float
        Side lengths of the grid along world x and y [m]; rounded to whole cells.
    resolution : float
        Cell edge r [m/cell], 0.01 .. 10.
    yaw_bins : int
        Number n of heading bins over 360° for ``feasible/<m>``, 1 .. 360.
    max_clearance : float
        Ceiling height [m]: nothing overhead up to ``elevation + max_clearance`` gives
        ``clearance = +inf``.
    clearance_gap : float
        Height above the cell's lowest support point [m] that separates terrain (counted in
        ``step``) from overhead content (counted in ``clearance``); must be < max_clearance.
    support_band : float or None
        Thickness of the support layer above the lowest support point [m];
        None = ``sqrt(2) * resolution``.
    clearance_margin : float
        Clearance above the body height [m] at which the clearance cost term reaches 0.
    footprint_inflation : float
        Added to both semi-axes of every mode's footprint ellipse [m] (a safety margin).
    sample_spacing : float or None
        Longest sub-triangle edge when faces are sampled into cells [m],
        ``resolution / 8 .. resolution``; None = ``resolution`` (a face no longer than a cell is
        binned by its centroid).

    Examples
    --------
    >>> GridSpec().shape, GridSpec().support_band_m
    ((100, 100), 0.1414...)
    """

    size_x: float = _grid_field(10.0, "m", "Grid side length along world x.")
    size_y: float = _grid_field(10.0, "m", "Grid side length along world y.")
    resolution: float = _grid_field(0.1, "m", "Cell edge length.")
    yaw_bins: int = _grid_field(16, "", "Heading bins over 360 deg; bin 0 faces +x.")
    max_clearance: float = _grid_field(3.0, "m", "Ceiling height: clearance is +inf above it.")
    clearance_gap: float = _grid_field(0.3, "m", "Terrain / overhead split above the lowest support point.")
    support_band: float | None = _grid_field(None, "m", "Support layer thickness; None = sqrt(2)*resolution.")
    clearance_margin: float = _grid_field(0.5, "m", "Clearance above body height at which its cost is 0.")
    footprint_inflation: float = _grid_field(0.0, "m", "Added to the footprint ellipse's semi-axes.")
    sample_spacing: float | None = _grid_field(None, "m", "Face sampling step; None = resolution.")

    def __post_init__(self) -> None:
        def bad(name: str, what: str) -> InvalidParameterError:
            return InvalidParameterError(f"`grid.{name}` must be {what}, got {getattr(self, name)!r}",
                                         field=f"grid.{name}")

        for name in ("size_x", "size_y", "max_clearance", "clearance_margin"):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v) and v > 0):
                raise bad(name, "a finite number > 0 [m]")
        r = self.resolution
        if not (_is_number(r) and math.isfinite(r) and 0.01 <= r <= 10.0):
            raise bad("resolution", "a number in [0.01, 10] m")
        for name in ("clearance_gap", "footprint_inflation"):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v) and v >= 0):
                raise bad(name, "a finite number >= 0 [m]")
        if self.clearance_gap >= self.max_clearance:
            raise bad("clearance_gap", f"< max_clearance ({self.max_clearance} m)")
        if self.support_band is not None and not (_is_number(self.support_band)
                                                  and math.isfinite(self.support_band) and self.support_band > 0):
            raise bad("support_band", "None or a finite number > 0 [m]")
        s = self.sample_spacing
        if s is not None and not (_is_number(s) and math.isfinite(s) and r / 8 - 1e-12 <= s <= r + 1e-12):
            raise bad("sample_spacing", f"None or a number in [resolution/8, resolution] = [{r / 8}, {r}] m")
        n = self.yaw_bins
        if not (isinstance(n, (int, np.integer)) and not isinstance(n, (bool, np.bool_)) and 1 <= n <= MAX_YAW_BINS):
            raise bad("yaw_bins", f"an integer in [1, {MAX_YAW_BINS}]")
        rows, cols = self.shape
        if rows * cols > MAX_CELLS:
            raise InvalidParameterError(
                f"grid of {rows} x {cols} cells exceeds {MAX_CELLS} cells; use a coarser `resolution` or a "
                f"smaller `size`", field="grid.size")
        object.__setattr__(self, "yaw_bins", int(n))

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) = (round(size_y / r), round(size_x / r)), at least 1 each."""
        rows, cols = self.size_y / self.resolution, self.size_x / self.resolution
        if not (math.isfinite(rows) and math.isfinite(cols)):     # sides near the float maximum
            raise InvalidParameterError(f"grid of {self.size_x!r} x {self.size_y!r} m at {self.resolution!r} m "
                                        f"exceeds {MAX_CELLS} cells; use a coarser `resolution` or a smaller "
                                        "`size`", field="grid.size")
        return (max(1, int(round(rows))), max(1, int(round(cols))))

    @property
    def support_band_m(self) -> float:
        """Support layer thickness [m]: ``support_band`` or sqrt(2) * resolution."""
        return self.support_band if self.support_band is not None else math.sqrt(2.0) * self.resolution

    @property
    def sample_spacing_m(self) -> float:
        """Face sampling step [m]: ``sample_spacing`` or resolution."""
        return self.sample_spacing if self.sample_spacing is not None else self.resolution

    @classmethod
    def from_mapping(cls, m: "Mapping[str, Any] | GridSpec | None") -> "GridSpec":
        """Build from ``{"size": [x, y], "resolution": r, "yaw_bins": n, ...}``.

        ``size`` may also be one number (a square grid) or be given as ``size_x`` / ``size_y``;
        every other key is a field name. Unknown keys and bad values raise
        :class:`~sre.errors.InvalidParameterError` with ``field="grid.<key>"``.

        >>> GridSpec.from_mapping({"size": 6, "resolution": 0.2}).shape
        (30, 30)
        >>> GridSpec.from_mapping({"cell": 0.2})
        Traceback (most recent call last):
        ...
        sre.errors.InvalidParameterError: unknown grid key(s): cell; known: clearance_gap, ...
        """
        if m is None:
            return cls()
        if isinstance(m, GridSpec):
            return m
        if not isinstance(m, Mapping):
            raise InvalidParameterError(f"`grid` must be a mapping, got {type(m).__name__}", field="grid")
        known = {f.name for f in fields(cls)} | {"size"}
        unknown = sorted(str(k) for k in m if k not in known)
        if unknown:
            raise InvalidParameterError(f"unknown grid key(s): {', '.join(unknown)}; known: "
                                        f"{', '.join(sorted(known))}", field=f"grid.{unknown[0]}")
        kw = dict(m)
        if "size" in kw:
            if "size_x" in kw or "size_y" in kw:
                raise InvalidParameterError("give either `size` or `size_x`/`size_y`", field="grid.size")
            size = kw.pop("size")
            if _is_number(size):
                sx = sy = size
            else:
                try:
                    sx, sy = size
                except (TypeError, ValueError) as exc:
                    raise InvalidParameterError(f"`grid.size` must be [x, y] in metres, got {size!r}",
                                                field="grid.size") from exc
            for v in (sx, sy):
                if not (_is_number(v) and math.isfinite(v) and v > 0):
                    raise InvalidParameterError(f"`grid.size` must be two finite numbers > 0 [m], got {size!r}",
                                                field="grid.size")
            kw["size_x"], kw["size_y"] = float(sx), float(sy)
        n = kw.get("yaw_bins")
        if isinstance(n, float) and n.is_integer():
            kw["yaw_bins"] = int(n)
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """All fields as a plain dict (JSON-serialisable)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class LayerResult:
    """Grid metadata and layers of one scan.

    Attributes
    ----------
    grid : dict
        ``{"frame": str, "resolution": float [m], "origin": [x, y] [m] (outer corner of cell
        (0, 0)), "shape": [rows, cols], "yaw_bins": int}``.
    layers : dict of str to ndarray
        :data:`LAYER_NAMES_BASE` (each (rows, cols)), then per mode ``feasible/<m>``
        (yaw_bins, rows, cols) uint8 and ``cost/<m>`` (rows, cols) float32.
    """

    grid: dict[str, Any]
    layers: dict[str, NDArray[Any]]
    terms: dict[str, NDArray[Any]] = field(default_factory=dict, repr=False)
    """In-cell terms of ``step`` (rows, cols) float32: ``relief`` (b) and ``rise`` (c) [m], NaN where
    unknown. Not layers: a terrain map (:mod:`sre.mapping`) keeps them to recompute ``step``."""


# --------------------------------------------------------------------------- grid geometry

def grid_metadata(spec: GridSpec, center_xy: ArrayLike, frame: str = "world") -> dict[str, Any]:
    """The grid dict for a spec centred on ``center_xy`` (snapped to the resolution).

    Parameters
    ----------
    spec : GridSpec
    center_xy : (2,) array_like of float
        Robot position (x, y) in ``frame`` [m].
    frame : str
        Name of the world frame.

    Returns
    -------
    dict
        ``frame``, ``resolution``, ``origin`` ([x, y] of cell (0, 0)'s outer corner), ``shape``
        ([rows, cols]) and ``yaw_bins``.
    """
    c = np.asarray(center_xy, dtype=np.float64)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise InvalidInputError(f"`center_xy` must be 2 finite numbers [m], got {center_xy!r}", field="center_xy")
    if not isinstance(frame, str) or not frame:
        raise InvalidInputError(f"`frame` must be a non-empty string, got {frame!r}", field="frame")
    r = spec.resolution
    rows, cols = spec.shape
    snapped = np.floor(c / r + 0.5)                     # centre in whole cells
    origin = (snapped - np.array([cols, rows]) / 2.0) * r
    origin = [round(float(v), 12) + 0.0 for v in origin]
    return {"frame": frame, "resolution": float(r), "origin": origin, "shape": [rows, cols],
            "yaw_bins": spec.yaw_bins}


def world_to_cell(grid: Mapping[str, Any], xy: ArrayLike) -> NDArray[np.int64]:
    """Cell (row, col) of world points; (-1, -1) for points outside the grid.

    Parameters
    ----------
    grid : dict
        Grid metadata (``origin``, ``resolution``, ``shape``).
    xy : (P, 2) array_like of float
        Points (x, y) in the grid's frame [m].

    Returns
    -------
    (P, 2) ndarray of int64
        ``[i, j]`` with ``i = floor((y - origin_y) / r)``, ``j = floor((x - origin_x) / r)``.
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    ij = _cells_of(p, grid["origin"], float(grid["resolution"]), tuple(grid["shape"]))
    return ij


def cell_to_world(grid: Mapping[str, Any], ij: ArrayLike) -> NDArray[np.float64]:
    """World (x, y) [m] of the centres of cells ``ij`` ((P, 2) array of row, col).

    >>> cell_to_world({"origin": [-1.0, 2.0], "resolution": 0.5, "shape": [4, 4]}, [[0, 0], [1, 3]])
    array([[-0.75,  2.25],
           [ 0.75,  2.75]])
    """
    a = np.asarray(ij, dtype=np.float64).reshape(-1, 2)
    r = float(grid["resolution"])
    ox, oy = grid["origin"]
    return np.column_stack([ox + (a[:, 1] + 0.5) * r, oy + (a[:, 0] + 0.5) * r])


def yaw_bin_centers(n: int) -> NDArray[np.float64]:
    """Yaw [rad] at the centre of each of ``n`` bins: ``2*pi*k/n`` (bin 0 faces +x).

    >>> np.degrees(yaw_bin_centers(4))
    array([  0.,  90., 180., 270.])
    """
    return 2.0 * np.pi * np.arange(int(n)) / int(n)


def yaw_to_bin(yaw: ArrayLike, n: int) -> NDArray[np.int64]:
    """Index of the yaw bin holding ``yaw`` [rad] (any real angle), of ``n`` bins.

    >>> yaw_to_bin([0.0, 0.19, -0.19, 0.2, np.pi / 2, 3 * np.pi], 16)   # bins are 22.5° wide
    array([0, 0, 0, 1, 4, 8])
    """
    k = np.floor(np.asarray(yaw, dtype=np.float64) * n / (2.0 * np.pi) + 0.5).astype(np.int64)
    return np.mod(k, int(n))


def layer_names(robot: RobotProfile) -> list[str]:
    """All layer names of a result for ``robot``: the base names, then per mode feasible and cost."""
    names = list(LAYER_NAMES_BASE)
    for m in robot.modes:
        names += [f"feasible/{m.name}", f"cost/{m.name}"]
    return names


def _cells_of(xy: NDArray[np.float64], origin: Any, r: float, shape: tuple[int, int]) -> NDArray[np.int64]:
    """(P, 2) row, col of points; (-1, -1) outside."""
    flat = _flat_cells(xy[:, 0], xy[:, 1], origin, r, shape)
    out = np.full((xy.shape[0], 2), -1, dtype=np.int64)
    ok = flat >= 0
    out[ok, 0], out[ok, 1] = np.divmod(flat[ok], shape[1])
    return out


def _flat_cells(x: NDArray[np.float64], y: NDArray[np.float64], origin: Any, r: float,
                shape: tuple[int, int]) -> NDArray[np.int64]:
    """Flat cell index ``i * cols + j`` of points (x, y); -1 outside."""
    rows, cols = shape
    j = np.floor((x - float(origin[0])) / r)
    i = np.floor((y - float(origin[1])) / r)
    inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
    flat = np.where(inside, i * cols + j, -1.0)
    return flat.astype(np.int64)


# --------------------------------------------------------------------------- footprints

MAX_FOOTPRINT_CELLS = 128
"""The farthest a footprint may reach from the base's cell, in cells (e.g. 12.8 m at 0.1 m, 1.28 m at
0.01 m). A kernel of half-width h holds (2h + 1)^2 cells per yaw bin, and its erosion costs that
many rows of runs per grid cell: a body of 6e16 m (a fuzzed request) would allocate without bound."""


def footprint_half_width(mode: Mode, resolution: float, inflation: float = 0.0) -> int:
    """Half-width h [cells] of :func:`footprint_kernels`' kernels; InvalidParameterError past
    :data:`MAX_FOOTPRINT_CELLS`."""
    a, b, _ = mode.semi_axes
    cx, cy, _ = mode.center
    reach = max(a, b) + inflation + math.hypot(cx, cy)                  # [m] from the base
    if not reach / resolution < MAX_FOOTPRINT_CELLS - 1:
        raise InvalidParameterError(
            f"mode {mode.name!r}: its footprint reaches {reach:.4g} m from the base, over {MAX_FOOTPRINT_CELLS} "
            f"cells of {resolution} m; use a coarser `grid.resolution` or a body of a physical size",
            field="robot.modes")
    return int(math.ceil(reach / resolution)) + 1


def check_footprints(robot: RobotProfile, spec: GridSpec) -> None:
    """InvalidParameterError unless every mode's footprint kernel is within :data:`MAX_FOOTPRINT_CELLS`."""
    for m in robot.modes:
        footprint_half_width(m, spec.resolution, spec.footprint_inflation)


@lru_cache(maxsize=64)
def _footprint_kernels_kept(mode: Mode, resolution: float, yaw_bins: int, inflation: float) -> NDArray[np.bool_]:
    """:func:`footprint_kernels`, computed once per mode and grid (read-only: the layers of every scan and map
    update share it; 0.4 ms per mode saved per call)."""
    kern = footprint_kernels(mode, resolution, yaw_bins, inflation)
    kern.setflags(write=False)
    return kern


def footprint_kernels(mode: Mode, resolution: float, yaw_bins: int, inflation: float = 0.0) -> NDArray[np.bool_]:
    """Cells covered by a mode's footprint ellipse, per yaw bin.

    Parameters
    ----------
    mode : Mode
        Semi-axes ``(a, b)`` and centre offset ``(center_x, center_y)`` in the base frame [m].
    resolution : float
        Cell edge [m].
    yaw_bins : int
        Number of bins n; bin k is yaw ``2*pi*k/n``.
    inflation : float
        Added to both semi-axes [m].

    Returns
    -------
    (n, 2h+1, 2h+1) ndarray of bool
        ``K[k, h + di, h + dj]`` is True when the cell ``di`` rows (+y) and ``dj`` columns (+x)
        away from the base's cell is covered at yaw bin k: its centre lies inside the ellipse
        centred at ``R(yaw_k) @ (center_x, center_y)`` with its a-axis along ``yaw_k``. The cell
        nearest to the ellipse centre is always covered.

    Examples
    --------
    >>> walk = Mode("w", (-0.2, -0.05, 0.0), (0.2, 0.05, 1.0))      # 0.4 m long, 0.1 m wide
    >>> k = footprint_kernels(walk, 0.1, 4)
    >>> k.shape, int(k[0].sum())               # h = 3: centre cell at [3, 3]
    ((4, 7, 7), 5)
    >>> bool(k[0][3, 5]), bool(k[0][5, 3]), bool(k[1][5, 3])   # yaw 0 reaches +x; yaw 90° reaches +y
    (True, False, True)
    """
    h = footprint_half_width(mode, resolution, inflation)
    a, b, _ = mode.semi_axes
    cx, cy, _ = mode.center
    a, b = a + inflation, b + inflation
    off = np.arange(-h, h + 1) * resolution
    dy, dx = np.meshgrid(off, off, indexing="ij")                      # (H, W): row offset = y
    yaw = yaw_bin_centers(yaw_bins)[:, None, None]
    c, s = np.cos(yaw), np.sin(yaw)
    px = dx[None] - (cx * c - cy * s)
    py = dy[None] - (cx * s + cy * c)
    qx = px * c + py * s                                               # into the body frame
    qy = -px * s + py * c
    kern = (qx / a) ** 2 + (qy / b) ** 2 <= 1.0 + 1e-9
    empty = ~kern.reshape(yaw_bins, -1).any(axis=1)
    if empty.any():
        nearest = np.argmin((px ** 2 + py ** 2).reshape(yaw_bins, -1), axis=1)
        flat = kern.reshape(yaw_bins, -1)
        flat[np.flatnonzero(empty), nearest[empty]] = True
    return kern


def _erode(ok: NDArray[np.bool_], kernels: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``out[k, i, j]`` = all ``ok`` under ``kernels[k]`` centred at (i, j); outside the grid is not ok.

    Each kernel row is cut into runs of consecutive covered cells (an ellipse has one per row);
    a run is free when the prefix sums of the not-ok mask along the row do not change over it,
    so every test is an exact integer difference (one numba pass; :func:`_erode_fft` is the
    reference, equal on every input).
    """
    n, hh, _ = kernels.shape
    h = hh // 2
    rows, cols = ok.shape
    n_uniq, inverse, start, run_di, run_lo, run_hi = _kernel_runs(np.ascontiguousarray(kernels, dtype=np.bool_).tobytes(),
                                                                  kernels.shape)
    bad = np.pad(~ok, h, constant_values=True)
    cs = np.zeros((bad.shape[0], bad.shape[1] + 1), dtype=np.int32)
    np.cumsum(bad, axis=1, dtype=np.int32, out=cs[:, 1:])
    free = np.empty((n_uniq, rows, cols), dtype=np.bool_)
    _run_eroder(cs, start, run_di, run_lo, run_hi, free)
    return free[inverse]


@lru_cache(maxsize=64)
def _kernel_runs(kernel_bytes: bytes, shape: tuple[int, int, int]) -> tuple[int, NDArray[np.intp], NDArray[np.int64],
                                                                             NDArray[np.int64], NDArray[np.int64],
                                                                             NDArray[np.int64]]:
    """The distinct kernels of a (n, 2h+1, 2h+1) stack as runs: (count, kernel of each yaw bin, run offsets per
    kernel, and per run its row and first / last column in the kernel)."""
    n, hh, _ = shape
    h = hh // 2
    kernels = np.frombuffer(kernel_bytes, dtype=np.bool_).reshape(shape)
    uniq, inverse = np.unique(kernels.reshape(n, -1), axis=0, return_inverse=True)
    uniq = uniq.reshape(-1, hh, hh)
    start, run_di, run_lo, run_hi = [0], [], [], []
    for k in uniq:
        # Runs by row, the centre row first and then outwards.
        for di in sorted(range(hh), key=lambda d: abs(d - h)):
            row = np.flatnonzero(k[di])
            if row.size:
                cut = np.flatnonzero(np.diff(row) > 1)
                for lo, hi in zip(np.r_[row[0], row[cut + 1]], np.r_[row[cut], row[-1]]):
                    run_di.append(di)
                    run_lo.append(lo)
                    run_hi.append(hi)
        start.append(len(run_di))
    as_i64 = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
    return uniq.shape[0], inverse.reshape(-1), as_i64(start), as_i64(run_di), as_i64(run_lo), as_i64(run_hi)


def _erode_runs_py(cs, start, run_di, run_lo, run_hi, out):  # pragma: no cover - compiled by numba
    """``out[k, i, j]``: no not-ok cell under the runs ``start[k]:start[k + 1]`` of kernel k at (i, j).

    Run by run over whole rows (contiguous, vectorised inner loop), not cell by cell.
    """
    nk, rows, cols = out.shape
    for k in range(nk):
        for i in range(rows):
            o = out[k, i]
            o[:] = True
            for q in range(start[k], start[k + 1]):
                c = cs[i + run_di[q]]
                ca = c[run_lo[q]:]           # slices: the inner loop's indices are then >= 0 and need
                cb = c[run_hi[q] + 1:]       # no negative-index wraparound, which stops vectorisation
                for j in range(cols):
                    o[j] = o[j] & (cb[j] == ca[j])


_run_eroder = kernel(cache=True, nogil=True)(_erode_runs_py)


def _erode_fft(ok: NDArray[np.bool_], kernels: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The reference of :func:`_erode`: the same result by FFT correlation.

    A correlation of the not-ok mask with each distinct kernel (yaw and yaw + 180° often
    rasterise alike), by FFT in single precision for all of them at once: the counts are
    small integers, so thresholding at 0.5 is exact.
    """
    from scipy.signal import fftconvolve    # the reference only: scipy.signal takes ~0.5 s to import

    n, hh, _ = kernels.shape
    h = hh // 2
    rows, cols = ok.shape
    uniq, inverse = np.unique(kernels.reshape(n, -1), axis=0, return_inverse=True)
    uniq = uniq.reshape(-1, hh, hh)
    bad = np.pad((~ok).astype(np.float32), h, constant_values=1.0)
    # Rounding error of an FFT convolution is about eps * log2(N) * |bad|_2 * |kernel|_2; keep it << 0.5.
    err = 1.2e-7 * math.log2(bad.size + 1) * math.sqrt(float(bad.sum()) * float(uniq.sum(axis=1).max()))
    dtype = np.float32 if err < 0.02 else np.float64
    bad = bad.astype(dtype, copy=False)
    flipped = np.ascontiguousarray(uniq[:, ::-1, ::-1], dtype=dtype)      # correlation = flipped convolution
    per = max(1, _FFT_CHUNK_ELEMENTS // bad.size)
    free = np.empty((uniq.shape[0], rows, cols), dtype=np.bool_)
    for start in range(0, uniq.shape[0], per):
        count = fftconvolve(bad[None], flipped[start:start + per], mode="valid", axes=(1, 2))
        free[start:start + per] = count < 0.5
    return free[inverse.reshape(-1)]


# --------------------------------------------------------------------------- face sampling

def _sample_cells_py(vertices, faces, area, spacing, ox, oy, r, rows, cols, z0, band, order, keys, kept, fill,
                     o_cell, o_x, o_y, o_z, o_top, o_face, o_w):  # pragma: no cover - compiled by numba
    """Sample faces into grid cells (see :func:`_sample_cells`); compiled lazily by numba.

    Pass 1 (``fill`` False) visits faces in index order, stores each face's subdivision key
    (0: one sample at its centroid; k >= 1: k*k sub-triangles) in ``keys`` and its number of
    kept samples in ``kept``, and returns their total; given output rows (``o_cell`` not empty)
    it also writes the kept samples there, in that order, as far as the rows go. Pass 2 (``fill``
    True) visits the faces in ``order`` and writes the kept samples. A sample is kept when it lies
    in the grid and, if ``z0`` is not empty, within ``band`` of ``z0`` of its cell. ``area``
    empty: computed from the vertices.
    """
    nf = faces.shape[0]
    x_lo, x_hi = ox - r, ox + (cols + 1) * r       # a face whose bounding box misses the grid by a
    y_lo, y_hi = oy - r, oy + (rows + 1) * r       # cell or more keeps no sample (not even by rounding)
    lim = spacing * spacing * (1.0 + 1e-9)
    third = 1.0 / 3.0
    two_thirds = 2.0 / 3.0
    use_band = z0.shape[0] > 0
    want_xy = o_x.shape[0] > 0
    rows_out = o_cell.shape[0]           # the samples are written while they fit (pass 1: as far as the rows go)
    write = fill or rows_out > 0
    # A face whose box lies inside the grid by this margin keeps all its samples (each lies in the
    # face, up to rounding; without a band), so pass 1 need not place them one by one to count them.
    margin = 1e-6 * r
    in_x_lo, in_x_hi = ox + margin, ox + cols * r - margin
    in_y_lo, in_y_hi = oy + margin, oy + rows * r - margin
    n = 0
    total = 0
    for t in range(nf):
        f = order[t] if fill else t
        if fill and kept[f] == 0:
            continue
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        inside = False
        if not fill:
            bx0, bx1, bx2 = vertices[i0, 0], vertices[i1, 0], vertices[i2, 0]
            by0, by1, by2 = vertices[i0, 1], vertices[i1, 1], vertices[i2, 1]
            if (max(max(bx0, bx1), bx2) < x_lo or min(min(bx0, bx1), bx2) > x_hi
                    or max(max(by0, by1), by2) < y_lo or min(min(by0, by1), by2) > y_hi):
                keys[f] = 0
                kept[f] = 0
                continue
            inside = (not write and not use_band
                      and min(min(bx0, bx1), bx2) >= in_x_lo and max(max(bx0, bx1), bx2) <= in_x_hi
                      and min(min(by0, by1), by2) >= in_y_lo and max(max(by0, by1), by2) <= in_y_hi)
        ax, ay, az = vertices[i0, 0], vertices[i0, 1], vertices[i0, 2]
        e0x, e0y, e0z = vertices[i1, 0] - ax, vertices[i1, 1] - ay, vertices[i1, 2] - az
        e1x, e1y, e1z = vertices[i2, 0] - ax, vertices[i2, 1] - ay, vertices[i2, 2] - az
        if area.shape[0] > 0:
            ar = area[f]
        else:
            cx = e0y * e1z - e0z * e1y
            cy = e0z * e1x - e0x * e1z
            cz = e0x * e1y - e0y * e1x
            ar = 0.5 * math.sqrt(cx * cx + cy * cy + cz * cz)
        ar = max(ar, 1e-12)
        if fill:
            kk = int(keys[f])
        else:
            e2x, e2y, e2z = e1x - e0x, e1y - e0y, e1z - e0z
            l2 = max(max(e0x * e0x + e0y * e0y + e0z * e0z, e1x * e1x + e1y * e1y + e1z * e1z),
                     e2x * e2x + e2y * e2y + e2z * e2z)
            kk = 0
            if l2 > lim:
                kk = int(min(np.ceil(math.sqrt(l2) / spacing - 1e-9), float(_MAX_SUBDIVISION)))
            keys[f] = kk
        mcx = ax + (e0x + e1x) * third
        mcy = ay + (e0y + e1y) * third
        mcz = az + (e0z + e1z) * third
        zmax = az + max(max(e0z, e1z), 0.0)
        zmin = az + min(min(e0z, e1z), 0.0)
        ku = 0                                  # a sliver: ku x kt strips of a collapsed square (see below)
        if kk >= 1:
            ku, kt, px0, py0, pz0, qx0, qy0, qz0, xx0, xy0, xz0 = _sliver_grid(
                ax, ay, az, e0x, e0y, e0z, e1x, e1y, e1z, spacing, kk)
        if ku > 0:
            if inside:                          # pass 1, inside the grid: all ku (kt + 1) samples are kept
                n = ku * (kt + 1)
            else:
                n = _sample_sliver(ku, kt, px0, py0, pz0, qx0, qy0, qz0, xx0, xy0, xz0, ar, ox, oy, r, rows,
                                   cols, z0, band, use_band, write, want_xy, total, f, o_cell, o_x, o_y, o_z, o_top,
                                   o_face, o_w)
            if not fill:
                kept[f] = n
            total += n
            continue
        nsub = 1 if kk == 0 else kk * kk
        if inside:                              # pass 1 of a face inside the grid: every sample is kept
            kept[f] = nsub
            total += nsub
            continue
        fk = float(max(kk, 1))
        wgt = ar / float(max(kk, 1) * max(kk, 1))
        rise_up = (zmax - mcz) / fk
        rise_dn = (mcz - zmin) / fk
        n = 0
        ii = 0                                  # sub-triangle (ii, jj): upright ones (ii + jj <= k - 1,
        jj = 0                                  # ii-major), then the point-reflected (ii + jj <= k - 2)
        down = False
        for _s in range(nsub):
            if kk == 0:
                px, py, pz, top = mcx, mcy, mcz, zmax
            else:
                if down:
                    u = (ii + two_thirds) / fk
                    w = (jj + two_thirds) / fk
                    rise = rise_dn
                else:
                    u = (ii + third) / fk
                    w = (jj + third) / fk
                    rise = rise_up
                px = ax + u * e0x + w * e1x
                py = ay + u * e0y + w * e1y
                pz = az + u * e0z + w * e1z
                top = pz + rise
                jj += 1
                if jj > kk - 1 - ii - (1 if down else 0):
                    jj = 0
                    ii += 1
                    if not down and ii == kk:
                        down = True
                        ii = 0
            jx = np.floor((px - ox) / r)
            iy = np.floor((py - oy) / r)
            if not (iy >= 0 and iy < rows and jx >= 0 and jx < cols):
                continue
            cell = int(iy * cols + jx)
            if use_band and not (abs(pz - z0[cell]) <= band):
                continue
            if write and total + n < rows_out:
                o_cell[total + n] = cell
                o_z[total + n] = pz
                o_face[total + n] = f
                o_w[total + n] = wgt
                if want_xy:
                    o_x[total + n] = px
                    o_y[total + n] = py
                    o_top[total + n] = top
            n += 1
        if not fill:
            kept[f] = n
        total += n
    return total


def _sliver_grid_py(ax, ay, az, e0x, e0y, e0z, e1x, e1y, e1z, spacing, kk):  # pragma: no cover - numba
    """A sliver's collapsed-square grid: (ku, kt, P, Q, X) or ku = 0 for a face cut into kk * kk sub-triangles.

    P -> Q is the face's shortest edge, X the opposite vertex; the face is
    ``(1 - t) ((1 - u) P + u Q) + t X`` over the unit square, with ``ku = ceil(|PQ| / spacing)``
    columns in u and ``kt = ceil(max(|PX|, |QX|) / spacing)`` steps in t, so that no sample is
    farther than ``spacing`` from the next. Used when ``2 ku kt <= kk * kk`` (a long thin face:
    a lidar ring gap), at most half the sub-triangles of the regular subdivision.
    """
    bx, by, bz = ax + e0x, ay + e0y, az + e0z
    cx, cy, cz = ax + e1x, ay + e1y, az + e1z
    l_ab = e0x * e0x + e0y * e0y + e0z * e0z
    l_ac = e1x * e1x + e1y * e1y + e1z * e1z
    l_bc = (cx - bx) ** 2 + (cy - by) ** 2 + (cz - bz) ** 2
    if l_ab <= l_ac and l_ab <= l_bc:
        p, q, x, lq, lo = (ax, ay, az), (bx, by, bz), (cx, cy, cz), l_ab, max(l_ac, l_bc)
    elif l_ac <= l_bc:
        p, q, x, lq, lo = (ax, ay, az), (cx, cy, cz), (bx, by, bz), l_ac, max(l_ab, l_bc)
    else:
        p, q, x, lq, lo = (bx, by, bz), (cx, cy, cz), (ax, ay, az), l_bc, max(l_ab, l_ac)
    ku = max(1, int(min(np.ceil(math.sqrt(lq) / spacing - 1e-9), float(_MAX_SUBDIVISION))))
    kt = max(1, int(min(np.ceil(math.sqrt(lo) / spacing - 1e-9), float(_MAX_SUBDIVISION))))
    if 2 * ku * kt > kk * kk:
        ku = 0
    return ku, kt, p[0], p[1], p[2], q[0], q[1], q[2], x[0], x[1], x[2]


def _sample_sliver_py(ku, kt, px0, py0, pz0, qx0, qy0, qz0, xx0, xy0, xz0, ar, ox, oy, r, rows, cols, z0, band,
                      use_band, write, want_xy, total, f, o_cell, o_x, o_y, o_z, o_top, o_face,
                      o_w):  # pragma: no cover - compiled by numba
    """Samples of a sliver (:func:`_sliver_grid_py`): column a (u in [a, a + 1] / ku, at its middle) times the
    ``kt + 1`` rows ``t_b = b / kt`` (both ends included, so that the face's short edge and its apex, the
    returns of a ring, are sampled). Sample (a, b) carries the exact area of its cell, u in column a and t
    within half a step of t_b: ``2 * ar * integral of (1 - t) dt / ku``; top = the cell's highest corner.
    Returns the number kept (and writes them from row ``total`` when ``write``, as far as the rows go)."""
    n = 0
    half = 0.5 / kt
    for a in range(ku):
        u0 = a / ku
        u1 = (a + 1) / ku
        uc = 0.5 * (u0 + u1)
        for b in range(kt + 1):
            tc = b / kt
            t0 = max(tc - half, 0.0)
            t1 = min(tc + half, 1.0)
            px = (1.0 - tc) * ((1.0 - uc) * px0 + uc * qx0) + tc * xx0
            py = (1.0 - tc) * ((1.0 - uc) * py0 + uc * qy0) + tc * xy0
            jx = np.floor((px - ox) / r)
            iy = np.floor((py - oy) / r)
            if not (iy >= 0 and iy < rows and jx >= 0 and jx < cols):
                continue
            pz = (1.0 - tc) * ((1.0 - uc) * pz0 + uc * qz0) + tc * xz0
            cell = int(iy * cols + jx)
            if use_band and not (abs(pz - z0[cell]) <= band):
                continue
            if write and total + n < o_cell.shape[0]:
                top = max(max((1.0 - t0) * ((1.0 - u0) * pz0 + u0 * qz0) + t0 * xz0,
                              (1.0 - t0) * ((1.0 - u1) * pz0 + u1 * qz0) + t0 * xz0),
                          max((1.0 - t1) * ((1.0 - u0) * pz0 + u0 * qz0) + t1 * xz0,
                              (1.0 - t1) * ((1.0 - u1) * pz0 + u1 * qz0) + t1 * xz0))
                o_cell[total + n] = cell
                o_z[total + n] = pz
                o_face[total + n] = f
                o_w[total + n] = 2.0 * ar * ((t1 - t0) - 0.5 * (t1 * t1 - t0 * t0)) / ku
                if want_xy:
                    o_x[total + n] = px
                    o_y[total + n] = py
                    o_top[total + n] = top
            n += 1
    return n


def _copy_samples_py(order, kept, first, t_cell, t_x, t_y, t_z, t_top, t_face, t_w, o_cell, o_x, o_y, o_z, o_top,
                     o_face, o_w):  # pragma: no cover - compiled by numba
    """The samples pass 1 wrote face by face in index order (face f's from row ``first[f]``), copied in
    the order of ``order`` (pass 2 without placing them again; ``o_x`` empty: no x, y, top)."""
    want_xy = o_x.shape[0] > 0
    pos = 0
    for q in range(order.shape[0]):
        f = order[q]
        k = kept[f]
        s = first[f]
        for j in range(k):
            o_cell[pos + j] = t_cell[s + j]
            o_z[pos + j] = t_z[s + j]
            o_face[pos + j] = t_face[s + j]
            o_w[pos + j] = t_w[s + j]
        if want_xy:
            for j in range(k):
                o_x[pos + j] = t_x[s + j]
                o_y[pos + j] = t_y[s + j]
                o_top[pos + j] = t_top[s + j]
        pos += k


_sliver_grid = kernel(cache=True, nogil=True)(_sliver_grid_py)
_sample_sliver = kernel(cache=True, nogil=True)(_sample_sliver_py)
_sampler = kernel(cache=True, nogil=True)(_sample_cells_py)
_copy_samples = kernel(cache=True, nogil=True)(_copy_samples_py)


def _sample_rows(n_faces: int) -> int:
    """Rows for the samples that pass 1 writes (3 a face, plus 1024); a mesh that keeps more samples than
    this has them placed again in pass 2 (the same samples)."""
    return 3 * n_faces + 1024


@dataclass(frozen=True, slots=True)
class _Samples:
    """The kept samples of a mesh's faces, in the order faces are visited (see :func:`_sample_cells`):
    ``cell`` (S,) flat cell index; ``x, y, z`` (S,) the centroid of a sub-triangle [m]; ``top`` (S,)
    the height of its highest corner [m]; ``face`` (S,) index of its face; ``weight`` (S,) = face
    area * area fraction [m^2]. ``x``, ``y`` and ``top`` are empty unless asked for."""

    cell: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    z: NDArray[np.float64]
    top: NDArray[np.float64]
    face: NDArray[np.int64]
    weight: NDArray[np.float64]


def _sample_cells(vertices: NDArray[np.float64], faces: NDArray[np.int64], spacing: float, origin: Any,
                  r: float, shape: tuple[int, int], area: NDArray[np.float64] | None = None,
                  z0: NDArray[np.float64] | None = None, band: float = 0.0, with_xy: bool = True) -> _Samples:
    """Sample every face at ``spacing`` and keep the samples that fall in the grid.

    A face whose longest edge is <= spacing is one sample at its centroid, with ``top`` its
    highest corner; a longer one is cut into ``k**2`` equal sub-triangles (``k = ceil(longest /
    spacing)``, at most ``_MAX_SUBDIVISION``), each a sample at its centroid carrying
    ``area / k**2``, with ``top`` its own highest corner, or, when that is a sliver, into the
    cells of :func:`_sliver_grid_py` (each carrying its own area). Samples come face by face: the
    one-sample faces in index order, then the subdivided ones by increasing ``k`` (in index
    order within a ``k``), the sub-triangles of a face upright first. ``area`` (F,) [m^2] is
    computed from the vertices when not given; weights are floored at 1e-12 m^2 so that
    degenerate faces still count. With ``z0`` (per cell), only samples within ``band`` of their
    cell's ``z0`` are kept. ``with_xy=False`` leaves ``x``, ``y`` and ``top`` empty.
    """
    rows, cols = shape
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    a = np.empty(0) if area is None else np.ascontiguousarray(area, dtype=np.float64)
    zz = np.empty(0) if z0 is None else np.ascontiguousarray(z0, dtype=np.float64)
    args = (v, f, a, float(spacing), float(origin[0]), float(origin[1]), float(r), int(rows), int(cols), zz,
            float(band))
    nf = f.shape[0]
    keys = np.zeros(nf, dtype=np.uint16)
    kept = np.zeros(nf, dtype=np.int32)                       # samples kept per face
    e_i, e_f = np.empty(0, dtype=np.int64), np.empty(0)
    # With a band, pass 1 places every sample anyway: it also writes the kept ones, face by face in index
    # order, while they fit, and pass 2 copies them in the faces' order instead of placing them again.
    # Without a band, pass 1 counts the faces inside the grid without placing their samples, so pass 2
    # places them (writing in pass 1 as well was slower there).
    n_rows = _sample_rows(nf) if z0 is not None else 0
    t_cell, t_face = np.empty(n_rows, dtype=np.int64), np.empty(n_rows, dtype=np.int64)
    t_z, t_w = np.empty(n_rows), np.empty(n_rows)
    t_x, t_y, t_top = (np.empty(n_rows), np.empty(n_rows), np.empty(n_rows)) if with_xy else (e_f, e_f, e_f)
    n = _sampler(*args, e_i, keys, kept, False, t_cell, t_x, t_y, t_z, t_top, t_face, t_w)
    order = np.argsort(keys, kind="stable")
    cell, face = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    z, weight = np.empty(n), np.empty(n)
    x, y, top = (np.empty(n), np.empty(n), np.empty(n)) if with_xy else (e_f, e_f, e_f)
    if n <= n_rows:
        first = np.zeros(nf, dtype=np.int64)
        np.cumsum(kept[:-1], dtype=np.int64, out=first[1:])
        _copy_samples(order, kept, first, t_cell, t_x, t_y, t_z, t_top, t_face, t_w, cell, x, y, z, top, face, weight)
    else:
        _sampler(*args, order, keys, kept, True, cell, x, y, z, top, face, weight)
    return _Samples(cell, x, y, z, top, face, weight)


# --------------------------------------------------------------------------- input

@dataclass(frozen=True, slots=True)
class _Surface:
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    normal: NDArray[np.float64]
    slope: NDArray[np.float64]
    area: NDArray[np.float64]
    c_vertices: NDArray[np.float64]
    c_faces: NDArray[np.int64]
    rough: NDArray[np.float64]
    rough_paper: NDArray[np.float64]
    cloud: NDArray[np.float64]


def _attr(obj: Any, path: str) -> Any:
    cur = obj
    for part in path.split("."):
        if not hasattr(cur, part):
            raise InvalidInputError(f"`surface` has no attribute `{path}`", field=f"surface.{path}")
        cur = getattr(cur, part)
    return cur


def _points(obj: Any, path: str) -> NDArray[np.float64]:
    a = np.asarray(_attr(obj, path), dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 3))
    if a.ndim != 2 or a.shape[1] != 3:
        raise InvalidInputError(f"`surface.{path}` must have shape (N, 3), got {a.shape}", field=f"surface.{path}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"`surface.{path}` must be finite", field=f"surface.{path}")
    return a


def _faces(obj: Any, path: str, n_vertices: int) -> NDArray[np.int64]:
    f = np.asarray(_attr(obj, path))
    if f.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise InvalidInputError(f"`surface.{path}` must be an (F, 3) integer array, got {f.shape} {f.dtype}",
                                field=f"surface.{path}")
    if f.min() < 0 or f.max() >= n_vertices:
        raise InvalidInputError(f"`surface.{path}` indexes vertices outside 0..{n_vertices - 1}",
                                field=f"surface.{path}")
    return f.astype(np.int64, copy=False)


def _per_face(obj: Any, path: str, n: int, width: int | None = None) -> NDArray[np.float64]:
    a = np.asarray(_attr(obj, path), dtype=np.float64)
    want = (n,) if width is None else (n, width)
    if a.size == 0 and n == 0:
        return np.zeros(want)
    if a.shape != want:
        raise InvalidInputError(f"`surface.{path}` must have shape {want}, got {a.shape}", field=f"surface.{path}")
    return a


def _read_surface(surface: Any, centroid_mesh: bool = True) -> _Surface:
    v = _points(surface, "mesh.vertices")
    f = _faces(surface, "mesh.faces", v.shape[0])
    nf = f.shape[0]
    normal = _per_face(surface, "face_normal", nf, 3)
    slope = _per_face(surface, "face_slope_deg", nf)
    area = _per_face(surface, "face_area_m2", nf)
    if centroid_mesh:
        cv = _points(surface, "centroid_mesh.vertices")
        cf = _faces(surface, "centroid_mesh.faces", cv.shape[0])
        rough = _per_face(surface, "face_roughness", cf.shape[0])
        rough_p = _per_face(surface, "face_roughness_paper", cf.shape[0])
    else:
        cv, cf, rough, rough_p = np.empty((0, 3)), np.empty((0, 3), dtype=np.int64), np.empty(0), np.empty(0)
    cloud = _points(surface, "cloud_world")
    for name, arr in (("face_normal", normal), ("face_slope_deg", slope), ("face_area_m2", area)):
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"`surface.{name}` must be finite", field=f"surface.{name}")
    return _Surface(v, f, normal, slope, area, cv, cf, rough, rough_p, cloud)


# --------------------------------------------------------------------------- layers

def compute_layers(surface: Any, robot: RobotProfile, spec: GridSpec, center_xy: tuple[float, float],
                   frame: str = "world") -> LayerResult:
    """Rasterise an analysed scan into the layers of the module docstring.

    Parameters
    ----------
    surface : object
        Has ``mesh.vertices`` (V, 3) [m, world], ``mesh.faces`` (F, 3) int, ``face_normal``
        (F, 3) unit normals towards the sensor, ``face_slope_deg`` (F,) [deg, 0..180],
        ``face_area_m2`` (F,), ``centroid_mesh.vertices`` (C, 3) and ``.faces`` (G, 3),
        ``face_roughness`` and ``face_roughness_paper`` (G,), and ``cloud_world`` (K, 3) [m, world].
        (:class:`sre.pipeline.Analysis` has them.)
    robot : RobotProfile
        Modes with their extents, limits and cost weights.
    spec : GridSpec
        Grid geometry and thresholds (a mapping is accepted, see :meth:`GridSpec.from_mapping`).
    center_xy : (2,) tuple of float
        Robot position (x, y) in the world frame [m]; the grid is centred on it, snapped.
    frame : str
        Name of the world frame, copied into the metadata.

    Returns
    -------
    LayerResult
        ``grid`` metadata and ``layers`` (see :func:`layer_names`).

    Raises
    ------
    InvalidInputError
        If ``surface`` lacks an attribute or an array has the wrong shape or is not finite,
        or ``center_xy`` / ``frame`` are malformed.
    InvalidParameterError
        If ``spec`` or ``robot`` are invalid.
    """
    spec = GridSpec.from_mapping(spec)
    robot = RobotProfile.from_any(robot)
    s = _read_surface(surface)
    staged = prepare_layers(s, robot, spec, center_xy, frame)
    return staged.finish(s.c_vertices, s.c_faces, s.rough, s.rough_paper)


_NOT_SAMPLED = object()


@dataclass
class StagedLayers:
    """The layers that need only the surface mesh (:func:`prepare_layers`); :meth:`finish` adds roughness.

    ``compute_layers`` is ``prepare_layers(...).finish(...)``; the pipeline runs the first
    half while the centroid mesh (SPEC §4) is still being built on another thread.
    """

    spec: GridSpec
    robot: RobotProfile
    grid: dict[str, Any]
    known: NDArray[np.bool_]          # (ncell,)
    z0: NDArray[np.float64]           # (ncell,) lowest support sample [m], +inf where none
    base: dict[str, NDArray[Any]]     # every base layer but roughness, (rows, cols)
    terms: dict[str, NDArray[Any]] = field(default_factory=dict)   # relief, rise (LayerResult.terms)

    def sample_centroid_mesh(self, c_vertices: NDArray[np.float64], c_faces: NDArray[np.int64]) -> Any:
        """The centroid mesh's (C, 3) / (G, 3) samples in the cells (within the support band), or
        None without a face: the part of :meth:`finish` that needs no roughness value."""
        return _sample_centroid_mesh(self.spec, self.grid["origin"], self.z0, c_vertices, c_faces)

    def finish(self, c_vertices: NDArray[np.float64], c_faces: NDArray[np.int64], rough: NDArray[np.float64],
               rough_paper: NDArray[np.float64], samples: Any = _NOT_SAMPLED, modes: bool = True,
               implementation: str = "fast") -> LayerResult:
        """Add the roughness layers from the centroid mesh (C, 3) / (G, 3) and its per-face values (G,).

        ``samples``: :meth:`sample_centroid_mesh` of the same mesh, when already taken. ``modes``
        False: the layers that need no mode only (:data:`SURFACE_LAYER_NAMES`), no feasibility or cost.
        ``implementation``: :func:`mode_layers`'.
        """
        spec, robot = self.spec, self.robot
        rows, cols = spec.shape
        ncell = rows * cols
        known = self.known
        wmean = _weighted_cell_mean(ncell)
        roughness = np.full(ncell, np.nan)
        roughness_p = np.full(ncell, np.nan)
        cs = self.sample_centroid_mesh(c_vertices, c_faces) if samples is _NOT_SAMPLED else samples
        if cs is not None:
            cc, cw, g = cs.cell, cs.weight, cs.face
            cwsum = np.bincount(cc, cw, minlength=ncell)
            has = known & (cwsum > 0)
            roughness = wmean(np.take(rough, g), cc, cw, cwsum, has)
            roughness_p = wmean(np.take(rough_paper, g), cc, cw, cwsum, has)
        base = {name: a.astype(np.float32) for name, a in self.base.items()}
        base["roughness"] = roughness.reshape(rows, cols).astype(np.float32)
        base["roughness_paper"] = roughness_p.reshape(rows, cols).astype(np.float32)
        layers = mode_layers(base, robot, spec, implementation) if modes else surface_layers(base)
        return LayerResult(grid=self.grid, layers=layers, terms=dict(self.terms))


def mode_layers(base: Mapping[str, NDArray[Any]], robot: RobotProfile, spec: GridSpec,
                implementation: str = "fast") -> dict[str, NDArray[Any]]:
    """Every layer from the base layers, by the definitions of the module docstring.

    Parameters
    ----------
    base : mapping of str to (rows, cols) ndarray
        ``elevation``, ``slope_deg``, ``slope_max_deg``, ``roughness``, ``roughness_paper``,
        ``step`` and ``clearance`` (float32, NaN = unknown). A cell is known where
        ``elevation`` is finite.
    robot : RobotProfile
    spec : GridSpec
        Resolution, yaw bins, footprint inflation and clearance margin.
    implementation : {'fast', 'reference'}
        'fast': each mode's admissibility and cost, and the cheapest mode, in numba passes over the
        cells (float32 arithmetic as numpy does it: the same bytes; float32 base layers only, else
        as 'reference'); 'reference': numpy, term by term.

    Returns
    -------
    dict of str to ndarray
        :data:`LAYER_NAMES_BASE` in that order (``known`` and ``mode`` uint8, the rest float32),
        then ``feasible/<m>`` (yaw_bins, rows, cols) uint8 and ``cost/<m>`` (rows, cols) float32
        per mode, in the robot's order.
    """
    if implementation not in ("fast", "reference"):
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")
    known2 = np.isfinite(base["elevation"])
    fast = implementation == "fast" and all(np.asarray(base[n]).dtype == np.float32 for n in _COST_INPUTS)
    per_mode: dict[str, NDArray[Any]] = {}
    costs = []
    for m in robot.modes:
        feasible, cost = (_mode_layers_fast if fast else _mode_layers)(m, base, known2, spec)
        per_mode[f"feasible/{m.name}"] = feasible.view(np.uint8) if fast else feasible.astype(np.uint8)
        per_mode[f"cost/{m.name}"] = cost.astype(np.float32)
        costs.append(cost)
    if fast:
        cost_min, mode_layer = _cheapest(np.stack(costs).reshape(len(costs), -1), known2.reshape(-1), UNKNOWN_MODE)
        cost_min, mode_layer = cost_min.reshape(known2.shape), mode_layer.reshape(known2.shape)
    else:
        stack = np.stack(costs)
        best = np.argmin(np.where(np.isnan(stack), np.inf, stack), axis=0)
        cost_min = np.take_along_axis(stack, best[None], axis=0)[0]
        mode_layer = np.where(known2 & (cost_min < 1.0), best, UNKNOWN_MODE).astype(np.uint8)

    layers = surface_layers(base)
    layers["cost"] = cost_min.astype(np.float32)
    layers["mode"] = mode_layer
    layers = {name: layers[name] for name in LAYER_NAMES_BASE}
    layers.update(per_mode)
    return layers


def surface_layers(base: Mapping[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
    """The layers of :data:`SURFACE_LAYER_NAMES` from the base layers (float32; ``known`` uint8, where
    ``elevation`` is finite): what every result has before the modes' layers."""
    layers: dict[str, NDArray[Any]] = {name: np.asarray(base[name], dtype=np.float32) for name in _BASE_FLOAT_LAYERS}
    layers["known"] = np.isfinite(base["elevation"]).astype(np.uint8)
    return layers


def step_layer(elevation: NDArray[np.floating], relief: NDArray[np.floating],
               rise: NDArray[np.floating]) -> NDArray[np.float64]:
    """``step`` [m] (rows, cols): the largest of the elevation difference to each known
    8-neighbour, the cell's ``relief`` and its terrain ``rise`` (module docstring, (a)-(c));
    NaN where ``elevation`` is NaN (unknown).

    >>> e = np.array([[0.0, 0.1], [np.nan, 0.0]])
    >>> step_layer(e, np.zeros((2, 2)), np.array([[0.0, 0.0], [0.0, 0.25]]))
    array([[0.1 , 0.1 ],
           [ nan, 0.25]])
    """
    elev2 = np.asarray(elevation, dtype=np.float64)
    rows, cols = elev2.shape
    padded = np.pad(elev2, 1, constant_values=np.nan)
    step = np.fmax(np.asarray(rise, dtype=np.float64), np.asarray(relief, dtype=np.float64))
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                nb = padded[1 + di:1 + di + rows, 1 + dj:1 + dj + cols]
                step = np.fmax(step, np.abs(elev2 - nb))
    step[~np.isfinite(elev2)] = np.nan
    return step


@dataclass(frozen=True)
class SupportLayer:
    """Per cell (flat, ``ncell``) statistics of the support layer's samples (see :func:`support_layer`).

    ``z0`` the lowest supporting sample [m] (inf: none); ``known`` whether the cell has a support-layer
    sample; ``elevation`` their weighted mean height [m], ``slope`` the angle of their weighted mean
    normal [deg], ``slope_max`` their faces' largest slope [deg], ``relief`` twice the weighted std of
    their heights about their mean plane [m] (NaN, NaN, NaN and 0 where not known).
    """

    z0: NDArray[np.float64]
    known: NDArray[np.bool_]
    elevation: NDArray[np.float64]
    slope: NDArray[np.float64]
    slope_max: NDArray[np.float64]
    relief: NDArray[np.float64]


def support_layer(smp: "_Samples", face_slope: NDArray[np.float64], face_normal: NDArray[np.float64], ncell: int,
                  band: float, implementation: str = "fast") -> SupportLayer:
    """The support layer of the face samples: in each cell, the samples of supporting faces (slope <
    :data:`SUPPORT_MAX_SLOPE_DEG`) within ``band`` [m] above the cell's lowest one.

    ``smp`` from :func:`_sample_cells` with its ``x`` and ``y`` (``with_xy=True``); ``face_slope`` (F,)
    [deg] and ``face_normal`` (F, 3) of the faces it sampled.

    'fast': two numba passes over the samples (:func:`_support_sums_py`, :func:`_support_relief_py`);
    'reference': the numpy expression of the same sums. Both add in sample order, so they agree bit
    for bit (tested); the fast one saves the dozen temporaries the numpy one allocates per sample.
    """
    cell, z, fidx, w, x, y = smp.cell, smp.z, smp.face, smp.weight, smp.x, smp.y
    if implementation == "reference":
        slope_s = np.take(face_slope, fidx)
        support = slope_s < SUPPORT_MAX_SLOPE_DEG
        z0 = np.full(ncell, np.inf)
        np.minimum.at(z0, cell[support], z[support])
        lay = np.flatnonzero(support & (z <= np.take(z0, cell) + band))     # the support layer
        cl, wl, zl = cell[lay], w[lay], z[lay]
        wsum = np.bincount(cl, wl, minlength=ncell)
        known = np.bincount(cl, minlength=ncell) > 0
        nl = np.take(face_normal, fidx[lay], axis=0)
        nsum = [np.bincount(cl, wl * nl[:, d], minlength=ncell) for d in range(3)]
        slope_max = np.full(ncell, -np.inf)
        np.maximum.at(slope_max, cl, slope_s[lay])
        zw, xw, yw = (np.bincount(cl, wl * v, minlength=ncell) for v in (zl, x[lay], y[lay]))
    elif implementation == "fast":
        z0 = np.full(ncell, np.inf)
        wsum, zw, xw, yw, n0, n1, n2 = (np.zeros(ncell) for _ in range(7))
        count = np.zeros(ncell, dtype=np.int64)
        slope_max = np.full(ncell, -np.inf)
        lay = np.empty(len(cell), dtype=np.int64)
        m = _support_sums(cell, z, fidx, w, x, y, np.ascontiguousarray(face_slope, dtype=np.float64),
                          np.ascontiguousarray(face_normal, dtype=np.float64), float(band), float(SUPPORT_MAX_SLOPE_DEG),
                          z0, wsum, count, zw, xw, yw, n0, n1, n2, slope_max, lay)
        lay = lay[:m]
        known = count > 0
        nsum = [n0, n1, n2]
    else:
        raise ValueError(f"`implementation` must be 'fast' or 'reference', got {implementation!r}")

    def mean(v: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.full(ncell, np.nan)
        np.divide(v, wsum, out=out, where=known)
        return out

    elevation, xm, ym = mean(zw), mean(xw), mean(yw)
    slope = np.degrees(np.arctan2(np.hypot(nsum[0], nsum[1]), nsum[2]))
    slope[~known] = np.nan
    slope_max[~known] = np.nan
    # Relief: twice the weighted std of the heights about the cells' mean plane.
    nz = np.maximum(nsum[2], 0.1 * np.sqrt(nsum[0] ** 2 + nsum[1] ** 2 + nsum[2] ** 2))   # slope <= 84°
    gx = np.divide(nsum[0], nz, out=np.zeros(ncell), where=known)
    gy = np.divide(nsum[1], nz, out=np.zeros(ncell), where=known)
    if implementation == "reference":
        cl, wl = cell[lay], w[lay]
        resid = (z[lay] - np.take(elevation, cl) + (x[lay] - np.take(xm, cl)) * np.take(gx, cl)
                 + (y[lay] - np.take(ym, cl)) * np.take(gy, cl))
        rsum = np.bincount(cl, wl * resid * resid, minlength=ncell)
    else:
        rsum = np.zeros(ncell)
        _support_relief(cell, z, w, x, y, lay, elevation, xm, ym, gx, gy, rsum)
    relief = 2.0 * np.sqrt(np.divide(rsum, wsum, out=np.zeros(ncell), where=known))
    return SupportLayer(z0=z0, known=known, elevation=elevation, slope=slope, slope_max=slope_max, relief=relief)


def _support_sums_py(cell, z, face, w, x, y, face_slope, face_normal, band, max_slope, z0, wsum, count, zw, xw, yw,
                     n0, n1, n2, slope_max, lay):  # pragma: no cover - compiled by numba
    """:func:`support_layer`'s sums (the reference's ``minimum.at``, ``bincount`` and ``maximum.at``, in its
    order): the lowest supporting sample per cell, then the support layer's sums; returns its size."""
    ns = cell.shape[0]
    for i in range(ns):
        if face_slope[face[i]] < max_slope:
            c = cell[i]
            if z[i] < z0[c] or z[i] != z[i]:     # np.minimum: NaN wins
                z0[c] = z[i]
    m = 0
    for i in range(ns):
        f = face[i]
        sl = face_slope[f]
        c = cell[i]
        if sl < max_slope and z[i] <= z0[c] + band:
            lay[m] = i
            m += 1
            wi = w[i]
            wsum[c] += wi
            count[c] += 1
            zw[c] += wi * z[i]
            xw[c] += wi * x[i]
            yw[c] += wi * y[i]
            n0[c] += wi * face_normal[f, 0]
            n1[c] += wi * face_normal[f, 1]
            n2[c] += wi * face_normal[f, 2]
            if sl > slope_max[c] or sl != sl:    # np.maximum: NaN wins
                slope_max[c] = sl
    return m


def _support_relief_py(cell, z, w, x, y, lay, elevation, xm, ym, gx, gy, rsum):  # pragma: no cover - numba
    """:func:`support_layer`'s weighted squared residuals about each cell's mean plane, in sample order."""
    for q in range(lay.shape[0]):
        i = lay[q]
        c = cell[i]
        resid = z[i] - elevation[c] + (x[i] - xm[c]) * gx[c] + (y[i] - ym[c]) * gy[c]
        rsum[c] += w[i] * resid * resid


_support_sums = kernel(cache=True, nogil=True)(_support_sums_py)
_support_relief = kernel(cache=True, nogil=True)(_support_relief_py)


def _weighted_cell_mean(ncell: int) -> Any:
    """``wmean(values, cells, weights, weight_sums, where)``: per-cell weighted mean, NaN elsewhere."""
    def wmean(values: NDArray[np.float64], c: NDArray[np.int64], wt: NDArray[np.float64],
              wtot: NDArray[np.float64], where: NDArray[np.bool_]) -> NDArray[np.float64]:
        out = np.full(ncell, np.nan)
        np.divide(np.bincount(c, wt * values, minlength=ncell), wtot, out=out, where=where)
        return out
    return wmean


def _sample_centroid_mesh(spec: GridSpec, origin: Any, z0: NDArray[np.float64], c_vertices: NDArray[np.float64],
                          c_faces: NDArray[np.int64]) -> Any:
    """:meth:`StagedLayers.sample_centroid_mesh` of the grid ``spec`` at ``origin`` with the support band ``z0``."""
    if not c_faces.shape[0]:
        return None
    return _sample_cells(c_vertices, c_faces, spec.sample_spacing_m, origin, spec.resolution, spec.shape, z0=z0,
                         band=spec.support_band_m, with_xy=False)


def prepare_layers(surface: Any, robot: RobotProfile, spec: GridSpec, center_xy: tuple[float, float],
                   frame: str = "world", on_support: Callable[[Callable[..., Any]], None] | None = None
                   ) -> StagedLayers:
    """Every layer input but the centroid mesh: ``surface`` as :func:`compute_layers` reads it, or a ``_Surface``.

    ``on_support``: called as soon as the support layer is known (before the content, clearance and step
    layers) with a function of ``(c_vertices, c_faces)`` that is :meth:`StagedLayers.sample_centroid_mesh`,
    so that another thread can sample the centroid mesh while this one stages the rest.
    """
    spec = GridSpec.from_mapping(spec)
    robot = RobotProfile.from_any(robot)
    grid = grid_metadata(spec, center_xy, frame)
    s = surface if isinstance(surface, _Surface) else _read_surface(surface, centroid_mesh=False)
    rows, cols = spec.shape
    ncell = rows * cols
    r = spec.resolution
    band, gap = spec.support_band_m, spec.clearance_gap
    origin = grid["origin"]

    # Support layer from the sampled mesh faces (only samples inside the grid are kept).
    smp = _sample_cells(s.vertices, s.faces, spec.sample_spacing_m, origin, r, (rows, cols), area=s.area)
    cell, z, fidx = smp.cell, smp.z, smp.face          # fidx: face of each kept sample
    support = np.take(s.slope, fidx) < SUPPORT_MAX_SLOPE_DEG
    sup = support_layer(smp, s.slope, s.normal, ncell, band)
    z0, known, elevation, slope_max, relief = sup.z0, sup.known, sup.elevation, sup.slope_max, sup.relief
    slope = sup.slope
    if on_support is not None:
        on_support(partial(_sample_centroid_mesh, spec, origin, z0))

    # Content: every face sample and cloud point. Overhead above z0 + gap; terrain up to it,
    # when it is not the support layer itself (above z0 + band, or a non-support face).
    if s.cloud.shape[0]:
        ccloud = _flat_cells(s.cloud[:, 0], s.cloud[:, 1], origin, r, (rows, cols))
        kept = np.flatnonzero(ccloud >= 0)
        content_cell = np.concatenate([cell, ccloud[kept]])
        content_z = np.concatenate([z, s.cloud[kept, 2]])
        not_support = np.concatenate([~support, np.zeros(kept.size, dtype=bool)])
    else:
        content_cell, content_z, not_support = cell, z, ~support
    above0 = content_z - np.take(z0, content_cell)                    # -inf where the cell is unknown
    # Terrain reaches up to the top corner of a face's sample (a post's side, a riser's edge).
    top0 = np.concatenate([smp.top, content_z[z.size:]]) - np.take(z0, content_cell)
    terrain = np.flatnonzero((above0 <= gap) & ((top0 > band) | (not_support & (top0 > 0))))
    rise = np.zeros(ncell)
    np.maximum.at(rise, content_cell[terrain], np.minimum(top0[terrain], gap))
    over = np.flatnonzero(above0 > gap)
    rel = content_z[over] - np.take(elevation, content_cell[over])    # cells with overhead content are known
    over_ok = rel <= spec.max_clearance
    clearance = np.full(ncell, np.inf)
    np.minimum.at(clearance, content_cell[over][over_ok], rel[over_ok])
    clearance[~known] = np.nan

    # Step: neighbour elevation differences, the relief and the terrain rise inside the cell.
    elev2 = elevation.reshape(rows, cols)
    relief2, rise2 = relief.reshape(rows, cols), rise.reshape(rows, cols)
    step = step_layer(elev2, relief2, rise2)
    unknown = ~known.reshape(rows, cols)
    terms = {name: np.where(unknown, np.nan, a).astype(np.float32) for name, a in
             (("relief", relief2), ("rise", rise2))}

    base = {
        "elevation": elev2, "slope_deg": slope.reshape(rows, cols), "slope_max_deg": slope_max.reshape(rows, cols),
        "step": step, "clearance": clearance.reshape(rows, cols),
    }
    return StagedLayers(spec=spec, robot=robot, grid=grid, known=known, z0=z0, base=base, terms=terms)


#: The base layers a mode's admissibility and cost read.
_COST_INPUTS = ("slope_deg", "roughness", "step", "clearance")


def _mode_layers_fast(m: Mode, base: Mapping[str, NDArray[np.float32]], known: NDArray[np.bool_],
                      spec: GridSpec) -> tuple[NDArray[np.bool_], NDArray[np.float32]]:
    """:func:`_mode_layers` with the cell-wise parts in numba (float32 base layers; the same bytes)."""
    f4 = np.float32
    flat = [np.ascontiguousarray(base[n]).reshape(-1) for n in _COST_INPUTS]
    limits = np.array([m.max_slope_deg, m.max_roughness, m.max_step, m.height, spec.clearance_margin], dtype=f4)
    wtot = float(sum((m.w_slope, m.w_roughness, m.w_step, m.w_clearance)))
    weights = np.array([m.w_slope, m.w_roughness, m.w_step, m.w_clearance, wtot], dtype=f4)
    ok, raw = _admissible_and_raw(*flat, known.reshape(-1), limits, weights, wtot > 0)
    feasible = _erode(ok.reshape(known.shape), _footprint_kernels_kept(m, spec.resolution, spec.yaw_bins,
                                                                       spec.footprint_inflation))
    cost = _cost_from_raw(raw, feasible.reshape(feasible.shape[0], -1), known.reshape(-1), f4(_COST_MAX_TRAVERSABLE))
    return feasible, cost.reshape(known.shape)


@kernel(cache=True, inline="always")
def _clip_unit(x):
    """``np.clip(x, 0, 1)`` of one float32 (numpy's clip: NaN stays, max then min)."""
    if x != x:
        return x
    lo = np.float32(0.0)
    hi = np.float32(1.0)
    v = x if x > lo else lo
    return v if v < hi else hi


@kernel(cache=True, inline="always")
def _clip01(x):
    """``np.nan_to_num(np.clip(x, 0, 1), nan=1)`` of one float32."""
    return np.float32(1.0) if x != x else _clip_unit(x)


# error_model "numpy": a division by zero gives inf or NaN, as numpy's (a clearance margin below float32's
# smallest number is 0 there), not ZeroDivisionError.
@kernel(cache=True, nogil=True, error_model="numpy")
def _admissible_and_raw(slope, rough, step, clear, known, limits, weights, weighted):  # pragma: no cover - numba
    """Per cell: admissible (known, every limit met) and the weighted cost terms' mean, in float32
    (:func:`_mode_layers`' expressions, operation by operation; ``weights[4]`` their sum; ``weighted``
    False (the sum is 0): raw 0)."""
    n = slope.shape[0]
    ok = np.empty(n, dtype=np.bool_)
    raw = np.empty(n, dtype=np.float32)
    ms, mr, mst, h, cm = limits[0], limits[1], limits[2], limits[3], limits[4]
    ws, wr, wst, wc, wtot = weights[0], weights[1], weights[2], weights[3], weights[4]
    one = np.float32(1.0)
    for c in range(n):
        s, r, st, cl = slope[c], rough[c], step[c], clear[c]
        ok[c] = known[c] and s <= ms and r <= mr and st <= mst and cl >= h
        if weighted:
            margin = _clip_unit((cl - h) / cm)
            raw[c] = (ws * _clip01(s / ms) + wr * _clip01(r / mr) + wst * _clip01(st / mst)
                      + wc * _clip01(one - margin)) / wtot
        else:
            raw[c] = np.float32(0.0)
    return ok, raw


@kernel(cache=True, nogil=True)
def _cost_from_raw(raw, feasible, known, cost_max):  # pragma: no cover - numba
    """``where(any yaw bin feasible, min(raw, cost_max), 1)``, NaN where unknown (float32)."""
    nk, n = feasible.shape
    cost = np.empty(n, dtype=np.float32)
    for c in range(n):
        if not known[c]:
            cost[c] = np.nan
            continue
        fits = False
        for k in range(nk):
            if feasible[k, c]:
                fits = True
                break
        v = raw[c]
        cost[c] = (v if v != v or v < cost_max else cost_max) if fits else np.float32(1.0)
    return cost


@kernel(cache=True, nogil=True)
def _cheapest(costs, known, unknown_mode):  # pragma: no cover - numba
    """Per cell the cheapest mode's cost (NaN counts as +inf; the first of equal ones, as ``np.argmin``)
    and the mode layer: its index where known and that cost < 1, else ``unknown_mode``."""
    nm, n = costs.shape
    cost_min = np.empty(n, dtype=costs.dtype)
    mode = np.empty(n, dtype=np.uint8)
    for c in range(n):
        best = 0
        bv = costs[0, c]
        if bv != bv:
            bv = np.inf
        for k in range(1, nm):
            v = costs[k, c]
            if v == v and v < bv:
                best = k
                bv = v
        cm = costs[best, c]
        cost_min[c] = cm
        mode[c] = best if known[c] and cm < 1.0 else unknown_mode
    return cost_min, mode


def _mode_layers(m: Mode, base: Mapping[str, NDArray[np.float64]], known: NDArray[np.bool_],
                 spec: GridSpec) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """(yaw_bins, rows, cols) feasibility and (rows, cols) cost of one mode (see the module docstring);
    the numpy reference of :func:`_mode_layers_fast`."""
    slope, rough, step, clear = base["slope_deg"], base["roughness"], base["step"], base["clearance"]
    height = m.height
    ok = (known & (slope <= m.max_slope_deg) & (rough <= m.max_roughness) & (step <= m.max_step)
          & (clear >= height))
    feasible = _erode(ok, _footprint_kernels_kept(m, spec.resolution, spec.yaw_bins, spec.footprint_inflation))

    def term(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.nan_to_num(np.clip(x, 0.0, 1.0), nan=1.0)

    weights = (m.w_slope, m.w_roughness, m.w_step, m.w_clearance)
    wtot = float(sum(weights))
    if wtot > 0:
        margin = np.clip((clear - height) / spec.clearance_margin, 0.0, 1.0)
        raw = (m.w_slope * term(slope / m.max_slope_deg) + m.w_roughness * term(rough / m.max_roughness)
               + m.w_step * term(step / m.max_step) + m.w_clearance * term(1.0 - margin)) / wtot
    else:
        raw = np.zeros(known.shape)
    cost = np.where(feasible.any(axis=0), np.minimum(raw, _COST_MAX_TRAVERSABLE), 1.0)
    cost[~known] = np.nan
    return feasible, cost
