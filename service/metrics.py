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
``sre_ready``                          gauge      1 while every worker is warm, 0 otherwise
``sre_workers_warm``                   gauge      workers warm now (idle or busy)
``sre_worker_restarts_total``          counter    ``reason``: died (any signal, a crash), timeout (killed
                                                  after a 504), start_failed
``sre_memory_budget_bytes``            gauge      memory admitted analyses may reserve now (auto: follows
                                                  the workers' idle memory)
``sre_memory_reserved_bytes``          gauge      estimates of the admitted (running + waiting) requests
``sre_job_peak_memory_bytes``          histogram  each job's measured peak memory in its worker
``sre_memory_estimate_exceeded_total`` counter    jobs whose measured peak exceeded their estimate
``sre_maps``                           gauge      terrain maps held
``sre_map_scans_total``                counter    scans fused into maps
=====================================  =========  =======================================================
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Mapping

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Gauge, Histogram, generate_latest

if TYPE_CHECKING:  # pragma: no cover
    from .pool import JobStats, WorkPool

logger = logging.getLogger(__name__)

__all__ = ["Metrics", "CONTENT_TYPE_LATEST"]

_MEMORY_BUCKETS_BYTES = tuple(2.0 ** k for k in range(24, 36))   # 16 MiB .. 32 GiB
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
        self.warm = Gauge("sre_workers_warm", "Workers warm now (idle or busy).", registry=r)
        self.restarts = Counter("sre_worker_restarts", "Workers replaced, by reason.", ["reason"], registry=r)
        for reason in ("died", "timeout", "start_failed"):
            self.restarts.labels(reason)
        self.budget = Gauge("sre_memory_budget_bytes", "Memory admitted analyses may reserve.", registry=r)
        self.reserved = Gauge("sre_memory_reserved_bytes", "Estimated memory of the admitted requests.", registry=r)
        self.job_peak = Histogram("sre_job_peak_memory_bytes", "Measured peak memory of a job in its worker.",
                                  buckets=_MEMORY_BUCKETS_BYTES, registry=r)
        self.exceeded = Counter("sre_memory_estimate_exceeded", "Jobs whose measured peak exceeded the estimate.",
                                registry=r)

    def observe_job(self, stats: "JobStats") -> None:
        """A finished job's measured memory (see :class:`service.pool.JobStats`)."""
        if stats.peak_bytes is None:
            return
        self.job_peak.observe(stats.peak_bytes)
        if stats.memory_bytes and stats.peak_bytes > stats.memory_bytes:
            self.exceeded.inc()
            logger.warning("a job's measured peak memory (%.0f MiB) exceeded its estimate (%.0f MiB): "
                           "the memory model (service/memory.py) needs a refit", stats.peak_bytes / 2**20,
                           stats.memory_bytes / 2**20)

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
            self.ready.set(1 if pool.ready else 0)
            self.warm.set(pool.warm)
            budget = pool.budget()
            self.budget.set(budget if budget is not None else float("nan"))
            self.reserved.set(pool.reserved_bytes)
        return generate_latest(self.registry)
