"""Serving needs no optional extra: with open3d unimportable (the default install and the image leave it
out), a process analyses, fuses a map, plans and serves; only ``sre.scenes`` and ``sre demo`` ask for it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sre import cli

_SERVE_WITHOUT_OPEN3D = r"""
import sys
sys.modules["open3d"] = None                     # any `import open3d` now raises ImportError
import numpy as np
import sre
from api.example_scan import example_points
from planner_adapters import plan
from service.app import create_app
from starlette.testclient import TestClient

mount = {"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]}
a = sre.analyze(example_points(), sensor_to_base=mount, grid={"size": [6.0, 6.0], "resolution": 0.1})
m = sre.TerrainMap.from_spec({"size": [6.0, 6.0], "resolution": 0.1, "yaw_bins": 8})
m.update(example_points(), pose=np.eye(4), sensor_to_base=mount, stamp=0.0)
from sre.layers import cell_to_world
cells = np.argwhere(m.layers["feasible/walk"][0] == 1)        # facing +x: the first and last such cells
(x0, y0), (x1, y1) = cell_to_world(m.grid, cells[[0, -1]])
p = plan(m, (x0, y0, 0.0), (x1, y1, 0.0))
app = create_app()
with TestClient(app) as c:
    assert c.get("/v1/health").status_code == 200
    assert c.get("/docs").status_code == 200 and c.get("/viewer").status_code == 200
assert "open3d" not in {k for k, v in sys.modules.items() if v is not None}
print(a.recommended_mode, m.scans, p.solved)
"""


def test_serving_runs_without_open3d():
    out = subprocess.run([sys.executable, "-c", _SERVE_WITHOUT_OPEN3D], capture_output=True, text=True, timeout=300,
                         env={"SRE_WORKERS": "1", "SRE_EXECUTOR": "thread", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["walk", "1", "True"], out.stdout


def test_scenes_and_the_demo_name_the_extra_they_need(monkeypatch, capsys):
    from sre import scenes

    monkeypatch.setitem(sys.modules, "open3d", None)
    monkeypatch.setitem(sys.modules, "open3d.core", None)
    assert cli.main(["demo", "--fast"]) == cli.EXIT_USAGE
    assert "pip install 'sre[scenes]'" in capsys.readouterr().err
    with pytest.raises(ModuleNotFoundError, match=r"sre\[scenes\]"):
        scenes.wall().scan()
