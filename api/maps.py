"""The wire contract of terrain maps (``/v1/maps``): requests, answers and their validation.

A map is a server-side :class:`sre.TerrainMap`: scans posted to it are fused into one
rolling, robot-centred cost map (SPEC §9). Its grid, robot and parameters are fixed when it
is created; each scan carries the same scan fields as ``POST /v1/analyze`` plus a required
``stamp``.

Create (``POST /v1/maps``)::

    grid      {size: [x, y] [m], resolution [m], yaw_bins, ...}; default 20 m x 20 m at 0.1 m, 16 bins
    robot     modes, as for /v1/analyze; default the humanoid (walk, crawl)
    params    analysis and fusion parameters by name (GET /v1/info lists them)
    sensor    the scans' sensor model (sre.sensors), as for /v1/analyze; default estimated per scan
    frame_id  the world frame of every pose sent to this map; default "world"

Add a scan (``POST /v1/maps/{id}/scans``)::

    points | cloud, pose, sensor_to_base, direction, sensor   as for /v1/analyze
    stamp     required: seconds, or {sec, nanosec}; scans must come in stamp order
    layers    the map layers to return with the summary; default none
    frame_id  if given, must be the map's

Answers (:func:`build_map_answer`)::

    version, id, frame_id, stamp [s], stamp_origin [s], scans, grid, known_cells,
    layer_names, layers {name: array} (those asked for), and after a scan also
    recommended_mode, modes (the scan's own ellipses) and timings_ms

>>> req = parse_scan_request({"points": {"dtype": "<f8", "shape": [1, 3], "data": bytes(24)}, "stamp": {"sec": 2,
...                           "nanosec": 500000000}}, max_points=10, frame="world")
>>> req.stamp, req.points.shape
(2.5, (1, 3))
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Mapping

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator

from sre.errors import InvalidParameterError
from sre.sensors import get_sensor

from .codec import encode_array, plain
from .errors import InvalidRequestError
from .schema import (AnalyzeRequest, Grid, GridMeta, ModeSummary, Params, Robot, ScanRequest, SensorName, Stamp,
                     _first_error)
from .schema import integral_settings, parse_request

__all__ = ["MapCreateRequest", "MapScanRequest", "MapAnswer", "MapCreate", "MapScan", "parse_create_request",
           "parse_scan_request", "build_map_answer", "stamp_seconds", "valid_map_id", "MAP_ID_PATTERN",
           "MAP_SCAN_FIELDS", "openapi_components"]

MAP_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
"""Map ids: 1-64 letters, digits, ``_`` or ``-`` (safe in a URL path and a file name)."""

MAP_SCAN_FIELDS = ("points", "cloud", "pose", "sensor_to_base", "direction", "layers", "frame_id", "sensor")
"""The fields of a map scan taken as they are from :class:`~api.schema.AnalyzeRequest` (plus ``stamp``)."""

_SET_AT_CREATION = ("grid", "robot", "params")
_ID = re.compile(MAP_ID_PATTERN)
_STRICT = ConfigDict(extra="forbid", strict=True)


class MapCreateRequest(BaseModel):
    """Body of ``POST /v1/maps`` (every field optional: ``{}`` makes a default map)."""

    model_config = _STRICT
    grid: Grid | None = Field(None, description="Layer grid of the map; default 20 m x 20 m at 0.1 m, 16 yaw bins.")
    robot: Robot | None = None
    params: Params | None = None
    sensor: SensorName | None = Field(None, description="The sensor model of the map's scans (as for /v1/analyze); "
                                      "a scan may name another.")
    frame_id: str | None = Field(None, min_length=1, description="World frame of the poses; default 'world'.")


def _scan_model() -> type[BaseModel]:
    fields: dict[str, Any] = {name: (AnalyzeRequest.model_fields[name].annotation, AnalyzeRequest.model_fields[name])
                              for name in MAP_SCAN_FIELDS}
    fields["stamp"] = (Stamp, Field(description="Acquisition time: seconds, or {sec, nanosec}. Required; scans "
                                                "older than the map's newest are refused (409 stale_scan)."))
    fields["layers"] = (list[str] | None, Field(None, description="Map layers to return (default none; "
                                                                  "GET /v1/maps/{id} returns all)."))

    def one_source(self: Any) -> Any:
        if (self.points is None) == (self.cloud is None):
            raise ValueError("give exactly one of `points` and `cloud`")
        return self

    return create_model("MapScanRequest", __config__=_STRICT, __doc__="Body of ``POST /v1/maps/{id}/scans``.",
                        __validators__={"_one_source": model_validator(mode="after")(one_source)}, **fields)


MapScanRequest = _scan_model()


class MapAnswer(BaseModel):
    """Answer of the map endpoints (msgpack unless ``Accept: application/json``)."""

    version: str = Field(description="Server (sre) version.")
    id: str
    frame_id: str
    stamp: float | None = Field(description="Stamp of the newest scan applied [s]; null before the first.")
    stamp_origin: float | None = Field(description="Stamp of the first scan [s]; `last_seen` is relative to it.")
    scans: int = Field(description="Scans applied.")
    grid: GridMeta
    known_cells: int
    layer_names: list[str] = Field(description="Every layer of this map.")
    layers: dict[str, Any] = Field(description="Layer name -> array, as in /v1/analyze's answer, plus "
                                   "observed_count (<u2) and last_seen (<f4 [s], NaN never seen).")
    recommended_mode: str | None = Field(None, description="After a scan: the scan's own recommendation.")
    modes: list[ModeSummary] | None = Field(None, description="After a scan: the scan's own ellipses (SPEC §7).")
    timings_ms: dict[str, float] | None = Field(None, description="After a scan: queue, decode, analysis, observe, "
                                                "fuse, layers, encode [ms].")


@dataclass(frozen=True)
class MapCreate:
    """A validated create request (the values :meth:`sre.TerrainMap.from_spec` takes)."""

    grid: Mapping[str, Any] | None
    robot: Any
    params: Mapping[str, Any] | None
    sensor: str | None
    frame_id: str


@dataclass(frozen=True)
class MapScan:
    """A validated scan for a map: the decoded scan and its stamp [s]."""

    scan: ScanRequest
    stamp: float

    @property
    def points(self) -> Any:
        return self.scan.points


def valid_map_id(value: str) -> bool:
    """Whether `value` matches :data:`MAP_ID_PATTERN`.

    >>> valid_map_id("3f2a-B_9"), valid_map_id("../etc"), valid_map_id("")
    (True, False, False)
    """
    return isinstance(value, str) and _ID.fullmatch(value) is not None


def stamp_seconds(stamp: Any, field: str = "stamp") -> float:
    """A wire stamp (seconds, or ``{sec, nanosec}``) in seconds.

    >>> stamp_seconds(3), stamp_seconds({"sec": 1, "nanosec": 250000000})
    (3.0, 1.25)
    """
    if isinstance(stamp, Mapping):
        if set(stamp) != {"sec", "nanosec"} or not all(isinstance(v, int) and not isinstance(v, bool)
                                                       for v in stamp.values()):
            raise InvalidRequestError("`stamp` as a map must be {sec: int, nanosec: int}", field=field)
        if not 0 <= stamp["nanosec"] < 1_000_000_000:
            raise InvalidRequestError("`stamp.nanosec` must be in [0, 1e9)", field=f"{field}.nanosec")
        return float(stamp["sec"]) + stamp["nanosec"] * 1e-9
    if isinstance(stamp, bool) or not isinstance(stamp, (int, float)) or not math.isfinite(stamp):
        raise InvalidRequestError(f"`stamp` must be a finite number of seconds or {{sec, nanosec}}, got {stamp!r}",
                                  field=field)
    return float(stamp)


def _check_map(obj: Any, model: type[BaseModel]) -> None:
    if not isinstance(obj, Mapping):
        raise InvalidRequestError(f"the body must be a map, got {type(obj).__name__}", field=None)
    if model is MapScanRequest:
        fixed = [k for k in _SET_AT_CREATION if k in obj]
        if fixed:
            raise InvalidRequestError(f"`{fixed[0]}` is fixed when the map is created (POST /v1/maps); a scan "
                                      "carries only the scan fields and its stamp", field=fixed[0])
    try:
        model.model_validate(obj)
    except ValidationError as exc:
        raise _first_error(exc, obj) from exc


def parse_create_request(obj: Any) -> MapCreate:
    """Validate a decoded ``POST /v1/maps`` body (the grid, robot and params values are checked by sre)."""
    _check_map(obj, MapCreateRequest)
    sensor = obj.get("sensor")
    if sensor is not None:
        try:
            sensor = get_sensor(sensor).name
        except InvalidParameterError as exc:
            raise InvalidRequestError(str(exc), field="sensor") from exc
    params, grid = integral_settings(obj.get("params"), obj.get("grid"))
    return MapCreate(grid=grid, robot=obj.get("robot"), params=params, sensor=sensor,
                     frame_id=obj.get("frame_id") or "world")


def parse_scan_request(obj: Any, *, max_points: int, frame: str) -> MapScan:
    """Validate a decoded ``POST /v1/maps/{id}/scans`` body for a map whose world frame is `frame`.

    Raises
    ------
    InvalidRequestError
        Schema violations, a field fixed at creation, a missing or bad stamp, another frame.
    PayloadTooLargeError
        More than `max_points` points.
    """
    _check_map(obj, MapScanRequest)
    if obj.get("frame_id") not in (None, frame):
        raise InvalidRequestError(f"`frame_id` {obj['frame_id']!r} is not this map's frame {frame!r}",
                                  field="frame_id")
    scan = parse_request(obj, max_points=max_points)
    return MapScan(scan=scan, stamp=stamp_seconds(obj["stamp"]))


def build_map_answer(*, version: str, map_id: str, frame_id: str, summary: Mapping[str, Any],
                     layer_names: list[str], layers: Mapping[str, Any], binary: bool,
                     scan: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The answer map (plain Python, arrays encoded), keys in the contract's order.

    ``summary`` is :meth:`sre.TerrainMap.summary`; ``scan`` (after a scan) holds
    ``recommended_mode``, ``modes`` and ``timings_ms``.
    """
    out = {"version": version, "id": map_id, "frame_id": frame_id, "stamp": summary["stamp"],
           "stamp_origin": summary["stamp_origin"], "scans": summary["scans"],
           "grid": plain({**summary["grid"], "frame": frame_id}), "known_cells": summary["known_cells"],
           "layer_names": list(layer_names),
           "layers": {name: encode_array(arr, binary=binary) for name, arr in layers.items()}}
    if scan is not None:
        out["recommended_mode"] = scan.get("recommended_mode")
        out["modes"] = plain(scan.get("modes", []))
        out["timings_ms"] = {k: round(float(v), 3) for k, v in scan.get("timings_ms", {}).items()
                             if math.isfinite(float(v))}
    return out


def openapi_components() -> dict[str, Any]:
    """JSON schemas of the map models, for ``#/components/schemas``."""
    from pydantic.json_schema import models_json_schema

    _, top = models_json_schema([(m, "validation") for m in (MapCreateRequest, MapScanRequest, MapAnswer)],
                                ref_template="#/components/schemas/{model}")
    return top.get("$defs", {})
