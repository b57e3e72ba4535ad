"""The ``sre`` command line (sre/cli.py) and its figures (sre/figures.py).

The scan used throughout is computed, not recorded: a flat floor (z = 0, x in [0.5, 3.5] m,
y in [-2, 2] m, 12 m²) and a wall facing the robot (x = 3.5 m, 4 m wide, 2.5 m high,
10 m²) on a 5 cm lattice, seen from a sensor 1.2 m above the base. The CLI must give
exactly what :func:`sre.analyze` gives on the same points, and the report must show the
geometry: about 12/22 of the area flat, 10/22 steep.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import sre
from sre import cli
from sre.params import PARAM_DOCS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SENSOR_HEIGHT_M = 1.2
SENSOR_TO_BASE = "0,0,1.2,0,0,0,1"
FLOOR_AREA_M2 = 3.0 * 4.0
WALL_AREA_M2 = 4.0 * 2.5
SPACING_M = 0.05
FIGURES = ("slope.png", "roughness.png", "virtual_plane.png")


def floor_and_wall(seed: int = 0) -> np.ndarray:
    """(N, 4) points x, y, z [m] in the sensor frame plus an intensity column."""
    rng = np.random.default_rng(seed)
    s = SPACING_M
    fx, fy = np.meshgrid(np.arange(0.5, 3.5 - s / 2, s), np.arange(-2.0, 2.0 + s / 2, s), indexing="ij")
    floor = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], axis=1)
    wy, wz = np.meshgrid(np.arange(-2.0, 2.0 + s / 2, s), np.arange(0.0, 2.5 + s / 2, s), indexing="ij")
    wall = np.stack([np.full(wy.size, 3.5), wy.ravel(), wz.ravel()], axis=1)
    world = np.concatenate([floor, wall]) + rng.normal(0.0, 0.002, (len(floor) + len(wall), 3))
    sensor = world - [0.0, 0.0, SENSOR_HEIGHT_M]
    intensity = rng.uniform(0.0, 1.0, (len(sensor), 1))
    return np.concatenate([sensor, intensity], axis=1)


@pytest.fixture(scope="module")
def scan_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("scans")
    pts = floor_and_wall()
    npy, xyz = root / "floor_wall.npy", root / "floor_wall.xyz"
    np.save(npy, pts)
    np.savetxt(xyz, pts, fmt="%.17g", header="x y z intensity")
    return {"npy": npy, "xyz": xyz}


@pytest.fixture(scope="module")
def reference() -> sre.Analysis:
    """sre.analyze on the same points, with the CLI's defaults and no layers."""
    return sre.analyze(floor_and_wall(), sensor_to_base={"position": [0, 0, SENSOR_HEIGHT_M],
                                                         "orientation": [0, 0, 0, 1]}, grid=False)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def without_timings(report: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in report.items() if k != "timings_ms"}


def assert_same(actual: Any, expected: Any, path: str = "report") -> None:
    """Nested equality, floats to 1e-12 relative (JSON round-trips floats exactly; this is slack)."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and set(actual) == set(expected), path
        for k in expected:
            assert_same(actual[k], expected[k], f"{path}.{k}")
    elif isinstance(expected, (list, tuple)):
        assert isinstance(actual, list) and len(actual) == len(expected), path
        for i, (a, e) in enumerate(zip(actual, expected)):
            assert_same(a, e, f"{path}[{i}]")
    elif isinstance(expected, float):
        assert actual == pytest.approx(expected, rel=1e-12, abs=1e-15), path
    else:
        assert actual == expected, path


# ----------------------------------------------------------------------------- pose parsing


def test_parse_pose_seven_numbers_is_a_quaternion():
    assert cli.parse_pose("1, 2, 3, 0, 0, 0.7071068, 0.7071068") == {
        "position": [1.0, 2.0, 3.0], "orientation": [0.0, 0.0, 0.7071068, 0.7071068]}


def test_parse_pose_six_numbers_is_roll_pitch_yaw():
    assert cli.parse_pose("-1 0 0.5 0.1 -0.2 3.14") == {"position": [-1.0, 0.0, 0.5], "rpy": [0.1, -0.2, 3.14]}


def test_rpy_and_quaternion_poses_give_the_same_matrix():
    from sre.transform import pose_to_matrix

    yaw = 0.3
    q = cli.parse_pose(f"1,2,0,0,0,{math.sin(yaw / 2)},{math.cos(yaw / 2)}")
    r = cli.parse_pose(f"1,2,0,0,0,{yaw}")
    np.testing.assert_allclose(pose_to_matrix(q), pose_to_matrix(r), atol=1e-12)


@pytest.mark.parametrize("text", ["1,2,3", "0,0,0,0,0", "0,0,0,0,0,0,0,1", ""])
@pytest.mark.parametrize("option", ["--pose", "--sensor-to-base"])
def test_pose_with_wrong_count_exits_2(capsys, scan_files, option, text):
    code, out, err = run(capsys, "analyze", str(scan_files["npy"]), option, text)
    assert code == 2
    assert out == ""
    assert err.startswith(f"sre: error: argument {option}: a pose is 7 numbers")
    assert "Traceback" not in err


def test_pose_that_is_not_numbers_exits_2(capsys, scan_files):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--pose", "1,2,x,0,0,0")
    assert code == 2 and "comma-separated numbers" in err


def test_non_unit_quaternion_exits_2(capsys, scan_files):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--pose", "0,0,0,0,0,0,2", "--json")
    assert code == 2 and err.startswith("sre: error:") and "norm" in err


def test_negative_pose_value_and_yaw_match_analyze(capsys, scan_files):
    pts = floor_and_wall()
    code, out, _ = run(capsys, "analyze", str(scan_files["npy"]), "--pose", "-0.5,0.25,0,0,0,0.3",
                       "--sensor-to-base", SENSOR_TO_BASE, "--no-layers", "--json")
    assert code == 0
    expected = sre.analyze(pts, pose={"position": [-0.5, 0.25, 0.0], "rpy": [0.0, 0.0, 0.3]},
                           sensor_to_base={"position": [0, 0, SENSOR_HEIGHT_M], "orientation": [0, 0, 0, 1]},
                           grid=False)
    assert_same(without_timings(json.loads(out)), without_timings(expected.report))


def test_direction_matches_analyze(capsys, scan_files):
    code, out, _ = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE,
                       "--direction", "-0.5", "--no-layers", "--json")
    assert code == 0
    expected = sre.analyze(floor_and_wall(), sensor_to_base={"position": [0, 0, SENSOR_HEIGHT_M],
                                                             "orientation": [0, 0, 0, 1]}, direction=-0.5, grid=False)
    assert_same(without_timings(json.loads(out)), without_timings(expected.report))


@pytest.mark.parametrize("text", ["10", "1,2,3", "a,b"])
def test_sensor_fov_with_wrong_count_exits_2(capsys, scan_files, text):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-fov", text)
    assert code == 2 and err.startswith("sre: error: argument --sensor-fov:")


def test_unknown_grid_key_exits_2(capsys, scan_files):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE,
                       "--grid", "cell=0.2")
    assert code == 2 and "unknown grid key(s): cell" in err


# ----------------------------------------------------------------------------- --param


def test_unknown_param_exits_2_before_reading_the_file(capsys):
    code, out, err = run(capsys, "analyze", "does-not-exist.npy", "--param", "voxl_size=0.05")
    assert code == 2 and out == ""
    assert "unknown parameter 'voxl_size'" in err and "did you mean 'voxel_size'" in err


@pytest.mark.parametrize("arg", ["voxel_size", "=0.1", "voxel_size:0.1"])
def test_param_without_name_value_exits_2(capsys, scan_files, arg):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--param", arg)
    assert code == 2 and "NAME=VALUE" in err


def test_param_out_of_range_exits_2(capsys, scan_files):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--param", "voxel_size=-1", "--no-layers")
    assert code == 2 and "`voxel_size` must be a finite number > 0" in err


@pytest.mark.parametrize("text, value", [("0.05", 0.05), ("3", 3), ("None", None), ("null", None),
                                         ("paper", "paper"), ("1e-3", 0.001)])
def test_parse_value(text, value):
    assert cli.parse_value(text) == value and type(cli.parse_value(text)) is type(value)


def test_params_with_dashes_match_analyze(capsys, scan_files):
    code, out, _ = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE,
                       "--param", "voxel-size=0.08", "--param", "refine_rule=paper", "--param", "h_box=none",
                       "--no-layers", "--json")
    assert code == 0
    expected = sre.analyze(floor_and_wall(), sensor_to_base={"position": [0, 0, SENSOR_HEIGHT_M],
                                                             "orientation": [0, 0, 0, 1]},
                           params={"voxel_size": 0.08, "refine_rule": "paper", "h_box": None}, grid=False)
    report = json.loads(out)
    assert_same(without_timings(report), without_timings(expected.report))
    assert report["points"]["filtered"] < report["points"]["in_range"]   # 8 cm voxels merge 5 cm points


# ----------------------------------------------------------------------------- analyze


@pytest.mark.parametrize("kind", ["npy", "xyz"])
def test_analyze_json_matches_analyze(capsys, scan_files, reference, kind):
    code, out, err = run(capsys, "analyze", str(scan_files[kind]), "--sensor-to-base", SENSOR_TO_BASE,
                         "--no-layers", "--json")
    assert code == 0, err
    report = json.loads(out)                       # stdout is only the JSON document
    assert set(report) == set(reference.report)
    assert_same(without_timings(report), without_timings(reference.report))
    assert set(report["timings_ms"]) >= {"transform", "voxel", "mesh", "slope", "roughness", "plane", "ellipse",
                                         "total"}


def test_report_shows_the_floor_and_the_wall(reference):
    """Truth from the geometry: 12 m² of floor (slope 0) and 10 m² of wall (slope 90)."""
    r = reference.report
    total = FLOOR_AREA_M2 + WALL_AREA_M2
    assert r["points"]["raw"] == len(floor_and_wall())
    assert r["mesh"]["area_m2"] == pytest.approx(total, rel=0.05)
    assert r["slope"]["area_fraction"]["lt10"] == pytest.approx(FLOOR_AREA_M2 / total, abs=0.04)
    assert r["slope"]["area_fraction"]["gt30"] == pytest.approx(WALL_AREA_M2 / total, abs=0.04)
    # The box (2.0 .. 2.6 m ahead) holds only floor: the humanoid can walk there.
    assert r["recommended_mode"] == "walk"


def test_summary_reads_like_the_paper(capsys, scan_files, reference):
    code, out, _ = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE,
                       "--no-layers")
    assert code == 0
    r = reference.report
    for heading in ("Voxel-filtered cloud (§4.2)", "Mesh (§4.3)", "Slopeness (§4.4)", "Roughness (§4.5, Table 1)",
                    "Virtual plane (§4.6-4.7)", "Locomotion modes (§4.8-4.9)", "Timings [ms]"):
        assert heading in out
    assert f"{r['points']['raw']:,d}" in out
    assert f"{r['mesh']['faces']:,d}" in out
    assert f"{100 * r['slope']['area_fraction']['lt10']:.1f} %" in out
    assert f"{r['roughness']['mean']:.3f}" in out
    assert f"occupied {r['virtual_plane']['occupied_cells']}, free {r['virtual_plane']['free_cells']}" in out
    assert "recommended mode: walk" in out
    assert "fields x, y, z, col3" in out


def test_format_summary_handles_an_empty_mesh_and_no_feasible_mode(reference):
    report = json.loads(json.dumps(reference.report))
    report["mesh"]["triangle_area"] = {k: None for k in ("min", "max", "mean", "std")}
    report["slope"]["area_fraction"] = {"lt10": None, "10to30": None, "gt30": None}
    for m in report["modes"]:
        m.update(feasible=False, ellipse=None, score=None, candidates=0)
    report["recommended_mode"] = None
    text = cli.format_summary(report)
    assert "n/a" in text and "recommended mode: none" in text


def test_out_writes_figures_and_report(capsys, scan_files, tmp_path):
    out_dir = tmp_path / "figs"
    code, out, err = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE,
                         "--no-layers", "--json", "--out", str(out_dir))
    assert code == 0, err
    for name in FIGURES:
        data = (out_dir / name).read_bytes()
        assert len(data) > 1000 and data.startswith(PNG_SIGNATURE), name
    assert_same(json.loads((out_dir / "report.json").read_text()), json.loads(out))
    assert "Wrote 4 files" in err                 # with --json, notes go to stderr
    assert not list(out_dir.glob("layer_*.png"))  # --no-layers


def test_layer_figures_use_the_renderer_with_safe_names(monkeypatch, tmp_path):
    from sre import figures

    analysis = sre.analyze(floor_and_wall(), sensor_to_base={"position": [0, 0, SENSOR_HEIGHT_M],
                                                             "orientation": [0, 0, 0, 1]},
                           grid={"size": 4, "resolution": 0.25, "yaw_bins": 4})
    calls = []

    def fake_render(path, grid, layer, name):
        calls.append((name, grid, layer.shape))
        Path(path).write_bytes(PNG_SIGNATURE)

    from sre import layer_figures

    monkeypatch.setattr(layer_figures, "render_layer_png", fake_render)
    written = figures.write_layer_figures(tmp_path, analysis)
    assert [c[0] for c in calls] == list(analysis.layers)
    assert all(c[1] is analysis.grid for c in calls)
    assert tmp_path / "layer_feasible_walk.png" in written and tmp_path / "layer_cost_crawl.png" in written
    analysis.layers = {}
    assert figures.write_layer_figures(tmp_path / "none", analysis) == []


def test_robot_file_sets_the_modes(capsys, scan_files, tmp_path):
    robot = tmp_path / "robot.json"
    robot.write_text(json.dumps({"modes": [{"name": "crouch", "size": [0.4, 0.6, 1.0]}]}))
    code, out, _ = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE,
                       "--robot", str(robot), "--no-layers", "--json")
    assert code == 0
    modes = json.loads(out)["modes"]
    assert [m["name"] for m in modes] == ["crouch"]
    assert modes[0]["ellipse"]["b"] == pytest.approx(0.3) and modes[0]["ellipse"]["c"] == pytest.approx(0.5)


@pytest.mark.parametrize("content, message", [("{not json", "not valid JSON"),
                                              ('{"modes": []}', "at least one mode"),
                                              ('{"modes": [{"name": "x"}]}', "needs `name` and `size`")])
def test_bad_robot_file_exits_2(capsys, scan_files, tmp_path, content, message):
    robot = tmp_path / "robot.json"
    robot.write_text(content)
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--robot", str(robot), "--no-layers")
    assert code == 2 and message in err and "Traceback" not in err


def test_missing_file_exits_2(capsys, tmp_path):
    code, out, err = run(capsys, "analyze", str(tmp_path / "nope.pcd"), "--json")
    assert code == 2 and out == ""
    assert err.startswith("sre: error:") and "nope.pcd" in err and "Traceback" not in err


def test_unsupported_extension_exits_2(capsys, tmp_path):
    path = tmp_path / "scan.las"
    path.write_bytes(b"\0" * 16)
    code, _, err = run(capsys, "analyze", str(path))
    assert code == 2 and "unsupported scan file extension" in err


def test_bin_columns_reads_kitti_rows(capsys, tmp_path, reference):
    path = tmp_path / "scan.bin"
    floor_and_wall().astype("<f4").tofile(path)
    code, out, _ = run(capsys, "analyze", str(path), "--bin-columns", "4", "--sensor-to-base", SENSOR_TO_BASE,
                       "--no-layers", "--json")
    assert code == 0
    report = json.loads(out)
    assert report["points"]["raw"] == reference.report["points"]["raw"]
    assert report["mesh"]["area_m2"] == pytest.approx(reference.report["mesh"]["area_m2"], rel=1e-3)


def test_bin_columns_for_a_non_bin_file_exits_2(capsys, scan_files):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--bin-columns", "4")
    assert code == 2 and "only applies to .bin" in err


def test_points_beyond_range_exit_2(capsys, scan_files):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--param", "r_max=0.2", "--param", "r_min=0.1",
                       "--no-layers")
    assert code == 2 and "no point within" in err


def test_no_command_and_unknown_option_exit_2(capsys):
    assert run(capsys, )[0] == 2
    code, _, err = run(capsys, "analyze", "x.npy", "--frobnicate")
    assert code == 2 and "unrecognized arguments: --frobnicate" in err


def test_help_documents_the_options(capsys):
    code, out, _ = run(capsys, "analyze", "--help")
    assert code == 0
    for text in ("x,y,z,qx,qy,qz,qw", "x,y,z,roll,pitch,yaw", "--param NAME=VALUE", "--robot FILE.json",
                 "--no-layers", "--bin-columns", "binary_compressed", "--direction RAD"):
        assert text in out


# ----------------------------------------------------------------------------- params, demo


def test_params_lists_every_parameter(capsys):
    code, out, _ = run(capsys, "params")
    assert code == 0
    lines = {line.split()[0]: line for line in out.splitlines()[2:] if line.strip() and not line.startswith("Set")}
    assert set(lines) == set(PARAM_DOCS)
    assert "0.02" in lines["voxel_size"] and "§1" in lines["voxel_size"] and " m " in lines["voxel_size"]
    code, out, _ = run(capsys, "params", "--json")
    assert json.loads(out) == json.loads(json.dumps(PARAM_DOCS))


@pytest.mark.slow
def test_demo_fast_finds_the_door(capsys, tmp_path):
    """The mixed scene's 1.0 x 2.0 m door (centred at y = 0): walk fits in it (SPEC §7)."""
    code, out, err = run(capsys, "demo", "--fast", "--json", "--out", str(tmp_path))
    assert code == 0, err
    report = json.loads(out)
    walk = report["modes"][0]
    assert walk["name"] == "walk" and walk["feasible"]
    door_half_width, b = 0.5, walk["ellipse"]["b"]
    assert abs(walk["ellipse"]["y"]) <= door_half_width - b + 1e-9
    assert report["recommended_mode"] == "walk"
    for name in FIGURES:
        assert (tmp_path / name).read_bytes().startswith(PNG_SIGNATURE)
    assert json.loads((tmp_path / "report.json").read_text())["recommended_mode"] == "walk"


# ----------------------------------------------------------------------------- plug-in commands, layering


def test_plugin_commands_are_dispatched_with_their_arguments(capsys, monkeypatch):
    from types import SimpleNamespace

    import sre.cli

    calls = []
    fake = SimpleNamespace(help="a command from elsewhere", main=lambda argv: calls.append(argv) or 7)
    monkeypatch.setattr(sre.cli, "plugin_commands", lambda: {"elsewhere": fake})
    assert run(capsys, "elsewhere", "--flag", "-1,2")[0] == 7 and calls == [["--flag", "-1,2"]]
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "elsewhere" in out and "a command from elsewhere" in out


def test_serve_is_registered_by_the_service():
    import sre.cli

    commands = sre.cli.plugin_commands()
    assert "serve" in commands and "HTTP service" in commands["serve"].help


def test_sre_imports_nothing_of_the_other_rooms():
    """ARCHITECTURE.md: `sre` imports nothing from `service`, `api` or `planner_adapters`, the CLI included."""
    import ast
    from pathlib import Path

    import sre

    root = Path(sre.__file__).parent
    offenders = []
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in ("service", "api",
                                                                                 "planner_adapters")]
    assert offenders == []


# ----------------------------------------------------------------------------- sensor models


def test_sensor_option_matches_analyze_and_prints_the_model(capsys, scan_files):
    code, out, err = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE,
                         "--no-layers", "--sensor", "Kinect-v1", "--json")
    assert code == 0, err
    ref = sre.analyze(floor_and_wall(), sensor_to_base={"position": [0, 0, SENSOR_HEIGHT_M],
                                                        "orientation": [0, 0, 0, 1]}, grid=False, sensor="kinect_v1")
    report = json.loads(out)
    assert report["sensor"]["name"] == "kinect_v1" and report["sensor"]["source"] == "preset"
    assert_same(without_timings(report), without_timings(json.loads(json.dumps(ref.report))))
    code, out, _ = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE, "--no-layers",
                       "--sensor", "kinect_v1")
    assert code == 0 and "sensor model: Microsoft Kinect v1 (preset 'kinect_v1')" in out


def test_without_a_sensor_the_summary_says_what_was_estimated(capsys, scan_files):
    code, out, _ = run(capsys, "analyze", str(scan_files["npy"]), "--sensor-to-base", SENSOR_TO_BASE, "--no-layers")
    assert code == 0 and "sensor model: not named, estimated from the returns" in out


def test_unknown_sensor_exits_2_listing_the_names(capsys, scan_files):
    code, _, err = run(capsys, "analyze", str(scan_files["npy"]), "--sensor", "lidar")
    assert code == 2 and err.startswith("sre: error: argument --sensor: unknown sensor 'lidar'; known: vlp16")
