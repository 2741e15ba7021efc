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

#: Reopenings of a node a search's heap has room for (one per lazy round that rejects only goal connectors).
_REOPENS = 256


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


@njit(cache=True, inline="always")
def _bound(r, Sb, tb, tx, blocked) -> float:
    """The weight of an edge whose segment row is ``r`` (-1: a switch, 1e-12) — a row of the library's table
    ``tb`` below ``Sb``, else of the query's ``tx``: the segment's time bound, at least 1e-12; inf for an empty
    segment, one of a ``blocked`` primitive or one without a finite bound. (:func:`_shortest` has it written
    out: as a call, its loop took twice as long — a full Dijkstra over 11,000 nodes 3.3 -> 7.1 ms.)"""
    if r < 0:
        return 1e-12
    t = tb if r < Sb else tx
    rr = r if r < Sb else r - Sb
    b = t[8][rr]
    if t[3][rr] or blocked[t[0][rr]] or not np.isfinite(b):
        return np.inf
    return max(b, 1e-12)


@njit(cache=True, inline="always")
def _push(hd, hn, n, key, v) -> int:
    """Push node ``v`` with ``key`` onto the binary heap (hd keys, hn nodes) of ``n`` entries; the new size."""
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if hd[p] <= key:
            break
        hd[i], hn[i] = hd[p], hn[p]
        i = p
    hd[i], hn[i] = key, v
    return n + 1


@njit(cache=True)
def _shortest(gb, gx, tb, tx, goal, radius, blocked, h, dist, pred, via, done, hd, hn, size):
    """Dijkstra (A* where ``h`` is not zero) over the library's CSR ``gb`` and the query's ``gx`` (their
    segment tables ``tb``, ``tx``; planners/labels.py; reversed CSRs give distances to the start), weighted
    by the segments' time bounds (switches 1e-12; empty segments and those of ``blocked`` primitives left
    out), from the state it is given — ``dist``, ``pred``, ``via``, ``done`` and the heap ``hd`` (keys
    dist + h), ``hn`` (nodes), ``size[0]`` (:class:`ShortestPaths`) — and left in it, so that it can go on:
    until ``goal`` is settled (True; -1: none) or every key left exceeds ``radius`` or none is left (False).
    ``h``: a consistent lower bound of each node's distance to ``goal`` (inf: no way on, never entered).
    ``pred[v]``: the edge into v (j of ``gb``, or len(gb's edges) + j of ``gx``), ``via[v]`` its tail."""
    N, Eb = gb[0].shape[0] - 1, gb[1].shape[0]
    Sb = tb[0].shape[0]
    n = size[0]
    while n:
        if done[hn[0]] or hd[0] <= radius:  # pop the smallest (a settled node's stale entry: always)
            u, key = hn[0], hd[0]
        else:
            break
        n -= 1
        if n:
            ld, ln = hd[n], hn[n]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= n:
                    break
                if c + 1 < n and hd[c + 1] < hd[c]:
                    c += 1
                if hd[c] >= ld:
                    break
                hd[i], hn[i] = hd[c], hn[c]
                i = c
            hd[i], hn[i] = ld, ln
        if done[u] or key != dist[u] + h[u]:  # settled, or an entry its distance no longer has (reopen)
            continue
        done[u] = True
        if u == goal:
            size[0] = n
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
                if r >= 0:  # the weight, as _bound gives it (written out here: see _bound)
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
                    n = _push(hd, hn, n, w + h[v], v)
    size[0] = n
    return False


@njit(cache=True)
def _reopen(gb, gx, rx, tb, tx, node, blocked, h, dist, pred, via, done, hd, hn, size):
    """Node ``node`` (a query node: every edge into it is the query's, ``rx`` their reversed CSR) unsettled
    again after primitives were blocked: its distance recomputed from the settled nodes' edges into it that
    are left, and pushed (the nodes not settled yet relax their edges into it when they are). False if the
    heap is full (start again instead)."""
    if size[0] >= hd.shape[0]:
        return False
    Eb, Sb = gb[1].shape[0], tb[0].shape[0]
    done[node] = False
    best, bj, bu = np.inf, -1, -1
    for e in range(rx[0][node], rx[0][node + 1]):
        u = rx[1][e]
        if not done[u]:
            continue
        for j in range(gx[0][u], gx[0][u + 1]):
            if gx[1][j] != node:
                continue
            w = dist[u] + _bound(gx[2][j], Sb, tb, tx, blocked)
            if w < best:
                best, bj, bu = w, j, u
    dist[node], pred[node], via[node] = best, (Eb + bj) if bj >= 0 else -1, bu
    if np.isfinite(best) and np.isfinite(h[node]):
        size[0] = _push(hd, hn, size[0], best + h[node], node)
    return True


def _setup(search, qg: QueryGraph):
    """(query arrays, the library's and the query's segment tables, blocked flags) of ``qg``."""
    qa = qg.arrays(search.arrays, search._bound)
    blocked = search.blocked_flags(qa, qg)
    return qa, search.arrays.segments.columns(), qa.segments.columns(), blocked


class ShortestPaths:
    """One shortest-path search over a query graph's arrays (planners/labels.py), forward or reversed, its
    state kept between calls: :meth:`run` settles nodes until a goal or out to a radius and can be called
    again with a wider one (a truncated search is as good as a whole one wherever it has reached)."""

    def __init__(self, search, qg: QueryGraph, reverse: bool = False):
        self.qa, self.tb, self.tx, self.blocked = _setup(search, qg)
        base = search.arrays
        self.Eb = base.dst.size
        self.gb, self.gx = (
            (base.reverse, self.qa.reverse) if reverse else ((base.indptr, base.dst, base.seg, base.ratio), self.qa.csr)
        )
        n = self.qa.n_nodes
        self.dist, self.done = np.empty(n), np.empty(n, dtype=np.bool_)
        self.pred, self.via = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        # every push relaxes an edge, or reopens a node (:meth:`reopen`, once a lazy round): never more
        m = self.Eb + self.gx[1].size + 1 + _REOPENS
        self.hd, self.hn, self.size = np.empty(m), np.empty(m, dtype=np.int64), np.zeros(1, dtype=np.int64)
        self.h = np.zeros(n)

    def restart(self, node, h: np.ndarray | None = None) -> "ShortestPaths":
        """Start again from ``node`` (A* towards a goal when ``h`` is given: consistent lower bounds of every
        node's distance to it)."""
        self.h = np.zeros(self.dist.size) if h is None else h
        self.dist[:] = np.inf
        self.pred[:] = -1
        self.done[:] = False
        k = self.qa.id_of(node) if not isinstance(node, (int, np.integer)) else int(node)
        self.size[0] = 0
        if np.isfinite(self.h[k]):
            self.dist[k], self.hd[0], self.hn[0], self.size[0] = 0.0, self.h[k], k, 1
        return self

    def run(self, goal: int = -1, radius: float = np.inf) -> bool:
        """Settle nodes until node ``goal`` (an index of the arrays; -1: none) is settled (True) or every
        node left is farther than ``radius`` (False)."""
        return bool(
            _shortest(
                self.gb, self.gx, self.tb, self.tx, goal, float(radius), self.blocked, self.h,
                self.dist, self.pred, self.via, self.done, self.hd, self.hn, self.size,
            )
        )  # fmt: skip

    def reopen(self, node: int) -> bool:
        """Go on after primitives whose every edge ends at query node ``node`` were blocked (in
        ``self.blocked``): only its distance can change, so it alone is unsettled and its distance recomputed
        (the heuristic kept: blocking only lengthens the ways, it is still a lower bound). False where the
        search must start again instead."""
        return bool(
            _reopen(
                self.gb, self.gx, self.qa.reverse, self.tb, self.tx, int(node), self.blocked, self.h,
                self.dist, self.pred, self.via, self.done, self.hd, self.hn, self.size,
            )
        )  # fmt: skip

    @property
    def frontier(self) -> float:
        """A lower bound of the distance of every node not settled yet (inf once none is reachable)."""
        return float(self.hd[0]) if self.size[0] else np.inf

    def bounds(self) -> np.ndarray:
        """Per node, a consistent lower bound of its distance: exact where settled, else :attr:`frontier`
        (so inf wherever the search is complete and did not reach)."""
        return np.where(self.done, self.dist, self.frontier)

    def hops(self, start: int, goal: int) -> list:
        """(segment row or -1, switch ratio) of the edges of the settled path ``start`` -> ``goal``, in order."""
        out, v, Eb = [], goal, self.Eb
        (_, _, seg, ratio), (_, _, xseg, xratio) = self.gb, self.gx
        while v != start:
            j = int(self.pred[v])
            out.append((int(seg[j]), float(ratio[j])) if j < Eb else (int(xseg[j - Eb]), float(xratio[j - Eb])))
            v = int(self.via[v])
        return out[::-1]


def warm(search) -> None:
    """Load (on a first run, compile) :func:`_reopen`, which only a query whose lazy round rejects a goal
    connector reaches: once on a throwaway search over the library's graph (the arrays a query passes)."""
    if not search.nodes:
        return
    sp = ShortestPaths(search, QueryGraph(search.library)).restart(search.nodes[0])
    sp.run(0)
    sp.reopen(0)


def distances(search, qg: QueryGraph, node, reverse: bool = False) -> np.ndarray:
    """Per node of ``qg``'s arrays (the library's first, then the query's own), the shortest distance by
    time bounds from ``node`` (``reverse``: to it), blocked primitives left out; inf where there is no way."""
    sp = to_goal(search, qg, node) if reverse else ShortestPaths(search, qg).restart(node)
    sp.run()
    return sp.bounds()


def to_goal(search, qg: QueryGraph, goal) -> ShortestPaths:
    """The reversed search from ``goal`` of ``qg`` (kept on it for the query's searches: a lower bound of
    the time to the goal still once more primitives are blocked), made on first use and settled only as
    far as asked (``run(radius=...)``, then ``bounds()``): the lazy route's A* and the interval search's
    pruning need only the nodes nearer than the route they find."""
    qa = qg.arrays(search.arrays, search._bound)
    kept = qg.__dict__.get("_to_goal")
    if kept is not None and kept[0] == goal and kept[1].qa is qa:
        return kept[1]
    sp = ShortestPaths(search, qg, reverse=True).restart(goal)
    qg.__dict__["_to_goal"] = (goal, sp)
    return sp


def lazy_route(
    search, qg: QueryGraph, start, goal, validate, deadline: float | None = None, max_rounds: int = 200
) -> tuple[RouteStep, ...] | None:
    """The shortest route (by time bounds) from ``start`` to ``goal`` through ``qg`` whose primitives
    ``validate(primitive)`` accepts (primitives it rejects join ``qg.blocked``); None if there is none
    (or the ``deadline``, a ``time.perf_counter()`` value, passes first). ``search``: the library's
    planners.search.RouteSearch (its graph's array form and time bounds)."""
    back = to_goal(search, qg, goal)
    qa = back.qa
    s, g = qa.id_of(start), qa.id_of(goal)
    # A*: every node's distance to the goal, settled out to the start first and then out to the last
    # round's route (blocking only lengthens routes: a round settles little beyond its route)
    back.run(s)
    ahead = ShortestPaths(search, qg)
    into_goal = _into_only(qa, ahead.tx, len(search.arrays.segments.prim), g)
    fresh = True
    for _ in range(max_rounds):
        if deadline is not None and time.perf_counter() > deadline:
            return None
        if fresh:
            ahead.restart(s, back.bounds())
        if not ahead.run(g):
            return None
        route = _route(qa, ahead.hops(s, g))
        bad = {step.primitive for step in route if not validate(step.primitive)}
        if not bad:
            return route
        qg.blocked.update(bad)
        search._block(qa, ahead.blocked, bad)
        # the query's primitives into the goal (its connectors, nearly all a round rejects) change only the
        # goal's distance: the search goes on from where it stopped; any other, it starts again
        ids = [qa.prim_index(p) for p in bad]
        fresh = not (all(i is not None and into_goal[i] for i in ids) and ahead.reopen(g))
        if fresh:
            back.run(radius=float(ahead.dist[g]))
    return None


def _into_only(qa, tx, Sb: int, g: int) -> np.ndarray:
    """Per primitive of ``qa``: is it the query's own and does every edge of its segments end at node ``g``?"""
    _, dst, seg, _ = qa.csr
    own = seg >= Sb  # the query's segment rows (all of its edges' segments)
    prims = tx[0][seg[own] - Sb]
    ok = np.zeros(qa.n_primitives, dtype=bool)
    ok[prims] = True
    ok[prims[dst[own] != g]] = False
    ok[: len(qa.base.primitives)] = False
    return ok


def reachable(search, qg: QueryGraph, start) -> set:
    """The library nodes reachable from ``start`` through ``qg`` (its blocked primitives left out;
    primitives not validated yet count as free)."""
    dist = distances(search, qg, start)[: len(search.arrays.nodes)]
    return {search.arrays.nodes[k] for k in np.flatnonzero(np.isfinite(dist))}
