"""A library route by lazy shortest paths (Lazy PRM, Bohlin & Kavraki 2000), when the interval search
cannot finish in its budget; and the search's admissible time-to-goal bounds.

Every segment whose reach-avoid set at rest is non-empty can be traversed from rest to rest, so a chain of
segments joined by switches is dynamically feasible with a stop at every switch: finding *a* route is
graph connectivity. The shortest route by the segments' time bounds is found with one compiled shortest-path
kernel over the graph's array form, the library's and the query's edges together (planners/labels.py's
arrays); its primitives are then validated against the scene, the ones in collision removed, and the
search repeated until a route is free or none is left — A* guided by every node's distance to the goal
(the same kernel over the reversed arrays, once per query), so a round settles little beyond its route.
The route is timed exactly afterwards (at speed where its switches allow, else with stops). Dijkstra over
the reversed arrays also gives the search its time-to-goal bounds (:func:`distances`).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from .search import QueryGraph, RouteStep


def _route(qa, hops) -> tuple[RouteStep, ...]:
    """RouteSteps of (segment row or -1, switch ratio) hops along a node path of ``qa`` (consecutive
    switches compose)."""
    steps, ratio = [], 1.0
    for r, sw in hops:
        if r < 0:
            ratio = None if ratio is None or np.isnan(sw) else ratio * sw
        else:
            steps.append(RouteStep(*qa.segment(r), ratio))
            ratio = 1.0
    return tuple(steps)


@njit(cache=True)
def _shortest(gb, gx, tb, tx, start, goal, blocked, h, dist, pred, via):
    """Dijkstra from node ``start`` over the library's CSR ``gb`` and the query's ``gx`` (their segment
    tables ``tb``, ``tx``; planners/labels.py; reversed CSRs give distances to ``start``), weighted by the
    segments' time bounds (switches 1e-12; empty segments and those of ``blocked`` primitives left out),
    until ``goal`` is settled (-1: every node): True if it was. ``h``: a consistent lower bound of each
    node's distance to ``goal`` (A*: nodes come out by dist + h; zeros: Dijkstra; inf: no way on, never
    entered). ``pred[v]``: the edge into v (j of ``gb``, or len(gb's edges) + j of ``gx``), ``via[v]`` its
    tail."""
    N, Eb, Ex = gb[0].shape[0] - 1, gb[1].shape[0], gx[1].shape[0]
    Sb = tb[0].shape[0]
    dist[:] = np.inf
    pred[:] = -1
    done = np.zeros(dist.shape[0], dtype=np.bool_)
    hd = np.empty(Eb + Ex + 1)
    hn = np.empty(Eb + Ex + 1, dtype=np.int64)
    if not np.isfinite(h[start]):
        return False
    dist[start] = 0.0
    hd[0], hn[0], size = h[start], start, 1
    while size:
        u = hn[0]  # pop the smallest
        size -= 1
        if size:
            ld, ln = hd[size], hn[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and hd[c + 1] < hd[c]:
                    c += 1
                if hd[c] >= ld:
                    break
                hd[i], hn[i] = hd[c], hn[c]
                i = c
            hd[i], hn[i] = ld, ln
        if done[u]:
            continue
        done[u] = True
        if u == goal:
            return True
        d = dist[u]
        for part in range(2):
            if part == 0 and u >= N:
                continue
            g = gb if part == 0 else gx
            for j in range(g[0][u], g[0][u + 1]):
                v, r = g[1][j], g[2][j]
                if done[v]:
                    continue
                if r >= 0:
                    t = tb if r < Sb else tx
                    rr = r if r < Sb else r - Sb
                    b = t[8][rr]
                    if t[3][rr] or blocked[t[0][rr]] or not np.isfinite(b):
                        continue
                    w = d + max(b, 1e-12)
                else:
                    w = d + 1e-12
                if w < dist[v] and np.isfinite(h[v]):
                    dist[v], pred[v], via[v] = w, j if part == 0 else Eb + j, u
                    key = w + h[v]
                    i = size  # push
                    size += 1
                    while i > 0:
                        p = (i - 1) >> 1
                        if hd[p] <= key:
                            break
                        hd[i], hn[i] = hd[p], hn[p]
                        i = p
                    hd[i], hn[i] = key, v
    return False


def _setup(search, qg: QueryGraph):
    """(query arrays, the library's and the query's segment tables, blocked flags) of ``qg``."""
    qa = qg.arrays(search.arrays, search._bound)
    blocked = np.zeros(qa.n_primitives, dtype=bool)
    search._block(qa, blocked, qg.blocked)
    return qa, search.arrays.segments.columns(), qa.segments.columns(), blocked


def distances(search, qg: QueryGraph, node, reverse: bool = False) -> np.ndarray:
    """Per node of ``qg``'s arrays (the library's first, then the query's own), the shortest distance by
    time bounds from ``node`` (``reverse``: to it), blocked primitives left out; inf where there is no way."""
    qa, tb, tx, blocked = _setup(search, qg)
    base = search.arrays
    gb, gx = (base.reverse, qa.reverse) if reverse else ((base.indptr, base.dst, base.seg, base.ratio), qa.csr)
    n = qa.n_nodes
    dist, pred, via = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    _shortest(gb, gx, tb, tx, qa.id_of(node), -1, blocked, np.zeros(n), dist, pred, via)
    if reverse:  # kept for lazy_route's A* (a lower bound still once more primitives are blocked)
        qg.__dict__["_to_goal"] = (node, qa, dist)
    return dist


def lazy_route(
    search, qg: QueryGraph, start, goal, validate, deadline: float | None = None, max_rounds: int = 200
) -> tuple[RouteStep, ...] | None:
    """The shortest route (by time bounds) from ``start`` to ``goal`` through ``qg`` whose primitives
    ``validate(primitive)`` accepts (primitives it rejects join ``qg.blocked``); None if there is none
    (or the ``deadline``, a ``time.perf_counter()`` value, passes first). ``search``: the library's
    planners.search.RouteSearch (its graph's array form and time bounds)."""
    qa, tb, tx, blocked = _setup(search, qg)
    base = search.arrays
    gb = (base.indptr, base.dst, base.seg, base.ratio)
    n = qa.n_nodes
    dist, pred, via = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    s, g = qa.id_of(start), qa.id_of(goal)
    Eb = base.dst.size
    # A*: every node's distance to the goal with today's blocked primitives, a consistent lower bound for
    # every later round (blocking only lengthens routes); each round then settles little beyond its route
    kept = qg.__dict__.get("_to_goal")
    if kept is not None and kept[0] == goal and kept[1] is qa:
        h = kept[2]  # the search's, with fewer primitives blocked then
    else:
        h = distances(search, qg, goal, reverse=True)
    for _ in range(max_rounds):
        if deadline is not None and time.perf_counter() > deadline:
            return None
        if not _shortest(gb, qa.csr, tb, tx, s, g, blocked, h, dist, pred, via):
            return None
        hops = []  # (segment row or -1, switch ratio), goal back to start
        v = g
        while v != s:
            j = int(pred[v])
            seg, ratio = (base.seg[j], base.ratio[j]) if j < Eb else (qa.csr[2][j - Eb], qa.csr[3][j - Eb])
            hops.append((int(seg), float(ratio)))
            v = int(via[v])
        route = _route(qa, hops[::-1])
        bad = {step.primitive for step in route if not validate(step.primitive)}
        if not bad:
            return route
        qg.blocked.update(bad)
        search._block(qa, blocked, bad)
    return None


def reachable(search, qg: QueryGraph, start) -> set:
    """The library nodes reachable from ``start`` through ``qg`` (its blocked primitives left out;
    primitives not validated yet count as free)."""
    dist = distances(search, qg, start)[: len(search.arrays.nodes)]
    return {search.arrays.nodes[k] for k in np.flatnonzero(np.isfinite(dist))}
