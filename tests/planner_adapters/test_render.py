"""PNG rendering: a file with a colour bar, unknown cells grey, metre axes."""

from __future__ import annotations

import numpy as np
import pytest

from planner_adapters.render import UNKNOWN_GREY, render_layer_png, render_layers
from sre.errors import InvalidInputError

GRID = {"frame": "odom", "resolution": 0.1, "origin": [-1.0, -0.5], "shape": [10, 20], "yaw_bins": 4}


def _pixels(path):
    from matplotlib.image import imread
    return imread(path)[..., :3]


def test_png_has_unknown_grey_and_colours(tmp_path):
    layer = np.linspace(0, 1, 200, dtype=np.float32).reshape(10, 20)
    layer[:, :10] = np.nan                                           # left half unknown
    out = render_layer_png(tmp_path / "cost.png", GRID, layer, "cost", path_xy=[[0.1, 0.0], [0.8, 0.3]])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    px = _pixels(out)
    grey = np.all(np.abs(px - np.array(UNKNOWN_GREY)) < 0.01, axis=-1)
    assert grey.sum() > 1000                                          # the unknown half, plus its legend patch
    assert np.any(px[..., 0] - px[..., 1] > 0.3)                     # a red (high cost) cell


def test_png_known_layer_has_no_grey(tmp_path):
    out = render_layer_png(tmp_path / "e.png", GRID, np.zeros((10, 20)), "elevation")
    px = _pixels(out)
    grey = np.all(np.abs(px - np.array(UNKNOWN_GREY)) < 0.01, axis=-1)
    assert grey.sum() < 200                                           # only anti-aliased text, no cells


def test_render_layers_writes_every_layer(tmp_path):
    layers = {"clearance": np.full((10, 20), np.inf, dtype=np.float32), "mode": np.full((10, 20), 255, np.uint8),
              "feasible/walk": np.ones((4, 10, 20), np.uint8)}
    layers["clearance"][0, 0] = 0.5
    layers["mode"][0, :5] = 1
    paths = render_layers(tmp_path / "png", GRID, layers)
    assert [p.name for p in paths] == ["clearance.png", "mode.png", "feasible_walk.png"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_render_rejects_bad_input(tmp_path):
    with pytest.raises(InvalidInputError, match="shape"):
        render_layer_png(tmp_path / "x.png", GRID, np.zeros((20, 10)), "cost")
    with pytest.raises(InvalidInputError, match="path_xy"):
        render_layer_png(tmp_path / "x.png", GRID, np.zeros((10, 20)), "cost", path_xy=[1, 2, 3])
    with pytest.raises(InvalidInputError, match="no layer"):
        render_layers(tmp_path, GRID, {}, ["cost"])
