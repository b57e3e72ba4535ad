"""``python -m tests.bench.bench_cold``: what a fresh process pays before its first answer.

Workload: the 30k-point VLP-16-like sweep of the enclosed mixed scene (``vlp16_30k`` of the main
benchmark), cast once in this process and saved as ``.npy`` (sensor frame) next to its mount.

- **first analysis**: a fresh interpreter imports ``sre``, loads the array and times its first
  ``sre.analyze`` (default grid, default robot), then ``--warm`` more on the same points; the ratio
  first / median(warm) says what the first call pays (numba's machine code loaded from its cache,
  lazily imported modules, first-touch allocations). Repeated in ``--processes`` fresh interpreters.
- **the CLI, all in**: the wall time of ``sre analyze FILE.npy --sensor-to-base 0,0,1.7,0,0,0`` from the
  shell (interpreter start, imports, the analysis, the report), median of ``--cli-runs``.

Both run after ``scripts/precompile.py`` (as ``make setup`` leaves a checkout), so numba's cache
is warm on disk and the kernels are built ahead of time where a C compiler was there
(:mod:`sre._numba`): this measures a cold *process*, not a first compile. Each is measured
twice, alternating: with the kernels as installed (the ahead-of-time build when there is one)
and with ``SRE_KERNELS=jit`` (numba's JIT, loading its cache: the peer, and what a machine
without a compiler gets).

Targets (the performance issue): first analysis <= 2x warm; ``sre analyze FILE`` <= 1.5 s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "measure", "render", "FIRST_OVER_WARM_TARGET", "CLI_TARGET_S"]

FIRST_OVER_WARM_TARGET = 2.0
CLI_TARGET_S = 1.5

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import sre
t_import = time.perf_counter() - t0
pts = np.load(sys.argv[1])
mount = json.loads(sys.argv[2])
t1 = time.perf_counter()
first = sre.analyze(pts, sensor_to_base=mount)
t_first = time.perf_counter() - t1
warm = []
for _ in range(int(sys.argv[3])):
    t = time.perf_counter()
    sre.analyze(pts, sensor_to_base=mount)
    warm.append(time.perf_counter() - t)
from sre._numba import kernel_status
print(json.dumps({"import_s": t_import, "first_s": t_first, "warm_s": warm,
                  "first_stages_ms": first.timings_ms, "mode": first.recommended_mode,
                  "kernels": kernel_status(), "numba_imported": "numba" in sys.modules}))
"""


def _sweep(tmp: Path) -> tuple[Path, dict[str, Any], int]:
    from .bench_workloads import synthetic_workloads

    w = next(w for w in synthetic_workloads() if w.name == "vlp16_30k")
    prepared = w.build()
    T = np.asarray(prepared.sensor_to_base, dtype=np.float64)
    if not np.allclose(T[:3, :3], np.eye(3)):
        raise RuntimeError("the benchmark's sweep is expected level (a pure lift)")
    path = tmp / "vlp16_30k.npy"
    np.save(path, np.ascontiguousarray(prepared.points, dtype=np.float32))
    mount = {"position": T[:3, 3].tolist(), "rpy": [0.0, 0.0, 0.0]}
    return path, mount, int(prepared.points.shape[0])


def measure(processes: int = 3, warm: int = 5, cli_runs: int = 3) -> dict[str, Any]:
    """Time `processes` fresh interpreters' first and warm analyses, and `cli_runs` CLI calls, per kernel build.

    The top-level figures are the kernels as installed; ``jit`` holds the same with SRE_KERNELS=jit.
    """
    base = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    base.pop("SRE_KERNELS", None)
    envs = {"installed": base, "jit": {**base, "SRE_KERNELS": "jit"}}
    runs: dict[str, list] = {k: [] for k in envs}
    cli_s: dict[str, list] = {k: [] for k in envs}
    with tempfile.TemporaryDirectory(prefix="sre-bench-cold-") as name:
        path, mount, n = _sweep(Path(name))
        for _ in range(processes):
            for k, env in envs.items():
                out = subprocess.run([sys.executable, "-c", _CHILD, str(path), json.dumps(mount), str(warm)],
                                     capture_output=True, text=True, env=env, timeout=300, check=True)
                runs[k].append(json.loads(out.stdout))
        sre_bin = Path(sys.executable).with_name("sre")
        z = mount["position"][2]
        cli = [str(sre_bin), "analyze", str(path), "--sensor-to-base", f"0,0,{z},0,0,0"]
        for _ in range(cli_runs):
            for k, env in envs.items():
                t = time.perf_counter()
                subprocess.run(cli, capture_output=True, text=True, env=env, timeout=300, check=True)
                cli_s[k].append(time.perf_counter() - t)

    def summary(rs: list, cs: list) -> dict[str, Any]:
        first = statistics.median(r["first_s"] for r in rs)
        warm_med = statistics.median(s for r in rs for s in r["warm_s"])
        return {"import_s": statistics.median(r["import_s"] for r in rs), "first_s": first, "warm_s": warm_med,
                "first_over_warm": first / warm_med, "first_stages_ms": rs[len(rs) // 2]["first_stages_ms"],
                "cli_s": statistics.median(cs), "cli_runs_s": cs, "kernels": rs[0]["kernels"],
                "numba_imported": any(r["numba_imported"] for r in rs)}

    return {"points": n, "processes": processes, **summary(runs["installed"], cli_s["installed"]),
            "jit": summary(runs["jit"], cli_s["jit"]), "cli": " ".join(["sre", "analyze", "FILE.npy"] + cli[3:]),
            "targets": {"first_over_warm": FIRST_OVER_WARM_TARGET, "cli_s": CLI_TARGET_S}}


def render(r: dict[str, Any]) -> str:
    ok = lambda met: "met" if met else "**not met**"   # noqa: E731
    stages = ", ".join(f"{k} {v:.0f}" for k, v in r["first_stages_ms"].items() if k != "total" and v >= 5)
    j = r.get("jit") or r
    build = "ahead of time" if r.get("kernels", {}).get("aot") else f"JIT ({r.get('kernels', {}).get('reason', '?')})"
    return "\n".join([
        f"Cold start ({r['points']:,d}-point sweep, {r['processes']} fresh processes each; kernels as installed: "
        f"{build}; peer: SRE_KERNELS=jit, numba's cache on disk)",
        "",
        "| what | installed | SRE_KERNELS=jit | target | |",
        "| --- | --- | --- | --- | --- |",
        f"| `import sre` | {r['import_s'] * 1e3:.0f} ms | {j['import_s'] * 1e3:.0f} ms | | |",
        f"| first `sre.analyze` / warm median | {r['first_s'] * 1e3:.0f} / {r['warm_s'] * 1e3:.0f} ms = "
        f"{r['first_over_warm']:.2f}x | {j['first_s'] * 1e3:.0f} / {j['warm_s'] * 1e3:.0f} ms = "
        f"{j['first_over_warm']:.2f}x | <= {FIRST_OVER_WARM_TARGET:.0f}x | "
        f"{ok(r['first_over_warm'] <= FIRST_OVER_WARM_TARGET)} |",
        f"| `{r['cli']}`, wall, all in | {r['cli_s']:.2f} s | {j['cli_s']:.2f} s | <= {CLI_TARGET_S} s | "
        f"{ok(r['cli_s'] <= CLI_TARGET_S)} |",
        "",
        f"First call's stages over 5 ms, installed [ms]: {stages}; numba imported: "
        f"{'yes' if r.get('numba_imported') else 'no'}",
    ])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench.bench_cold", description=__doc__.splitlines()[0])
    ap.add_argument("--processes", type=int, default=3)
    ap.add_argument("--warm", type=int, default=5, help="warm analyses per process after the first")
    ap.add_argument("--cli-runs", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="print the result as JSON instead of the table")
    a = ap.parse_args(argv)
    r = measure(a.processes, a.warm, a.cli_runs)
    print(json.dumps(r) if a.json else render(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
