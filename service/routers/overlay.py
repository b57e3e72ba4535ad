"""A map's overlay: ``PUT`` / ``GET /v1/maps/{id}/overlay`` (the robot's pose and a plan for ``/viewer``).

Same auth and owners as the map (another token's map is 404 ``map_not_found``); the contract
is :mod:`api.overlay`.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from api import codec, overlay
from api.schema import API_VERSION

from ..dependencies import CallerDep, require_token
from ..media import answer_type, encoded_response
from .analyze import _error, _ref, check_declared_length, read_body

router = APIRouter(prefix=f"/{API_VERSION}/maps", tags=["maps"], dependencies=[Depends(require_token)])

OVERLAY_BODY_LIMIT_BYTES = 8 << 20
"""An overlay holds a pose and at most :data:`api.overlay.MAX_WAYPOINTS` waypoints."""

_CONTENT = {codec.MSGPACK: {"schema": _ref("OverlayAnswer")}, codec.JSON: {"schema": _ref("OverlayAnswer")}}
_RESPONSES = {200: {"description": "The overlay; msgpack unless `Accept: application/json`.", "content": _CONTENT},
              401: _error("Auth is on and the bearer token is missing or wrong (`unauthorized`)."),
              404: _error("No such map, or a map of another token (`map_not_found`).")}


@router.put("/{map_id}/overlay", summary="Attach the robot's pose and a plan to a map", response_class=Response,
            openapi_extra={"requestBody": {"required": True, "content": {
                codec.MSGPACK: {"schema": _ref("Overlay")}, codec.JSON: {"schema": _ref("Overlay")}}}},
            responses={**_RESPONSES, 413: _error("Body over 8 MiB."),
                       400: _error("The body is not valid msgpack / JSON (`undecodable`)."),
                       415: _error("Content-Type is neither msgpack nor JSON (`unsupported_media_type`)."),
                       422: _error("Schema or value violation (`invalid`); `field` names the key.")})
async def put_overlay(map_id: str, request: Request, caller: CallerDep) -> Response:
    """Replace the map's overlay ``{pose?, plan?, stamp?}`` (in memory; it lives and dies with the map)."""
    record = request.app.state.maps.get(map_id, caller)
    check_declared_length(request, OVERLAY_BODY_LIMIT_BYTES)
    body = await read_body(request, OVERLAY_BODY_LIMIT_BYTES)
    parsed = overlay.parse_overlay(codec.loads(body, codec.media_type_of(request.headers.get("content-type"))))
    return encoded_response(request.app.state.overlays.put(record, parsed), answer_type(request))


@router.get("/{map_id}/overlay", summary="Read a map's overlay", response_class=Response, responses=_RESPONSES)
async def get_overlay(map_id: str, request: Request, caller: CallerDep) -> Response:
    """``{id, revision, pose, plan, stamp}``: revision 0 and nulls until a client PUTs one."""
    record = request.app.state.maps.get(map_id, caller)
    return encoded_response(request.app.state.overlays.get(record), answer_type(request))
