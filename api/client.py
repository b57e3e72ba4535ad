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
httpx exception as ``__cause__``. Nothing is retried automatically: an error whose
``retryable`` is True (429 ``queue_full`` / ``memory_full``, 503 ``not_ready`` / ``worker_lost``)
may be sent again after the answer's ``Retry-After`` (1 s).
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

__all__ = ["Client", "AnalyzeResult", "MapResult", "analyze", "DEFAULT_URL", "DEFAULT_TIMEOUT"]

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


@dataclass(frozen=True)
class MapResult:
    """A decoded answer of the map endpoints; ``layers`` are numpy arrays (read-only).

    ``recommended_mode``, ``modes`` and ``timings_ms`` are set after :meth:`Client.add_scan` only
    (the scan's own analysis). A ``MapResult`` with layers can be planned on like an analysis
    (``planner_adapters.plan(result, ...)``): it has ``grid`` and ``layers``.
    """

    version: str
    id: str
    frame_id: str
    stamp: float | None
    stamp_origin: float | None
    scans: int
    grid: dict[str, Any]
    known_cells: int
    layer_names: list[str]
    layers: dict[str, NDArray[Any]] = field(repr=False)
    recommended_mode: str | None = None
    modes: list[dict[str, Any]] | None = field(default=None, repr=False)
    timings_ms: dict[str, float] | None = field(default=None, repr=False)

    @classmethod
    def from_answer(cls, answer: Mapping[str, Any]) -> "MapResult":
        a = decode_response(answer)
        return cls(version=a["version"], id=a["id"], frame_id=a["frame_id"], stamp=a.get("stamp"),
                   stamp_origin=a.get("stamp_origin"), scans=a["scans"], grid=a["grid"], known_cells=a["known_cells"],
                   layer_names=list(a["layer_names"]), layers=a["layers"], recommended_mode=a.get("recommended_mode"),
                   modes=a.get("modes"), timings_ms=a.get("timings_ms"))


@contextmanager
def _map_exceptions() -> Iterator[None]:
    """httpx's exceptions as :mod:`api.errors` (cause kept); anything else propagates."""
    try:
        yield
    except httpx.TimeoutException as exc:
        raise RequestTimeoutError(f"no answer in time: {type(exc).__name__}: {exc}") from exc
    except httpx.TransportError as exc:
        raise TransportError(f"request failed: {type(exc).__name__}: {exc}") from exc


def _route(map_id: str) -> dict[str, str]:
    """The header every request of a map carries, so a balancer can hash on it without parsing the path
    (ingress-nginx: ``upstream-hash-by: "$http_x_sre_map_id"``; the server reads it only on create)."""
    return {"X-SRE-Map-Id": map_id}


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

    def _get(self, path: str, params: Mapping[str, str] | None = None,
             headers: Mapping[str, str] | None = None) -> Any:
        with _map_exceptions():
            response = self._http.get(f"/{API_VERSION}/{path}", params=params, headers=headers)
        return self._answer(response)

    def _post(self, path: str, body: Mapping[str, Any], headers: Mapping[str, str] | None = None) -> Any:
        payload = codec.dumps(body, self.media_type)
        with _map_exceptions():
            response = self._http.post(f"/{API_VERSION}/{path}", content=payload,
                                       headers={"Content-Type": self.media_type, **(headers or {})})
        return self._answer(response)

    def _scan_body(self, points: ArrayLike | None, cloud: Mapping[str, Any] | None, dtype: str,
                   optional: Mapping[str, Any]) -> dict[str, Any]:
        binary = self.media_type == codec.MSGPACK
        body: dict[str, Any] = {}
        if points is not None:
            body["points"] = codec.encode_array(np.asarray(points, dtype=np.dtype(dtype)), binary=binary)
        if cloud is not None:
            body["cloud"] = dict(cloud)
            data = body["cloud"].get("data")
            if not binary and isinstance(data, (bytes, bytearray, memoryview)):
                body["cloud"]["data"] = base64.b64encode(bytes(data)).decode("ascii")
        body.update({k: codec.plain(v) for k, v in optional.items() if v is not None})
        return body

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
        optional = {"pose": _pose(pose), "sensor_to_base": _pose(sensor_to_base),
                    "direction": None if direction is None else float(direction), "robot": robot,
                    "params": params, "grid": grid, "layers": layers, "stamp": stamp, "frame_id": frame_id,
                    "sensor": sensor}
        answer = decode_response(self._post("analyze", self._scan_body(points, cloud, dtype, optional)))
        return AnalyzeResult(version=answer["version"], stamp=answer.get("stamp"), frame_id=answer["frame_id"],
                             stats=answer["stats"], modes=answer["modes"],
                             recommended_mode=answer["recommended_mode"], grid=answer["grid"],
                             layers=answer["layers"], timings_ms=answer["timings_ms"])


    # ------------------------------------------------------------------ terrain maps
    def create_map(self, *, grid: Mapping[str, Any] | None = None, robot: Any = None,
                   params: Mapping[str, Any] | None = None, sensor: str | None = None, frame_id: str | None = None,
                   map_id: str | None = None) -> MapResult:
        """``POST /v1/maps``: a new, empty map (``MapResult.id`` names it in the other calls).

        Parameters
        ----------
        grid, robot, params, sensor
            As for :meth:`analyze`; fixed for the map's life. Default 20 m x 20 m at 0.1 m, 16 yaw bins.
        frame_id : str, optional
            The world frame of the poses sent to this map (default ``"world"``).
        map_id : str, optional
            The id to give it (``X-SRE-Map-Id``; 1-64 of ``A-Za-z0-9_-``); default the server's choice.

        Raises
        ------
        TooManyMapsError
            The server holds its maximum number of maps.
        """
        body = {k: codec.plain(v) for k, v in {"grid": grid, "robot": robot, "params": params, "sensor": sensor,
                                              "frame_id": frame_id}.items() if v is not None}
        headers = {"X-SRE-Map-Id": map_id} if map_id is not None else None
        return MapResult.from_answer(self._post("maps", body, headers))

    def add_scan(self, map_id: str, points: ArrayLike | None = None, *, stamp: Any,
                 cloud: Mapping[str, Any] | None = None, pose: Any = None, sensor_to_base: Any = None,
                 direction: float | None = None, layers: list[str] | None = None, sensor: str | None = None,
                 dtype: str = "<f8") -> MapResult:
        """``POST /v1/maps/{id}/scans``: fuse one scan; a return means the scan is in the map.

        Parameters
        ----------
        map_id : str
        points, cloud, pose, sensor_to_base, direction, dtype
            As for :meth:`analyze` (``pose`` in the map's world frame).
        sensor : str, optional
            This scan's sensor model; default the map's.
        stamp : float or {sec, nanosec}
            Acquisition time [s]; scans must come in stamp order.
        layers : list of str, optional
            Map layers to return with the summary (default none).

        Raises
        ------
        StaleScanError
            ``stamp`` is older than the map's newest scan (the map is unchanged).
        MapNotFoundError
            No such map (or another token's).
        """
        optional = {"pose": _pose(pose), "sensor_to_base": _pose(sensor_to_base),
                    "direction": None if direction is None else float(direction), "layers": layers, "stamp": stamp,
                    "sensor": sensor}
        return MapResult.from_answer(self._post(f"maps/{map_id}/scans", self._scan_body(points, cloud, dtype, optional),
                                                _route(map_id)))

    def list_maps(self) -> list[dict[str, Any]]:
        """``GET /v1/maps``: ``[{id, frame_id, stamp, scans}]`` of this caller's maps on this server
        (behind a balancer that routes by map id: on the replica this request reached)."""
        return list(self._get("maps")["maps"])

    def get_map(self, map_id: str, *, layers: list[str] | None = None) -> MapResult:
        """``GET /v1/maps/{id}``: the map with `layers` (default all)."""
        params = None if layers is None else {"layers": ",".join(layers)}
        return MapResult.from_answer(self._get(f"maps/{map_id}", params, _route(map_id)))

    def put_overlay(self, map_id: str, *, pose: tuple[float, float, float] | None = None,
                    plan: Any = None, stamp: Any = None) -> dict[str, Any]:
        """``PUT /v1/maps/{id}/overlay``: the robot's pose and a plan for the live page (``/viewer``) to draw.

        Parameters
        ----------
        pose : (x, y, yaw), optional
            The base in the map's frame [m, m, rad].
        plan : planner_adapters.Plan or mapping, optional
            A ``Plan`` (its ``waypoints``, ``modes``, ``solved``, ``cost``) or the contract's
            ``{waypoints, modes?, solved?, cost?}``.
        stamp : float or {sec, nanosec}, optional

        Returns
        -------
        dict
            ``{id, revision, pose, plan, stamp}`` (see :mod:`api.overlay`).
        """
        body: dict[str, Any] = {}
        if pose is not None:
            x, y, yaw = (float(v) for v in pose)
            body["pose"] = {"x": x, "y": y, "yaw": yaw}
        if plan is not None:
            if not isinstance(plan, Mapping):
                cost = float(plan.cost)
                plan = {"waypoints": np.asarray(plan.waypoints, dtype=np.float64).tolist(),
                        "modes": list(plan.modes), "solved": bool(plan.solved),
                        **({"cost": cost} if np.isfinite(cost) else {})}
            body["plan"] = codec.plain(plan)
        if stamp is not None:
            body["stamp"] = stamp
        payload = codec.dumps(body, self.media_type)
        with _map_exceptions():
            response = self._http.put(f"/{API_VERSION}/maps/{map_id}/overlay", content=payload,
                                      headers={"Content-Type": self.media_type, **_route(map_id)})
        return self._answer(response)

    def get_overlay(self, map_id: str) -> dict[str, Any]:
        """``GET /v1/maps/{id}/overlay``: ``{id, revision, pose, plan, stamp}``."""
        return self._get(f"maps/{map_id}/overlay", None, _route(map_id))

    def delete_map(self, map_id: str) -> None:
        """``DELETE /v1/maps/{id}``."""
        with _map_exceptions():
            response = self._http.delete(f"/{API_VERSION}/maps/{map_id}", headers=_route(map_id))
        if response.status_code != 204:
            self._answer(response)
            raise UnexpectedResponseError(f"HTTP {response.status_code} deleting a map", status=response.status_code)


def analyze(points: ArrayLike | None = None, *, base_url: str = DEFAULT_URL, token: str | None = None,
            timeout: float | httpx.Timeout = DEFAULT_TIMEOUT, media_type: str = codec.MSGPACK,
            **kwargs: Any) -> AnalyzeResult:
    """One-shot :meth:`Client.analyze` (opens and closes a connection)."""
    with Client(base_url, token=token, timeout=timeout, media_type=media_type) as client:
        return client.analyze(points, **kwargs)
