"""FastAPI dependencies: settings, the worker pool, metrics, auth. Tests swap them via ``dependency_overrides``."""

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

__all__ = ["get_settings", "get_pool", "get_metrics", "require_token", "caller_identity", "SettingsDep", "PoolDep",
           "MetricsDep", "IdentityDep"]


@lru_cache
def get_settings() -> Settings:
    """The settings from the environment, read once."""
    return Settings()


def get_pool(request: Request) -> WorkPool:
    return request.app.state.pool


def get_metrics(request: Request) -> Metrics:
    return request.app.state.metrics


SettingsDep = Annotated[Settings, Depends(get_settings)]
PoolDep = Annotated[WorkPool, Depends(get_pool)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]


def require_token(request: Request, settings: SettingsDep) -> None:
    """401 unless auth is off or ``Authorization: Bearer <token>`` names a configured token."""
    if not settings.auth_enabled:
        return
    scheme, _, token = (request.headers.get("authorization") or "").partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise UnauthorizedError("this server needs `Authorization: Bearer <token>`", field="authorization")
    given = token.strip().encode()
    if not any(hmac.compare_digest(given, t.encode()) for t in settings.auth_tokens):
        raise UnauthorizedError("the bearer token is not valid", field="authorization")


def caller_identity(request: Request, settings: SettingsDep) -> str | None:
    """Who is calling: the sha256 (hex) of the bearer token when auth is on, None when it is off.

    Maps belong to the identity that created them; the token itself is never stored or logged.
    Use after :func:`require_token` (the router's dependency), which has checked the token.
    """
    if not settings.auth_enabled:
        return None
    token = (request.headers.get("authorization") or "").partition(" ")[2].strip()
    return hashlib.sha256(token.encode()).hexdigest()


IdentityDep = Annotated[str | None, Depends(caller_identity)]
