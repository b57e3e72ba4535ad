"""The Python client against a mock transport: what it sends, and one exception per error code."""

from __future__ import annotations

import json

import httpx
import msgpack
import numpy as np
import pytest

from api import codec, errors
from api.client import Client

LAYER = np.arange(6, dtype=np.float32).reshape(2, 3)


def _answer(binary: bool) -> dict:
    return {"version": "0.1.0", "stamp": 3.0, "frame_id": "map", "stats": {"points": {"raw": 2}}, "modes": [],
            "recommended_mode": "walk", "grid": {"frame": "map", "shape": [2, 3]},
            "layers": {"cost": codec.encode_array(LAYER, binary=binary)}, "timings_ms": {"total": 1.0}}


def test_analyze_sends_the_contract_and_decodes_layers():
    seen = {}

    def handler(request: httpx.Request) -> httpx.Response:
        seen["request"] = request
        seen["body"] = msgpack.unpackb(request.content)
        return httpx.Response(200, content=msgpack.packb(_answer(True)), headers={"content-type": codec.MSGPACK})

    with Client("http://sre.test", token="t0k", transport=httpx.MockTransport(handler)) as c:
        pts = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
        res = c.analyze(pts, pose=np.eye(4), sensor_to_base={"position": (0, 0, 1.7), "rpy": (0, 0, 0)},
                        layers=["cost"], stamp=3.0, frame_id="map", dtype="<f4")
    req = seen["request"]
    assert req.url.path == "/v1/analyze" and req.headers["content-type"] == codec.MSGPACK
    assert req.headers["authorization"] == "Bearer t0k" and req.headers["accept"] == codec.MSGPACK
    body = seen["body"]
    assert body["points"] == {"dtype": "<f4", "shape": [2, 3], "data": pts.astype("<f4").tobytes()}
    assert body["pose"] == {"matrix": np.eye(4).tolist()}
    assert body["sensor_to_base"] == {"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]}
    assert "robot" not in body and body["layers"] == ["cost"]
    assert res.recommended_mode == "walk" and res.frame_id == "map"
    assert res.layers["cost"].dtype == np.float32 and np.array_equal(res.layers["cost"], LAYER)


def test_json_client_sends_base64_and_reads_json():
    def handler(request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content)
        assert isinstance(body["points"]["data"], str) and isinstance(body["cloud"]["data"], str)
        return httpx.Response(200, json=_answer(False))

    with Client("http://sre.test", media_type=codec.JSON, transport=httpx.MockTransport(handler)) as c:
        res = c.analyze(np.zeros((1, 3)), cloud={"data": b"\x00"})
    assert np.array_equal(res.layers["cost"], LAYER)


@pytest.mark.parametrize("status, code, cls", [
    (400, "undecodable", errors.UndecodableBodyError), (401, "unauthorized", errors.UnauthorizedError),
    (413, "body_too_large", errors.PayloadTooLargeError), (413, "too_many_points", errors.PayloadTooLargeError),
    (415, "unsupported_media_type", errors.UnsupportedMediaTypeError), (422, "invalid", errors.InvalidRequestError),
    (429, "queue_full", errors.QueueFullError), (500, "internal", errors.InternalServerError),
    (503, "not_ready", errors.NotReadyError), (504, "timeout", errors.ServerTimeoutError),
])
@pytest.mark.parametrize("media_type", [codec.MSGPACK, codec.JSON])
def test_each_error_code_raises_its_class(status, code, cls, media_type):
    body = {"error": {"code": code, "message": "m", "field": "points"}}

    def handler(request: httpx.Request) -> httpx.Response:
        return httpx.Response(status, content=codec.dumps(body, media_type), headers={"content-type": media_type})

    with Client("http://sre.test", transport=httpx.MockTransport(handler)) as c:
        with pytest.raises(cls) as info:
            c.analyze(np.zeros((1, 3)))
    assert info.value.status == status and info.value.code == code and info.value.field == "points"


def test_non_contract_answers_raise_unexpected_response():
    def handler(request: httpx.Request) -> httpx.Response:
        return httpx.Response(200, text="<html>proxy</html>", headers={"content-type": "text/html"})

    with Client("http://sre.test", transport=httpx.MockTransport(handler)) as c:
        with pytest.raises(errors.UnexpectedResponseError, match="proxy"):
            c.health()


@pytest.mark.parametrize("exc, cls", [
    (httpx.ConnectError("refused"), errors.TransportError),
    (httpx.ReadTimeout("slow"), errors.RequestTimeoutError),
    (httpx.RemoteProtocolError("reset"), errors.TransportError),
])
def test_transport_failures_are_mapped_with_their_cause(exc, cls):
    def handler(request: httpx.Request) -> httpx.Response:
        raise exc

    with Client("http://sre.test", transport=httpx.MockTransport(handler)) as c:
        with pytest.raises(cls) as info:
            c.ready()
    assert info.value.__cause__ is exc and info.value.status is None


def test_connection_refused_on_a_closed_port_is_a_transport_error():
    import socket

    with socket.socket() as s:          # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with Client(f"http://127.0.0.1:{port}", timeout=2.0) as c:
        with pytest.raises(errors.TransportError):
            c.health()


def test_bad_media_type_is_refused():
    with pytest.raises(ValueError, match="media_type"):
        Client(media_type="text/csv")


def test_every_request_of_a_map_names_it_in_a_header_a_balancer_can_hash_on():
    seen = []
    summary = {"version": "0.1.0", "id": "m1", "frame_id": "map", "stamp": 1.0, "stamp_origin": 1.0, "scans": 1,
               "grid": {"frame": "map", "shape": [2, 3]}, "known_cells": 0, "layer_names": [], "layers": {}}

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append((request.method, request.url.path, request.headers.get("x-sre-map-id")))
        if request.method == "DELETE":
            return httpx.Response(204)
        body = {"id": "m1", "revision": 1} if request.url.path.endswith("overlay") else summary
        return httpx.Response(200, content=msgpack.packb(body), headers={"content-type": codec.MSGPACK})

    with Client("http://sre.test", transport=httpx.MockTransport(handler)) as c:
        c.create_map()
        c.create_map(map_id="m1")
        c.add_scan("m1", np.zeros((3, 3)), stamp=1.0)
        c.get_map("m1")
        c.put_overlay("m1", pose=(0.0, 0.0, 0.0))
        c.get_overlay("m1")
        c.delete_map("m1")
    assert seen[0] == ("POST", "/v1/maps", None)                 # the server (or the balancer) picks the id
    assert [h for _, _, h in seen[1:]] == ["m1"] * 6, seen
