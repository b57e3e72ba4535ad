"""The ASGI app: ``service.app:app``, built by :func:`create_app` from :class:`~service.settings.Settings`.

``create_app`` only wires: routers, error handlers, middleware (request metrics; CORS when
origins are configured), the worker pool, the terrain-map store and the lifespan (maps are
reloaded from ``SRE_MAP_DIR`` at start and idle ones evicted periodically). On start-up the pool is created
and every worker runs one small warm-up analysis in the background: ``/v1/health`` answers
at once, ``/v1/ready`` (and ``/v1/analyze``) answer 503 until the warm-up is done.
"""

from __future__ import annotations

import asyncio
import logging
import time
from contextlib import asynccontextmanager
from typing import Any, AsyncIterator

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from starlette.types import ASGIApp, Message, Receive, Scope, Send

import sre
from api import maps as map_contract
from api import overlay as overlay_contract
from api.schema import API_VERSION, openapi_components

from .dependencies import get_settings
from .errors import install_error_handlers
from .maps import MapStore
from .metrics import Metrics
from .overlays import OverlayStore
from .pool import WorkPool
from .routers import analyze, docs, health, maps, metrics, overlay, viewer
from .settings import Settings
from .work import warm_up

__all__ = ["create_app", "app", "WARM_UP_TIMEOUT_S"]

logger = logging.getLogger(__name__)

WARM_UP_TIMEOUT_S = 180.0
"""Longest start-up of the workers (spawning processes, importing numpy/scipy/open3d, one analysis)."""

MAP_EVICTION_PERIOD_S = 30.0
"""How often idle maps are looked for (at most; a shorter ``map_ttl_s`` checks 4 times per TTL)."""

DESCRIPTION = f"""\
Slope, roughness and empty-space (SRE) traversability analysis of one scan per request.

`POST /{API_VERSION}/analyze` takes `application/msgpack` (primary) or `application/json`; arrays
are `{{dtype, shape, data}}` with raw little-endian C-order bytes (base64 in JSON). Answers are
msgpack unless `Accept: application/json`. Errors are `{{error: {{code, message, field?}}}}`.
See `api/README.md` in the repository for the contract with examples.
"""


class RequestMetricsMiddleware:
    """Counts every HTTP answer by method, route template and status, and times it."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = 500
        t0 = time.perf_counter()

        async def send_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            path = getattr(scope.get("route"), "path", "unmatched")
            self.metrics.requests.labels(scope["method"], path, str(status)).inc()
            self.metrics.latency.labels(path).observe(time.perf_counter() - t0)


async def _warm_up(app: FastAPI) -> None:
    state = app.state
    t0 = time.perf_counter()
    try:
        results = await asyncio.wait_for(state.pool.broadcast(warm_up), WARM_UP_TIMEOUT_S)
    except asyncio.CancelledError:
        raise
    except Exception as exc:  # noqa: BLE001 - reported through /v1/ready and the log, never swallowed
        logger.exception("worker warm-up failed; the server stays not ready")
        state.not_ready_reason = f"worker warm-up failed: {type(exc).__name__}: {exc}"
        return
    state.defaults = results[0]
    state.ready = True
    state.not_ready_reason = None
    state.metrics.ready.set(1)
    logger.info("ready: %d %s worker(s) warm in %.0f ms; try GET /%s/info or POST /%s/analyze (docs: /docs)",
                state.pool.workers, state.pool.kind, (time.perf_counter() - t0) * 1e3, API_VERSION, API_VERSION)


async def _evict_idle_maps(app: FastAPI) -> None:
    store: MapStore = app.state.maps
    period = min(MAP_EVICTION_PERIOD_S, store.ttl_s / 4.0)
    while True:
        await asyncio.sleep(period)
        store.evict_idle()
        app.state.metrics.maps.set(len(store))


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    state = app.state
    loaded = await asyncio.to_thread(state.maps.load)
    if loaded:
        logger.info("reloaded %d terrain map(s) from %s", loaded, state.maps.directory)
    state.metrics.maps.set(len(state.maps))
    await state.pool.start()
    tasks = [asyncio.create_task(_warm_up(app)), asyncio.create_task(_evict_idle_maps(app))]
    try:
        yield
    finally:
        state.ready = False
        state.not_ready_reason = "the server is shutting down"
        state.metrics.ready.set(0)
        for task in tasks:
            task.cancel()
        await state.pool.close()


def _openapi(app: FastAPI) -> dict[str, Any]:
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        components = schema.setdefault("components", {})
        components.setdefault("schemas", {}).update(openapi_components())
        components["schemas"].update(map_contract.openapi_components())
        components["schemas"].update(overlay_contract.openapi_components())
        components["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer",
                                                    "description": "Only when the server has SRE_AUTH_TOKENS."}}
        app.openapi_schema = schema
    return app.openapi_schema


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service, configured by `settings` (default: the environment, ``SRE_*``).

    Examples
    --------
    ::

        app = create_app(Settings(workers=2, queue_size=4, auth_tokens=["secret"]))
        uvicorn.run(app, host="127.0.0.1", port=8000)
    """
    settings = settings or get_settings()
    app = FastAPI(title="SRE traversability service", version=sre.__version__, description=DESCRIPTION,
                  lifespan=_lifespan, docs_url=None, redoc_url=None)   # offline docs: routers/docs.py
    app.state.settings = settings
    app.state.pool = WorkPool(workers=settings.workers, queue_size=settings.queue_size,
                              executor=settings.executor)
    app.state.metrics = Metrics()
    app.state.maps = MapStore(max_maps=settings.max_maps, ttl_s=settings.map_ttl_s, directory=settings.map_dir)
    app.state.overlays = OverlayStore()
    app.state.ready = False
    app.state.not_ready_reason = "the workers are warming up"
    app.state.defaults = None
    app.dependency_overrides[get_settings] = lambda: settings

    app.include_router(analyze.router)
    app.include_router(maps.router)
    app.include_router(overlay.router)
    app.include_router(viewer.router)
    app.include_router(docs.router)
    app.include_router(health.router)
    app.include_router(metrics.router)
    install_error_handlers(app)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(settings.cors_origins), allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["Authorization", "Content-Type", "Accept"])
    app.add_middleware(RequestMetricsMiddleware, metrics=app.state.metrics)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


app = create_app()
