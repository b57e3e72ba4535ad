"""Exports to nav2 / OccupancyGrid / grid_map, checked against hand-computed values and the
conventions of those packages (nav2's publisher table; grid_map's index (0, 0) at +x, +y)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planner_adapters import (NAV2_TO_OCCUPANCY, from_grid_map_msg, nav2_to_cost, to_grid_map_msg,
                              to_nav2_costmap, to_occupancy_grid, to_occupancy_grid_msg)
from sre.errors import InvalidInputError

GRID = {"frame": "odom", "resolution": 0.5, "origin": [-1.0, 2.0], "shape": [3, 4], "yaw_bins": 4}


# --------------------------------------------------------------------------- nav2

def test_nav2_values_of_known_costs():
    cost = np.array([[0.0, 1 / 252, 0.5, 0.999, 1.0 - 1e-7, 1.0, 2.0, np.inf, np.nan]])
    assert to_nav2_costmap(cost).tolist() == [[0, 1, 126, 252, 252, 254, 254, 254, 255]]


def test_nav2_unknown_is_never_free():
    cost = np.zeros((2, 2))
    known = np.array([[1, 0], [0, 1]], dtype=np.uint8)
    assert to_nav2_costmap(cost, known).tolist() == [[0, 255], [255, 0]]
    assert to_occupancy_grid(cost, known).tolist() == [[0, -1], [-1, 0]]


def test_nav2_round_trip():
    v = np.array([*range(0, 253), 254, 255], dtype=np.uint8).reshape(1, -1)
    assert np.array_equal(to_nav2_costmap(nav2_to_cost(v)), v)
    assert to_nav2_costmap(nav2_to_cost(np.array([[253]], dtype=np.uint8))).tolist() == [[254]]
    c = np.arange(253).reshape(1, -1) / 252.0                          # costs on the nav2 lattice
    assert np.allclose(nav2_to_cost(to_nav2_costmap(c)), c, atol=1e-6)


@pytest.mark.parametrize("bad,match", [(np.zeros(3), "2-D"), (np.zeros((2, 2), dtype=np.uint8), "float"),
                                       (np.full((1, 1), -0.1), ">= 0")])
def test_nav2_rejects_bad_cost(bad, match):
    with pytest.raises(InvalidInputError, match=match):
        to_nav2_costmap(bad)
    with pytest.raises(InvalidInputError, match="shape"):
        to_nav2_costmap(np.zeros((2, 2)), known=np.ones((3, 3)))


# --------------------------------------------------------------------------- OccupancyGrid

def test_occupancy_table_is_nav2_publishers():
    # Hand-computed from nav2's publisher: 1 + (97 * (v - 1)) / 251 in integer arithmetic.
    hand = {0: 0, 1: 1, 2: 1, 4: 2, 127: 49, 128: 50, 200: 77, 251: 97, 252: 98, 253: 99, 254: 100, 255: -1}
    got = to_occupancy_grid(np.array(list(hand), dtype=np.uint8))
    assert got.dtype == np.int8 and got.tolist() == list(hand.values())
    mid = NAV2_TO_OCCUPANCY[1:253].astype(int)
    assert mid.min() == 1 and mid.max() == 98 and np.all(np.diff(mid) >= 0)


def test_occupancy_of_cost_goes_through_nav2():
    cost = np.array([[0.0, 0.5, 1.0, np.nan]])
    assert to_occupancy_grid(cost).tolist() == [[0, 49, 100, -1]]      # 0.5 -> 126 -> 1 + 97*125//251 = 49


@pytest.mark.parametrize("bad", [np.array([256]), np.array([-1]), np.array(["a"])])
def test_occupancy_rejects_bad_values(bad):
    with pytest.raises(InvalidInputError):
        to_occupancy_grid(bad)
    with pytest.raises(InvalidInputError, match="known"):
        to_occupancy_grid(np.zeros((1, 1), dtype=np.uint8), known=np.ones((1, 1)))


def test_occupancy_grid_msg_layout():
    cost = np.full((3, 4), np.nan)
    cost[0, 0] = 0.0            # cell (0, 0): min x, min y
    cost[2, 1] = 1.0            # row 2 (top, y), column 1 (x)
    msg = to_occupancy_grid_msg(GRID, cost, stamp=12.25)
    info = msg["info"]
    assert (info["width"], info["height"], info["resolution"]) == (4, 3, 0.5)
    assert info["origin"]["position"] == {"x": -1.0, "y": 2.0, "z": 0.0}
    assert msg["header"] == {"stamp": {"sec": 12, "nanosec": 250_000_000}, "frame_id": "odom"}
    data = msg["data"]
    assert len(data) == 12 and data[0] == 0 and data[2 * 4 + 1] == 100
    assert sum(v == -1 for v in data) == 10
    json.dumps(msg)                                  # plain types only
    with pytest.raises(InvalidInputError, match="shape"):
        to_occupancy_grid_msg(GRID, np.zeros((4, 3)))
    with pytest.raises(InvalidInputError, match="grid"):
        to_occupancy_grid_msg({"resolution": 0.5}, cost)


# --------------------------------------------------------------------------- grid_map

def grid_map_position(msg, i, j):
    """grid_map's getPositionFromIndex for an unrotated map with buffer start (0, 0)."""
    info = msg["info"]
    r = info["resolution"]
    p = info["pose"]["position"]
    return (p["x"] + info["length_x"] / 2 - (i + 0.5) * r, p["y"] + info["length_y"] / 2 - (j + 0.5) * r)


def asymmetric_layers():
    rows, cols = GRID["shape"]
    a = np.arange(rows * cols, dtype=np.float32).reshape(rows, cols)   # value = 4 * row + col
    a[1, 2] = np.nan
    feas = np.zeros((4, rows, cols), dtype=np.uint8)
    feas[1, 0, 3] = 1
    return {"elevation": a, "known": (a == a).astype(np.uint8), "feasible/walk": feas}


def test_grid_map_index_convention_on_asymmetric_layer():
    layers = asymmetric_layers()
    msg = to_grid_map_msg(GRID, layers)
    info = msg["info"]
    assert (info["length_x"], info["length_y"]) == (2.0, 1.5)
    assert info["pose"]["position"] == {"x": 0.0, "y": 2.75, "z": 0.0}          # map centre
    assert msg["layers"] == ["elevation", "known"] and msg["basic_layers"] == ["elevation"]
    assert msg["outer_start_index"] == 0 and msg["inner_start_index"] == 0
    d = msg["data"][0]
    dims = d["layout"]["dim"]
    assert [x["label"] for x in dims] == ["column_index", "row_index"]
    nx, ny = 4, 3                                                   # grid_map size: cells along x, along y
    assert (dims[0]["size"], dims[0]["stride"], dims[1]["size"], dims[1]["stride"]) == (ny, nx * ny, nx, nx)
    values = np.asarray(d["data"])
    assert values[0] == 11.0                                         # index (0, 0): the +x, +y corner cell
    r, (ox, oy) = GRID["resolution"], GRID["origin"]
    for i in range(nx):
        for j in range(ny):
            x, y = grid_map_position(msg, i, j)
            row, col = int((y - oy) // r), int((x - ox) // r)
            expect = layers["elevation"][row, col]
            got = values[i + j * nx]                                  # column-major storage
            assert (np.isnan(got) and np.isnan(expect)) or got == expect, (i, j)


def test_grid_map_round_trip_and_yaw_stacks():
    layers = asymmetric_layers()
    msg = to_grid_map_msg(GRID, layers, ["elevation", "feasible/walk"], basic_layers=[])
    assert msg["layers"] == ["elevation"] + [f"feasible/walk/{k}" for k in range(4)]
    json.dumps(msg)
    grid, back = from_grid_map_msg(msg)
    assert grid == {"frame": "odom", "resolution": 0.5, "origin": [-1.0, 2.0], "shape": [3, 4]}
    np.testing.assert_array_equal(back["elevation"], layers["elevation"])
    for k in range(4):
        np.testing.assert_array_equal(back[f"feasible/walk/{k}"], layers["feasible/walk"][k])


def test_grid_map_import_honours_row_major_and_buffer_start():
    a = asymmetric_layers()["elevation"]
    m = np.ascontiguousarray(a[::-1, ::-1].T)                      # grid_map matrix, (nx, ny)
    base = to_grid_map_msg(GRID, {"elevation": a}, numpy_data=True)
    row_major = dict(base, data=[{"layout": {"dim": [{"label": "row_index", "size": 4, "stride": 12},
                                                     {"label": "column_index", "size": 3, "stride": 3}],
                                             "data_offset": 0}, "data": m.ravel().tolist()}])
    np.testing.assert_array_equal(from_grid_map_msg(row_major)[1]["elevation"], a)
    shifted = np.roll(m, (1, 2), axis=(0, 1))                       # storage of a map whose start index is (1, 2)
    circ = dict(base, outer_start_index=1, inner_start_index=2,
                data=[{"layout": base["data"][0]["layout"], "data": shifted.ravel(order="F").tolist()}])
    np.testing.assert_array_equal(from_grid_map_msg(circ)[1]["elevation"], a)


def test_grid_map_errors():
    layers = asymmetric_layers()
    with pytest.raises(InvalidInputError, match="no layer named"):
        to_grid_map_msg(GRID, layers, ["slope"])
    with pytest.raises(InvalidInputError, match="basic layer"):
        to_grid_map_msg(GRID, layers, ["known"], basic_layers=["elevation"])
    with pytest.raises(InvalidInputError, match="shape"):
        to_grid_map_msg(GRID, {"elevation": np.zeros((4, 3))})
    msg = to_grid_map_msg(GRID, layers)
    rotated = dict(msg, info=dict(msg["info"], pose={"position": msg["info"]["pose"]["position"],
                                                     "orientation": {"x": 0, "y": 0, "z": 0.7071, "w": 0.7071}}))
    with pytest.raises(InvalidInputError, match="axis-aligned"):
        from_grid_map_msg(rotated)
    with pytest.raises(InvalidInputError, match="values for a"):
        from_grid_map_msg(dict(msg, data=[dict(msg["data"][0], data=[0.0] * 5), msg["data"][1]]))
    with pytest.raises(InvalidInputError, match="not a grid_map"):
        from_grid_map_msg({"layers": []})
