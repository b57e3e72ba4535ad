"""The array and body codec: canonical bytes, every dtype, and precise errors."""

from __future__ import annotations

import base64
import json

import msgpack
import numpy as np
import pytest

from api import codec
from api.errors import InvalidRequestError, UndecodableBodyError, UnsupportedMediaTypeError

RNG = np.random.default_rng(1234)


@pytest.mark.parametrize("dtype", ["<f4", "<f8", "|u1", "|i1", "<u2", "<i4", "<i8", "|b1"])
@pytest.mark.parametrize("binary", [True, False])
def test_array_round_trip_is_exact(dtype, binary):
    a = (RNG.normal(size=(3, 4, 5)) * 50).astype(dtype)
    obj = codec.encode_array(a, binary=binary)
    assert obj["dtype"] == np.dtype(dtype).str and obj["shape"] == [3, 4, 5]
    assert isinstance(obj["data"], bytes if binary else str)
    b = codec.decode_array(obj)
    assert b.dtype == a.dtype and b.shape == a.shape and b.tobytes() == a.tobytes()


def test_encoding_is_little_endian_c_order_whatever_the_input_layout():
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    ref = codec.encode_array(a, binary=True)
    for variant in (a.astype(">f4"), np.asfortranarray(a), a.T.copy().T):
        assert codec.encode_array(variant, binary=True) == ref
    # Hand-computed: 1.0f32 little-endian is 00 00 80 3f.
    assert ref["data"][4:8] == b"\x00\x00\x80\x3f"


def test_nan_and_inf_survive_both_encodings():
    a = np.array([np.nan, np.inf, -np.inf, 0.5], dtype=np.float32)
    for binary in (True, False):
        b = codec.decode_array(codec.encode_array(a, binary=binary))
        assert b.tobytes() == a.tobytes()


def test_json_data_is_standard_base64():
    obj = codec.encode_array(np.array([1, 2, 3], dtype=np.uint8), binary=False)
    assert obj["data"] == base64.b64encode(b"\x01\x02\x03").decode()


@pytest.mark.parametrize("obj, field, match", [
    ({"dtype": "<i4", "shape": [1, 3], "data": bytes(12)}, "points.dtype", "must be one of <f4, <f8"),
    ({"dtype": ">f4", "shape": [1, 3], "data": bytes(12)}, "points.dtype", "must be one of"),
    ({"dtype": "<f4", "shape": [1, 3], "data": bytes(11)}, "points.data", "has 11 bytes but shape"),
    ({"dtype": "<f4", "shape": [1, -3], "data": b""}, "points.shape", "integers >= 0"),
    ({"dtype": "<f4", "shape": [3], "data": bytes(12)}, "points.shape", "2 dimensions"),
    ({"dtype": "<f4", "shape": [1, 3], "data": "***"}, "points.data", "not valid base64"),
    ({"dtype": "<f4", "shape": [1, 3], "data": 5}, "points.data", "must be bytes"),
    ({"dtype": "<f4", "shape": [1, 3]}, "points.data", "missing: data"),
    ({"dtype": "<f4", "shape": [1, 3], "data": b"", "order": "F"}, "points.order", "unknown: order"),
    ([1, 2, 3], "points", "must be a map"),
])
def test_decode_array_errors_name_the_field(obj, field, match):
    with pytest.raises(InvalidRequestError, match=match) as info:
        codec.decode_array(obj, field="points", dtypes=codec.POINT_DTYPES, ndim=2)
    assert info.value.field == field and info.value.status == 422


@pytest.mark.parametrize("body, media_type", [
    (msgpack.packb({"points": {"dtype": "<f4", "shape": [1, 3], "data": bytes(12)}})[:-5], codec.MSGPACK),
    (b"\xc1", codec.MSGPACK),                          # reserved byte
    (msgpack.packb({"a": 1}) + b"\x01", codec.MSGPACK),  # extra data
    (b'{"points": ', codec.JSON),
    (b"\xff\xfe{}", codec.JSON),                       # not UTF-8
    (b"[" * 100_000 + b"]" * 100_000, codec.JSON),     # nesting too deep
    (b"", codec.MSGPACK),
])
def test_loads_rejects_undecodable_bodies(body, media_type):
    with pytest.raises(UndecodableBodyError) as info:
        codec.loads(body, media_type)
    assert info.value.status == 400 and info.value.code == "undecodable"


def test_loads_rejects_msgpack_ext_types():
    body = msgpack.packb({"t": msgpack.ExtType(5, b"abc")})
    with pytest.raises(UndecodableBodyError):
        codec.loads(body, codec.MSGPACK)


def test_dumps_is_deterministic_and_json_has_no_nan():
    obj = codec.plain({"b": np.float32(1.5), "a": [np.int64(2), (3, 4)], "n": float("nan")})
    assert list(obj) == ["b", "a", "n"] and obj["n"] is None
    assert codec.dumps(obj, codec.MSGPACK) == codec.dumps(dict(obj), codec.MSGPACK)
    assert json.loads(codec.dumps(obj, codec.JSON)) == {"b": 1.5, "a": [2, [3, 4]], "n": None}


@pytest.mark.parametrize("header, expected", [
    ("application/msgpack", codec.MSGPACK), ("application/x-msgpack", codec.MSGPACK),
    ("application/vnd.msgpack", codec.MSGPACK), ("application/json; charset=utf-8", codec.JSON),
    ("Application/JSON", codec.JSON),
])
def test_media_type_of(header, expected):
    assert codec.media_type_of(header) == expected


@pytest.mark.parametrize("header", [None, "", "text/plain", "application/x-www-form-urlencoded", "multipart/form-data"])
def test_media_type_of_rejects_others(header):
    with pytest.raises(UnsupportedMediaTypeError) as info:
        codec.media_type_of(header)
    assert info.value.status == 415


@pytest.mark.parametrize("accept, expected", [
    ("application/json", codec.JSON), ("application/msgpack", codec.MSGPACK), ("*/*", None), (None, None),
    ("application/json;q=0.5, application/msgpack", codec.MSGPACK),
    ("application/msgpack;q=0.1, application/json;q=0.9", codec.JSON),
    ("application/json, application/msgpack", codec.MSGPACK),      # tie: msgpack
    ("text/html, application/json;q=0", None),
])
def test_preferred_media_type(accept, expected):
    assert codec.preferred_media_type(accept) == expected
