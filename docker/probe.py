"""Client side of ``docker/test``: checks a running SRE server and measures its throughput.

Runs inside the image under test (``docker run --network host sre:test python probe.py ...``),
so it needs nothing on the host but Docker. Only loopback URLs are accepted, and every
loop is bounded in count and in time.

    python probe.py analyze --url http://127.0.0.1:8000   # msgpack POST, answer == sre.analyze
    python probe.py bad     --url http://127.0.0.1:8000   # malformed requests -> 4xx with error codes
    python probe.py load    --url http://127.0.0.1:8080 --requests 40 --concurrency 4 --max-seconds 90
    python probe.py flood   --url http://127.0.0.1:8000 --requests 16 --concurrency 4   # 200 / 413 / 429 only
    python probe.py maps    --url http://127.0.0.1:8082 --replica http://127.0.0.1:8001 --replica http://127.0.0.1:8002
                            # maps through a balancer that hashes on the map id: each stays on one replica

Each command prints one JSON line and exits 0 when its checks hold, 1 otherwise.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import statistics
import sys
import threading
import time
from typing import Any
from urllib.parse import urlsplit

import httpx
import msgpack
import numpy as np

from api import codec
from api.example_scan import example_points, example_request

MSGPACK = "application/msgpack"
SENSOR_TO_BASE = {"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]}


def loopback_url(url: str) -> str:
    """`url` if its host is a loopback address (the only kind this tool may send traffic to)."""
    host = urlsplit(url).hostname or ""
    ok = host == "localhost"
    if not ok:
        try:
            ok = ipaddress.ip_address(host).is_loopback
        except ValueError:
            ok = False
    if not ok:
        raise SystemExit(f"refusing non-loopback URL {url!r}")
    return url.rstrip("/")


def post(client: httpx.Client, url: str, body: bytes, content_type: str = MSGPACK) -> httpx.Response:
    return client.post(f"{url}/v1/analyze", content=body, headers={"Content-Type": content_type})


def cmd_analyze(args: argparse.Namespace) -> dict[str, Any]:
    """POST the example scan as msgpack, all layers back; compare with sre.analyze in this process."""
    import sre

    body = msgpack.packb(example_request(binary=True))
    t0 = time.perf_counter()
    with httpx.Client(timeout=args.timeout) as client:
        r = post(client, args.url, body)
    latency = time.perf_counter() - t0
    out: dict[str, Any] = {"status": r.status_code, "content_type": r.headers.get("content-type"),
                           "request_bytes": len(body), "answer_bytes": len(r.content),
                           "latency_s": round(latency, 3)}
    problems = []
    if r.status_code != 200 or r.headers.get("content-type") != MSGPACK:
        problems.append(f"expected 200 {MSGPACK}, got {r.status_code} {r.headers.get('content-type')}: "
                        f"{r.content[:300]!r}")
    else:
        answer = msgpack.unpackb(r.content)
        local = sre.analyze(example_points(), pose={"position": [0.0, 0.0, 0.0], "orientation": [0, 0, 0, 1.0]},
                            sensor_to_base=SENSOR_TO_BASE)
        out.update(recommended_mode=answer.get("recommended_mode"), grid=answer.get("grid"),
                   layers=len(answer.get("layers", {})), server_version=answer.get("version"),
                   server_total_ms=answer.get("timings_ms", {}).get("total"))
        if answer.get("recommended_mode") != local.recommended_mode:
            problems.append(f"recommended_mode {answer.get('recommended_mode')!r} != {local.recommended_mode!r}")
        if answer.get("frame_id") != "map" or (answer.get("grid") or {}).get("frame") != "map":
            problems.append("frame_id / grid.frame not echoed as 'map'")
        if list(answer.get("layers", {})) != list(local.layers):
            problems.append(f"layer names differ: {list(answer.get('layers', {}))} vs {list(local.layers)}")
        else:
            for name, want in local.layers.items():
                got = codec.decode_array(answer["layers"][name], field=name)
                if got.dtype != want.dtype or got.shape != want.shape or got.tobytes() != want.tobytes():
                    problems.append(f"layer {name} differs from sre.analyze ({got.dtype}{got.shape} vs "
                                    f"{want.dtype}{want.shape})")
        cost = codec.decode_array(answer["layers"]["cost"], field="cost") if "cost" in answer.get("layers", {}) \
            else np.zeros(0)
        out["cost_known_cells"] = int(np.isfinite(cost).sum())
        if out["cost_known_cells"] == 0:
            problems.append("the cost layer has no known cell")
    out["problems"] = problems
    return out


def cmd_bad(args: argparse.Namespace) -> dict[str, Any]:
    """Malformed requests get 4xx with the documented codes, and the server stays healthy."""
    cases = [
        ("points N x 2", msgpack.packb({"points": codec.encode_array(np.zeros((2, 2), "<f4"), binary=True)}),
         MSGPACK, 422, "invalid"),
        ("undecodable msgpack", b"\xc1\xc1 not msgpack", MSGPACK, 400, "undecodable"),
        ("text/plain body", b"hello", "text/plain", 415, "unsupported_media_type"),
    ]
    results, problems = [], []
    with httpx.Client(timeout=args.timeout) as client:
        for name, body, ctype, status, code in cases:
            r = post(client, args.url, body, ctype)
            try:
                err = msgpack.unpackb(r.content) if r.headers.get("content-type") == MSGPACK else r.json()
                got_code = err["error"]["code"]
            except Exception:  # noqa: BLE001 - reported below
                got_code = None
            results.append({"case": name, "status": r.status_code, "code": got_code})
            if r.status_code != status or got_code != code:
                problems.append(f"{name}: expected {status} {code}, got {r.status_code} {got_code}")
        health = client.get(f"{args.url}/v1/health")
        if health.status_code != 200:
            problems.append(f"/v1/health answered {health.status_code} after the bad requests")
    return {"cases": results, "problems": problems}


def cmd_load(args: argparse.Namespace) -> dict[str, Any]:
    """`requests` POSTs (example scan, `cost` layer back) from `concurrency` clients, bounded in time."""
    body = msgpack.packb(example_request(binary=True, layers=["cost"]))
    lock = threading.Lock()
    state: dict[str, Any] = {"next": 0, "deadline": None}
    latencies: list[float] = []
    statuses: dict[str, int] = {}

    def take() -> bool:
        with lock:
            if state["deadline"] is None:       # the clock starts with the first counted request
                state["deadline"] = time.monotonic() + args.max_seconds
            if state["next"] >= args.requests or time.monotonic() > state["deadline"]:
                return False
            state["next"] += 1
            return True

    def worker() -> None:
        with httpx.Client(timeout=args.timeout) as client:
            for _ in range(args.warmup):        # per client, not counted: connections, worker caches
                post(client, args.url, body)
            barrier.wait()
            while take():
                t0 = time.perf_counter()
                try:
                    r = post(client, args.url, body)
                    key = str(r.status_code)
                except httpx.HTTPError as exc:
                    key = type(exc).__name__
                dt = time.perf_counter() - t0
                with lock:
                    statuses[key] = statuses.get(key, 0) + 1
                    if key == "200":
                        latencies.append(dt)

    barrier = threading.Barrier(args.concurrency + 1)
    threads = [threading.Thread(target=worker, daemon=True) for _ in range(args.concurrency)]
    for t in threads:
        t.start()
    barrier.wait(timeout=args.max_seconds)
    t0 = time.perf_counter()
    for t in threads:
        t.join(timeout=args.max_seconds + args.timeout)
    elapsed = time.perf_counter() - t0
    ok = statuses.get("200", 0)
    lat = sorted(latencies)
    out = {"url": args.url, "requests": sum(statuses.values()), "ok": ok, "statuses": statuses,
           "concurrency": args.concurrency, "elapsed_s": round(elapsed, 3),
           "throughput_rps": round(ok / elapsed, 3) if elapsed > 0 else 0.0,
           "p50_s": round(statistics.median(lat), 3) if lat else None,
           "p95_s": round(lat[min(len(lat) - 1, int(0.95 * len(lat)))], 3) if lat else None}
    out["problems"] = [] if ok == out["requests"] and ok > 0 else [f"non-200 answers: {statuses}"]
    return out


def _terrain(n: int, seed: int) -> bytes:
    """A msgpack request of `n` seeded points on a rolling floor 1.7 m below the sensor (30 x 30 m), `cost` back."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-15.0, 15.0, size=(n, 2))
    pts = np.column_stack([xy, -1.7 + 0.1 * np.sin(xy[:, 0]) + rng.normal(0.0, 0.01, n)])
    return msgpack.packb({"points": codec.encode_array(pts, binary=True), "layers": ["cost"]})


def cmd_flood(args: argparse.Namespace) -> dict[str, Any]:
    """`requests` scans from `concurrency` clients, alternately of `--points-max` (the server's maximum) and
    `--points-fit` points: only 200 / 413 / 429 may come back (no 5xx, no reset connection)."""
    bodies = [_terrain(args.points_max, 1), _terrain(args.points_fit, 2)]
    lock = threading.Lock()
    statuses: dict[str, int] = {}
    codes: dict[str, int] = {}
    sent = [0]
    deadline = time.monotonic() + args.max_seconds

    def worker(i: int) -> None:
        with httpx.Client(timeout=args.timeout) as client:
            while True:
                with lock:
                    if sent[0] >= args.requests or time.monotonic() > deadline:
                        return
                    body = bodies[sent[0] % 2]
                    sent[0] += 1
                try:
                    r = post(client, args.url, body)
                    key = str(r.status_code)
                    code = msgpack.unpackb(r.content)["error"]["code"] if r.status_code != 200 else None
                except httpx.HTTPError as exc:
                    key, code = type(exc).__name__, None
                except Exception:  # noqa: BLE001 - an answer that is not ours
                    code = "?"
                with lock:
                    statuses[key] = statuses.get(key, 0) + 1
                    if code:
                        codes[code] = codes.get(code, 0) + 1

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(args.concurrency)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=args.max_seconds + args.timeout)
    out = {"requests": sum(statuses.values()), "statuses": statuses, "codes": codes,
           "elapsed_s": round(time.perf_counter() - t0, 1), "points": [args.points_max, args.points_fit],
           "body_mb": [round(len(b) / 1e6, 1) for b in bodies]}
    problems = []
    if not set(statuses) <= {"200", "413", "429"}:
        problems.append(f"answers other than 200 / 413 / 429: {statuses}")
    if not statuses.get("200") or not statuses.get("413"):
        problems.append(f"expected both 200s and 413s: {statuses}")
    out["problems"] = problems
    return out


def _held(replicas: list[Any]) -> list[set[str]]:
    """The map ids each replica holds (``GET /v1/maps`` straight to it)."""
    return [{m["id"] for m in r.list_maps()} for r in replicas]


def cmd_maps(args: argparse.Namespace) -> dict[str, Any]:
    """Terrain maps through a load balancer that routes on the map id (docker/nginx-lb.conf, port LB_MAPS).

    Creates maps through the balancer until every replica holds one (the balancer picks each id, so
    it knows where the map lives), fuses scans into one map per replica through the balancer, and
    checks that every request of a map reached the replica holding it: the scans all count, the map
    reads back, and the other replicas answer 404 for it. Then the same for an id the client chose
    (``X-SRE-Map-Id``), and everything is deleted through the balancer.
    """
    from api.client import Client
    from api.errors import APIError

    lb = Client(args.url, timeout=args.timeout)
    replicas = [Client(u, timeout=args.timeout) for u in args.replica]
    problems: list[str] = []
    created: list[str] = []
    home: dict[str, int] = {}                       # map id -> index of the replica holding it
    if any(_held(replicas)):
        return {"created": 0, "home": {}, "scans_per_map": 0, "problems": ["the replicas hold maps already"]}
    try:
        _drive_maps(args, lb, replicas, problems, created, home)
    except APIError as exc:                         # e.g. a request of a map that reached the wrong replica
        problems.append(f"{type(exc).__name__}: {exc}")
    for mid in created:
        try:
            lb.delete_map(mid)
        except APIError as exc:
            problems.append(f"deleting {mid} through the balancer: {type(exc).__name__}: {exc}")
    left = _held(replicas)
    if any(left):
        problems.append(f"maps left after deleting all through the balancer: {left}")
    return {"created": len(created), "home": {mid: home.get(mid, -1) + 1 for mid in created},
            "scans_per_map": args.scans, "problems": problems}


def _drive_maps(args: argparse.Namespace, lb: Any, replicas: list[Any], problems: list[str], created: list[str],
                home: dict[str, int]) -> None:
    from api.errors import MapNotFoundError

    for _ in range(args.max_maps):
        if len(set(home.values())) == len(replicas):
            break
        mid = lb.create_map(frame_id="map", grid={"size": [8.0, 8.0], "resolution": 0.1}).id
        created.append(mid)
        where = [i for i, ids in enumerate(_held(replicas)) if mid in ids]
        if len(where) != 1:
            problems.append(f"map {mid} is on replicas {where}, not exactly one")
            continue
        home[mid] = where[0]
    if len(set(home.values())) < len(replicas):
        problems.append(f"{len(created)} maps created through the balancer, replicas holding one: "
                        f"{sorted(set(home.values()))}")
    picked = {i: mid for mid, i in home.items()}    # one map per replica
    fixed = "probe-chosen-id"
    lb.create_map(frame_id="map", grid={"size": [8.0, 8.0], "resolution": 0.1}, map_id=fixed)
    created.append(fixed)
    where = [i for i, ids in enumerate(_held(replicas)) if fixed in ids]
    if len(where) == 1:
        picked[-1] = fixed
        home[fixed] = where[0]
    else:
        problems.append(f"the client-chosen id is on replicas {where}")
    points = example_points()
    for mid in picked.values():                     # scans through the balancer, the robot driving forward
        for k in range(args.scans):
            pose = {"position": [0.3 * k, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}
            r = lb.add_scan(mid, points, pose=pose, sensor_to_base=SENSOR_TO_BASE, stamp=float(k + 1))
            if r.scans != k + 1:
                problems.append(f"map {mid}: scan {k + 1} answered scans={r.scans}")
        got = lb.get_map(mid, layers=["cost"])
        if got.scans != args.scans or got.known_cells == 0 or got.layers["cost"].shape != (80, 80):
            problems.append(f"map {mid} read back: scans {got.scans}, known {got.known_cells}")
        for i, rep in enumerate(replicas):
            if i == home[mid]:
                continue
            try:
                rep.get_map(mid, layers=["cost"])
                problems.append(f"replica {i + 1} answers for map {mid}, which lives on replica {home[mid] + 1}")
            except MapNotFoundError:
                pass


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="probe.py", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ("analyze", "bad", "load", "flood", "maps"):
        s = sub.add_parser(name)
        s.add_argument("--url", required=True, type=loopback_url)
        s.add_argument("--timeout", type=float, default=60.0, help="per request [s]")
        if name == "load":
            s.add_argument("--requests", type=int, default=40)
            s.add_argument("--concurrency", type=int, default=4)
            s.add_argument("--warmup", type=int, default=1, help="uncounted requests per client first")
            s.add_argument("--max-seconds", type=float, default=120.0, help="stop sending after this long")
        if name == "flood":
            s.add_argument("--requests", type=int, default=16)
            s.add_argument("--concurrency", type=int, default=4)
            s.add_argument("--points-max", type=int, default=2_000_000)
            s.add_argument("--points-fit", type=int, default=150_000)
            s.add_argument("--max-seconds", type=float, default=180.0, help="stop sending after this long")
        if name == "maps":
            s.add_argument("--replica", action="append", required=True, type=loopback_url,
                           help="a replica's own URL (repeat for each)")
            s.add_argument("--scans", type=int, default=3, help="scans per map")
            s.add_argument("--max-maps", type=int, default=16, help="creates before giving up on a replica")
    args = p.parse_args(argv)
    out = {"analyze": cmd_analyze, "bad": cmd_bad, "load": cmd_load, "flood": cmd_flood,
           "maps": cmd_maps}[args.cmd](args)
    print(json.dumps(out, sort_keys=True))
    return 1 if out["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())
