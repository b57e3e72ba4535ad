"""ROS 2 messages from plain dicts (api/rosbag/messages.py): the exports' dicts serialize to what the standard
definitions read, and a wrong field is an error naming its path."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.typesys import Stores, get_typestore  # noqa: E402

from api.rosbag import messages as msgs  # noqa: E402
from planner_adapters.exports import to_grid_map_msg, to_occupancy_grid_msg  # noqa: E402

GRID = {"frame": "odom", "resolution": 0.5, "origin": [-1.0, -0.5], "shape": [2, 3]}
COST = np.array([[0.0, 0.5, 1.0], [np.nan, 0.25, 0.75]], dtype=np.float32)


def test_an_occupancy_grid_dict_reads_back_with_the_standard_definition():
    d = to_occupancy_grid_msg(GRID, COST, frame_id="odom", stamp=3.25)
    raw = msgs.serialize(msgs.from_plain(msgs.OCCUPANCY_GRID, d), msgs.OCCUPANCY_GRID)
    m = get_typestore(Stores.ROS2_HUMBLE).deserialize_cdr(raw, msgs.OCCUPANCY_GRID)
    assert (m.info.width, m.info.height, m.info.resolution) == (3, 2, 0.5)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (3, 250_000_000, "odom")
    assert (m.info.origin.position.x, m.info.origin.position.y) == (-1.0, -0.5)
    # nav2 values 0, 126, 254, 255, 63, 189 through nav2's table 1 + 97 (v - 1) // 251: 0, 49, 100, -1, 24, 73
    assert m.data.tolist() == [0, 49, 100, -1, 24, 73]


def test_a_grid_map_dict_round_trips_through_cdr():
    layers = {"cost": COST, "feasible/walk": np.array([[[1, 0, 1], [0, 0, 1]], [[0, 1, 1], [1, 1, 0]]], np.uint8)}
    d = to_grid_map_msg(GRID, layers, ["cost", "feasible/walk"], numpy_data=True, stamp=1.0)
    raw = msgs.serialize(msgs.from_plain(msgs.GRID_MAP, d), msgs.GRID_MAP)
    back = msgs.to_plain(msgs.deserialize(raw, msgs.GRID_MAP))
    assert back["layers"] == ["cost", "feasible/walk/0", "feasible/walk/1"] and back["basic_layers"] == []
    assert back["info"]["length_x"] == 1.5 and back["info"]["pose"]["position"] == {"x": -0.25, "y": 0.0, "z": 0.0}
    assert np.array_equal(back["data"][0]["data"], COST[::-1, ::-1].ravel(), equal_nan=True)
    assert back["data"][2]["data"].tolist() == [0.0, 1.0, 1.0, 1.0, 1.0, 0.0]     # bin 1, from the +x +y corner
    assert [x["label"] for x in back["data"][0]["layout"]["dim"]] == ["column_index", "row_index"]


def test_grid_map_definition_is_registered_from_its_msg_text():
    fields = dict(msgs.typestore().fielddefs[msgs.GRID_MAP][1])
    assert list(fields) == ["header", "info", "layers", "basic_layers", "data", "outer_start_index",
                            "inner_start_index"]
    info = [n for n, _ in msgs.typestore().fielddefs["grid_map_msgs/msg/GridMapInfo"][1]]
    assert info == ["resolution", "length_x", "length_y", "pose"]


def test_a_wrong_field_is_named_with_its_path():
    d = to_occupancy_grid_msg(GRID, COST)
    del d["info"]["origin"]["position"]["z"]
    with pytest.raises(ValueError, match=r"info\.origin\.position: missing field\(s\) z"):
        msgs.from_plain(msgs.OCCUPANCY_GRID, d)
    d = to_occupancy_grid_msg(GRID, COST)
    d["info"]["widht"] = 3
    with pytest.raises(ValueError, match=r"^info: unknown field\(s\) widht"):
        msgs.from_plain(msgs.OCCUPANCY_GRID, d)
    with pytest.raises(ValueError, match=r"pose\.covariance: expected 36 values, got 3"):
        msgs.from_plain("geometry_msgs/msg/PoseWithCovariance", {
            "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
            "covariance": [0.0, 0.0, 0.0]}, "pose")
    with pytest.raises(ValueError, match="unknown message type"):
        msgs.from_plain("nav_msgs/msg/Nope", {})
    with pytest.raises(ValueError, match="expected an integer"):
        msgs.from_plain("builtin_interfaces/msg/Time", {"sec": 1.5, "nanosec": 0})
