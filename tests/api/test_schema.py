"""Request validation and answer building against the contract."""

from __future__ import annotations

import numpy as np
import pytest

from api import codec, maps, schema
from api.errors import InvalidRequestError, PayloadTooLargeError
from api.pointcloud2 import to_pointcloud2

PTS = np.arange(12, dtype="<f4").reshape(4, 3)


def _req(**extra):
    return {"points": codec.encode_array(PTS, binary=True), **extra}


def test_parse_points_and_options():
    req = schema.parse_request(_req(pose={"position": [1, 2, 3], "rpy": [0, 0, 1]}, direction=1, layers=["cost"],
                                    stamp={"sec": 5, "nanosec": 7}, frame_id="map", params={"voxel_size": 0.05},
                                    grid={"size": [4, 4]}, robot={"modes": [{"name": "w", "size": [1, 1, 1]}]}),
                               max_points=10)
    assert req.points.dtype == np.float32 and np.array_equal(req.points, PTS)
    kw = req.analyze_kwargs()
    assert kw["pose"] == {"position": [1, 2, 3], "rpy": [0, 0, 1]} and kw["direction"] == 1.0
    assert kw["params"] == {"voxel_size": 0.05} and kw["grid"] == {"size": [4, 4]}
    assert req.layers == ("cost",) and req.stamp == {"sec": 5, "nanosec": 7} and req.frame_id == "map"


def test_json_points_are_base64():
    req = schema.parse_request({"points": codec.encode_array(PTS, binary=False)}, max_points=10)
    assert np.array_equal(req.points, PTS)


def test_cloud_gives_float64_xyz():
    req = schema.parse_request({"cloud": to_pointcloud2(PTS, intensity=np.ones(4), point_step=24)}, max_points=10)
    assert req.points.dtype == np.float64 and np.array_equal(req.points, PTS.astype(np.float64))


@pytest.mark.parametrize("body, field", [
    ({}, None),
    ({"points": codec.encode_array(PTS, binary=True), "cloud": to_pointcloud2(PTS)}, None),
    (_req(extra=1), "extra"),
    (_req(direction="north"), "direction"),
    (_req(layers="cost"), "layers"),
    (_req(layers=["cost", "cost"]), "layers"),
    (_req(frame_id=3), "frame_id"),
    ({"points": codec.encode_array(np.zeros((4, 2), "<f4"), binary=True)}, "points.shape"),
    ({"points": codec.encode_array(np.zeros((4, 3), "<i4"), binary=True)}, "points.dtype"),
    ({"points": {"dtype": "<f4", "shape": [4, 3], "data": bytes(47)}}, "points.data"),
    ({"points": {"dtype": "<f4", "shape": [4.5, 3], "data": bytes(48)}}, "points.shape.0"),
    ({"points": {"dtype": "<f4", "shape": [4, 3], "data": bytes(48), "x": 1}}, "points.x"),
    ({"cloud": {k: v for k, v in to_pointcloud2(PTS).items() if k != "width"}}, "cloud.width"),
    ({"cloud": {**to_pointcloud2(PTS), "fields": [{"name": "x", "offset": 0, "datatype": 11}]}},
     "cloud.fields.0.datatype"),
    ("not a map", None),
])
def test_schema_violations_are_422(body, field):
    with pytest.raises(InvalidRequestError) as info:
        schema.parse_request(body, max_points=10)
    assert info.value.status == 422 and info.value.field == field


@pytest.mark.parametrize("body", [
    {"points": {"dtype": "<f4", "shape": [11, 3], "data": b""}},           # checked before the data's length
    {"cloud": {**to_pointcloud2(PTS), "height": 11, "width": 1}},
])
def test_too_many_points(body):
    with pytest.raises(PayloadTooLargeError) as info:
        schema.parse_request(body, max_points=10)
    assert info.value.code == "too_many_points"


def test_check_layers():
    available = ["elevation", "cost", "feasible/walk"]
    assert schema.check_layers(None, available) == available
    assert schema.check_layers(("cost", "elevation"), available) == ["cost", "elevation"]
    with pytest.raises(InvalidRequestError, match="'feasible/fly'") as info:
        schema.check_layers(("feasible/fly",), available)
    assert info.value.field == "layers"


def test_build_and_decode_response():
    layers = {"cost": np.full((2, 3), 0.25, np.float32), "known": np.ones((2, 3), np.uint8)}
    report = {"points": {"raw": 4}, "modes": [{"name": "walk", "feasible": True}], "recommended_mode": "walk",
              "timings_ms": {"total": 1.0}}
    for binary in (True, False):
        ans = schema.build_response(version="0.1.0", stamp=1.5, frame_id=None, report=report,
                                    grid={"frame": "world", "shape": [2, 3]}, layers=layers,
                                    timings_ms={"decode": 0.12345, "total": 1.0}, binary=binary)
        assert list(ans) == ["version", "stamp", "frame_id", "stats", "modes", "recommended_mode", "grid", "layers",
                             "timings_ms"]
        assert ans["frame_id"] == "world" and ans["modes"] == report["modes"] and ans["timings_ms"]["decode"] == 0.123
        back = schema.decode_response(ans)
        assert {k: v.tobytes() for k, v in back["layers"].items()} == {k: v.tobytes() for k, v in layers.items()}


def test_openapi_components_describe_the_wire():
    comps = schema.openapi_components()
    req = comps["AnalyzeRequest"]["properties"]
    assert {"points", "cloud", "pose", "sensor_to_base", "direction", "robot", "params", "sensor", "grid", "layers",
            "stamp", "frame_id"} == set(req)
    assert "hdl64" in str(req["sensor"]) and "kinect_v1" in str(req["sensor"])
    assert comps["PointsArray"]["properties"]["data"]["format"] == "byte"
    assert "voxel_size" in str(req["params"])


def test_integral_floats_are_integers_as_in_json_schema():
    req = schema.parse_request({"points": {"dtype": "<f4", "shape": [4.0, 3.0], "data": bytes(48)},
                                "grid": {"yaw_bins": 8.0}, "params": {"threads": 1.0}}, max_points=10)
    assert req.points.shape == (4, 3) and req.grid["yaw_bins"] == 8 and type(req.params["threads"]) is int
    create = maps.parse_create_request({"grid": {"yaw_bins": 8.0}, "params": {"threads": 48.0}})
    assert type(create.grid["yaw_bins"]) is int and type(create.params["threads"]) is int   # fuzz found: a 422


def test_the_published_schema_states_the_servers_simple_rules():
    comps = schema.openapi_components(max_points=1000)
    shape = comps["PointsArray"]["properties"]["shape"]
    assert shape["prefixItems"][0] == {"type": "integer", "minimum": 1, "maximum": 1000,
                                       "description": "N, the number of points"}
    assert shape["prefixItems"][1]["minimum"] == 3 and "N * k * itemsize" in shape["description"]
    assert {"required": ["points"], "properties": {"points": {"type": "object"}}} in comps["AnalyzeRequest"]["oneOf"]
    grid = comps["AnalyzeRequest"]["properties"]["grid"]["anyOf"][0]["properties"]
    assert grid["yaw_bins"] == {"type": "integer", "minimum": 1, "maximum": 360}
    assert grid["resolution"] == {"type": "number", "minimum": 0.01, "maximum": 10.0}
    params = comps["AnalyzeRequest"]["properties"]["params"]["anyOf"][0]["properties"]
    assert params["threads"]["maximum"] == 64 and params["voxel_mode"]["enum"] == ["centroid", "round"]
    assert params["voxel_size"]["exclusiveMinimum"] == 0.0
    assert comps["PointCloud2"]["properties"]["width"]["maximum"] == 1000


@pytest.mark.parametrize("name,expect", [("hdl64", "hdl64"), ("OS1-128", "os1_128"), ("Kinect_v1", "kinect_v1")])
def test_sensor_names_are_normalised_and_passed_to_analyze(name, expect):
    req = schema.parse_request({"points": {"dtype": "<f8", "shape": [1, 3], "data": bytes(24)}, "sensor": name},
                               max_points=10)
    assert req.sensor == expect and req.analyze_kwargs()["sensor"] == expect


@pytest.mark.parametrize("value,match", [("lidar", "unknown sensor 'lidar'; known: vlp16"), (16, "valid string")])
def test_bad_sensor_is_an_invalid_request_naming_the_field(value, match):
    with pytest.raises(InvalidRequestError, match=match) as err:
        schema.parse_request({"points": {"dtype": "<f8", "shape": [1, 3], "data": bytes(24)}, "sensor": value},
                             max_points=10)
    assert err.value.field == "sensor" and err.value.status == 422
