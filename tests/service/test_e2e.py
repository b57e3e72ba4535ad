"""End to end against a real uvicorn process on a free loopback port.

Round trips (msgpack, JSON, PointCloud2), identity with ``sre.analyze``, determinism under
load, every error code from a real bad request (the server still healthy after each), auth,
a full queue answering 429 rather than hanging, metrics, the OpenAPI schema.
"""

from __future__ import annotations

import json
import socket
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import msgpack
import numpy as np
import pytest

import sre
from api import codec
from api.client import Client
from api.errors import InvalidRequestError, QueueFullError, UnauthorizedError
from api.pointcloud2 import to_pointcloud2
from sre.layers import layer_names

from ._server import running_server
from .conftest import SMALL_GRID, TOKEN

MSGPACK = {"Content-Type": codec.MSGPACK}
BUSY_GRID = {"size": [12.0, 12.0], "resolution": 0.05}   # ~0.5 s of layer work per request
JSON_IN_OUT = {"Content-Type": codec.JSON, "Accept": codec.JSON}


def _pose(T):
    return {"matrix": np.asarray(T).tolist()}


def _request(scan, *, binary=True, dtype="<f8", **extra):
    body = {"points": codec.encode_array(scan.points.astype(dtype), binary=binary),
            "pose": _pose(scan.base_pose), "sensor_to_base": _pose(scan.sensor_to_base), "grid": SMALL_GRID}
    body.update(extra)
    return body


def _post(server, body: bytes, headers, timeout=30.0) -> httpx.Response:
    with server.client(timeout) as c:
        return c.post("/v1/analyze", content=body, headers=headers)


def _error(r: httpx.Response) -> dict:
    mt = r.headers["content-type"].split(";")[0]
    body = msgpack.unpackb(r.content) if mt == codec.MSGPACK else json.loads(r.content)
    return body["error"]


def _assert_healthy(server):
    with server.client(5.0) as c:
        r = c.get("/v1/health")
    assert r.status_code == 200 and r.json()["status"] == "alive"
    assert server.proc.poll() is None


def _strip_timings(stats):
    return {k: v for k, v in stats.items() if k != "timings_ms"}


def _normalise(obj):
    """The report as it crosses the wire (JSON-like plain values)."""
    return json.loads(json.dumps(codec.plain(obj)))


# --------------------------------------------------------------------------- round trips

def test_health_ready_info(server):
    with server.client(5.0) as c:
        assert c.get("/v1/health").json() == {"status": "alive", "version": sre.__version__}
        ready = c.get("/v1/ready").json()
        info = c.get("/v1/info").json()
    assert ready["status"] == "ready" and ready["workers"] == 2
    assert info["version"] == sre.__version__ and info["api_version"] == "v1"
    assert info["layers"] == layer_names(sre.default_robot())
    assert info["robot"] == _normalise(sre.default_robot().to_dict())
    assert info["params"]["voxel_size"]["default"] == 0.02 and info["params"]["voxel_size"]["unit"] == "m"
    assert info["limits"] == {"max_body_bytes": 64 * 2**20, "max_points": 2_000_000,
                              "max_answer_bytes": 128 * 2**20, "workers": 2,
                              "executor": "process", "queue_size": 4, "request_timeout_s": 30.0, "auth": False,
                              "max_maps": 32, "max_map_bytes": 2**30, "map_ttl_s": 3600.0, "map_persistence": False}
    assert info["grid"]["resolution"] == 0.1 and info["point_dtypes"] == ["<f4", "<f8"]


def test_msgpack_answer_equals_sre_analyze(server, scan):
    kw = {"pose": scan.base_pose, "sensor_to_base": scan.sensor_to_base, "grid": SMALL_GRID}
    local = sre.analyze(scan.points, **kw)
    with Client(server.url, timeout=30.0) as c:
        res = c.analyze(scan.points, stamp={"sec": 12, "nanosec": 5}, frame_id="odom", **kw)
    assert _strip_timings(res.stats) == _normalise(_strip_timings(local.report))
    assert res.modes == _normalise(local.report["modes"]) and res.recommended_mode == local.recommended_mode
    assert res.grid == {**_normalise(local.grid), "frame": "odom"}
    assert list(res.layers) == list(local.layers)
    for name, arr in local.layers.items():
        got = res.layers[name]
        assert got.dtype == arr.dtype and got.shape == arr.shape and got.tobytes() == arr.tobytes(), name
    assert res.stamp == {"sec": 12, "nanosec": 5} and res.frame_id == "odom" and res.version == sre.__version__
    stages = {"queue", "decode", "transform", "voxel", "mesh", "slope", "roughness", "plane", "ellipse", "layers",
              "report", "total", "encode"}
    assert set(res.timings_ms) == stages and all(v >= 0 for v in res.timings_ms.values())


def test_named_sensor_on_the_wire_equals_sre_analyze(server, scan):
    kw = {"pose": scan.base_pose, "sensor_to_base": scan.sensor_to_base, "grid": SMALL_GRID}
    local = sre.analyze(scan.points, sensor="vlp16", **kw)
    with Client(server.url, timeout=30.0) as c:
        res = c.analyze(scan.points, sensor="VLP-16", **kw)
    assert res.stats["sensor"]["name"] == "vlp16" and res.stats["sensor"]["source"] == "preset"
    assert _strip_timings(res.stats) == _normalise(_strip_timings(local.report))
    assert res.layers["known"].tobytes() == local.layers["known"].tobytes()


def test_json_answer_has_the_same_layers_as_msgpack(server, scan):
    r_mp = _post(server, msgpack.packb(_request(scan)), MSGPACK)
    r_js = _post(server, json.dumps(_request(scan, binary=False)).encode(), JSON_IN_OUT)
    assert r_mp.status_code == r_js.status_code == 200
    assert r_mp.headers["content-type"] == codec.MSGPACK and r_js.headers["content-type"] == codec.JSON
    a_mp, a_js = msgpack.unpackb(r_mp.content), r_js.json()
    assert list(a_js) == ["version", "stamp", "frame_id", "stats", "modes", "recommended_mode", "grid", "layers",
                          "timings_ms"]
    assert list(a_mp["layers"]) == list(a_js["layers"])
    for name, obj in a_js["layers"].items():
        assert isinstance(obj["data"], str)
        assert codec.decode_array(obj).tobytes() == a_mp["layers"][name]["data"], name
    assert _strip_timings(a_mp["stats"]) == _strip_timings(a_js["stats"])


def test_json_request_without_accept_gets_msgpack(server, scan):
    r = _post(server, json.dumps(_request(scan, binary=False, layers=["known"])).encode(),
              {"Content-Type": codec.JSON})
    assert r.status_code == 200 and r.headers["content-type"] == codec.MSGPACK
    assert list(msgpack.unpackb(r.content)["layers"]) == ["known"]


def test_pointcloud2_with_intensity_and_padding_equals_points(server, scan):
    pts = scan.points[: (len(scan.points) // 4) * 4]
    cloud = to_pointcloud2(pts, intensity=np.linspace(0, 100, len(pts)), point_step=32, height=4, row_padding=12)
    assert cloud["point_step"] == 32 and cloud["row_step"] == cloud["width"] * 32 + 12
    base = {"pose": _pose(scan.base_pose), "sensor_to_base": _pose(scan.sensor_to_base), "grid": SMALL_GRID}
    r_cloud = _post(server, msgpack.packb({"cloud": cloud, **base}), MSGPACK)
    r_pts = _post(server, msgpack.packb({"points": codec.encode_array(pts.astype("<f4"), binary=True), **base}),
                  MSGPACK)
    assert r_cloud.status_code == r_pts.status_code == 200
    a, b = msgpack.unpackb(r_cloud.content), msgpack.unpackb(r_pts.content)
    assert a["stats"]["points"]["raw"] == len(pts)
    assert a["layers"] == b["layers"] and _strip_timings(a["stats"]) == _strip_timings(b["stats"])


def test_layer_selection_keeps_the_requested_order(server, scan):
    r = _post(server, msgpack.packb(_request(scan, layers=["cost/walk", "elevation", "feasible/crawl"])), MSGPACK)
    ans = msgpack.unpackb(r.content)
    assert list(ans["layers"]) == ["cost/walk", "elevation", "feasible/crawl"]
    f = ans["layers"]["feasible/crawl"]
    assert f["dtype"] == "|u1" and f["shape"] == [4, 20, 20]


def test_same_request_gives_byte_identical_layers_under_load(server, scan):
    body = msgpack.packb(_request(scan))
    other = msgpack.packb(_request(scan, dtype="<f4", direction=1.0))
    solo = msgpack.unpackb(_post(server, body, MSGPACK).content)["layers"]
    with ThreadPoolExecutor(6) as ex:   # 6 at once: 2 workers and 4 queued (capacity exactly)
        futures = [ex.submit(_post, server, body if i % 2 == 0 else other, MSGPACK, 60.0) for i in range(6)]
        answers = [f.result(timeout=90) for f in futures]
    assert [r.status_code for r in answers] == [200] * 6
    for r in answers[::2]:
        assert msgpack.unpackb(r.content)["layers"] == solo


def test_cold_start_is_503_not_ready_then_answers(scan):
    """Health answers at once; analyze and ready say 503 until the workers are warm (spawn + imports take >= 0.5 s)."""
    body = msgpack.packb(_request(scan, layers=["known"]))
    with running_server(wait_ready=False, workers=1) as server, server.client(10.0) as c:
        first = c.post("/v1/analyze", content=body, headers=MSGPACK)
        assert c.get("/v1/health").status_code == 200
        assert first.status_code == 503 and first.headers["retry-after"] == "1"
        assert _error(first)["code"] == "not_ready" and first.headers["content-type"] == codec.MSGPACK
        deadline = time.monotonic() + 90
        statuses = []
        while time.monotonic() < deadline:
            r = c.post("/v1/analyze", content=body, headers=MSGPACK)
            statuses.append(r.status_code)
            if r.status_code == 200:
                break
            time.sleep(0.1)
        assert set(statuses) <= {503, 200} and statuses[-1] == 200
        assert c.get("/v1/ready").status_code == 200


# --------------------------------------------------------------------------- errors

def _raw(scan, **points):
    body = _request(scan)
    body["points"] = {**body["points"], **points}
    return msgpack.packb(body)


BAD = {
    "truncated msgpack": (lambda s: msgpack.packb(_request(s))[:-100], MSGPACK, 400, "undecodable", None),
    "garbage json": (lambda s: b'{"points": [1, 2', {"Content-Type": codec.JSON}, 400, "undecodable", None),
    "wrong dtype": (lambda s: _raw(s, dtype="<i4"), MSGPACK, 422, "invalid", "points.dtype"),
    "big-endian dtype": (lambda s: _raw(s, dtype=">f8"), MSGPACK, 422, "invalid", "points.dtype"),
    "N x 2": (lambda s: msgpack.packb({"points": codec.encode_array(s.points[:, :2], binary=True)}), MSGPACK,
              422, "invalid", "points.shape"),
    "shape/data mismatch": (lambda s: _raw(s, shape=[len(s.points) + 1, 3]), MSGPACK, 422, "invalid",
                            "points.data"),
    "NaN pose": (lambda s: msgpack.packb(_request(s, pose={"position": [0.0, float("nan"), 0.0],
                                                           "orientation": [0, 0, 0, 1]})),
                 MSGPACK, 422, "invalid", "pose.position"),
    "zero quaternion": (lambda s: msgpack.packb(_request(s, sensor_to_base={"orientation": [0, 0, 0, 0]})),
                        MSGPACK, 422, "invalid", "sensor_to_base.orientation"),
    "NaN direction": (lambda s: msgpack.packb(_request(s, direction=float("nan"))), MSGPACK, 422, "invalid",
                      "direction"),
    "unknown layer": (lambda s: msgpack.packb(_request(s, layers=["elevation", "slope"])), MSGPACK, 422,
                      "invalid", "layers"),
    "layer of an unknown mode": (lambda s: msgpack.packb(_request(s, layers=["cost/fly"])), MSGPACK, 422,
                                 "invalid", "layers"),
    "bad robot mode": (lambda s: msgpack.packb(_request(s, robot={"modes": [{"name": "w", "size": [1, 1]}]})),
                       MSGPACK, 422, "invalid", "robot.modes.size"),
    "unknown parameter": (lambda s: msgpack.packb(_request(s, params={"voxel": 0.1})), MSGPACK, 422, "invalid",
                          "voxel"),
    "bad grid": (lambda s: msgpack.packb(_request(s, grid={"resolution": -1})), MSGPACK, 422, "invalid",
                 "grid.resolution"),
    "answer too big": (lambda s: msgpack.packb(_request(s, grid={"size": [100, 100], "yaw_bins": 360})), MSGPACK,
                       422, "invalid", "grid"),
    "unknown key": (lambda s: msgpack.packb(_request(s, colour="red")), MSGPACK, 422, "invalid", "colour"),
    "unknown sensor": (lambda s: msgpack.packb(_request(s, sensor="lidar")), MSGPACK, 422, "invalid", "sensor"),
    "all points NaN": (lambda s: msgpack.packb(_request(type("S", (), {"points": np.full((10, 3), np.nan),
                                                                      "base_pose": s.base_pose,
                                                                      "sensor_to_base": s.sensor_to_base})())),
                       MSGPACK, 422, "invalid", "points"),
    "too many points": (lambda s: _raw(s, shape=[3_000_000, 3]), MSGPACK, 413, "too_many_points", "points"),
    "text/plain": (lambda s: b"hello", {"Content-Type": "text/plain"}, 415, "unsupported_media_type",
                   "content-type"),
    "no content type": (lambda s: msgpack.packb(_request(s)), {}, 415, "unsupported_media_type",
                   "content-type"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_request_gets_its_code_and_the_server_stays_healthy(server, scan, case):
    make, headers, status, code, field = BAD[case]
    r = _post(server, make(scan), headers)
    assert r.status_code == status, r.content[:300]
    err = _error(r)
    assert err["code"] == code and err.get("field") == field and err["message"]
    _assert_healthy(server)


def test_errors_come_in_the_requests_format(server, scan):
    bad = _raw(scan, dtype="<i4")
    r = _post(server, bad, MSGPACK)
    assert r.headers["content-type"] == codec.MSGPACK
    r = _post(server, bad, {**MSGPACK, "Accept": codec.JSON})
    assert r.headers["content-type"] == codec.JSON and r.json()["error"]["field"] == "points.dtype"
    r = _post(server, b"{", {"Content-Type": codec.JSON})
    assert r.headers["content-type"] == codec.JSON and r.json()["error"]["code"] == "undecodable"


def test_100_mb_body_is_413(server):
    r = _post(server, bytes(100 * 2**20), MSGPACK, timeout=60.0)
    assert r.status_code == 413 and _error(r)["code"] == "body_too_large"
    _assert_healthy(server)


def test_oversized_body_is_refused_before_it_is_sent(server):
    """Only the headers go out: the 413 comes back although 99.99 % of the body was never written."""
    host, port = server.url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall(b"POST /v1/analyze HTTP/1.1\r\nHost: x\r\nContent-Type: application/msgpack\r\n"
                     b"Content-Length: 100000000\r\n\r\n" + bytes(1000))
        data = b""
        deadline = time.monotonic() + 10
        while b"\r\n\r\n" not in data and time.monotonic() < deadline:
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
    assert data.startswith(b"HTTP/1.1 413"), data[:200]
    _assert_healthy(server)


def test_not_found_and_method_not_allowed_use_the_error_body(server):
    with server.client(5.0) as c:
        r404, r405 = c.get("/v1/nothing"), c.get("/v1/analyze")
    assert r404.status_code == 404 and r404.json()["error"]["code"] == "not_found"
    assert r405.status_code == 405 and r405.json()["error"]["code"] == "method_not_allowed"


def test_client_raises_the_mapped_exception(server, scan):
    with Client(server.url, timeout=30.0) as c:
        with pytest.raises(InvalidRequestError) as info:
            c.analyze(scan.points, pose={"position": [0, 0, 0], "orientation": [0, 0, 0, 0]})
    assert info.value.status == 422 and info.value.field == "pose.orientation"


# --------------------------------------------------------------------------- metrics, docs

def test_metrics_count_requests_stages_points_and_errors(server, scan):
    assert _post(server, msgpack.packb(_request(scan)), MSGPACK).status_code == 200
    assert _post(server, b"\xc1", MSGPACK).status_code == 400
    with server.client(5.0) as c:
        r = c.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    text = r.text

    def value(line_start):
        lines = [ln for ln in text.splitlines() if ln.startswith(line_start)]
        assert lines, line_start
        return float(lines[0].rsplit(" ", 1)[1])

    assert value('sre_http_requests_total{method="POST",path="/v1/analyze",status="200"}') >= 1
    assert value('sre_errors_total{code="undecodable"}') >= 1
    assert value("sre_points_processed_total") >= len(scan.points)
    assert value('sre_stage_duration_seconds_count{stage="mesh"}') >= 1
    assert value('sre_stage_duration_seconds_count{stage="decode"}') >= 1
    assert value("sre_ready") == 1 and value("sre_workers") == 2


def test_openapi_documents_the_contract(server):
    with server.client(5.0) as c:
        spec = c.get("/openapi.json").json()
        docs = c.get("/docs")
    assert docs.status_code == 200 and "swagger" in docs.text.lower()
    post = spec["paths"]["/v1/analyze"]["post"]
    assert set(post["requestBody"]["content"]) == {codec.MSGPACK, codec.JSON}
    assert {"200", "400", "401", "413", "415", "422", "429", "503"} <= set(post["responses"])
    assert {"/v1/health", "/v1/ready", "/v1/info", "/metrics"} <= set(spec["paths"])
    schemas = spec["components"]["schemas"]
    assert {"AnalyzeRequest", "AnalyzeResponse", "ErrorBody", "PointCloud2", "PointsArray"} <= set(schemas)


# --------------------------------------------------------------------------- auth, limits, queue

def test_auth_missing_or_bad_token_is_401(tight_server, scan):
    body = msgpack.packb(_request(scan, layers=["cost"]))
    r = _post(tight_server, body, MSGPACK)
    assert r.status_code == 401 and _error(r)["code"] == "unauthorized"
    assert r.headers["www-authenticate"].startswith("Bearer")
    r = _post(tight_server, body, {**MSGPACK, "Authorization": "Bearer wrong"})
    assert r.status_code == 401
    r = _post(tight_server, body, {**MSGPACK, "Authorization": f"Basic {TOKEN}"})
    assert r.status_code == 401
    _assert_healthy(tight_server)
    with Client(tight_server.url, timeout=30.0) as c:
        with pytest.raises(UnauthorizedError):
            c.info()
    for token in (TOKEN, "other-token"):
        with Client(tight_server.url, token=token, timeout=30.0) as c:
            assert c.info()["limits"]["auth"] is True
            res = c.analyze(scan.points, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base, grid=SMALL_GRID,
                            layers=["cost"])
            assert list(res.layers) == ["cost"]
    with tight_server.client(5.0) as c:    # probes and scraping need no token
        assert c.get("/v1/ready").status_code == 200 and c.get("/metrics").status_code == 200


def test_streamed_body_over_the_limit_is_413(tight_server):
    def chunks():
        for _ in range(64):
            yield bytes(64 * 1024)          # 4 MiB in all, no Content-Length (chunked)

    with tight_server.client(30.0) as c:
        r = c.post("/v1/analyze", content=chunks(), headers={**MSGPACK, "Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 413 and _error(r)["code"] == "body_too_large"
    _assert_healthy(tight_server)


def test_requests_beyond_the_queue_get_429_not_a_hang(tight_server):
    from sre import scenes

    dense = scenes.doorway().scan(scenes.SpinningLidar(rings=32, fov_up_deg=15, fov_down_deg=-25,
                                                       azimuth_step_deg=0.2), seed=1, with_seen_area=False)
    body = msgpack.packb({"points": codec.encode_array(dense.points.astype("<f4"), binary=True),
                          "pose": _pose(dense.base_pose), "sensor_to_base": _pose(dense.sensor_to_base),
                          "grid": BUSY_GRID})
    headers = {**MSGPACK, "Authorization": f"Bearer {TOKEN}"}
    t0 = time.monotonic()
    with ThreadPoolExecutor(8) as ex:
        answers = list(ex.map(lambda _: _post(tight_server, body, headers, 60.0), range(8)))
    elapsed = time.monotonic() - t0
    statuses = sorted(r.status_code for r in answers)
    # Capacity 2 (1 running + 1 waiting) against 8 requests sent at once, each ~0.5 s of work.
    assert set(statuses) <= {200, 429} and statuses.count(200) >= 1 and statuses.count(429) >= 2, statuses
    rejected = [r for r in answers if r.status_code == 429]
    assert all(_error(r)["code"] == "queue_full" and r.headers["retry-after"] == "1" for r in rejected)
    assert elapsed < 45
    _assert_healthy(tight_server)
    with Client(tight_server.url, token=TOKEN, timeout=10.0) as c:
        ready = c.ready()
        assert ready["running"] == 0 and ready["waiting"] == 0    # the queue drained
        with ThreadPoolExecutor(4) as ex:                          # and the client maps 429 to QueueFullError
            results = list(ex.map(lambda _: _try(c, dense), range(4)))
    assert any(isinstance(r, QueueFullError) for r in results)


def _try(client, scan):
    try:
        return client.analyze(scan.points, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base, dtype="<f4",
                              grid=BUSY_GRID, layers=["cost"])
    except QueueFullError as exc:
        return exc


def test_health_answers_while_the_workers_are_busy(server):
    from sre import scenes

    dense = scenes.doorway().scan(scenes.SpinningLidar(rings=32, fov_up_deg=15, fov_down_deg=-25,
                                                       azimuth_step_deg=0.2), seed=2, with_seen_area=False)
    body = msgpack.packb({"points": codec.encode_array(dense.points.astype("<f4"), binary=True),
                          "pose": _pose(dense.base_pose), "sensor_to_base": _pose(dense.sensor_to_base),
                          "grid": BUSY_GRID})
    headers = MSGPACK
    with ThreadPoolExecutor(2) as ex:
        busy = [ex.submit(_post, server, body, headers, 60.0) for _ in range(2)]
        time.sleep(0.2)
        with server.client(5.0) as c:
            latencies = []
            for _ in range(5):
                t0 = time.monotonic()
                assert c.get("/v1/health").status_code == 200
                latencies.append(time.monotonic() - t0)
        assert [f.result(timeout=60).status_code for f in busy] == [200, 200]
    assert max(latencies) < 2.0, latencies
