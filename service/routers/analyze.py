"""``POST /v1/analyze``: read the body (bounded), queue it (bounded), answer with the worker's bytes.

The handler does three things: check the cheap things before reading (auth, media type,
declared length, readiness, queue room), read at most ``max_body_bytes``, and hand the bytes
to :func:`service.work.run_job` on the pool. Decoding, :func:`sre.analyze` and encoding run
there, off the event loop.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from api import codec
from api.errors import NotReadyError, PayloadTooLargeError, UndecodableBodyError
from api.schema import API_VERSION

from ..dependencies import MetricsDep, PoolDep, SettingsDep, require_token
from ..media import answer_type
from ..work import Job, run_job

router = APIRouter(prefix=f"/{API_VERSION}", tags=["analyze"], dependencies=[Depends(require_token)])

def _ref(model: str) -> dict[str, str]:
    return {"$ref": f"#/components/schemas/{model}"}


def _error(description: str) -> dict:
    return {"description": description,
            "content": {codec.MSGPACK: {"schema": _ref("ErrorBody")}, codec.JSON: {"schema": _ref("ErrorBody")}}}


OPENAPI_EXTRA = {
    "requestBody": {
        "required": True,
        "description": "One scan; msgpack (primary) or JSON (array data as base64).",
        "content": {codec.MSGPACK: {"schema": _ref("AnalyzeRequest")}, codec.JSON: {"schema": _ref("AnalyzeRequest")}},
    },
}
RESPONSES = {
    200: {"description": "The analysis; msgpack unless `Accept: application/json`.",
          "content": {codec.MSGPACK: {"schema": _ref("AnalyzeResponse")},
                      codec.JSON: {"schema": _ref("AnalyzeResponse")}}},
    400: _error("The body is not valid msgpack / JSON (`undecodable`)."),
    401: _error("Auth is on and the bearer token is missing or wrong (`unauthorized`)."),
    413: _error("Body over `max_body_bytes` (`body_too_large`) or more than `max_points` (`too_many_points`)."),
    415: _error("Content-Type is neither msgpack nor JSON (`unsupported_media_type`)."),
    422: _error("Schema or value violation (`invalid`); `field` names the key."),
    429: _error("Every worker busy and the queue full (`queue_full`); see Retry-After."),
    503: _error("Starting or shutting down (`not_ready`)."),
    504: _error("The analysis ran past `request_timeout_s` (`timeout`)."),
}


def check_declared_length(request: Request, limit: int) -> None:
    """:class:`PayloadTooLargeError` if ``Content-Length`` is over `limit`: refused before reading a byte."""
    value = request.headers.get("content-length")
    if value is None:
        return
    try:
        declared = int(value)
    except ValueError:
        raise UndecodableBodyError(f"Content-Length is not an integer: {value!r}", field="content-length") from None
    if declared > limit:
        raise PayloadTooLargeError(f"the body has {declared} bytes, more than the limit of {limit}")


async def read_body(request: Request, limit: int) -> bytes:
    """The body, or :class:`PayloadTooLargeError` as soon as more than `limit` bytes have arrived."""
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise PayloadTooLargeError(f"the body is over the limit of {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


@router.post("/analyze", summary="Analyse one scan", response_class=Response, openapi_extra=OPENAPI_EXTRA,
             responses=RESPONSES)  # type: ignore[arg-type]
async def analyze(request: Request, settings: SettingsDep, pool: PoolDep, metrics: MetricsDep) -> Response:
    """Slope, roughness and free space of one scan, with gridded cost layers.

    The answer equals ``sre.analyze`` on the same input (``stats`` is its report) and its
    layers are byte-identical for identical requests.
    """
    media_type = codec.media_type_of(request.headers.get("content-type"))
    if not request.app.state.ready:
        raise NotReadyError(request.app.state.not_ready_reason or "the server is starting")
    check_declared_length(request, settings.max_body_bytes)
    pool.check_capacity()
    body = await read_body(request, settings.max_body_bytes)
    response_type = answer_type(request)
    result = await pool.submit(
        run_job, lambda queued_ms: (Job(body, media_type, response_type, settings.max_points,
                                        settings.max_answer_bytes, queued_ms),),
        timeout_s=settings.request_timeout_s)
    metrics.observe_analysis(result.points, result.timings_ms, result.recommended_mode)
    return Response(result.body, media_type=result.media_type)
