"""Terrain maps as resources: ``/v1/maps`` (create, list), ``/v1/maps/{id}`` (read, delete), ``/v1/maps/{id}/scans``.

A scan is checked cheaply first (auth, media type, declared length, readiness, the map exists
and is the caller's, room in its queue and in the pool), then read (its memory reserved as it
arrives), then applied under the map's lock by a worker (:mod:`service.map_work`), its memory
estimate counting the map's state; the new state is committed (and written
to ``SRE_MAP_DIR``) before the answer goes out, so a 200 means the scan is in the map and a
worker that dies mid-scan leaves the map as it was. Reads and creation run in the server
process, encoding off the event loop.
"""

from __future__ import annotations

import asyncio
import uuid
from dataclasses import replace

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from api import codec, maps, schema
from api.errors import InvalidRequestError, QueueFullError
from api.schema import API_VERSION
from sre.mapping import TerrainMap, map_layer_names

from ..dependencies import CallerDep, MetricsDep, PoolDep, SettingsDep, require_token
from ..map_work import MapScanJob, estimate_map_scan_bytes, map_answer, run_map_scan
from ..maps import MapRecord, MapStore
from ..media import answer_type, encoded_response, error_type
from .analyze import _error, _ref, check_declared_length, read_body

router = APIRouter(prefix=f"/{API_VERSION}/maps", tags=["maps"], dependencies=[Depends(require_token)])

MAP_ID_HEADER = "X-SRE-Map-Id"
"""Optional on create: the id to give the map (a load balancer sets it to route by map id; see docker/README.md)."""

CREATE_BODY_LIMIT_BYTES = 1 << 20
"""A create request holds only a grid, a robot profile and parameters."""


def get_store(request: Request) -> MapStore:
    return request.app.state.maps


def _content(model: str) -> dict:
    return {codec.MSGPACK: {"schema": _ref(model)}, codec.JSON: {"schema": _ref(model)}}


_ANSWER = {"description": "The map; msgpack unless `Accept: application/json`.", "content": _content("MapAnswer")}
_NOT_FOUND = _error("No such map, or a map of another token (`map_not_found`).")
_BODY = {400: _error("The body is not valid msgpack / JSON (`undecodable`)."),
         415: _error("Content-Type is neither msgpack nor JSON (`unsupported_media_type`).")}
_COMMON = {401: _error("Auth is on and the bearer token is missing or wrong (`unauthorized`)."),
           404: _NOT_FOUND, 422: _error("Schema or value violation (`invalid`); `field` names the key.")}


async def _encoded(request: Request, answer_of, status: int = 200, headers: dict[str, str] | None = None) -> Response:
    media = answer_type(request)
    body = await asyncio.to_thread(lambda: codec.dumps(answer_of(media == codec.MSGPACK), media))
    return Response(body, status_code=status, media_type=media, headers=headers)


def _layers_query(value: str | None) -> tuple[str, ...] | None:
    if value is None:
        return None
    names = tuple(n.strip() for n in value.split(",") if n.strip())
    if len(set(names)) != len(names):
        raise InvalidRequestError("`layers` has duplicate names", field="layers")
    return names


@router.post("", summary="Create a terrain map", status_code=201, response_class=Response,
             openapi_extra={"requestBody": {"required": False, "content": _content("MapCreateRequest")}},
             responses={201: _ANSWER, **_COMMON, **_BODY, 413: _error("Body over 1 MiB (`body_too_large`)."),
                        409: _error("The server holds SRE_MAX_MAPS maps, or SRE_MAX_MAP_BYTES (`too_many_maps`), "
                                    "or the id asked for exists (`map_exists`).")})
async def create_map(request: Request, settings: SettingsDep, caller: CallerDep) -> Response:
    """A new, empty map: ``{grid, robot, params, sensor, frame_id}`` (all optional). Answers 201 with its ``id``
    (and ``Location``); the id is the ``X-SRE-Map-Id`` header's when given (1-64 of ``A-Za-z0-9_-``)."""
    store = get_store(request)
    check_declared_length(request, CREATE_BODY_LIMIT_BYTES)
    body = await read_body(request, CREATE_BODY_LIMIT_BYTES)
    obj = codec.loads(body, codec.media_type_of(request.headers.get("content-type"))) if body.strip() else {}
    req = maps.parse_create_request(obj)
    map_id = request.headers.get(MAP_ID_HEADER)
    if map_id is None:
        map_id = uuid.uuid4().hex
    elif not maps.valid_map_id(map_id):
        raise InvalidRequestError(f"`{MAP_ID_HEADER}` must match {maps.MAP_ID_PATTERN}", field=MAP_ID_HEADER.lower())
    m = TerrainMap.from_spec(req.grid, req.robot, req.params, sensor=req.sensor, frame=req.frame_id)
    rec = await store.create(map_id, caller, m)
    request.app.state.metrics.maps.set(len(store))
    return await _encoded(request, lambda binary: map_answer(rec.id, m, [], binary), 201,
                          {"Location": f"/{API_VERSION}/maps/{rec.id}"})


@router.get("", summary="List your maps", response_class=Response,
            responses={200: {"description": "`{maps: [{id, frame_id, stamp, scans, grid}]}`",
                             "content": {codec.MSGPACK: {}, codec.JSON: {}}}, 401: _COMMON[401]})
async def list_maps(request: Request, caller: CallerDep) -> Response:
    """The caller's maps (with auth on: those its token created)."""
    out = [{"id": r.id, "frame_id": r.frame, "stamp": r.state["meta"]["stamp"], "scans": r.state["meta"]["scans"]}
           for r in get_store(request).owned_by(caller)]
    return encoded_response({"maps": out}, error_type(request))


@router.get("/{map_id}", summary="Read a map", response_class=Response, responses={200: _ANSWER, **_COMMON})
async def get_map(map_id: str, request: Request, caller: CallerDep, layers: str | None = None) -> Response:
    """Grid, stamp and layers of the map (``?layers=a,b``: those; default all), shaped like /v1/analyze's answer."""
    rec = get_store(request).get(map_id, caller)
    m = rec.terrain_map()
    names = schema.check_layers(_layers_query(layers), map_layer_names(m.robot))
    response = await _encoded(request, lambda binary: map_answer(rec.id, m, names, binary))
    if rec.layers is None and not rec.deleted:
        rec.layers = m.layers                      # derived once for this state (the encoding above did it)
    return response


@router.delete("/{map_id}", summary="Delete a map", status_code=204, response_class=Response,
               responses={204: {"description": "Deleted."}, **_COMMON})
async def delete_map(map_id: str, request: Request, caller: CallerDep) -> Response:
    store = get_store(request)
    await store.delete(map_id, caller)
    request.app.state.metrics.maps.set(len(store))
    return Response(status_code=204)


@router.post("/{map_id}/scans", summary="Fuse a scan into a map", response_class=Response,
             openapi_extra={"requestBody": {"required": True, "content": _content("MapScanRequest")}},
             responses={200: _ANSWER, **_COMMON, **_BODY,
                        409: _error("The scan is older than the map's newest (`stale_scan`)."),
                        413: _error("Body over `max_body_bytes` or more than `max_points` points."),
                        429: _error("This map's queue or the worker pool is full (`queue_full`); see Retry-After."),
                        503: _error("Starting or shutting down (`not_ready`), or the worker died (`worker_lost`): "
                                    "the map is unchanged, retry."),
                        504: _error("The update ran past `request_timeout_s` (`timeout`); the map is unchanged.")})
async def add_scan(map_id: str, request: Request, settings: SettingsDep, pool: PoolDep, metrics: MetricsDep,
                   caller: CallerDep) -> Response:
    """Apply one scan (``stamp`` required) and answer with the map's summary, plus the ``layers`` asked for.

    Scans of one map are applied one at a time, in arrival order; a 200 means the scan is in the map.
    """
    media_type = codec.media_type_of(request.headers.get("content-type"))
    pool.check_capacity()
    declared = check_declared_length(request, settings.max_body_bytes)
    store = get_store(request)
    rec = store.get(map_id, caller)
    if rec.waiting >= settings.queue_size + 1:
        raise QueueFullError(f"map {map_id!r} already has {rec.waiting} scans waiting; retry later")
    rec.waiting += 1
    try:
        with pool.admit(memory_bytes=declared or 0) as ticket:
            body = await read_body(request, settings.max_body_bytes, ticket)
            response_type = answer_type(request)
            async with rec.lock:
                if rec.deleted:
                    store.get(map_id, caller)                     # raises map_not_found
                _, estimate = estimate_map_scan_bytes(body, media_type, response_type, max_points=settings.max_points,
                                                      state=rec.state, layers=rec.layers)
                ticket.require(estimate)
                job = MapScanJob(rec.id, rec.state, body, media_type, response_type, settings.max_points,
                                 settings.max_answer_bytes, 0.0)
                result = await pool.run(ticket, run_map_scan, lambda queued_ms: (replace(job, queued_ms=queued_ms),),
                                        timeout_s=settings.request_timeout_s, on_stats=metrics.observe_job)
                await store.commit(rec, result.state, result.layers)
    finally:
        rec.waiting -= 1
    metrics.observe_analysis(result.points, result.timings_ms, result.recommended_mode)
    metrics.map_scans.inc()
    return Response(result.body, media_type=result.media_type)
