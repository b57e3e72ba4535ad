"""``GET /metrics``: Prometheus text exposition (see :mod:`service.metrics` for the series)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ..dependencies import MetricsDep, PoolDep
from ..metrics import CONTENT_TYPE_LATEST

router = APIRouter(tags=["metrics"])


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {CONTENT_TYPE_LATEST: {}}}})
async def metrics(metrics: MetricsDep, pool: PoolDep) -> Response:
    return Response(metrics.render(pool), media_type=CONTENT_TYPE_LATEST)
