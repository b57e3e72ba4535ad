"""``GET /v1/health`` (liveness), ``GET /v1/ready`` (readiness), ``GET /v1/info`` (what a client needs)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

import sre
from api import codec
from api.errors import NotReadyError
from api.schema import API_VERSION, ErrorBody
from sre.params import PARAM_DOCS

from ..dependencies import PoolDep, SettingsDep, require_token
from ..media import encoded_response, error_type

router = APIRouter(prefix=f"/{API_VERSION}", tags=["health"])

_JSON_OR_MSGPACK = {"content": {codec.JSON: {}, codec.MSGPACK: {}}}


@router.get("/health", summary="Liveness: the process answers",
            responses={200: _JSON_OR_MSGPACK,
                       503: {"model": ErrorBody, "description": "the workers cannot start (restart the server)"}})
async def health(request: Request, pool: PoolDep) -> Response:
    """200 while the event loop runs, whatever the load (analyses run off the loop); 503 once the
    workers have failed to start too often to retry (a restart is the remedy)."""
    if pool.failed:
        raise NotReadyError(f"the workers cannot start: {pool.not_ready_reason}")
    return encoded_response({"status": "alive", "version": sre.__version__}, error_type(request))


@router.get("/ready", summary="Readiness: every worker warm, accepting work",
            responses={200: _JSON_OR_MSGPACK, 503: {"model": ErrorBody, "description": "not ready, and why"}})
async def ready(request: Request, pool: PoolDep) -> Response:
    """200 while every worker is warm; 503 with the reason while starting, replacing a worker or shutting down."""
    if not pool.ready:
        raise NotReadyError(pool.not_ready_reason or "the server is starting")
    return encoded_response({"status": "ready", "workers": pool.workers, "running": pool.running,
                             "waiting": pool.waiting, "queue_size": pool.queue_size}, error_type(request))


@router.get("/info", summary="Version, defaults, robot profile, layer names, limits",
            dependencies=[Depends(require_token)], responses={200: _JSON_OR_MSGPACK})
async def info(request: Request, settings: SettingsDep) -> Response:
    """What a client needs to build requests; 503 until the warm-up has listed the layers."""
    defaults: dict[str, Any] | None = request.app.state.pool.warm_up_result
    if defaults is None:
        raise NotReadyError(request.app.state.pool.not_ready_reason or "the server is starting")
    body = {
        "version": sre.__version__,
        "api_version": API_VERSION,
        "media_types": [codec.MSGPACK, codec.JSON],
        "point_dtypes": list(codec.POINT_DTYPES),
        "params": {name: {"default": d["default"], "unit": d["unit"], "spec": d["spec"], "doc": d["doc"]}
                   for name, d in PARAM_DOCS.items()},
        "grid": defaults["grid"],
        "robot": defaults["robot"],
        "layers": defaults["layers"],
        "layer_units": defaults["layer_units"],
        "limits": settings.public(),
    }
    return encoded_response(body, error_type(request))
