"""api.peek: the point count and small keys of a body, read without decoding arrays, agree with the decoders."""

from __future__ import annotations

import json

import msgpack
import numpy as np
import pytest

from api import codec
from api.peek import RequestShape, peek_request
from api.pointcloud2 import to_pointcloud2


def _random_request(rng: np.random.Generator, binary: bool) -> dict:
    n = int(rng.integers(0, 500))
    req: dict = {}
    if rng.random() < 0.7:
        req["points"] = codec.encode_array(rng.normal(size=(n, int(rng.integers(3, 5)))).astype("<f4"), binary=binary)
    else:
        cloud = to_pointcloud2(rng.normal(size=(n, 3)).astype(np.float32))
        if not binary:
            cloud["data"] = codec.encode_array(np.frombuffer(cloud["data"], np.uint8), binary=False)["data"]
        req["cloud"] = cloud
    if rng.random() < 0.5:
        req["grid"] = {"size": [float(rng.uniform(1, 20)), 4.0], "resolution": 0.1, "yaw_bins": int(rng.integers(1, 40))}
    if rng.random() < 0.5:
        req["robot"] = [{"name": f"m{i}", "size": [0.5, 0.5, 1.0]} for i in range(int(rng.integers(1, 4)))]
    if rng.random() < 0.5:
        req["layers"] = ["cost", "known"][: int(rng.integers(0, 3))]
    if rng.random() < 0.3:
        req["params"] = {"alpha": 0.3}
        req["stamp"] = {"sec": 1, "nanosec": 2}
        req["pose"] = {"position": [1.0, 2.0, 3.0], "rpy": [0.0, 0.0, 0.5]}
    keys = list(req)
    rng.shuffle(keys)
    return {k: req[k] for k in keys}


def _expected(req: dict) -> RequestShape:
    if "points" in req:
        n, field = req["points"]["shape"][0], "points"
    else:
        n, field = req["cloud"]["height"] * req["cloud"]["width"], "cloud"
    return RequestShape(points=n, grid=req.get("grid"), robot=req.get("robot"), layers=req.get("layers"),
                        known=True, field=field)


@pytest.mark.parametrize("binary", [True, False])
def test_peek_equals_the_decoded_request_on_200_random_bodies(binary):
    rng = np.random.default_rng(7)
    for _ in range(200):
        req = _random_request(rng, binary)
        body = msgpack.packb(req) if binary else codec.dumps(req, codec.JSON)
        got = peek_request(body, codec.MSGPACK if binary else codec.JSON)
        decoded = codec.loads(body, codec.MSGPACK if binary else codec.JSON)
        assert got == _expected(decoded)


def test_json_with_whitespace_escapes_and_duplicate_keys_peeks_as_json_loads_reads_it():
    body = (b' {\n "\\u0070oints" : {"data": "a\\"b\\\\", "shape": [3, 3], "dtype": "<f4"},\t'
            b'"layers": ["x\\"]"], "grid": {"size": [1, 2]}, "grid": {"size": [3, 4]} } ')
    decoded = json.loads(body)
    assert peek_request(body, codec.JSON) == RequestShape(points=3, grid=decoded["grid"], layers=['x"]'],
                                                          known=True)


def test_msgpack_duplicate_keys_take_the_last_as_msgpack_does():
    packer = msgpack.Packer()
    body = packer.pack_map_header(2) + packer.pack("points") + packer.pack({"shape": [1, 3]}) \
        + packer.pack("points") + packer.pack({"shape": [9, 3], "data": b"\0" * 8})
    assert msgpack.unpackb(body)["points"]["shape"] == [9, 3]
    assert peek_request(body, codec.MSGPACK).points == 9


@pytest.mark.parametrize("body, media_type", [
    (b"", codec.MSGPACK), (b"\xc1", codec.MSGPACK), (msgpack.packb([1, 2]), codec.MSGPACK),
    (msgpack.packb({"points": {"shape": [5, 3], "data": b"x" * 10}})[:-3], codec.MSGPACK),
    (b"", codec.JSON), (b"[1, 2]", codec.JSON), (b'{"points": {"shape": [5, 3], "data": "AAA', codec.JSON),
    (b'{"points" {"shape": [5]}}', codec.JSON), (b"\xff\xfe", codec.JSON),
])
def test_unreadable_bodies_peek_as_unknown_never_raise(body, media_type):
    assert peek_request(body, media_type) == RequestShape()


@pytest.mark.parametrize("points", [{"shape": [True, 3]}, {"shape": [-1, 3]}, {"shape": [2.0, 3]}, {"shape": []},
                                    {"shape": "12"}, "12", {"dtype": "<f4"}])
def test_shapes_the_schema_rejects_count_no_points(points):
    for binary in (True, False):
        body = msgpack.packb({"points": points}) if binary else json.dumps({"points": points}).encode()
        got = peek_request(body, codec.MSGPACK if binary else codec.JSON)
        assert got.points == 0


def test_deep_nesting_and_huge_small_keys_are_bounded():
    deep = b"[" * 200_000 + b"]" * 200_000
    assert peek_request(b'{"params": ' + deep + b', "points": {"shape": [4, 3]}}', codec.JSON).points == 4   # skipped
    assert not peek_request(b'{"robot": ' + deep + b'}', codec.JSON).known   # decoded: too deep, as for json.loads
    body = msgpack.packb({"robot": "x" * (2 << 20), "points": {"shape": [4, 3]}})
    got = peek_request(body, codec.MSGPACK)
    assert got.points == 4 and got.robot is None          # over SMALL_VALUE_BYTES: not decoded
    nested = b"\x91" * 100_000 + b"\x01"                    # 100 000 nested one-element arrays
    body = b"\x82" + msgpack.packb("params") + nested + msgpack.packb("points") + msgpack.packb({"shape": [2, 3]})
    assert peek_request(body, codec.MSGPACK).points == 2
