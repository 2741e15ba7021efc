"""A library route by lazy shortest paths (Lazy PRM, Bohlin & Kavraki 2000), when the interval search
cannot finish in its budget.

Every segment whose reach-avoid set at rest is non-empty can be traversed from rest to rest, so a chain of
segments joined by switches is dynamically feasible with a stop at every switch: finding *a* route is
graph connectivity. The shortest route by the segments' time bounds is found with one compiled Dijkstra
from the start over the graph's array form, the library's and the query's edges together (planners/labels.py's
arrays); its primitives are then validated against the scene, the ones in collision removed, and the
search repeated until a route is free or none is left. The route is timed exactly afterwards
(at speed where its switches allow, else with stops).
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from numba import njit
from scipy.sparse.csgraph import dijkstra

from pathgraph.library.graph import QueryPrimitive, SegmentEdge

from .search import QueryGraph, RouteStep, segment_time_bound

_BLOCKED = 1e30  # weight of an edge of a blocked primitive (scipy has no edge removal)


@dataclass(frozen=True)
class LazyIndex:
    """The library's graph reversed as a CSR matrix, with the primitive of every stored edge (-1 for
    switches), so that blocked primitives are masked per query without rebuilding it."""

    nodes: list
    node_id: dict
    reverse: csr_matrix
    edge_primitive: np.ndarray  # aligned with reverse.data

    @classmethod
    def of(cls, graph, bound: dict) -> "LazyIndex":
        nodes = list(graph.nodes)
        node_id = {n: k for k, n in enumerate(nodes)}
        rows, cols, w, prim = [], [], [], []
        for u, v, e in graph.edges(data="edge"):
            rows.append(node_id[v])
            cols.append(node_id[u])
            if isinstance(e, SegmentEdge):
                b = bound.get((u, v), np.inf)
                w.append(max(b, 1e-12) if np.isfinite(b) and not e.segment.empty else _BLOCKED)
                prim.append(e.primitive)
            else:
                w.append(1e-12)
                prim.append(-1)
        rows, cols = np.array(rows, dtype=np.int64), np.array(cols, dtype=np.int64)
        order = np.lexsort((cols, rows))
        n = len(nodes)
        indptr = np.searchsorted(rows[order], np.arange(n + 1))
        m = csr_matrix((np.array(w)[order], cols[order], indptr), shape=(n, n))
        return cls(nodes, node_id, m, np.array(prim, dtype=np.int64)[order])

    def masked(self, blocked: set) -> csr_matrix:
        if not blocked:
            return self.reverse
        ids = np.array([p for p in blocked if not isinstance(p, QueryPrimitive)], dtype=np.int64)
        m = self.reverse.copy()
        if ids.size:
            m.data[np.isin(self.edge_primitive, ids)] = _BLOCKED
        return m


def _edge_cost(e) -> float:
    if not isinstance(e, SegmentEdge):
        return 1e-12
    seg = e.segment
    return np.inf if seg.empty else max(segment_time_bound(seg), 1e-12)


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


def _extra_dijkstra(sources: dict, edges_of, stop) -> tuple[dict, dict]:
    """Dijkstra over the query's own edges from ``sources`` {node: distance}; ``stop(node)`` ends a branch
    (library nodes). (distances, predecessors {node: (previous node, edge)})."""
    dist, pred = dict(sources), {}
    tie = itertools.count()
    heap = [(c, next(tie), n) for n, c in sources.items()]
    while heap:
        c, _, n = heapq.heappop(heap)
        if c > dist.get(n, np.inf) or stop(n):
            continue
        for v, e in edges_of(n):
            w = c + _edge_cost(e)
            if w < dist.get(v, np.inf):
                dist[v], pred[v] = w, (n, e)
                heapq.heappush(heap, (w, next(tie), v))
    return dist, pred


def _goal_side(index: LazyIndex, qg: QueryGraph, goal) -> tuple[dict, dict]:
    """The query's own edges followed backwards from ``goal`` down to library nodes (any number of hops:
    attachment lines, approach chains, bridges): (distances, predecessors)."""
    lib = index.node_id
    blocked = qg.blocked
    rev_extra: dict = {}
    for u, edges in qg.extra.items():
        for v, e in edges:
            if not isinstance(e, SegmentEdge) or e.primitive not in blocked:
                rev_extra.setdefault(v, []).append((u, e))
    return _extra_dijkstra({goal: 0.0}, lambda n: rev_extra.get(n, ()), lambda n: n in lib and n != goal)


def _start_side(index: LazyIndex, qg: QueryGraph, start) -> tuple[dict, dict]:
    """The query's own edges followed forwards from ``start`` up to library nodes (blocked primitives left
    out): (distances, predecessors)."""
    lib = index.node_id
    blocked = qg.blocked
    return _extra_dijkstra(
        {start: 0.0},
        lambda n: [
            (v, e)
            for v, e in qg.out_edges(n)
            if (n not in lib or v not in lib) and (not isinstance(e, SegmentEdge) or e.primitive not in blocked)
        ],
        lambda n: n in lib and n != start,
    )


def goal_bounds(index: LazyIndex, qg: QueryGraph, goal) -> np.ndarray:
    """Per library node (``index.nodes`` order), a lower bound of the time to ``goal`` by segment time
    bounds, blocked primitives left out (inf: the goal cannot be reached from there)."""
    back, _ = _goal_side(index, qg, goal)
    entries = sorted(index.node_id[n] for n in back if n in index.node_id)
    if not entries:
        return np.full(len(index.nodes), np.inf)
    d = dijkstra(index.masked(qg.blocked), directed=True, indices=entries, min_only=True)
    return np.where(d < 1e20, d, np.inf)


@njit(cache=True)
def _shortest(gb, gx, tb, tx, start, goal, blocked, dist, pred, via):
    """Dijkstra from node ``start`` over the library's CSR ``gb`` and the query's ``gx`` (their segment
    tables ``tb``, ``tx``; planners/labels.py), weighted by the segments' time bounds (switches 1e-12;
    empty segments and those of ``blocked`` primitives left out), until ``goal`` is settled: True if it
    was. ``pred[v]``: the edge into v (j of ``gb``, or len(gb's edges) + j of ``gx``), ``via[v]`` its tail."""
    N, Eb, Ex = gb[0].shape[0] - 1, gb[1].shape[0], gx[1].shape[0]
    Sb = tb[0].shape[0]
    dist[:] = np.inf
    pred[:] = -1
    done = np.zeros(dist.shape[0], dtype=np.bool_)
    hd = np.empty(Eb + Ex + 1)
    hn = np.empty(Eb + Ex + 1, dtype=np.int64)
    dist[start] = 0.0
    hd[0], hn[0], size = 0.0, start, 1
    while size:
        d, u = hd[0], hn[0]  # pop the smallest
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
                if w < dist[v]:
                    dist[v], pred[v], via[v] = w, j if part == 0 else Eb + j, u
                    i = size  # push
                    size += 1
                    while i > 0:
                        p = (i - 1) >> 1
                        if hd[p] <= w:
                            break
                        hd[i], hn[i] = hd[p], hn[p]
                        i = p
                    hd[i], hn[i] = w, v
    return False


def lazy_route(
    search, qg: QueryGraph, start, goal, validate, deadline: float | None = None, max_rounds: int = 200
) -> tuple[RouteStep, ...] | None:
    """The shortest route (by time bounds) from ``start`` to ``goal`` through ``qg`` whose primitives
    ``validate(primitive)`` accepts (primitives it rejects join ``qg.blocked``); None if there is none
    (or the ``deadline``, a ``time.perf_counter()`` value, passes first). ``search``: the library's
    planners.search.RouteSearch (its graph's array form and time bounds)."""
    qa = qg.arrays(search.arrays, search._bound)
    base = search.arrays
    gb = (base.indptr, base.dst, base.seg, base.ratio)
    tb, tx = base.segments.columns(), qa.segments.columns()
    blocked = np.zeros(qa.n_primitives, dtype=bool)
    search._block(qa, blocked, qg.blocked)
    n = qa.n_nodes
    dist, pred, via = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    s, g = qa.id_of(start), qa.id_of(goal)
    Eb = base.dst.size
    for _ in range(max_rounds):
        if deadline is not None and time.perf_counter() > deadline:
            return None
        if not _shortest(gb, qa.csr, tb, tx, s, g, blocked, dist, pred, via):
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


def reachable(index: LazyIndex, qg: QueryGraph, start) -> set:
    """The library nodes reachable from ``start`` through ``qg`` (its blocked primitives left out;
    primitives not validated yet count as free)."""
    fwd, _ = _start_side(index, qg, start)
    entries = sorted(index.node_id[n] for n in fwd if n in index.node_id)
    if not entries:
        return set()
    dist = dijkstra(index.masked(qg.blocked).T.tocsr(), directed=True, indices=entries, min_only=True)
    return {index.nodes[k] for k in np.flatnonzero(dist < 1e20)}
