"""The examples run as documented (``--local``: no server) and say what the README says they say."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_map_example_plans_back_where_one_scan_cannot(tmp_path):
    out = subprocess.run([sys.executable, "examples/map_example.py", "--local", "--out", str(tmp_path)], cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "plan back to the start on the map: solved=True" in out.stdout
    assert "the same on the last scan alone:   solved=False (invalid_start)" in out.stdout
    scan, known = (int(v) for v in re.search(r"last scan (\d+)%, map (\d+)%", out.stdout).groups())
    assert scan < 20 and known > 80
    for name in ("scan_cost", "map_cost", "map_seen"):
        assert (tmp_path / f"{name}.png").read_bytes().startswith(PNG)
