"""The ASGI app: ``service.app:app``, built by :func:`create_app` from :class:`~service.settings.Settings`.

``create_app`` only wires: routers, error handlers, middleware (request metrics; CORS when
origins are configured), the supervised worker pool (:mod:`service.pool`) with its memory
budget (:mod:`service.memory`), the terrain-map store (maps are reloaded from ``SRE_MAP_DIR``
at start and idle ones evicted periodically) and the lifespan. On start-up the pool spawns
its workers and each runs one small warm-up analysis in the background: ``/v1/health``
answers at once, ``/v1/ready`` answers 503 (with the reason) until every worker is warm, and
again whenever a worker is being replaced; ``/v1/analyze`` is served as soon as one worker is warm.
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
from .memory import WORKER_IDLE_GUESS_BYTES, default_budget, memory_limit, read_status
from .overlays import OverlayStore
from .pool import WorkPool
from .routers import analyze, docs, health, maps, metrics, overlay, viewer
from .settings import Settings
from .work import warm_up

__all__ = ["create_app", "app"]

logger = logging.getLogger(__name__)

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


async def _announce_ready(app: FastAPI) -> None:
    pool, t0 = app.state.pool, time.perf_counter()
    if await pool.wait_ready(app.state.settings.worker_start_timeout_s * 2):
        logger.info("ready: %d %s worker(s) warm in %.0f ms; try GET /%s/info or POST /%s/analyze (docs: /docs)",
                    pool.workers, pool.kind, (time.perf_counter() - t0) * 1e3, API_VERSION, API_VERSION)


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
    state.server_idle_anon_bytes = read_status().get("RssAnon", 0)
    loaded = await asyncio.to_thread(state.maps.load)
    if loaded:
        logger.info("reloaded %d terrain map(s) from %s", loaded, state.maps.directory)
    state.metrics.maps.set(len(state.maps))
    await state.pool.start()
    tasks = [asyncio.create_task(_announce_ready(app)), asyncio.create_task(_evict_idle_maps(app))]
    try:
        yield
    finally:
        for task in tasks:
            task.cancel()
        await state.pool.close(grace_s=state.settings.shutdown_grace_s)


def _memory_budget(settings: Settings, app: FastAPI) -> Any:
    """The pool's budget: the setting (0 = none), else the default that follows the idle footprint."""
    if settings.memory_budget_bytes is not None:
        return settings.memory_budget_bytes or None
    limit, source = memory_limit()
    app.state.memory_limit = (limit, source)

    def idle() -> int:
        pool = app.state.pool
        workers = 0 if pool.kind == "thread" else sum(b or WORKER_IDLE_GUESS_BYTES for b in pool.idle_anon_per_worker)
        return getattr(app.state, "server_idle_anon_bytes", 0) + workers

    return default_budget(limit, source, idle)


def _openapi(app: FastAPI) -> dict[str, Any]:
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        components = schema.setdefault("components", {})
        schemas = components.setdefault("schemas", {})
        schemas.update(openapi_components(app.state.settings.max_points))
        for extra in (map_contract.openapi_components(), overlay_contract.openapi_components()):
            for name, definition in extra.items():      # shared models (PointsArray, ...) keep the server's bounds
                schemas.setdefault(name, definition)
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
    app.state.metrics = Metrics()
    app.state.pool = WorkPool(workers=settings.workers, queue_size=settings.queue_size,
                              executor=settings.executor, warm_up=warm_up,
                              memory_budget_bytes=_memory_budget(settings, app),
                              on_restart=lambda reason: app.state.metrics.restarts.labels(reason).inc(),
                              start_timeout_s=settings.worker_start_timeout_s,
                              arena_bytes=settings.worker_arena_mb << 20)
    app.state.maps = MapStore(max_maps=settings.max_maps, ttl_s=settings.map_ttl_s, directory=settings.map_dir,
                              max_bytes=settings.max_map_bytes)
    app.state.overlays = OverlayStore()

    app.include_router(analyze.router)
    app.include_router(maps.router)
    app.include_router(overlay.router)
    app.include_router(viewer.router)
    app.include_router(docs.router)
    app.include_router(health.router)
    app.include_router(metrics.router)
    install_error_handlers(app)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(settings.cors_origins), allow_methods=["GET", "POST", "PUT", "DELETE"],
                           allow_headers=["Authorization", "Content-Type", "Accept"])
    app.add_middleware(RequestMetricsMiddleware, metrics=app.state.metrics)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


app = create_app()
