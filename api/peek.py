"""Read the size of a scan request without decoding its arrays: what a server needs to admit it.

:func:`peek_request` walks the top level of a msgpack or JSON body and returns the point count
(``points.shape[0]``, or ``cloud.height * cloud.width``), and the small keys that decide an
analysis's memory (``grid``, ``robot``, ``layers``). It never copies or decodes an array's
``data``: in msgpack a ``bin`` is skipped by its length header (tens of microseconds for a
48 MB body); in JSON a string is skipped with ``bytes.find`` for its closing quote (base64
holds no quote or backslash: about 6 ms for a 64 MB body on the 2-core development machine).
Only values of at most :data:`SMALL_VALUE_BYTES` are decoded.

It validates nothing: a body that the real decoder (:func:`api.codec.loads` and
:func:`api.schema.parse_request`) would reject may peek as anything, and one whose top level it
cannot walk gives ``RequestShape(known=False)``. A body the decoder accepts peeks exactly as it
decodes (the last of duplicate keys wins, as in both decoders).

>>> import msgpack
>>> body = msgpack.packb({"points": {"dtype": "<f4", "shape": [2, 3], "data": bytes(24)}, "layers": ["cost"]})
>>> peek_request(body, "application/msgpack")
RequestShape(points=2, grid=None, robot=None, layers=['cost'], known=True, field='points')
>>> peek_request(b'{"cloud": {"height": 4, "width": 100, "data": "AAAA"}}', "application/json").points
400
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass
from typing import Any, Callable

import msgpack

from .codec import MSGPACK

__all__ = ["RequestShape", "peek_request", "SMALL_VALUE_BYTES"]

SMALL_VALUE_BYTES = 1 << 20
"""Largest encoded ``grid`` / ``robot`` / ``layers`` / ``shape`` value that is decoded [bytes]."""

_SMALL_KEYS = ("grid", "robot", "layers")
_ARRAY_KEYS = ("points", "cloud")


@dataclass(frozen=True)
class RequestShape:
    """What decides a request's memory: its point count and the small keys (None: absent or unreadable)."""

    points: int = 0
    grid: Any = None
    robot: Any = None
    layers: Any = None
    known: bool = False
    field: str = "points"       # the key the count comes from: points or cloud


class _Unreadable(ValueError):
    pass


# ---------------------------------------------------------------------------------------- msgpack
# Fixed-size headers: first byte -> (bytes of the length field or of the value, kind).
_MP_FIXED = {0xc0: 0, 0xc2: 0, 0xc3: 0, 0xca: 4, 0xcb: 8, 0xcc: 1, 0xcd: 2, 0xce: 4, 0xcf: 8,
             0xd0: 1, 0xd1: 2, 0xd2: 4, 0xd3: 8, 0xd4: 2, 0xd5: 3, 0xd6: 5, 0xd7: 9, 0xd8: 17}
_MP_SIZED = {0xc4: (1, 0), 0xc5: (2, 0), 0xc6: (4, 0), 0xc7: (1, 1), 0xc8: (2, 1), 0xc9: (4, 1),
             0xd9: (1, 0), 0xda: (2, 0), 0xdb: (4, 0)}       # bin, ext (+1 type byte), str
_MP_CONTAINER = {0xdc: (2, 1), 0xdd: (4, 1), 0xde: (2, 2), 0xdf: (4, 2)}   # array, map: items per entry
_UINT = {1: ">B", 2: ">H", 4: ">I"}


def _mp_header(buf: memoryview, i: int) -> tuple[int, int]:
    """(index after this item's header and payload, number of nested items that follow)."""
    b = buf[i]
    if b <= 0x7f or b >= 0xe0:
        return i + 1, 0
    if 0x80 <= b <= 0x8f:
        return i + 1, 2 * (b & 0x0f)
    if 0x90 <= b <= 0x9f:
        return i + 1, b & 0x0f
    if 0xa0 <= b <= 0xbf:
        return i + 1 + (b & 0x1f), 0
    if b in _MP_FIXED:
        return i + 1 + _MP_FIXED[b], 0
    if b in _MP_SIZED:
        width, extra = _MP_SIZED[b]
        (n,) = struct.unpack_from(_UINT[width], buf, i + 1)
        return i + 1 + width + extra + n, 0
    if b in _MP_CONTAINER:
        width, per = _MP_CONTAINER[b]
        (n,) = struct.unpack_from(_UINT[width], buf, i + 1)
        return i + 1 + width, per * n
    raise _Unreadable(f"invalid msgpack byte 0x{b:02x}")


def _mp_skip(buf: memoryview, i: int) -> int:
    """Index just past the msgpack value at `i` (iterative: no recursion on deep nesting)."""
    pending = 1
    while pending:
        if i >= len(buf):
            raise _Unreadable("truncated msgpack")
        i, nested = _mp_header(buf, i)
        pending += nested - 1
    if i > len(buf):
        raise _Unreadable("truncated msgpack")
    return i


def _mp_map(buf: memoryview, i: int) -> tuple[int, int]:
    """(number of pairs, index of the first key) of the map at `i`."""
    b = buf[i]
    if 0x80 <= b <= 0x8f:
        return b & 0x0f, i + 1
    if b in (0xde, 0xdf):
        width = 2 if b == 0xde else 4
        (n,) = struct.unpack_from(_UINT[width], buf, i + 1)
        return n, i + 1 + width
    raise _Unreadable("not a msgpack map")


def _mp_members(buf: memoryview, i: int) -> dict[str, tuple[int, int]]:
    """Key -> (start, end) of its value, for the map at `i` (string keys only; the last duplicate wins)."""
    n, j = _mp_map(buf, i)
    out: dict[str, tuple[int, int]] = {}
    for _ in range(n):
        k_end = _mp_skip(buf, j)
        key = msgpack.unpackb(buf[j:k_end]) if k_end - j <= 256 else None
        v_end = _mp_skip(buf, k_end)
        if isinstance(key, str):
            out[key] = (k_end, v_end)
        j = v_end
    return out


# ---------------------------------------------------------------------------------------- JSON
_JSON_WS = b" \t\r\n"
_JSON_STRUCT = re.compile(rb'["{}\[\]]')
_JSON_SCALAR_END = re.compile(rb"[,\]}\s]")


def _js_ws(buf: bytes, i: int) -> int:
    while i < len(buf) and buf[i] in _JSON_WS:
        i += 1
    return i


def _js_string_end(buf: bytes, i: int) -> int:
    j = i + 1
    while True:
        k = buf.find(b'"', j)
        if k < 0:
            raise _Unreadable("unterminated JSON string")
        n = 0
        while buf[k - 1 - n] == 0x5c:   # backslashes before the quote
            n += 1
        if n % 2 == 0:
            return k + 1
        j = k + 1


def _js_skip(buf: bytes, i: int) -> int:
    if i >= len(buf):
        raise _Unreadable("truncated JSON")
    c = buf[i]
    if c == 0x22:
        return _js_string_end(buf, i)
    if c in b"{[":
        depth, j = 1, i + 1
        while depth:
            m = _JSON_STRUCT.search(buf, j)
            if m is None:
                raise _Unreadable("truncated JSON")
            if m.group() == b'"':
                j = _js_string_end(buf, m.start())
            else:
                depth += 1 if m.group() in b"{[" else -1
                j = m.end()
        return j
    m = _JSON_SCALAR_END.search(buf, i)
    return m.start() if m else len(buf)


def _js_members(buf: bytes, i: int) -> dict[str, tuple[int, int]]:
    """Key -> (start, end) of its value, for the JSON object at `i` (the last duplicate wins)."""
    i = _js_ws(buf, i)
    if i >= len(buf) or buf[i] != 0x7b:
        raise _Unreadable("not a JSON object")
    out: dict[str, tuple[int, int]] = {}
    i = _js_ws(buf, i + 1)
    if i < len(buf) and buf[i] == 0x7d:
        return out
    while True:
        if i >= len(buf) or buf[i] != 0x22:
            raise _Unreadable("expected a JSON key")
        k_end = _js_string_end(buf, i)
        key = json.loads(buf[i:k_end])
        i = _js_ws(buf, k_end)
        if i >= len(buf) or buf[i] != 0x3a:
            raise _Unreadable("expected ':'")
        v_start = _js_ws(buf, i + 1)
        v_end = _js_skip(buf, v_start)
        out[key] = (v_start, v_end)
        i = _js_ws(buf, v_end)
        if i < len(buf) and buf[i] == 0x2c:
            i = _js_ws(buf, i + 1)
            continue
        if i < len(buf) and buf[i] == 0x7d:
            return out
        raise _Unreadable("expected ',' or '}'")


# ---------------------------------------------------------------------------------------- both
def _count(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def peek_request(body: bytes, media_type: str) -> RequestShape:
    """The point count and small keys of a ``POST /v1/analyze``-style body (see the module docstring)."""
    buf: Any
    if media_type == MSGPACK:
        buf = memoryview(body)
        members: Callable[[Any, int], dict[str, tuple[int, int]]] = _mp_members
        decode: Callable[[Any], Any] = lambda b: msgpack.unpackb(b, raw=False, strict_map_key=True)  # noqa: E731
    else:
        buf = body
        members, decode = _js_members, json.loads

    def small(span: tuple[int, int]) -> Any:
        start, end = span
        return decode(buf[start:end]) if end - start <= SMALL_VALUE_BYTES else None

    try:
        top = members(buf, 0)
        found: dict[str, Any] = {k: small(top[k]) for k in _SMALL_KEYS if k in top}
        points, field = 0, "points"
        for key in _ARRAY_KEYS:          # points and cloud: only their size fields
            if key not in top:
                continue
            inner = members(buf, top[key][0])
            if key == "points" and "shape" in inner:
                shape = small(inner["shape"])
                if isinstance(shape, list) and shape and (_count(shape[0]) or 0) > points:
                    points, field = shape[0], key
            elif key == "cloud":
                h, w = (_count(small(inner[k])) if k in inner else None for k in ("height", "width"))
                if h is not None and w is not None and h * w > points:
                    points, field = h * w, key
    except (_Unreadable, ValueError, TypeError, IndexError, struct.error, RecursionError,
            msgpack.UnpackException):
        return RequestShape()
    return RequestShape(points=points, known=True, field=field, **found)
