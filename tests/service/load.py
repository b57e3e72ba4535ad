"""An asyncio load generator for a live server on loopback: unloaded latency, sustainable rate, overload.

Three phases, each bounded in count and time:

1. **one at a time**: `n` requests, one after the other: the latency with nobody else around;
2. **sustainable**: `concurrency` = workers clients in a closed loop for `seconds`: the
   completed analyses per second once every worker is busy, and their latency (the
   *unloaded* reference: every worker busy, nothing waiting, no request refused; on a machine
   with as many cores as workers it includes the workers' competition for the CPUs, which the
   one-at-a-time figure does not);
3. **overload**: an open loop at `factor` x the sustainable rate for `seconds` (requests sent on
   schedule whatever the answers), while ``/v1/health`` is probed every 50 ms.

Only loopback URLs are accepted (this tool must not send traffic anywhere else).
"""

from __future__ import annotations

import asyncio
import collections
import ipaddress
import statistics
import os
import time
from dataclasses import dataclass, field
from urllib.parse import urlsplit

from .loopback_client import TRANSPORT_ERRORS, LoopbackClient

__all__ = ["LoadReport", "run_load", "percentile"]

HEALTH_PERIOD_S = 0.05
MSGPACK = (("Content-Type", "application/msgpack"),)


def percentile(values: list[float], q: float) -> float:
    """The `q`-quantile (0..1) of `values`, nearest rank (no interpolation); NaN when empty."""
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(q * len(s) + 0.5)) - 1))]


@dataclass
class LoadReport:
    sequential_s: list[float] = field(default_factory=list)
    unloaded_s: list[float] = field(default_factory=list)
    sustainable_rps: float = 0.0
    offered_rps: float = 0.0
    overload_seconds: float = 0.0
    statuses: collections.Counter[int] = field(default_factory=collections.Counter)
    codes: collections.Counter[str] = field(default_factory=collections.Counter)
    admitted_s: list[float] = field(default_factory=list)
    health_s: list[float] = field(default_factory=list)
    health_failures: int = 0
    client_lag_max_s: float = 0.0       # the longest the load client's own event loop was late (a stalled machine)
    steal_max_s: float | None = None    # the most CPU time the hypervisor took from one vCPU in any 1 s (None: unknown)
    foreign_cpu_share: float | None = None  # other processes' CPU time in the overload, share of all CPUs (None: unknown)
    connections_opened: int = 0         # TCP connections the client opened in all three phases

    def summary(self) -> dict[str, float | int | dict[str, int]]:
        """The figures, in seconds and requests per second."""
        return {"sequential_p50_s": round(statistics.median(self.sequential_s), 4) if self.sequential_s else None,
                "sequential_p99_s": round(percentile(self.sequential_s, 0.99), 4),
                "unloaded_p50_s": round(statistics.median(self.unloaded_s), 4) if self.unloaded_s else None,
                "unloaded_p99_s": round(percentile(self.unloaded_s, 0.99), 4),
                "sustainable_rps": round(self.sustainable_rps, 2), "offered_rps": round(self.offered_rps, 2),
                "overload_seconds": round(self.overload_seconds, 1),
                "requests": sum(self.statuses.values()), "statuses": dict(sorted(self.statuses.items())),
                "error_codes": dict(self.codes),
                "admitted_p50_s": round(statistics.median(self.admitted_s), 4) if self.admitted_s else None,
                "admitted_p99_s": round(percentile(self.admitted_s, 0.99), 4),
                "admitted_p99_over_unloaded_p99": round(percentile(self.admitted_s, 0.99)
                                                        / percentile(self.unloaded_s, 0.99), 2),
                "admitted_p99_over_sequential_p99": round(percentile(self.admitted_s, 0.99)
                                                          / percentile(self.sequential_s, 0.99), 2),
                "health_probes": len(self.health_s), "health_failures": self.health_failures,
                "health_p99_ms": round(percentile(self.health_s, 0.99) * 1e3, 1),
                "health_max_ms": round(max(self.health_s) * 1e3, 1) if self.health_s else None,
                "client_lag_max_ms": round(self.client_lag_max_s * 1e3, 1),
                "connections_opened": self.connections_opened,
                "steal_max_ms_per_s": None if self.steal_max_s is None else round(self.steal_max_s * 1e3, 1),
                "foreign_cpu_share": None if self.foreign_cpu_share is None else round(self.foreign_cpu_share, 3)}

    def disturbed(self, *, client_lag_s: float = 0.4, steal_s: float = 0.25, foreign: float = 0.15) -> str | None:
        """Why this run measured the machine rather than the server (None: it did not).

        The client's own loop late by over `client_lag_s`, the hypervisor taking over `steal_s`
        of one vCPU in a second, or other processes using over `foreign` of all CPUs.
        """
        if self.client_lag_max_s > client_lag_s:
            return f"the load client's loop was {self.client_lag_max_s * 1e3:.0f} ms late"
        if self.steal_max_s is not None and self.steal_max_s > steal_s:
            return f"the hypervisor took {self.steal_max_s * 1e3:.0f} ms of one vCPU in a second"
        if self.foreign_cpu_share is not None and self.foreign_cpu_share > foreign:
            return f"other processes used {self.foreign_cpu_share:.0%} of the CPUs"
        return None


class _HostMeter:
    """What else ran on this machine while the load ran: CPU time of other processes, and the hypervisor's steal.

    Linux only (``/proc``); elsewhere every figure stays None. `ours` is the server's process
    group (its workers included) and this process. Steal is time a virtual machine's vCPU was
    runnable but the hypervisor ran something else: a process on that vCPU (the server, a
    worker) stalls while the load client, on another vCPU, may not notice.
    """

    TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")

    def __init__(self, group: int | None) -> None:
        self.group = group
        self.steal: collections.deque[tuple[float, list[int]]] = collections.deque()   # the last second's samples
        self.steal_max_s: float | None = None
        self.start = self._cpu()

    @staticmethod
    def _stat() -> list[list[int]] | None:
        try:
            with open("/proc/stat") as f:
                return [[int(v) for v in line.split()[1:]] for line in f if line.startswith("cpu")]
        except (OSError, ValueError):
            return None

    def _ours_ticks(self) -> int:
        from ._server import proc_stats

        return sum(int(f[11]) + int(f[12]) for pid, f in proc_stats()       # utime + stime, every thread
                   if pid == os.getpid() or (self.group is not None and int(f[2]) == self.group))

    def _cpu(self) -> tuple[float, int, int] | None:
        """(time, busy ticks of all CPUs, our processes' ticks)."""
        rows = self._stat()
        if rows is None:
            return None
        user, nice, system, _idle, _iowait, irq, softirq = rows[0][:7]
        return time.perf_counter(), user + nice + system + irq + softirq, self._ours_ticks()

    def tick(self) -> None:
        """Sample the steal of each vCPU (call every few tens of ms)."""
        rows = self._stat()
        if rows is None or len(rows[0]) < 8:
            return
        now = time.perf_counter()
        self.steal.append((now, [r[7] for r in rows[1:]]))
        while len(self.steal) > 2 and now - self.steal[1][0] >= 1.0:
            self.steal.popleft()
        worst = max(b - a for a, b in zip(self.steal[0][1], self.steal[-1][1])) * self.TICK_S
        self.steal_max_s = max(self.steal_max_s or 0.0, worst)

    def foreign_share(self) -> float | None:
        """CPU time of other processes since the start, as a share of all CPUs' time (0..1)."""
        end = self._cpu()
        if self.start is None or end is None:
            return None
        wall = (end[0] - self.start[0]) * (os.cpu_count() or 1)
        foreign = (end[1] - self.start[1]) - (end[2] - self.start[2])
        return max(0.0, foreign * self.TICK_S / wall)


def _loopback(url: str) -> str:
    host = urlsplit(url).hostname or ""
    try:
        ok = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"refusing non-loopback URL {url!r}")
    return url.rstrip("/")


async def _post(client: LoopbackClient, body: bytes, timeout_s: float) -> tuple[int, float, str | None]:
    t0 = time.perf_counter()
    status, answer = await client.request("POST", "/v1/analyze", body, MSGPACK, timeout_s=timeout_s)
    dt = time.perf_counter() - t0
    code = None
    if status != 200:
        try:
            import msgpack

            code = msgpack.unpackb(answer)["error"]["code"]
        except Exception:  # noqa: BLE001 - a body that is not ours is counted by its status alone
            code = "?"
    return status, dt, code


async def _load(url: str, body: bytes, *, unloaded: int, concurrency: int, sustain_s: float, factor: float,
                overload_s: float, timeout_s: float, server_group: int | None) -> LoadReport:
    rep = LoadReport()
    async with LoopbackClient(url) as c:
        for _ in range(unloaded):
            status, dt, _ = await _post(c, body, timeout_s)
            if status == 200:
                rep.sequential_s.append(dt)

        done, t_end = 0, time.perf_counter() + sustain_s

        async def closed_loop() -> None:
            nonlocal done
            while time.perf_counter() < t_end:
                status, dt, _ = await _post(c, body, timeout_s)
                done += status == 200
                if status == 200:
                    rep.unloaded_s.append(dt)

        t0 = time.perf_counter()
        await asyncio.gather(*(closed_loop() for _ in range(concurrency)))
        rep.sustainable_rps = done / (time.perf_counter() - t0)

        rep.offered_rps = factor * rep.sustainable_rps
        stop = asyncio.Event()

        async def health() -> None:
            while not stop.is_set():
                t = time.perf_counter()
                try:
                    status, _ = await c.request("GET", "/v1/health", timeout_s=5.0)
                    rep.health_s.append(time.perf_counter() - t)
                    rep.health_failures += status != 200
                except TRANSPORT_ERRORS:
                    rep.health_failures += 1
                await asyncio.sleep(HEALTH_PERIOD_S)

        async def one(at: float) -> None:
            await asyncio.sleep(max(0.0, at - time.perf_counter()))
            try:
                status, dt, code = await _post(c, body, timeout_s)
            except TRANSPORT_ERRORS as exc:
                rep.statuses[-1] += 1
                rep.codes[type(exc).__name__] += 1
                return
            rep.statuses[status] += 1
            if status == 200:
                rep.admitted_s.append(dt)
            elif code:
                rep.codes[code] += 1

        meter = _HostMeter(server_group)

        async def ticker() -> None:          # how late the client itself wakes, and the host's steal: the error
            while not stop.is_set():
                t = time.perf_counter()
                await asyncio.sleep(HEALTH_PERIOD_S)
                rep.client_lag_max_s = max(rep.client_lag_max_s, time.perf_counter() - t - HEALTH_PERIOD_S)
                meter.tick()

        prober = asyncio.create_task(health())
        clock = asyncio.create_task(ticker())
        t0 = time.perf_counter()
        n = int(rep.offered_rps * overload_s)
        await asyncio.gather(*(one(t0 + i / rep.offered_rps) for i in range(n)))
        rep.overload_seconds = time.perf_counter() - t0
        rep.foreign_cpu_share = meter.foreign_share()
        stop.set()
        await prober
        await clock
        rep.steal_max_s = meter.steal_max_s
        rep.connections_opened = c.opened
    return rep


def run_load(url: str, body: bytes, *, unloaded: int = 20, concurrency: int = 2, sustain_s: float = 10.0,
             factor: float = 4.0, overload_s: float = 30.0, timeout_s: float = 60.0,
             server_group: int | None = None) -> LoadReport:
    """The three phases against `url` (loopback only) with the msgpack request `body`.

    `server_group`: the server's process group, whose CPU time is not counted as another
    process's (`LoadReport.foreign_cpu_share`).
    """
    return asyncio.run(_load(_loopback(url), body, unloaded=unloaded, concurrency=concurrency,
                             sustain_s=sustain_s, factor=factor, overload_s=overload_s, timeout_s=timeout_s,
                             server_group=server_group))
