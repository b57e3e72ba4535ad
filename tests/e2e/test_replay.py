"""``sre replay`` on bags the tests write (ray-cast scans of a corridor drive with TF, sqlite3 and MCAP).

Truth: the same scans fed straight into :class:`sre.TerrainMap` with the course's own poses.
The output bag is read back with ``rosbags`` alone: the standard ROS 2 definitions for
OccupancyGrid, Path and TFMessage, and for GridMap the definition the bag itself carries.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from api.rosbag.messages import seconds_of, stamp_of  # noqa: E402
from api.rosbag.replay import ReplayOptions, main, replay  # noqa: E402
from planner_adapters import plan  # noqa: E402
from planner_adapters.exports import NAV2_TO_OCCUPANCY, from_grid_map_msg, to_nav2_costmap  # noqa: E402
from sre.mapping import TerrainMap  # noqa: E402
from sre.transform import yaw_of  # noqa: E402
from tests.bags import CLOUD_TOPIC, T0_S, write_course_bag  # noqa: E402
from tests.courses import corridor, drive, straight_poses  # noqa: E402
from tests.service._server import running_server  # noqa: E402

GRID = {"size": [8.0, 8.0], "resolution": 0.2, "yaw_bins": 4}
GOAL = (5.5, 0.0, 0.0)           # 2 m ahead of the last pose, down the corridor
STANDARD = get_typestore(Stores.ROS2_HUMBLE)


@pytest.fixture(scope="module")
def course():
    """A 3.5 m drive down a 3 m corridor, a scan every 0.5 m (8 scans, 0.1 s apart)."""
    return drive(corridor(), straight_poses(0.0, 3.5, 0.5))


def _bag_stamp_s(t: float) -> float:
    """A course time as the replay reads it from the bag: header stamp [ns] in seconds."""
    return seconds_of(stamp_of(T0_S * 10**9 + int(round(t * 1e9))))


@pytest.fixture(scope="module")
def truth(course):
    """The library map after each scan, fed what the bag holds (float32 points, epoch stamps): (grid, layers), map."""
    m = TerrainMap.from_spec(GRID, frame="odom")
    steps = []
    for points, u in course.updates():
        m.update(points.astype(np.float32).astype(np.float64), pose=u["pose"], sensor_to_base=u["sensor_to_base"],
                 stamp=_bag_stamp_s(u["stamp"]))
        steps.append((dict(m.grid), {n: a.copy() for n, a in m.layers.items()}))
    return steps, m


@pytest.fixture(scope="module")
def bags(tmp_path_factory, course):
    d = tmp_path_factory.mktemp("bags")
    return {s: write_course_bag(d / f"course_{s}", course, s) for s in ("sqlite3", "mcap")}


def _messages(path):
    """topic -> [(log_ns, raw)] and topic -> connection, read with rosbags' Reader."""
    out, conns = {}, {}
    with Reader(path) as r:
        for c in r.connections:
            conns[c.topic] = c
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, bytes(raw)))
    return out, conns


def _store_from_bag(conn):
    """A type store from the message definition the bag carries (as Foxglove reads a bag)."""
    store = get_typestore(Stores.EMPTY)
    text = conn.msgdef.data
    sep = "=" * 80 + "\n"
    blocks = text.split(sep)
    types = get_types_from_msg(blocks[0], conn.msgtype)
    for block in blocks[1:]:
        head, _, body = block.partition("\n")
        types.update(get_types_from_msg(body, head.removeprefix("MSG: ").strip()))
    store.register(types)
    return store


@pytest.fixture(scope="module")
def replayed(tmp_path_factory, bags):
    """Each course bag replayed in process with a goal: storage -> (summary, output bag)."""
    d = tmp_path_factory.mktemp("replayed")
    return {s: (replay(bags[s], d / s, ReplayOptions(grid=GRID, goal=GOAL)), d / s) for s in bags}


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_replayed_bag_holds_the_maps_of_the_library(replayed, course, truth, storage):
    steps, final = truth
    s, out = replayed[storage]
    assert (s.fused, s.clouds, s.skipped, s.storage) == (8, 8, {}, storage)
    assert all(np.array_equal(p, scan.base_pose) for p, scan in zip(s.poses, course.scans))
    assert (out / "metadata.yaml").is_file() and any(out.glob("*.mcap" if storage == "mcap" else "*.db3"))

    msgs, conns = _messages(out)
    assert {t: c.msgtype for t, c in conns.items()} == {
        "/tf_static": "tf2_msgs/msg/TFMessage", "/tf": "tf2_msgs/msg/TFMessage",
        "/sre/occupancy": "nav_msgs/msg/OccupancyGrid", "/sre/grid_map": "grid_map_msgs/msg/GridMap",
        "/sre/plan": "nav_msgs/msg/Path"}
    assert [len(msgs[t]) for t in ("/sre/occupancy", "/sre/grid_map", "/sre/plan", "/tf", "/tf_static")] == \
        [8, 8, 1, 8, 1]
    stamps_ns = [T0_S * 10**9 + int(round(t * 1e9)) for t in course.stamps]
    assert [t for t, _ in msgs["/sre/occupancy"]] == [ns + 2_000_000 for ns in stamps_ns]   # the clouds' log times
    assert conns["/sre/occupancy"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"

    # OccupancyGrid: the map's cost through nav2's values and nav2's publisher table, row-major, origin = corner.
    for (grid, layers), (_, raw), ns in zip(steps, msgs["/sre/occupancy"], stamps_ns):
        occ = STANDARD.deserialize_cdr(raw, "nav_msgs/msg/OccupancyGrid")
        assert occ.header.frame_id == "odom" and occ.header.stamp.sec * 10**9 + occ.header.stamp.nanosec == ns
        assert (occ.info.height, occ.info.width) == tuple(grid["shape"]) and occ.info.resolution == pytest.approx(0.2)
        assert (occ.info.origin.position.x, occ.info.origin.position.y) == pytest.approx(tuple(grid["origin"]))
        expected = NAV2_TO_OCCUPANCY[to_nav2_costmap(layers["cost"], layers["known"])].ravel()
        assert np.array_equal(occ.data, expected)
    data = occ.data.reshape(grid["shape"])
    cost, known = layers["cost"], layers["known"]
    assert np.all(data[known == 0] == -1) and np.all(data[(cost >= 1) & (known == 1)] == 100)
    free = (known == 1) & (cost < 1)
    assert free.sum() > 50 and np.all((data[free] >= 0) & (data[free] <= 98))
    walls = (known == 1) & (cost >= 1)
    assert walls.sum() > 20

    # GridMap: every layer (yaw stacks one per bin), column-major from the +x +y corner, as the exports write it.
    store = _store_from_bag(conns["/sre/grid_map"])
    for (grid, layers), (_, raw) in zip(steps, msgs["/sre/grid_map"]):
        gm = store.deserialize_cdr(raw, "grid_map_msgs/msg/GridMap")
        names = [n if layers[n].ndim == 2 else f"{n}/{k}" for n in layers for k in range(
            1 if layers[n].ndim == 2 else layers[n].shape[0])]
        assert list(gm.layers) == names and list(gm.basic_layers) == ["elevation"]
        rows, cols = grid["shape"]
        assert (gm.info.length_x, gm.info.length_y) == pytest.approx((cols * 0.2, rows * 0.2))
        assert gm.info.pose.position.x == pytest.approx(grid["origin"][0] + cols * 0.1)
        first = gm.data[0]
        assert [(d.label, d.size, d.stride) for d in first.layout.dim] == [
            ("column_index", rows, rows * cols), ("row_index", cols, cols)]
        cost_data = gm.data[names.index("cost")].data
        assert np.array_equal(cost_data, layers["cost"][::-1, ::-1].ravel(), equal_nan=True)
        walk0 = gm.data[names.index("feasible/walk/0")].data
        assert np.array_equal(walk0, layers["feasible/walk"][0][::-1, ::-1].ravel().astype(np.float32))
    plain = {"header": {"frame_id": gm.header.frame_id},
             "info": {"resolution": gm.info.resolution, "length_x": gm.info.length_x, "length_y": gm.info.length_y,
                      "pose": {"position": {"x": gm.info.pose.position.x, "y": gm.info.pose.position.y},
                               "orientation": {k: getattr(gm.info.pose.orientation, k) for k in "xyzw"}}},
             "layers": list(gm.layers), "data": [{"layout": {"dim": [{"label": d.label} for d in a.layout.dim],
                                                             "data_offset": a.layout.data_offset}, "data": a.data}
                                                  for a in gm.data]}
    back_grid, back = from_grid_map_msg(plain)
    assert back_grid["shape"] == grid["shape"] and back_grid["origin"] == pytest.approx(grid["origin"])
    assert np.array_equal(back["elevation"], layers["elevation"], equal_nan=True)

    # Path: the planner's answer on the final map from the robot's last pose, in the odom frame.
    last = course.scans[-1].base_pose
    want = plan(final, start=(last[0, 3], last[1, 3], yaw_of(last)), goal=GOAL)
    assert want.solved and s.plan.solved and s.plan.cost == pytest.approx(want.cost)
    path = STANDARD.deserialize_cdr(msgs["/sre/plan"][0][1], "nav_msgs/msg/Path")
    assert path.header.frame_id == "odom" and len(path.poses) == len(want.waypoints)
    xy_yaw = np.array([[p.pose.position.x, p.pose.position.y, 2 * math.atan2(p.pose.orientation.z,
                                                                              p.pose.orientation.w)]
                       for p in path.poses])
    assert np.allclose(xy_yaw[:, :2], want.waypoints[:, :2])
    assert np.allclose(np.angle(np.exp(1j * (xy_yaw[:, 2] - want.waypoints[:, 2]))), 0.0, atol=1e-9)

    # TF copied unchanged, so RViz / Foxglove can place odom, base_link and lidar.
    tf_static = STANDARD.deserialize_cdr(msgs["/tf_static"][0][1], "tf2_msgs/msg/TFMessage")
    assert [(t.header.frame_id, t.child_frame_id) for t in tf_static.transforms] == [("base_link", "lidar")]
    assert s.known_cells == int(final.layers["known"].sum()) and s.cells == 1600


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_poses_are_interpolated_between_tf_samples_and_every_n_th_cloud_is_fused(tmp_path, course):
    # odom -> base_link only 50 ms before and after each scan (and never at a scan's stamp).
    times = sorted({round(t + d, 3) for t in course.stamps for d in (-0.05, 0.05)})
    bag = write_course_bag(tmp_path / "in", course, "mcap", tf_times=times)
    terminal = _Terminal()
    s = replay(bag, tmp_path / "out", ReplayOptions(grid=GRID, every=2, goal=(4.5, 0.0, 0.0), plan_every=2,
                                                    grid_map_layers=["cost", "feasible/walk"]), progress=terminal)
    assert s.fused == 4 and s.clouds == 8
    assert s.counts["/sre/plan"] == 2 and s.counts["/sre/grid_map"] == 4          # plans after scans 2 and 4
    msgs, conns = _messages(tmp_path / "out")
    gm = _store_from_bag(conns["/sre/grid_map"]).deserialize_cdr(msgs["/sre/grid_map"][0][1],
                                                                 "grid_map_msgs/msg/GridMap")
    assert list(gm.layers) == ["cost"] + [f"feasible/walk/{k}" for k in range(4)]
    assert "8/8 clouds, 4 fused" in terminal.getvalue() and terminal.getvalue().endswith("\n")
    for pose, scan in zip(s.poses, course.scans[::2]):
        assert np.allclose(pose, scan.base_pose, atol=1e-9)
    assert np.allclose(s.sensor_to_base[0], course.scans[0].sensor_to_base, atol=1e-12)


def test_clouds_before_the_first_transform_are_skipped_and_counted(tmp_path, course):
    bag = write_course_bag(tmp_path / "in", course, "sqlite3", tf_times=[t for t in course.stamps if t > 0.25])
    s = replay(bag, tmp_path / "out", ReplayOptions(grid=GRID))
    assert s.fused == 5 and s.skipped == {"without TF at their stamp": 3}
    assert any("3 without TF at their stamp" in line for line in s.lines())


def test_a_pose_topic_gives_odom_to_base(tmp_path, course):
    bag = write_course_bag(tmp_path / "in", course, "mcap", odometry_topic="/odom", tf_times=course.stamps[:4])
    s = replay(bag, tmp_path / "out", ReplayOptions(grid=GRID, pose_topic="/odom"))
    assert s.fused == 4
    assert all(np.array_equal(p, scan.base_pose) for p, scan in zip(s.poses, course.scans))


@pytest.mark.parametrize("args, frame", [([], "lidar"), (["--base-frame", "base_footprint"], "base_footprint"),
                                         (["--odom-frame", "map"], "map")])
def test_a_missing_tf_frame_is_a_clear_error_naming_it(tmp_path, course, capsys, args, frame):
    bag = write_course_bag(tmp_path / "in", course, "sqlite3", static_tf=bool(args))
    out = tmp_path / "out"
    assert main([str(bag), str(out), *args]) == 2
    err = capsys.readouterr().err
    assert f"frame '{frame}'" in err and "is not in the bag's TF tree" in err and "Traceback" not in err
    assert not out.exists()                                  # nothing written


def test_bad_input_is_a_usage_error(tmp_path, bags, capsys):
    assert main([str(tmp_path / "nope"), str(tmp_path / "out")]) == 2
    assert "no such bag" in capsys.readouterr().err
    assert main([str(bags["mcap"]), str(tmp_path / "out"), "--cloud-topic", "/tf"]) == 2
    assert "is tf2_msgs/msg/TFMessage, not sensor_msgs/msg/PointCloud2" in capsys.readouterr().err
    assert main([str(bags["mcap"]), str(tmp_path / "out"), "--goal", "1,2,3,4"]) == 2
    assert "a goal is X,Y or X,Y,YAW" in capsys.readouterr().err
    assert main([str(bags["mcap"]), str(tmp_path / "out"), "--grid", "resolution=-1"]) == 2
    assert "resolution" in capsys.readouterr().err
    assert main([str(bags["mcap"]), str(tmp_path / "out"), "--grid-map-layers", "cost,cots"]) == 2
    assert "unknown layer(s) cots" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    existing = tmp_path / "exists"
    existing.mkdir()
    assert main([str(bags["mcap"]), str(existing)]) == 1
    assert "exists" in capsys.readouterr().err


def test_sre_replay_is_a_plug_in_command_of_sre(tmp_path, course):
    bag = write_course_bag(tmp_path / "in", course, "mcap", tf_times=course.stamps)
    sre_bin = Path(sys.executable).with_name("sre")
    grid = ["--grid", "size=8", "--grid", "resolution=0.2", "--grid", "yaw_bins=4"]
    done = subprocess.run([str(sre_bin), "replay", str(bag), str(tmp_path / "out"), "--every", "4", *grid,
                           "--goal", "5.5,-0.2", "--json"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["fused"] == 2 and summary["counts"]["/sre/grid_map"] == 2 and summary["cloud_topic"] == CLOUD_TOPIC
    assert summary["grid"]["shape"] == [40, 40] and summary["plan"]["planner"] == "astar"


def test_replay_through_a_server_writes_the_same_bag_and_posts_the_overlay(tmp_path, bags, replayed):
    from api.client import Client

    local, local_out = replayed["mcap"]
    with running_server(workers=1, queue_size=2, request_timeout_s=120) as server:
        s = replay(bags["mcap"], tmp_path / "out", ReplayOptions(grid=GRID, goal=GOAL, server=server.url))
        with Client(server.url, timeout=60.0) as c:
            overlay = c.get_overlay(s.map_id)
            kept = c.get_map(s.map_id, layers=[])
    assert s.fused == local.fused == 8 and kept.scans == 8           # the map stays on the server (no --delete-map)
    mine, _ = _messages(tmp_path / "out")
    theirs, _ = _messages(local_out)
    for topic in ("/sre/occupancy", "/sre/grid_map", "/sre/plan", "/tf", "/tf_static"):
        assert mine[topic] == theirs[topic], topic                   # same bytes, same log times
    last = local.poses[-1]
    assert overlay["revision"] == 9 and overlay["pose"]["x"] == pytest.approx(last[0, 3])
    assert np.allclose(overlay["plan"]["waypoints"], local.plan.waypoints)
    assert overlay["stamp"] == pytest.approx(_bag_stamp_s(0.7))


def test_without_rosbags_the_command_says_which_extra_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rosbags", None)              # `import rosbags` now raises ImportError
    assert main([str(tmp_path / "in"), str(tmp_path / "out")]) == 2
    assert "pip install 'sre[ros]'" in capsys.readouterr().err
