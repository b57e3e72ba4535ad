"""The ``sre`` command line: analyse a scan file, run the demo scene, list the parameters.

::

    sre analyze FILE [--pose P] [--sensor-to-base P] [--direction RAD] [--param NAME=VALUE ...]
                     [--robot FILE.json] [--grid NAME=VALUE ...] [--no-layers] [--bin-columns N]
                     [--sensor NAME] [--sensor-fov LO,HI[,AZ_LO,AZ_HI]] [--json] [--out DIR]
    sre demo [--out DIR] [--json] [--fast] [--seed N] [--param ...] [--robot ...] [--no-layers]
    sre params [--json]

Exit status: 0 success; 1 an output file could not be written; 2 bad arguments, an
unreadable scan or robot file, or input the analysis rejects (``sre: error: <message>`` on
stderr, no traceback); 130 interrupted. Anything else is a bug and propagates.

This module is the only place in :mod:`sre` that prints (the CLI's own output).
"""

from __future__ import annotations

import argparse
import difflib
import json
import logging
import math
import os
import re
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping, NoReturn, Sequence, TextIO

from .errors import SREError
from .params import PARAM_DOCS, Params

__all__ = ["main", "build_parser", "plugin_commands", "PLUGIN_GROUP", "parse_pose", "parse_fov", "parse_assignment",
           "parse_value", "format_summary", "format_params", "DEMO_SENSOR_TILTS_DEG", "DEFAULT_DEMO_OUT"]

EXIT_OK, EXIT_OUTPUT, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

#: Head tilts of the demo's nodding lidar [deg, nose down]. The default level VLP-16 at 1.7 m
#: sees the floor only beyond ~9.6 m, so the virtual plane 2 m ahead would be mostly unknown.
DEMO_SENSOR_TILTS_DEG = (0.0, 15.0, 30.0, 45.0)
#: ``sre demo``'s output folder when ``--out`` is not given.
DEFAULT_DEMO_OUT = "demo-output"

_POSE_OPTIONS = ("--pose", "--sensor-to-base", "--sensor-fov")
_NONE_WORDS = {"none", "null"}
_NUMBER_START = re.compile(r"^-[\d.]")


class _UsageError(Exception):
    """A command-line argument is malformed (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of printing usage and exiting, so `main` formats every error alike."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(message)


# ----------------------------------------------------------------------------- argument types


def parse_pose(text: str) -> dict[str, list[float]]:
    """A pose from ``x,y,z,qx,qy,qz,qw`` (quaternion) or ``x,y,z,roll,pitch,yaw`` (radians).

    Commas and/or spaces separate the numbers. Returns the mapping form of
    :func:`sre.transform.pose_to_matrix` (which checks the quaternion's norm).

    >>> parse_pose("1,2,0.5,0,0,0,1")
    {'position': [1.0, 2.0, 0.5], 'orientation': [0.0, 0.0, 0.0, 1.0]}
    >>> parse_pose("0 0 0 0 0 1.5708")
    {'position': [0.0, 0.0, 0.0], 'rpy': [0.0, 0.0, 1.5708]}
    >>> parse_pose("1,2,3")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: a pose is 7 numbers x,y,z,qx,qy,qz,qw or 6 numbers x,y,z,roll,pitch,yaw [m, rad]; got 3: '1,2,3'
    """
    values = _numbers(text, "a pose")
    if len(values) == 7:
        return {"position": values[:3], "orientation": values[3:]}
    if len(values) == 6:
        return {"position": values[:3], "rpy": values[3:]}
    raise argparse.ArgumentTypeError(
        f"a pose is 7 numbers x,y,z,qx,qy,qz,qw or 6 numbers x,y,z,roll,pitch,yaw [m, rad]; "
        f"got {len(values)}: {text!r}")


def _numbers(text: str, what: str) -> list[float]:
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{what} must be finite numbers, got {text!r}")
    return values


def parse_fov(text: str) -> dict[str, tuple[float, float]]:
    """A field of view from ``EL_LO,EL_HI`` or ``EL_LO,EL_HI,AZ_LO,AZ_HI`` [deg], as ``sensor_fov`` takes it.

    >>> parse_fov("-30,10")
    {'elevation_deg': (-30.0, 10.0)}
    """
    values = _numbers(text, "a field of view")
    if len(values) not in (2, 4):
        raise argparse.ArgumentTypeError(
            f"a field of view is EL_LO,EL_HI or EL_LO,EL_HI,AZ_LO,AZ_HI [deg]; got {len(values)} numbers: {text!r}")
    fov: dict[str, tuple[float, float]] = {"elevation_deg": (values[0], values[1])}
    if len(values) == 4:
        fov["azimuth_deg"] = (values[2], values[3])
    return fov


def _sensor_names() -> list[str]:
    from .sensors import SENSOR_NAMES

    return list(SENSOR_NAMES)


def _parse_sensor(text: str) -> str:
    from .sensors import get_sensor

    try:
        return get_sensor(text).name
    except SREError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _parse_direction(text: str) -> float:
    values = _numbers(text, "a direction")
    if len(values) != 1:
        raise argparse.ArgumentTypeError(f"a direction is one yaw angle [rad], got {text!r}")
    return values[0]


def parse_value(text: str) -> Any:
    """A ``--param`` value: None (``none``/``null``), an int, a float, or else the string itself.

    >>> parse_value("0.05"), parse_value("3"), parse_value("None"), parse_value("paper")
    (0.05, 3, None, 'paper')
    """
    t = text.strip()
    if t.lower() in _NONE_WORDS:
        return None
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def parse_assignment(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` as (name with dashes turned into underscores, :func:`parse_value` of VALUE).

    >>> parse_assignment("voxel-size=0.05")
    ('voxel_size', 0.05)
    """
    name, sep, value = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name, parse_value(value)


def _params_from(assignments: Sequence[tuple[str, Any]]) -> dict[str, Any]:
    known = [f.name for f in fields(Params)]
    out: dict[str, Any] = {}
    for name, value in assignments:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise _UsageError(f"argument --param: unknown parameter {name!r}{hint}; see `sre params`")
        out[name] = value
    return out


def _grid_from(assignments: Sequence[tuple[str, Any]], no_layers: bool) -> dict[str, Any] | bool | None:
    if no_layers:
        return False
    if not assignments:
        return None
    out: dict[str, Any] = {}
    for name, value in assignments:
        if name == "size" and isinstance(value, str):
            try:
                value = _numbers(value, "grid size")
            except argparse.ArgumentTypeError as exc:
                raise _UsageError(f"argument --grid: {exc}") from None
        out[name] = value
    from .layers import GridSpec

    GridSpec.from_mapping(out)   # fail on a bad key or value before reading and analysing the scan
    return out


def _read_robot(path: str | None) -> Any:
    if path is None:
        return None
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise _UsageError(f"cannot read robot file {path}: {exc.strerror or exc}") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _UsageError(f"robot file {path} is not valid JSON: {exc}") from exc


# ----------------------------------------------------------------------------- parser

_DESCRIPTION = """\
SRE traversability analysis (Gholami & Ramirez-Serrano, Sensors 2025): slopeness,
roughness and empty space ahead of a legged robot, from one point-cloud scan."""

_ANALYZE_EPILOG = """\
Scan files (by extension): .pcd (ascii, binary, binary_compressed), .ply (ascii or
binary), .xyz / .txt / .csv (>= 3 numeric columns), .npy ((N, k>=3) or structured x,y,z),
.bin (KITTI / nuScenes float32 rows; --bin-columns). Points are x, y, z in the sensor
frame [m]; extra columns are ignored.

Frames (REP-103: x forward, y left, z up): --pose is T_world_base, --sensor-to-base is
T_base_sensor. A pose is 7 numbers x,y,z,qx,qy,qz,qw (quaternion x, y, z, w) or 6 numbers
x,y,z,roll,pitch,yaw [m, rad; R = Rz(yaw) Ry(pitch) Rx(roll)]. Slopes are measured against
world z, so the pose must carry the IMU's roll and pitch. A value may start with a minus
sign (--pose -1,0,0,0,0,0 and --pose=-1,0,0,0,0,0 both work).

--param NAME=VALUE sets any analysis parameter (repeatable; `sre params` lists them with
defaults, units and SPEC sections; dashes or underscores). VALUE is parsed as an int, a
float, None (none/null) or else a string, e.g. --param voxel_size=0.05
--param refine_rule=paper --param h_box=none.

--robot FILE.json holds the locomotion modes in order of preference, as
{"modes": [{"name": "walk", "size": [0.4, 0.72, 1.72]}, ...]} or a bare list; a mode gives
"size" [x, y, z] (centred in x, y, from z = 0) or "extents_min"/"extents_max" in the base
frame [m], and optionally max_slope_deg, max_roughness, max_step and the cost weights
w_slope, w_roughness, w_step, w_clearance. Default: the paper's humanoid (walk, crawl).

--grid NAME=VALUE sets the layer grid (repeatable): size=X[,Y] [m], resolution [m],
yaw_bins, max_clearance, clearance_gap, support_band, clearance_margin,
footprint_inflation, sample_spacing (see sre.layers.GridSpec). --no-layers skips the
layers (faster; no layer PNGs).

Output: a readable summary like the paper's Sections 4.2-4.9 and Table 1; with --json only
the report as JSON on stdout (keys documented in sre.report). --out DIR writes
slope.png, roughness.png, virtual_plane.png, report.json and, when layers are computed
layer_<name>.png.

Exit status: 0 ok; 1 an output file could not be written; 2 bad arguments, unreadable
file or invalid input."""

_DEMO_EPILOG = f"""\
The demo builds sre.scenes.mixed(seed) (a rough patch, a wall with a 1.0 x 2.0 m door 2.3 m
ahead, a closet, a lying cylinder and a truss), scans it with a VLP-16-like lidar 1.7 m
above the base nodding through {', '.join(f'{t:g}' for t in DEMO_SENSOR_TILTS_DEG)} deg (a level
one sees the floor only beyond ~9.6 m), analyses the scan with the sensor's field of view,
prints the summary (or, with --json, the report) and writes the figures to --out
(default {DEFAULT_DEMO_OUT}). --fast scans only the front half at a quarter of the azimuth
resolution (a few seconds; used by the tests)."""


def _add_analysis_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--direction", type=_parse_direction, metavar="RAD",
                   help="direction of motion as a world yaw [rad]; default the base's yaw")
    p.add_argument("--param", action="append", type=parse_assignment, default=[], metavar="NAME=VALUE",
                   help="set an analysis parameter (repeatable; see `sre params`)")
    p.add_argument("--robot", metavar="FILE.json", help="locomotion modes (JSON); default walk, crawl")
    p.add_argument("--grid", action="append", type=parse_assignment, default=[], metavar="NAME=VALUE",
                   help="layer grid setting, e.g. size=6 or resolution=0.2 (repeatable)")
    p.add_argument("--no-layers", action="store_true", help="do not compute the gridded layers")
    p.add_argument("--json", action="store_true", help="print only the report, as JSON, on stdout")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log progress on stderr (-vv: debug)")


def build_parser() -> argparse.ArgumentParser:
    """The ``sre`` argument parser (its errors raise instead of exiting; use :func:`main`)."""
    from . import __version__

    parser = _Parser(prog="sre", description=_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"sre {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    for name, command in sorted(plugin_commands().items()):
        sub.add_parser(name, help=command.help, add_help=False)
    a = sub.add_parser("analyze", help="analyse one scan file", description=_DESCRIPTION, epilog=_ANALYZE_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("file", metavar="FILE", help="scan file (.pcd .ply .xyz .txt .csv .npy .bin)")
    a.add_argument("--pose", type=parse_pose, metavar="POSE",
                   help="T_world_base: x,y,z,qx,qy,qz,qw or x,y,z,roll,pitch,yaw [m, rad]; default identity")
    a.add_argument("--sensor-to-base", type=parse_pose, metavar="POSE",
                   help="T_base_sensor, same forms; default identity")
    a.add_argument("--sensor", type=_parse_sensor, metavar="NAME",
                   help="the sensor model (sets its range limits, noise and field of view, and the sampling the "
                        "mesh expects): " + ", ".join(_sensor_names()) + "; default: estimated from the returns")
    a.add_argument("--sensor-fov", type=parse_fov, metavar="LO,HI[,AZ_LO,AZ_HI]",
                   help="the sensor's field of view in its frame [deg]; default estimated from the returns")
    a.add_argument("--bin-columns", type=int, metavar="N",
                   help=".bin only: float32 values per point, 4 (KITTI: x y z reflectance) or 5 (nuScenes: "
                        "x y z intensity ring); default 5 for *.pcd.bin, else 4")
    a.add_argument("--out", metavar="DIR", help="write the figures and report.json into DIR")
    _add_analysis_options(a)

    d = sub.add_parser("demo", help="scan and analyse the synthetic mixed scene", description=_DESCRIPTION,
                       epilog=_DEMO_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    d.add_argument("--out", metavar="DIR", default=DEFAULT_DEMO_OUT, help=f"output folder (default {DEFAULT_DEMO_OUT})")
    d.add_argument("--seed", type=int, default=0, metavar="N", help="scene and noise seed (default 0)")
    d.add_argument("--fast", action="store_true", help="a sparser scan of the front half only (seconds)")
    _add_analysis_options(d)

    pp = sub.add_parser("params", help="list every analysis parameter", description=_DESCRIPTION,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    pp.add_argument("--json", action="store_true", help="print them as JSON")
    return parser


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--pose -1,0,...`` -> ``--pose=-1,0,...`` (argparse would take the value for an option)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok in _POSE_OPTIONS and i + 1 < len(argv) and _NUMBER_START.match(argv[i + 1]):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


# ----------------------------------------------------------------------------- summary


def _fmt(value: Any, spec: str = ".4g", unit: str = "") -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    return f"{value:{spec}}{unit}"


def _pct(value: Any) -> str:
    return "n/a" if value is None else f"{100.0 * value:.1f} %"


def format_summary(report: Mapping[str, Any], *, header: Sequence[str] = ()) -> str:
    """The report as readable text, section by section like the paper's §4.2-4.9 and Table 1.

    Parameters
    ----------
    report : mapping
        :attr:`Analysis.report <sre.pipeline.Analysis>` (keys as in :mod:`sre.report`).
    header : sequence of str
        Lines printed first (input file, poses, ...).
    """
    lines = list(header)
    sensor = report.get("sensor")
    if sensor:
        lines.append(f"  sensor model: {sensor['summary']}")
    if lines:
        lines.append("")
    pts = report["points"]
    vd = pts["voxel_distance"]
    lines += [
        "Voxel-filtered cloud (§4.2)",
        f"  points in         {pts['raw']:>10,d}  (finite {pts['finite']:,d}, within range {pts['in_range']:,d})",
        f"  points out        {pts['filtered']:>10,d}  (removed {_pct(pts['removed_fraction'])} of those in range)",
        f"  voxel distance    mean {_fmt(vd['mean'], '.4f')}  min {_fmt(vd['min'], '.4f')}  "
        f"max {_fmt(vd['max'], '.4f')} m",
        "",
    ]
    mesh = report["mesh"]
    ta = mesh["triangle_area"]
    lines += [
        "Mesh (§4.3)",
        f"  faces             {mesh['faces']:>10,d}  (centroid mesh {report['centroid_mesh']['faces']:,d})",
        f"  surface area      {_fmt(mesh['area_m2'], '10.3f')} m²",
        f"  triangle area     min {_fmt(ta['min'], '.6f')}  max {_fmt(ta['max'], '.6f')}  "
        f"mean {_fmt(ta['mean'], '.6f')}  std {_fmt(ta['std'], '.6f')} m²",
        "",
    ]
    sl = report["slope"]
    frac, deg = sl["area_fraction"], sl["deg"]
    lines += [
        "Slopeness (§4.4), share of the mesh area",
        f"  < 10°             {_pct(frac['lt10']):>10}",
        f"  10° .. 30°        {_pct(frac['10to30']):>10}",
        f"  > 30°             {_pct(frac['gt30']):>10}",
        f"  slope             mean {_fmt(deg['mean'], '.1f')}°  median {_fmt(deg['median'], '.1f')}°  "
        f"max {_fmt(deg['max'], '.1f')}° (area-weighted)",
        "",
        "Roughness (§4.5, Table 1), over centroid-mesh faces",
        f"  {'index':<22}{'mean':>8}{'std':>8}{'max':>8}{'min':>8}",
    ]
    for key, label in (("roughness", "roughness (0..1)"), ("roughness_paper", "paper β (0..0.943)")):
        r = report[key]
        lines.append(f"  {label:<22}" + "".join(f"{_fmt(r[k], '.3f'):>8}" for k in ("mean", "std", "max", "min")))
    vp = report["virtual_plane"]
    width = vp["y_max"] - vp["y_min"]
    height = vp["z_max"] - vp["z_min"]
    lines += [
        "",
        "Virtual plane (§4.6-4.7), heading frame",
        f"  extent            y {vp['y_min']:.2f} .. {vp['y_max']:.2f} m, z {vp['z_min']:.2f} .. {vp['z_max']:.2f} m"
        f"  ({width:.2f} m x {height:.2f} m)",
        f"  cells             {vp['cols']} x {vp['rows']} of {vp['cell']:g} m: occupied {vp['occupied_cells']}, "
        f"free {vp['free_cells']}, unknown {vp['unknown_cells']} (empty {vp['empty_cells']})",
        f"  projected points  {vp['points']:,d}",
        "",
        "Locomotion modes (§4.8-4.9), in order of preference",
        f"  {'mode':<10}{'feasible':<10}{'centre y, z [m]':<18}{'axes b, c [m]':<16}"
        f"{'S':>8}{'F':>8}{'A':>6}{'G':>8}{'candidates':>12}",
    ]
    for m in report["modes"]:
        e, s = m["ellipse"], m["score"]
        if e is None or s is None:
            lines.append(f"  {m['name']:<10}{'no':<10}{'-':<18}{'-':<16}{'-':>8}{'-':>8}{'-':>6}{'-':>8}"
                         f"{m['candidates']:>12}")
            continue
        lines.append(f"  {m['name']:<10}{'yes':<10}{e['y']:>6.2f}, {e['z']:<10.2f}{e['b']:>5.2f}, {e['c']:<9.2f}"
                     f"{s['S']:>8.3f}{s['F']:>8.3f}{s['A']:>6.0f}{s['G']:>8.3f}{m['candidates']:>12}")
    rec = report["recommended_mode"]
    lines += [f"  recommended mode: {rec if rec is not None else 'none (no mode fits ahead)'}", ""]
    t = report.get("timings_ms", {})
    if t:
        stages = [f"{k} {v:.0f}" for k, v in t.items() if k != "total"]
        lines.append(f"Timings [ms]: {', '.join(stages)}; total {_fmt(t.get('total'), '.0f')}")
    return "\n".join(lines)


def format_params() -> str:
    """Every parameter of :class:`sre.params.Params`: name, default, unit, SPEC section, doc."""
    rows = [(name, repr(d["default"]), d.get("unit", "") or "-", d.get("spec", ""), d.get("doc", ""))
            for name, d in PARAM_DOCS.items()]
    w = [max(len(r[i]) for r in rows + [("name", "default", "unit", "SPEC", "")]) for i in range(4)]
    head = f"{'name':<{w[0]}}  {'default':<{w[1]}}  {'unit':<{w[2]}}  {'SPEC':<{w[3]}}  doc"
    out = [head, "-" * len(head)]
    out += [f"{n:<{w[0]}}  {d:<{w[1]}}  {u:<{w[2]}}  {s:<{w[3]}}  {doc}" for n, d, u, s, doc in rows]
    out.append("")
    out.append("Set any of them with --param NAME=VALUE (sre analyze / sre demo).")
    return "\n".join(out)


# ----------------------------------------------------------------------------- commands


def _emit(analysis: Any, args: argparse.Namespace, header: Sequence[str], out_dir: str | None,
          stdout: TextIO, stderr: TextIO) -> int:
    from .figures import report_json, write_figures

    if args.json:
        stdout.write(report_json(analysis.report) + "\n")
    else:
        stdout.write(format_summary(analysis.report, header=header) + "\n")
    if out_dir is not None:
        try:
            written = write_figures(out_dir, analysis)
        except OSError as exc:
            stderr.write(f"sre: error: cannot write to {out_dir}: {exc.strerror or exc}\n")
            return EXIT_OUTPUT
        note = stderr if args.json else stdout
        note.write(f"\nWrote {len(written)} files to {out_dir}: {', '.join(p.name for p in written)}\n")
    return EXIT_OK


def _run_analysis(points: Any, args: argparse.Namespace, *, pose: Any, sensor_to_base: Any,
                  sensor_fov: Any) -> Any:
    from .pipeline import analyze

    return analyze(points, pose=pose, sensor_to_base=sensor_to_base, direction=args.direction,
                   robot=_read_robot(args.robot), params=_params_from(args.param),
                   grid=_grid_from(args.grid, args.no_layers), sensor_fov=sensor_fov,
                   sensor=getattr(args, "sensor", None))


def _pose_text(pose: Any) -> str:
    if pose is None:
        return "identity"
    rot = pose.get("orientation", pose.get("rpy"))
    kind = "q" if "orientation" in pose else "rpy"
    return f"position {', '.join(f'{v:g}' for v in pose['position'])}, {kind} {', '.join(f'{v:g}' for v in rot)}"


def _cmd_analyze(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> int:
    from .io import read_scan

    _params_from(args.param)   # fail on a bad argument before reading the file
    _grid_from(args.grid, args.no_layers)
    scan = read_scan(args.file, bin_columns=args.bin_columns)
    analysis = _run_analysis(scan.points, args, pose=args.pose, sensor_to_base=args.sensor_to_base,
                             sensor_fov=args.sensor_fov)
    header = [f"SRE analysis of {scan.path}",
              f"  {len(scan.points):,d} points, fields {', '.join(scan.fields)}",
              f"  pose (T_world_base): {_pose_text(args.pose)}",
              f"  sensor to base (T_base_sensor): {_pose_text(args.sensor_to_base)}",
              f"  direction of motion: {math.degrees(analysis.direction):.1f}° (world yaw)"]
    return _emit(analysis, args, header, args.out, stdout, stderr)


def _demo_sensor(fast: bool) -> Any:
    from . import scenes

    if fast:
        return scenes.SpinningLidar(tilts_deg=DEMO_SENSOR_TILTS_DEG, azimuth_step_deg=0.8,
                                    azimuth_min_deg=-90.0, azimuth_max_deg=90.0)
    return scenes.SpinningLidar(tilts_deg=DEMO_SENSOR_TILTS_DEG)


def _cmd_demo(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> int:
    from . import scenes

    try:
        scenes.ray_caster()
    except ModuleNotFoundError as exc:
        raise _UsageError(f"sre demo: {exc}") from None
    if args.seed < 0:
        raise _UsageError(f"argument --seed: must be >= 0, got {args.seed}")
    _params_from(args.param)
    scene = scenes.mixed(seed=args.seed)
    sensor = _demo_sensor(args.fast)
    scan = scene.scan(sensor, seed=args.seed, with_seen_area=False)
    analysis = _run_analysis(scan.points, args, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base,
                             sensor_fov=scan.sensor.directions())
    truth = scene.truth
    header = [f"SRE demo: scene 'mixed' (seed {args.seed}), {len(scan.points):,d} lidar returns"
              f"{' (fast: front half, 0.8° azimuth step)' if args.fast else ''}",
              f"  lidar 1.7 m above the base, tilts {', '.join(f'{t:g}' for t in DEMO_SENSOR_TILTS_DEG)}°; "
              f"door {truth['door_width']:g} m x {truth['door_height']:g} m in a wall {truth['wall_x']:g} m ahead"]
    return _emit(analysis, args, header, args.out, stdout, stderr)


def _cmd_params(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> int:
    if args.json:
        stdout.write(json.dumps(PARAM_DOCS, indent=2) + "\n")
    else:
        stdout.write(format_params() + "\n")
    return EXIT_OK


_COMMANDS = {"analyze": _cmd_analyze, "demo": _cmd_demo, "params": _cmd_params}

PLUGIN_GROUP = "sre.commands"
"""Entry-point group of the commands other packages add to ``sre`` (``serve`` comes from ``service``)."""


def plugin_commands() -> dict[str, Any]:
    """Commands registered by other packages: entry points of :data:`PLUGIN_GROUP`, name -> object.

    Each object has ``help`` (one line for ``sre --help``) and ``main(argv) -> int`` (the
    arguments after the command's name; returns the exit status). It is loaded only when
    listed or run, so ``sre`` imports nothing of the package that registered it until then:
    ``sre`` needs no server, and the server registers its command from its own side::

        [project.entry-points."sre.commands"]
        serve = "service.cli:SRE_COMMAND"

    An entry point that cannot be loaded (its package half installed) is left out.
    """
    from importlib.metadata import entry_points

    out: dict[str, Any] = {}
    for ep in entry_points(group=PLUGIN_GROUP):
        if ep.name in _COMMANDS:
            continue
        try:
            command = ep.load()
        except ImportError:
            continue
        if callable(getattr(command, "main", None)) and isinstance(getattr(command, "help", None), str):
            out[ep.name] = command
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``sre`` command line; returns the exit status (see the module docstring).

    >>> main(["analyze", "missing.npy", "--json"])
    2
    """
    stdout, stderr = sys.stdout, sys.stderr
    if argv is None:                    # run as the program (not called from a test or another program)
        from .allocator import retain_freed_memory

        retain_freed_memory()            # replay and repeated stages reuse freed pages (sre.allocator)
    args_list = list(sys.argv[1:] if argv is None else argv)
    plugins = plugin_commands()
    if args_list[:1] and args_list[0] in plugins and args_list[0] not in _COMMANDS:
        return int(plugins[args_list[0]].main(args_list[1:]))
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(_join_negative_values(args_list))
        except SystemExit as exc:          # --help / --version: argparse has printed them
            return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
        if getattr(args, "verbose", 0):
            logging.basicConfig(level=logging.DEBUG if args.verbose > 1 else logging.INFO, stream=stderr,
                                format="%(levelname)s %(name)s: %(message)s")
        return _COMMANDS[args.command](args, stdout, stderr)
    except (_UsageError, SREError) as exc:
        stderr.write(f"sre: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        stderr.write("sre: interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:                # e.g. `sre params | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
