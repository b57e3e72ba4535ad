"""Terrain maps through a real server: the contract, byte identity with sre.TerrainMap, errors, owners,
TTL, persistence across a restart, and two clients driving two maps at once."""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import msgpack
import numpy as np
import pytest

import sre
from api import codec
from api.client import Client
from api.errors import (InvalidRequestError, MapExistsError, MapNotFoundError, PayloadTooLargeError, StaleScanError,
                        TooManyMapsError)
from sre.mapping import TerrainMap, map_layer_names
from tests.courses import corridor, drive, straight_poses

from ._server import running_server
from .conftest import TOKEN

GRID = {"size": [8.0, 8.0], "resolution": 0.2, "yaw_bins": 4}


@pytest.fixture(scope="module")
def course():
    return drive(corridor(), straight_poses(0.0, 1.5, 0.5))


@pytest.fixture(scope="module")
def map_server():
    with running_server(workers=2, queue_size=4, request_timeout_s=60, max_maps=4) as s:
        yield s


def _feed(client, map_id, course, **kw):
    out = None
    for points, u in course.updates():
        out = client.add_scan(map_id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp=u["stamp"],
                              **kw)
    return out


def _library(course, grid=GRID):
    m = TerrainMap.from_spec(grid)
    for points, u in course.updates():
        m.update(points, **u)
    return m


def test_a_map_through_the_service_equals_the_library(map_server, course):
    lib = _library(course)
    with Client(map_server.url, timeout=60.0) as c:
        made = c.create_map(grid=GRID)
        assert made.scans == 0 and made.stamp is None and made.layers == {} and made.known_cells == 0
        assert made.layer_names == map_layer_names() and made.grid["shape"] == [40, 40]
        after = _feed(c, made.id, course, layers=["cost", "observed_count"])
        assert list(after.layers) == ["cost", "observed_count"] and after.scans == 4
        assert after.recommended_mode in ("walk", "crawl", None) and set(after.timings_ms) >= {
            "queue", "decode", "analysis", "observe", "fuse", "layers", "encode"}
        got = c.get_map(made.id)
        some = c.get_map(made.id, layers=["elevation", "last_seen"])
        c.delete_map(made.id)
    assert list(got.layers) == map_layer_names()
    for name, arr in lib.layers.items():
        assert got.layers[name].dtype == arr.dtype and got.layers[name].tobytes() == arr.tobytes(), name
    assert got.grid == lib.grid and got.stamp == pytest.approx(lib.stamp) and got.known_cells == after.known_cells
    assert list(some.layers) == ["elevation", "last_seen"]


def test_a_map_with_a_named_sensor_equals_the_library(map_server, course):
    lib = TerrainMap.from_spec(GRID, sensor="hdl32")
    points, u = next(course.updates())
    lib.update(points, **u)
    with Client(map_server.url, timeout=60.0) as c:
        m = c.create_map(grid=GRID, sensor="HDL32")                # names are normalised: hdl32
        c.add_scan(m.id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp=u["stamp"])
        got = c.get_map(m.id, layers=["elevation", "cost"])
        with pytest.raises(InvalidRequestError) as bad:
            c.create_map(sensor="lidar")
        c.delete_map(m.id)
    assert bad.value.field == "sensor"
    assert all(got.layers[n].tobytes() == lib.layers[n].tobytes() for n in got.layers)


def test_json_and_msgpack_answers_agree(map_server, course):
    points, u = next(course.updates())
    with Client(map_server.url, media_type=codec.JSON) as cj, Client(map_server.url) as cm:
        a, b = cj.create_map(grid=GRID), cm.create_map(grid=GRID)
        for c, m in ((cj, a), (cm, b)):
            c.add_scan(m.id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp={"sec": 3,
                                                                                                "nanosec": 0})
        ja, mb = cj.get_map(a.id, layers=["cost", "feasible/walk"]), cm.get_map(b.id, layers=["cost", "feasible/walk"])
        cj.delete_map(a.id)
        cm.delete_map(b.id)
    assert ja.stamp == mb.stamp == 3.0
    assert all(ja.layers[n].tobytes() == mb.layers[n].tobytes() for n in ja.layers)


def test_two_clients_drive_two_maps_at_once(map_server, course):
    other = drive(corridor(), straight_poses(0.0, -1.5, 0.5, yaw=np.pi), seed=50)
    libs = [_library(course), _library(other)]

    def run(c_course):
        with Client(map_server.url, timeout=60.0) as c:
            m = c.create_map(grid=GRID)
            _feed(c, m.id, c_course)
            res = c.get_map(m.id)
            c.delete_map(m.id)
            return res

    with ThreadPoolExecutor(2) as ex:
        results = list(ex.map(run, [course, other]))
    for res, lib in zip(results, libs):
        assert all(res.layers[n].tobytes() == lib.layers[n].tobytes() for n in lib.layers)


def test_map_errors(map_server, course):
    points, u = next(course.updates())
    with Client(map_server.url) as c:
        m = c.create_map(grid=GRID, map_id="my-map_1")
        assert m.id == "my-map_1"
        with pytest.raises(MapExistsError):
            c.create_map(map_id="my-map_1")
        with pytest.raises(InvalidRequestError) as bad_id:
            c.create_map(map_id="../../etc")
        assert bad_id.value.field == "x-sre-map-id"
        c.add_scan(m.id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp=5.0)
        with pytest.raises(StaleScanError) as stale:
            c.add_scan(m.id, points, pose=u["pose"], stamp=4.0)
        assert stale.value.status == 409 and stale.value.field == "stamp"
        assert c.get_map(m.id).scans == 1                        # unchanged
        with pytest.raises(MapNotFoundError):
            c.add_scan("nope", points, stamp=6.0)
        with pytest.raises(InvalidRequestError, match="fixed when the map is created") as fixed:
            c._post(f"maps/{m.id}/scans", {"points": codec.encode_array(points, binary=True), "stamp": 6.0,
                                           "grid": GRID})
        assert fixed.value.field == "grid"
        with pytest.raises(InvalidRequestError) as missing:
            c._post(f"maps/{m.id}/scans", {"points": codec.encode_array(points, binary=True)})
        assert missing.value.field == "stamp"
        with pytest.raises(InvalidRequestError, match="frame"):
            c._post(f"maps/{m.id}/scans", {"points": codec.encode_array(points, binary=True), "stamp": 6.0,
                                           "frame_id": "map"})
        with pytest.raises(InvalidRequestError, match="unknown layer"):
            c.get_map(m.id, layers=["cost", "nope"])
        with pytest.raises(InvalidRequestError) as grid_err:
            c.create_map(grid={"resolution": -1})
        assert grid_err.value.field == "grid.resolution"
        with pytest.raises(InvalidRequestError) as robot_err:
            c.create_map(robot=[{"name": "w", "size": [0.4, -1, 1]}])
        assert robot_err.value.field.startswith("robot")
        with pytest.raises(InvalidRequestError, match="0.001 to 1000 m") as fuzzed:   # a fuzzed body: once a 500
            c.create_map(robot=[{"name": "x", "size": [8.3e-20, 6.27e16, 6.18e16]}], sensor="hdl32")
        assert fuzzed.value.status == 422 and fuzzed.value.field == "robot.modes.extents"
        with pytest.raises(InvalidRequestError, match="footprint reaches") as huge:
            c.create_map(robot=[{"name": "x", "size": [0.5, 627.0, 618.0]}], sensor="hdl32")
        assert huge.value.status == 422 and huge.value.field == "robot.modes"
        made = [c.create_map(grid=GRID) for _ in range(3)]        # max_maps = 4
        with pytest.raises(TooManyMapsError) as full:
            c.create_map(grid=GRID)
        assert full.value.status == 409
        for x in made + [m]:
            c.delete_map(x.id)
        with pytest.raises(MapNotFoundError):
            c.delete_map(m.id)
    with httpx.Client(base_url=map_server.url) as h:
        r = h.post("/v1/maps", content=b"\x93\x01", headers={"Content-Type": codec.MSGPACK})
        assert r.status_code in (400, 422) and "error" in msgpack.unpackb(r.content)
        r = h.post("/v1/maps", content=b"", headers={"Content-Type": codec.JSON, "Accept": codec.JSON})
        assert r.status_code == 201 and r.json()["scans"] == 0 and r.headers["location"] == f"/v1/maps/{r.json()['id']}"
        assert h.delete(f"/v1/maps/{r.json()['id']}").status_code == 204
        r = h.post("/v1/maps", content=b"x" * (2 << 20), headers={"Content-Type": codec.JSON})
        assert r.status_code == 413


def test_maps_belong_to_their_token():
    with running_server(workers=1, queue_size=2, auth_tokens=f"{TOKEN},other-token") as s:
        with Client(s.url, token=TOKEN) as mine, Client(s.url, token="other-token") as theirs:
            m = mine.create_map(grid=GRID)
            assert mine.get_map(m.id).id == m.id
            for call in (lambda: theirs.get_map(m.id), lambda: theirs.delete_map(m.id),
                         lambda: theirs.add_scan(m.id, np.zeros((3, 3)), stamp=1.0)):
                with pytest.raises(MapNotFoundError):
                    call()
            with httpx.Client(base_url=s.url) as anon:
                assert anon.get(f"/v1/maps/{m.id}").status_code == 401
                listed_mine = mine.list_maps()
                listed_theirs = theirs.list_maps()
            assert [x["id"] for x in listed_mine] == [m.id] and listed_theirs == []
        assert TOKEN not in s.log() and "other-token" not in s.log()


def test_idle_maps_expire():
    with running_server(workers=1, queue_size=2, map_ttl_s=1.0) as s:
        with Client(s.url) as c:
            m = c.create_map(grid=GRID)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:           # listing does not touch a map: it stays idle
                time.sleep(0.25)
                if m.id not in [x["id"] for x in c._get("maps")["maps"]]:
                    break
            else:
                pytest.fail("the idle map was not evicted")
            with pytest.raises(MapNotFoundError):
                c.get_map(m.id)
            metrics = httpx.get(f"{s.url}/metrics").text
        assert "sre_maps 0.0" in metrics


def test_maps_survive_a_restart_with_a_map_dir(tmp_path, course):
    lib = _library(course)
    scans = list(course.updates())
    with running_server(workers=1, queue_size=2, map_dir=str(tmp_path)) as s:
        with Client(s.url) as c:
            m = c.create_map(grid=GRID, frame_id="odom")
            for points, u in scans[:2]:
                c.add_scan(m.id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp=u["stamp"])
    assert [p.name for p in tmp_path.iterdir()] == [f"{m.id}.npz"]
    with running_server(workers=1, queue_size=2, map_dir=str(tmp_path)) as s:
        with Client(s.url) as c:
            back = c.get_map(m.id, layers=[])
            assert back.scans == 2 and back.frame_id == "odom"
            for points, u in scans[2:]:
                c.add_scan(m.id, points, pose=u["pose"], sensor_to_base=u["sensor_to_base"], stamp=u["stamp"])
            got = c.get_map(m.id)
        assert "reloaded 1 terrain map" in s.log()
    assert all(got.layers[n].tobytes() == lib.layers[n].tobytes() for n in lib.layers)
    (tmp_path / "junk.npz").write_bytes(b"not a map")
    with running_server(workers=1, queue_size=2, map_dir=str(tmp_path)) as s:
        with Client(s.url) as c:
            assert c.get_map(m.id, layers=[]).scans == 4
        assert "cannot read map file junk.npz" in s.log()


def test_the_openapi_schema_lists_the_map_routes(map_server):
    schema = httpx.get(f"{map_server.url}/openapi.json").json()
    assert {"/v1/maps", "/v1/maps/{map_id}", "/v1/maps/{map_id}/scans"} <= set(schema["paths"])
    comps = schema["components"]["schemas"]
    assert {"MapCreateRequest", "MapScanRequest", "MapAnswer"} <= set(comps)
    assert "stamp" in comps["MapScanRequest"]["required"]
    assert "grid" not in comps["MapScanRequest"]["properties"]
    assert json.dumps(schema).count("map_not_found") >= 1
