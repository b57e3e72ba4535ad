"""Every error answer is made here: exception class -> status, code and ``{error: {code, message, field?}}``.

==========================================  ======  =====================================
exception                                   status  code
==========================================  ======  =====================================
``api.errors.APIError`` subclasses          own     own (undecodable, unauthorized, ...)
``sre.StaleScanError``                      409     ``stale_scan`` (a terrain map's scans go in stamp order)
``sre.InvalidInputError`` (+ subclasses)    422     ``invalid``, ``field`` from the error
``fastapi.exceptions.RequestValidationError``  422  ``invalid``
Starlette ``HTTPException`` (404, 405, ..)  own     not_found, method_not_allowed, http_<n>
anything else                               500     ``internal`` (logged: a bug to fix)
==========================================  ======  =====================================

The body is in the request's format (:func:`service.media.error_type`); 401 carries
``WWW-Authenticate: Bearer``, 405 ``Allow``, 429 and 503 ``Retry-After``. Each answer counts in
``sre_errors_total{code}``. No body carries a path or a stack trace: a 500 says only the
exception's class name (its traceback goes to the log).
"""

from __future__ import annotations

import logging
from typing import Mapping

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from api.errors import (APIError, InternalServerError, InvalidRequestError, MethodNotAllowedError, NotFoundError,
                        StaleScanError)
from sre.errors import InvalidInputError
from sre.errors import StaleScanError as SREStaleScanError

from .media import encoded_response, error_type

__all__ = ["install_error_handlers", "error_response", "RETRY_AFTER_S"]

logger = logging.getLogger(__name__)

RETRY_AFTER_S = 1
"""``Retry-After`` of 429 and 503 answers [s]."""


def error_response(request: Request, err: APIError, headers: Mapping[str, str] | None = None) -> Response:
    """The answer for an :class:`APIError` (also counts it); `headers` are added (e.g. a 405's ``Allow``)."""
    headers = dict(headers or {})
    if err.status == 401:
        headers["WWW-Authenticate"] = 'Bearer realm="sre"'
    if err.status in (429, 503):
        headers["Retry-After"] = str(RETRY_AFTER_S)
    metrics = getattr(request.app.state, "metrics", None)
    if metrics is not None:
        metrics.errors.labels(err.code).inc()
    return encoded_response(err.to_body(), error_type(request), status_code=err.status or 500, headers=headers)


async def _api_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, APIError)
    if exc.status is None or exc.status == 500:
        logger.error("%r", exc)
    elif exc.status == 504:
        logger.warning("%r", exc)
    return error_response(request, exc)


async def _sre_input_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, InvalidInputError)
    return error_response(request, InvalidRequestError(str(exc), field=exc.field))


async def _stale_scan(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, SREStaleScanError)
    return error_response(request, StaleScanError(str(exc), field=exc.field))


async def _validation_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)
    errors = exc.errors()
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    field = ".".join(str(p) for p in first.get("loc", ()) if p != "body") or None
    return error_response(request, InvalidRequestError(str(first.get("msg")), field=field))


async def _http_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StarletteHTTPException)
    cls = {404: NotFoundError, 405: MethodNotAllowedError}.get(exc.status_code)
    err = cls(str(exc.detail)) if cls else APIError(str(exc.detail), status=exc.status_code,
                                                     code=f"http_{exc.status_code}")
    return error_response(request, err, headers=exc.headers)   # a 405 carries Allow (RFC 9110 §15.5.6)


async def _unexpected(request: Request, exc: Exception) -> Response:
    logger.exception("unexpected error answering %s %s", request.method, request.url.path, exc_info=exc)
    return error_response(request, InternalServerError(f"internal error ({type(exc).__name__}); see the server log"))


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers (resolved along each exception's class hierarchy)."""
    app.add_exception_handler(APIError, _api_error)
    app.add_exception_handler(InvalidInputError, _sre_input_error)
    app.add_exception_handler(SREStaleScanError, _stale_scan)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(Exception, _unexpected)
