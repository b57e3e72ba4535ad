"""``analyze``: one scan through every stage of SPEC §0-7 (and the gridded layers).

This module only composes the stages (``transform``, ``voxel``, ``mesh``, ``slope``,
``roughness``, ``plane``, ``ellipse``, ``layers``, ``report``); it holds no method of its own.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Iterator, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .ellipse import ModeResult, place_mode
from .errors import EmptyCloudError, InvalidInputError
from .mesh import Mesh, view_sphere_mesh, view_sphere_mesh_geometry
from .params import Params
from .plane import FieldOfView, VirtualPlane, virtual_plane
from .report import build_report, surface_report
from .robot import RobotProfile
from .roughness import face_roughness
from .sensors import SensorModel, edge_rule_for, get_sensor, params_for, resolve_sensor
from .slope import slope_deg, smooth_normals
from .transform import heading_frame, pose_to_matrix
from .voxel import VoxelResult, range_filter, voxel_filter

__all__ = ["Analysis", "analyze"]


@dataclass(slots=True)
class Analysis:
    """Every stage's product for one scan. World frame (the pose's frame) unless said; metres, degrees in ``_deg``."""

    params: Params
    robot: RobotProfile
    base_pose: NDArray[np.float64]        # (4, 4) T_world_base
    sensor_to_base: NDArray[np.float64]   # (4, 4) T_base_sensor
    sensor_pose: NDArray[np.float64]      # (4, 4) T_world_sensor
    heading: NDArray[np.float64]          # (4, 4) T_world_heading (SPEC §0)
    direction: float                      # heading yaw [rad] in the world
    sensor_origin: NDArray[np.float64]    # (3,) [m]
    counts: dict[str, int]                # raw, finite, in_range
    voxel: VoxelResult                    # §1, points in the world frame
    mesh: Mesh                            # §2, refined faces, normals towards the sensor
    face_normal_raw: NDArray[np.float64]  # (F, 3) unit face normals
    face_normal: NDArray[np.float64]      # (F, 3) unit noise-smoothed normals (§3), used for slope
    face_area_m2: NDArray[np.float64]     # (F,)
    face_centroid: NDArray[np.float64]    # (F, 3)
    face_slope_deg: NDArray[np.float64]   # (F,) 0..180
    centroid_mesh: Mesh                   # §4, vertices = centroids of the faces in centroid_vertex_face
    centroid_vertex_face: NDArray[np.int64]  # (C,) face of `mesh` behind each centroid vertex
    face_roughness: NDArray[np.float64]        # (G,) per centroid-mesh face, 0..1
    face_roughness_paper: NDArray[np.float64]  # (G,) per centroid-mesh face, 0..0.943
    fov: FieldOfView                      # scanned field of view (sensor frame)
    plane: VirtualPlane                   # §5-6
    modes: list[ModeResult]               # §7, in the robot's order of preference
    recommended_mode: str | None
    sensor: SensorModel | None = None     # the sensor model used: named (sre.sensors) or estimated from the returns
    grid: dict[str, Any] | None = None    # layer grid metadata (sre.layers)
    layers: dict[str, NDArray[Any]] = field(default_factory=dict)
    layer_terms: dict[str, NDArray[Any]] = field(default_factory=dict, repr=False)  # LayerResult.terms
    timings_ms: dict[str, float] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def cloud_world(self) -> NDArray[np.float64]:
        """(K, 3) voxel-filtered cloud P_vfc [m], world frame."""
        return self.voxel.points

    @property
    def box_points(self) -> NDArray[np.float64]:
        """(M, 3) voxel-filtered points inside the virtual box (p_O, SPEC §5) [m], heading frame."""
        return self.plane.box_points

    @property
    def projected_points(self) -> NDArray[np.float64]:
        """(M, 2) their projection (y, z) on the virtual plane (p_proj) [m], heading frame."""
        return self.plane.projected

    def mode(self, name: str) -> ModeResult:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(f"no mode {name!r}; modes: {[m.name for m in self.modes]}")


def _as_points(points: ArrayLike) -> NDArray[np.float64]:
    if isinstance(points, (str, bytes)):
        raise InvalidInputError("`points` must be an (N, 3) numeric array, got a string", field="points")
    try:
        arr = np.asarray(points)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"`points` must be an (N, 3) numeric array: {exc}", field="points") from exc
    if arr.dtype.kind not in "fiu":
        raise InvalidInputError(f"`points` must be a real numeric array (float or int), got dtype {arr.dtype}",
                                field="points")
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InvalidInputError(f"`points` must have shape (N, 3) or (N, k >= 3), got {arr.shape}", field="points")
    if arr.shape[0] == 0:
        raise EmptyCloudError("`points` is empty", field="points")
    return np.ascontiguousarray(arr[:, :3], dtype=np.float64)


def _field_of_view(sensor_fov: Any) -> FieldOfView | None:
    if sensor_fov is None or isinstance(sensor_fov, FieldOfView):
        return sensor_fov
    if isinstance(sensor_fov, Mapping):
        return FieldOfView.from_mapping(sensor_fov)
    try:
        d = np.asarray(sensor_fov, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("`sensor_fov` must be a mapping or (R, 3) ray directions", field="sensor_fov") from exc
    if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0 or not np.isfinite(d).all():
        raise InvalidInputError(f"`sensor_fov` directions must be a finite (R, 3) array, got {d.shape}",
                                field="sensor_fov")
    return FieldOfView.from_directions(d)


class _InlineExecutor:
    """``submit`` runs the call at once (threads = 1): the same code path without a thread."""

    def __enter__(self) -> "_InlineExecutor":
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def submit(self, fn: Any, *args: Any) -> Future:
        f: Future = Future()
        try:
            f.set_result(fn(*args))
        except BaseException as exc:  # re-raised by .result(), as a thread pool would
            f.set_exception(exc)
        return f


class _Once:
    """A value computed on the first call, by whichever thread calls first; later calls wait for it."""

    def __init__(self, fn: Any) -> None:
        self._fn, self._lock, self._done, self._value = fn, threading.Lock(), False, None

    @property
    def done(self) -> bool:
        return self._done

    def __call__(self) -> Any:
        with self._lock:
            if not self._done:
                self._value, self._done = self._fn(), True
            return self._value


class _Clock:
    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._lock = threading.Lock()  # two threads may add to one stage (the modes)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        yield
        dt = (time.perf_counter() - t0) * 1e3
        with self._lock:
            self.ms[name] = self.ms.get(name, 0.0) + dt

    def snapshot(self) -> dict[str, float]:
        """A copy of the stage times so far (another thread may be adding one)."""
        with self._lock:
            return dict(self.ms)

    def set(self, name: str, ms: float) -> None:
        with self._lock:
            self.ms[name] = ms


def analyze(points: ArrayLike, *, pose: Any = None, sensor_to_base: Any = None, direction: float | None = None,
            robot: RobotProfile | Mapping[str, Any] | list[Any] | None = None,
            params: Params | Mapping[str, Any] | None = None, grid: Mapping[str, Any] | bool | None = None,
            sensor_fov: Mapping[str, Any] | None = None, sensor: str | SensorModel | None = None,
            mode_layers: bool = True) -> Analysis:
    """Run the SRE pipeline (SPEC §0-7, plus gridded layers) on one scan.

    Parameters
    ----------
    points : (N, k >= 3) array_like of float
        x, y, z [m] in the sensor frame (extra columns are ignored). Non-finite rows and
        rows outside ``[r_min, r_max]`` of the sensor origin are dropped and counted.
    pose : pose, optional
        T_world_base: a 4 x 4 matrix or ``{"position", "orientation" (qx, qy, qz, qw) | "rpy"}``
        (see :mod:`sre.transform`). Must carry the IMU's roll and pitch: slopes are
        measured against world z. Default identity.
    sensor_to_base : pose, optional
        T_base_sensor, same forms. Default identity.
    direction : float, optional
        Direction of motion as a world yaw [rad]; default the base's yaw.
    robot : RobotProfile or mapping or list of modes, optional
        Locomotion modes in order of preference; default the paper's humanoid (walk, crawl).
    params : Params or mapping, optional
        Analysis parameters by name (:class:`sre.params.Params`); unknown names raise.
    grid : mapping or bool, optional
        Layer grid ``{"size": [x, y], "resolution": r, "yaw_bins": n}`` (:class:`sre.layers.GridSpec`);
        None = the defaults, False = no layers.
    mode_layers : bool
        False: only the layers that need no mode (``sre.layers.SURFACE_LAYER_NAMES``: elevation,
        slopes, roughness, step, clearance, known), without the modes' feasibility and costs and
        the ``cost`` and ``mode`` layers (what a terrain map fuses: :meth:`sre.TerrainMap.update`
        with ``scan_layers=False``). The modes' ellipse searches and the report are the same.
    sensor_fov : mapping or (R, 3) array_like, optional
        The field of view the sensor scanned, in the sensor frame: its ray directions (every
        ray, hit or not; e.g. ``scenes.SpinningLidar().directions()``), or ``{"elevation_deg":
        (lo, hi), "azimuth_deg": (lo, hi)}`` [deg]; default: the named sensor's, else estimated from the
        returns (SPEC §6).
    sensor : str or SensorModel, optional
        The sensor, by name (``sre.sensors.SENSOR_NAMES``: "vlp16", "hdl64", "os1_128", "kinect_v1", ...)
        or as a model. It sets the range limits, noise figures and field of view (params the caller
        sets win) and the sampling the range-adaptive mesh expects (SPEC §2, :mod:`sre.mesh`).
        Default: its rings and azimuth step are estimated from the returns (``Analysis.sensor``
        and the report's ``sensor`` say what was estimated).

    Returns
    -------
    Analysis

    Raises
    ------
    InvalidInputError
        Malformed points, poses, parameters or robot profile (subclasses say which).
    EmptyCloudError
        No finite point within range.
    """
    clock = _Clock()
    t_start = time.perf_counter()
    with clock.stage("transform"):
        named = get_sensor(sensor) if sensor is not None else None
        p = params_for(named, params)
        rob = RobotProfile.from_any(robot)
        spec = None
        if grid is not False:
            from .layers import GridSpec, check_footprints

            spec = GridSpec.from_mapping(None if grid is True else grid)
            check_footprints(rob, spec)
        pts = _as_points(points)
        T_wb = pose_to_matrix(pose, "pose")
        T_bs = pose_to_matrix(sensor_to_base, "sensor_to_base")
        T_ws = T_wb @ T_bs
        T_wh = heading_frame(T_wb, direction)
        fov_given = _field_of_view(sensor_fov)
        pts_s, pts_w, n_finite = range_filter(pts, p.r_min, p.r_max, T_ws, p.implementation)
        counts = {"raw": int(len(pts)), "finite": n_finite, "in_range": int(len(pts_s))}
        if counts["in_range"] == 0:
            why = "no finite point" if counts["finite"] == 0 else f"no point within [{p.r_min}, {p.r_max}] m"
            raise EmptyCloudError(f"`points` has {why} of {counts['raw']} rows", field="points")
        origin = T_ws[:3, 3].copy()

    def sensor_model() -> SensorModel:
        # The sensor model (named, or estimated from the returns): beside the voxel filter.
        with clock.stage("transform"):
            return resolve_sensor(named, pts_s)

    def sensor_and_rule() -> tuple[SensorModel, Any]:
        # The mesh's edge rule with the table of the voxel points: beside the triangulation, which needs neither.
        model = models.result()
        if p.mesh_rule != "range":
            return model, None
        with clock.stage("transform"):
            return model, edge_rule_for(model, p, T_wb, T_ws).prepare(vox.points, origin)

    def plane_stage() -> tuple[FieldOfView, VirtualPlane]:
        with clock.stage("plane"):
            fov = fov_given if fov_given is not None else (
                FieldOfView.from_returns(pts_s) if named is None else sensing.result()[0].field_of_view(pts_s))
            return fov, virtual_plane(vox.points, T_wh, T_ws, p, fov)

    def mode_stage(mode: Any) -> ModeResult:
        plane = planes.result()[1]
        with clock.stage("ellipse"):
            return place_mode(plane, mode, p)

    def centroid_mesh(centroid: NDArray[np.float64], c_rule: Any) -> Mesh:
        with clock.stage("roughness"):
            c_edge = 2.0 * p.centroid_alpha_m if p.max_face_edge is None else p.max_face_edge
            return view_sphere_mesh(centroid, origin, p.centroid_alpha_m, p.max_incidence_deg, p.implementation, c_rule,
                                    refine=(p.face_area_limit, c_edge, p.refine_rule), threads=p.threads - 1)

    # The virtual plane and the ellipses need only the cloud, the centroid mesh only the face
    # centroids: with threads > 1 they run beside the mesh and the normal averaging (numba and
    # most numpy / scipy work release the GIL), and the layers that need no roughness are
    # rasterised while the centroid mesh is still being built. The worker takes the sensor
    # model (beside the voxel filter), the plane, the centroid mesh, then samples the centroid
    # mesh in the layer cells as soon as the calling thread has staged the support layer (a large
    # sweep: while it stages the rest), then the modes' ellipse searches (each a _Once) that no one
    # has run. The calling thread runs the searches itself while it would otherwise wait for the
    # centroid mesh (a small sweep), then the report's surface part (points, mesh, slope); when the
    # centroid mesh is done first, it takes the roughness, then the searches and the surface part
    # while the worker samples (measured: the 16k sweep 0.95-0.98x paired, the worker had run the
    # searches before the sampling that the last layer step waits for). The centroid mesh's rule,
    # which only its lift needs, is the calling thread's last job while it waits (see c_rule).
    # With threads >= 3 each mesh also triangulates two halves at once (the spare threads).
    # threads 1 and 2 give identical results; >= 3 the same up to which of two equally valid
    # diagonals is taken at exact ties. Each stage's time is its own wall time (the modes' summed).
    staged = None
    with (ThreadPoolExecutor(max_workers=p.threads - 1, thread_name_prefix="sre") if p.threads > 1
          else _InlineExecutor()) as pool:
        models = pool.submit(sensor_model)
        with clock.stage("voxel"):
            vox = voxel_filter(pts_w, p.voxel_size, p.voxel_mode, p.implementation)
        sensing = pool.submit(sensor_and_rule)
        planes = pool.submit(plane_stage)
        with clock.stage("mesh"):
            mesh, geo = view_sphere_mesh_geometry(vox.points, origin, p.alpha_m, p.max_incidence_deg, p.implementation,
                                                  (p.face_area_limit, p.face_edge_limit, p.refine_rule),
                                                  threads=p.threads - 1, edge_rule=lambda: sensing.result()[1])
            normal_raw, area, centroid = geo.normal, geo.area, geo.centroid
            model, edge_rule = sensing.result()
        # The centroid mesh's rule (its centroids' steps and table), needed only once its triangulation is
        # done: the calling thread prepares it after its own stages, while it waits for the centroid mesh
        # (the worker, if it gets there first). Prepared here, before the slope, it held the GIL while the
        # worker set out on the triangulation and sat on the calling thread's path to the layers (2026-12-25,
        # alternated call by call: 30k 0.977 / 0.979x, 16k 0.990 / 0.945x, 260k 0.961x; a null comparison
        # 0.996 / 1.006x).
        c_rule = _Once(lambda: None if edge_rule is None else edge_rule.for_centroids(mesh, origin).prepare(
            centroid, origin))
        c_meshes = pool.submit(centroid_mesh, centroid, c_rule)
        samplers: Future = Future()         # the layers' centroid-mesh sampler, once the support layer is known

        def sample_centroid_mesh() -> Any:
            sampler, c = samplers.result(), c_meshes.result()
            with clock.stage("layers"):
                return sampler(c.vertices, c.faces)

        # The worker samples the centroid mesh in the layer cells when it is done with it, as soon as the
        # calling thread has staged the support layer (unless the calling thread gets there first), and
        # only then takes the searches the calling thread has not run.
        c_samples = _Once(sample_centroid_mesh)
        if spec is not None and p.threads > 1:
            pool.submit(c_samples)
        searches = [_Once(lambda m=m: mode_stage(m)) for m in rob.modes]
        for search in searches:
            pool.submit(search)
        try:
            with clock.stage("slope"):
                normal = smooth_normals(centroid, normal_raw, area, p.normal_radius, p.implementation, p.normal_scale,
                                        geo.edges)
                slope = slope_deg(normal)
            if spec is not None:
                with clock.stage("layers"):
                    from .layers import prepare_layers

                    support = SimpleNamespace(mesh=mesh, face_normal=normal, face_slope_deg=slope, face_area_m2=area,
                                              cloud_world=vox.points)
                    staged = prepare_layers(support, rob, spec, (float(T_wb[0, 3]), float(T_wb[1, 3])),
                                            on_support=samplers.set_result)
        finally:
            if not samplers.done():     # an error on the way: the worker must not wait for a sampler
                samplers.set_exception(RuntimeError("the layers were not staged"))

        def surface_stage() -> dict[str, Any]:
            with clock.stage("report"):
                return surface_report(SimpleNamespace(counts=counts, voxel=vox, mesh=mesh, face_area_m2=area,
                                                      face_slope_deg=slope))

        surface = _Once(surface_stage)
        while_waiting = (*searches, surface)   # the calling thread's work while it would wait for the worker
        for step in (*while_waiting, c_rule):  # for the centroid mesh
            if c_meshes.done():
                break
            step()
        c_mesh = c_meshes.result()
        with clock.stage("roughness"):
            rough, rough_paper = face_roughness(normal, c_mesh.faces, p.implementation)
        if staged is not None and not c_samples.done:
            for step in while_waiting:         # for the centroid mesh's samples
                step()
        fov, plane = planes.result()
        result = Analysis(
            params=p, robot=rob, base_pose=T_wb, sensor_to_base=T_bs, sensor_pose=T_ws, heading=T_wh,
            direction=float(np.arctan2(T_wh[1, 0], T_wh[0, 0])), sensor_origin=origin, counts=counts, voxel=vox,
            mesh=mesh, face_normal_raw=normal_raw, face_normal=normal, face_area_m2=area, face_centroid=centroid,
            face_slope_deg=slope, centroid_mesh=c_mesh,
            centroid_vertex_face=np.arange(len(centroid), dtype=np.int64), face_roughness=rough,
            face_roughness_paper=rough_paper, fov=fov, plane=plane, modes=[], recommended_mode=None, sensor=model)

        def report() -> dict[str, Any]:
            # The modes (the worker runs the searches the calling thread left) and the report need no
            # layer: both come beside the roughness layers (the report on the timings so far; its
            # timings are completed below).
            result.modes = [search() for search in searches]
            result.recommended_mode = next((m.name for m in result.modes if m.feasible), None)
            surface_part = surface()          # timed as "report" where it runs
            result.timings_ms = clock.snapshot()
            with clock.stage("report"):
                return build_report(result, surface_part)

        reports = pool.submit(report)
        if staged is not None:
            with clock.stage("layers"):
                lr = staged.finish(c_mesh.vertices, c_mesh.faces, rough, rough_paper, c_samples(), bool(mode_layers),
                                   p.implementation)
                result.grid, result.layers, result.layer_terms = lr.grid, lr.layers, lr.terms
        clock.set("total", (time.perf_counter() - t_start) * 1e3)
        result.report = reports.result()
    result.timings_ms = clock.ms
    result.report["timings_ms"] = {k: round(v, 3) for k, v in clock.ms.items()}
    return result
