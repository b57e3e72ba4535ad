"""``POST /v1/analyze``: admit (bounded count and memory), read the body (bounded), answer with the worker's bytes.

The handler checks the cheap things before reading (auth, media type, readiness, declared
length, a place in the queue and the declared length against the memory budget), reads at
most ``max_body_bytes`` (a streamed body grows its reservation as it arrives), then estimates
the analysis's peak memory from the point count and grid (:func:`service.work.estimate_job_bytes`,
which peeks at the body without decoding its arrays) and reserves it: 413 if it could never
fit the budget, 429 ``memory_full`` while others hold it. Decoding, :func:`sre.analyze` and
encoding run in a worker (:func:`service.work.run_job`), off the event loop.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from api import codec
from api.errors import PayloadTooLargeError, UndecodableBodyError
from api.schema import API_VERSION

from ..dependencies import MetricsDep, PoolDep, SettingsDep, require_token
from ..media import answer_type
from ..pool import Ticket
from ..work import Job, estimate_job_bytes, run_job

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
    413: _error("Body over `max_body_bytes` (`body_too_large`), more than `max_points`, or an analysis that could "
                "never fit the server's memory budget (`too_many_points`)."),
    415: _error("Content-Type is neither msgpack nor JSON (`unsupported_media_type`)."),
    422: _error("Schema or value violation (`invalid`); `field` names the key."),
    429: _error("Every worker busy and the queue full (`queue_full`), or the memory budget held by the admitted "
                "analyses (`memory_full`); see Retry-After."),
    503: _error("Starting, replacing a worker or shutting down (`not_ready`), or the worker running this request "
                "died (`worker_lost`: retry); see Retry-After."),
    504: _error("The analysis ran past `request_timeout_s` (`timeout`); its worker is replaced."),
}


def check_declared_length(request: Request, limit: int) -> int | None:
    """The declared ``Content-Length``; :class:`PayloadTooLargeError` if over `limit` (before reading a byte)."""
    value = request.headers.get("content-length")
    if value is None:
        return None
    try:
        declared = int(value)
    except ValueError:
        raise UndecodableBodyError(f"Content-Length is not an integer: {value!r}", field="content-length") from None
    if declared > limit:
        raise PayloadTooLargeError(f"the body has {declared} bytes, more than the limit of {limit}")
    return declared


async def read_body(request: Request, limit: int, ticket: Ticket | None = None) -> bytes:
    """The body, or :class:`PayloadTooLargeError` as soon as more than `limit` bytes have arrived.

    With a `ticket`, its memory reservation grows with a body longer than it holds (a
    streamed body without ``Content-Length``), so a body in flight is within the budget too.
    """
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise PayloadTooLargeError(f"the body is over the limit of {limit} bytes")
        if ticket is not None and size > ticket.memory_bytes:
            ticket.require(size)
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
    pool.check_capacity()
    declared = check_declared_length(request, settings.max_body_bytes)
    with pool.admit(memory_bytes=declared or 0) as ticket:
        body = await read_body(request, settings.max_body_bytes, ticket)
        response_type = answer_type(request)
        _, estimate = estimate_job_bytes(body, media_type, response_type, max_points=settings.max_points)
        ticket.require(estimate)
        result = await pool.run(
            ticket, run_job, lambda queued_ms: (Job(body, media_type, response_type, settings.max_points,
                                                    settings.max_answer_bytes, queued_ms),),
            timeout_s=settings.request_timeout_s, on_stats=metrics.observe_job)
    metrics.observe_analysis(result.points, result.timings_ms, result.recommended_mode)
    return Response(result.body, media_type=result.media_type)
