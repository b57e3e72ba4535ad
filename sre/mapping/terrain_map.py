"""``TerrainMap``: a rolling, robot-centred cost map fused from successive scans (SPEC §9).

The window is world-aligned and centred on the latest base position snapped to the
resolution, exactly like one scan's grid (:func:`sre.layers.grid_metadata`). When the robot
moves, the state shifts by whole cells: cells that leave are dropped, cells that enter are
unknown; nothing is resampled or blurred (cf. grid_map's ``move``). Each scan runs the
one-scan pipeline (:func:`sre.analyze`) on the map's grid and its layers are fused by the
rules of :mod:`sre.mapping.fusion`.
"""

from __future__ import annotations

import contextlib
import math
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidInputError, StaleScanError
from ..layers import GridSpec, check_footprints, grid_metadata, layer_names
from ..params import Params
from ..pipeline import Analysis, analyze
from ..robot import RobotProfile
from ..sensors import get_sensor
from .._visibility import ConeCounter
from ._rays import RayWork
from .fusion import MapState, Observation, derived_layers, fuse, observation_variance

__all__ = ["TerrainMap", "map_layer_names", "MAP_LAYERS", "STATE_VERSION"]

MAP_LAYERS = ("observed_count", "last_seen")
"""Layers a map has beyond one scan's: ``observed_count`` (uint16, scans that saw the cell) and
``last_seen`` (float32, stamp of the newest minus :attr:`TerrainMap.stamp_origin` [s], NaN never)."""

STATE_VERSION = 1
"""Version of :meth:`TerrainMap.to_state`'s layout."""

_SURFACE_LAYERS = ("slope_deg", "slope_max_deg", "roughness", "roughness_paper")


def map_layer_names(robot: RobotProfile | Mapping[str, Any] | list[Any] | None = None) -> list[str]:
    """Every layer of a map for ``robot``: one scan's base layers, then :data:`MAP_LAYERS`, then per mode.

    >>> map_layer_names()[9:14]
    ['mode', 'observed_count', 'last_seen', 'feasible/walk', 'cost/walk']
    """
    names = layer_names(RobotProfile.from_any(robot))
    split = next(i for i, n in enumerate(names) if "/" in n)
    return names[:split] + list(MAP_LAYERS) + names[split:]


def _stamp(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)):
        raise InvalidInputError(f"`stamp` must be a finite number of seconds, got {value!r}", field="stamp")
    return float(value)


class TerrainMap:
    """A terrain cost map that remembers: successive scans fused into one robot-centred window.

    Parameters
    ----------
    size : (2,) tuple of float
        Side lengths of the window along world x and y [m]; rounded to whole cells.
    resolution : float
        Cell edge [m].
    yaw_bins : int
        Heading bins of ``feasible/<m>``; bin 0 faces +x.
    robot : RobotProfile or mapping or list of modes, optional
        Default the paper's humanoid (walk, crawl).
    params : Params or mapping, optional
        Analysis parameters, the §9 fusion parameters included (``range_noise``,
        ``angular_noise_deg``, ``height_process_noise``, ``change_gate``, ``ray_clear_margin``,
        ``ray_end_margin``).
    sensor : str, optional
        The sensor model of the scans (``sre.sensors.SENSOR_NAMES``): their mesh rule and the
        noise figures of the height variance, unless ``params`` sets them; default estimated
        from each scan's returns (the noise figures are then ``params``').
    frame : str
        Name of the world frame the poses are in (``grid["frame"]``).
    **grid_options
        Other :class:`sre.layers.GridSpec` fields (``clearance_gap``, ``max_clearance``, ...).

    Attributes
    ----------
    grid : dict
        The same metadata as :attr:`sre.Analysis.grid` (``frame``, ``resolution``, ``origin``,
        ``shape``, ``yaw_bins``); centred on (0, 0) until the first scan.
    layers : dict of str to ndarray
        :func:`map_layer_names`: the layers of one scan (same names, dtypes, units and
        conventions as :attr:`sre.Analysis.layers`) plus ``observed_count`` and ``last_seen``
        (read-only use: they are recomputed from the state after each update).
    stamp : float or None
        Stamp of the newest scan applied [s].
    stamp_origin : float or None
        Stamp of the first scan [s]; ``last_seen`` is relative to it so that float32 keeps
        millisecond precision over hours of epoch-based stamps.
    timings_ms : dict of str to float
        Wall time of the last update [ms]: ``analysis`` (:func:`sre.analyze`), ``observe`` (the
        move, observation variances, rays and lines of sight), ``fuse``, ``layers`` (the derived
        layers) and ``total``.

    Examples
    --------
    >>> from sre import scenes
    >>> m = TerrainMap(size=(4.0, 4.0), resolution=0.2, yaw_bins=4)
    >>> scene = scenes.flat_floor()
    >>> lidar = scenes.SpinningLidar(rings=16, fov_down_deg=-40.0, fov_up_deg=0.0, azimuth_step_deg=1.0,
    ...                              noise_m=0.0)
    >>> for k, x in enumerate([0.0, 0.4]):
    ...     scan = scene.scan(lidar, base_pose=scenes.pose_matrix((x, 0.0, 0.0)), with_seen_area=False)
    ...     _ = m.update(scan.points, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base, stamp=float(k))
    >>> m.grid["origin"], int(m.layers["observed_count"].max())
    ([-1.6, -2.0], 2)
    """

    def __init__(self, size: tuple[float, float] | float = (20.0, 20.0), resolution: float = 0.1, yaw_bins: int = 16,
                 robot: RobotProfile | Mapping[str, Any] | list[Any] | None = None,
                 params: Params | Mapping[str, Any] | None = None, *, sensor: str | None = None,
                 frame: str = "world", **grid_options: Any) -> None:
        spec = GridSpec.from_mapping({"size": size, "resolution": resolution, "yaw_bins": yaw_bins, **grid_options})
        self._init(spec, RobotProfile.from_any(robot), Params.from_mapping(params), frame, sensor)
        self.grid = grid_metadata(self.spec, (0.0, 0.0), self.frame)
        self._state = MapState.unknown(self.spec.shape)
        self.stamp: float | None = None
        self.stamp_origin: float | None = None
        self.scans = 0
        self.timings_ms: dict[str, float] = {}
        self._layers: dict[str, NDArray[Any]] | None = None

    def _init(self, spec: GridSpec, robot: RobotProfile, params: Params, frame: str, sensor: str | None) -> None:
        if not isinstance(frame, str) or not frame:
            raise InvalidInputError(f"`frame` must be a non-empty string, got {frame!r}", field="frame")
        check_footprints(robot, spec)
        self.spec, self.robot, self.params, self.frame = spec, robot, params, frame
        self.sensor = None if sensor is None else get_sensor(sensor).name

    @classmethod
    def from_spec(cls, grid: GridSpec | Mapping[str, Any] | None = None,
                  robot: RobotProfile | Mapping[str, Any] | list[Any] | None = None,
                  params: Params | Mapping[str, Any] | None = None, *, sensor: str | None = None,
                  frame: str = "world") -> "TerrainMap":
        """A map over ``grid`` as :func:`sre.analyze` takes it (``{"size", "resolution", "yaw_bins", ...}``;
        None = 20 m x 20 m at 0.1 m, 16 yaw bins)."""
        spec = GridSpec.from_mapping({"size": [20.0, 20.0]} if grid is None else grid)
        return cls(size=(spec.size_x, spec.size_y), robot=robot, params=params, sensor=sensor, frame=frame,
                   **{k: v for k, v in spec.to_dict().items() if k not in ("size_x", "size_y")})

    # ------------------------------------------------------------------ reading
    @property
    def state(self) -> MapState:
        """The fused per-cell state (read it, do not write it)."""
        return self._state

    @property
    def nbytes(self) -> int:
        """Bytes held by the state and the layers."""
        return sum(a.nbytes for a in self._state.arrays().values()) + sum(a.nbytes for a in self.layers.values())

    def summary(self) -> dict[str, Any]:
        """Plain-Python facts about the map: stamp, scans, grid, known cells, sensor."""
        return {"stamp": self.stamp, "stamp_origin": self.stamp_origin, "scans": self.scans, "sensor": self.sensor,
                "grid": dict(self.grid), "known_cells": int(self.layers["known"].sum()),
                "cells": int(np.prod(self.spec.shape))}

    # ------------------------------------------------------------------ updating
    def update(self, points: ArrayLike, *, pose: Any = None, sensor_to_base: Any = None, stamp: float,
               direction: float | None = None, sensor_fov: Any = None, sensor: str | None = None,
               scan_layers: bool = True) -> Analysis:
        """Fuse one scan into the map and return that scan's :class:`sre.Analysis`.

        Parameters
        ----------
        points, pose, sensor_to_base, direction, sensor_fov
            As :func:`sre.analyze` takes them (points in the sensor frame, ``pose`` = T_world_base
            in the map's world frame).
        sensor : str, optional
            This scan's sensor model (a robot with two sensors feeding one map); default the
            map's ``sensor``. It sets the scan's mesh rule and noise model (:mod:`sre.sensors`).
        stamp : float
            Acquisition time of the scan [s]. Scans must come in stamp order (equal stamps are
            allowed: two sensors of one instant).
        scan_layers : bool
            False: the returned analysis has only the layers the map fuses (``mode_layers=False`` of
            :func:`sre.analyze`), not the scan's own feasibility and costs, which the map does not
            use (the map's are in :attr:`layers`): a 20 x 20 m map at 0.1 m with 16 yaw bins and two
            modes then takes 0.96x the time per update (2026-12-24, the two alternated on the same
            scans: 104.5 -> 100.5 ms all in). The map is the same either way.

        Returns
        -------
        Analysis
            The scan analysed on the map's grid (after the move), before fusion.

        Raises
        ------
        StaleScanError
            ``stamp`` is older than the newest scan applied (the map is unchanged).
        InvalidInputError
            As :func:`sre.analyze` (the map is unchanged).
        """
        t = _stamp(stamp)
        if self.stamp is not None and t < self.stamp:
            raise StaleScanError(f"scan stamp {t!r} is older than the newest applied ({self.stamp!r}); scans must "
                                 "be applied in stamp order", field="stamp")
        t0 = time.perf_counter()
        a = analyze(points, pose=pose, sensor_to_base=sensor_to_base, direction=direction, robot=self.robot,
                    params=self.params, grid=self.spec, sensor_fov=sensor_fov,
                    sensor=self.sensor if sensor is None else sensor, mode_layers=scan_layers)
        assert a.grid is not None
        t1 = time.perf_counter()
        state = self._moved_to(a.grid["origin"])
        obs = self._observation(a, state)
        t2 = time.perf_counter()
        self._state = fuse(state, obs, t, self.params)
        self.grid = dict(a.grid, frame=self.frame)
        self.stamp = t
        if self.stamp_origin is None:
            self.stamp_origin = t
        self.scans += 1
        t3 = time.perf_counter()
        self._refresh()
        t4 = time.perf_counter()
        self.timings_ms = {"analysis": (t1 - t0) * 1e3, "observe": (t2 - t1) * 1e3, "fuse": (t3 - t2) * 1e3,
                           "layers": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3}
        return a

    def _moved_to(self, origin: list[float]) -> MapState:
        r = self.spec.resolution
        dj = int(round((origin[0] - self.grid["origin"][0]) / r))
        di = int(round((origin[1] - self.grid["origin"][1]) / r))
        return self._state if di == 0 and dj == 0 else self._state.shifted(di, dj)

    def _observation(self, a: Analysis, state: MapState) -> Observation:
        p = a.params                      # the scan's own: a named sensor's noise figures included
        lay, terms = a.layers, a.layer_terms
        known = lay["known"].astype(bool)
        elev = np.where(known, lay["elevation"].astype(np.float64), np.nan)
        var = np.where(known, observation_variance(a.grid, elev, a.sensor_origin, p), np.nan)
        below_z = np.where(np.isfinite(state.elevation), state.elevation - p.ray_clear_margin, -np.inf)
        ray_args = (a.sensor_origin, a.cloud_world, tuple(a.grid["origin"]), self.spec.resolution, self.spec.shape,
                below_z.ravel(), p.ray_end_margin)
        # Overhead content needs a line-of-sight test only where this scan does not see overhead itself.
        ask = np.isfinite(state.overhead_z) & np.isfinite(state.elevation) & ~(known & np.isfinite(lay["clearance"]))
        # The rays under surfaces (numba, GIL released) on the other threads, beside the lines of sight;
        # this thread takes its share of them when it has done those.
        rays = RayWork(*ray_args, implementation=p.implementation)
        with ThreadPoolExecutor(max_workers=p.threads - 1, thread_name_prefix="sre-rays") if p.threads > 1 \
                else contextlib.nullcontext() as pool:
            helpers = [pool.submit(rays.work) for _ in range(p.threads - 1)]
            through = self._seen_through(a, state, ask)
            rays.work()
            for h in helpers:
                h.result()
        below = rays.result()
        below = below.reshape(self.spec.shape)
        surface = {n: lay[n] for n in _SURFACE_LAYERS}
        surface.update({n: terms[n] for n in ("relief", "rise")})
        return Observation(known=known, elevation=elev, variance=var,
                           clearance=lay["clearance"].astype(np.float64), surface=surface,
                           below=below, through=through)

    def _seen_through(self, a: Analysis, state: MapState, ask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Cells of ``ask`` whose overhead content the scan looked at and saw past (fusion docstring, 2):
        past its height at the cell's centre and at the four points a quarter cell from it.

        The centres are tested first and only the cells that pass get the four other tests (the
        same cells as testing all five everywhere; a map under a ceiling asks of thousands of cells
        in each update, and nearly all of them fail at the centre)."""
        out = np.zeros(self.spec.shape, dtype=bool)
        ii, jj = np.nonzero(ask)
        if ii.size == 0:                # nothing overhead to look past (no ceiling remembered): no returns to hash
            return out
        r = self.spec.resolution
        ox, oy = a.grid["origin"]
        quarter = 0.25 * r
        count = ConeCounter(a.cloud_world, a.sensor_origin, a.params.visibility_cone_deg, a.params.visibility_tolerance,
                            a.params.implementation)                # the returns hashed once for both passes
        for offsets in (np.zeros((1, 2)), np.array([[-quarter, -quarter], [-quarter, quarter], [quarter, -quarter],
                                                    [quarter, quarter]])):
            if ii.size == 0:
                break
            pts = np.empty((ii.size, len(offsets), 3))
            pts[:, :, 0] = (ox + (jj + 0.5) * r)[:, None] + offsets[None, :, 0]
            pts[:, :, 1] = (oy + (ii + 0.5) * r)[:, None] + offsets[None, :, 1]
            pts[:, :, 2] = state.overhead_z[ii, jj][:, None]
            n, _, far, _ = count(pts.reshape(-1, 3))
            past = ((n > 0) & (far > 0.5 * n)).reshape(ii.size, len(offsets)).all(axis=1)
            ii, jj = ii[past], jj[past]
        out[ii, jj] = True
        return out

    @property
    def layers(self) -> dict[str, NDArray[Any]]:
        """Every layer (:func:`map_layer_names`), derived from the state when first read after a change."""
        if self._layers is None:
            self._layers = derived_layers(self._state, self.robot, self.spec,
                                          0.0 if self.stamp_origin is None else self.stamp_origin,
                                          self.params.implementation)
        return self._layers

    def _refresh(self) -> None:
        self._layers = None
        _ = self.layers

    # ------------------------------------------------------------------ state round trip
    def to_state(self) -> dict[str, Any]:
        """Everything that defines the map: ``{"meta": plain dict, "arrays": {name: ndarray}}``.

        :meth:`from_state` rebuilds an identical map (same layers, bit for bit); the service
        stores maps and moves them between processes this way.
        """
        meta = {"version": STATE_VERSION, "grid_spec": self.spec.to_dict(), "robot": self.robot.to_dict(),
                "params": self.params.to_dict(), "sensor": self.sensor, "frame": self.frame,
                "origin": list(self.grid["origin"]),
                "stamp": self.stamp, "stamp_origin": self.stamp_origin, "scans": self.scans}
        return {"meta": meta, "arrays": {n: a.copy() for n, a in self._state.arrays().items()}}

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> "TerrainMap":
        """The map :meth:`to_state` described.

        Raises
        ------
        InvalidInputError
            Not a state of this version, or inconsistent arrays.
        """
        try:
            meta, arrays = state["meta"], state["arrays"]
            if meta["version"] != STATE_VERSION:
                raise InvalidInputError(f"map state version {meta['version']!r} is not {STATE_VERSION}",
                                        field="state.version")
            m = cls.__new__(cls)
            m._init(GridSpec.from_mapping(meta["grid_spec"]), RobotProfile.from_any(meta["robot"]),
                    Params.from_mapping(meta["params"]), meta["frame"], meta.get("sensor"))
            m._state = MapState.from_arrays(arrays)
            origin = [float(v) for v in meta["origin"]]
            m.stamp = None if meta["stamp"] is None else float(meta["stamp"])
            m.stamp_origin = None if meta["stamp_origin"] is None else float(meta["stamp_origin"])
            m.scans = int(meta["scans"])
            m.timings_ms = {}
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InvalidInputError):
                raise
            raise InvalidInputError(f"not a terrain map state: {exc!r}", field="state") from exc
        if m._state.shape != m.spec.shape:
            raise InvalidInputError(f"map state arrays are {m._state.shape}, the grid is {m.spec.shape}",
                                    field="state.arrays")
        m.grid = grid_metadata(m.spec, (0.0, 0.0), m.frame)
        m.grid["origin"] = origin
        m._layers = None                     # derived when first read (a worker that updates next never needs them)
        return m

    def __getstate__(self) -> dict[str, Any]:
        return self.to_state()

    def __setstate__(self, state: dict[str, Any]) -> None:
        other = TerrainMap.from_state(state)
        self.__dict__.update(other.__dict__)
