"""Errors of the wire contract, shared by the server (which raises and maps them) and the
Python client (which raises them from error answers), so the two cannot drift.

Our exception hierarchy::

    APIError                          base: ``status``, ``code``, ``message``, ``field``
    ├── UndecodableBodyError          400 undecodable     not valid msgpack / JSON
    ├── UnauthorizedError             401 unauthorized    missing or wrong bearer token
    ├── NotFoundError                 404 not_found       no such endpoint
    │   └── MapNotFoundError          404 map_not_found   no such map (or not yours)
    ├── MethodNotAllowedError         405 method_not_allowed
    ├── PayloadTooLargeError          413 body_too_large, too_many_points
    ├── UnsupportedMediaTypeError     415 unsupported_media_type
    ├── ConflictError                 409                 the request conflicts with a map's state
    │   ├── StaleScanError            409 stale_scan      a scan older than the map's newest
    │   ├── TooManyMapsError          409 too_many_maps   the server holds SRE_MAX_MAPS maps
    │   └── MapExistsError            409 map_exists      a map with the requested id exists
    ├── InvalidRequestError           422 invalid         schema or value violation (a ValueError)
    ├── QueueFullError                429 queue_full      every worker busy and the queue full
    │   └── MemoryFullError           429 memory_full     the memory budget is taken by running work
    ├── InternalServerError           500 internal        a bug on our side, never the client's input
    ├── NotReadyError                 503 not_ready       starting, warming up or shutting down
    ├── WorkerLostError               503 worker_lost     the worker running this request died; retry
    ├── ServerTimeoutError            504 timeout         the analysis ran past ``request_timeout_s``
    ├── UnexpectedResponseError       (client) an answer that is not the contract's
    └── TransportError                (client) no answer: connection refused, reset, ...
        └── RequestTimeoutError       (client) no answer within the client's timeout

Every error answer has the body ``{"error": {"code", "message", "field"?}}`` in the
request's format (msgpack or JSON). ``code`` is one of :data:`ERROR_CODES`.

>>> err = error_from_body(422, {"error": {"code": "invalid", "message": "bad dtype", "field": "points.dtype"}})
>>> type(err).__name__, err.field, isinstance(err, ValueError)
('InvalidRequestError', 'points.dtype', True)
"""

from __future__ import annotations

from typing import Any, Mapping

__all__ = [
    "APIError", "UndecodableBodyError", "UnauthorizedError", "NotFoundError", "MapNotFoundError",
    "MethodNotAllowedError", "ConflictError", "StaleScanError", "TooManyMapsError", "MapExistsError",
    "PayloadTooLargeError", "UnsupportedMediaTypeError", "InvalidRequestError", "QueueFullError",
    "MemoryFullError", "InternalServerError", "NotReadyError", "WorkerLostError", "ServerTimeoutError", "UnexpectedResponseError",
    "TransportError", "RequestTimeoutError", "ERROR_CODES", "error_from_body",
]


class APIError(Exception):
    """Base of every error of the contract. ``status`` is the HTTP status (None: no answer)."""

    status: int | None = None
    code: str = "error"
    retryable: bool = False
    """True for the answers a client should retry after ``Retry-After`` (429, 503): the server refused
    or lost the request for its own state, not for anything in it."""

    def __init__(self, message: str, *, field: str | None = None, code: str | None = None,
                 status: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field
        if code is not None:
            self.code = code
        if status is not None:
            self.status = status

    def to_body(self) -> dict[str, Any]:
        """The wire form ``{"error": {"code", "message", "field"?}}``."""
        err: dict[str, Any] = {"code": self.code, "message": self.message}
        if self.field is not None:
            err["field"] = self.field
        return {"error": err}

    def __repr__(self) -> str:
        field = f", field={self.field!r}" if self.field is not None else ""
        return f"{type(self).__name__}(status={self.status}, code={self.code!r}, message={self.message!r}{field})"


class UndecodableBodyError(APIError):
    """The body is not valid msgpack / JSON (truncated, garbage, wrong encoding)."""

    status, code = 400, "undecodable"


class UnauthorizedError(APIError):
    """Auth is on and the request has no ``Authorization: Bearer <token>`` or a wrong token."""

    status, code = 401, "unauthorized"


class NotFoundError(APIError):
    """No such endpoint."""

    status, code = 404, "not_found"


class MapNotFoundError(NotFoundError):
    """No map with this id on this server (never created, deleted, evicted after ``SRE_MAP_TTL_S``, or created
    with another token)."""

    code = "map_not_found"


class MethodNotAllowedError(APIError):
    """The endpoint exists but not with this method."""

    status, code = 405, "method_not_allowed"


class PayloadTooLargeError(APIError):
    """The body is over ``max_body_bytes`` (code ``body_too_large``) or the scan has more
    points than ``max_points`` (code ``too_many_points``)."""

    status, code = 413, "body_too_large"


class ConflictError(APIError):
    """The request conflicts with the current state of a map (base of the 409 errors)."""

    status, code = 409, "conflict"


class StaleScanError(ConflictError):
    """The scan's stamp is older than the newest scan the map has applied (scans go in stamp order)."""

    code = "stale_scan"


class TooManyMapsError(ConflictError):
    """The server holds ``SRE_MAX_MAPS`` maps: delete one (``DELETE /v1/maps/{id}``) or wait for idle ones to expire."""

    code = "too_many_maps"


class MapExistsError(ConflictError):
    """A map with the id asked for (``X-SRE-Map-Id``) exists already."""

    code = "map_exists"


class UnsupportedMediaTypeError(APIError):
    """The ``Content-Type`` is neither msgpack nor JSON."""

    status, code = 415, "unsupported_media_type"


class InvalidRequestError(APIError, ValueError):
    """The body decodes but violates the schema or a value constraint; ``field`` names the culprit."""

    status, code = 422, "invalid"


class QueueFullError(APIError):
    """Every worker is busy and the wait queue is full: retry later (``Retry-After``)."""

    status, code, retryable = 429, "queue_full", True


class MemoryFullError(QueueFullError):
    """The analyses running or waiting hold the server's memory budget: retry later (``Retry-After``).

    A request that could never fit the budget, even alone, is a :class:`PayloadTooLargeError`
    (``too_many_points``) instead.
    """

    status, code = 429, "memory_full"


class InternalServerError(APIError):
    """An unexpected failure on the server's side (logged there); a bug to report."""

    status, code = 500, "internal"


class NotReadyError(APIError):
    """The server is starting (workers warming up), replacing a worker or shutting down: retry later."""

    status, code, retryable = 503, "not_ready", True


class WorkerLostError(APIError):
    """The worker process running this request died (killed by the OOM killer or a signal, a native
    crash); a replacement is starting. Nothing of the request was kept: retry it (``Retry-After``)."""

    status, code, retryable = 503, "worker_lost", True


class ServerTimeoutError(APIError):
    """The analysis did not finish within the server's ``request_timeout_s``."""

    status, code = 504, "timeout"


class UnexpectedResponseError(APIError):
    """(client) The server answered outside the contract (e.g. a proxy's HTML error page)."""

    code = "unexpected_response"


class TransportError(APIError):
    """(client) The request got no answer: connection refused or reset, protocol error."""

    code = "transport"


class RequestTimeoutError(TransportError):
    """(client) No answer within the client's timeout (connect, write or read)."""

    code = "client_timeout"


_BY_CODE: dict[str, type[APIError]] = {
    "undecodable": UndecodableBodyError, "unauthorized": UnauthorizedError, "not_found": NotFoundError,
    "map_not_found": MapNotFoundError, "stale_scan": StaleScanError, "too_many_maps": TooManyMapsError,
    "map_exists": MapExistsError,
    "method_not_allowed": MethodNotAllowedError, "body_too_large": PayloadTooLargeError,
    "too_many_points": PayloadTooLargeError, "unsupported_media_type": UnsupportedMediaTypeError,
    "invalid": InvalidRequestError, "queue_full": QueueFullError, "memory_full": MemoryFullError,
    "internal": InternalServerError, "not_ready": NotReadyError, "worker_lost": WorkerLostError,
    "timeout": ServerTimeoutError,
}
_BY_STATUS: dict[int, type[APIError]] = {
    400: UndecodableBodyError, 401: UnauthorizedError, 404: NotFoundError, 405: MethodNotAllowedError, 409: ConflictError,
    413: PayloadTooLargeError, 415: UnsupportedMediaTypeError, 422: InvalidRequestError, 429: QueueFullError,
    500: InternalServerError, 503: NotReadyError, 504: ServerTimeoutError,
}

ERROR_CODES: dict[str, int] = {code: cls.status for code, cls in _BY_CODE.items()}  # type: ignore[misc]
"""Every ``error.code`` the server sends, with its HTTP status."""


def error_from_body(status: int, body: Any) -> APIError:
    """The exception for an error answer: by ``error.code``, else by status.

    A body that is not ``{"error": {...}}`` gives the status' class (or
    :class:`UnexpectedResponseError`) with the body's text as the message.
    """
    err = body.get("error") if isinstance(body, Mapping) else None
    if isinstance(err, Mapping) and isinstance(err.get("code"), str):
        code = err["code"]
        cls = _BY_CODE.get(code) or _BY_STATUS.get(status, UnexpectedResponseError)
        field = err.get("field")
        return cls(str(err.get("message", "")), field=field if isinstance(field, str) else None, code=code,
                   status=status)
    cls = _BY_STATUS.get(status, UnexpectedResponseError)
    text = body if isinstance(body, str) else repr(body)
    return cls(f"HTTP {status}: {text[:500]}", status=status,
               code="unexpected_response" if cls is UnexpectedResponseError else None)
