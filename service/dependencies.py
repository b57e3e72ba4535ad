"""FastAPI dependencies: settings, the worker pool, metrics, auth, each read from the app's state.

All are ``async def`` and cheap: FastAPI runs a plain ``def`` dependency in a thread pool,
a thread hop per dependency per request, and with any ``app.dependency_overrides`` entry it
re-derives every dependency's signature (``inspect.signature``) on every request. Under a
flood of refused requests those two took about a quarter of the event loop's time
(py-spy, 2026-12-21), so the app keeps its settings in ``app.state`` instead of overriding.
"""

from __future__ import annotations

import hashlib
import hmac
from functools import lru_cache
from typing import Annotated

from fastapi import Depends, Request

from api.errors import UnauthorizedError

from .metrics import Metrics
from .pool import WorkPool
from .settings import Settings

__all__ = ["get_settings", "app_settings", "get_pool", "get_metrics", "require_token", "SettingsDep", "PoolDep",
           "MetricsDep", "CallerDep"]


@lru_cache
def get_settings() -> Settings:
    """The settings from the environment, read once."""
    return Settings()


async def app_settings(request: Request) -> Settings:
    """The settings the app was created with (:func:`service.app.create_app`)."""
    return request.app.state.settings


async def get_pool(request: Request) -> WorkPool:
    return request.app.state.pool


async def get_metrics(request: Request) -> Metrics:
    return request.app.state.metrics


SettingsDep = Annotated[Settings, Depends(app_settings)]
PoolDep = Annotated[WorkPool, Depends(get_pool)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]


async def require_token(request: Request, settings: SettingsDep) -> str | None:
    """401 unless auth is off or ``Authorization: Bearer <token>`` names a configured token.

    Returns the caller's identity: the hex SHA-256 of its token (None when auth is off), so
    that a resource can belong to the token that created it without the server keeping the
    token itself anywhere but in its settings. Every configured token is compared, in
    constant time (:func:`hmac.compare_digest`), whichever matches; the token is never logged.
    """
    if not settings.auth_enabled:
        return None
    scheme, _, token = (request.headers.get("authorization") or "").partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise UnauthorizedError("this server needs `Authorization: Bearer <token>`", field="authorization")
    given = token.strip().encode()
    matched = False
    for t in settings.auth_tokens:
        matched |= hmac.compare_digest(given, t.encode())
    if not matched:
        raise UnauthorizedError("the bearer token is not valid", field="authorization")
    return hashlib.sha256(given).hexdigest()


CallerDep = Annotated[str | None, Depends(require_token)]
"""The caller's identity (see :func:`require_token`): ``caller: CallerDep`` in a handler's signature."""
