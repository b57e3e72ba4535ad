"""The incremental replanner (planner_adapters.replan): D* Lite against fresh optimal searches.

After every seeded map change (cells turning lethal, turning free, costs changing, the window
rolling by whole cells) the repaired search must give the optimum of a fresh search on the new
map: the loop-built lattice searched by ``scipy.sparse.csgraph`` (the proof of test_astar), and
the fresh A* of ``plan``. The repair must really be a repair (``stats["reused"]``), and do
less work than a fresh search where the change is far from the path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path

from planner_adapters import MapChange, Replanner, path_is_feasible, plan, read_answer
from planner_adapters.replan import DEFAULT_REFRESH_FRACTION
from sre.errors import InvalidInputError, InvalidParameterError

from .test_astar import answer, crawl_gap_answer, issue_lattice_answer, naive_graph

RES = 0.5
MODES = ("walk", "crawl")


class Map:
    """A seeded window of per-mode (K, R, C) feasibility and (R, C) cost, and its changes."""

    def __init__(self, seed: int, rows: int = 9, cols: int = 10, K: int = 4) -> None:
        self.rng = np.random.default_rng(seed)
        self.K, self.rows, self.cols = K, rows, cols
        self.feasible = {m: self.rng.random((K, rows, cols)) < 0.85 for m in MODES}
        self.cost = {m: self.rng.uniform(0.0, 0.9, (rows, cols)) for m in MODES}
        self.origin = np.zeros(2)

    def answer(self) -> dict:
        return answer(self.feasible, self.cost, resolution=RES, origin=tuple(self.origin), modes=MODES)

    def pose(self, i: int, j: int, k: int) -> tuple[float, float, float]:
        """Centre of cell (i, j), heading bin k (so the lattice cost is the plan's cost)."""
        return (float(self.origin[0] + (j + 0.5) * RES), float(self.origin[1] + (i + 0.5) * RES),
                float(2 * math.pi * k / self.K))

    def lethal(self, size: int = 2) -> None:
        """A square of cells gets cost 1 (lethal) in every mode: nothing stands there."""
        i, j = self.rng.integers(0, [self.rows, self.cols])
        for m in MODES:
            self.cost[m][i:i + size, j:j + size] = 1.0

    def free(self, size: int = 2) -> None:
        """A square of cells becomes standable in every mode and bin, at a new cost."""
        i, j = self.rng.integers(0, [self.rows, self.cols])
        for m in MODES:
            self.feasible[m][:, i:i + size, j:j + size] = True
            self.cost[m][i:i + size, j:j + size] = self.rng.uniform(0.0, 0.5)

    def recost(self, size: int = 3) -> None:
        i, j = self.rng.integers(0, [self.rows, self.cols])
        m = MODES[int(self.rng.integers(2))]
        self.cost[m][i:i + size, j:j + size] = self.rng.uniform(0.0, 0.9, self.cost[m][i:i + size, j:j + size].shape)

    def roll(self, di: int, dj: int) -> None:
        """The window moves by (di, dj) cells: new (i, j) = old (i + di, j + dj); new cells are random."""
        R, C = self.rows, self.cols
        self.origin = self.origin + RES * np.array([dj, di])
        src = (slice(max(0, di), R - max(0, -di)), slice(max(0, dj), C - max(0, -dj)))
        dst = (slice(max(0, -di), R - max(0, di)), slice(max(0, -dj), C - max(0, dj)))
        for m in MODES:
            f = self.rng.random(self.feasible[m].shape) < 0.85
            c = self.rng.uniform(0.0, 0.9, (R, C))
            f[:, dst[0], dst[1]] = self.feasible[m][:, src[0], src[1]]
            c[dst] = self.cost[m][src]
            self.feasible[m], self.cost[m] = f, c


def csgraph_optimum(ans, start, goal, model) -> float:
    """The optimum on the loop-built lattice (any start and goal mode feasible there)."""
    g = read_answer(ans)
    M, K, R, C = g.feasible.shape
    A = naive_graph(g, model)
    (si,), (sj,) = g.cells([start[:2]])
    (gi,), (gj,) = g.cells([goal[:2]])
    sk, gk = int(g.bins(start[2])), int(g.bins(goal[2]))
    src = [((m * K + sk) * R + si) * C + sj for m in range(M) if g.feasible[m, sk, si, sj]]
    dst = [((m * K + gk) * R + gi) * C + gj for m in range(M) if g.feasible[m, gk, gi, gj]]
    if not src or not dst:
        return math.nan
    return float(shortest_path(A, method="D", indices=src)[:, dst].min())


def check_against_fresh(rp: Replanner, ans, start, goal, kw) -> tuple:
    """The replanner's plan equals csgraph's optimum and a fresh A*'s; its path is valid."""
    p = rp.plan(start)
    q = plan(ans, start, goal, **kw)
    assert p.status == q.status, (p.status, q.status, p.stats)
    if p.solved:
        model = rp.model
        best = csgraph_optimum(ans, start, goal, model)
        assert p.stats["lattice_cost"] == pytest.approx(best, rel=1e-9, abs=1e-9)
        assert p.cost == pytest.approx(q.cost, rel=1e-9, abs=1e-9)
        assert path_is_feasible(ans, p.waypoints, p.modes)
        assert p.planner == "dstar_lite"
    return p, q


MODELS = [dict(cost_weight=2.0, turn_cost=0.2, switch_cost=0.5),
          dict(cost_weight=4.0, turn_cost=0.0, switch_cost=0.0),          # free moves: the cost floor
          dict(cost_weight=1.0, turn_cost=0.3, switch_cost=math.inf),
          dict(cost_weight=0.0, turn_cost=0.05, switch_cost=1.0)]


@pytest.mark.parametrize("seed", range(16))
def test_repaired_search_equals_a_fresh_optimal_one_over_random_local_changes(seed):
    m = Map(seed)
    kw = MODELS[seed % len(MODELS)]
    gi, gj = (int(v) for v in m.rng.integers(0, [m.rows, m.cols]))
    for mode in MODES:                                    # the goal's cell starts standable
        m.feasible[mode][:, gi, gj] = True
    goal = m.pose(gi, gj, 0)
    ans = m.answer()
    rp = Replanner(ans, goal, refresh_fraction=1.0, **kw)
    solved = reused = 0
    for step in range(8):
        g = read_answer(ans)
        cells = np.argwhere(g.feasible.any(axis=(0, 1)))
        si, sj = cells[m.rng.integers(len(cells))]
        start = m.pose(si, sj, int(m.rng.integers(m.K)))
        p, _ = check_against_fresh(rp, ans, start, goal, kw)
        solved += p.solved
        reused += bool(p.stats.get("reused"))
        (m.lethal, m.free, m.recost)[step % 3]()
        if step % 4 == 3:                                 # two updates between plans
            rp.update(m.answer())
            m.lethal(1)
        ans = m.answer()
        change = rp.update(ans)
        assert isinstance(change, MapChange) and change.shift_cells == (0, 0)
        assert change.reused or change.reason in ("the modes feasible on the goal changed", "first plan")
    assert solved >= 3 and reused >= 3


@pytest.mark.parametrize("seed", range(8))
def test_repaired_search_equals_a_fresh_one_when_the_window_rolls(seed):
    m = Map(100 + seed, rows=10, cols=11)
    kw = MODELS[seed % len(MODELS)]
    for mode in MODES:                                    # the goal's cell stays standable
        m.feasible[mode][:, 5, 5] = True
        m.cost[mode][5, 5] = 0.1
    goal = m.pose(5, 5, 0)
    ans = m.answer()
    rp = Replanner(ans, goal, refresh_fraction=1.0, **kw)
    shifted = 0
    for step in range(8):
        g = read_answer(ans)
        cells = np.argwhere(g.feasible[:, 0].any(axis=0))
        si, sj = cells[m.rng.integers(len(cells))]
        check_against_fresh(rp, ans, (float(g.centres([si], [sj])[0, 0]), float(g.centres([si], [sj])[0, 1]), 0.0),
                            goal, kw)
        di, dj = (int(v) for v in m.rng.integers(-2, 3, 2))
        gi, gj = read_answer(ans).cells([goal[:2]])
        if not (2 <= gi[0] - di < m.rows - 2 and 2 <= gj[0] - dj < m.cols - 2):
            di = dj = 0
        m.roll(di, dj)
        if step % 2:
            m.lethal()
        gi, gj = gi[0] - di, gj[0] - dj
        for mode in MODES:                                # keep the goal standable, so every update repairs
            m.feasible[mode][:, gi, gj] = True
            m.cost[mode][gi, gj] = 0.1
        ans = m.answer()
        change = rp.update(ans)
        assert change.shift_cells == (di, dj)
        assert change.reused or change.reason == "first plan"
        shifted += change.reused and (di, dj) != (0, 0)
    assert shifted >= 3


def test_a_far_change_is_repaired_with_few_expansions():
    """On the issue's lattice, a post far behind the start changes no cost-to-goal the plan needs:
    the repair pops a handful of states where a fresh search expands hundreds."""
    ans = issue_lattice_answer()
    rp = Replanner(ans, (18.05, 18.05, 0.0))
    first = rp.plan((10.05, 10.05, 0.0))
    assert first.solved and first.stats["pops"] > 300
    layers = {k: v.copy() for k, v in ans["layers"].items()}
    layers["feasible/walk"][:, 20:24, 20:24] = 0            # 8 m behind the start, off the path
    layers["feasible/crawl"][:, 20:24, 20:24] = 0
    change = rp.update({**ans, "layers": layers})
    assert change.reused and change.changed_cells == 16
    again = rp.plan((10.05, 10.05, 0.0))
    assert again.stats["reused"] and again.stats["pops"] < 20
    assert again.cost == pytest.approx(first.cost, rel=1e-12)


def test_a_blocked_path_is_replanned_around_the_block():
    ans = issue_lattice_answer()
    start, goal = (4.05, 10.05, 0.0), (16.05, 10.05, 0.0)
    rp = Replanner(ans, goal)
    p = rp.plan(start)
    layers = {k: v.copy() for k, v in ans["layers"].items()}
    on_path = p.waypoints[len(p.waypoints) // 2, :2]
    i, j = int(on_path[1] / 0.1), int(on_path[0] / 0.1)
    for mode in MODES:
        layers[f"cost/{mode}"][i - 3:i + 4, j - 3:j + 4] = 1.0          # lethal
    new = {**ans, "layers": layers}
    assert rp.update(new).reused
    q = rp.plan(start)
    fresh = plan(new, start, goal)
    assert q.stats["reused"] and q.cost == pytest.approx(fresh.cost, rel=1e-9) and q.cost > p.cost
    assert path_is_feasible(new, q.waypoints, q.modes)


# --------------------------------------------------------------------------- when it starts afresh

def small():
    m = Map(7)
    for mode in MODES:
        m.feasible[mode][:, 4, 4] = True
        m.cost[mode][4, 4] = 0.1
    return m, m.pose(4, 4, 0)


@pytest.mark.parametrize("change, reason", [
    (lambda a: {**a, "grid": {**a["grid"], "resolution": 0.6}}, "the resolution changed"),
    (lambda a: {**a, "grid": {**a["grid"], "origin": [0.1, 0.0]}}, "the origin moved by a fraction of a cell"),
    (lambda a: {**a, "grid": {**a["grid"], "frame": "odom"}}, "the frame changed"),
])
def test_a_change_of_geometry_starts_afresh(change, reason):
    m, goal = small()
    ans = m.answer()
    rp = Replanner(ans, goal)
    start = m.pose(1, 1, 0)
    assert rp.plan(start).stats["reused"] is False
    report = rp.update(change(ans))
    assert not report.reused and report.reason.startswith(reason)
    p = rp.plan(start)
    assert p.stats["reused"] is False and p.stats["fresh_reason"].startswith(reason)
    q = plan(change(ans), start, goal)
    assert p.status == q.status and (not p.solved or p.cost == pytest.approx(q.cost, rel=1e-9))


def test_a_roll_by_the_whole_window_starts_afresh():
    m, goal = small()
    ans = m.answer()
    rp = Replanner(ans, goal)
    rp.plan(m.pose(1, 1, 0))
    report = rp.update({**ans, "grid": {**ans["grid"], "origin": [5.0, 0.0]}})
    assert not report.reused and report.reason == "the origin moved by the whole window (0, 10 cells)"
    assert rp.plan((5.25, 0.25, 0.0)).status == "invalid_goal"        # the goal is behind


def test_a_large_change_runs_a_star_then_a_small_one_rebuilds_the_search():
    """Past refresh_fraction the next plan is a plain A* (no search kept); the next small change
    builds D* Lite's search afresh, and the one after is repaired. Every plan is the optimum."""
    m, goal = small()
    rp = Replanner(m.answer(), goal, refresh_fraction=0.5)
    start = m.pose(1, 1, 0)
    assert rp.plan(start).stats["search"] == "dstar_lite fresh"
    searches = []
    for cols in (slice(0, 7), slice(0, 7), slice(9, 10), slice(9, 10)):   # 80 %, 80 %, 20 %, 20 % of the cells
        for mode in MODES:
            m.cost[mode][:, cols] = m.rng.uniform(0.0, 0.9)
        report = rp.update(m.answer())
        p = rp.plan(start)
        q = plan(m.answer(), start, goal)
        assert p.status == q.status and (not p.solved or p.cost == pytest.approx(q.cost, rel=1e-9))
        searches.append((report.reused, p.stats["search"]))
    assert searches == [(False, "astar"), (False, "astar"), (False, "dstar_lite fresh"), (True, "dstar_lite repair")]
    assert DEFAULT_REFRESH_FRACTION == 0.02


def test_the_goal_leaving_the_window_fails_cleanly_until_it_is_back():
    m, goal = small()
    rp = Replanner(m.answer(), goal, refresh_fraction=1.0)
    assert rp.plan(m.pose(1, 1, 0)).solved
    m.roll(0, 6)                                   # the goal's column is now outside (x < origin)
    report = rp.update(m.answer())
    assert not report.reused and report.reason == "the goal is outside the grid"
    assert rp.plan(m.pose(1, 1, 0)).status == "invalid_goal"
    m.roll(0, -6)
    for mode in MODES:
        m.feasible[mode][:, 4, 4] = True
    rp.update(m.answer())
    p = rp.plan(m.pose(1, 1, 0))
    assert p.status == plan(m.answer(), m.pose(1, 1, 0), goal).status and p.stats["reused"] is False


def test_the_goal_turning_lethal_gives_invalid_goal_then_recovers():
    m, goal = small()
    rp = Replanner(m.answer(), goal, refresh_fraction=1.0)
    assert rp.plan(m.pose(1, 1, 0)).solved
    for mode in MODES:
        m.cost[mode][4, 4] = 1.0
    assert rp.update(m.answer()).reason == "the modes feasible on the goal changed"
    assert rp.plan(m.pose(1, 1, 0)).status == "invalid_goal"
    for mode in MODES:
        m.cost[mode][4, 4] = 0.1
    rp.update(m.answer())
    assert rp.plan(m.pose(1, 1, 0)).status == plan(m.answer(), m.pose(1, 1, 0), goal).status


def test_invalid_start_and_no_path_are_reported_like_plan():
    rp = Replanner(crawl_gap_answer(), (6.5, 0.5, 0.0), switch_cost=math.inf, goal_mode="walk")
    p = rp.plan((0.5, 0.5, 0.0), start_mode="walk")
    assert (p.solved, p.status, p.cost) == (False, "no_path", math.inf)
    q = Replanner(crawl_gap_answer(), (6.5, 0.5, 0.0), goal_mode="walk").plan((0.5, 0.5, 0.0), start_mode="walk")
    assert q.solved and q.mode_switches == 2
    gap = crawl_gap_answer()
    gap["layers"]["feasible/crawl"][:, 0, 3] = 0
    r = Replanner(gap, (6.5, 0.5, 0.0), goal_mode="walk").plan((3.5, 0.5, 0.0))
    assert r.status == "invalid_start"


@pytest.mark.parametrize("kw, err, match", [
    ({"goal": (9.0, 0.5, 0.0)}, InvalidInputError, "`goal`.*outside the grid"),
    ({"goal": (0.5, 0.5)}, InvalidInputError, "`goal` must be 3 finite numbers"),
    ({"goal_mode": "fly"}, InvalidInputError, "unknown mode 'fly'"),
    ({"refresh_fraction": 0.0}, InvalidParameterError, "`refresh_fraction` must be in"),
    ({"cost_weight": -1.0}, InvalidParameterError, "cost_weight"),
    ({"max_nodes": 10}, InvalidParameterError, "max_nodes"),
])
def test_the_replanner_validates_its_arguments(kw, err, match):
    args = {"answer": crawl_gap_answer(), "goal": (6.5, 0.5, 0.0), **kw}
    with pytest.raises(err, match=match):
        Replanner(**args)


def test_plan_and_update_validate_their_input():
    rp = Replanner(crawl_gap_answer(), (6.5, 0.5, 0.0))
    with pytest.raises(InvalidInputError, match="`start`.*outside the grid"):
        rp.plan((9.5, 0.5, 0.0))
    with pytest.raises(InvalidInputError, match="unknown mode"):
        rp.plan((0.5, 0.5, 0.0), start_mode="fly")
    walk_only = crawl_gap_answer()
    del walk_only["layers"]["feasible/crawl"], walk_only["layers"]["cost/crawl"]
    with pytest.raises(InvalidInputError, match="crawl"):
        rp.update(walk_only)


@pytest.mark.parametrize("direction", ["+x", "-x", "+y", "-y"])
def test_a_path_through_cells_that_leave_the_window_is_dropped(direction):
    """The start sits in a box with two doors: one onto the window's edge column, the short way
    round to the goal along that column, and one on the far side, the long way. When the window
    rolls away from the edge, the short way leaves the map; only a repair that requeues the
    border sees it (the values there rested on the cells that left)."""
    R, C = 7, 8
    free = np.ones((R, C), bool)
    free[1, 1:5] = free[5, 1:5] = False            # the box: rows 1-5, columns 1-4
    free[1:6, 1] = free[1:6, 4] = False
    free[3, 1] = True                              # the short way's door, onto column 0
    free[5, 3] = True                              # the long way's door
    start, goal = (3, 2), (0, 2)

    def orient(a):
        return {"+x": a, "-x": a[..., ::-1], "+y": np.swapaxes(a, -1, -2),
                "-y": np.swapaxes(a, -1, -2)[..., ::-1, :]}[direction]

    def centre(ij, origin=(0.0, 0.0)):
        z = np.zeros((R, C), bool)
        z[ij] = True
        i, j = np.argwhere(orient(z))[0]
        return origin[0] + j + 0.5, origin[1] + i + 0.5, 0.0

    layout = np.ascontiguousarray(orient(free))
    rows, cols = layout.shape
    di, dj = {"+x": (0, 1), "-x": (0, -1), "+y": (1, 0), "-y": (-1, 0)}[direction]

    def window(origin, fl):
        return answer({"walk": fl[None]}, {"walk": np.full((rows, cols), 0.2)}, resolution=1.0, origin=origin)

    rp = Replanner(window((0.0, 0.0), layout), centre(goal), refresh_fraction=1.0, turn_cost=0.1)
    p = rp.plan(centre(start))
    edge = np.zeros((R, C), bool)
    edge[:, 0] = True
    i, j = read_answer(window((0.0, 0.0), layout)).cells(p.waypoints[:, :2])
    assert p.solved and orient(edge)[i, j].any()   # the short way, along the edge
    rolled = np.zeros_like(layout)                 # new (i, j) = old (i + di, j + dj); entering cells blocked
    rolled[max(0, -di):rows - max(0, di), max(0, -dj):cols - max(0, dj)] = \
        layout[max(0, di):rows - max(0, -di), max(0, dj):cols - max(0, -dj)]
    new = window((float(dj), float(di)), rolled)
    change = rp.update(new)
    assert change.reused and change.shift_cells == (di, dj)
    q = rp.plan(centre(start))
    fresh = plan(new, centre(start), centre(goal), turn_cost=0.1)
    assert q.stats["reused"] and q.stats["pops"] > 0 and fresh.solved
    assert q.cost == pytest.approx(fresh.cost, rel=1e-9) and q.cost > p.cost + 2.0
