"""Service settings: typed, read once from ``SRE_*`` environment variables, defaults that work.

========================  ========================  ========================================================
variable                  default                   meaning
========================  ========================  ========================================================
``SRE_HOST``              ``127.0.0.1``             address ``sre serve`` binds
``SRE_PORT``              ``8000``                  port ``sre serve`` binds (0 = any free port)
``SRE_WORKERS``           CPU count (at most 8)     analyses run at once (worker processes or threads)
``SRE_EXECUTOR``          ``process``               ``process`` (spawned worker processes) or ``thread``
``SRE_QUEUE_SIZE``        half ``SRE_WORKERS``      requests that may wait for a worker; beyond: 429. One per
                          (rounded up)              two workers: under overload an admitted request waits
                                                    about half an analysis, so its latency stays within 2x
                                                    of an unloaded one (BENCHMARKS.md)
``SRE_MAX_BODY_BYTES``    ``67108864`` (64 MiB)     largest request body; beyond: 413 ``body_too_large``
``SRE_MAX_POINTS``        ``2000000``               largest scan (rows, or height*width of a cloud): 413
``SRE_MAX_ANSWER_BYTES``  ``134217728`` (128 MiB)   largest layers of one answer (grid x layers asked): 422
``SRE_REQUEST_TIMEOUT_S`` ``60``                    longest wait for a worker plus the analysis: 504 (the
                                                    worker is killed and replaced)
``SRE_MEMORY_BUDGET_BYTES`` (auto)                  memory running + waiting analyses may reserve (their
                                                    estimates); beyond: 429 ``memory_full``, a request that
                                                    never fits: 413. Auto: 0.8 x the cgroup limit (else 0.5 x
                                                    the host's memory) minus the idle server and workers;
                                                    0 = no memory admission
``SRE_SHUTDOWN_GRACE_S``  ``10``                    on shutdown, running jobs get this long, then SIGKILL
``SRE_WORKER_START_TIMEOUT_S`` ``120``              longest start of one worker (spawn, imports, warm-up)
``SRE_WORKER_ARENA_MB``   ``64``                    shared memory per direction between the server and each
                                                    worker process, for a job's and an answer's large arrays
                                                    (service.frames; pages taken as used, 8 MiB kept);
                                                    0 = everything through the worker's pipe
``SRE_AUTH_TOKENS``       (empty: auth off)         bearer tokens, comma-separated or a JSON list
``SRE_CORS_ORIGINS``      (empty: CORS off)         allowed browser origins, comma-separated or a JSON list
``SRE_MAX_MAPS``          ``32``                    terrain maps held at once; beyond: 409 ``too_many_maps``
``SRE_MAX_MAP_BYTES``     ``1073741824`` (1 GiB)    what the maps may hold together (state and layers; a
                                                    200 x 200 map with 16 yaw bins: 5 MB); beyond: 409
``SRE_MAP_TTL_S``         ``3600``                  a map idle this long is deleted
``SRE_MAP_DIR``           (empty: memory only)      folder where maps are written after each scan, reloaded at start
``SRE_LOG_LEVEL``         ``info``                  uvicorn and service log level (no ``trace``: it would log
                                                    request headers, bearer tokens included)
========================  ========================  ========================================================

>>> Settings(workers=2, auth_tokens="a, b").auth_tokens
['a', 'b']
"""

from __future__ import annotations

import json
import os
from typing import Annotated, Any, Literal

from pydantic import (Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, field_validator,
                      model_validator)
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from .frames import ARENA_HALF_BYTES

__all__ = ["Settings", "DEFAULT_MAX_BODY_BYTES", "DEFAULT_MAX_POINTS", "DEFAULT_MAX_ANSWER_BYTES", "default_workers"]

DEFAULT_MAX_BODY_BYTES = 64 * 1024 * 1024
"""64 MiB: 2 M points of (x, y, z) float64 fit, with room for JSON's base64 of 1.3 M."""
DEFAULT_MAX_POINTS = 2_000_000
"""About 8 sweeps of a 128-beam lidar; an analysis of that many takes tens of seconds."""
DEFAULT_MAX_ANSWER_BYTES = 128 * 1024 * 1024
"""128 MiB: every layer of sre's largest grid (10^6 cells) at 16 yaw bins (74 MB), also as JSON."""
MAX_DEFAULT_WORKERS = 8


def default_workers() -> int:
    """The CPUs this process may use, at most 8 (each worker holds a copy of numpy/open3d)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return max(1, min(n, MAX_DEFAULT_WORKERS))


def _str_list(value: Any) -> Any:
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            return json.loads(text)
        return [t.strip() for t in text.split(",") if t.strip()]
    return value


class Settings(BaseSettings):
    """Everything an operator may set; see the module docstring for the environment variables."""

    model_config = SettingsConfigDict(env_prefix="SRE_", frozen=True, extra="forbid")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    workers: PositiveInt = Field(default_factory=default_workers)
    executor: Literal["process", "thread"] = "process"
    queue_size: int = Field(-1, ge=-1, description="-1: half the workers, rounded up")
    max_body_bytes: PositiveInt = DEFAULT_MAX_BODY_BYTES
    max_points: PositiveInt = DEFAULT_MAX_POINTS
    max_answer_bytes: PositiveInt = DEFAULT_MAX_ANSWER_BYTES
    request_timeout_s: PositiveFloat = 60.0
    memory_budget_bytes: NonNegativeInt | None = None
    shutdown_grace_s: NonNegativeFloat = 10.0
    worker_start_timeout_s: PositiveFloat = 120.0
    worker_arena_mb: NonNegativeInt = Field(ARENA_HALF_BYTES >> 20, le=4096)
    auth_tokens: Annotated[list[str], NoDecode] = Field(default_factory=list)
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    log_level: Literal["critical", "error", "warning", "info", "debug"] = "info"
    max_maps: int = Field(32, ge=0)
    max_map_bytes: PositiveInt = 1 << 30
    map_ttl_s: PositiveFloat = 3600.0
    map_dir: str | None = None

    @field_validator("map_dir", mode="before")
    @classmethod
    def _no_empty_dir(cls, value: Any) -> Any:
        return None if value == "" else value

    @model_validator(mode="after")
    def _queue_default(self) -> "Settings":
        if self.queue_size == -1:
            object.__setattr__(self, "queue_size", (self.workers + 1) // 2)
        return self

    @field_validator("auth_tokens", "cors_origins", mode="before")
    @classmethod
    def _split(cls, value: Any) -> Any:
        return _str_list(value)

    @field_validator("auth_tokens")
    @classmethod
    def _tokens(cls, value: list[str]) -> list[str]:
        if any(not t or any(c.isspace() for c in t) for t in value):
            raise ValueError("auth tokens must be non-empty and contain no whitespace")
        return value

    @property
    def auth_enabled(self) -> bool:
        """True when at least one token is configured."""
        return bool(self.auth_tokens)

    @property
    def capacity(self) -> int:
        """Requests admitted at once: running (``workers``) plus waiting (``queue_size``)."""
        return self.workers + self.queue_size

    def public(self) -> dict[str, Any]:
        """The limits a client may know (no tokens), for ``GET /v1/info``."""
        return {"max_body_bytes": self.max_body_bytes, "max_points": self.max_points,
                "max_answer_bytes": self.max_answer_bytes, "workers": self.workers,
                "executor": self.executor, "queue_size": self.queue_size,
                "request_timeout_s": self.request_timeout_s, "auth": self.auth_enabled,
                "max_maps": self.max_maps, "max_map_bytes": self.max_map_bytes, "map_ttl_s": self.map_ttl_s, "map_persistence": self.map_dir is not None}
