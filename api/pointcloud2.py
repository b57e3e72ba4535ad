"""``sensor_msgs/PointCloud2`` as a map: read x, y, z out of a forwarded ROS message.

The map has the message's fields: ``fields`` (``[{name, offset, datatype, count}]``),
``point_step``, ``row_step``, ``height``, ``width``, ``is_bigendian``, ``is_dense`` and
``data`` (bytes; base64 in JSON), plus an optional ``header`` (``{stamp, frame_id}``,
ignored here). Point (row ``r``, column ``c``) starts at byte ``r * row_step + c * point_step``;
bytes past ``width * point_step`` in a row and fields other than x, y, z (intensity, ring,
padding) are skipped. ``datatype`` codes are the message's: INT8 = 1, UINT8 = 2, INT16 = 3,
UINT16 = 4, INT32 = 5, UINT32 = 6, FLOAT32 = 7, FLOAT64 = 8.

>>> pts = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], dtype=np.float32)
>>> cloud = to_pointcloud2(pts, intensity=np.array([7.0, 8.0], dtype=np.float32), point_step=32)
>>> cloud["point_step"], [f["name"] for f in cloud["fields"]]
(32, ['x', 'y', 'z', 'intensity'])
>>> xyz_of(cloud).tolist()
[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
"""

from __future__ import annotations

import base64
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .codec import decode_data
from .errors import InvalidRequestError, PayloadTooLargeError

__all__ = ["DATATYPES", "xyz_of", "point_count", "to_pointcloud2"]

DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
"""PointField datatype code -> numpy type (without byte order)."""

_KEYS = {"fields", "point_step", "row_step", "height", "width", "is_bigendian", "is_dense", "data", "header"}
_REQUIRED = ("fields", "point_step", "row_step", "height", "width", "data")


def _int(cloud: Mapping[str, Any], key: str, minimum: int = 0) -> int:
    v = cloud[key]
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
        raise InvalidRequestError(f"`cloud.{key}` must be an integer >= {minimum}, got {v!r}", field=f"cloud.{key}")
    return v


def _check_keys(cloud: Any) -> None:
    if not isinstance(cloud, Mapping):
        raise InvalidRequestError(f"`cloud` must be a PointCloud2 map, got {type(cloud).__name__}", field="cloud")
    unknown = sorted(str(k) for k in cloud if k not in _KEYS)
    if unknown:
        raise InvalidRequestError(f"unknown `cloud` key(s): {', '.join(unknown)}", field=f"cloud.{unknown[0]}")
    for k in _REQUIRED:
        if k not in cloud:
            raise InvalidRequestError(f"`cloud.{k}` is required", field=f"cloud.{k}")


def point_count(cloud: Mapping[str, Any]) -> int:
    """``height * width`` of a PointCloud2 map (validated integers)."""
    _check_keys(cloud)
    return _int(cloud, "height") * _int(cloud, "width")


def xyz_of(cloud: Mapping[str, Any], *, max_points: int | None = None) -> NDArray[np.float64]:
    """The (N, 3) float64 x, y, z of a PointCloud2 map, N = height * width, in row-major order.

    Raises
    ------
    InvalidRequestError
        Missing x/y/z, an unknown datatype, a field outside ``point_step``, a ``row_step``
        shorter than ``width * point_step``, or ``len(data) != height * row_step``.
    PayloadTooLargeError
        More than `max_points` points (code ``too_many_points``).
    """
    n = point_count(cloud)
    if max_points is not None and n > max_points:
        raise PayloadTooLargeError(f"the cloud has {n} points, more than the limit of {max_points}",
                                   field="cloud", code="too_many_points")
    height, width = _int(cloud, "height"), _int(cloud, "width")
    step, row_step = _int(cloud, "point_step", 1), _int(cloud, "row_step")
    big = cloud.get("is_bigendian", False)
    if not isinstance(big, bool):
        raise InvalidRequestError("`cloud.is_bigendian` must be a boolean", field="cloud.is_bigendian")
    fields = cloud["fields"]
    if not isinstance(fields, list):
        raise InvalidRequestError("`cloud.fields` must be a list of {name, offset, datatype, count}",
                                  field="cloud.fields")
    layout: dict[str, tuple[int, np.dtype]] = {}
    for i, f in enumerate(fields):
        where = f"cloud.fields.{i}"
        if not isinstance(f, Mapping) or not {"name", "offset", "datatype"} <= set(f) \
                or not set(f) <= {"name", "offset", "datatype", "count"}:
            raise InvalidRequestError(f"`{where}` must be a map {{name, offset, datatype, count}}", field=where)
        name, offset, code, count = f["name"], f["offset"], f["datatype"], f.get("count", 1)
        if not isinstance(name, str):
            raise InvalidRequestError(f"`{where}.name` must be a string", field=f"{where}.name")
        if code not in DATATYPES or isinstance(code, bool):
            raise InvalidRequestError(f"`{where}.datatype` must be one of {sorted(DATATYPES)}, got {code!r}",
                                      field=f"{where}.datatype")
        for key, v in (("offset", offset), ("count", count)):
            if not isinstance(v, int) or isinstance(v, bool) or v < (0 if key == "offset" else 1):
                raise InvalidRequestError(f"`{where}.{key}` must be an integer >= "
                                          f"{0 if key == 'offset' else 1}, got {v!r}", field=f"{where}.{key}")
        dt = np.dtype(("<" if not big else ">") + DATATYPES[code])
        if offset + dt.itemsize * count > step:
            raise InvalidRequestError(f"field {name!r} ends at byte {offset + dt.itemsize * count}, past "
                                      f"point_step {step}", field=f"{where}.offset")
        if name in ("x", "y", "z"):
            if name in layout:
                raise InvalidRequestError(f"field {name!r} appears twice", field=where)
            layout[name] = (offset, dt)
    missing = [c for c in "xyz" if c not in layout]
    if missing:
        raise InvalidRequestError(f"`cloud.fields` lacks {', '.join(missing)}", field="cloud.fields")
    if height > 0 and row_step < width * step:
        raise InvalidRequestError(f"`cloud.row_step` ({row_step}) is less than width * point_step "
                                  f"({width * step})", field="cloud.row_step")
    data = decode_data(cloud["data"], "cloud.data")
    if len(data) != height * row_step:
        raise InvalidRequestError(f"`cloud.data` has {len(data)} bytes, height * row_step is {height * row_step}",
                                  field="cloud.data")
    raw = np.frombuffer(data, dtype=np.uint8)
    rows = raw.reshape(height, row_step)[:, : width * step] if height else raw[:0].reshape(0, 0)
    records = np.ascontiguousarray(rows).reshape(height * width, step) if n else np.empty((0, step), np.uint8)
    out = np.empty((n, 3), dtype=np.float64)
    for k, c in enumerate("xyz"):
        offset, dt = layout[c]
        col = np.ascontiguousarray(records[:, offset: offset + dt.itemsize]).view(dt).reshape(n)
        out[:, k] = col
    return out


def to_pointcloud2(points: ArrayLike, *, intensity: ArrayLike | None = None, point_step: int | None = None,
                   dtype: str = "<f4", height: int = 1, row_padding: int = 0, is_bigendian: bool = False,
                   binary: bool = True) -> dict[str, Any]:
    """A PointCloud2 map of (N, 3) points (for clients and tests), fields x, y, z [, intensity].

    ``point_step`` larger than the fields adds padding after them; ``row_padding`` adds bytes
    at the end of each of the ``height`` rows (N must divide by `height`).
    """
    p = np.asarray(points, dtype=np.float64)
    n = p.shape[0]
    if n % height:
        raise ValueError(f"{n} points do not fill {height} rows")
    base = np.dtype(dtype).newbyteorder(">" if is_bigendian else "<")
    code = {np.dtype("f4").num: 7, np.dtype("f8").num: 8}[np.dtype(dtype).num]
    names = ["x", "y", "z"] + (["intensity"] if intensity is not None else [])
    size = base.itemsize * len(names)
    step = size if point_step is None else point_step
    if step < size:
        raise ValueError(f"point_step {step} < {size} bytes of fields")
    rec = np.dtype({"names": names, "formats": [base] * len(names),
                    "offsets": [base.itemsize * i for i in range(len(names))], "itemsize": step})
    arr = np.zeros(n, dtype=rec)
    for k, c in enumerate("xyz"):
        arr[c] = p[:, k]
    if intensity is not None:
        arr["intensity"] = np.asarray(intensity, dtype=np.float64)
    width = n // height
    rows = arr.view(np.uint8).reshape(height, width * step)
    data = np.concatenate([rows, np.zeros((height, row_padding), np.uint8)], axis=1).tobytes()
    return {
        "height": height, "width": width,
        "fields": [{"name": nm, "offset": base.itemsize * i, "datatype": code, "count": 1}
                   for i, nm in enumerate(names)],
        "is_bigendian": is_bigendian, "point_step": step, "row_step": width * step + row_padding,
        "data": data if binary else base64.b64encode(data).decode("ascii"), "is_dense": True,
    }
