"""``python -m tests.bench``: time the SRE pipeline on fixed workloads; print a table, write JSON.

Every measurement runs in a fresh child process (:mod:`tests.bench.bench_child`), once
with all CPUs this process may use and once pinned to one CPU with the thread pools set
to 1, so that each child's RSS high-water mark belongs to one workload alone. See
``BENCHMARKS.md`` for what the columns mean and the targets.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from .bench_child import ALLOCATOR_NOTES, ALLOCATORS
from .bench_cold import render as cold_render
from .bench_map import render as map_render
from .bench_probe import memory_probe
from .bench_service import render as server_render
from .bench_stats import (STAGES, TARGETS, fit_exponent, fmt_ms, format_table, local_exponents, stage_stats,
                          summarize)
from .bench_workloads import (SCALING_TARGETS, Workload, data_dir, planner_workload, real_workloads, repo_root,
                              save_input, scaling_workloads, select_workloads, synthetic_workloads)

__all__ = ["main", "machine_info"]

#: Thread-count variables set to 1 for a 1-core child (the all-core child inherits the environment).
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
              "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS")
#: Environment variables printed in the machine info (left as they are).
SHOWN_ENV = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") + THREAD_ENV
#: Extra arguments read from the environment, so that ``SRE_BENCH_ARGS=--quick make bench`` works.
BENCH_ARGS_ENV = "SRE_BENCH_ARGS"
PACKAGES = ("numpy", "scipy", "open3d-cpu", "open3d", "numba", "msgpack", "pydantic", "ompl")
DEFAULT_TIMEOUT_S = 1800.0
QUICK_TIMEOUT_S = 600.0
PLOT_STAGES = ("transform", "voxel", "mesh", "slope", "roughness", "plane", "ellipse", "layers", "report")


def _log(msg: str) -> None:
    """Progress on stderr, so stdout carries only the tables."""
    sys.stderr.write(f"[bench {time.strftime('%H:%M:%S')}] {msg}\n")
    sys.stderr.flush()


# --------------------------------------------------------------------------- machine

def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _mem_total_mb() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024 / 1e6
    except OSError:
        pass
    return None


def _versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def _blas() -> str | None:
    try:
        import numpy as np
        cfg = np.show_config(mode="dicts")
        blas = cfg["Build Dependencies"]["blas"]
        return f"{blas.get('name')} {blas.get('version', '')}".strip()
    except (TypeError, KeyError, AttributeError):
        return None


def _git(root: Path) -> dict[str, Any]:
    def run(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return r.stdout.rstrip() if r.returncode == 0 else None

    status = run("status", "--porcelain", "--", "sre")
    return {"head": run("rev-parse", "--short", "HEAD"),
            "sre_changes": [ln[3:] for ln in status.splitlines()] if status else []}


def machine_info() -> dict[str, Any]:
    """What the numbers depend on: CPUs, memory, versions, thread environment, load."""
    return {
        "nproc": os.cpu_count(), "cpus_allowed": sorted(os.sched_getaffinity(0)), "cpu_model": _cpu_model(),
        "mem_total_mb": _mem_total_mb(), "python": platform.python_version(), "platform": platform.platform(),
        "packages": _versions(), "blas": _blas(),
        "env": {k: os.environ[k] for k in SHOWN_ENV if k in os.environ},
        "loadavg_start": list(os.getloadavg()), "git": _git(repo_root()),
    }


# --------------------------------------------------------------------------- children

def _child_env(cores: str) -> dict[str, str]:
    env = dict(os.environ)
    root = str(repo_root())
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    if cores != "all":
        for k in THREAD_ENV:
            env[k] = str(cores)
    return env


def run_child(task: str, tmp: Path, cores: str, timeout_s: float, **kw: Any) -> dict[str, Any]:
    """Run one bench_child task; its JSON, or ``{"error": ...}`` on a crash or timeout."""
    out = tmp / f"{task}-{cores}-{time.monotonic_ns()}.json"
    cmd = [sys.executable, "-m", "tests.bench.bench_child", task, "--out", str(out), "--cores", cores]
    for k, v in kw.items():
        if v is not None:
            cmd += [f"--{k.replace('_', '-')}", str(v)]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=repo_root(), env=_child_env(cores), capture_output=True, text=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout_s:.0f} s", "child_s": time.perf_counter() - t0}
    child_s = time.perf_counter() - t0
    if out.is_file():
        res = json.loads(out.read_text())
        out.unlink()
    else:
        tail = (proc.stderr or "").strip().splitlines()[-3:]
        res = {"error": f"child exited {proc.returncode} without a result: {' | '.join(tail)}"[:500]}
    if "error" in res and proc.stderr:
        res.setdefault("stderr_tail", proc.stderr[-2000:])
    res["child_s"] = child_s
    return res


# --------------------------------------------------------------------------- measuring

def _measure_workload(w: Workload, tmp: Path, opts: argparse.Namespace) -> dict[str, Any]:
    rec: dict[str, Any] = {"name": w.name, "group": w.group, "describe": w.describe, "target_n": w.target_n,
                           "results": {}}
    t0 = time.perf_counter()
    try:
        prepared = w.build()
    except Exception as exc:  # noqa: BLE001 - a workload that cannot be built is that row's result
        rec["error"] = f"build failed: {type(exc).__name__}: {exc}"
        return rec
    inp = tmp / f"{w.name}.npz"
    save_input(prepared, inp)
    rec["input"] = prepared.info
    rec["n_points"] = int(prepared.points.shape[0])
    del prepared
    _log(f"{w.name}: {rec['n_points']} points (prepared in {time.perf_counter() - t0:.1f} s)")
    cloud = tmp / f"{w.name}-cloud.npy"
    for cores in opts.core_settings:
        probe = memory_probe()
        r = run_child("ours", tmp, cores, opts.timeout_s, input=inp, runs=opts.runs, warmup=opts.warmup,
                      params=opts.params_json, cloud_out=cloud if cores == opts.core_settings[0] else None,
                      allocator=opts.allocator)
        r["memory_probe_ns"] = [probe, memory_probe()]
        if "error" not in r:
            r["stats"] = stage_stats(r["runs"])
            rec.setdefault("n_voxel", r["n_voxel"])
            _log(f"{w.name} [{_cores_label(cores)}]: wall median {fmt_ms(r['stats']['wall']['median'])} ms, "
                 f"RSS +{r['rss_delta_mb']:.0f} MB ({r['child_s']:.0f} s)")
        else:
            _log(f"{w.name} [{_cores_label(cores)}]: FAILED {r['error']}")
        rec["results"][cores] = r
        if cores == opts.core_settings[0] and "error" not in r:
            rec["peer"] = _measure_peer(w, cloud, r["n_voxel"], tmp, opts)
    digests = {c: r.get("digest") for c, r in rec["results"].items() if r.get("digest")}
    sources = {r.get("sre_source") for r in rec["results"].values() if r.get("digest")}
    if len(digests) > 1 and len(sources) == 1:   # else sre/ was edited between the children
        rec["same_result_across_cores"] = len({json.dumps(d, sort_keys=True) for d in digests.values()}) == 1
    inp.unlink(missing_ok=True)
    cloud.unlink(missing_ok=True)
    return rec


def _measure_peer(w: Workload, cloud: Path, n_voxel: int, tmp: Path, opts: argparse.Namespace) -> dict[str, Any]:
    if opts.no_peer:
        return {"skipped": "--no-peer"}
    if opts.peer_max_points and n_voxel > opts.peer_max_points:
        return {"skipped": f"{n_voxel} voxel points > --peer-max-points {opts.peer_max_points}"}
    probe = memory_probe()
    r = run_child("peer", tmp, opts.core_settings[0], opts.timeout_s, cloud=cloud, runs=opts.peer_runs,
                  alpha=opts.alpha)
    r["memory_probe_ns"] = [probe, memory_probe()]
    if "times_ms" in r and "failed" not in r:
        r["stats"] = summarize(r["times_ms"])
        _log(f"{w.name}: peer alpha shape {fmt_ms(r['stats']['median'])} ms ({r['faces']} faces)")
    else:
        r.setdefault("failed", r.get("error", "unknown"))
        _log(f"{w.name}: peer failed: {r['failed']}")
    return r


def _cores_label(cores: str) -> str:
    if cores == "all":
        n = len(os.sched_getaffinity(0))
        return f"{n} core{'s' if n != 1 else ''}"
    return f"{cores} core{'s' if cores != '1' else ''}"


def _median(rec: dict[str, Any], cores: str, stage: str = "wall") -> float | None:
    r = rec.get("results", {}).get(cores, {})
    s = r.get("stats", {}).get(stage)
    return s.get("median") if s else None


def _peer_median(rec: dict[str, Any]) -> float | None:
    p = rec.get("peer") or {}
    return p.get("stats", {}).get("median") if "stats" in p else None


# --------------------------------------------------------------------------- targets and output

def _evaluate(workloads: list[dict[str, Any]], fits: dict[str, Any], service: dict[str, Any],
              cores: str, quick: bool) -> list[dict[str, Any]]:
    by = {w["name"]: w for w in workloads}
    out = []

    def add(key: str, value: float | None, note: str = "") -> None:
        out.append({"key": key, "cores": cores, **TARGETS[key].check(value), "note": note})

    v = by.get("vlp16_30k")
    add("t30k", _median(v, cores) if v else None)
    pm = _peer_median(v) if v else None
    ours = _median(v, cores) if v else None
    add("peer30k", pm / ours if pm and ours else None, "peer timed with all cores" if cores != "all" else "")
    w16 = by.get("ring32_16k")
    pm16 = _peer_median(w16) if w16 else None
    ours16 = _median(w16, cores) if w16 else None
    add("peer16k", pm16 / ours16 if pm16 and ours16 else None, "peer timed with all cores" if cores != "all" else "")
    r = by.get("ring128_260k")
    add("t260k", _median(r, cores) if r else None)
    kin = [(w["name"], _median(w, cores)) for w in workloads if w["name"].startswith("kinect_")]
    kin = [(n, m) for n, m in kin if m is not None]
    if kin:
        worst = max(kin, key=lambda t: t[1])
        add("tkinect", worst[1], f"worst of {len(kin)} frames: {worst[0]}; "
            + ", ".join(f"{n.removeprefix('kinect_')} {fmt_ms(m)}" for n, m in kin))
    else:
        add("tkinect", None, "no Kinect frame")
    f = fits.get(cores)
    note = ""
    if f:
        note = f"fit over {f['n_min']:.0f}..{f['n_max']:.0f} points ({f['points']} sizes), R^2 {f['r2']:.3f}"
        if f["n_max"] < 0.9 * SCALING_TARGETS[-1]:
            note += "; 1M not run" + (" (--quick)" if quick else "")
    add("exponent", f["exponent"] if f else None, note)
    m = by.get("scale_1M")
    mres = (m or {}).get("results", {}).get(cores, {})
    add("mem1m", mres.get("rss_delta_mb"), "" if m else "1M not run" + (" (--quick)" if quick else ""))
    s = service.get(cores, {})
    add("service", s.get("overhead_pct"), s.get("note", ""))
    return out


def _mark(t: dict[str, Any]) -> str:
    if t["pass"] is None:
        return "n/a"
    if t["pass"]:
        return "PASS"
    return f"FAIL x{t['by']:.2f}" if t["by"] is not None and math.isfinite(t["by"]) else "FAIL"


def _row_targets(name: str, targets: list[dict[str, Any]]) -> str:
    keys = {"vlp16_30k": ("t30k", "peer30k"), "ring32_16k": ("peer16k",), "ring128_260k": ("t260k",),
            "scale_1M": ("mem1m",)}
    marks = []
    for t in targets:
        if t["key"] in keys.get(name, ()):
            label = {"t30k": "<=50ms", "peer30k": "peer>=15x", "peer16k": "peer>=10x", "t260k": "<=600ms",
                     "mem1m": "<=1GB"}[t["key"]]
            marks.append(f"{label} {_mark(t)}")
    return "; ".join(marks)


def _kinect_row_target(rec: dict[str, Any], cores: str) -> str:
    m = _median(rec, cores)
    if m is None:
        return ""
    t = TARGETS["tkinect"].check(m)
    return f"<=1s {_mark(t)}"


def render(result: dict[str, Any]) -> str:
    core_settings = result["core_settings"]
    main, other = core_settings[0], (core_settings[1] if len(core_settings) > 1 else None)
    lab_main = _cores_label(main)
    lab_other = _cores_label(other) if other else None
    targets_main = [t for t in result["targets"] if t["cores"] == main]
    lines = []
    m = result["machine"]
    lines.append(f"SRE benchmark  {result['started']}  runs={result['args']['runs']} (+{result['args']['warmup']} "
                 f"warm-up){'  --quick' if result['args']['quick'] else ''}")
    lines.append(f"machine: {m['nproc']} CPUs ({len(m['cpus_allowed'])} allowed), {m['cpu_model']}, "
                 f"{(m['mem_total_mb'] or 0) / 1000:.1f} GB; python {m['python']}; "
                 + ", ".join(f"{k} {v}" for k, v in m["packages"].items()) + f"; BLAS {m['blas']}")
    lines.append(f"env: {m['env'] or '{}'}; load avg {m['loadavg_start'][0]:.2f} at start, "
                 f"{m['loadavg_end'][0]:.2f} at end; git {m['git']['head']}"
                 + (f" (sre/ modified: {', '.join(m['git']['sre_changes'])})" if m['git']['sre_changes'] else ""))
    if len(result.get("sre_sources", [])) > 1:
        lines.append(f"WARNING: sre/ changed during this run ({len(result['sre_sources'])} versions of its sources "
                     "were timed); rows are not comparable with each other")
    if result["args"].get("params"):
        lines.append(f"params: {result['args']['params']}")
    lines.append("allocator: " + ALLOCATOR_NOTES[result["args"].get("allocator", ALLOCATORS[0])])
    lines.append("")

    # table 1: one row per workload
    hdr = ["workload", "points", "voxel", f"wall ms ({lab_main}) med [min..max]"]
    if other:
        hdr += [f"{lab_other} med", "1c/Nc"]
    hdr += ["cpu/wall", "peak MB", "peer ms", "peer/ours", "mem ns ours|peer", "targets"]
    rows = []
    for w in result["workloads"]:
        if "error" in w:
            rows.append([w["name"], "-", "-", w["error"][:60]] + [""] * (len(hdr) - 4))
            continue
        r = w["results"].get(main, {})
        if "error" in r:
            rows.append([w["name"], str(w.get("n_points", "-")), "-", "FAILED: " + r["error"][:50]]
                        + [""] * (len(hdr) - 4))
            continue
        s = r["stats"]["wall"]
        n = str(w["n_points"])
        if w.get("target_n"):
            n += f" ({(w['n_points'] / w['target_n'] - 1) * 100:+.0f}%)"
        row = [w["name"], n, str(w.get("n_voxel", "-")),
               f"{fmt_ms(s['median'])} [{fmt_ms(s['min'])}..{fmt_ms(s['max'])}]"]
        if other:
            mo = _median(w, other)
            ro = w["results"].get(other, {})
            row += [fmt_ms(mo) if mo is not None else ("FAILED" if "error" in ro else "-"),
                    f"{mo / s['median']:.2f}" if mo else "-"]
        p = w.get("peer") or {}
        pm = _peer_median(w)
        ptxt = fmt_ms(pm) if pm is not None else ("failed" if "failed" in p else ("skipped" if "skipped" in p
                                                                                   else "-"))
        mark = _kinect_row_target(w, main) if w["name"].startswith("kinect_") else _row_targets(w["name"],
                                                                                              targets_main)
        if w.get("same_result_across_cores") is False:
            mark = (mark + "; " if mark else "") + "RESULT DIFFERS 1c vs Nc"
        cpu = r["stats"].get("cpu", {}).get("median")
        row += [f"{cpu / s['median']:.2f}" if cpu else "-", f"{r['rss_delta_mb']:.0f}", ptxt,
                f"{pm / s['median']:.2f}x" if pm else "-", f"{_probe_txt(r)}|{_probe_txt(p)}", mark]
        rows.append(row)
    lines.append(format_table(hdr, rows, [False] + [True] * (len(hdr) - 2) + [False]))
    lines.append("")

    # table 2: stage medians
    hdr2 = ["workload"] + list(PLOT_STAGES) + ["total", "top stage"]
    rows2 = []
    for w in result["workloads"]:
        r = w.get("results", {}).get(main, {})
        if "stats" not in r:
            continue
        st = r["stats"]
        med = {k: st[k]["median"] for k in PLOT_STAGES if k in st}
        top = max(med, key=med.get) if med else "-"
        total = st.get("total", {}).get("median")
        share = f"{top} {100 * med[top] / total:.0f}%" if med and total else top
        rows2.append([w["name"]] + [fmt_ms(med.get(k)) for k in PLOT_STAGES] + [fmt_ms(total), share])
    lines.append(f"stage medians [ms], {lab_main} (spread per stage in the JSON):")
    lines.append(format_table(hdr2, rows2, [False] + [True] * (len(hdr2) - 2) + [False]))
    lines.append("")

    # scaling fit
    for cores in core_settings:
        f = result["scaling_fit"].get(cores)
        if f:
            t = TARGETS["exponent"].check(f["exponent"])
            lines.append(f"scaling [{_cores_label(cores)}]: wall ~ n^{f['exponent']:.2f} over {f['n_min']:.0f}.."
                         f"{f['n_max']:.0f} points (R^2 {f['r2']:.3f}, {f['points']} sizes); "
                         f"target <= {TARGETS['exponent'].limit:g}: {_mark(t)}")
            if f.get("local"):
                lines.append("  local exponents: " + ", ".join(
                    f"{_short_n(x['n_from'])}->{_short_n(x['n_to'])} {x['exponent']:.2f}" for x in f["local"]))
    # service and planner
    for cores, s in result["service"].items():
        if "overhead_pct" in s:
            lines.append(f"service [{_cores_label(cores)}]: decode+validate {fmt_ms(s['decode_ms'])} ms + encode "
                         f"{fmt_ms(s['encode_ms'])} ms per request vs compute {fmt_ms(s['compute_ms'])} ms = "
                         f"{s['overhead_pct']:.1f}% (target <= 10%); client decode {fmt_ms(s['client_decode_ms'])}"
                         f" ms; request {s['request_bytes'] / 1e6:.2f} MB, response "
                         f"{s['response_bytes'] / 1e6:.2f} MB")
        else:
            lines.append(f"service [{_cores_label(cores)}]: {s.get('skipped') or s.get('error')}")
    pl = result["planner"]
    if "planners" in pl:
        lines.append(f"planner ({pl['api']}, mode {pl['mode']}, start {_xyyaw(pl['start'])} -> goal "
                     f"{_xyyaw(pl['goal'])}, {pl['distance_m']:.2f} m apart, on the {pl['workload']['name']} layers):")
        for name, rec in pl["planners"].items():
            if "failed" in rec and not rec.get("times_ms"):
                lines.append(f"  {name}: failed: {rec['failed']}")
                continue
            st = summarize(rec["times_ms"])
            lines.append(f"  {name}: median {fmt_ms(st['median'])} ms [{fmt_ms(st['min'])}..{fmt_ms(st['max'])}]"
                         f", status {rec.get('status')}, cost {rec.get('cost', math.nan):.2f}, "
                         f"{rec.get('waypoints')} waypoints (time_limit {rec['time_limit_s']} s)")
    else:
        lines.append(f"planner: {pl.get('skipped') or pl.get('error')}")
    for s in result["skipped"]:
        lines.append(s)
    lines.append("")

    # targets
    hdr3 = ["target", "limit", f"value ({lab_main})", "result"] + ([f"value ({lab_other})", "result"]
                                                                   if other else []) + ["note"]
    rows3 = []
    for t in targets_main:
        row = [t["target"], f"{'>=' if TARGETS[t['key']].kind == 'min' else '<='} {t['limit']:g} {t['unit']}",
               _fmt_val(t), _mark(t)]
        if other:
            o = next(x for x in result["targets"] if x["cores"] == other and x["key"] == t["key"])
            row += [_fmt_val(o), _mark(o)]
        row.append(t["note"])
        rows3.append(row)
    lines.append("targets (FAIL xK: missed by a factor K):")
    lines.append(format_table(hdr3, rows3, [False, True, True, False] + ([True, False] if other else []) + [False]))
    if result.get("compare"):
        lines.append("")
        lines.append(f"compared with {result['compare']['file']}:")
        for c in result["compare"]["rows"]:
            lines.append(f"  {c['name']}: result {c['result']}, wall {fmt_ms(c['old_ms'])} -> {fmt_ms(c['new_ms'])}"
                         f" ms ({c['speedup']:.2f}x)" if c.get("speedup") else f"  {c['name']}: result {c['result']}")
    lines.append("")
    lines.append(f"finished in {result['elapsed_s']:.0f} s; JSON: {result['json_path']}")
    return "\n".join(lines)


def _probe_txt(child: dict[str, Any]) -> str:
    """The memory probe just before a child and just after it, ns per hop (``bench_probe``): "31-33", or "-"."""
    probe = child.get("memory_probe_ns") or []
    return "-".join(f"{v:.0f}" for v in probe) if probe else "-"


def _short_n(n: float) -> str:
    return f"{n / 1e6:.1f}M" if n >= 950_000 else f"{n / 1e3:.0f}k"


def _xyyaw(p: list[float]) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f}, {math.degrees(p[2]):.0f} deg)"


def _fmt_val(t: dict[str, Any]) -> str:
    v = t["value"]
    if v is None:
        return "-"
    if t["unit"] == "ms":
        return f"{fmt_ms(v)} ms"
    if t["unit"] == "x":
        return f"{v:.2f}x"
    if t["unit"] == "%":
        return f"{v:.1f}%"
    if t["unit"] == "MB":
        return f"{v:.0f} MB"
    return f"{v:.3f}"


def _compare(path: Path, workloads: list[dict[str, Any]], cores: str) -> dict[str, Any]:
    old = json.loads(path.read_text())
    old_by = {w["name"]: w for w in old.get("workloads", [])}
    rows = []
    for w in workloads:
        o = old_by.get(w["name"])
        if not o:
            continue
        od = o.get("results", {}).get(cores, {}).get("digest")
        nd = w.get("results", {}).get(cores, {}).get("digest")
        res = "n/a" if not od or not nd else ("same" if od == nd else
                                              "DIFFERENT (" + ", ".join(k for k in nd if nd[k] != od.get(k)) + ")")
        om, nm = _median(o, cores), _median(w, cores)
        rows.append({"name": w["name"], "result": res, "old_ms": om, "new_ms": nm,
                     "speedup": om / nm if om and nm else None})
    return {"file": str(path), "rows": rows}


# --------------------------------------------------------------------------- main

def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m tests.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=None, help="timed runs per workload (default 5; 3 with --quick)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed warm-up runs per workload (default 1)")
    ap.add_argument("--quick", action="store_true", help="3 runs, no 1M-point case, 1 peer run, shorter child timeout")
    ap.add_argument("--only", default=None, help="comma-separated substrings of workload names to run")
    ap.add_argument("--cores", default="all,1", help="core settings, in order: 'all', '1' (default 'all,1')")
    ap.add_argument("--no-peer", action="store_true", help="do not time open3d's alpha shape")
    ap.add_argument("--peer-runs", type=int, default=None, help="timed peer runs (default 3; 1 with --quick)")
    ap.add_argument("--peer-max-points", type=int, default=None, help="skip the peer above this many voxel points")
    ap.add_argument("--alpha", type=float, default=0.2, help="alpha of the peer's alpha shape [m] (default 0.2)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="an sre.Params value for every analysis (JSON value, e.g. implementation=\"reference\")")
    ap.add_argument("--data-dir", type=Path, default=None, help="real scans (default ../shared/data)")
    ap.add_argument("--timeout-s", type=float, default=None, help="limit per child process [s]")
    ap.add_argument("--no-service", action="store_true")
    ap.add_argument("--no-planner", action="store_true")
    ap.add_argument("--no-map", action="store_true", help="do not time terrain-map updates (tests.bench.bench_map)")
    ap.add_argument("--no-cold", action="store_true", help="do not time fresh processes (tests.bench.bench_cold)")
    ap.add_argument("--no-server", action="store_true",
                    help="do not time requests through real servers (tests.bench.bench_service)")
    ap.add_argument("--allocator", choices=ALLOCATORS, default=ALLOCATORS[0],
                    help="'served' (default): freed memory kept between runs as the service's workers keep it "
                         "between jobs (service.worker.JobMemory); 'glibc': the C allocator's defaults")
    ap.add_argument("--out", type=Path, default=None, help="JSON path (default bench-results/bench.json)")
    ap.add_argument("--compare", type=Path, default=None, help="an earlier bench.json: compare results and times")
    a = ap.parse_args(argv)
    a.runs = a.runs if a.runs is not None else (3 if a.quick else 5)
    a.peer_runs = a.peer_runs if a.peer_runs is not None else (1 if a.quick else 3)
    a.timeout_s = a.timeout_s if a.timeout_s is not None else (QUICK_TIMEOUT_S if a.quick else DEFAULT_TIMEOUT_S)
    if a.runs < 1 or a.warmup < 0 or a.peer_runs < 1:
        ap.error("--runs and --peer-runs must be >= 1, --warmup >= 0")
    a.core_settings = [c.strip() for c in a.cores.split(",") if c.strip()]
    if not a.core_settings or any(c != "all" and not c.isdigit() for c in a.core_settings):
        ap.error(f"--cores must list 'all' and/or core counts, got {a.cores!r}")
    params = {}
    for item in a.param:
        name, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--param must be NAME=VALUE, got {item!r}")
        try:
            params[name] = json.loads(value)
        except json.JSONDecodeError:
            params[name] = value
    a.params = params
    a.params_json = json.dumps(params) if params else None
    return a


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark. Without `argv`, the command line plus ``$SRE_BENCH_ARGS`` (for ``make bench``)."""
    if argv is None:
        import shlex
        argv = sys.argv[1:] + shlex.split(os.environ.get(BENCH_ARGS_ENV, ""))
    opts = _parse(argv)
    started = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    t_start = time.perf_counter()
    root = repo_root()
    out_path = opts.out or root / "bench-results" / "bench.json"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    machine = machine_info()
    _log(f"{machine['nproc']} CPUs, {machine['cpu_model']}; core settings {opts.core_settings}; runs {opts.runs}")

    real, skipped = real_workloads(opts.data_dir or data_dir())
    targets = SCALING_TARGETS[:-1] if opts.quick else SCALING_TARGETS
    workloads = synthetic_workloads() + real + scaling_workloads(targets)
    if opts.quick:
        skipped.append("skipped: scale_1M (--quick)")
    if opts.only:
        names, _ = select_workloads(opts.only, [w.name for w in workloads])  # other keys name parts: map, cold...
        workloads = [w for w in workloads if w.name in names]
    for s in skipped:
        _log(s)

    results: list[dict[str, Any]] = []
    service: dict[str, Any] = {}
    planner: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="sre-bench-") as tmpname:
        tmp = Path(tmpname)
        for w in workloads:
            results.append(_measure_workload(w, tmp, opts))
        service, planner = _service_and_planner(tmp, opts, workloads)

    fits = {}
    for cores in opts.core_settings:
        pts = [(w["n_points"], _median(w, cores)) for w in results if w["group"] == "scaling"]
        pts = [(n, t) for n, t in pts if t]
        fits[cores] = fit_exponent([n for n, _ in pts], [t for _, t in pts]) if len(pts) >= 2 else None
        if fits[cores]:
            fits[cores]["local"] = local_exponents([n for n, _ in pts], [t for _, t in pts])
    target_rows = [t for c in opts.core_settings for t in _evaluate(results, fits, service, c, opts.quick)]
    machine["loadavg_end"] = list(os.getloadavg())
    result = {
        "schema": 1, "started": started, "elapsed_s": time.perf_counter() - t_start, "json_path": str(out_path),
        "args": {"runs": opts.runs, "warmup": opts.warmup, "quick": opts.quick, "peer_runs": opts.peer_runs,
                 "alpha": opts.alpha, "cores": opts.core_settings, "params": opts.params, "only": opts.only,
                 "allocator": opts.allocator},
        "core_settings": opts.core_settings, "machine": machine, "stages": list(STAGES), "workloads": results,
        "scaling_fit": fits, "service": service, "planner": planner, "targets": target_rows, "skipped": skipped,
    }
    sources = {r.get("sre_source") for w in results for r in w.get("results", {}).values()}
    sources |= {service[c].get("sre_source") for c in service} | {planner.get("sre_source")}
    result["sre_sources"] = sorted(s for s in sources if s)
    if opts.compare:
        result["compare"] = _compare(opts.compare, results, opts.core_settings[0])
    text = render(result)
    if not opts.no_map and (not opts.only or "map" in opts.only):
        result["map"] = _map_updates(opts)
        text += "\n\n" + (map_render(result["map"]) if "median_ms" in result["map"] else
                           f"Terrain map update: FAILED {result['map'].get('error')}")
    if not opts.no_server and (not opts.only or "server" in opts.only):
        result["server"] = _child_json(["tests.bench.bench_service", "--json", "--runs", str(max(3, 2 * opts.runs)),
                                        "--warmup", str(max(1, opts.warmup))], "requests through real servers", opts)
        text += "\n\n" + (server_render(result["server"]) if "median_ms" in result["server"] else
                           f"Service, all in: FAILED {result['server'].get('error')}")
    if not opts.no_cold and (not opts.only or "cold" in opts.only):
        result["cold"] = _child_json(["tests.bench.bench_cold", "--json", "--processes", "3"], "cold start", opts)
        text += "\n\n" + (cold_render(result["cold"]) if "first_s" in result["cold"] else
                           f"Cold start: FAILED {result['cold'].get('error')}")
    out_path.write_text(json.dumps(result, indent=1, default=repr))
    print(text)
    return 0


def _map_updates(opts: argparse.Namespace) -> dict[str, Any]:
    """Terrain-map updates (:mod:`tests.bench.bench_map`) in a fresh child process with every core."""
    return _child_json(["tests.bench.bench_map", "--json", "--updates", str(max(3, 2 * opts.runs + 2)),
                        "--allocator", opts.allocator],
                       "terrain map updates", opts)


def _child_json(module_args: list[str], what: str, opts: argparse.Namespace) -> dict[str, Any]:
    """``python -m MODULE ARGS`` in a child process with every core; its JSON, or ``{"error": ...}``."""
    _log(what)
    cmd = [sys.executable, "-m", *module_args]
    try:
        out = subprocess.run(cmd, cwd=repo_root(), env=_child_env("all"), capture_output=True, text=True,
                             timeout=opts.timeout_s, check=True)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        return {"error": f"{type(exc).__name__}: {getattr(exc, 'stderr', '') or exc}"[-2000:]}
    return json.loads(out.stdout)


def _service_and_planner(tmp: Path, opts: argparse.Namespace,
                         workloads: list[Workload]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Service round trip (each core setting) and planner timings on the 30k sweep."""
    import importlib.util

    vlp = next((w for w in synthetic_workloads() if w.name == "vlp16_30k"), None)
    service: dict[str, Any] = {}
    planner: dict[str, Any] = {}
    want_service = not opts.no_service and (not opts.only or "service" in opts.only
                                            or any(w.name == "vlp16_30k" for w in workloads))
    want_planner = not opts.no_planner and (not opts.only or "planner" in opts.only
                                            or any(w.name == "vlp16_30k" for w in workloads))
    if not (want_service or want_planner) or vlp is None:
        why_s = "--no-service" if opts.no_service else "not selected (--only)"
        why_p = "--no-planner" if opts.no_planner else "not selected (--only)"
        return {c: {"skipped": why_s} for c in opts.core_settings}, {"skipped": why_p}
    inp = tmp / "service-vlp16.npz"
    save_input(vlp.build(), inp)
    if want_service:
        if importlib.util.find_spec("api") is None or importlib.util.find_spec("api.codec") is None:
            service = {c: {"skipped": "skipped: api not available"} for c in opts.core_settings}
        else:
            for cores in opts.core_settings:
                r = run_child("service", tmp, cores, opts.timeout_s, input=inp, runs=opts.runs, warmup=opts.warmup,
                              allocator=opts.allocator)
                if "runs" in r:
                    med = {k: summarize([x[k] for x in r["runs"]])["median"] for k in r["runs"][0]}
                    r.update(decode_ms=med["decode"], encode_ms=med["encode"], compute_ms=med["compute"],
                             client_decode_ms=med["client_decode"], response_bytes=med["response_bytes"],
                             overhead_pct=100.0 * (med["decode"] + med["encode"]) / med["compute"],
                             note="(decode+validate+encode) / compute, medians")
                    _log(f"service [{_cores_label(cores)}]: overhead {r['overhead_pct']:.1f}% of compute")
                else:
                    _log(f"service [{_cores_label(cores)}]: FAILED {r.get('error')}")
                service[cores] = r
    else:
        service = {c: {"skipped": "--no-service"} for c in opts.core_settings}
    if want_planner:
        if importlib.util.find_spec("planner_adapters") is None:
            planner = {"skipped": "skipped: planner_adapters not available"}
        else:
            pw = planner_workload()
            pin = tmp / f"{pw.name}.npz"
            save_input(pw.build(), pin)
            r = run_child("planner", tmp, opts.core_settings[0], opts.timeout_s, input=pin, runs=opts.runs,
                          warmup=opts.warmup)
            r["workload"] = {"name": pw.name, "describe": pw.describe}
            pin.unlink(missing_ok=True)
            if "error" in r and "planner_adapters.plan" in r["error"] and "ModuleNotFound" in r["error"]:
                r = {"skipped": "skipped: planner_adapters.plan not available"}
            planner = r
            _log(f"planner: {'done' if 'planners' in r else r.get('skipped') or r.get('error')}")
    else:
        planner = {"skipped": "--no-planner"}
    inp.unlink(missing_ok=True)
    return service, planner
