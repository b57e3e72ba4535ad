"""The versioned (``/v1``) request and response schemas, and their validation.

The pydantic models are the contract: the server validates requests with them and
publishes them in its OpenAPI schema (``/openapi.json``, ``/docs``); the Python client
builds requests and reads answers with the same module. Bodies are msgpack (primary) or
JSON; arrays use the codec of :mod:`api.codec`.

Request (``POST /v1/analyze``)::

    points          {dtype: "<f4" | "<f8", shape: [N, k >= 3], data}   x, y, z [m], sensor frame
    cloud           sensor_msgs/PointCloud2 map (instead of points)     see api.pointcloud2
    pose            T_world_base: {position, orientation: [qx, qy, qz, qw]} | {position, rpy} | {matrix}
    sensor_to_base  T_base_sensor, same forms; both default identity
    direction       heading of motion, world yaw [rad]; default the base's yaw
    robot           {modes: [...]} or a list of modes (name, size | extents_min/extents_max, limits)
    params          analysis parameters by name (GET /v1/info lists them)
    sensor          the sensor model by name ("vlp16", "hdl64", "os1_128", ...; sre.sensors); default estimated
    grid            {size: [x, y] [m], resolution [m], yaw_bins, ...}
    layers          names of the layers to return; default all
    stamp, frame_id echoed back (stamp: seconds, or {sec, nanosec}); frame_id names the pose's frame

Response::

    version, stamp, frame_id, stats (the core report), modes, recommended_mode,
    grid {frame, resolution, origin, shape, yaw_bins}, layers {name: array}, timings_ms

>>> req = parse_request({"points": {"dtype": "<f8", "shape": [1, 3], "data": bytes(24)}}, max_points=10)
>>> req.points.shape, req.analyze_kwargs()["pose"]
((1, 3), None)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Mapping

from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    NonNegativeInt,
    ValidationError,
    WithJsonSchema,
    model_validator,
)

from sre.layers import MAX_CELLS, GridSpec
from sre.errors import InvalidParameterError
from sre.params import PARAM_DOCS
from sre.params import Params as AnalysisParams
from sre.robot import Mode
from sre.sensors import SENSOR_NAMES, get_sensor

from ._schema_bounds import field_schemas

from .codec import POINT_DTYPES, decode_array, decode_data, encode_array, plain
from .errors import ERROR_CODES, InvalidRequestError, PayloadTooLargeError
from .pointcloud2 import point_count, xyz_of

__all__ = [
    "API_VERSION", "ArrayObject", "PointsArray", "PointField", "PointCloud2", "AnalyzeRequest",
    "AnalyzeResponse", "ErrorBody", "ScanRequest", "parse_request", "check_point_count", "check_layers", "build_response",
    "decode_response", "openapi_components",
]

API_VERSION = "v1"
"""Version of this contract; the server serves it under ``/v1``."""


def _data(value: Any) -> bytes:
    return decode_data(value, "data")


WireBytes = Annotated[bytes, BeforeValidator(_data), WithJsonSchema(
    {"type": "string", "format": "byte",
     "description": "Raw little-endian C-order bytes: a msgpack bin in msgpack, base64 (RFC 4648) in JSON."})]

_STRICT = ConfigDict(extra="forbid", strict=True)


def _integral(value: Any) -> Any:
    """An integral float (3.0) as an int: JSON Schema's ``integer`` accepts it, and so does the server."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


def _int(ge: int, le: int | None = None) -> Any:
    """An integer in [ge, le] that also accepts an integral float (the bounds appear in the JSON schema)."""
    return Annotated[int, Field(ge=ge, le=le), BeforeValidator(_integral)]


class ArrayObject(BaseModel):
    """An n-d array: ``dtype`` (numpy type string), ``shape`` (C order) and ``data``."""

    model_config = _STRICT
    dtype: str = Field(description="numpy type string with byte order: '<f4', '<f8', '|u1', ...",
                       examples=["<f4"])
    shape: list[NonNegativeInt] = Field(description="Dimensions, C (row-major) order.", examples=[[2, 3]])
    data: WireBytes


_POINTS_SHAPE_SCHEMA = {
    "type": "array", "minItems": 2, "maxItems": 2, "items": {"type": "integer", "minimum": 0},
    "prefixItems": [{"type": "integer", "minimum": 1, "description": "N, the number of points"},
                    {"type": "integer", "minimum": 3, "description": "k >= 3 columns: x, y, z, then any"}],
    "description": "[N, k]: N points of k >= 3 columns. `data` must then hold exactly N * k * itemsize bytes "
                   "(itemsize 4 for '<f4', 8 for '<f8'), which JSON Schema cannot express.",
    "examples": [[2, 3]]}


class PointsArray(ArrayObject):
    """The scan: (N, k >= 3) x, y, z [m] (extra columns ignored) in the sensor frame.

    ``len(data)`` must be ``N * k * itemsize`` bytes (before base64): a rule between fields that
    JSON Schema cannot state, so it is in the descriptions and checked by the server (422).
    """

    dtype: Literal["<f4", "<f8"] = Field(description="'<f4' or '<f8' (little-endian float).")
    shape: Annotated[list[_int(0)], WithJsonSchema(_POINTS_SHAPE_SCHEMA)]
    data: Annotated[bytes, BeforeValidator(_data), WithJsonSchema(
        {"type": "string", "format": "byte",
         "description": "N * k * itemsize raw little-endian C-order bytes (row-major: x, y, z, ... of point 0 "
                        "first): a msgpack bin in msgpack, base64 (RFC 4648) in JSON."})]


UINT32_MAX = 2**32 - 1
"""PointCloud2's sizes and offsets are uint32 in ROS; so they are here."""
Uint32 = _int(0, UINT32_MAX)


class PointField(BaseModel):
    """One ``sensor_msgs/PointField``."""

    model_config = _STRICT
    name: str
    offset: Uint32 = Field(description="Byte offset within a point; offset + size must fit in point_step.")
    datatype: Annotated[Literal[1, 2, 3, 4, 5, 6, 7, 8], BeforeValidator(_integral)] = Field(
        description="INT8=1, UINT8=2, INT16=3, UINT16=4, INT32=5, UINT32=6, FLOAT32=7, FLOAT64=8.")
    count: _int(1, UINT32_MAX) = 1


_XYZ_FIELDS = {"allOf": [{"contains": {"type": "object", "required": ["name"], "properties": {"name": {"const": c}}}}
                         for c in "xyz"]}


class PointCloud2(BaseModel):
    """A ``sensor_msgs/PointCloud2`` as a map (a ROS node forwards the message as is)."""

    model_config = _STRICT
    header: dict[str, Any] | None = Field(None, description="Ignored; use the request's stamp and frame_id.")
    height: _int(1, UINT32_MAX)
    width: _int(1, UINT32_MAX)
    fields: list[PointField] = Field(description="Must include x, y and z (FLOAT32 or FLOAT64 or integers).",
                                     json_schema_extra=_XYZ_FIELDS)
    is_bigendian: bool = False
    point_step: _int(1, UINT32_MAX) = Field(description="Bytes per point (fields plus padding).")
    row_step: Uint32 = Field(description="Bytes per row, >= width * point_step; `data` holds height * row_step "
                             "bytes.")
    data: WireBytes
    is_dense: bool = False


def _pose_schema() -> dict[str, Any]:
    vec = lambda n, what: {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,  # noqa: E731
                           "description": what}
    pos = vec(3, "x, y, z [m]")
    return {"description": "A rigid transform; default identity. Quaternions (x, y, z, w) within 1 % of unit "
                           "length are normalised; rpy = [roll, pitch, yaw] [rad], R = Rz(yaw) Ry(pitch) Rx(roll).",
            "oneOf": [
                {"type": "object", "additionalProperties": False,
                 "properties": {"position": pos, "orientation": vec(4, "quaternion qx, qy, qz, qw")}},
                {"type": "object", "additionalProperties": False,
                 "properties": {"position": pos, "rpy": vec(3, "roll, pitch, yaw [rad]")}},
                {"type": "object", "additionalProperties": False, "required": ["matrix"],
                 "properties": {"matrix": {"type": "array", "minItems": 4, "maxItems": 4,
                                           "items": vec(4, "row")}}},
            ]}


def _mode_schema() -> dict[str, Any]:
    vec3 = lambda what, **kw: {"type": "array", "items": {"type": "number", **kw},  # noqa: E731
                               "minItems": 3, "maxItems": 3, "description": what}
    props: dict[str, Any] = {"name": {"type": "string", "minLength": 1, "pattern": "^[^/]*$",
                                      "description": "Unique within the robot; no '/' (it names layers)."},
                             "size": vec3("length, width, height [m]; centred in x, y, from z = 0",
                                          exclusiveMinimum=0),
                             "extents_min": vec3("body min corner, base frame [m]"),
                             "extents_max": vec3("body max corner, base frame [m]; > extents_min on every axis")}
    limits = field_schemas(lambda **kw: Mode(**{"name": "m", "extents_min": (-1.0, -1.0, 0.0),
                                                "extents_max": (1.0, 1.0, 1.0), **kw}), Mode,
                           skip=("name", "extents_min", "extents_max"))
    for f in dataclasses.fields(Mode):
        if f.name not in props:
            props[f.name] = {**limits[f.name], "default": f.default}
    extents = [{"required": ["extents_min"]}, {"required": ["extents_max"]}]
    return {"type": "object", "additionalProperties": False, "required": ["name"], "properties": props,
            "oneOf": [{"required": ["size"], "not": {"anyOf": extents}},
                      {"required": ["extents_min", "extents_max"], "not": {"required": ["size"]}}]}


def _params_schema() -> dict[str, Any]:
    # plane_cell is probed on a tiny box: its own bound (> 0), not the plane's cell limit (a rule with d_box)
    bounds = field_schemas(lambda **kw: AnalysisParams(**kw), AnalysisParams,
                           companions={"r_max": {"r_min": 0.0}, "plane_cell": {"h_box": 1e-12, "w_box": 1e-12}})
    props = {}
    for name, d in PARAM_DOCS.items():
        unit = f" [{d['unit']}]" if d["unit"] else ""
        props[name] = {**bounds.get(name, {}), "description": f"{d['doc']}{unit} ({d['spec']})",
                       "default": d["default"]}
    return {"type": "object", "additionalProperties": False, "properties": props,
            "description": "Analysis parameters by name; unknown names are a 422. Rules between two parameters "
                           "(r_min < r_max; fov_deg + head_tilt_range_deg < 180 unless h_box is set) are checked "
                           "by the server."}


MAX_GRID_SIDE_M = MAX_CELLS * 10.0
"""Longest grid side [m]: even at the coarsest resolution (10 m) a longer side exceeds sre's cell limit."""


def _grid_schema() -> dict[str, Any]:
    props = field_schemas(lambda **kw: GridSpec.from_mapping(kw), GridSpec,
                          companions={"max_clearance": {"clearance_gap": 0.0}})
    side = {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_GRID_SIDE_M}
    size = {"type": "array", "items": side, "minItems": 2, "maxItems": 2,
            "description": "[x, y] side lengths [m] (or one number: a square)"}
    props["size"] = {"oneOf": [size, side]}
    for key in ("size_x", "size_y"):
        props[key] = {**props[key], "maximum": MAX_GRID_SIDE_M}
    return {"type": "object", "additionalProperties": False, "properties": props,
            "not": {"required": ["size"], "anyOf": [{"required": ["size_x"]}, {"required": ["size_y"]}]},
            "description": "Layer grid: size [x, y] [m] (or size_x, size_y), resolution [m], yaw_bins, and the "
                           "thresholds GET /v1/info lists under defaults.grid. The server also checks: at most "
                           f"{MAX_CELLS} cells, clearance_gap < max_clearance, sample_spacing within "
                           "[resolution/8, resolution]."}


Pose = Annotated[dict[str, Any] | list[list[float]], WithJsonSchema(_pose_schema())]
Robot = Annotated[dict[str, Any] | list[dict[str, Any]], WithJsonSchema(
    {"description": "Locomotion modes in order of preference; default the paper's humanoid (walk, crawl).",
     "oneOf": [{"type": "object", "additionalProperties": False, "required": ["modes"],
                "properties": {"modes": {"type": "array", "items": _mode_schema(), "minItems": 1}}},
               {"type": "array", "items": _mode_schema(), "minItems": 1}]})]
def _integer_keys(schema: Mapping[str, Any]) -> frozenset[str]:
    return frozenset(k for k, v in schema["properties"].items() if v.get("type") in ("integer", ["integer", "null"]))


_PARAMS_SCHEMA, _GRID_SCHEMA = _params_schema(), _grid_schema()
_PARAMS_INTS, _GRID_INTS = _integer_keys(_PARAMS_SCHEMA), _integer_keys(_GRID_SCHEMA)


def _integral_keys(obj: Mapping[str, Any] | None, keys: frozenset[str]) -> Mapping[str, Any] | None:
    """`obj` with integral floats of integer-typed `keys` as ints (sre checks for int)."""
    if obj is None or not any(isinstance(obj.get(k), float) for k in keys):
        return obj
    return {k: _integral(v) if k in keys else v for k, v in obj.items()}


def integral_settings(params: Mapping[str, Any] | None,
                      grid: Mapping[str, Any] | None) -> tuple[Mapping[str, Any] | None, Mapping[str, Any] | None]:
    """`params` and `grid` with integral floats of their integer-typed keys (3.0) as ints, as JSON Schema allows."""
    return _integral_keys(params, _PARAMS_INTS), _integral_keys(grid, _GRID_INTS)


Params = Annotated[dict[str, Any], WithJsonSchema(_PARAMS_SCHEMA)]
Grid = Annotated[dict[str, Any], WithJsonSchema(_GRID_SCHEMA)]
SensorName = Annotated[str, WithJsonSchema(
    {"type": "string", "enum": list(SENSOR_NAMES),
     "description": "The sensor model (sre.sensors): its range limits, noise and field of view, and the sampling "
                    "the range-adaptive mesh expects; params given explicitly win. Case, dashes and underscores are "
                    "ignored ('OS1-128' is 'os1_128'). Default: the rings and azimuth step are estimated from the "
                    "returns; stats.sensor says which model was used and what was estimated."})]
Stamp = Annotated[float | int | dict[str, _int(-2**63, 2**63 - 1)], WithJsonSchema(
    {"description": "Echoed: seconds (number) or {sec, nanosec} (64-bit integers).",
     "oneOf": [{"type": "number"}, {"type": "object", "additionalProperties": {
         "type": "integer", "minimum": -2**63, "maximum": 2**63 - 1}}]})]


class AnalyzeRequest(BaseModel):
    """Body of ``POST /v1/analyze``: one scan and how to analyse it."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"oneOf": [
        {"required": ["points"], "properties": {"points": {"type": "object"}}},
        {"required": ["cloud"], "properties": {"cloud": {"type": "object"}}}]})
    points: PointsArray | None = Field(None, description="Required unless `cloud` is given.")
    cloud: PointCloud2 | None = None
    pose: Pose | None = Field(None, description="T_world_base (the IMU's roll and pitch included).")
    sensor_to_base: Pose | None = Field(None, description="T_base_sensor.")
    direction: float | int | None = Field(None, description="Direction of motion, world yaw [rad].")
    robot: Robot | None = None
    params: Params | None = None
    sensor: SensorName | None = None
    grid: Grid | None = None
    layers: list[str] | None = Field(None, description="Names of the layers to return (default all), each once; "
                                     "GET /v1/info lists them (feasible/<m>, cost/<m> follow the robot's modes).",
                                     json_schema_extra={"uniqueItems": True})
    stamp: Stamp | None = None
    frame_id: str | None = Field(None, description="Name of the pose's (world) frame; default 'world'.")

    @model_validator(mode="after")
    def _one_source(self) -> "AnalyzeRequest":
        if (self.points is None) == (self.cloud is None):
            raise ValueError("give exactly one of `points` and `cloud`")
        return self


class GridMeta(BaseModel):
    frame: str
    resolution: float = Field(description="[m/cell]")
    origin: list[float] = Field(description="[x, y] of the outer corner of cell (0, 0) [m]")
    shape: list[int] = Field(description="[rows, cols]; row = y, column = x")
    yaw_bins: int = Field(description="Heading bins of feasible/<mode>; bin 0 faces +x")


class ModeSummary(BaseModel):
    name: str
    feasible: bool
    ellipse: dict[str, Any] | None
    score: dict[str, float] | None = Field(description="S = F - A - G and its terms (SPEC §7)")
    candidates: int


class AnalyzeResponse(BaseModel):
    """Answer of ``POST /v1/analyze`` (msgpack unless ``Accept: application/json``)."""

    version: str = Field(description="Server (sre) version.")
    stamp: Stamp | None
    frame_id: str
    stats: dict[str, Any] = Field(description="The core report: points, mesh, centroid_mesh, slope, roughness, "
                                  "roughness_paper, virtual_plane, modes, recommended_mode, sensor, timings_ms.")
    modes: list[ModeSummary]
    recommended_mode: str | None
    grid: GridMeta | None
    layers: dict[str, ArrayObject] = Field(description="Layer name -> array; float layers are <f4 with NaN = "
                                           "unknown, feasible/<m> is |u1 (yaw_bins, rows, cols).")
    timings_ms: dict[str, float] = Field(description="Core stages plus queue, decode and encode [ms].")


class ErrorDetail(BaseModel):
    code: str = Field(description="One of: " + ", ".join(ERROR_CODES) + " (api/errors.py).")
    message: str
    field: str | None = Field(None, description="The offending request key, dotted (e.g. pose.orientation).")


class ErrorBody(BaseModel):
    """Every error answer, in the request's format."""

    error: ErrorDetail


@dataclass(frozen=True)
class ScanRequest:
    """A validated request: numpy points plus the keyword arguments of :func:`sre.analyze`."""

    points: NDArray[Any]                 # (N, k >= 3), read-only view of the body's bytes
    pose: Any = None
    sensor_to_base: Any = None
    direction: float | None = None
    robot: Any = None
    params: Mapping[str, Any] | None = None
    grid: Mapping[str, Any] | None = None
    layers: tuple[str, ...] | None = None
    stamp: Any = None
    frame_id: str | None = None
    sensor: str | None = None            # a preset name of sre.sensors (checked)

    def analyze_kwargs(self) -> dict[str, Any]:
        """``sre.analyze(points, **kwargs)``'s keyword arguments."""
        return {"pose": self.pose, "sensor_to_base": self.sensor_to_base, "direction": self.direction,
                "robot": self.robot, "params": self.params, "grid": self.grid, "sensor": self.sensor}


def _field_path(obj: Any, loc: tuple[Any, ...], missing: bool) -> str | None:
    """The dotted request key of a pydantic error location (union-member tags in `loc` dropped)."""
    path, cur = [], obj
    for i, p in enumerate(loc):
        if isinstance(cur, Mapping) and isinstance(p, str) and p in cur:
            path.append(p)
            cur = cur[p]
        elif isinstance(cur, list) and isinstance(p, int) and 0 <= p < len(cur):
            path.append(str(p))
            cur = cur[p]
        elif missing and i == len(loc) - 1:
            path.append(str(p))
    return ".".join(path) or None


def _first_error(exc: ValidationError, obj: Any) -> InvalidRequestError:
    err = exc.errors(include_url=False)[0]
    field = _field_path(obj, tuple(err["loc"]), err["type"] == "missing")
    where = f"`{field}`: " if field else ""
    more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
    return InvalidRequestError(f"{where}{err['msg']}{more}", field=field)


def _check_grid_sides(grid: Mapping[str, Any] | None) -> None:
    """Sides beyond :data:`MAX_GRID_SIDE_M` never fit sre's cell limit (and overflow its cell count): a 422 here."""
    if not isinstance(grid, Mapping):
        return
    size = grid.get("size")
    sides = [("size", v) for v in (size if isinstance(size, list) else [size])] if size is not None else []
    sides += [(k, grid[k]) for k in ("size_x", "size_y") if k in grid]
    for key, v in sides:
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v > MAX_GRID_SIDE_M:
            raise InvalidRequestError(f"`grid.{key}` must be at most {MAX_GRID_SIDE_M:g} m (sre's "
                                      f"{MAX_CELLS} cells at 10 m resolution), got {v!r}", field=f"grid.{key}")


def check_point_count(n: int, max_points: int, *, field: str) -> None:
    """:class:`PayloadTooLargeError` (``too_many_points``) if `n` > `max_points`; `field` is ``points`` or ``cloud``."""
    if n > max_points:
        what = "`points` has" if field == "points" else "the cloud has"
        raise PayloadTooLargeError(f"{what} {n} points, more than the limit of {max_points}", field=field,
                                   code="too_many_points")


def parse_request(obj: Any, *, max_points: int) -> ScanRequest:
    """Validate a decoded body against :class:`AnalyzeRequest` and decode its points.

    Raises
    ------
    InvalidRequestError
        Not a map, schema violations, bad dtype, shape not (N, k >= 3), length mismatch of
        ``data``, layer names not unique.
    PayloadTooLargeError
        More than `max_points` points (code ``too_many_points``).
    """
    if not isinstance(obj, Mapping):
        raise InvalidRequestError(f"the body must be a map, got {type(obj).__name__}", field=None)
    if isinstance(obj.get("cloud"), Mapping):   # count before validating (and copying) the payload
        try:
            n = point_count(obj["cloud"])
        except InvalidRequestError:
            n = 0
        check_point_count(n, max_points, field="cloud")
    try:
        req = AnalyzeRequest.model_validate(obj)
    except ValidationError as exc:
        raise _first_error(exc, obj) from exc
    if req.points is not None:
        shape = req.points.shape
        if len(shape) != 2 or shape[1] < 3:
            raise InvalidRequestError(f"`points.shape` must be [N, k >= 3], got {shape}", field="points.shape")
        check_point_count(shape[0], max_points, field="points")
        points = decode_array({"dtype": req.points.dtype, "shape": shape, "data": req.points.data},
                              field="points", dtypes=POINT_DTYPES, ndim=2)
    else:
        assert req.cloud is not None
        points = xyz_of(req.cloud.model_dump(), max_points=max_points)
    if req.layers is not None and len(set(req.layers)) != len(req.layers):
        raise InvalidRequestError("`layers` has duplicate names", field="layers")
    _check_grid_sides(req.grid)
    sensor = None
    if req.sensor is not None:
        try:
            sensor = get_sensor(req.sensor).name
        except InvalidParameterError as exc:
            raise InvalidRequestError(str(exc), field="sensor") from exc
    direction = None if req.direction is None else float(req.direction)
    params, grid = integral_settings(req.params, req.grid)
    return ScanRequest(points=points, pose=req.pose, sensor_to_base=req.sensor_to_base, direction=direction,
                       robot=req.robot, params=params, grid=grid,
                       layers=None if req.layers is None else tuple(req.layers), stamp=req.stamp,
                       frame_id=req.frame_id, sensor=sensor)


def check_layers(requested: tuple[str, ...] | None, available: list[str]) -> list[str]:
    """The layer names to return, in the requested order (default: all, in `available` order).

    Raises
    ------
    InvalidRequestError
        A requested name is not a layer of this robot (``field="layers"``).
    """
    if requested is None:
        return list(available)
    unknown = [n for n in requested if n not in available]
    if unknown:
        raise InvalidRequestError(f"unknown layer(s): {', '.join(map(repr, unknown))}; layers for this robot: "
                                  f"{', '.join(available)}", field="layers")
    return list(requested)


def build_response(*, version: str, stamp: Any, frame_id: str | None, report: Mapping[str, Any],
                   grid: Mapping[str, Any] | None, layers: Mapping[str, NDArray[Any]],
                   timings_ms: Mapping[str, float], binary: bool) -> dict[str, Any]:
    """The answer map (plain Python, arrays encoded), keys in the contract's order."""
    return {
        "version": version,
        "stamp": plain(stamp),
        "frame_id": frame_id or "world",
        "stats": plain(report),
        "modes": plain(report.get("modes", [])),
        "recommended_mode": report.get("recommended_mode"),
        "grid": plain(grid) if grid is not None else None,
        "layers": {name: encode_array(arr, binary=binary) for name, arr in layers.items()},
        "timings_ms": {k: round(float(v), 3) for k, v in timings_ms.items() if math.isfinite(float(v))},
    }


def decode_response(obj: Mapping[str, Any]) -> dict[str, Any]:
    """An answer map with its layers decoded to numpy arrays (read-only views)."""
    out = dict(obj)
    out["layers"] = {name: decode_array(a, field=f"layers.{name}") for name, a in (obj.get("layers") or {}).items()}
    return out


def openapi_components(max_points: int | None = None) -> dict[str, Any]:
    """JSON schemas of the contract's models, for ``#/components/schemas``.

    With `max_points` (a server's limit), the schema says it too: ``points.shape[0]`` and each of
    ``cloud.height`` and ``cloud.width`` at most `max_points` (their product is checked by the server).
    """
    from pydantic.json_schema import models_json_schema

    _, top = models_json_schema([(m, "validation") for m in (AnalyzeRequest, AnalyzeResponse, ErrorBody)],
                                ref_template="#/components/schemas/{model}")
    defs = top.get("$defs", {})
    if max_points is not None:
        defs["PointsArray"]["properties"]["shape"]["prefixItems"][0]["maximum"] = max_points
        cloud = defs["PointCloud2"]["properties"]
        for key in ("height", "width"):
            cloud[key]["maximum"] = max_points
        cloud["height"]["description"] = f"Rows; height * width must be at most {max_points} (this server's limit)."
    return defs

