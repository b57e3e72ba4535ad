"""The job a worker runs for ``POST /v1/maps/{id}/scans``: map state + scan in, new map state + answer out.

The server process holds every map's committed state; a worker gets a copy with the scan,
runs :meth:`sre.TerrainMap.update` and hands back the new state, its layers and the encoded
answer. The server commits the new state only when the job succeeded, so a worker that
dies mid-scan loses nothing: the map is as it was, and the client's retry applies the scan.
Plain picklable dataclasses and top-level functions, as a ``spawn`` process pool needs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import sre
from api import codec, maps, schema
from api.peek import peek_request
from sre.layers import GridSpec
from sre.mapping import TerrainMap, map_layer_names
from sre.robot import RobotProfile

from .memory import MODEL, MemoryModel
from .work import check_answer_size, layer_bytes

__all__ = ["MapScanJob", "MapScanResult", "run_map_scan", "map_answer", "estimate_map_scan_bytes",
           "STATE_COPIES"]

STATE_COPIES = 4.0
"""Copies of a map's state and layers one scan holds at its peak: the job on its way (in the worker's
shared-memory arena, :mod:`service.frames`, or its pipe), the worker's unpickled state, its new state
and layers, and the result on its way back."""


def estimate_map_scan_bytes(body: bytes, media_type: str, response_type: str, *, max_points: int,
                            state: dict[str, Any], layers: dict[str, Any] | None,
                            model: MemoryModel = MODEL) -> tuple[int, int]:
    """(raw points, estimated peak memory [bytes]) of fusing `body` into a map with `state`.

    The analysis on the map's grid, as :func:`service.work.estimate_job_bytes` counts it, plus
    :data:`STATE_COPIES` copies of the map (state and layers). Runs in the server process
    before the job is queued; no array is decoded.
    """
    shape = peek_request(body, media_type)
    schema.check_point_count(shape.points, max_points, field=shape.field)
    meta = state["meta"]
    spec = GridSpec.from_mapping(meta["grid_spec"])
    robot = RobotProfile.from_any(meta["robot"])
    names = map_layer_names(robot)
    if isinstance(shape.layers, list) and all(isinstance(n, str) for n in shape.layers):
        names = [n for n in shape.layers if n in names]
    else:
        names = []
    rows, cols = spec.shape
    wire = layer_bytes(spec, names)
    answer = wire if response_type == codec.MSGPACK else (wire + 2) // 3 * 4
    map_bytes = sum(a.nbytes for a in state["arrays"].values())
    map_bytes += layer_bytes(spec, map_layer_names(robot)) if layers is None else sum(a.nbytes for a in layers.values())
    estimate = model.estimate(points=shape.points, cells=rows * cols, yaw_bins=spec.yaw_bins, modes=len(robot.modes),
                              body_bytes=len(body), json_body=media_type == codec.JSON, answer_bytes=answer)
    return shape.points, int(estimate + STATE_COPIES * map_bytes)


@dataclass(frozen=True, slots=True)
class MapScanJob:
    """One scan for one map: its committed state (:meth:`sre.TerrainMap.to_state`) and the body as received."""

    map_id: str
    state: dict[str, Any]
    body: bytes
    media_type: str
    response_type: str
    max_points: int
    max_answer_bytes: int
    queued_ms: float


@dataclass(frozen=True, slots=True)
class MapScanResult:
    """The map after the scan (state, layers, summary) and the encoded answer."""

    state: dict[str, Any]
    layers: dict[str, Any]
    summary: dict[str, Any]
    body: bytes
    media_type: str
    points: int
    timings_ms: dict[str, float]
    recommended_mode: str | None


def map_answer(map_id: str, m: TerrainMap, names: list[str], binary: bool,
               scan: dict[str, Any] | None = None) -> dict[str, Any]:
    """The answer map for `m` with the layers `names` (see :func:`api.maps.build_map_answer`)."""
    return maps.build_map_answer(version=sre.__version__, map_id=map_id, frame_id=m.frame, summary=m.summary(),
                                 layer_names=map_layer_names(m.robot), layers={n: m.layers[n] for n in names},
                                 binary=binary, scan=scan)


def run_map_scan(job: MapScanJob) -> MapScanResult:
    """Apply one scan. Raises the api / sre errors of bad input (and :class:`sre.StaleScanError`)."""
    t0 = time.perf_counter()
    m = TerrainMap.from_state(job.state)
    request = maps.parse_scan_request(codec.loads(job.body, job.media_type), max_points=job.max_points,
                                      frame=m.frame)
    names = schema.check_layers(request.scan.layers or (), map_layer_names(m.robot))
    binary = job.response_type == codec.MSGPACK
    check_answer_size(layer_bytes(m.spec, names), binary, job.max_answer_bytes, False)
    decode_ms = (time.perf_counter() - t0) * 1e3
    kw = request.scan.analyze_kwargs()
    a = m.update(request.points, pose=kw["pose"], sensor_to_base=kw["sensor_to_base"], direction=kw["direction"],
                 stamp=request.stamp, sensor=kw.get("sensor"), scan_layers=False)   # the answer has the map's layers
    t1 = time.perf_counter()
    timings = {"queue": job.queued_ms, "decode": decode_ms, **m.timings_ms}
    scan = {"recommended_mode": a.recommended_mode, "modes": a.report.get("modes", []), "timings_ms": timings}
    answer = map_answer(job.map_id, m, names, binary, scan)
    answer["timings_ms"]["encode"] = round((time.perf_counter() - t1) * 1e3, 3)
    return MapScanResult(state=m.to_state(), layers=m.layers, summary=m.summary(),
                         body=codec.dumps(answer, job.response_type), media_type=job.response_type,
                         points=int(a.counts["raw"]), timings_ms=answer["timings_ms"],
                         recommended_mode=a.recommended_mode)
