"""The array codec and the body codec of the wire contract (msgpack and JSON).

An array on the wire is a map ``{"dtype": str, "shape": [int, ...], "data": bytes}``:
``dtype`` is a numpy type string with explicit byte order (``"<f4"``, ``"<f8"``, ``"|u1"``,
...), ``shape`` the dimensions in C (row-major) order, and ``data`` the raw little-endian
C-order bytes: a msgpack ``bin`` in msgpack, a base64 (RFC 4648, with padding) string in
JSON. Encoding is canonical: the same array always gives the same bytes.

>>> obj = encode_array(np.array([[1.0, 2.0, 3.0]], dtype=">f4"), binary=True)
>>> obj["dtype"], obj["shape"], obj["data"]
('<f4', [1, 3], b'\\x00\\x00\\x80?\\x00\\x00\\x00@\\x00\\x00@@')
>>> decode_array(encode_array(np.arange(3, dtype=np.uint8), binary=False)).tolist()
[0, 1, 2]
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from typing import Any, Iterable, Mapping

import msgpack
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidRequestError, UndecodableBodyError, UnsupportedMediaTypeError

__all__ = [
    "MSGPACK", "JSON", "MSGPACK_ALIASES", "POINT_DTYPES", "ARRAY_DTYPES",
    "encode_array", "decode_array", "decode_data", "dumps", "loads", "media_type_of", "preferred_media_type", "plain",
]

MSGPACK = "application/msgpack"
"""The primary media type (RFC 9512)."""
JSON = "application/json"
MSGPACK_ALIASES = frozenset({MSGPACK, "application/x-msgpack", "application/vnd.msgpack"})
"""Content types read as msgpack."""

POINT_DTYPES = ("<f4", "<f8")
"""dtypes accepted for ``points`` in a request."""
ARRAY_DTYPES = ("<f4", "<f8", "|u1", "|i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "|b1")
"""dtypes an array on the wire may have (the layers use ``<f4`` and ``|u1``)."""

_MSGPACK_LIMITS = {"max_ext_len": 0}   # no ext types on this wire; other lengths are bounded by the body


def plain(obj: Any) -> Any:
    """``obj`` with numpy scalars / arrays and tuples turned into plain Python, NaN/inf floats into None.

    Map keys keep their order, so the encoded bytes are stable.
    """
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def encode_array(array: ArrayLike, *, binary: bool) -> dict[str, Any]:
    """The wire form of an array: little-endian, C order, bool as ``|b1``.

    Parameters
    ----------
    array : array_like
        Any numeric array of a dtype in :data:`ARRAY_DTYPES` (after byte-order normalisation).
    binary : bool
        True: ``data`` is bytes (msgpack); False: a base64 string (JSON).
    """
    a = np.asarray(array)
    if a.dtype.kind not in "fiub":
        raise TypeError(f"cannot encode an array of dtype {a.dtype}")
    dt = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
    a = np.ascontiguousarray(a, dtype=dt)
    data = a.tobytes(order="C")
    return {"dtype": a.dtype.str, "shape": [int(n) for n in a.shape],
            "data": data if binary else base64.b64encode(data).decode("ascii")}


def decode_data(data: Any, field: str) -> bytes:
    """The bytes of a ``data`` value: msgpack bin as is, a JSON string base64-decoded."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return bytes(data)
    if isinstance(data, str):
        try:
            return base64.b64decode(data, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise InvalidRequestError(f"`{field}` is not valid base64: {exc}", field=field) from exc
    raise InvalidRequestError(f"`{field}` must be bytes (msgpack bin) or a base64 string (JSON), "
                              f"got {type(data).__name__}", field=field)


def decode_array(obj: Any, *, field: str = "array", dtypes: Iterable[str] = ARRAY_DTYPES,
                 ndim: int | None = None) -> NDArray[Any]:
    """An array from its wire form (read-only, no copy of msgpack bytes).

    Raises
    ------
    InvalidRequestError
        Not a ``{dtype, shape, data}`` map, a dtype outside `dtypes`, a bad shape, or
        ``len(data) != prod(shape) * itemsize`` (``field`` names the key).
    """
    if not isinstance(obj, Mapping):
        raise InvalidRequestError(f"`{field}` must be a map {{dtype, shape, data}}, got {type(obj).__name__}",
                                  field=field)
    unknown = sorted(str(k) for k in obj if k not in ("dtype", "shape", "data"))
    missing = [k for k in ("dtype", "shape", "data") if k not in obj]
    if unknown or missing:
        raise InvalidRequestError(f"`{field}` must have exactly the keys dtype, shape, data"
                                  + (f"; unknown: {', '.join(unknown)}" if unknown else "")
                                  + (f"; missing: {', '.join(missing)}" if missing else ""),
                                  field=f"{field}.{(missing or unknown)[0]}")
    allowed = tuple(dtypes)
    dtype = obj["dtype"]
    if not isinstance(dtype, str) or dtype not in allowed:
        raise InvalidRequestError(f"`{field}.dtype` must be one of {', '.join(allowed)}, got {dtype!r}",
                                  field=f"{field}.dtype")
    shape = obj["shape"]
    if not isinstance(shape, (list, tuple)) or not all(isinstance(n, int) and not isinstance(n, bool)
                                                       and n >= 0 for n in shape):
        raise InvalidRequestError(f"`{field}.shape` must be a list of integers >= 0, got {shape!r}",
                                  field=f"{field}.shape")
    if ndim is not None and len(shape) != ndim:
        raise InvalidRequestError(f"`{field}.shape` must have {ndim} dimensions, got {list(shape)}",
                                  field=f"{field}.shape")
    data = decode_data(obj["data"], f"{field}.data")
    dt = np.dtype(dtype)
    expected = math.prod(shape) * dt.itemsize
    if len(data) != expected:
        raise InvalidRequestError(
            f"`{field}.data` has {len(data)} bytes but shape {list(shape)} of {dtype} needs {expected}",
            field=f"{field}.data")
    return np.frombuffer(data, dtype=dt).reshape(shape)


def dumps(obj: Any, media_type: str) -> bytes:
    """Encode a body (already :func:`plain`, arrays already encoded) as msgpack or JSON."""
    if media_type == MSGPACK:
        return msgpack.packb(obj, use_bin_type=True)
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def loads(body: bytes, media_type: str) -> Any:
    """Decode a request body.

    Raises
    ------
    UndecodableBodyError
        Truncated or malformed msgpack, invalid UTF-8 or JSON, nesting too deep.
    """
    try:
        if media_type == MSGPACK:
            return msgpack.unpackb(body, raw=False, strict_map_key=True, use_list=True, **_MSGPACK_LIMITS)
        return json.loads(body.decode("utf-8"))
    except (ValueError, TypeError, RecursionError, msgpack.UnpackException) as exc:
        kind = "msgpack" if media_type == MSGPACK else "JSON"
        raise UndecodableBodyError(f"the body is not valid {kind}: {type(exc).__name__}: {exc}"[:500]) from exc


def _media(value: str) -> str:
    return value.split(";", 1)[0].strip().lower()


def media_type_of(content_type: str | None) -> str:
    """:data:`MSGPACK` or :data:`JSON` for a ``Content-Type`` header.

    Raises
    ------
    UnsupportedMediaTypeError
        Missing or any other type.
    """
    mt = _media(content_type or "")
    if mt in MSGPACK_ALIASES:
        return MSGPACK
    if mt == JSON or (mt.startswith("application/") and mt.endswith("+json")):
        return JSON
    raise UnsupportedMediaTypeError(
        f"Content-Type must be {MSGPACK} or {JSON}, got {content_type or 'none'!r}", field="content-type")


def preferred_media_type(accept: str | None) -> str | None:
    """The type an ``Accept`` header asks for: :data:`MSGPACK`, :data:`JSON`, or None (no preference).

    The highest q wins; on a tie msgpack; ``*/*`` and others are no preference.

    >>> preferred_media_type("application/json"), preferred_media_type("*/*"), preferred_media_type(None)
    ('application/json', None, None)
    """
    best: tuple[float, int, str] | None = None
    for part in (accept or "").split(","):
        items = part.split(";")
        mt = _media(items[0])
        kind = MSGPACK if mt in MSGPACK_ALIASES else JSON if mt == JSON else None
        if kind is None:
            continue
        q = 1.0
        for p in items[1:]:
            k, _, v = p.partition("=")
            if k.strip() == "q":
                try:
                    q = float(v)
                except ValueError:
                    q = 0.0
        if q <= 0:
            continue
        key = (q, 1 if kind == MSGPACK else 0, kind)
        if best is None or key[:2] > best[:2]:
            best = key
    return best[2] if best else None
