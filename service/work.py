"""The job a worker runs: decode + validate (:mod:`api`) -> :func:`sre.analyze` -> encode (:mod:`api`).

Everything CPU-bound happens here, in a worker process (or thread), so the event loop
only moves bytes: the body arrives as bytes and leaves as bytes. Jobs are plain picklable
dataclasses and top-level functions, as a ``spawn`` process pool needs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

import sre
from api import codec, schema
from api.errors import InvalidRequestError, PayloadTooLargeError
from api.peek import peek_request
from sre.errors import InvalidInputError
from sre.layers import LAYER_UNITS, GridSpec, layer_names
from sre.mapping import TerrainMap
from sre.robot import RobotProfile

from .memory import MODEL, MemoryModel

__all__ = ["Job", "JobResult", "run_job", "warm_up", "WARM_UP_GRID", "WARM_UP_SPACING_M", "estimate_job_bytes",
           "layer_bytes", "check_answer_size"]

WARM_UP_GRID = {"size": [20.0, 20.0], "resolution": 0.1, "yaw_bins": 16}
"""The warm-up's map: a typical one, so that the first request finds its working memory in place."""
WARM_UP_SPACING_M = 0.04
"""Point spacing of the warm-up's scan [m] (18,660 points: a working set like a 30k sweep's)."""


@dataclass(frozen=True, slots=True)
class Job:
    """One ``POST /v1/analyze``: the body as received and how to answer."""

    body: bytes
    media_type: str        # api.codec.MSGPACK or JSON: how to read the body
    response_type: str     # how to write the answer
    max_points: int
    max_answer_bytes: int
    queued_ms: float       # time spent waiting for a worker slot [ms]


@dataclass(frozen=True, slots=True)
class JobResult:
    """The encoded answer plus what the metrics need."""

    body: bytes
    media_type: str
    points: int                     # raw points of the scan
    timings_ms: dict[str, float]    # queue, decode, core stages, encode
    recommended_mode: str | None


def run_job(job: Job) -> JobResult:
    """Answer one request. Raises :class:`api.errors.APIError` or :class:`sre.InvalidInputError` on bad input.

    Extreme but finite values are the request's fault too, never a 500: an :class:`OverflowError`
    (e.g. a parameter of 1e308) is a 422; an allocation that cannot be made (a MemoryError, or
    numpy's "array is too big") is a 413 ``too_many_points`` (a virtual plane too large for its ``plane_cell`` is
    refused before that, as a parameter error: :class:`sre.params.Params`).
    """
    try:
        return _run_job(job)
    except OverflowError as exc:
        raise InvalidRequestError(f"a value of the request is too large to compute with ({exc}); use values "
                                  "of a physical size") from exc
    except (MemoryError, ValueError) as exc:
        if isinstance(exc, ValueError) and (isinstance(exc, InvalidInputError) or not any(
                m in str(exc) for m in ("array is too big", "Maximum allowed size exceeded"))):
            raise
        raise PayloadTooLargeError(
            "the analysis would need more memory than this server can give one request: send fewer points, a "
            "smaller `grid`, or `params` of a physical size (e.g. `plane_cell`, `d_box`)", field="params",
            code="too_many_points") from exc


def _run_job(job: Job) -> JobResult:
    t0 = time.perf_counter()
    request = schema.parse_request(codec.loads(job.body, job.media_type), max_points=job.max_points)
    names = schema.check_layers(request.layers, layer_names(RobotProfile.from_any(request.robot)))
    spec = GridSpec.from_mapping(request.grid)
    binary = job.response_type == codec.MSGPACK
    check_answer_size(layer_bytes(spec, names), binary, job.max_answer_bytes, request.grid is not None)
    decode_ms = (time.perf_counter() - t0) * 1e3

    analysis = sre.analyze(request.points, **request.analyze_kwargs())
    check_answer_size(sum(analysis.layers[n].nbytes for n in names), binary, job.max_answer_bytes,
                       request.grid is not None)

    t1 = time.perf_counter()
    grid = dict(analysis.grid) if analysis.grid is not None else None
    if grid is not None and request.frame_id:
        grid["frame"] = request.frame_id
    timings = {"queue": job.queued_ms, "decode": decode_ms, **analysis.report["timings_ms"]}
    answer = schema.build_response(
        version=sre.__version__, stamp=request.stamp, frame_id=request.frame_id, report=analysis.report,
        grid=grid, layers={n: analysis.layers[n] for n in names}, timings_ms=timings,
        binary=binary)
    answer["timings_ms"]["encode"] = round((time.perf_counter() - t1) * 1e3, 3)
    return JobResult(body=codec.dumps(answer, job.response_type), media_type=job.response_type,
                     points=int(analysis.counts["raw"]), timings_ms=answer["timings_ms"],
                     recommended_mode=analysis.recommended_mode)


_UINT8_LAYERS = ("known", "mode")   # and every feasible/<mode>; the other layers are float32 (sre.layers)


def layer_bytes(spec: GridSpec, names: list[str]) -> int:
    """Bytes of the named layers on `spec`'s grid (before any base64)."""
    rows, cols = spec.shape
    total = 0
    for name in names:
        if name.startswith("feasible/"):
            total += spec.yaw_bins * rows * cols
        else:
            total += rows * cols * (1 if name in _UINT8_LAYERS else 4)
    return total


def _wire_bytes(nbytes: int, binary: bool) -> int:
    return nbytes if binary else (nbytes + 2) // 3 * 4


def estimate_job_bytes(body: bytes, media_type: str, response_type: str, *, max_points: int,
                       model: MemoryModel = MODEL) -> tuple[int, int]:
    """(raw points, estimated peak memory [bytes]) of answering `body`, read by :func:`api.peek.peek_request`.

    Runs in the server process before the job is queued (microseconds: no array is decoded).
    Keys the worker will reject anyway (a bad grid, robot or layer name) are estimated with
    the defaults: such a job ends at validation, before the analysis.

    Raises
    ------
    PayloadTooLargeError
        More than `max_points` points (``too_many_points``, as :func:`api.schema.parse_request`).
    """
    shape = peek_request(body, media_type)
    schema.check_point_count(shape.points, max_points, field=shape.field)
    try:
        spec = GridSpec.from_mapping(shape.grid if isinstance(shape.grid, dict) else None)
    except (InvalidInputError, TypeError, ValueError, ArithmeticError):
        spec = GridSpec()
    try:
        robot = RobotProfile.from_any(shape.robot)
    except (InvalidInputError, TypeError, ValueError, ArithmeticError):
        robot = RobotProfile.from_any(None)
    names = layer_names(robot)
    if isinstance(shape.layers, list) and all(isinstance(n, str) for n in shape.layers):
        names = [n for n in shape.layers if n in names] or names
    rows, cols = spec.shape
    answer = _wire_bytes(layer_bytes(spec, names), response_type == codec.MSGPACK)
    estimate = model.estimate(points=shape.points, cells=rows * cols, yaw_bins=spec.yaw_bins,
                              modes=len(robot.modes), body_bytes=len(body), json_body=media_type == codec.JSON,
                              answer_bytes=answer)
    return shape.points, estimate


def check_answer_size(nbytes: int, binary: bool, limit: int, grid_given: bool) -> None:
    wire = _wire_bytes(nbytes, binary)
    if wire > limit:
        raise InvalidRequestError(
            f"the layers asked for take {wire} bytes, more than this server's limit of {limit}; ask for fewer "
            "`layers`, fewer `grid.yaw_bins`, a smaller `grid.size` or a coarser `grid.resolution`",
            field="grid" if grid_given else "layers")


def warm_up_points(spacing: float = 0.1) -> np.ndarray:
    """(N, 3) a level floor 1.7 m below the sensor and a wall 2.5 m ahead with a 1.2 m wide opening, points
    `spacing` [m] apart, sensor frame [m]: the modes find a placement (every kernel of a search runs) and the
    floor goes on through it. 2,976 points at the default spacing."""
    g = np.arange(-3.0, 3.0, spacing)
    fx, fy = np.meshgrid(np.arange(0.0, 6.0, spacing), g, indexing="xy")
    floor = np.column_stack([fx.ravel(), fy.ravel(), np.full(fx.size, -1.7)])
    wy, wz = np.meshgrid(g, np.arange(-1.7, 0.5, spacing), indexing="xy")
    wall = np.column_stack([np.full(wy.size, 2.5), wy.ravel(), wz.ravel()])
    return np.concatenate([floor[(floor[:, 0] < 2.5) | (np.abs(floor[:, 1]) < 0.6)], wall[np.abs(wall[:, 1]) >= 0.6]])


def warm_up() -> dict[str, Any]:
    """Run one map update of a typical size (an analysis and a fusion of :data:`WARM_UP_SPACING_M`-spaced
    points into a :data:`WARM_UP_GRID` map) and return the defaults: a worker's imports, kernels and working
    memory are then ready, so that its first request costs what the next ones do (measured 2026-12-25: the
    first 30k analysis after a 2 x 2 m warm-up took 65-138 ms against 45 for the next; after this one 43-49
    ms; the warm-up itself 114-157 ms instead of 26-89)."""
    t0 = time.perf_counter()
    m = TerrainMap.from_spec(WARM_UP_GRID)           # a map update analyses too, and loads the map's kernels
    points = warm_up_points(WARM_UP_SPACING_M)
    points.flags.writeable = False                   # as a request's points arrive (api.codec: read-only)
    a = m.update(points, stamp=0.0, sensor_to_base={"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]})
    robot = sre.default_robot()
    return {
        "warm_up_ms": round((time.perf_counter() - t0) * 1e3, 3),
        "layers": layer_names(robot),
        "layer_units": dict(LAYER_UNITS),
        "grid": codec.plain(GridSpec().to_dict()),
        "robot": robot.to_dict(),
        "recommended_mode": a.recommended_mode,
    }
