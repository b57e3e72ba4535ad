"""A small synchronous Python client of the ``/v1`` contract (httpx), returning numpy arrays.

>>> import numpy as np
>>> from api.client import Client
>>> with Client("http://127.0.0.1:8000") as c:                      # doctest: +SKIP
...     result = c.analyze(points, pose={"position": [0, 0, 0], "rpy": [0, 0, 0]},
...                        sensor_to_base={"position": [0, 0, 1.7], "rpy": [0, 0, 0]})
...     result.recommended_mode, result.layers["cost"].shape
('walk', (100, 100))

Errors are the classes of :mod:`api.errors`: an error answer raises the class of its code
(:class:`~api.errors.InvalidRequestError` with ``.field`` for a 422,
:class:`~api.errors.QueueFullError` for a 429, ...); a request without an answer raises
:class:`~api.errors.TransportError` or :class:`~api.errors.RequestTimeoutError`, with the
httpx exception as ``__cause__``. Nothing is retried automatically.
"""

from __future__ import annotations

import base64
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Iterator, Mapping

import httpx
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import codec
from .errors import RequestTimeoutError, TransportError, UnexpectedResponseError, error_from_body
from .schema import API_VERSION, decode_response

__all__ = ["Client", "AnalyzeResult", "analyze", "DEFAULT_URL", "DEFAULT_TIMEOUT"]

DEFAULT_URL = "http://127.0.0.1:8000"
DEFAULT_TIMEOUT = httpx.Timeout(60.0, connect=5.0)
"""60 s to send the scan and read the answer, 5 s to connect."""


@dataclass(frozen=True)
class AnalyzeResult:
    """A decoded answer of ``POST /v1/analyze``; ``layers`` are numpy arrays (read-only)."""

    version: str
    stamp: Any
    frame_id: str
    stats: dict[str, Any]
    modes: list[dict[str, Any]]
    recommended_mode: str | None
    grid: dict[str, Any] | None
    layers: dict[str, NDArray[Any]] = field(repr=False)
    timings_ms: dict[str, float] = field(repr=False)


@contextmanager
def _map_exceptions() -> Iterator[None]:
    """httpx's exceptions as :mod:`api.errors` (cause kept); anything else propagates."""
    try:
        yield
    except httpx.TimeoutException as exc:
        raise RequestTimeoutError(f"no answer in time: {type(exc).__name__}: {exc}") from exc
    except httpx.TransportError as exc:
        raise TransportError(f"request failed: {type(exc).__name__}: {exc}") from exc


def _pose(value: Any) -> Any:
    if value is None:
        return None
    if isinstance(value, Mapping):
        return {k: np.asarray(v, dtype=np.float64).tolist() for k, v in value.items()}
    return {"matrix": np.asarray(value, dtype=np.float64).tolist()}


class Client:
    """A connection to one server.

    Parameters
    ----------
    base_url : str
        ``http://host:port`` of the server.
    token : str, optional
        Bearer token, when the server has auth on.
    timeout : float or httpx.Timeout
        Seconds per request (connect, write, read); default :data:`DEFAULT_TIMEOUT`.
    media_type : {'application/msgpack', 'application/json'}
        Request and answer encoding (msgpack is smaller and faster).
    transport : httpx.BaseTransport, optional
        For tests (e.g. ``httpx.MockTransport``).
    """

    def __init__(self, base_url: str = DEFAULT_URL, *, token: str | None = None,
                 timeout: float | httpx.Timeout = DEFAULT_TIMEOUT, media_type: str = codec.MSGPACK,
                 transport: httpx.BaseTransport | None = None) -> None:
        if media_type not in (codec.MSGPACK, codec.JSON):
            raise ValueError(f"media_type must be {codec.MSGPACK!r} or {codec.JSON!r}, got {media_type!r}")
        self.media_type = media_type
        headers = {"Accept": media_type}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self._http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout,
                                  transport=transport)

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    # ------------------------------------------------------------------ helpers
    def _answer(self, response: httpx.Response) -> Any:
        mt = (response.headers.get("content-type") or "").split(";", 1)[0].strip().lower()
        body: Any
        try:
            if mt in codec.MSGPACK_ALIASES:
                body = codec.loads(response.content, codec.MSGPACK)
            elif mt == codec.JSON:
                body = codec.loads(response.content, codec.JSON)
            else:
                body = response.text
        except ValueError:
            body = response.text
        if response.status_code >= 400:
            raise error_from_body(response.status_code, body)
        if isinstance(body, str):
            raise UnexpectedResponseError(f"HTTP {response.status_code} with Content-Type {mt!r}: {body[:200]}",
                                          status=response.status_code)
        return body

    def _get(self, path: str) -> Any:
        with _map_exceptions():
            response = self._http.get(f"/{API_VERSION}/{path}")
        return self._answer(response)

    # ------------------------------------------------------------------ endpoints
    def health(self) -> dict[str, Any]:
        """``GET /v1/health``."""
        return self._get("health")

    def ready(self) -> dict[str, Any]:
        """``GET /v1/ready``; raises :class:`~api.errors.NotReadyError` while the server warms up."""
        return self._get("ready")

    def info(self) -> dict[str, Any]:
        """``GET /v1/info``: version, parameter defaults, robot profile, layer names, limits."""
        return self._get("info")

    def analyze(self, points: ArrayLike | None = None, *, cloud: Mapping[str, Any] | None = None,
                pose: Any = None, sensor_to_base: Any = None, direction: float | None = None,
                robot: Any = None, params: Mapping[str, Any] | None = None, grid: Mapping[str, Any] | None = None,
                layers: list[str] | None = None, stamp: Any = None, frame_id: str | None = None,
                dtype: str = "<f8", sensor: str | None = None) -> AnalyzeResult:
        """``POST /v1/analyze`` one scan.

        Parameters
        ----------
        points : (N, k >= 3) array_like of float
            x, y, z [m] in the sensor frame; sent as `dtype` ('<f4' or '<f8').
        cloud : mapping, optional
            A PointCloud2 map instead of `points` (see :func:`api.pointcloud2.to_pointcloud2`).
        pose, sensor_to_base : 4 x 4 array_like or mapping, optional
            T_world_base and T_base_sensor (``{position, orientation | rpy}`` or ``{matrix}``).
        direction, robot, params, grid, layers, stamp, frame_id, sensor
            As in the contract (``api/README.md``); ``sensor`` is a preset name of :mod:`sre.sensors`.

        Returns
        -------
        AnalyzeResult
        """
        binary = self.media_type == codec.MSGPACK
        body: dict[str, Any] = {}
        if points is not None:
            body["points"] = codec.encode_array(np.asarray(points, dtype=np.dtype(dtype)), binary=binary)
        if cloud is not None:
            body["cloud"] = dict(cloud)
            data = body["cloud"].get("data")
            if not binary and isinstance(data, (bytes, bytearray, memoryview)):
                body["cloud"]["data"] = base64.b64encode(bytes(data)).decode("ascii")
        optional = {"pose": _pose(pose), "sensor_to_base": _pose(sensor_to_base),
                    "direction": None if direction is None else float(direction), "robot": robot,
                    "params": params, "grid": grid, "layers": layers, "stamp": stamp, "frame_id": frame_id,
                    "sensor": sensor}
        body.update({k: codec.plain(v) for k, v in optional.items() if v is not None})
        payload = codec.dumps(body, self.media_type)
        with _map_exceptions():
            response = self._http.post(f"/{API_VERSION}/analyze", content=payload,
                                       headers={"Content-Type": self.media_type})
        answer = decode_response(self._answer(response))
        return AnalyzeResult(version=answer["version"], stamp=answer.get("stamp"), frame_id=answer["frame_id"],
                             stats=answer["stats"], modes=answer["modes"],
                             recommended_mode=answer["recommended_mode"], grid=answer["grid"],
                             layers=answer["layers"], timings_ms=answer["timings_ms"])


def analyze(points: ArrayLike | None = None, *, base_url: str = DEFAULT_URL, token: str | None = None,
            timeout: float | httpx.Timeout = DEFAULT_TIMEOUT, media_type: str = codec.MSGPACK,
            **kwargs: Any) -> AnalyzeResult:
    """One-shot :meth:`Client.analyze` (opens and closes a connection)."""
    with Client(base_url, token=token, timeout=timeout, media_type=media_type) as client:
        return client.analyze(points, **kwargs)
