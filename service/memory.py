"""Memory admission: the budget (from the cgroup or the host) and the peak-memory model of one analysis.

The model (measured by ``python -m tests.bench.bench_memory``, which prints the measurement
beside these coefficients and refits them; BENCHMARKS.md has the table) gives the peak
resident memory one ``POST /v1/analyze`` adds to the service, worker and server together:

    worker peak = BASE + PER_POINT * N + PER_CELL * cells + PER_FEASIBLE * cells * yaw_bins * modes
                  + PER_JSON_BYTE * json_body_bytes + PER_ANSWER_BYTE * answer_bytes
    server share = SERVER_COPIES * (body_bytes + answer_bytes)

with N the scan's raw points, ``cells`` = rows x cols of the layer grid, ``modes`` the robot's
locomotion modes, ``body_bytes`` the request body (``json_body_bytes``: the same for a JSON
body, 0 for msgpack: decoding JSON and its base64 costs more) and ``answer_bytes`` the encoded
layers asked for (base64 in JSON). The server's share is its copies of the body (read, then
pickled to the worker) and of the answer (unpickled, then sent). The worker measures each job's real peak (:mod:`service.worker`); a job
that exceeds its estimate is logged and counted (``sre_memory_estimate_exceeded_total``).

The budget (``SRE_MEMORY_BUDGET_BYTES``) is what running and waiting analyses may reserve
together. By default it follows the memory limit: the cgroup's (v2 ``memory.max``, v1
``memory.limit_in_bytes``, the smallest on the path to the root) when there is one, else the
host's ``MemTotal``, times :data:`CGROUP_SHARE` (or :data:`HOST_SHARE`), minus what the server
and its idle workers hold (anonymous memory, measured by the workers between jobs).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

__all__ = ["MemoryModel", "MODEL", "memory_limit", "default_budget", "read_status", "CGROUP_SHARE", "HOST_SHARE",
           "WORKER_IDLE_GUESS_BYTES"]

CGROUP_SHARE = 0.8
"""Share of a cgroup's limit the service may fill (the rest: page cache of its libraries, slack)."""
HOST_SHARE = 0.5
"""Share of the host's memory when no cgroup limit applies (other programs live there too)."""
WORKER_IDLE_GUESS_BYTES = 160 * 2**20
"""A starting worker's idle memory until it has measured its own (numpy, scipy, open3d, numba loaded)."""
_NO_LIMIT = 1 << 60   # cgroup v1 says "no limit" with a huge number (9223372036854771712)


@dataclass(frozen=True)
class MemoryModel:
    """Peak memory of one analysis [bytes] (see the module docstring for the formula)."""

    base: float
    per_point: float
    per_cell: float
    per_feasible: float
    per_json_byte: float
    per_answer_byte: float
    server_copies: float

    def worker_bytes(self, *, points: int, cells: int, yaw_bins: int, modes: int, json_body_bytes: int,
                     answer_bytes: int) -> float:
        return (self.base + self.per_point * points + self.per_cell * cells
                + self.per_feasible * cells * yaw_bins * modes + self.per_json_byte * json_body_bytes
                + self.per_answer_byte * answer_bytes)

    def estimate(self, *, points: int, cells: int, yaw_bins: int, modes: int, body_bytes: int, json_body: bool,
                 answer_bytes: int) -> int:
        """Worker peak plus the server's copies of the body and the answer [bytes].

        >>> MODEL.estimate(points=0, cells=0, yaw_bins=16, modes=2, body_bytes=0, json_body=False,
        ...                answer_bytes=0) == MODEL.base
        True
        """
        worker = self.worker_bytes(points=points, cells=cells, yaw_bins=yaw_bins, modes=modes,
                                   json_body_bytes=body_bytes if json_body else 0, answer_bytes=answer_bytes)
        return int(worker + self.server_copies * (body_bytes + answer_bytes))


MODEL = MemoryModel(base=32e6, per_point=1750.0, per_cell=120.0, per_feasible=3.5, per_json_byte=5.5,
                    per_answer_byte=3.0, server_copies=2.0)
"""The bench's tightest upper bound over 13 cases (30k to 1M points, 10^4 to 10^6 cells, msgpack and JSON;
2026-12-15, 2-core VM) times 1.25, rounded up; measured / model was 0.35 to 0.88 with the values before it."""


def read_status(path: str = "/proc/self/status") -> dict[str, int]:
    """VmRSS, VmHWM and RssAnon of a process [bytes] (Linux); {} elsewhere."""
    out: dict[str, int] = {}
    try:
        with open(path, "rb") as f:
            for line in f:
                key, _, value = line.partition(b":")
                if key in (b"VmRSS", b"VmHWM", b"RssAnon"):
                    out[key.decode()] = int(value.split()[0]) * 1024
    except OSError:
        pass
    return out


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    if text == "max":
        return None
    try:
        value = int(text)
    except ValueError:
        return None
    return value if 0 < value < _NO_LIMIT else None


def _cgroup_limits(root: Path, proc_cgroup: Path) -> list[int]:
    """Every memory limit on this process's cgroup path (v2 unified and v1 memory hierarchy)."""
    try:
        lines = proc_cgroup.read_text().splitlines()
    except OSError:
        return []
    limits = []
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        _, controllers, rel = parts
        if controllers == "":                       # v2
            base, name = root, "memory.max"
            if not (root / "cgroup.controllers").exists() and (root / "unified").is_dir():
                base = root / "unified"
        elif "memory" in controllers.split(","):    # v1
            base, name = root / "memory", "memory.limit_in_bytes"
        else:
            continue
        rel_parts = [p for p in rel.strip("/").split("/") if p]
        # Walk from the process's own cgroup up to the root. Inside a container the
        # hierarchy is often mounted at its own cgroup, so the relative path may not exist.
        for depth in range(len(rel_parts), -1, -1):
            value = _read_int(base.joinpath(*rel_parts[:depth], name))
            if value is not None:
                limits.append(value)
    return limits


def memory_limit(root: str | os.PathLike[str] = "/sys/fs/cgroup",
                 proc_cgroup: str | os.PathLike[str] = "/proc/self/cgroup",
                 meminfo: str | os.PathLike[str] = "/proc/meminfo") -> tuple[int | None, str]:
    """(limit [bytes], where it comes from: ``"cgroup"`` or ``"host"``); (None, "unknown") if neither is readable."""
    limits = _cgroup_limits(Path(root), Path(proc_cgroup))
    if limits:
        return min(limits), "cgroup"
    try:
        for line in Path(meminfo).read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024, "host"
    except (OSError, ValueError, IndexError):
        pass
    return None, "unknown"


def default_budget(limit: int | None, source: str, idle_bytes: Callable[[], int]) -> Callable[[], int | None]:
    """The budget callable: share of `limit` minus the current idle footprint (None: no limit known)."""
    if limit is None:
        return lambda: None
    share = CGROUP_SHARE if source == "cgroup" else HOST_SHARE
    return lambda: int(share * limit) - idle_bytes()
