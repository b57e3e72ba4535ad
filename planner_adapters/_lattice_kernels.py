"""numba kernels of the lattice search (:mod:`planner_adapters.astar`): the moves, the relaxed grid, A*.

The lattice is the one of :mod:`planner_adapters.astar`, generated on the fly instead of
stored: state ``(m, k, i, j)`` is node ``((m*K + k)*R + i)*C + j`` of ``F`` (M, K, R, C)
bool (feasible), ``cost`` (M, R, C) float64 (``cost/<m>``, read only where ``F`` is true).
:func:`moves` lists the moves out of one state; it is the single definition of the lattice
for A* (:func:`astar`) and for the incremental search (:mod:`planner_adapters._dstar_kernels`).
:func:`relaxed_costs` is the heuristic's Dijkstra (a bucket queue); :func:`astar` uses the
heap of :mod:`planner_adapters._heap`. Every kernel is compiled on first use and cached on
disk (numba ``cache=True``).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from ._heap import grow, heap_remove, heap_set

_DI = (0, 1, 0, -1, 1, 1, -1, -1)
_DJ = (1, 0, -1, 0, 1, -1, 1, -1)
_SQRT2 = math.sqrt(2.0)
_CLOCK_EVERY = 0x3FFF           # A* reads the clock every 16384 expansions (and before the first)
MAX_MOVES_FIXED = 10            # 8 translations + 2 turns; add M - 1 switches
SOLVED, NO_PATH, TIMEOUT = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def moves(u, F, cost, lw, cw, r, turn_cost, switch_cost, nb, w):
    """Write the moves out of node `u` into ``nb`` (targets) and ``w`` (costs); return their number.

    Translations to the 8 neighbours in the same mode and bin (a diagonal needs both cells
    it passes between), turns to the next and previous bin, switches to every other mode
    (none when ``switch_cost`` is inf). No move leaves an infeasible state. The graph is
    symmetric: the moves into `u` are the reverse of these, at the same cost (bit for bit).
    """
    M, K, R, C = F.shape
    j = u % C
    t = u // C
    i = t % R
    t = t // R
    k = t % K
    m = t // K
    if not F[m, k, i, j]:
        return 0
    n = 0
    cu = cost[m, i, j]
    for q in range(8):
        di = _DI[q]
        dj = _DJ[q]
        a = i + di
        b = j + dj
        if a < 0 or a >= R or b < 0 or b >= C or not F[m, k, a, b]:
            continue
        if di != 0 and dj != 0:
            if not (F[m, k, a, j] and F[m, k, i, b]):
                continue
            d = r * _SQRT2
        else:
            d = r
        nb[n] = u + di * C + dj
        w[n] = lw * d + (0.5 * cw * d) * (cu + cost[m, a, b])
        n += 1
    plane = R * C
    if K > 1:
        k2 = k + 1 if k + 1 < K else 0
        if F[m, k2, i, j]:
            nb[n] = u + (k2 - k) * plane
            w[n] = turn_cost
            n += 1
        if K > 2:
            k2 = k - 1 if k > 0 else K - 1
            if F[m, k2, i, j]:
                nb[n] = u + (k2 - k) * plane
                w[n] = turn_cost
                n += 1
    if switch_cost < math.inf:
        for q in range(M):
            if q != m and F[q, k, i, j]:
                nb[n] = u + (q - m) * K * plane
                w[n] = switch_cost
                n += 1
    return n


@numba.njit(cache=True, nogil=True)
def bins_apart(k, k0, K):
    """Yaw bins between bins `k` and `k0` of `K` (0..K//2)."""
    d = abs(k - k0)
    return min(d, K - d)


# --------------------------------------------------------------------------- the relaxed grid

@numba.njit(cache=True, nogil=True)
def _bucket_push(node, link, head, used, v, bucket):
    """Prepend node `v` to the list of `bucket` (entry `used` of the pool); return the pool's new size."""
    node[used] = v
    link[used] = head[bucket]
    head[bucket] = used
    return used + 1


@numba.njit(cache=True, nogil=True)
def relaxed_costs(open_m, cheapest, lw, cw, r, switch_cost, sources):
    """Exact cost from the `sources` to every (mode, cell) of the relaxed grid; inf = unreachable.

    ``open_m`` (M, R, C) bool: mode m stands on the cell in some bin; ``cheapest`` (M, R, C)
    float64 in [0, 1) (read where open). Moves: 8-connected in one mode, no corner
    cutting, ``lw*d + cw*d*(c_a + c_b)/2``; switches to every other mode open on the cell,
    ``switch_cost`` (> 0; inf: none). ``sources``: flat (m, i, j) nodes at cost 0. The
    graph is symmetric, so this is also the cost from every node to the sources.

    Dijkstra with a bucket queue (Dial's): every move costs at least ``delta`` (the
    cheaper of ``lw*r`` and ``switch_cost``), so the nodes of bucket ``floor(d / delta)``
    cannot improve one another and are settled in any order; a move lands at most
    ``w_max / delta`` buckets ahead (a ring of buckets).
    """
    M, R, C = open_m.shape
    plane = R * C
    N = M * plane
    dist = np.full(N, np.inf)
    op = open_m.ravel()
    ch = cheapest.ravel()
    avail = op.copy()                                # open and not settled yet
    cmax = 0.0
    for q in range(N):
        if op[q] and ch[q] > cmax:
            cmax = ch[q]
    w_max = (lw + cw * cmax) * r * _SQRT2
    delta = lw * r
    if M > 1 and switch_cost < np.inf:
        delta = min(delta, switch_cost)
        w_max = max(w_max, switch_cost)
    delta *= 1.0 - 1e-9
    per_bucket = 1.0 / delta
    nbuckets = int(w_max / delta) + 2
    head = np.full(nbuckets, -1, np.int32)
    cap = (8 + M) * N + sources.shape[0] + 1         # each node is pushed at most once per neighbour
    link = np.empty(cap, np.int32)
    node = np.empty(cap, np.int32)
    w_side, w_diag = lw * r, lw * r * _SQRT2
    c_side, c_diag = 0.5 * cw * r, 0.5 * cw * r * _SQRT2
    used = 0
    for s in sources:
        if op[s] and dist[s] > 0.0:
            dist[s] = 0.0
            used = _bucket_push(node, link, head, used, s, 0)
    pending, b = used, 0
    while pending > 0:
        slot = b % nbuckets
        e = head[slot]
        head[slot] = -1
        while e >= 0:
            u = node[e]
            e = link[e]
            pending -= 1
            if not avail[u]:
                continue
            avail[u] = False
            d0 = dist[u]
            m = u // plane
            rest = u - m * plane
            i = rest // C
            j = rest - i * C
            cu = ch[u]
            for q in range(8):
                di = _DI[q]
                dj = _DJ[q]
                a = i + di
                c = j + dj
                if a < 0 or a >= R or c < 0 or c >= C:
                    continue
                v = u + di * C + dj
                if not avail[v]:
                    continue
                if di != 0 and dj != 0:
                    if not (op[u + di * C] and op[u + dj]):
                        continue
                    nd = d0 + (w_diag + c_diag * (cu + ch[v]))
                else:
                    nd = d0 + (w_side + c_side * (cu + ch[v]))
                if nd < dist[v]:
                    dist[v] = nd
                    used = _bucket_push(node, link, head, used, v, max(int(nd * per_bucket), b + 1) % nbuckets)
                    pending += 1
            if switch_cost < np.inf:
                nd = d0 + switch_cost
                for mm in range(M):
                    v = mm * plane + rest
                    if mm != m and avail[v] and nd < dist[v]:
                        dist[v] = nd
                        used = _bucket_push(node, link, head, used, v, max(int(nd * per_bucket), b + 1) % nbuckets)
                        pending += 1
        b += 1
    return dist.reshape(M, R, C)


# --------------------------------------------------------------------------- A*

@numba.njit(cache=True)   # no nogil: the clock is read in object mode
def astar(F, cost, hmrc, goal_k, goal_i, goal_j, goal_modes, sources, lw, cw, r, turn_cost, switch_cost,
          deadline):
    """A* from the `sources` nodes to any state (m, goal_k, goal_i, goal_j) with ``goal_modes[m]``.

    ``h(m, k, i, j) = hmrc[m, i, j] + turn_cost * bins_apart(k, goal_k)`` must be consistent
    (``astar.relaxed_heuristic``); states with ``h = inf`` are not pushed. Ties on ``g + h`` go to
    the larger ``g``. ``deadline``: ``time.perf_counter()`` value past which the search
    stops (checked every 16384 expansions and before the first).

    Returns
    -------
    status : int
        SOLVED, NO_PATH or TIMEOUT.
    path : (L,) int64
        Nodes from a source to a goal state (empty unless solved).
    settled : int
        States expanded.
    """
    M, K, R, C = F.shape
    N = M * K * R * C
    state = np.zeros(N, np.uint8)       # 0 unseen, 1 queued, 2 settled: g, pred and pos are read only where seen
    g = np.empty(N)
    pred = np.empty(N, np.int64)
    pos = np.empty(N, np.int32)
    hk1 = np.empty(4096)
    hk2 = np.empty(4096)
    hv = np.empty(4096, np.int64)
    hn = np.zeros(1, np.int64)
    nb = np.empty(MAX_MOVES_FIXED + M, np.int64)
    w = np.empty(MAX_MOVES_FIXED + M)
    for s in sources:
        i = (s // C) % R
        j = s % C
        k = (s // (R * C)) % K
        h = hmrc[s // (K * R * C), i, j] + turn_cost * bins_apart(k, goal_k, K)
        if state[s] == 0 and h < np.inf:
            state[s] = 1
            g[s] = 0.0
            pred[s] = -1
            pos[s] = -1
            hk1 = grow(hk1, hn[0] + 1)
            hk2 = grow(hk2, hn[0] + 1)
            hv = grow(hv, hn[0] + 1)
            heap_set(hk1, hk2, hv, pos, hn, s, h, -0.0)
    settled = 0
    while hn[0] > 0:
        u = hv[0]
        if (settled & _CLOCK_EVERY) == 0:
            with numba.objmode(now="float64"):
                now = time.perf_counter()
            if now > deadline:
                return TIMEOUT, np.empty(0, np.int64), settled
        heap_remove(hk1, hk2, hv, pos, hn, u)
        state[u] = 2
        settled += 1
        j = u % C
        i = (u // C) % R
        k = (u // (R * C)) % K
        if k == goal_k and i == goal_i and j == goal_j and goal_modes[u // (K * R * C)]:
            length = 1
            v = u
            while pred[v] >= 0:
                v = pred[v]
                length += 1
            path = np.empty(length, np.int64)
            v = u
            for q in range(length - 1, -1, -1):
                path[q] = v
                v = pred[v]
            return SOLVED, path, settled
        cnt = moves(u, F, cost, lw, cw, r, turn_cost, switch_cost, nb, w)
        need = hn[0] + cnt
        if need > hk1.shape[0]:
            hk1 = grow(hk1, need)
            hk2 = grow(hk2, need)
            hv = grow(hv, need)
        gu = g[u]
        for e in range(cnt):
            v = nb[e]
            gv = gu + w[e]
            sv = state[v]
            if sv == 0 or (sv == 1 and gv < g[v]):
                vj = v % C
                vi = (v // C) % R
                vk = (v // (R * C)) % K
                h = hmrc[v // (K * R * C), vi, vj] + turn_cost * bins_apart(vk, goal_k, K)
                if h < np.inf:
                    if sv == 0:
                        state[v] = 1
                        pos[v] = -1
                    g[v] = gv
                    pred[v] = u
                    heap_set(hk1, hk2, hv, pos, hn, v, gv + h, -gv)
    return NO_PATH, np.empty(0, np.int64), settled


@numba.njit(cache=True, nogil=True)
def states_cost(path, F, cost, lw, cw, r, turn_cost, switch_cost):
    """Sum of the move costs along `path` (consecutive nodes joined by moves); inf if one is not a move."""
    M = F.shape[0]
    nb = np.empty(MAX_MOVES_FIXED + M, np.int64)
    w = np.empty(MAX_MOVES_FIXED + M)
    total = 0.0
    for q in range(path.shape[0] - 1):
        cnt = moves(path[q], F, cost, lw, cw, r, turn_cost, switch_cost, nb, w)
        best = np.inf
        for e in range(cnt):
            if nb[e] == path[q + 1] and w[e] < best:
                best = w[e]
        total += best
    return total
