"""numba kernels of D* Lite on the SRE lattice (:mod:`planner_adapters.replan`).

D* Lite (Koenig & Likhachev 2002, the optimised version of their Fig. 4) searches
backwards from the goal states; ``g[u]`` and ``rhs[u]`` estimate the cost from state ``u``
to the goal, ``rhs[u] = min over moves (w + g[v])`` (0 on a goal state), and the queue
holds exactly the states with ``g != rhs``, keyed ``(min(g, rhs) + h(u), min(g, rhs))``.
The lattice moves are :func:`planner_adapters._lattice_kernels.moves` (a symmetric graph:
the moves into a state are the reverse of the moves out of it, at the same cost).

Node ``N = M*K*R*C`` is a virtual start joined at cost 0 to the start state of every
allowed start mode, so a start with several modes is one vertex. ``h(u) = hxy[m, i, j] +
turn_cost * bins_apart(k, start_k)`` (``hxy`` (M, R, C): the relaxed cost from the start
states, :func:`planner_adapters.astar.relaxed_heuristic`), 0 on the virtual start. The
start moves between searches, so instead of D* Lite's ``k_m`` the caller recomputes ``h``
and every queued key (:func:`rekey`) before each search; ``g`` and ``rhs`` do not depend
on ``h``, so the invariants hold and the search resumes where the last one stopped.

The queue is the indexed binary heap of :mod:`planner_adapters._heap` (``hk1``, ``hk2``,
``hv``, ``pos``, ``hn``). Kernels that may add entries return the heap arrays (grown when
full).

Search constants travel as ``wts = (length_weight, cost_weight, resolution, turn_cost,
switch_cost)`` and ``at = (start_k, start_i, start_j, goal_k, goal_i, goal_j)``, with the
masks ``start_modes`` and ``goal_modes`` (M,) bool.
"""

from __future__ import annotations

import numba
import numpy as np

from ._heap import grow, heap_remove, heap_set, heapify, less
from ._lattice_kernels import MAX_MOVES_FIXED, bins_apart, moves

_KEY_RTOL = 1e-10  # the search goes on while the top key is within this of the start's value


# --------------------------------------------------------------------------- D* Lite's pieces

@numba.njit(cache=True, nogil=True)
def _is_at(u, k0, i0, j0, modes, K, R, C):
    """Whether node `u` is state (m, k0, i0, j0) with ``modes[m]``."""
    return (u % C == j0 and (u // C) % R == i0 and (u // (R * C)) % K == k0
            and modes[u // (K * R * C)])


@numba.njit(cache=True, nogil=True)
def _rhs(u, F, cost, wts, at, start_modes, goal_modes, g, nb, w):
    """``rhs[u]`` from its definition (0 on a goal state; the best start state on the virtual start)."""
    M, K, R, C = F.shape
    N = M * K * R * C
    best = np.inf
    if u == N:
        for m in range(M):
            if start_modes[m]:
                s = ((m * K + at[0]) * R + at[1]) * C + at[2]
                if g[s] < best:
                    best = g[s]
        return best
    if _is_at(u, at[3], at[4], at[5], goal_modes, K, R, C):
        return 0.0
    cnt = moves(u, F, cost, wts[0], wts[1], wts[2], wts[3], wts[4], nb, w)
    for e in range(cnt):
        c = w[e] + g[nb[e]]
        if c < best:
            best = c
    return best


@numba.njit(cache=True, nogil=True)
def _key(u, hxy, wts, at, g, rhs, K, R, C, N):
    mn = min(g[u], rhs[u])
    if u == N:
        return mn, mn
    h = hxy[u // (K * R * C), (u // C) % R, u % C] + wts[3] * bins_apart((u // (R * C)) % K, at[0], K)
    return mn + h, mn


@numba.njit(cache=True, nogil=True)
def _update_vertex(u, hxy, wts, at, g, rhs, hk1, hk2, hv, pos, hn, K, R, C, N):
    if g[u] != rhs[u]:
        k1, k2 = _key(u, hxy, wts, at, g, rhs, K, R, C, N)
        heap_set(hk1, hk2, hv, pos, hn, u, k1, k2)
    elif pos[u] >= 0:
        heap_remove(hk1, hk2, hv, pos, hn, u)


# --------------------------------------------------------------------------- kernels

@numba.njit(cache=True, nogil=True)
def touch(nodes, F, cost, g, rhs, pos, hk1, hk2, hv, hn, wts, at, start_modes, goal_modes):
    """Recompute ``rhs`` of `nodes` from the (new) lattice and queue the inconsistent ones.

    D* Lite's UpdateVertex, except that the queue is left *unordered* (entries appended or
    dropped in O(1), keys not set): :func:`rekey` must run before :func:`compute`.
    """
    M = F.shape[0]
    need = hn[0] + nodes.shape[0] + 1
    hk1 = grow(hk1, need)
    hk2 = grow(hk2, need)
    hv = grow(hv, need)
    nb = np.empty(MAX_MOVES_FIXED + M, np.int64)
    w = np.empty(MAX_MOVES_FIXED + M)
    for u in nodes:
        rhs[u] = _rhs(u, F, cost, wts, at, start_modes, goal_modes, g, nb, w)
        p = pos[u]
        if g[u] != rhs[u]:
            if p < 0:
                p = hn[0]
                hn[0] = p + 1
                hv[p] = u
                pos[u] = p
        elif p >= 0:
            n = hn[0] - 1
            hn[0] = n
            pos[u] = -1
            if p != n:
                hv[p] = hv[n]
                pos[hv[p]] = p
    return hk1, hk2, hv


@numba.njit(cache=True, nogil=True)
def changed_cells(F_old, c_old, F_new, c_new, di, dj):
    """(R, C) bool: the cells whose lattice differs between two maps (new (i, j) = old (i + di, j + dj)).

    A cell changed when ``feasible`` differs in some mode and bin, or ``cost`` differs in a
    mode that stands on it (in some bin) in either map; a cell that entered the window
    changed when some mode stands on it.
    """
    M, K, R, C = F_new.shape
    out = np.zeros((R, C), np.bool_)
    stand_old = np.zeros((R, C), np.bool_)
    stand_new = np.zeros((R, C), np.bool_)
    for m in range(M):
        stand_old[:] = False
        stand_new[:] = False
        for k in range(K):
            for i in range(R):
                io = i + di
                for j in range(C):
                    jo = j + dj
                    f = F_new[m, k, i, j]
                    if f:
                        stand_new[i, j] = True
                    if 0 <= io < R and 0 <= jo < C:
                        fo = F_old[m, k, io, jo]
                        if fo:
                            stand_old[i, j] = True
                        if f != fo:
                            out[i, j] = True
                    elif f:
                        out[i, j] = True
        for i in range(R):
            io = i + di
            for j in range(C):
                jo = j + dj
                if (stand_old[i, j] or stand_new[i, j]) and 0 <= io < R and 0 <= jo < C \
                        and c_old[m, io, jo] != c_new[m, i, j]:
                    out[i, j] = True
    return out


@numba.njit(cache=True, nogil=True)
def rekey(F, hxy, wts, at, g, rhs, pos, hk1, hk2, hv, hn):
    """Recompute every queued key with the current heuristic and restore the heap order."""
    M, K, R, C = F.shape
    N = M * K * R * C
    n = hn[0]
    for p in range(n):
        k1, k2 = _key(hv[p], hxy, wts, at, g, rhs, K, R, C, N)
        hk1[p] = k1
        hk2[p] = k2
    heapify(hk1, hk2, hv, pos, n)


@numba.njit(cache=True, nogil=True)
def compute(F, cost, hxy, wts, at, start_modes, goal_modes, g, rhs, pos, hk1, hk2, hv, hn):
    """D* Lite's ComputeShortestPath towards the virtual start; returns the heap arrays and the pops.

    It runs until the top key's first component is *above* the virtual start's value by a
    relative ``_KEY_RTOL`` (D* Lite stops at a top key equal to the start's): the heuristic
    is exact along straight stretches, so a state on the best path can have ``g + h`` equal
    to the start's value but for rounding while its own value is still stale, and the
    virtual start's links cost 0, so such a state can tie with it on both key components.
    D* Lite's second key component already expands the states whose ``g + h`` equals the
    optimum, so this adds the few on the start cell.
    """
    M, K, R, C = F.shape
    N = M * K * R * C
    V = N
    nb = np.empty(MAX_MOVES_FIXED + M, np.int64)
    w = np.empty(MAX_MOVES_FIXED + M)
    nb2 = np.empty(MAX_MOVES_FIXED + M, np.int64)
    w2 = np.empty(MAX_MOVES_FIXED + M)
    pops = 0
    while hn[0] > 0:
        kv = min(g[V], rhs[V])
        t1, t2 = hk1[0], hk2[0]
        below = t1 <= kv + _KEY_RTOL * (1.0 + kv) if kv < np.inf else t1 < np.inf
        if not (below or rhs[V] != g[V]):
            break
        need = hn[0] + MAX_MOVES_FIXED + M + 2
        if need > hk1.shape[0]:
            hk1 = grow(hk1, need)
            hk2 = grow(hk2, need)
            hv = grow(hv, need)
        u = hv[0]
        pops += 1
        n1, n2 = _key(u, hxy, wts, at, g, rhs, K, R, C, N)
        if less(t1, t2, n1, n2):
            heap_set(hk1, hk2, hv, pos, hn, u, n1, n2)
            continue
        if g[u] > rhs[u]:                                   # overconsistent: settle
            g[u] = rhs[u]
            heap_remove(hk1, hk2, hv, pos, hn, u)
            if u == V:
                continue
            gu = g[u]
            cnt = moves(u, F, cost, wts[0], wts[1], wts[2], wts[3], wts[4], nb, w)
            for e in range(cnt):
                s = nb[e]
                c = w[e] + gu
                if c < rhs[s] and not _is_at(s, at[3], at[4], at[5], goal_modes, K, R, C):
                    rhs[s] = c
                    _update_vertex(s, hxy, wts, at, g, rhs, hk1, hk2, hv, pos, hn, K, R, C, N)
            if gu < rhs[V] and _is_at(u, at[0], at[1], at[2], start_modes, K, R, C):
                rhs[V] = gu
                _update_vertex(V, hxy, wts, at, g, rhs, hk1, hk2, hv, pos, hn, K, R, C, N)
        else:                                               # underconsistent: raise, requeue dependants
            g_old = g[u]
            g[u] = np.inf
            if u == V:
                rhs[V] = _rhs(V, F, cost, wts, at, start_modes, goal_modes, g, nb2, w2)
                _update_vertex(V, hxy, wts, at, g, rhs, hk1, hk2, hv, pos, hn, K, R, C, N)
                continue
            _update_vertex(u, hxy, wts, at, g, rhs, hk1, hk2, hv, pos, hn, K, R, C, N)
            cnt = moves(u, F, cost, wts[0], wts[1], wts[2], wts[3], wts[4], nb, w)
            for e in range(cnt):
                s = nb[e]
                if rhs[s] >= w[e] + g_old and not _is_at(s, at[3], at[4], at[5], goal_modes, K, R, C):
                    rhs[s] = _rhs(s, F, cost, wts, at, start_modes, goal_modes, g, nb2, w2)
                    _update_vertex(s, hxy, wts, at, g, rhs, hk1, hk2, hv, pos, hn, K, R, C, N)
            if rhs[V] >= g_old and _is_at(u, at[0], at[1], at[2], start_modes, K, R, C):
                rhs[V] = _rhs(V, F, cost, wts, at, start_modes, goal_modes, g, nb2, w2)
                _update_vertex(V, hxy, wts, at, g, rhs, hk1, hk2, hv, pos, hn, K, R, C, N)
    return hk1, hk2, hv, pops


@numba.njit(cache=True, nogil=True)
def extract_path(F, cost, wts, at, start_modes, goal_modes, g):
    """The path from the best start state to a goal state, down the ``g`` values.

    From each state the next is a move ``u -> v`` with ``w + g[v]`` smallest (D* Lite's
    rule). Every move costs > 0 (the caller makes zero costs tiny and positive), so ``g``
    falls at every step and the walk cannot loop; it is cut after N steps all the same.

    Returns
    -------
    path : (L,) int64
        Nodes, start state first; empty when no start state has a finite ``g``.
    cost : float
        Sum of the move costs along it; inf if the walk broke off (which would be a bug).
    """
    M, K, R, C = F.shape
    N = M * K * R * C
    nb = np.empty(MAX_MOVES_FIXED + M, np.int64)
    w = np.empty(MAX_MOVES_FIXED + M)
    u = -1
    best = np.inf
    for m in range(M):
        if start_modes[m]:
            s = ((m * K + at[0]) * R + at[1]) * C + at[2]
            if g[s] < best:
                best = g[s]
                u = s
    if u < 0:
        return np.empty(0, np.int64), np.inf
    path = np.empty(256, np.int64)
    path[0] = u
    L = 1
    total = 0.0
    while L <= N:
        if _is_at(u, at[3], at[4], at[5], goal_modes, K, R, C):
            return path[:L], total
        cnt = moves(u, F, cost, wts[0], wts[1], wts[2], wts[3], wts[4], nb, w)
        value, nxt, paid = np.inf, -1, 0.0
        for e in range(cnt):
            c = w[e] + g[nb[e]]
            if c < value:
                value, nxt, paid = c, nb[e], w[e]
        if nxt < 0:
            break
        if L == path.shape[0]:
            path = grow(path, L + 1)
        path[L] = nxt
        L += 1
        total += paid
        u = nxt
    return path[:L], np.inf
