"""``sre replay IN_BAG OUT_BAG``: a recorded ROS 2 bag through a terrain map, into a bag RViz and Foxglove show.

Registered with ``sre`` as a plug-in (:data:`SRE_COMMAND`, entry point ``replay`` of group
``sre.commands``); :func:`replay` is the same from Python.

For each ``sensor_msgs/PointCloud2`` of the cloud topic (every ``--every``-th), at the
cloud's header stamp:

1. ``sensor_to_base`` = ``T_base_sensor`` (base frame <- the cloud's ``header.frame_id``) and
   ``pose`` = ``T_odom_base`` are looked up in the bag's TF tree (``/tf``, ``/tf_static``, or
   a pose topic for odom -> base), interpolated (:mod:`api.rosbag.tf`). A frame that no
   transform names stops the replay before anything is written, with the frame named; a
   cloud whose stamp lies outside the transforms' samples is skipped and counted.
2. The scan is fused into the map (:class:`sre.TerrainMap`, in process; or
   ``POST /v1/maps/{id}/scans`` on a running server with ``--server``, which then also gets
   the robot's pose and the plan as the map's overlay for ``/viewer``).
3. Written to OUT_BAG at the cloud's log time, stamped with its header stamp, in the odom
   frame: ``<prefix>/occupancy`` ``nav_msgs/OccupancyGrid`` of ``cost`` (nav2 values through
   nav2's table, :mod:`planner_adapters.exports`), ``<prefix>/grid_map``
   ``grid_map_msgs/GridMap`` of every layer (yaw stacks one layer per bin,
   ``feasible/walk/0`` ...), and with ``--goal`` ``<prefix>/plan`` ``nav_msgs/Path`` from the
   robot's pose (after the last scan, and every ``--plan-every`` scans). The map topics are
   offered reliable and transient-local (RViz's Map display asks for that). ``/tf`` and
   ``/tf_static`` are copied, so a viewer can place the frames.

Exit status: 0 done; 1 OUT_BAG exists or cannot be written; 2 bad arguments, an unreadable
bag, a missing topic or frame, input the analysis rejects, or a server error; 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Mapping, Sequence, TextIO

import numpy as np

__all__ = ["ReplayOptions", "ReplaySummary", "replay", "main", "build_parser", "SRE_COMMAND", "EXTRA_HINT"]

EXIT_OK, EXIT_OUTPUT, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXTRA_HINT = "sre replay needs the `ros` extra: pip install 'sre[ros]' (the rosbags package)"


@dataclass(frozen=True)
class ReplayOptions:
    """What :func:`replay` does (the command's flags; see ``sre replay --help``)."""

    cloud_topic: str | None = None           # default: the bag's only PointCloud2 topic
    pose_topic: str | None = None            # Odometry / PoseStamped / PoseWithCovarianceStamped for odom -> base
    base_frame: str = "base_link"
    odom_frame: str = "odom"
    every: int = 1                           # fuse every N-th cloud
    grid: Mapping[str, Any] | None = None    # {size, resolution, yaw_bins, ...}; default 20 m x 20 m at 0.1 m, 16 bins
    robot: Any = None
    params: Mapping[str, Any] | None = None
    sensor_fov: Any = None
    goal: tuple[float, float, float] | None = None     # x, y, yaw [m, m, rad] in the odom frame
    planner: str = "astar"
    plan_every: int = 0                      # also plan after every N-th fused scan (0: after the last only)
    storage: str | None = None               # 'sqlite3' | 'mcap'; default the input's
    prefix: str = "/sre"
    grid_map_layers: Sequence[str] | None = None   # layers of the GridMap (default every layer)
    tf_tolerance_s: float = 0.0
    server: str | None = None
    token: str | None = None
    delete_map: bool = False


@dataclass
class ReplaySummary:
    """What a replay did."""

    in_bag: str
    out_bag: str
    storage: str
    cloud_topic: str
    clouds: int = 0                          # clouds on the topic
    fused: int = 0
    skipped: dict[str, int] = field(default_factory=dict)      # reason -> clouds
    stamps: list[float] = field(default_factory=list)          # header stamps of the fused scans [s]
    poses: list[np.ndarray] = field(default_factory=list)      # T_odom_base of each fused scan
    sensor_to_base: list[np.ndarray] = field(default_factory=list)
    scan_ms: list[float] = field(default_factory=list)         # wall time of each update [ms]
    grid: dict[str, Any] | None = None
    known_cells: int = 0
    observed_cells: int = 0
    cells: int = 0
    plan: Any = None                         # the last planner_adapters.Plan
    plan_error: str | None = None
    counts: dict[str, int] = field(default_factory=dict)       # output topic -> messages
    map_id: str | None = None
    wall_s: float = 0.0

    def lines(self) -> list[str]:
        """The summary printed at the end."""
        skipped = ", ".join(f"{n} {why}" for why, n in self.skipped.items()) or "none"
        out = [f"sre replay: {self.fused} of {self.clouds} clouds on {self.cloud_topic} fused; skipped: {skipped}"]
        if self.scan_ms:
            out.append(f"  time per scan: median {statistics.median(self.scan_ms):.0f} ms, max {max(self.scan_ms):.0f}"
                       f" ms; {self.wall_s:.1f} s in all")
        if self.cells:
            out.append(f"  coverage: {self.known_cells:,d} of {self.cells:,d} cells known "
                       f"({100.0 * self.known_cells / self.cells:.1f} %), {self.observed_cells:,d} seen by a scan "
                       f"({100.0 * self.observed_cells / self.cells:.1f} %)")
        if self.plan is not None:
            p = self.plan
            out.append(f"  plan ({p.planner}): {p.status}" + (f", {len(p.waypoints)} waypoints, cost {p.cost:.2f}, "
                                                              f"modes {'/'.join(dict.fromkeys(p.modes))}"
                                                              if p.solved else ""))
        elif self.plan_error:
            out.append(f"  plan: not made: {self.plan_error}")
        topics = ", ".join(f"{t} {n}" for t, n in self.counts.items())
        out.append(f"  wrote {self.out_bag} ({self.storage}): {topics}")
        if self.map_id is not None:
            out.append(f"  server map {self.map_id}")
        return out


class _Progress:
    """A one-line progress bar on a terminal (nothing otherwise)."""

    def __init__(self, total: int, stream: TextIO | None) -> None:
        self.total = max(total, 1)
        self.stream = stream if stream is not None and stream.isatty() else None

    def show(self, done: int, fused: int, last_ms: float | None) -> None:
        if self.stream is None:
            return
        width = 30
        filled = int(width * done / self.total)
        ms = f", {last_ms:.0f} ms/scan" if last_ms is not None else ""
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} clouds, {fused} fused{ms}  ")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()


class _LocalMap:
    """The map in this process."""

    def __init__(self, opts: ReplayOptions) -> None:
        from sre.mapping import TerrainMap

        self.map = TerrainMap.from_spec(opts.grid, opts.robot, opts.params, frame=opts.odom_frame)
        self.sensor_fov = opts.sensor_fov
        self.id: str | None = None

    def add(self, cloud: Any, pose: np.ndarray, sensor_to_base: np.ndarray, stamp_ns: int) -> tuple[Any, float]:
        from api.pointcloud2 import xyz_of

        from .messages import seconds_of, stamp_of

        t0 = time.perf_counter()
        # seconds as the server reads {sec, nanosec} (api.maps.stamp_seconds), so both give the same bytes
        self.map.update(xyz_of(cloud), pose=pose, sensor_to_base=sensor_to_base, stamp=seconds_of(stamp_of(stamp_ns)),
                        sensor_fov=self.sensor_fov)
        return self.map, (time.perf_counter() - t0) * 1e3

    def overlay(self, pose_xyyaw: tuple[float, float, float], plan: Any, stamp_ns: int) -> None:
        pass

    def close(self, delete: bool) -> None:
        pass


class _RemoteMap:
    """A map on a running server (``POST /v1/maps/{id}/scans``)."""

    def __init__(self, opts: ReplayOptions, names: list[str]) -> None:
        from api.client import Client

        self.client = Client(opts.server or "", token=opts.token)
        made = self.client.create_map(grid=opts.grid, robot=opts.robot, params=opts.params, frame_id=opts.odom_frame)
        self.id = made.id
        self.names = names                  # the layers each scan's answer brings back

    def add(self, cloud: Any, pose: np.ndarray, sensor_to_base: np.ndarray, stamp_ns: int) -> tuple[Any, float]:
        from .messages import stamp_of

        t0 = time.perf_counter()
        res = self.client.add_scan(self.id, cloud=cloud, pose=pose, sensor_to_base=sensor_to_base,
                                   stamp=stamp_of(stamp_ns), layers=self.names)
        return res, (time.perf_counter() - t0) * 1e3

    def overlay(self, pose_xyyaw: tuple[float, float, float], plan: Any, stamp_ns: int) -> None:
        from .messages import stamp_of

        self.client.put_overlay(self.id, pose=pose_xyyaw, plan=plan, stamp=stamp_of(stamp_ns))

    def close(self, delete: bool) -> None:
        try:
            if delete:
                self.client.delete_map(self.id)
        finally:
            self.client.close()


def _header(stamp_ns: int, frame: str) -> dict[str, Any]:
    from .messages import stamp_of

    return {"stamp": stamp_of(stamp_ns), "frame_id": frame}


def _yaw_quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


def path_message(plan: Any, stamp_ns: int, frame: str) -> dict[str, Any]:
    """A ``nav_msgs/Path`` dict of a plan's waypoints (z = 0, the plane of the OccupancyGrid); empty if unsolved."""
    header = _header(stamp_ns, frame)
    poses = [{"header": dict(header), "pose": {"position": {"x": float(x), "y": float(y), "z": 0.0},
                                               "orientation": _yaw_quaternion(float(yaw))}}
             for x, y, yaw in np.asarray(plan.waypoints, dtype=np.float64)]
    return {"header": header, "poses": poses}


def map_messages(grid: Mapping[str, Any], layers: Mapping[str, Any], names: Sequence[str], stamp_ns: int,
                 frame: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``nav_msgs/OccupancyGrid`` (of ``cost``, ``known``) and ``grid_map_msgs/GridMap`` (``names``) dicts."""
    from planner_adapters.exports import to_grid_map_msg, to_occupancy_grid_msg

    header = _header(stamp_ns, frame)
    occ = to_occupancy_grid_msg(grid, layers["cost"], layers["known"], frame_id=frame)
    occ["header"] = header
    occ["info"]["map_load_time"] = dict(header["stamp"])
    gm = to_grid_map_msg(grid, layers, list(names), frame_id=frame, numpy_data=True)
    gm["header"] = dict(header)
    return occ, gm


def _check_frames(tree: Any, opts: ReplayOptions, sensor_frame: str, cloud_topic: str) -> None:
    from .tf import FrameNotFoundError, normalize_frame

    known = set(tree.frames)
    roles = [(normalize_frame(opts.odom_frame), "the odom frame (--odom-frame)"),
             (normalize_frame(opts.base_frame), "the base frame (--base-frame)"),
             (sensor_frame, f"the frame_id of the clouds on {cloud_topic}")]
    for frame, role in roles:
        if frame not in known and not (frame == sensor_frame == normalize_frame(opts.base_frame)):
            shown = ", ".join(sorted(known)) or "none: the bag has no /tf, /tf_static or pose topic"
            raise FrameNotFoundError(f"frame {frame!r}, {role}, is not in the bag's TF tree (frames: {shown})",
                                     frame=frame)


def _plan(current: Any, pose: tuple[float, float, float], opts: ReplayOptions) -> Any:
    from planner_adapters import plan

    assert opts.goal is not None
    return plan(current, start=pose, goal=opts.goal, planner=opts.planner)


def replay(in_bag: str | Path, out_bag: str | Path, options: ReplayOptions | None = None, *,
           progress: TextIO | None = None) -> ReplaySummary:
    """Replay ``in_bag`` through a terrain map into the new bag ``out_bag`` (module docstring).

    Raises
    ------
    api.rosbag.bag.BagError
        Unreadable bag, missing or ambiguous topic.
    api.rosbag.tf.TfError
        A frame missing from the TF tree (named), or an inconsistent tree.
    FileExistsError
        ``out_bag`` exists.
    sre.InvalidInputError, api.errors.APIError
        Bad grid, robot or parameters; an error of the server.
    """
    from sre.transform import yaw_of

    from .bag import LATCHED, TF_STATIC_TOPIC, TF_TOPIC, InputBag, OutputBag
    from .messages import GRID_MAP, OCCUPANCY_GRID, PATH, TF_MESSAGE
    from .tf import ExtrapolationError

    opts = options or ReplayOptions()
    if opts.every < 1 or opts.plan_every < 0:
        raise ValueError("`every` must be >= 1 and `plan_every` >= 0")
    t_start = time.perf_counter()
    with InputBag(in_bag) as bag:
        topic = bag.cloud_topic(opts.cloud_topic)
        tree = bag.transforms(pose_topic=opts.pose_topic, base_frame=opts.base_frame,
                              tolerance_s=opts.tf_tolerance_s)
        storage = opts.storage or bag.storage
        summary = ReplaySummary(in_bag=str(in_bag), out_bag=str(out_bag), storage=storage, cloud_topic=topic,
                                clouds=bag.count(topic))
        clouds = bag.clouds(topic)
        first = next(clouds, None)
        if first is None:
            raise ValueError(f"{in_bag}: no message on {topic}")
        _check_frames(tree, opts, first.frame_id, topic)
        names = _grid_map_names(opts)
        if Path(out_bag).exists():
            raise FileExistsError(f"{out_bag} exists; sre replay writes a new bag and overwrites nothing")
        tf_topics = [t for t in (TF_STATIC_TOPIC, TF_TOPIC) if bag.topics.get(t) == TF_MESSAGE]
        tf_queue = list(bag.raw(tf_topics))
        if opts.server:                      # what the outputs, the summary and the planner read
            wanted = set(names) | {"cost", "known", "observed_count"}
            every = _grid_map_names(replace(opts, grid_map_layers=None))
            backend: _LocalMap | _RemoteMap = _RemoteMap(opts, [n for n in every if n in wanted or (
                opts.goal is not None and n.startswith(("feasible/", "cost/")))])
        else:
            backend = _LocalMap(opts)
        summary.map_id = backend.id
        p = opts.prefix.rstrip("/")
        topics = {"occupancy": f"{p}/occupancy", "grid_map": f"{p}/grid_map", "plan": f"{p}/plan"}
        bar = _Progress(summary.clouds, progress)
        try:
            with OutputBag(out_bag, storage) as out:
                for t in tf_topics:
                    out.add_topic(t, TF_MESSAGE, qos=bag.connections(t)[0].ext.offered_qos_profiles)
                out.add_topic(topics["occupancy"], OCCUPANCY_GRID, qos=LATCHED)
                out.add_topic(topics["grid_map"], GRID_MAP, qos=LATCHED)
                if opts.goal is not None:
                    out.add_topic(topics["plan"], PATH, qos=LATCHED)
                k_tf = 0
                current: Any = None
                last_pose = None
                last_ms = None
                for k, cloud in enumerate(_chain(first, clouds)):
                    bar.show(k, summary.fused, last_ms)
                    if k % opts.every:
                        continue
                    t = cloud.stamp_s
                    try:
                        pose = tree.lookup(opts.odom_frame, opts.base_frame, cloud.stamp_ns)
                        mount = tree.lookup(opts.base_frame, cloud.frame_id, cloud.stamp_ns)
                    except ExtrapolationError:
                        summary.skipped["without TF at their stamp"] = \
                            summary.skipped.get("without TF at their stamp", 0) + 1
                        continue
                    if summary.stamps and t < summary.stamps[-1]:
                        summary.skipped["older than the previous scan"] = \
                            summary.skipped.get("older than the previous scan", 0) + 1
                        continue
                    current, last_ms = backend.add(cloud.cloud, pose, mount, cloud.stamp_ns)
                    summary.fused += 1
                    summary.stamps.append(t)
                    summary.poses.append(pose)
                    summary.sensor_to_base.append(mount)
                    summary.scan_ms.append(last_ms)
                    while k_tf < len(tf_queue) and tf_queue[k_tf][1] <= cloud.log_ns:
                        out.write(tf_queue[k_tf][0], tf_queue[k_tf][1], tf_queue[k_tf][2])
                        k_tf += 1
                    occ, gm = map_messages(current.grid, current.layers, names, cloud.stamp_ns, opts.odom_frame)
                    out.write(topics["occupancy"], cloud.log_ns, occ)
                    out.write(topics["grid_map"], cloud.log_ns, gm)
                    last_pose = (float(pose[0, 3]), float(pose[1, 3]), yaw_of(pose))
                    plan_now = opts.goal is not None and opts.plan_every > 0 and summary.fused % opts.plan_every == 0
                    if plan_now:
                        _plan_into(summary, out, topics["plan"], current, last_pose, cloud, opts)
                    backend.overlay(last_pose, summary.plan, cloud.stamp_ns)
                    last_log, last_stamp = cloud.log_ns, cloud.stamp_ns
                bar.show(summary.clouds, summary.fused, last_ms)
                if current is not None and opts.goal is not None and not (
                        opts.plan_every > 0 and summary.fused % opts.plan_every == 0):
                    _plan_into(summary, out, topics["plan"], current, last_pose, SimpleNamespace(
                        log_ns=last_log, stamp_ns=last_stamp), opts)
                    backend.overlay(last_pose, summary.plan, last_stamp)
                for topic_name, log_ns, raw in tf_queue[k_tf:]:
                    out.write(topic_name, log_ns, raw)
                summary.counts = dict(out.counts)
        finally:
            bar.close()
            backend.close(opts.delete_map)
    if current is not None:
        summary.grid = dict(current.grid)
        known = np.asarray(current.layers["known"])
        summary.known_cells = int(known.sum())
        summary.observed_cells = int((np.asarray(current.layers["observed_count"]) > 0).sum())
        summary.cells = int(known.size)
    summary.wall_s = time.perf_counter() - t_start
    return summary


def _grid_map_names(opts: ReplayOptions) -> list[str]:
    """The GridMap's layers: ``grid_map_layers`` checked against the map's, or every layer of the map."""
    from sre.errors import InvalidInputError
    from sre.mapping import map_layer_names
    from sre.robot import RobotProfile

    every = map_layer_names(RobotProfile.from_any(opts.robot))
    if opts.grid_map_layers is None:
        return every
    unknown = [n for n in opts.grid_map_layers if n not in every]
    if unknown or not opts.grid_map_layers:
        raise InvalidInputError(f"--grid-map-layers: unknown layer(s) {', '.join(unknown) or '(none given)'}; "
                                f"the map's layers: {', '.join(every)}", field="grid_map_layers")
    return list(opts.grid_map_layers)


def _chain(first: Any, rest: Any) -> Any:
    yield first
    yield from rest


def _plan_into(summary: ReplaySummary, out: Any, topic: str, current: Any, pose: Any, cloud: Any,
               opts: ReplayOptions) -> None:
    from sre.errors import SREError

    try:
        summary.plan = _plan(current, pose, opts)
        summary.plan_error = None
    except SREError as exc:                   # a goal outside the map, an unknown planner: said, not fatal
        summary.plan, summary.plan_error = None, str(exc)
        return
    out.write(topic, cloud.log_ns, path_message(summary.plan, cloud.stamp_ns, opts.odom_frame))


# ----------------------------------------------------------------------------- command line

_EPILOG = """\
Frames: the pose is T_odom_base (--odom-frame <- --base-frame) and the sensor mount
T_base_sensor (--base-frame <- each cloud's header.frame_id), both from /tf and /tf_static at
the cloud's header stamp, interpolated; --pose-topic takes odom -> base from an Odometry,
PoseStamped or PoseWithCovarianceStamped topic instead of /tf.

Output topics (in the odom frame, stamped with each cloud's header stamp, written at its log
time): <prefix>/occupancy nav_msgs/OccupancyGrid (cost as nav2 values: 0 free .. 98, 100
lethal, -1 unknown), <prefix>/grid_map grid_map_msgs/GridMap (every layer), <prefix>/plan
nav_msgs/Path (with --goal), and /tf, /tf_static copied.

Examples:
  sre replay walk.mcap out_bag --grid size=20 --grid resolution=0.1
  sre replay walk_bag out_bag --cloud-topic /velodyne_points --base-frame base_footprint --goal 8,0
  sre replay walk_bag out_bag --server http://127.0.0.1:8000   # then open /viewer?map=<id>"""


def build_parser() -> argparse.ArgumentParser:
    """The ``sre replay`` flags."""
    p = argparse.ArgumentParser(prog="sre replay", description="Replay a ROS 2 bag (rosbag2, sqlite3 or MCAP) "
                                "through an SRE terrain map into a new bag of OccupancyGrid, GridMap and Path.",
                                epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("in_bag", metavar="IN_BAG", help="rosbag2 folder, or a .mcap / .db3 file")
    p.add_argument("out_bag", metavar="OUT_BAG", help="new rosbag2 folder to write (must not exist)")
    g = p.add_argument_group("topics and frames")
    g.add_argument("--cloud-topic", metavar="TOPIC", help="PointCloud2 topic (default: the bag's only one)")
    g.add_argument("--pose-topic", metavar="TOPIC", help="odom -> base from this Odometry / PoseStamped / "
                   "PoseWithCovarianceStamped topic instead of /tf")
    g.add_argument("--base-frame", default="base_link", metavar="FRAME", help="robot base frame (default base_link)")
    g.add_argument("--odom-frame", default="odom", metavar="FRAME", help="world frame of the map (default odom)")
    g.add_argument("--tf-tolerance", type=float, default=0.0, metavar="S",
                   help="how far beyond the TF samples a stamp may lie (nearest sample held) [s]; default 0")
    g.add_argument("--every", type=int, default=1, metavar="N", help="fuse every N-th cloud (default 1: all)")
    m = p.add_argument_group("map")
    m.add_argument("--grid", action="append", type=_assignment, default=[], metavar="NAME=VALUE",
                   help="map grid: size=X[,Y] [m], resolution [m], yaw_bins, ... (default 20 m, 0.1 m, 16)")
    m.add_argument("--robot", metavar="FILE.json", help="locomotion modes (as for sre analyze); default walk, crawl")
    m.add_argument("--param", action="append", type=_assignment, default=[], metavar="NAME=VALUE",
                   help="analysis / fusion parameter, e.g. range_noise=0.02 (see `sre params`)")
    m.add_argument("--sensor-fov", type=_fov, metavar="LO,HI[,AZ_LO,AZ_HI]",
                   help="the sensor's field of view in its frame [deg]; default from each scan's returns")
    o = p.add_argument_group("planning and output")
    o.add_argument("--goal", type=_goal, metavar="X,Y[,YAW]", help="plan from the robot's pose to this goal "
                   "[m, m, rad] in the odom frame (after the last scan)")
    o.add_argument("--planner", default="astar", help="astar (default) or ompl:<name>, e.g. ompl:RRTstar")
    o.add_argument("--plan-every", type=int, default=0, metavar="N", help="also plan after every N-th fused scan")
    o.add_argument("--storage", choices=("sqlite3", "mcap"), help="output storage (default: the input's)")
    o.add_argument("--prefix", default="/sre", help="output topic prefix (default /sre)")
    o.add_argument("--grid-map-layers", metavar="A,B", type=lambda t: [n for n in t.split(",") if n],
                   help="layers of the GridMap (default every layer; a yaw stack gives one layer per bin)")
    s = p.add_argument_group("server")
    s.add_argument("--server", metavar="URL", help="send the scans to this SRE server instead of computing here")
    s.add_argument("--token", help="bearer token for --server")
    s.add_argument("--delete-map", action="store_true", help="delete the server's map at the end (default: keep "
                   "it, for /viewer)")
    s.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    return p


def _assignment(text: str) -> tuple[str, Any]:
    from sre.cli import parse_assignment

    return parse_assignment(text)


def _fov(text: str) -> Any:
    from sre.cli import parse_fov

    return parse_fov(text)


def _goal(text: str) -> tuple[float, float, float]:
    parts = [v for v in text.replace(" ", ",").split(",") if v]
    try:
        values = [float(v) for v in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"a goal is X,Y or X,Y,YAW [m, m, rad], got {text!r}") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"a goal is X,Y or X,Y,YAW [m, m, rad], got {text!r}")
    return (values[0], values[1], values[2] if len(values) == 3 else 0.0)


def _grid(assignments: Sequence[tuple[str, Any]]) -> dict[str, Any] | None:
    if not assignments:
        return None
    out: dict[str, Any] = {}
    for name, value in assignments:
        if name == "size" and isinstance(value, str):
            value = [float(v) for v in value.split(",")]
        out[name] = value
    return out


def _options(args: argparse.Namespace) -> ReplayOptions:
    robot = None
    if args.robot is not None:
        robot = json.loads(Path(args.robot).read_text(encoding="utf-8"))
    if args.server and args.sensor_fov is not None:
        raise ValueError("--sensor-fov is not part of the server's map scans; drop it or replay in process")
    if args.every < 1 or args.plan_every < 0:
        raise ValueError("--every must be >= 1 and --plan-every >= 0")
    return ReplayOptions(cloud_topic=args.cloud_topic, pose_topic=args.pose_topic, base_frame=args.base_frame,
                         odom_frame=args.odom_frame, every=args.every, grid=_grid(args.grid), robot=robot,
                         params=dict(args.param) or None, sensor_fov=args.sensor_fov, goal=args.goal,
                         planner=args.planner, plan_every=args.plan_every, storage=args.storage, prefix=args.prefix,
                         grid_map_layers=args.grid_map_layers,
                         tf_tolerance_s=args.tf_tolerance, server=args.server, token=args.token,
                         delete_map=args.delete_map)


def _join_goal(argv: Sequence[str]) -> list[str]:
    """``--goal -2,0`` as ``--goal=-2,0`` (argparse takes a leading minus for an option)."""
    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a == "--goal":
            value = next(it, None)
            out.append(a if value is None else f"--goal={value}")
        else:
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sre replay``; returns the exit status (module docstring)."""
    stdout, stderr = sys.stdout, sys.stderr
    try:
        args = build_parser().parse_args(_join_goal(list(sys.argv[1:] if argv is None else argv)))
    except SystemExit as exc:                  # --help, or argparse has printed the usage error
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
    try:
        import rosbags  # noqa: F401
    except ImportError:
        stderr.write(f"sre replay: error: {EXTRA_HINT}\n")
        return EXIT_USAGE
    from api.errors import APIError

    try:
        summary = replay(args.in_bag, args.out_bag, _options(args), progress=stderr)
    except (FileExistsError, PermissionError) as exc:
        stderr.write(f"sre replay: error: {exc}\n")
        return EXIT_OUTPUT
    except (ValueError, APIError, OSError) as exc:  # BagError, TfError, sre's InvalidInputError, bad JSON, ...
        stderr.write(f"sre replay: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        stderr.write("sre replay: interrupted\n")
        return EXIT_INTERRUPTED
    if args.json:
        stdout.write(json.dumps(_summary_json(summary), indent=2) + "\n")
    else:
        stderr.write("\n".join(summary.lines()) + "\n")
        if summary.map_id is not None and args.server and not args.delete_map:
            stderr.write(f"  live page: {args.server.rstrip('/')}/viewer?map={summary.map_id}\n")
    return EXIT_OK


def _summary_json(s: ReplaySummary) -> dict[str, Any]:
    plan = None
    if s.plan is not None:
        plan = {"planner": s.plan.planner, "status": s.plan.status, "solved": bool(s.plan.solved),
                "cost": float(s.plan.cost) if s.plan.solved else None, "waypoints": len(s.plan.waypoints)}
    return {"in_bag": s.in_bag, "out_bag": s.out_bag, "storage": s.storage, "cloud_topic": s.cloud_topic,
            "clouds": s.clouds, "fused": s.fused, "skipped": s.skipped, "scan_ms": [round(v, 3) for v in s.scan_ms],
            "grid": s.grid, "known_cells": s.known_cells, "observed_cells": s.observed_cells, "cells": s.cells,
            "plan": plan, "plan_error": s.plan_error, "counts": s.counts, "map_id": s.map_id,
            "wall_s": round(s.wall_s, 3)}


SRE_COMMAND = SimpleNamespace(help="replay a ROS 2 bag through a terrain map into a bag of maps (sre replay --help)",
                              main=main)
"""``sre replay``, found by ``sre`` through the ``sre.commands`` entry point in pyproject.toml (``sre.cli``)."""
