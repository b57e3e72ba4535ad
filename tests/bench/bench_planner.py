"""Planner benchmark: A* before/after and replanning, on the issue's lattice (BENCHMARKS.md, "Planning").

``python -m tests.bench.bench_planner [--quick] [--out FILE]``. One process, everything
measured back to back in the same run, each figure a median over its repeats:

1. **One-shot plan** on 200 x 200 cells at 0.1 m, 16 yaw bins, 2 modes (1.28 M states;
   ``tests.planner_adapters.test_astar.terrain_layers``): ``plan(..., options={"implementation":
   "reference"})`` (the csgraph A*, the code before) against the default numba A*, over
   seeded start/goal pairs 10-25 m apart, on two maps: ``same_costs`` (walk and crawl
   cost alike) and ``mode_costs`` (the crawl cost an independent field). Same optimum
   checked on every pair.
2. **Replanning** (:class:`planner_adapters.Replanner`), three scenes of 20 map updates each;
   per update: the robot walks 0.5 m along its last plan, the map changes, then
   ``update(new map)`` + ``plan(new start)`` is timed against a fresh numba A*
   (``plan(new map, ...)``) on the same map, and their costs are compared:

   - ``local``: a post (disc, radius 2-4 cells) appears on the path 1-4 m ahead of the
     robot, or the last one disappears, and the cost of a 1 x 1 m patch changes;
   - ``rolling``: a 200 x 200 window of a 40 x 40 m world, re-centred on the robot (the
     origin moves by whole cells), with the same local changes;
   - ``jitter`` (a fused map's noise): every cell within 3 m of the robot gets a new cost
     (+-0.02), with the same local changes;
   - ``modes``: the crawl cost an independent field and switching free (``switch_cost=0``),
     so the heuristic relaxes over modes and a fresh search expands ~10-20k states; the
     same local changes.

Timings in ms: wall clock (the targets' figure) and, beside it, the process's CPU time,
which other processes on a shared machine do not inflate (``cpu/wall`` well below 1 means
the run waited for a core). Not part of ``make test`` (pytest does not collect ``tests/bench``).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from planner_adapters import Replanner, plan, read_answer
from tests.planner_adapters.test_astar import answer, terrain_layers

RES_M = 0.1
WINDOW = 200
STEP_M = 0.5


_CPU_MS: list[float] = []      # process CPU time of the last _ms call [ms] (unaffected by other processes' load)


def _ms(fn: Callable[[], Any]) -> tuple[float, Any]:
    """Wall time of ``fn()`` [ms] and its result; its CPU time goes to ``_CPU_MS[-1]``."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    wall = (time.perf_counter() - t0) * 1e3
    _CPU_MS.append((time.process_time() - c0) * 1e3)
    return wall, out


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values)
    return {"n": int(a.size), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "min": float(a.min()), "max": float(a.max())}


def _pose(grid: Any, i: int, j: int, k: int = 0) -> tuple[float, float, float]:
    x, y = grid.centres([i], [j])[0]
    return float(x), float(y), 2 * math.pi * k / grid.yaw_bins


def _pairs(ans: dict, n: int, rng: np.random.Generator) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    """Seeded (start, goal) poses on walkable cells (bin 0), 10-25 m apart."""
    g = read_answer(ans)
    cells = np.argwhere(g.feasible[0].all(axis=0))
    out = []
    while len(out) < n:
        a, b = cells[rng.choice(len(cells), 2, replace=False)]
        if 10.0 <= RES_M * math.hypot(*(a - b)) <= 25.0:
            out.append((_pose(g, *a), _pose(g, *b)))
    return out


def _crawl_cost(rows: int, seed: int) -> np.ndarray:
    """A smooth cost field in [0, 0.9] independent of the walking one (the modes' costs differ)."""
    from scipy.ndimage import gaussian_filter
    c = gaussian_filter(np.random.default_rng(1000 + seed).random((rows, rows)), 3)
    return 0.9 * (c - c.min()) / (c.max() - c.min())


def one_shot(quick: bool) -> dict[str, Any]:
    """Reference against fast A* on two maps: the modes' costs equal, and the crawl cost independent."""
    feasible, cost = terrain_layers(WINDOW, WINDOW, seed=0)
    out: dict[str, Any] = {}
    for name, crawl in (("same_costs", cost["crawl"]), ("mode_costs", _crawl_cost(WINDOW, 0))):
        ans = answer(feasible, {"walk": cost["walk"], "crawl": crawl}, resolution=RES_M, modes=["walk", "crawl"])
        plan(ans, (2.05, 2.05, 0.0), (3.05, 2.05, 0.0))                   # compile / load the kernels
        rng = np.random.default_rng(1)
        rows: dict[str, list[float]] = {"reference": [], "fast": [], "cpu reference": [], "cpu fast": []}
        settled: list[int] = []
        worst = 0.0
        for start, goal in _pairs(ans, 3 if quick else 6, rng):
            costs = {}
            for _ in range(1 if quick else 2):
                for impl in ("reference", "fast"):
                    ms, p = _ms(lambda: plan(ans, start, goal, options={"implementation": impl}))
                    rows[impl].append(ms)
                    rows[f"cpu {impl}"].append(_CPU_MS[-1])
                    costs[impl] = p.stats.get("lattice_cost", math.inf)
                    if impl == "fast":
                        settled.append(p.stats["settled"])
            worst = max(worst, abs(costs["fast"] - costs["reference"]) / max(1.0, costs["reference"]))
        r = {k: _stats(v) for k, v in rows.items()}
        r["speedup"] = r["reference"]["median"] / r["fast"]["median"]
        r["max_rel_cost_diff"] = worst
        r["fast_settled_median"] = float(np.median(settled))
        out[name] = r
    return out


class _World:
    """A 40 x 40 m world (or the 20 x 20 m window alone) and its changes over time."""

    def __init__(self, rows: int, seed: int, mode_costs: bool = False) -> None:
        self.feasible, self.cost = terrain_layers(rows, rows, seed=seed, clear=((10, 40), (rows - 40, rows - 10)))
        if mode_costs:
            self.cost["crawl"] = _crawl_cost(rows, seed)
        self.base = {m: f.copy() for m, f in self.feasible.items()}
        self.post: tuple[int, int, int] | None = None

    def set_post(self, ci: int, cj: int, radius: int) -> None:
        yy, xx = np.ogrid[:self.feasible["walk"].shape[1], :self.feasible["walk"].shape[2]]
        disc = (yy - ci) ** 2 + (xx - cj) ** 2 <= radius ** 2
        for m in self.feasible:
            self.feasible[m][:, disc] = False
        self.post = (ci, cj, radius)

    def clear_post(self) -> None:
        for m in self.feasible:
            self.feasible[m][...] = self.base[m]
        self.post = None

    def answer(self, i0: int, j0: int) -> dict:
        sl = (slice(i0, i0 + WINDOW), slice(j0, j0 + WINDOW))
        f = {m: v[:, sl[0], sl[1]] for m, v in self.feasible.items()}
        c = {m: v[sl] for m, v in self.cost.items()}
        return answer(f, c, resolution=RES_M, origin=(j0 * RES_M, i0 * RES_M), modes=["walk", "crawl"])


def _free_near(world: _World, x: float, y: float) -> tuple[float, float, float]:
    """The centre of the walkable cell (every bin, both modes) nearest to (x, y), heading 0."""
    free = world.feasible["walk"].all(axis=0) & world.feasible["crawl"].all(axis=0)
    cells = np.argwhere(free)
    i, j = cells[np.argmin(np.hypot(cells[:, 0] * RES_M - y, cells[:, 1] * RES_M - x))]
    return (j + 0.5) * RES_M, (i + 0.5) * RES_M, 0.0


def replanning(scene: str, steps: int, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    rolling = scene == "rolling"
    world = _World(400 if rolling else WINDOW, seed, mode_costs=scene == "modes")
    kw = {"switch_cost": 0.0} if scene == "modes" else {}
    rows = world.feasible["walk"].shape[1]
    start_w = (2.05, 2.05, 0.0)
    goal_w = ((rows - 25) * RES_M + 0.05, (rows - 25) * RES_M + 0.05, 0.0)

    def window_at(x: float, y: float) -> tuple[int, int]:
        if not rolling:
            return 0, 0
        i = int(round(y / RES_M)) - WINDOW // 2
        j = int(round(x / RES_M)) - WINDOW // 2
        return int(np.clip(i, 0, rows - WINDOW)), int(np.clip(j, 0, rows - WINDOW))

    if rolling:   # start mid-world, the goal 9 m ahead (inside every window on the way)
        start_w = _free_near(world, 12.0, 12.0)
        goal_w = _free_near(world, start_w[0] + 9.0, start_w[1] + 4.0)
    i0, j0 = window_at(*start_w[:2])
    ans = world.answer(i0, j0)
    rp = Replanner(ans, goal_w, **kw)
    first_ms, p = _ms(lambda: rp.plan(start_w))
    fresh_first_ms, q = _ms(lambda: plan(ans, start_w, goal_w, **kw))
    times: dict[str, list[float]] = {"update": [], "plan": [], "update+plan": [], "fresh": [], "cpu update+plan": [],
                                     "cpu fresh": []}
    pops, touched, settled, reused, worst = [], [], [], 0, 0.0
    start = start_w
    for step in range(steps):
        if not p.solved:
            break
        # walk STEP_M along the last plan
        d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p.waypoints[:, :2], axis=0).T))])
        q_idx = int(np.searchsorted(d, STEP_M))
        if q_idx >= len(p.waypoints) - 3:
            break
        start = tuple(float(v) for v in p.waypoints[q_idx])
        # change the map: a post on the path ahead, or the last one gone; a cost patch
        if world.post is None:
            ahead = p.waypoints[min(len(p.waypoints) - 1, q_idx + int(rng.integers(10, 40))), :2]
            ci, cj = int(ahead[1] / RES_M), int(ahead[0] / RES_M)
            gi, gj = int(goal_w[1] / RES_M), int(goal_w[0] / RES_M)
            if max(abs(ci - gi), abs(cj - gj)) > 8:
                world.set_post(ci, cj, int(rng.integers(2, 5)))
        else:
            world.clear_post()
        pi, pj = int(rng.integers(0, rows - 10)), int(rng.integers(0, rows - 10))
        for m in world.cost:
            world.cost[m][pi:pi + 10, pj:pj + 10] = rng.uniform(0.0, 0.9)
        if scene == "jitter":
            yy, xx = np.ogrid[:rows, :rows]
            near = (yy * RES_M - start[1]) ** 2 + (xx * RES_M - start[0]) ** 2 <= 3.0 ** 2
            for m in world.cost:
                world.cost[m][near] = np.clip(world.cost[m][near] + rng.uniform(-0.02, 0.02, int(near.sum())), 0, 0.9)
        i0, j0 = window_at(*start[:2])
        ans = world.answer(i0, j0)
        t_up, change = _ms(lambda: rp.update(ans))
        t_plan, p = _ms(lambda: rp.plan(start))
        times["cpu update+plan"].append(_CPU_MS[-2] + _CPU_MS[-1])
        t_fresh, q = _ms(lambda: plan(ans, start, goal_w, **kw))
        times["cpu fresh"].append(_CPU_MS[-1])
        times["update"].append(t_up)
        times["plan"].append(t_plan)
        times["update+plan"].append(t_up + t_plan)
        times["fresh"].append(t_fresh)
        reused += bool(change.reused)
        pops.append(p.stats.get("pops", 0))
        touched.append(change.touched_states)
        settled.append(q.stats.get("settled", 0))
        if p.status != q.status:
            raise AssertionError(f"{scene} step {step}: replanner {p.status}, fresh A* {q.status}")
        if p.solved:
            worst = max(worst, abs(p.cost - q.cost) / max(1.0, q.cost))
    out: dict[str, Any] = {k: _stats(v) for k, v in times.items() if v}
    out.update(first_plan_ms=first_ms, fresh_first_ms=fresh_first_ms, updates=len(times["fresh"]), reused=reused,
               pops_median=float(np.median(pops)) if pops else 0.0,
               touched_median=float(np.median(touched)) if touched else 0.0,
               fresh_settled_median=float(np.median(settled)) if settled else 0.0, max_rel_cost_diff=worst)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer pairs and updates")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    opts = ap.parse_args(argv)
    steps = 8 if opts.quick else 20
    t0 = time.perf_counter()
    result: dict[str, Any] = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                                          "load_avg": list(Path("/proc/loadavg").read_text().split()[:3])
                                          if Path("/proc/loadavg").exists() else None}}
    result["one_shot"] = one_shot(opts.quick)
    result["replan"] = {scene: replanning(scene, steps, seed)
                        for seed, scene in enumerate(("local", "rolling", "jitter", "modes"))}
    result["wall_s"] = time.perf_counter() - t0
    for name, o in result["one_shot"].items():
        print(f"one-shot A*, 200 x 200 x 16 x 2 (1.28 M states), {name}, {o['fast']['n']} plans each, ms:")
        print(f"  reference (csgraph, before)  median {o['reference']['median']:8.1f}  p90 {o['reference']['p90']:8.1f}"
              f"  CPU {o['cpu reference']['median']:8.1f}")
        print(f"  fast (numba, now)            median {o['fast']['median']:8.1f}  p90 {o['fast']['p90']:8.1f}"
              f"  CPU {o['cpu fast']['median']:8.1f}"
              f"   speed-up {o['speedup']:.0f}x, settled {o['fast_settled_median']:.0f},"
              f" max cost difference {o['max_rel_cost_diff']:.1e} (relative)")
    print("replanning (Replanner.update + plan) against a fresh fast A* on the same map, ms:")
    for scene, r in result["replan"].items():
        if "update+plan" not in r:
            print(f"  {scene:8s} no update ran")
            continue
        u, f = r["update+plan"], r["fresh"]
        print(f"  {scene:8s} update+plan median {u['median']:6.1f} p90 {u['p90']:6.1f} max {u['max']:6.1f}"
              f"  (update {r['update']['median']:.1f}, plan {r['plan']['median']:.1f})"
              f" | fresh A* median {f['median']:6.1f} | CPU {r['cpu update+plan']['median']:.1f} vs"
              f" {r['cpu fresh']['median']:.1f} | {r['reused']}/{r['updates']} reused,"
              f" pops {r['pops_median']:.0f} (A* settles {r['fresh_settled_median']:.0f}),"
              f" touched {r['touched_median']:.0f}, first plan {r['first_plan_ms']:.1f}"
              f" (A* {r['fresh_first_ms']:.1f}), max cost difference {r['max_rel_cost_diff']:.1e}")
    print(f"wall {result['wall_s']:.0f} s; load average at start {result['machine']['load_avg']}")
    if opts.out:
        opts.out.parent.mkdir(parents=True, exist_ok=True)
        opts.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
