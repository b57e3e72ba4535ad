"""Process pool vs thread pool: throughput and /v1/health latency under load (not part of `make test`).

    .venv/bin/python -m tests.service.bench_executor [--workers 2] [--requests 24] [--clients 4]

For each executor a real server starts on a free loopback port; ``clients`` threads post
``requests`` dense scans (33 000 points, default grid) while another thread probes
``/v1/health`` every 20 ms. Prints analyses/s and health latency p50 / p99 / max.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import msgpack
import numpy as np

from api import codec

from ._server import running_server


def _body() -> bytes:
    from sre import scenes

    scan = scenes.doorway().scan(scenes.SpinningLidar(rings=32, fov_up_deg=15, fov_down_deg=-25,
                                                      azimuth_step_deg=0.2), seed=0, with_seen_area=False)
    return msgpack.packb({"points": codec.encode_array(scan.points.astype("<f4"), binary=True),
                          "pose": {"matrix": np.asarray(scan.base_pose).tolist()},
                          "sensor_to_base": {"matrix": np.asarray(scan.sensor_to_base).tolist()}})


def bench(executor: str, workers: int, n_requests: int, n_clients: int, body: bytes) -> dict[str, float]:
    with running_server(workers=workers, queue_size=n_clients, executor=executor, request_timeout_s=120) as server:
        stop = threading.Event()
        latencies: list[float] = []

        def probe() -> None:
            with server.client(10.0) as c:
                while not stop.is_set():
                    t0 = time.perf_counter()
                    c.get("/v1/health")
                    latencies.append(time.perf_counter() - t0)
                    time.sleep(0.02)

        def post(_: int) -> int:
            with server.client(120.0) as c:
                return c.post("/v1/analyze", content=body, headers={"Content-Type": codec.MSGPACK}).status_code

        prober = threading.Thread(target=probe)
        prober.start()
        t0 = time.perf_counter()
        with ThreadPoolExecutor(n_clients) as ex:
            statuses = list(ex.map(post, range(n_requests)))
        elapsed = time.perf_counter() - t0
        stop.set()
        prober.join(15)
    lat = sorted(latencies)
    return {"ok": statuses.count(200), "analyses_per_s": n_requests / elapsed,
            "health_p50_ms": statistics.median(lat) * 1e3, "health_p99_ms": lat[int(0.99 * (len(lat) - 1))] * 1e3,
            "health_max_ms": lat[-1] * 1e3}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--requests", type=int, default=24)
    p.add_argument("--clients", type=int, default=4)
    args = p.parse_args()
    body = _body()
    for executor in ("process", "thread"):
        r = bench(executor, args.workers, args.requests, args.clients, body)
        print(f"{executor:8s} workers={args.workers} " + " ".join(f"{k}={v:.1f}" for k, v in r.items()))  # noqa: T201


if __name__ == "__main__":
    main()
