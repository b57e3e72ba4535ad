"""The live map page and the docs in a real browser: Debian's Chromium, headless, driven by Playwright.

Every request the pages make is routed through the test: one to any other host than the
test server is recorded and refused, and the tests assert there were none (a robot has no
internet). Pixels are read from screenshots, so what is checked is what a person sees.

Chromium: ``$SRE_CHROMIUM``, else Debian's ``/usr/lib/chromium/chromium`` or ``chromium`` on
PATH (``scripts/system-deps`` installs it when run as root). Without one, or without the
``playwright`` package, the tests skip, saying so; with ``SRE_REQUIRE_BROWSER=1`` (set by
``.ci/run``) they fail instead.
"""

from __future__ import annotations

import io
import math
import os
import shutil
from pathlib import Path

import matplotlib
import numpy as np
import pytest

from api.client import Client
from tests.courses import corridor, drive, straight_poses

from ._server import running_server

GRID = {"size": [8.0, 8.0], "resolution": 0.2, "yaw_bins": 4}
VIEWPORT = {"width": 1280, "height": 900}
PAGE_TIMEOUT_MS = 30_000


def _chromium() -> str | None:
    for candidate in (os.environ.get("SRE_CHROMIUM"), "/usr/lib/chromium/chromium", shutil.which("chromium"),
                      shutil.which("chromium-browser")):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def _need_browser():
    problem = None
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        problem = "the playwright package is not installed (pip install -e '.[test]')"
    if problem is None and _chromium() is None:
        problem = ("no Chromium found: install Debian's chromium (apt-get install chromium; scripts/system-deps does "
                   "it as root) or set SRE_CHROMIUM to a Chromium binary")
    if problem is not None:
        if os.environ.get("SRE_REQUIRE_BROWSER") == "1":
            pytest.fail(f"browser tests required (SRE_REQUIRE_BROWSER=1) but {problem}")
        pytest.skip(f"browser tests skipped: {problem}")


@pytest.fixture(scope="module")
def browser():
    _need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=_chromium(), headless=True,
                               args=["--no-sandbox", "--force-color-profile=srgb", "--disable-gpu"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def server():
    _need_browser()
    with running_server(workers=1, queue_size=2, executor="thread", request_timeout_s=120) as s:
        yield s


class _Page:
    """A page whose requests to any host but the server are recorded and refused."""

    def __init__(self, browser, base_url: str) -> None:
        self.page = browser.new_page(viewport=VIEWPORT, device_scale_factor=1)
        self.elsewhere: list[str] = []
        self.errors: list[str] = []
        self.page.on("pageerror", lambda exc: self.errors.append(str(exc)))

        def route(r):
            if r.request.url.startswith(base_url + "/"):
                r.continue_()
            else:
                self.elsewhere.append(r.request.url)
                r.abort()

        self.page.route("**/*", route)

    def pixel(self, x: float, y: float) -> tuple[int, int, int]:
        from PIL import Image

        image = Image.open(io.BytesIO(self.page.screenshot())).convert("RGB")
        return image.getpixel((int(math.floor(x)), int(math.floor(y))))


def _colour(cmap: str, value: float) -> tuple[int, int, int]:
    return tuple(int(v) for v in matplotlib.colormaps[cmap](float(value), bytes=True)[:3])


def _far_cell(mask: np.ndarray, grid: dict, keep_out_m: float = 1.0) -> tuple[int, int]:
    """A cell of ``mask`` whose 3 x 3 neighbourhood is all in ``mask``, away from the map centre (the robot marker)."""
    rows, cols = mask.shape
    r = grid["resolution"]
    inner = mask.copy()
    inner[1:-1, 1:-1] &= mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
    inner[[0, -1], :] = False
    inner[:, [0, -1]] = False
    ii, jj = np.nonzero(inner)
    far = np.hypot((ii - rows / 2 + 0.5) * r, (jj - cols / 2 + 0.5) * r) > keep_out_m
    assert far.any(), "no such cell in the map"
    return int(ii[far][0]), int(jj[far][0])


def test_the_live_page_shows_a_map_built_in_the_test_and_follows_new_scans(browser, server):
    course = drive(corridor(), straight_poses(0.0, 2.0, 0.5, y=0.4))   # off the corridor's axis: no mirror symmetry
    with Client(server.url, timeout=120.0) as c:
        made = c.create_map(grid=GRID, frame_id="odom")
        updates = list(course.updates())
        for points, u in updates[:4]:
            c.add_scan(made.id, points, **u)
        m = c.get_map(made.id, layers=["cost", "known"])
        c.put_overlay(made.id, pose=(1.5, 0.4, 0.0))
        p = _Page(browser, server.url)
        p.page.goto(f"{server.url}/viewer?map={made.id}&layer=cost")
        p.page.wait_for_function("window.sreViewer && window.sreViewer.renders > 0", timeout=PAGE_TIMEOUT_MS)
        cost, known = m.layers["cost"], m.layers["known"]
        free = (known == 1) & (cost < 0.5)
        lethal = (known == 1) & (cost >= 1.0)
        unknown = np.isnan(cost)
        cells = {"free": _far_cell(free, m.grid), "lethal": _far_cell(lethal, m.grid),
                 "unknown": _far_cell(unknown, m.grid, keep_out_m=2.0)}
        expected = {"free": _colour("RdYlGn_r", cost[cells["free"]]), "lethal": (165, 0, 38),
                    "unknown": (153, 153, 153)}
        assert expected["free"][1] > 100 > expected["free"][0]          # a green: free ground reads free
        # Where cell (i, j) must be drawn: rows go up the screen from the bottom (y up), columns to the right.
        box = p.page.evaluate("(() => { const c = document.getElementById('layer-canvas');"
                              " const r = c.getBoundingClientRect();"
                              " return {left: r.left, top: r.top, width: c.width}; })()")
        rows, cols = m.grid["shape"]
        k = box["width"] / cols
        assert k == int(k) and k >= 4
        for what, (i, j) in cells.items():
            x, y = box["left"] + (j + 0.5) * k, box["top"] + (rows - 1 - i + 0.5) * k
            assert p.pixel(x, y) == expected[what], (what, i, j)
            at = p.page.evaluate(f"window.sreViewer.cellCenter({i}, {j})")
            assert (at["x"], at["y"]) == pytest.approx((x, y))
        legend = p.page.inner_text("#legend")
        assert "cost [0..1 (1 lethal)]" in legend and "unknown (not seen)" in legend
        info = p.page.inner_text("#info")
        assert "scans\t4" in info.replace("\n", "\t") and "(1.50, 0.400) m" in info

        renders = p.page.evaluate("window.sreViewer.renders")
        points, u = updates[4]
        c.add_scan(made.id, points, **u)                                # the page follows (polling)
        p.page.wait_for_function(f"window.sreViewer.renders > {renders}", timeout=PAGE_TIMEOUT_MS)
        assert p.page.evaluate("window.sreViewer.state.summary.scans") == 5
        assert "scans\t5" in p.page.inner_text("#info").replace("\n", "\t")

        p.page.select_option("#layer", "feasible/walk")                 # a yaw stack, one heading bin
        p.page.wait_for_function("window.sreViewer.state.data && window.sreViewer.state.data.arr.shape.length === 3",
                                 timeout=PAGE_TIMEOUT_MS)
        p.page.select_option("#yaw", "0")
        assert "feasible/walk (heading bin 0) [0/1]" in p.page.inner_text("#legend")
    assert p.elsewhere == [] and p.errors == []
    p.page.close()


def test_docs_render_every_operation_offline(browser, server):
    p = _Page(browser, server.url)
    p.page.goto(f"{server.url}/docs")
    p.page.wait_for_selector(".opblock", timeout=PAGE_TIMEOUT_MS)
    spec = p.page.evaluate("fetch('/openapi.json').then(r => r.json())")
    operations = [(m, path) for path, item in spec["paths"].items() for m in item]
    assert len(operations) >= 10
    assert p.page.locator(".opblock").count() == len(operations)
    shown = p.page.locator(".opblock-summary-path").all_inner_texts()
    assert "/v1/maps/{map_id}/overlay" in [s.replace("\u200b", "") for s in shown]
    assert "SRE traversability service" in p.page.inner_text(".info .title")
    assert p.elsewhere == [] and p.errors == []
    p.page.close()
