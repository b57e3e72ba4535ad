"""A* on the (x, y, yaw bin, mode) lattice, the grid lookups and the cost model (planner_adapters.planning).

Optimality is proved against an independent, loop-built copy of the lattice searched by
``scipy.sparse.csgraph.shortest_path`` (plain Dijkstra, no heuristic); conventions are
pinned against ``sre.layers`` and hand-computed costs.
"""

from __future__ import annotations

import doctest
import math
import pickle
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import shortest_path

from planner_adapters import astar, planning
from planner_adapters.planning import CostModel, Plan, path_cost, path_is_feasible, plan, read_answer
from sre.errors import InvalidInputError, InvalidParameterError
from sre.layers import cell_to_world, world_to_cell, yaw_to_bin

DOCTEST_FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def answer(feasible: dict, cost: dict, *, resolution=0.5, origin=(0.0, 0.0), modes=None):
    """A decoded-response dict from per-mode (K, rows, cols) feasibility and (rows, cols) cost."""
    f0 = np.asarray(next(iter(feasible.values())))
    K, rows, cols = f0.shape
    layers = {}
    for m in feasible:
        layers[f"feasible/{m}"] = np.asarray(feasible[m], dtype=np.uint8)
        layers[f"cost/{m}"] = np.asarray(cost[m], dtype=np.float32)
    out = {"grid": {"frame": "map", "resolution": resolution, "origin": list(origin), "shape": [rows, cols],
                    "yaw_bins": K}, "layers": layers}
    if modes is not None:
        out["modes"] = [{"name": m} for m in modes]
    return out


def random_answer(seed, rows=7, cols=8, K=4, modes=("walk", "crawl"), p_open=0.8, resolution=0.5):
    rng = np.random.default_rng(seed)
    feasible = {m: (rng.random((K, rows, cols)) < p_open) for m in modes}
    cost = {m: rng.uniform(0.0, 0.9, (rows, cols)) for m in modes}
    return answer(feasible, cost, resolution=resolution, modes=modes)


def naive_graph(grid, model):
    """The lattice of planner_adapters.astar built with Python loops, as a reference."""
    M, K, R, C = grid.feasible.shape
    F, c, r = grid.feasible, grid.cost, grid.resolution
    node = lambda m, k, i, j: ((m * K + k) * R + i) * C + j  # noqa: E731
    rows, cols, w = [], [], []
    for m in range(M):
        for k in range(K):
            for i in range(R):
                for j in range(C):
                    if not F[m, k, i, j]:
                        continue
                    for di in (-1, 0, 1):
                        for dj in (-1, 0, 1):
                            if not (di or dj):
                                continue
                            a, b = i + di, j + dj
                            if not (0 <= a < R and 0 <= b < C) or not F[m, k, a, b]:
                                continue
                            if di and dj and not (F[m, k, a, j] and F[m, k, i, b]):
                                continue
                            d = r * math.hypot(di, dj)
                            rows.append(node(m, k, i, j))
                            cols.append(node(m, k, a, b))
                            w.append(model.length_weight * d + model.cost_weight * d * (c[m, i, j] + c[m, a, b]) / 2)
                    for s in sorted({1 % K, -1 % K} - {0}):
                        k2 = (k + s) % K
                        if F[m, k2, i, j]:
                            rows.append(node(m, k, i, j))
                            cols.append(node(m, k2, i, j))
                            w.append(model.turn_cost)
                    if math.isfinite(model.switch_cost):
                        for m2 in range(M):
                            if m2 != m and F[m2, k, i, j]:
                                rows.append(node(m, k, i, j))
                                cols.append(node(m2, k, i, j))
                                w.append(model.switch_cost)
    n = M * K * R * C
    return sp.csr_matrix((np.asarray(w, dtype=np.float64), (rows, cols)), shape=(n, n))


def centre_pose(grid, i, j, k):
    x, y = grid.centres([i], [j])[0]
    return (float(x), float(y), float(k * grid.bin_width))


# --------------------------------------------------------------------------- conventions

def test_cell_and_bin_lookups_match_sre_layers():
    rng = np.random.default_rng(3)
    g = read_answer(random_answer(0, rows=9, cols=11, K=16, resolution=0.1))
    grid_meta = {"origin": list(g.origin), "resolution": g.resolution, "shape": list(g.shape)}
    xy = rng.uniform(-0.2, 1.3, (500, 2))
    i, j = g.cells(xy)
    ref = world_to_cell(grid_meta, xy)
    assert np.array_equal(np.column_stack([i, j]), ref)
    yaw = rng.uniform(-10, 10, 500)
    assert np.array_equal(g.bins(yaw), yaw_to_bin(yaw, 16))
    inside = i >= 0
    assert np.allclose(g.centres(i[inside], j[inside]), cell_to_world(grid_meta, ref[inside]))


def test_cell_zero_is_at_the_origin_corner_and_bin_zero_faces_plus_x():
    g = read_answer(answer({"walk": np.ones((8, 2, 3))}, {"walk": np.zeros((2, 3))}, resolution=0.5,
                           origin=(1.0, -2.0)))
    i, j = g.cells([[1.0, -2.0], [1.49, -1.51], [1.5, -2.0], [0.99, -2.0]])
    assert i.tolist() == [0, 0, 0, -1] and j.tolist() == [0, 0, 1, -1]
    assert g.centres([0], [0]).tolist() == [[1.25, -1.75]]          # row = y, column = x
    assert g.bins([0.0, math.pi / 2, math.pi, -math.pi / 2]).tolist() == [0, 2, 4, 6]
    assert g.bounds == (1.0, 2.5, -2.0, -1.0)


def test_mode_order_follows_the_robot_then_the_response_then_names():
    f, c = np.ones((2, 2, 2)), np.zeros((2, 2))
    layers = {"feasible/b": f, "cost/b": c, "feasible/a": f, "cost/a": c}
    grid = {"frame": "w", "resolution": 1.0, "origin": [0, 0], "shape": [2, 2], "yaw_bins": 2}
    analysis = SimpleNamespace(grid=grid, layers=layers, robot=SimpleNamespace(names=["b", "a"]))
    assert read_answer(analysis).modes == ("b", "a")
    assert read_answer({"grid": grid, "layers": layers, "modes": [{"name": "b"}, {"name": "a"}]}).modes == ("b", "a")
    assert read_answer({"grid": grid, "layers": layers}).modes == ("a", "b")
    assert read_answer({"grid": grid, "layers": layers}, modes=["b"]).modes == ("b",)


def test_feasible_cells_with_unknown_cost_are_not_stood_on():
    f = np.ones((1, 1, 3))
    g = read_answer(answer({"walk": f}, {"walk": np.array([[0.1, np.nan, 1.0]])}, resolution=1.0))
    assert g.feasible[0, 0, 0].tolist() == [True, False, False]     # unknown and lethal cost


@pytest.mark.parametrize("bad, match", [
    ({"grid": None, "layers": {}}, "no `grid`"),
    ({"grid": {"resolution": 1.0}, "layers": {"x": 1}}, "must have resolution"),
    ({"grid": {"frame": "w", "resolution": 1.0, "origin": [0, 0], "shape": [2, 2], "yaw_bins": 2},
      "layers": {"elevation": np.zeros((2, 2))}}, r"no `feasible/<mode>`"),
    ({"grid": {"frame": "w", "resolution": 1.0, "origin": [0, 0], "shape": [2, 2], "yaw_bins": 2},
      "layers": {"feasible/walk": np.ones((3, 2, 2)), "cost/walk": np.zeros((2, 2))}}, r"must have shape \(2, 2, 2\)"),
])
def test_malformed_answers_are_refused(bad, match):
    with pytest.raises(InvalidInputError, match=match):
        read_answer(bad)


def test_unknown_mode_is_refused():
    with pytest.raises(InvalidInputError, match="crawl"):
        read_answer(random_answer(0, modes=("walk",)), modes=["crawl"])


@pytest.mark.parametrize("kw, match", [
    ({"length_weight": 0.0}, "length_weight"), ({"cost_weight": -1}, "cost_weight"),
    ({"turn_cost": math.inf}, "turn_cost"), ({"switch_cost": math.nan}, "switch_cost"),
    ({"switch_cost": True}, "switch_cost")])
def test_cost_model_validates_its_weights(kw, match):
    with pytest.raises(InvalidParameterError, match=match):
        CostModel(**kw)


# --------------------------------------------------------------------------- the lattice

@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("switch_cost", [0.7, math.inf])
def test_vectorised_lattice_equals_the_loop_built_one(seed, switch_cost):
    g = read_answer(random_answer(seed, K=[1, 2, 4, 5][seed]))
    model = CostModel(cost_weight=2.0, turn_cost=0.3, switch_cost=switch_cost)
    fast = astar.build_graph(g, model).matrix.tocsr()
    ref = naive_graph(g, model)
    fast.sort_indices()
    ref.sort_indices()
    assert fast.nnz == ref.nnz
    assert np.array_equal(fast.indptr, ref.indptr) and np.array_equal(fast.indices, ref.indices)
    assert np.allclose(fast.data, ref.data, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_heuristic_is_consistent_and_admissible(seed):
    g = read_answer(random_answer(seed, K=6))
    model = CostModel(cost_weight=3.0, turn_cost=0.2, switch_cost=0.5)
    M, K, R, C = g.feasible.shape
    gi, gj, gk = 3, 4, 2
    h = astar.heuristic(g, model, (gi, gj), gk)
    hn = np.broadcast_to(h[None], (M, K, R, C)).ravel()
    A = naive_graph(g, model).tocoo()
    u, v = A.row, A.col
    finite = np.isfinite(hn[u])
    assert np.all(hn[u][finite] <= A.data[finite] + hn[v][finite] + 1e-9)          # consistent
    assert np.all(h[gk, gi, gj] == 0.0)
    targets = [((m * K + gk) * R + gi) * C + gj for m in range(M)]
    to_goal = shortest_path(A.tocsr().T, method="D", indices=targets).min(axis=0)  # cost-to-go of every state
    ok = np.isfinite(to_goal)
    assert np.all(hn[ok] <= to_goal[ok] + 1e-9)                                    # admissible
    assert np.all(np.isinf(hn[~ok] + to_goal[~ok]) | (hn[~ok] <= to_goal[~ok]))


def relaxed_reference(g, model, cell, modes):
    """The fast path's relaxed graph built by the reference builder: one yaw bin, ``feasible`` = the
    modes' standing cells, no turns; csgraph Dijkstra from (m, cell) for m in `modes`."""
    M, K, R, C = g.feasible.shape
    standing = g.feasible.any(axis=1)
    relaxed = planning.PlanningGrid(g.frame, g.resolution, g.origin, g.shape, 1, g.modes, standing[:, None],
                                    np.where(standing, g.cost, np.nan))
    graph = astar.build_graph(relaxed, CostModel(model.length_weight, model.cost_weight, 0.0, model.switch_cost))
    sources = [(m * R + cell[0]) * C + cell[1] for m in modes]
    return shortest_path(graph.matrix, method="D", indices=sources).min(axis=0).reshape(M, R, C)


@pytest.mark.parametrize("seed", range(6))
def test_fast_relaxed_heuristic_is_exact_on_its_relaxed_graph(seed):
    """The bucket-queue Dijkstra equals csgraph's on the same relaxed graph (per mode, with switches),
    and with (nearly) free switching it is the reference's mode-free relaxation."""
    rng = np.random.default_rng(seed)
    g = read_answer(random_answer(seed, rows=7 + seed, cols=9, K=4, p_open=0.7))
    cell = tuple(int(v) for v in np.argwhere(g.feasible.any(axis=(0, 1)))[seed])
    model = CostModel(cost_weight=float(rng.uniform(0, 5)), switch_cost=[0.3, 2.0, math.inf][seed % 3])
    modes = [[0], [1], [0, 1]][seed % 3]
    fast = astar.relaxed_heuristic(g, model, cell, modes)
    ref = relaxed_reference(g, model, cell, modes)
    assert np.array_equal(np.isinf(fast), np.isinf(ref))
    assert np.allclose(fast[np.isfinite(ref)], ref[np.isfinite(ref)], rtol=1e-12, atol=1e-12)
    free = CostModel(cost_weight=model.cost_weight, switch_cost=0.001)   # below 1/16 of a step: mode-free
    h_ref = astar.heuristic(g, free, cell, 0)[0]
    assert np.allclose(astar.relaxed_heuristic(g, free, cell), h_ref[None], rtol=1e-12, atol=1e-12, equal_nan=False)


@pytest.mark.parametrize("seed", range(4))
def test_fast_heuristic_is_consistent_and_admissible(seed):
    rng = np.random.default_rng(50 + seed)
    g = read_answer(random_answer(seed, K=6))
    model = CostModel(cost_weight=3.0, turn_cost=0.2, switch_cost=[0.5, 1.5, math.inf, 0.0][seed])
    M, K, R, C = g.feasible.shape
    gi, gj, gk = 3, 4, 2
    goal_modes = [0, 1] if seed % 2 else [int(rng.integers(2))]
    hm = astar.relaxed_heuristic(g, model, (gi, gj), goal_modes)
    dk = np.abs(np.arange(K) - gk)
    hn = (hm[:, None] + model.turn_cost * np.minimum(dk, K - dk)[None, :, None, None]).ravel()
    A = naive_graph(g, model).tocoo()
    u, v = A.row, A.col
    finite = np.isfinite(hn[u])
    assert np.all(hn[u][finite] <= A.data[finite] + hn[v][finite] + 1e-9)          # consistent
    targets = [((m * K + gk) * R + gi) * C + gj for m in goal_modes]
    to_goal = shortest_path(A.tocsr().T, method="D", indices=targets).min(axis=0)
    ok = np.isfinite(to_goal)
    assert np.all(hn[ok] <= to_goal[ok] + 1e-9)                                    # admissible
    assert np.all(np.isinf(hn[~ok] + to_goal[~ok]) | (hn[~ok] <= to_goal[~ok]))


@pytest.mark.parametrize("implementation", astar.IMPLEMENTATIONS)
@pytest.mark.parametrize("seed", range(12))
def test_astar_is_optimal_against_csgraph_shortest_paths(seed, implementation):
    """A*'s cost equals Dijkstra's on the same (loop-built) graph; its path is a path of that graph."""
    rng = np.random.default_rng(100 + seed)
    ans = random_answer(seed, rows=6 + seed % 3, cols=7, K=[2, 4, 8][seed % 3], p_open=0.75)
    g = read_answer(ans)
    model = CostModel(cost_weight=float(rng.uniform(0, 5)), turn_cost=float(rng.uniform(0, 0.5)),
                      switch_cost=[0.0, 0.4, math.inf][seed % 3])
    M, K, R, C = g.feasible.shape
    A = naive_graph(g, model)
    states = np.argwhere(g.feasible)
    solved = 0
    for _ in range(8):
        (sm, sk, si, sj), (gm, gk, gi, gj) = states[rng.choice(len(states), 2, replace=False)]
        start, goal = centre_pose(g, si, sj, sk), centre_pose(g, gi, gj, gk)
        p = plan(ans, start, goal, switch_cost=model.switch_cost, turn_cost=model.turn_cost,
                 cost_weight=model.cost_weight, start_mode=g.modes[sm], goal_mode=g.modes[gm],
                 options={"implementation": implementation})
        d = shortest_path(A, method="D", indices=((sm * K + sk) * R + si) * C + sj)
        best = d[((gm * K + gk) * R + gi) * C + gj]
        if not np.isfinite(best):
            assert not p.solved and p.status == "no_path" and p.cost == math.inf
            continue
        assert p.solved and p.cost == pytest.approx(best, rel=1e-9, abs=1e-9)
        solved += 1
        # The path walks edges of the reference graph and its edge weights add up to the cost.
        m = [g.mode_index(x) for x in p.modes]
        i, j = g.cells(p.waypoints[:, :2])
        k = g.bins(p.waypoints[:, 2])
        nodes = ((np.asarray(m) * K + k) * R + i) * C + j
        weights = [A[a, b] for a, b in zip(nodes[:-1], nodes[1:])]
        assert all(w > 0 or A[a, b] == 0 for w, a, b in zip(weights, nodes[:-1], nodes[1:]))
        assert sum(weights) == pytest.approx(best, rel=1e-9, abs=1e-9)
        assert path_is_feasible(ans, p.waypoints, p.modes)
        assert path_cost(ans, p.waypoints, p.modes, model) == pytest.approx(best, rel=1e-9, abs=1e-9)
    assert solved >= 3


# --------------------------------------------------------------------------- hand-computed cases

def test_corridor_cost_is_length_plus_the_cost_integral():
    cost = np.array([[0.0, 0.5, 0.0, 0.25]])
    ans = answer({"walk": np.ones((4, 1, 4))}, {"walk": cost}, resolution=2.0)
    p = plan(ans, (1.0, 1.0, 0.0), (7.0, 1.0, 0.0), cost_weight=2.0)
    # 6 m, and 2 * 2 m * ((0 + .5)/2 + (.5 + 0)/2 + (0 + .25)/2)
    assert p.cost == pytest.approx(6.0 + 2.0 * 2.0 * 0.625)
    assert p.waypoints[:, 0].tolist() == [1.0, 3.0, 5.0, 7.0] and p.modes == ("walk",) * 4
    assert p.length_m == pytest.approx(6.0)


def test_turning_costs_turn_cost_per_bin():
    ans = answer({"walk": np.ones((8, 3, 3))}, {"walk": np.zeros((3, 3))}, resolution=1.0)
    p = plan(ans, (1.5, 1.5, 0.0), (1.5, 1.5, math.pi), turn_cost=0.25)
    assert p.cost == pytest.approx(4 * 0.25) and len(p.waypoints) == 5
    assert np.allclose(np.abs(np.diff(np.unwrap(p.waypoints[:, 2]))), math.pi / 4)


def test_diagonal_moves_do_not_cut_corners():
    f = np.ones((1, 2, 2))
    f[0, 0, 1] = 0                      # one of the two cells a diagonal (0,0)->(1,1) passes between
    ans = answer({"walk": f}, {"walk": np.zeros((2, 2))}, resolution=1.0)
    p = plan(ans, (0.5, 0.5, 0.0), (1.5, 1.5, 0.0))
    assert p.cost == pytest.approx(2.0) and len(p.waypoints) == 3       # round the corner, not sqrt(2)
    f[0, 1, 0] = 0
    assert plan(answer({"walk": f}, {"walk": np.zeros((2, 2))}, resolution=1.0),
                (0.5, 0.5, 0.0), (1.5, 1.5, 0.0)).status == "no_path"


def crawl_gap_answer():
    """A 1 x 7 corridor: walk stands everywhere but cells 2..4, crawl everywhere."""
    walk = np.ones((4, 1, 7))
    walk[:, :, 2:5] = 0
    return answer({"walk": walk, "crawl": np.ones((4, 1, 7))},
                  {"walk": np.zeros((1, 7)), "crawl": np.full((1, 7), 0.25)}, resolution=1.0, modes=["walk", "crawl"])


def test_switches_into_crawl_and_back_at_a_cost():
    ans = crawl_gap_answer()
    p = plan(ans, (0.5, 0.5, 0.0), (6.5, 0.5, 0.0), switch_cost=0.5, cost_weight=1.0, start_mode="walk",
             goal_mode="walk")
    assert p.solved and p.mode_switches == 2
    modes = np.asarray(p.modes)
    xs = p.waypoints[:, 0]
    assert set(modes[(xs > 2.0) & (xs < 5.0)]) == {"crawl"} and modes[0] == modes[-1] == "walk"
    # Walk 0 -> 1, switch, crawl (cost 0.25) 1 -> 5, switch, walk 5 -> 6: 6 m + 2 switches + 4 m * 0.25.
    assert p.cost == pytest.approx(6.0 + 2 * 0.5 + 4 * 0.25)
    assert modes[:2].tolist() == ["walk", "walk"] and modes[2] == "crawl"
    assert path_is_feasible(ans, p.waypoints, p.modes)


def test_infinite_switch_cost_gives_no_path_when_only_a_switch_gets_through():
    p = plan(crawl_gap_answer(), (0.5, 0.5, 0.0), (6.5, 0.5, 0.0), switch_cost=math.inf, start_mode="walk",
             goal_mode="walk")
    assert not p.solved and p.status == "no_path" and p.waypoints.shape == (0, 3) and p.modes == ()
    # Without fixing the start mode it may crawl all the way.
    q = plan(crawl_gap_answer(), (0.5, 0.5, 0.0), (6.5, 0.5, 0.0), switch_cost=math.inf)
    assert q.solved and set(q.modes) == {"crawl"}


@pytest.mark.parametrize("implementation", astar.IMPLEMENTATIONS)
def test_a_wall_gives_no_path_cleanly(implementation):
    f = np.ones((4, 5, 5))
    f[:, :, 2] = 0
    p = plan(answer({"walk": f}, {"walk": np.zeros((5, 5))}, resolution=1.0), (0.5, 2.5, 0.0), (4.5, 2.5, 0.0),
             options={"implementation": implementation})
    assert (p.solved, p.status, p.cost) == (False, "no_path", math.inf)


@pytest.mark.parametrize("implementation", astar.IMPLEMENTATIONS)
def test_a_wall_only_the_lattice_sees_is_searched_out(implementation):
    """The relaxed grid is open (the wall's cells stand in bin 1, the rest in bin 0), but no bin
    crosses and no cell stands in both to turn: the search itself must prove there is no path."""
    f = np.zeros((2, 5, 5))
    f[0] = 1
    f[0, :, 2] = 0
    f[1, :, 2] = 1
    p = plan(answer({"walk": f}, {"walk": np.zeros((5, 5))}, resolution=1.0), (0.5, 2.5, 0.0), (4.5, 2.5, 0.0),
             options={"implementation": implementation})
    assert (p.solved, p.status) == (False, "no_path") and p.stats["settled"] > 0


def test_start_and_goal_that_no_mode_stands_on():
    f = np.ones((4, 3, 3))
    f[:, 0, 0] = 0
    f[:, 2, 2] = 0
    ans = answer({"walk": f}, {"walk": np.zeros((3, 3))}, resolution=1.0)
    assert plan(ans, (0.5, 0.5, 0.0), (1.5, 1.5, 0.0)).status == "invalid_start"
    assert plan(ans, (1.5, 1.5, 0.0), (2.5, 2.5, 0.0)).status == "invalid_goal"


@pytest.mark.parametrize("kw, err, match", [
    ({"start": (9.0, 0.5, 0.0)}, InvalidInputError, "`start`.*outside the grid"),
    ({"goal": (0.5, 0.5)}, InvalidInputError, r"`goal` must be 3 finite numbers"),
    ({"planner": "dijkstra"}, InvalidInputError, "`planner` must be"),
    ({"planner": "ompl:PRM"}, InvalidInputError, "refused: roadmap planners hang"),
    ({"time_limit": 0}, InvalidParameterError, "`time_limit`"),
    ({"options": {"bogus": 1}}, InvalidParameterError, "unknown A\\* option"),
    ({"start_mode": "fly"}, InvalidInputError, "unknown mode 'fly'"),
])
def test_plan_validates_its_arguments(kw, err, match):
    args = {"answer": crawl_gap_answer(), "start": (0.5, 0.5, 0.0), "goal": (6.5, 0.5, 0.0), **kw}
    with pytest.raises(err, match=match):
        plan(**args)


def test_plan_reads_an_analysis_like_object_and_pickles():
    d = crawl_gap_answer()
    analysis = SimpleNamespace(grid=d["grid"], layers=d["layers"], robot=SimpleNamespace(names=["walk", "crawl"]))
    p = plan(analysis, (0.5, 0.5, 0.0), (6.5, 0.5, 0.0))
    q = pickle.loads(pickle.dumps(p))
    assert isinstance(q, Plan) and q.cost == p.cost and q.modes == p.modes and np.array_equal(q.waypoints, p.waypoints)
    assert p.frame == "map" and p.planner == "astar"


def test_reference_time_limit_stops_a_search_between_rounds(monkeypatch):
    monkeypatch.setattr(astar, "_FIRST_LIMIT_FRACTION", 1e-6)      # many rounds before reaching the goal
    monkeypatch.setattr(astar, "heuristic", lambda grid, model, cell, k: np.zeros(grid.feasible.shape[1:]))
    ans = answer({"walk": np.ones((1, 30, 30))}, {"walk": np.full((30, 30), 0.5)}, resolution=1.0)
    p = plan(ans, (0.5, 0.5, 0.0), (29.5, 29.5, 0.0), time_limit=1e-6, options={"implementation": "reference"})
    assert p.status == "timeout" and not p.solved


def test_fast_time_limit_stops_the_search():
    """The fast search reads the clock before its first expansion and every 16384 after it."""
    ans = answer({"walk": np.ones((1, 30, 30))}, {"walk": np.full((30, 30), 0.5)}, resolution=1.0)
    p = plan(ans, (0.5, 0.5, 0.0), (29.5, 29.5, 0.0), time_limit=1e-9)
    assert p.status == "timeout" and not p.solved and p.stats["settled"] == 0
    assert plan(ans, (0.5, 0.5, 0.0), (29.5, 29.5, 0.0), time_limit=10.0).solved


def test_implementation_option_is_checked():
    with pytest.raises(InvalidParameterError, match="`implementation` must be one of"):
        plan(crawl_gap_answer(), (0.5, 0.5, 0.0), (6.5, 0.5, 0.0), options={"implementation": "magic"})


@pytest.mark.parametrize("seed", range(40))
def test_vectorised_path_cost_equals_the_sum_of_segment_costs(seed):
    """path_cost (all segments at once) against segment_cost one by one: zero-length and switching
    segments, points outside the grid and unknown cells (inf) included."""
    rng = np.random.default_rng(seed)
    ans = random_answer(seed, rows=6, cols=7, K=4)
    if seed % 4 == 0:
        ans["layers"]["cost/walk"][rng.random((6, 7)) < 0.1] = np.nan
    g = read_answer(ans)
    n = int(rng.integers(1, 9))
    w = np.column_stack([rng.uniform(-0.3, 3.8, n), rng.uniform(-0.3, 3.3, n), rng.uniform(-4, 4, n)])
    if n > 2:
        w[1] = w[0]
    m = rng.integers(0, 2, n)
    model = CostModel(cost_weight=float(rng.uniform(0, 5)), turn_cost=0.3, switch_cost=[0.5, math.inf][seed % 2])
    want = sum(planning.segment_cost(g, model, w[q], w[q + 1], int(m[q]), int(m[q + 1])) for q in range(n - 1))
    got = path_cost(g, w, m, model)
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12) or (math.isinf(want) and math.isinf(got))


def terrain_layers(rows=200, cols=200, K=16, seed=0, clear=((10, 30), (170, 190))):
    """Feasibility and cost of a cluttered floor at 0.1 m: posts (grown per mode and per bin: walk
    by 1-2 cells, crawl by 2-3), a smooth cost field in [0, 0.9], a closed border two cells wide;
    the squares ``clear`` (row/col ranges) have no post. Returns ``(feasible, cost)`` dicts."""
    from scipy.ndimage import binary_dilation, gaussian_filter
    rng = np.random.default_rng(seed)
    obstacles = binary_dilation(rng.random((rows, cols)) < 0.004, iterations=3)
    for a, b in clear:
        obstacles[a:b, a:b] = False
    cost = gaussian_filter(rng.random((rows, cols)), 3)
    cost = 0.9 * (cost - cost.min()) / (cost.max() - cost.min())
    feasible = {}
    for m, grow in (("walk", 1), ("crawl", 2)):
        f = np.stack([~binary_dilation(obstacles, iterations=grow + (k % 4 == 0)) for k in range(K)])
        f[:, :2] = f[:, -2:] = f[:, :, :2] = f[:, :, -2:] = False
        feasible[m] = f
    return feasible, {"walk": cost, "crawl": cost.copy()}


def issue_lattice_answer(seed=0):
    """The issue's size: 200 x 200 cells at 0.1 m, 16 yaw bins, 2 modes (1.28 M states)."""
    feasible, cost = terrain_layers(seed=seed)
    return answer(feasible, cost, resolution=0.1, modes=["walk", "crawl"])


def test_200_x_200_x_16_x_2_fast_and_reference_agree():
    """The issue's size: 1.28 M states, about 10 M edges. The reference builds them vectorised and
    searches with csgraph; the fast path generates them on the fly. Same optimum, both pruned."""
    ans = issue_lattice_answer()
    plans = {impl: plan(ans, (2.05, 2.05, 0.0), (18.05, 18.05, 1.0), options={"implementation": impl})
             for impl in astar.IMPLEMENTATIONS}
    for p in plans.values():
        assert p.solved and p.stats["states"] == 200 * 200 * 16 * 2
        assert p.stats["settled"] < 0.05 * p.stats["states"]          # the heuristic prunes the search
        assert path_is_feasible(ans, p.waypoints, p.modes)
    assert plans["fast"].cost == pytest.approx(plans["reference"].cost, rel=1e-12)
    assert plans["fast"].stats["lattice_cost"] == pytest.approx(plans["reference"].stats["lattice_cost"], rel=1e-12)


def test_doctests():
    from planner_adapters import replan
    for module in (planning, astar, replan):
        result = doctest.testmod(module, optionflags=DOCTEST_FLAGS)
        assert result.failed == 0 and result.attempted > 0, module.__name__
