"""ROS 2 messages as plain dicts and back, driven by the message definitions (no ROS install).

The exports of :mod:`planner_adapters.exports` build messages as plain dicts with the
fields of the ROS 2 types; :func:`from_plain` turns such a dict into the ``rosbags`` message
object that :func:`serialize` writes as CDR, and :func:`to_plain` turns a deserialized
message back into a dict. Both walk the type's field definitions, so a missing, extra or
misspelt field is an error naming its path (``info.origin.position.x``), never a silent zero.
Numeric sequences (``data`` of an ``OccupancyGrid``, a ``Float32MultiArray``, a
``PointCloud2``) are numpy arrays of the field's type; ``to_plain`` leaves them arrays.

Types: the ROS 2 Humble definitions that ``rosbags`` ships (``sensor_msgs``, ``nav_msgs``,
``tf2_msgs``, ``geometry_msgs``, ``std_msgs``; unchanged in later distributions), plus
``grid_map_msgs/msg/GridMap`` and ``GridMapInfo`` registered from their ``.msg`` text
(:data:`GRID_MAP_MSG`, :data:`GRID_MAP_INFO_MSG`, ANYbotics/grid_map's ROS 2 branch).

>>> msg = from_plain("builtin_interfaces/msg/Time", {"sec": 3, "nanosec": 5})
>>> to_plain(deserialize(serialize(msg, "builtin_interfaces/msg/Time"), "builtin_interfaces/msg/Time"))
{'sec': 3, 'nanosec': 5}
>>> from_plain("builtin_interfaces/msg/Time", {"sec": 3})
Traceback (most recent call last):
...
ValueError: builtin_interfaces/msg/Time: missing field(s) nanosec
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Mapping

import numpy as np

__all__ = ["typestore", "from_plain", "to_plain", "serialize", "deserialize", "stamp_of", "seconds_of",
           "GRID_MAP_MSG", "GRID_MAP_INFO_MSG", "GRID_MAP", "OCCUPANCY_GRID", "PATH", "POINT_CLOUD2", "TF_MESSAGE",
           "ODOMETRY", "POSE_STAMPED", "POSE_WITH_COVARIANCE_STAMPED"]

GRID_MAP = "grid_map_msgs/msg/GridMap"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
PATH = "nav_msgs/msg/Path"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"

GRID_MAP_INFO_MSG = """\
# Resolution of the grid [m/cell].
float64 resolution
# Length in x-direction [m].
float64 length_x
# Length in y-direction [m].
float64 length_y
# Pose of the grid map center in the frame defined in `header` [m].
geometry_msgs/Pose pose
"""
"""``grid_map_msgs/msg/GridMapInfo`` (ROS 2)."""

GRID_MAP_MSG = """\
# Header (time and frame)
std_msgs/Header header
# Grid map header
GridMapInfo info
# Grid map layer names.
string[] layers
# Grid map basic layer names (optional): the layers that must be valid for a cell to be valid.
string[] basic_layers
# Grid map data.
std_msgs/Float32MultiArray[] data
# Row start index (default 0).
uint16 outer_start_index
# Column start index (default 0).
uint16 inner_start_index
"""
"""``grid_map_msgs/msg/GridMap`` (ROS 2)."""

_NUMPY = {"bool": np.bool_, "int8": np.int8, "uint8": np.uint8, "byte": np.uint8, "char": np.uint8,
          "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
          "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ``rosbags`` type store: ROS 2 Humble's standard types plus ``grid_map_msgs``."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(GRID_MAP_INFO_MSG, "grid_map_msgs/msg/GridMapInfo"))
    types.update(get_types_from_msg(GRID_MAP_MSG, GRID_MAP))
    store.register(types)
    return store


def _fields(typename: str) -> list[tuple[str, Any]]:
    defs = typestore().fielddefs
    if typename not in defs:
        raise ValueError(f"unknown message type {typename!r}")
    return defs[typename][1]


def _base_value(kind: str, value: Any, where: str) -> Any:
    if kind == "string":
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {type(value).__name__}")
        return value
    if kind == "bool":
        return bool(value)
    if kind.startswith("float"):
        return float(value)
    if isinstance(value, (bool, float)) and kind not in ("bool",):
        if float(value) != int(value):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
    return int(value)


def _build(desc: tuple[Any, Any], value: Any, where: str) -> Any:
    """A field's value from its plain form; ``desc`` is a rosbags (nodetype, details) pair."""
    from rosbags.typesys.base import Nodetype

    kind, detail = desc
    if kind == Nodetype.BASE:
        return _base_value(detail[0], value, where)
    if kind == Nodetype.NAME:
        return from_plain(detail, value, where)
    (inner_kind, inner), length = detail                           # ARRAY (fixed length) or SEQUENCE
    if inner_kind == Nodetype.BASE and inner[0] in _NUMPY:
        arr = np.ascontiguousarray(np.asarray(value, dtype=_NUMPY[inner[0]]).ravel())
    else:
        arr = [_build((inner_kind, inner), v, f"{where}.{k}") for k, v in enumerate(value)]
    if kind == Nodetype.ARRAY and len(arr) != length:
        raise ValueError(f"{where}: expected {length} values, got {len(arr)}")
    return arr


def from_plain(typename: str, value: Mapping[str, Any], where: str | None = None) -> Any:
    """The ``rosbags`` message of type ``typename`` from a plain dict with exactly its fields.

    Raises
    ------
    ValueError
        A field missing or unknown (named with its dotted path), or a value of the wrong kind.
    """
    where = where or typename
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}: expected a mapping for {typename}, got {type(value).__name__}")
    fields = _fields(typename)
    names = [n for n, _ in fields]
    missing = [n for n in names if n not in value]
    extra = sorted(str(k) for k in value if k not in names)
    if missing:
        raise ValueError(f"{where}: missing field(s) {', '.join(missing)}")
    if extra:
        raise ValueError(f"{where}: unknown field(s) {', '.join(extra)} (fields: {', '.join(names)})")
    cls = typestore().types[typename]
    prefix = "" if where == typename else f"{where}."
    return cls(**{n: _build(d, value[n], f"{prefix}{n}") for n, d in fields})


def _plain(desc: tuple[Any, Any], value: Any) -> Any:
    from rosbags.typesys.base import Nodetype

    kind, detail = desc
    if kind == Nodetype.BASE:
        return value
    if kind == Nodetype.NAME:
        return to_plain(value, detail)
    (inner_kind, inner), _ = detail
    if inner_kind == Nodetype.BASE and inner[0] in _NUMPY:
        return np.asarray(value)
    return [_plain((inner_kind, inner), v) for v in value]


def to_plain(msg: Any, typename: str | None = None) -> dict[str, Any]:
    """A plain dict of a ``rosbags`` message (numeric sequences stay numpy arrays)."""
    typename = typename or msg.__msgtype__
    return {n: _plain(d, getattr(msg, n)) for n, d in _fields(typename)}


def serialize(msg: Any, typename: str) -> bytes:
    """CDR (little endian) bytes of a message, as rosbag2 stores them."""
    return bytes(typestore().serialize_cdr(msg, typename))


def deserialize(raw: bytes | memoryview, typename: str) -> Any:
    """The message of CDR bytes."""
    return typestore().deserialize_cdr(raw, typename)


def seconds_of(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time`` (object or dict)."""
    sec, nsec = (stamp["sec"], stamp["nanosec"]) if isinstance(stamp, Mapping) else (stamp.sec, stamp.nanosec)
    return int(sec) + int(nsec) * 1e-9


def stamp_of(nanoseconds: int) -> dict[str, int]:
    """``{sec, nanosec}`` of integer nanoseconds.

    >>> stamp_of(1_700_000_000_250_000_000)
    {'sec': 1700000000, 'nanosec': 250000000}
    """
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return {"sec": sec, "nanosec": nsec}
