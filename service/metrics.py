"""Prometheus metrics (``GET /metrics``), one registry per app so tests can build many apps.

=====================================  =========  =======================================================
metric                                 type       labels / meaning
=====================================  =========  =======================================================
``sre_http_requests_total``            counter    ``method``, ``path`` (route template), ``status``
``sre_http_request_duration_seconds``  histogram  ``path``: request start to last byte sent
``sre_stage_duration_seconds``         histogram  ``stage``: queue, decode, transform, voxel, mesh, slope,
                                                  roughness, plane, ellipse, layers, report, encode, total
``sre_points_processed_total``         counter    raw points of every analysed scan
``sre_analyses_total``                 counter    ``recommended_mode`` (``none`` when no mode is feasible)
``sre_errors_total``                   counter    ``code``: the error code sent (queue_full, invalid, ...)
``sre_queue_admitted``                 gauge      requests running plus waiting
``sre_queue_running``                  gauge      requests running on a worker
``sre_workers`` / ``sre_queue_size``   gauge      configured capacity
``sre_ready``                          gauge      1 once the workers are warm, 0 otherwise
``sre_maps``                           gauge      terrain maps held
``sre_map_scans_total``                counter    scans fused into maps
=====================================  =========  =======================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Gauge, Histogram, generate_latest

if TYPE_CHECKING:  # pragma: no cover
    from .pool import WorkPool

__all__ = ["Metrics", "CONTENT_TYPE_LATEST"]

_LATENCY_BUCKETS_S = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)


class Metrics:
    """The service's collectors in their own :class:`CollectorRegistry`."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        self.requests = Counter("sre_http_requests", "HTTP requests answered.", ["method", "path", "status"],
                                registry=r)
        self.latency = Histogram("sre_http_request_duration_seconds", "HTTP request latency.", ["path"],
                                 buckets=_LATENCY_BUCKETS_S, registry=r)
        self.stages = Histogram("sre_stage_duration_seconds", "Duration of each stage of an analysis.", ["stage"],
                                buckets=_LATENCY_BUCKETS_S, registry=r)
        self.points = Counter("sre_points_processed", "Raw points of the scans analysed.", registry=r)
        self.analyses = Counter("sre_analyses", "Analyses answered, by recommended mode.", ["recommended_mode"],
                                registry=r)
        self.errors = Counter("sre_errors", "Error answers by code.", ["code"], registry=r)
        self.admitted = Gauge("sre_queue_admitted", "Requests running or waiting for a worker.", registry=r)
        self.running = Gauge("sre_queue_running", "Requests running on a worker.", registry=r)
        self.workers = Gauge("sre_workers", "Configured workers.", registry=r)
        self.queue_size = Gauge("sre_queue_size", "Configured wait queue length.", registry=r)
        self.ready = Gauge("sre_ready", "1 when the service is ready.", registry=r)
        self.maps = Gauge("sre_maps", "Terrain maps held.", registry=r)
        self.map_scans = Counter("sre_map_scans", "Scans fused into terrain maps.", registry=r)

    def observe_analysis(self, points: int, timings_ms: Mapping[str, float], recommended_mode: str | None) -> None:
        self.points.inc(points)
        self.analyses.labels(recommended_mode or "none").inc()
        for stage, ms in timings_ms.items():
            self.stages.labels(stage).observe(ms / 1e3)

    def render(self, pool: "WorkPool | None" = None) -> bytes:
        """The text exposition format, gauges refreshed from `pool`."""
        if pool is not None:
            self.admitted.set(pool.admitted)
            self.running.set(pool.running)
            self.workers.set(pool.workers)
            self.queue_size.set(pool.queue_size)
        return generate_latest(self.registry)
