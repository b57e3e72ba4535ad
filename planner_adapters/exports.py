"""Exports of the SRE layers to ROS conventions, as pure functions on arrays and dicts.

No ROS installation is needed: messages are plain dicts with the fields of the ROS 2
message types (what rosbridge, ``rclpy`` message constructors or a JSON client can take).

Cost -> nav2 ``costmap_2d`` values (uint8)
------------------------------------------
=============================================  =======================================
SRE ``cost`` / ``cost/<m>`` (float, 0..1)       nav2 value
=============================================  =======================================
NaN, or ``known == 0``                          255 ``NO_INFORMATION`` (unknown)
>= 1 (lethal: no yaw bin feasible), +inf        254 ``LETHAL_OBSTACLE``
0 <= c < 1                                      ``round(c * 252)``, 0 ``FREE_SPACE`` .. 252
=============================================  =======================================

253 (``INSCRIBED_INFLATED_OBSTACLE``) is never produced from a cost: the SRE footprint test
already places the whole body, so a cell is either traversable in some heading or lethal.
Back to cost (:func:`nav2_to_cost`): ``v / 252`` for 0..251, the largest float32 below 1 for
252 (traversable, not lethal), 1.0 for 253 and 254, NaN for 255;
so ``to_nav2_costmap(nav2_to_cost(v)) == v`` for every v except 253 (which becomes 254).

nav2 values -> ``nav_msgs/OccupancyGrid`` data (int8)
-----------------------------------------------------
The table of nav2's costmap publisher (``nav2_costmap_2d/costmap_2d_publisher.cpp``):
0 -> 0, ``v`` in 1..252 -> ``1 + (97 * (v - 1)) // 251`` (1..98), 253 -> 99, 254 -> 100,
255 -> -1. Rows are y and columns x, row-major, exactly like the SRE layers, and the message's
``info.origin`` is the outer corner of cell (0, 0).

grid_map (``grid_map_msgs/msg/GridMap``)
----------------------------------------
grid_map indexes its matrices the other way round: index (0, 0) is the cell at the map's
**+x, +y** corner, the matrix row index runs towards -x and the column index towards -y,
and data are stored column-major (``layout.dim[0].label == "column_index"``). With SRE's
``A[i, j]`` (row i = y up, column j = x up, ``rows x cols``) the grid_map matrix is
``M = A[::-1, ::-1].T`` (``cols x rows``), and its column-major data is simply
``A[::-1, ::-1].ravel()``. ``info.pose`` is the map centre, ``length_x = cols * r``,
``length_y = rows * r``; the buffer start indices are 0 on export, and honoured on import.

Examples
--------
>>> to_nav2_costmap(np.array([[0.0, 0.5, 1.0, np.nan]]))
array([[  0, 126, 254, 255]], dtype=uint8)
>>> to_occupancy_grid(np.array([0, 1, 127, 252, 253, 254, 255], dtype=np.uint8))
array([  0,   1,  49,  98,  99, 100,  -1], dtype=int8)
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sre.errors import InvalidInputError

__all__ = [
    "NAV2_FREE_SPACE", "NAV2_MAX_NON_OBSTACLE", "NAV2_INSCRIBED", "NAV2_LETHAL", "NAV2_NO_INFORMATION",
    "OCCUPANCY_UNKNOWN", "NAV2_TO_OCCUPANCY", "to_nav2_costmap", "nav2_to_cost", "to_occupancy_grid",
    "to_occupancy_grid_msg", "to_grid_map_msg", "from_grid_map_msg",
]

NAV2_FREE_SPACE = 0
NAV2_MAX_NON_OBSTACLE = 252
NAV2_INSCRIBED = 253
NAV2_LETHAL = 254
NAV2_NO_INFORMATION = 255
OCCUPANCY_UNKNOWN = -1


def _occupancy_table() -> NDArray[np.int8]:
    t = np.empty(256, dtype=np.int16)
    t[0] = 0
    v = np.arange(1, 253)
    t[1:253] = 1 + (97 * (v - 1)) // 251
    t[NAV2_INSCRIBED], t[NAV2_LETHAL], t[NAV2_NO_INFORMATION] = 99, 100, OCCUPANCY_UNKNOWN
    t = t.astype(np.int8)
    t.flags.writeable = False
    return t


NAV2_TO_OCCUPANCY: NDArray[np.int8] = _occupancy_table()
"""(256,) int8: OccupancyGrid value of each nav2 cost value (nav2's publisher table)."""


# --------------------------------------------------------------------------- nav2 / OccupancyGrid

def to_nav2_costmap(cost: ArrayLike, known: ArrayLike | None = None) -> NDArray[np.uint8]:
    """nav2 ``costmap_2d`` values of an SRE cost layer (see the module table).

    Parameters
    ----------
    cost : (rows, cols) array_like of float
        ``cost`` or ``cost/<m>``: 0..1, 1 lethal, NaN unknown. Negative values are an error.
    known : (rows, cols) array_like, optional
        The ``known`` layer; cells where it is 0 become 255 whatever their cost.

    Returns
    -------
    (rows, cols) ndarray of uint8
        Same layout as ``cost`` (row = y, column = x), as nav2's ``Costmap2D`` stores it.

    Raises
    ------
    InvalidInputError
        If ``cost`` is not 2-D and floating, has negative values, or ``known`` has another shape.
    """
    c = np.asarray(cost)
    if c.ndim != 2 or not np.issubdtype(c.dtype, np.floating):
        raise InvalidInputError(f"`cost` must be a 2-D float array, got {c.ndim}-D {c.dtype}", field="cost")
    c = c.astype(np.float64)
    if np.any(c < 0):
        raise InvalidInputError("`cost` must be >= 0 (0..1, 1 lethal, NaN unknown)", field="cost")
    out = np.full(c.shape, NAV2_NO_INFORMATION, dtype=np.uint8)
    lethal = c >= 1.0
    free = ~np.isnan(c) & ~lethal
    out[lethal] = NAV2_LETHAL
    out[free] = np.clip(np.floor(c[free] * NAV2_MAX_NON_OBSTACLE + 0.5), 0, NAV2_MAX_NON_OBSTACLE)
    if known is not None:
        k = np.asarray(known)
        if k.shape != c.shape:
            raise InvalidInputError(f"`known` must have the shape of `cost` {c.shape}, got {k.shape}", field="known")
        out[k == 0] = NAV2_NO_INFORMATION
    return out


def nav2_to_cost(values: ArrayLike) -> NDArray[np.float32]:
    """SRE cost of nav2 values: ``v / 252`` (252 -> just below 1), 1.0 for 253 and 254, NaN for 255.

    >>> nav2_to_cost(np.array([0, 126, 253, 254, 255], dtype=np.uint8))
    array([0. , 0.5, 1. , 1. , nan], dtype=float32)
    """
    v = _nav2_values(values)
    out = v.astype(np.float32) / np.float32(NAV2_MAX_NON_OBSTACLE)
    out[v == NAV2_MAX_NON_OBSTACLE] = np.nextafter(np.float32(1.0), np.float32(0.0))
    out[v >= NAV2_INSCRIBED] = 1.0
    out[v == NAV2_NO_INFORMATION] = np.nan
    return out


def _nav2_values(values: ArrayLike) -> NDArray[np.uint8]:
    v = np.asarray(values)
    if not np.issubdtype(v.dtype, np.integer):
        raise InvalidInputError(f"nav2 values must be integers 0..255, got {v.dtype}", field="values")
    if v.size and (v.min() < 0 or v.max() > 255):
        raise InvalidInputError("nav2 values must lie in 0..255", field="values")
    return v.astype(np.uint8, copy=False)


def to_occupancy_grid(values: ArrayLike, known: ArrayLike | None = None) -> NDArray[np.int8]:
    """``nav_msgs/OccupancyGrid`` data (int8, 0..100, -1 unknown) of a cost layer or nav2 values.

    Parameters
    ----------
    values : array_like
        Float: an SRE cost layer, first mapped by :func:`to_nav2_costmap` (with ``known``).
        Integer: nav2 values 0..255, mapped by :data:`NAV2_TO_OCCUPANCY`.
    known : array_like, optional
        For a float cost layer only: cells where it is 0 become -1.

    Returns
    -------
    ndarray of int8
        Same shape and layout as ``values``.
    """
    v = np.asarray(values)
    if np.issubdtype(v.dtype, np.floating):
        v = to_nav2_costmap(v, known)
    elif known is not None:
        raise InvalidInputError("`known` applies to a float cost layer, not to nav2 values", field="known")
    return NAV2_TO_OCCUPANCY[_nav2_values(v)]


def _stamp(stamp: float | None) -> dict[str, int]:
    if stamp is None:
        return {"sec": 0, "nanosec": 0}
    if not (isinstance(stamp, (int, float)) and math.isfinite(stamp) and stamp >= 0):
        raise InvalidInputError(f"`stamp` must be seconds >= 0, got {stamp!r}", field="stamp")
    sec = int(math.floor(stamp))
    return {"sec": sec, "nanosec": min(int(round((stamp - sec) * 1e9)), 999_999_999)}


def _check_grid(grid: Mapping[str, Any]) -> tuple[float, float, float, int, int]:
    try:
        r = float(grid["resolution"])
        ox, oy = (float(v) for v in grid["origin"])
        rows, cols = (int(v) for v in grid["shape"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError("`grid` must have `resolution`, `origin` [x, y] and `shape` [rows, cols]",
                                field="grid") from exc
    if not (r > 0 and math.isfinite(r) and math.isfinite(ox) and math.isfinite(oy) and rows > 0 and cols > 0):
        raise InvalidInputError(f"`grid` has invalid resolution, origin or shape: {dict(grid)!r}", field="grid")
    return r, ox, oy, rows, cols


_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def to_occupancy_grid_msg(grid: Mapping[str, Any], values: ArrayLike, known: ArrayLike | None = None, *,
                          frame_id: str | None = None, stamp: float | None = None) -> dict[str, Any]:
    """A ``nav_msgs/msg/OccupancyGrid`` as a plain dict.

    Parameters
    ----------
    grid : dict
        SRE grid metadata (``frame``, ``resolution``, ``origin``, ``shape``).
    values, known
        As :func:`to_occupancy_grid`; shape ``grid["shape"]``.
    frame_id : str, optional
        Default ``grid["frame"]``.
    stamp : float, optional
        Seconds; default 0.

    Returns
    -------
    dict
        ``{"header": {"stamp": {"sec", "nanosec"}, "frame_id"}, "info": {"map_load_time",
        "resolution", "width" (= cols), "height" (= rows), "origin": Pose of cell (0, 0)'s outer
        corner}, "data": list of int, row-major (index ``i * width + j``)}``.
    """
    r, ox, oy, rows, cols = _check_grid(grid)
    data = to_occupancy_grid(values, known)
    if data.shape != (rows, cols):
        raise InvalidInputError(f"`values` must have the grid's shape {(rows, cols)}, got {data.shape}",
                                field="values")
    st = _stamp(stamp)
    return {
        "header": {"stamp": st, "frame_id": frame_id if frame_id is not None else str(grid.get("frame", ""))},
        "info": {"map_load_time": dict(st), "resolution": r, "width": cols, "height": rows,
                 "origin": {"position": {"x": ox, "y": oy, "z": 0.0}, "orientation": dict(_IDENTITY)}},
        "data": data.ravel().tolist(),
    }


# --------------------------------------------------------------------------- grid_map

def _expand_layers(layers: Mapping[str, NDArray[Any]], names: Iterable[str] | None,
                   shape: tuple[int, int]) -> list[tuple[str, NDArray[Any]]]:
    """(name, 2-D array) pairs; a (n, rows, cols) layer becomes ``<name>/<k>`` for each bin k."""
    if names is None:
        names = [n for n, a in layers.items() if np.ndim(a) == 2]
    out = []
    for name in names:
        if name not in layers:
            raise InvalidInputError(f"no layer named {name!r}; layers: {', '.join(layers)}", field="layer_names")
        a = np.asarray(layers[name])
        if a.ndim == 3 and a.shape[1:] == shape:
            out += [(f"{name}/{k}", a[k]) for k in range(a.shape[0])]
        elif a.shape == shape:
            out.append((name, a))
        else:
            raise InvalidInputError(f"layer {name!r} has shape {a.shape}; the grid is {shape}", field="layers")
    return out


def to_grid_map_msg(grid: Mapping[str, Any], layers: Mapping[str, NDArray[Any]],
                    layer_names: Sequence[str] | None = None, *, frame_id: str | None = None,
                    basic_layers: Sequence[str] | None = None, stamp: float | None = None,
                    numpy_data: bool = False) -> dict[str, Any]:
    """A ``grid_map_msgs/msg/GridMap`` (ROS 2) as a plain dict.

    Parameters
    ----------
    grid : dict
        SRE grid metadata (``frame``, ``resolution``, ``origin``, ``shape``).
    layers : dict of str to ndarray
        SRE layers, (rows, cols) each; a (n, rows, cols) yaw stack such as ``feasible/walk``
        is exported as one layer per bin, ``feasible/walk/0`` .. ``feasible/walk/<n-1>``.
    layer_names : sequence of str, optional
        Layers to export, in this order; default every 2-D layer. Unknown names raise.
    frame_id : str, optional
        Default ``grid["frame"]``.
    basic_layers : sequence of str, optional
        grid_map's layers that must be valid for a cell to be valid; default ``["elevation"]``
        when exported, else none. Each must be an exported layer.
    stamp : float, optional
        Seconds; default 0.
    numpy_data : bool
        Leave each ``data[k]["data"]`` a float32 ndarray instead of a list of floats.

    Returns
    -------
    dict
        ``header``, ``info`` {``resolution``, ``length_x``, ``length_y``, ``pose`` (map centre)},
        ``layers``, ``basic_layers``, ``data`` (Float32MultiArray-like dicts, column-major,
        grid_map index order: (0, 0) at +x, +y), ``outer_start_index`` = ``inner_start_index`` = 0.
        Integer layers become float32 values (255 stays 255.0); NaN stays NaN.
    """
    r, ox, oy, rows, cols = _check_grid(grid)
    pairs = _expand_layers(layers, layer_names, (rows, cols))
    names = [n for n, _ in pairs]
    if basic_layers is None:
        basic = ["elevation"] if "elevation" in names else []
    else:
        basic = list(basic_layers)
        missing = [b for b in basic if b not in names]
        if missing:
            raise InvalidInputError(f"basic layer(s) not exported: {', '.join(missing)}", field="basic_layers")
    data = []
    for _, a in pairs:
        flat = np.ascontiguousarray(np.asarray(a, dtype=np.float32)[::-1, ::-1]).ravel()
        data.append({
            "layout": {"dim": [{"label": "column_index", "size": rows, "stride": rows * cols},
                               {"label": "row_index", "size": cols, "stride": cols}],
                       "data_offset": 0},
            "data": flat if numpy_data else flat.tolist(),
        })
    length_x, length_y = cols * r, rows * r
    return {
        "header": {"stamp": _stamp(stamp),
                   "frame_id": frame_id if frame_id is not None else str(grid.get("frame", ""))},
        "info": {"resolution": r, "length_x": length_x, "length_y": length_y,
                 "pose": {"position": {"x": ox + length_x / 2, "y": oy + length_y / 2, "z": 0.0},
                          "orientation": dict(_IDENTITY)}},
        "layers": names,
        "basic_layers": basic,
        "data": data,
        "outer_start_index": 0,
        "inner_start_index": 0,
    }


def from_grid_map_msg(msg: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, NDArray[np.float32]]]:
    """SRE grid metadata and (rows, cols) float32 layers from a ``grid_map_msgs/msg/GridMap`` dict.

    Column- and row-major data and non-zero buffer start indices (grid_map's circular buffer)
    are accepted. The map must be axis-aligned (identity orientation). Yaw stacks come back as
    their per-bin layers (``feasible/walk/0`` ...), and ``yaw_bins`` is not part of a grid_map.

    Returns
    -------
    grid : dict
        ``frame``, ``resolution``, ``origin`` (outer corner of cell (0, 0)), ``shape`` [rows, cols].
    layers : dict of str to ndarray of float32

    Raises
    ------
    InvalidInputError
        If a field is missing or inconsistent, or the map is rotated.
    """
    try:
        info = msg["info"]
        r = float(info["resolution"])
        lx, ly = float(info["length_x"]), float(info["length_y"])
        pos, q = info["pose"]["position"], info["pose"]["orientation"]
        cx, cy = float(pos["x"]), float(pos["y"])
        quat = [float(q[k]) for k in ("x", "y", "z", "w")]
        names = list(msg["layers"])
        data = list(msg["data"])
        outer, inner = int(msg.get("outer_start_index", 0)), int(msg.get("inner_start_index", 0))
        frame = str(msg.get("header", {}).get("frame_id", ""))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError(f"not a grid_map message: {exc!r}", field="msg") from exc
    if not (r > 0 and math.isfinite(r)):
        raise InvalidInputError(f"`info.resolution` must be > 0, got {r!r}", field="msg.info.resolution")
    if max(abs(quat[0]), abs(quat[1]), abs(quat[2])) > 1e-9 or abs(abs(quat[3]) - 1.0) > 1e-9:
        raise InvalidInputError("only axis-aligned grid maps (identity orientation) are supported",
                                field="msg.info.pose.orientation")
    nx, ny = int(round(lx / r)), int(round(ly / r))          # grid_map size: (cells along x, along y)
    if len(names) != len(data):
        raise InvalidInputError(f"{len(names)} layers but {len(data)} data arrays", field="msg.data")
    layers: dict[str, NDArray[np.float32]] = {}
    for name, arr in zip(names, data):
        try:
            dims = arr["layout"]["dim"]
            values = np.asarray(arr["data"], dtype=np.float32)[int(arr["layout"].get("data_offset", 0)):]
            label = dims[0]["label"]
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise InvalidInputError(f"layer {name!r}: malformed Float32MultiArray: {exc!r}",
                                    field="msg.data") from exc
        if values.size != nx * ny:
            raise InvalidInputError(f"layer {name!r}: {values.size} values for a {nx} x {ny} map", field="msg.data")
        if label == "column_index":
            m = values.reshape(ny, nx).T
        elif label == "row_index":
            m = values.reshape(nx, ny)
        else:
            raise InvalidInputError(f"layer {name!r}: unknown storage label {label!r}", field="msg.data")
        m = np.roll(m, (-outer, -inner), axis=(0, 1))          # undo grid_map's circular buffer
        layers[name] = np.ascontiguousarray(m.T[::-1, ::-1])
    grid = {"frame": frame, "resolution": r, "origin": [cx - lx / 2, cy - ly / 2], "shape": [ny, nx]}
    return grid, layers
