"""The live page's files, its colour scales, map overlays and the offline docs, in process (no browser).

The page in a real browser is tests/service/test_browser.py.
"""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path

import matplotlib
import numpy as np
import pytest

from service.routers import docs as docs_router
from service.routers.viewer import WEB_DIR

from .test_app import InProcess

REPO = Path(__file__).resolve().parents[2]
JSON = {"Accept": "application/json"}
URL = re.compile(r"(?:https?:)?//[A-Za-z0-9.-]+")


@pytest.fixture
def app():
    return InProcess()


def _new_map(app, **headers):
    r = app.post("/v1/maps", json={"grid": {"size": [4.0, 4.0], "resolution": 0.2, "yaw_bins": 4}},
                 headers={**JSON, **headers})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_the_page_and_its_files_are_served_and_load_nothing_from_elsewhere(app):
    page = app.get("/viewer")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert 'src="viewer/viewer.js"' in page.text and 'href="viewer/viewer.css"' in page.text
    for name, kind in (("viewer.js", "text/javascript"), ("viewer.css", "text/css")):
        r = app.get(f"/viewer/{name}")
        assert r.status_code == 200 and r.headers["content-type"].startswith(kind)
    for path in WEB_DIR.iterdir():                   # no absolute URL anywhere: every file comes from this server
        assert not URL.findall(path.read_text(encoding="utf-8")), path.name
    r = app.get("/viewer/../app.py")
    assert r.status_code == 404
    r = app.get("/viewer/secret.txt", headers=JSON)
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"


def test_package_data_ships_every_file_of_the_page():
    globs = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["service"]
    for path in (REPO / "service" / "web").iterdir():
        rel = path.relative_to(REPO / "service").as_posix()
        assert any(fnmatch.fnmatch(rel, g) for g in globs), rel


def test_scales_are_the_colour_maps_units_and_ranges_of_the_png_figures(app):
    r = app.get("/viewer/scales.json?layers=cost,elevation,mode,feasible/walk,observed_count")
    assert r.status_code == 200
    s = r.json()
    assert s["unknown_rgb"] == [153, 153, 153] and s["over_rgb"] == [255, 255, 255]
    assert s["layers"]["cost"] == {"cmap": "RdYlGn_r", "unit": "0..1 (1 lethal)", "range": [0.0, 1.0],
                                   "categorical": False}
    assert s["layers"]["elevation"]["range"] is None and s["layers"]["elevation"]["unit"] == "m"
    assert s["layers"]["mode"]["categorical"] and s["layers"]["feasible/walk"]["range"] == [0.0, 1.0]
    assert s["layers"]["observed_count"]["unit"] == "scans"
    for name, table in s["colormaps"].items():
        cm = matplotlib.colormaps[name]
        assert np.array_equal(np.array(table), cm(np.arange(cm.N), bytes=True)[:, :3]), name
    assert len(s["colormaps"]["RdYlGn_r"]) == 256 and len(s["colormaps"]["tab10"]) == 10
    assert s["colormaps"]["RdYlGn_r"][0] == [0, 104, 55] and s["colormaps"]["RdYlGn_r"][-1] == [165, 0, 38]
    r = app.get("/viewer/scales.json?layers=" + ",".join(f"l{k}" for k in range(65)), headers=JSON)
    assert r.status_code == 422 and r.json()["error"]["field"] == "layers"


def test_an_overlay_is_put_read_and_checked(app):
    map_id = _new_map(app)
    r = app.get(f"/v1/maps/{map_id}/overlay", headers=JSON)
    assert r.json() == {"id": map_id, "revision": 0, "pose": None, "plan": None, "stamp": None}
    body = {"pose": {"x": 1.0, "y": -0.5, "yaw": 0.25}, "stamp": {"sec": 3, "nanosec": 500000000},
            "plan": {"waypoints": [[1.0, -0.5, 0.25], [2.0, 0.0, 0.0]], "modes": ["walk", "crawl"], "solved": True,
                     "cost": 1.5}}
    r = app.request("PUT", f"/v1/maps/{map_id}/overlay", json=body, headers=JSON)
    assert r.status_code == 200, r.text
    assert r.json() == {"id": map_id, "revision": 1, "pose": body["pose"], "plan": body["plan"], "stamp": 3.5}
    r = app.request("PUT", f"/v1/maps/{map_id}/overlay", json={"pose": {"x": 2, "y": 0, "yaw": 0}}, headers=JSON)
    assert r.json()["revision"] == 2 and r.json()["plan"] is None           # a PUT replaces the whole overlay
    for bad, field in (({"pose": {"x": 1, "y": 2}}, "pose.yaw"), ({"plan": {"waypoints": [[0, 0]]}}, "plan"),
                       ({"plan": {"waypoints": [[0, 0, 0]], "modes": ["a", "b"]}}, "plan"), ({"robot": 1}, "robot"),
                       ({"pose": {"x": "1", "y": 2, "yaw": 0}}, "pose.x")):
        r = app.request("PUT", f"/v1/maps/{map_id}/overlay", json=bad, headers=JSON)
        assert r.status_code == 422 and r.json()["error"]["field"] == field, (bad, r.text)
    r = app.request("PUT", f"/v1/maps/{map_id}/overlay", content=b"{not json",
                    headers={**JSON, "Content-Type": "application/json"})
    assert r.status_code == 400 and r.json()["error"]["code"] == "undecodable"
    assert app.get(f"/v1/maps/{map_id}/overlay", headers=JSON).json()["revision"] == 2    # bad bodies change nothing
    assert app.request("DELETE", f"/v1/maps/{map_id}").status_code == 204
    r = app.get(f"/v1/maps/{map_id}/overlay", headers=JSON)
    assert r.status_code == 404 and r.json()["error"]["code"] == "map_not_found"       # gone with its map


def test_overlays_follow_the_maps_auth_and_owners():
    app = InProcess(auth_tokens=["token-a", "token-b"])
    map_id = _new_map(app, Authorization="Bearer token-a")
    assert app.get(f"/v1/maps/{map_id}/overlay", headers=JSON).status_code == 401
    r = app.get(f"/v1/maps/{map_id}/overlay", headers={**JSON, "Authorization": "Bearer token-b"})
    assert r.status_code == 404 and r.json()["error"]["code"] == "map_not_found"
    r = app.request("PUT", f"/v1/maps/{map_id}/overlay", json={}, headers={**JSON, "Authorization": "Bearer token-b"})
    assert r.status_code == 404
    r = app.request("PUT", f"/v1/maps/{map_id}/overlay", json={}, headers={**JSON, "Authorization": "Bearer token-a"})
    assert r.status_code == 200 and r.json()["revision"] == 1
    assert app.get("/viewer").status_code == 200 and app.get("/docs").status_code == 200   # pages need no token


def test_docs_are_swagger_ui_from_the_package(app):
    r = app.get("/docs")
    assert r.status_code == 200
    assets = re.findall(r"(?:src|href)=['\"]([^'\"]+)['\"]", r.text) + re.findall(r"url: '([^']+)'", r.text)
    assert "/docs/assets/swagger-ui-bundle.js" in assets and "/docs/assets/swagger-ui.css" in assets
    assert not [u for u in URL.findall(r.text)], "the docs page names another host"
    assert '"validatorUrl": null' in r.text
    for name in docs_router.ASSET_TYPES:
        a = app.get(f"/docs/assets/{name}")
        assert a.status_code == 200 and a.headers["content-type"].startswith(docs_router.ASSET_TYPES[name]), name
    assert app.get("/docs/assets/../../etc/passwd").status_code == 404
    assert app.get("/redoc").status_code == 404
    paths = app.get("/openapi.json").json()["paths"]
    assert set(paths["/v1/maps/{map_id}/overlay"]) == {"get", "put"} and "/viewer" not in paths


def test_without_the_viewer_extra_docs_list_the_operations(app, monkeypatch):
    monkeypatch.setattr(docs_router, "offline_assets", lambda: None)
    r = app.get("/docs")
    assert r.status_code == 200 and "pip install 'sre[viewer]'" in r.text and 'fetch("openapi.json")' in r.text
    assert app.get("/docs/assets/swagger-ui.css").status_code == 404
