"""A library route by lazy shortest paths (Lazy PRM, Bohlin & Kavraki 2000), when the interval search
cannot finish in its budget.

Every segment whose reach-avoid set at rest is non-empty can be traversed from rest to rest, so a chain of
segments joined by switches is dynamically feasible with a stop at every switch: finding *a* route is
graph connectivity. The shortest route by the segments' time bounds is found with one Dijkstra over the
library's reversed graph (scipy, from the goal's entry nodes) stitched to the query's own nodes by a small
Dijkstra in Python; its primitives are then validated against the scene, the ones in collision removed,
and the search repeated until a route is free or none is left. The route is timed exactly afterwards
(at speed where its switches allow, else with stops).
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from pathgraph.library.graph import QueryPrimitive, SegmentEdge, SwitchEdge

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


def _route(hops) -> tuple[RouteStep, ...]:
    """RouteSteps of a list of edges along a node path (consecutive switches compose)."""
    steps, ratio = [], 1.0
    for e in hops:
        if isinstance(e, SwitchEdge):
            ratio = None if ratio is None or not e.at_speed else ratio * e.ratio
        else:
            seg = e.segment
            steps.append(RouteStep(e.primitive, float(seg.s[0]), float(seg.s[-1]), ratio))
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


def lazy_route(
    index: LazyIndex, qg: QueryGraph, start, goal, validate, deadline: float | None = None, max_rounds: int = 200
) -> tuple[RouteStep, ...] | None:
    """The shortest route (by time bounds) from ``start`` to ``goal`` through ``qg`` whose primitives
    ``validate(primitive)`` accepts (primitives it rejects join ``qg.blocked``); None if there is none
    (or the ``deadline``, a ``time.perf_counter()`` value, passes first)."""
    lib = index.node_id
    for _ in range(max_rounds):
        if deadline is not None and time.perf_counter() > deadline:
            return None
        blocked = qg.blocked
        back, back_pred = _goal_side(index, qg, goal)
        entries = sorted(lib[n] for n in back if n in lib)
        to_goal = pred = None
        if entries:
            to_goal, pred = dijkstra(
                index.masked(blocked), directed=True, indices=entries, min_only=True, return_predecessors=True
            )[:2]
        fwd, fwd_pred = _start_side(index, qg, start)
        best, via = np.inf, None
        if goal in fwd:
            best, via = fwd[goal], "direct"
        if to_goal is not None:
            for n, c in fwd.items():
                k = lib.get(n)
                if k is not None and c + to_goal[k] < best and to_goal[k] < 1e20:
                    best, via = c + to_goal[k], n
        if via is None:
            return None
        hops = []
        node = goal if via == "direct" else via
        while node != start:  # start ... via (or the goal)
            node, e = fwd_pred[node]
            hops.append(e)
        hops.reverse()
        if via != "direct":
            k = lib[via]
            entry_set = set(entries)
            while k not in entry_set:  # via ... an entry node, through the library
                nxt = int(pred[k])
                u, v = index.nodes[k], index.nodes[nxt]
                hops.append(qg.base.edges[u, v]["edge"])
                k = nxt
            node = index.nodes[k]
            while node != goal:  # the entry node ... the goal
                node, e = back_pred[node]
                hops.append(e)
        bad = {e.primitive for e in hops if isinstance(e, SegmentEdge) and not validate(e.primitive)}
        if not bad:
            return _route(hops)
        blocked.update(bad)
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
