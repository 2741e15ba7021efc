"""Route search over a library's switch graph by interval propagation, and the exact pass on a route.

A label is (node, interval of ṡ² reachable there, a lower bound of the time so far). Along a segment the
interval is clipped to the states from which the segment can be finished (W(R_any, s0)) and mapped by the
segment's monotone transfer map; an at-speed switch scales it by ratio² (ṡ_b = ratio ṡ_a, eqs. 12-13), a
stop-only switch keeps only rest. The goal is reached at rest through the last segment's R_rest.

Time bounds are admissible (each segment at its fastest admissible speed; to the goal, the larger of the
joint distance at the joint speed limits and a per-query Dijkstra over the reversed graph weighted by the
segment bounds): a best-first search over simple routes (no primitive twice). A label is dropped when
another label at the same node (and switching state) holds a superset of its speeds with a time bound
smaller by ``DOMINANCE_MARGIN`` (dominance); the bound is not the time itself, so this can lose the optimum — the
tests measure by
how much against brute force. A complete route goes back on the queue with its bound; when it comes out
first it is validated (lazily, against the scene) and timed exactly (backward sets through the route, then
the time-optimal forward profile) and queued again with that time; the first exactly timed route to come
out is the best.

The graph searched is a :class:`QueryGraph`: the library's graph (shared, never modified) plus the
query's own nodes and edges (attachment primitives, the start) and the primitives a scene blocks. The
loop over labels runs compiled on their array forms (planners/labels.py: the library's GraphArrays beside
the query's QueryArrays); this module keeps what needs Python — validating a complete route against the
scene and timing it exactly — and the deadline.
"""

from __future__ import annotations

import enum
import itertools
import operator
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from pathgraph.errors import InfeasibleError, InputError
from pathgraph.plans.jerk import jerk_window, switch_speed_cap
from pathgraph.library.graph import PrimitiveId, SegmentEdge, SwitchEdge
from pathgraph.library.graph import GraphArrays
from pathgraph.library.segment import segment_grid, segment_time_bound
from pathgraph.phase.sets import phase_plane

from . import labels


class SearchStatus(enum.Enum):
    """How a search ended: a route found, none in the graph, or stopped by its expansion or time limit."""

    FOUND = "found"
    EXHAUSTED = "exhausted"  # every route tried: the graph holds none (as pruned/blocked)
    EXPANSION_LIMIT = "expansion limit"  # max_expansions labels expanded first
    TIMEOUT = "timeout"  # the deadline passed first


class SearchError(InfeasibleError):
    """No route found; ``status`` says why (never FOUND), ``expanded`` how many labels were expanded."""

    def __init__(self, message: str, status: SearchStatus, expanded: int = 0):
        super().__init__(message)
        self.status, self.expanded = status, expanded


#: A label is dropped only when another one at its node holds a superset of its speeds with a time bound
#: at least 3 % smaller: bounds are not times, and near-ties are where they mislead (measured against brute
#: force in tests/test_search.py: with ties pruned, 10 of 12 optima within 1 %; with this margin, all).
DOMINANCE_MARGIN = 0.97
_OWN_PLANES = 8  # query paths' phase planes kept (RouteSearch.plane)
_EDGE = operator.itemgetter("edge")  # the edge of a networkx edge's attributes


@dataclass(frozen=True)
class RouteStep:
    """Primitive ``primitive`` from s0 to s1, entered with ṡ = ``ratio`` x the previous step's final ṡ
    (None: stop-only; 1.0 for the first step and for continuing along the same primitive)."""

    primitive: PrimitiveId
    s0: float
    s1: float
    ratio: float | None


@dataclass(frozen=True)
class RoutePlan:
    route: tuple[RouteStep, ...]
    duration: float
    profiles: tuple  # pathgraph.Profile per step (time-optimal inside the route's sets)
    expanded: int  # labels expanded by the search
    pruned: int = 0  # labels dropped by dominance
    status: SearchStatus = SearchStatus.FOUND


@dataclass
class QueryGraph:
    """The library's switch graph seen by one query: extra nodes/edges and blocked primitives on top.

    ``extra`` maps a node to extra out-edges [(next node, edge)] (a SegmentEdge or SwitchEdge, as the
    library's edges hold); ``switches`` holds the switches between one of the query's nodes and many of the
    library's in array form (:meth:`add_switches`: what attaching a primitive to a library configuration
    adds); ``paths`` and ``q`` hold the query's own primitives and node configurations.
    """

    base: object  # the library (its arrays and node_q: what queries use), or a networkx.DiGraph of it
    extra: dict = field(default_factory=dict)
    q: dict = field(default_factory=dict)
    paths: dict = field(default_factory=dict)  # name -> (path, switch points)
    grids: dict = field(default_factory=dict)  # name -> own grid (else the library's)
    blocked: set = field(default_factory=set)  # primitives a scene rules out
    switches: list = field(default_factory=list)  # [(node, library node ids, ratios, out)]: add_switches

    def __post_init__(self):
        arrays = getattr(self.base, "arrays", None)
        self._arrays_of_base = arrays if isinstance(arrays, GraphArrays) else None  # else a DiGraph

    def add_edge(self, u, v, edge: SegmentEdge | SwitchEdge) -> None:
        self.extra.setdefault(u, []).append((v, edge))

    def add_switches(self, u, v, ratios: np.ndarray) -> None:
        """Switches from node ``u`` to each of the library's nodes ``v`` (an int array of ids in its arrays),
        or from each of ``u`` (such an array) to node ``v``, with ``ratios`` (NaN: stop-only) — the
        SwitchEdges they stand for, without an object each (planners/attach.py's NodeIndex gives them).
        Kept in :attr:`switches` as (the query's node, the ids, the ratios, True where it leaves the node)."""
        if self._arrays_of_base is None:
            raise InputError("switches by node id need the library's arrays (a QueryGraph of a Library)")
        out = isinstance(v, np.ndarray)
        ratios = np.asarray(ratios, dtype=float)
        if out == isinstance(u, np.ndarray) or (v if out else u).shape != ratios.shape:
            raise InputError("add_switches: one of u and v is an array of node ids, as long as ratios")
        self.switches.append((u if out else v, np.asarray(v if out else u, dtype=np.int64), ratios, out))

    def leaves(self, node) -> bool:
        """Has the query added an edge leaving ``node`` (one at a time or among :attr:`switches`)?"""
        return node in self.extra or any(out and own == node for own, _, _, out in self.switches)

    def arrays(self, base, bound) -> "labels.QueryArrays":
        """This graph's own part as arrays beside the library's ``base`` (planners/labels.py), built again
        only when edges or nodes were added since; ``bound(u, v, segment)``: a segment's time bound."""
        n_edges = sum(map(len, self.extra.values())) + sum(r.size for _, _, r, _ in self.switches)
        key = (id(base), n_edges, len(self.q))
        cached = self.__dict__.get("_arrays")
        if cached is None or cached[0] != key:
            cached = self.__dict__["_arrays"] = (key, labels.QueryArrays.of(base, self, bound))
        return cached[1]

    def out_edges(self, node):
        """(next node, edge) of the edges leaving ``node``, the library's (in its order) then the query's."""
        extra = self.extra.get(node, ())
        a = self._arrays_of_base
        if a is None:  # a DiGraph: its adjacency dict, no view objects per call
            adj = self.base._adj.get(node)
            edges = () if adj is None else zip(adj, map(_EDGE, adj.values()))
        else:
            k = a.node_id.get(node)
            edges = () if k is None else [_edge_of(a, j) for j in range(int(a.indptr[k]), int(a.indptr[k + 1]))]
        return itertools.chain(edges, extra, self._switches_from(node))

    def _switches_from(self, node) -> list:
        """(next node, SwitchEdge) of :attr:`switches` leaving ``node``."""
        a, found = self._arrays_of_base, []
        k = None if a is None else a.node_id.get(node)
        for own, ids, ratios, out in self.switches:
            if out and own == node:
                found += zip([a.nodes[i] for i in ids.tolist()], ratios.tolist())
            elif not out and k is not None:
                found += [(own, r) for r in ratios[ids == k].tolist()]
        return [(w, SwitchEdge(None if np.isnan(r) else r)) for w, r in found]

    def node_q(self, node) -> np.ndarray:
        if node in self.q:
            return self.q[node]
        a = self._arrays_of_base
        return self.base.nodes[node]["q"] if a is None else self.base.node_q[a.node_id[node]]

    def __contains__(self, node) -> bool:
        a = self._arrays_of_base
        return node in self.q or node in (self.base if a is None else a.node_id) or node in self.extra


def _edge_of(a: GraphArrays, j: int) -> tuple:
    """(next node, edge) of edge ``j`` of a library's arrays: a SegmentEdge of its segment, or a SwitchEdge."""
    r = int(a.seg[j])
    if r >= 0:
        return a.nodes[a.dst[j]], SegmentEdge(a.primitives[a.segments.prim[r]], a.segment_data[r])
    ratio = float(a.ratio[j])
    return a.nodes[a.dst[j]], SwitchEdge(None if np.isnan(ratio) else ratio)


def route_from_nodes(graph, nodes) -> tuple[RouteStep, ...] | None:
    """The RouteSteps of a node sequence of the switch graph; None if it makes two switches in a row (at
    one configuration the direct switch exists, with the product of the ratios)."""
    steps: list[RouteStep] = []
    ratio: float | None = 1.0
    switched = False
    for u, v in zip(nodes[:-1], nodes[1:]):
        e = graph.edges[u, v]["edge"]
        if isinstance(e, SwitchEdge):
            if switched:
                return None
            ratio, switched = e.ratio, True
        else:
            seg = e.segment
            steps.append(RouteStep(e.primitive, float(seg.s[0]), float(seg.s[-1]), ratio))
            ratio, switched = 1.0, False
    return tuple(steps)


class RouteSearch:
    """Search data of a library for one robot: time bounds, and the exact pass's phase planes (built on
    demand on the library's grid refined ``refine`` times, with ``discretization`` and ``margin``)."""

    def __init__(self, library, robot, refine: int = 1, discretization: str = "collocation"):
        self.library = library
        self.robot = robot
        self.refine = int(refine)
        self.discretization = discretization
        self.arrays: GraphArrays = library.arrays  # the graph's array form, which the label search runs on
        a = self.arrays
        is_seg = a.seg >= 0
        src = np.repeat(np.arange(len(a.nodes)), np.diff(a.indptr))[is_seg].tolist()
        self.bound = {  # per segment edge (u, v), its time bound
            (a.nodes[u], a.nodes[v]): b
            for u, v, b in zip(src, a.dst[is_seg].tolist(), a.segments.bound[a.seg[is_seg]].tolist())
        }
        self._planes: dict = {}
        self._own_planes: OrderedDict = OrderedDict()  # the last few query paths' planes (:meth:`plane`)
        self._own_lock = threading.Lock()
        self._node_q = None  # (nodes, dof) configurations, for the heuristic
        self.nodes = a.nodes
        self.node_id = a.node_id

    @property
    def graph(self):
        """The library's switch graph (NetworkX; made on first use: the search runs on :attr:`arrays`)."""
        return self.library.graph

    def warm(self) -> None:
        """Compile the search's kernels (planners/labels.py, planners/lazy.py) now, or load them from numba's
        on-disk cache, so that no query's budget pays for it: one expansion from a library node."""
        if self.nodes:
            try:
                self.search(self.nodes[0], self.nodes[-1], max_expansions=1)
            except SearchError:
                pass
            from .lazy import warm

            warm(self)  # the reopening of a lazy round, which that search does not reach

    def splits(self, pid) -> list[float]:
        return [float(p.s[0]) for p in self.library.segments[pid]]

    def plane(self, pid, margin: float = 0.0, path=None, splits=None, grid=None):
        """The phase plane of a primitive for the exact pass (library primitives cached; the query's own,
        given by ``path`` and ``splits``, built each time)."""
        key = (pid, margin)
        if path is None and key in self._planes:
            return self._planes[key]
        own = path is not None
        if own:  # a query's own path, asked again (a retarget's current piece: its braking point, then the route)
            own_key = (id(path), margin, id(grid), None if splits is None else tuple(splits))
            with self._own_lock:
                got = self._own_planes.get(own_key)
            if got is not None and got[0] is path and got[1] is grid:  # (the entry holds both: ids not reused)
                return got[2]
        path = self.library.primitives[pid] if path is None else path
        given = grid
        splits = self.splits(pid) if splits is None else splits
        if grid is None:
            grid = segment_grid(self.library.params["n_grid"] * self.refine, splits)
        plane = phase_plane(self.robot, path, grid=grid, margin=margin, discretization=self.discretization)
        if not own:
            self._planes[key] = plane
        else:
            with self._own_lock:
                self._own_planes[own_key] = (path, given, plane)
                while len(self._own_planes) > _OWN_PLANES:
                    self._own_planes.popitem(last=False)
        return plane

    def exact(
        self,
        route: tuple[RouteStep, ...],
        start_speed: float = 0.0,
        qg: QueryGraph | None = None,
        margin: float = 0.0,
        goal_speed=(0.0, 0.0),
        jerk: bool = False,
    ):
        """(duration, profiles) of the time-optimal motion along ``route`` from ṡ = ``start_speed``,
        arriving with ṡ in ``goal_speed``; None where the route cannot be traversed. ``jerk``: at-speed
        switches (a "continue" across a joint of a piecewise primitive too) are crossed no faster than
        pathgraph.plans.jerk.switch_speed_cap (the q̈ jump there fits in a command tick's jerk budget), and the
        route is timed inside sets eroded for the filter (:func:`_eroded`)."""
        planes = []
        for step in route:
            if qg is not None and step.primitive in qg.paths:
                path, splits = qg.paths[step.primitive]
                planes.append(self.plane(step.primitive, margin, path, splits, qg.grids.get(step.primitive)))
            else:
                planes.append(self.plane(step.primitive, margin))
        timed = self._timed(route, planes, start_speed, goal_speed, jerk)
        if timed is None or not jerk:
            return timed
        # jerk-limited: the filter averages ṡ over ±h in time, so time the route once more inside the sets
        # eroded by the distance covered in h (the averaged ṡ then stays under the sets' upper bounds)
        h = 0.75 * jerk_window(self.robot, route, planes, timed[1])
        sets = timed[2]
        caps = [[None, None] for _ in route]  # (head, tail) x caps where an at-speed switch joins two
        for k in range(1, len(route)):
            step = route[k]
            if step.ratio is None:
                continue
            ia = planes[k - 1].index(route[k - 1].s1)
            ib = planes[k].index(step.s0)
            v = min(float(sets[k].upper[ib]), float(sets[k - 1].upper[ia]) * step.ratio)  # ṡ_B at the switch
            caps[k][0], caps[k - 1][1] = (ib, v * v), (ia, (v / step.ratio) ** 2)
        eroded = [
            replace(pl, x_adm_hi=_eroded(pl.s, pl.x_adm_hi, ras.x_upper, h, *cap))
            for pl, ras, cap in zip(planes, sets, caps)
        ]
        again = self._timed(route, eroded, start_speed, goal_speed, jerk)
        return timed[:2] if again is None else again[:2]

    def _timed(self, route, planes, start_speed, goal_speed, jerk):
        """(duration, profiles, sets) of the time-optimal motion along ``route`` on ``planes``, or None."""
        sets = [None] * len(route)
        target = goal_speed
        for k in range(len(route) - 1, -1, -1):
            step = route[k]
            try:
                ras = planes[k].reach_avoid_set(target, s_target=step.s1)
            except InputError:  # the target lies outside the admissible speeds
                return None
            entry = None if ras.empty else ras.slice(step.s0)
            if entry is None:
                return None
            sets[k] = ras
            if k > 0:
                if step.ratio is None:
                    if entry[0] > 1e-12:
                        return None
                    target = (0.0, 0.0)
                else:
                    target = (entry[0] / step.ratio, entry[1] / step.ratio)
                    if jerk:  # (a "continue" may cross a joint of a piecewise primitive too)
                        cap = switch_speed_cap(
                            self.robot, planes[k - 1].path, route[k - 1].s1, planes[k].path, step.s0, step.ratio
                        )
                        if target[0] > cap:
                            return None
                        target = (target[0], min(target[1], cap))
        # the first step is entered from ṡ = start_speed across its switch (a moving start's switch onto a new
        # primitive: ṡ x its tangent ratio; a stop-only one cannot be taken at speed)
        ratio0 = route[0].ratio
        if ratio0 is None and start_speed > 1e-12:
            return None
        sd = 0.0 if ratio0 is None else float(start_speed) * ratio0
        lo, hi = sets[0].slice(route[0].s0)
        tol = 1e-9 * max(1.0, hi)
        if not lo - tol <= sd <= hi + tol:
            return None
        sd = min(max(sd, lo), hi)  # round-off of the recursions only
        profiles, total = [], 0.0
        for k, step in enumerate(route):
            if k > 0:
                sd = 0.0 if step.ratio is None else step.ratio * sd
                lo, hi = sets[k].slice(step.s0)
                sd = float(np.clip(sd, lo, hi))  # round-off only: the backward sets guarantee it
            prof = sets[k].time_optimal(sd, s_start=step.s0)
            profiles.append(prof)
            total += prof.duration
            sd = float(prof.sd[-1])
        return total, tuple(profiles), tuple(sets)

    def _heuristics(self, Q: np.ndarray, goal_q) -> np.ndarray:
        """Per row of Q (k, dof), a lower bound of the time to ``goal_q``: the slowest joint at its speed limit."""
        vmax = self.robot.velocity_limit
        if not np.all(np.isfinite(vmax)):
            return np.zeros(Q.shape[0])
        return np.max(np.abs(Q - goal_q) / vmax, axis=1, initial=0.0)

    def goal_bounds(self, qg: QueryGraph, goal_node, radius: float = np.inf) -> np.ndarray:
        """Per node of ``qg``'s arrays (the library's, then the query's own), a lower bound of the time to the
        goal: the shortest distance by segment time bounds through the library and the query's own edges (any
        number of hops: attachments, approach chains, bridges), the scene's blocked primitives left out (inf:
        no way; planners/lazy.py) — exact out to ``radius``, beyond it a bound above ``radius`` (all a search
        with that cutoff needs)."""
        from .lazy import to_goal

        back = to_goal(self, qg, goal_node)  # lazy_route's, with fewer primitives blocked then: still a bound
        back.run(radius=radius)
        return back.bounds()

    def _bound(self, u, v, seg) -> float:
        b = self.bound.get((u, v))
        return segment_time_bound(seg) if b is None else b

    def search(
        self,
        start_node,
        goal_node,
        start_speed: float = 0.0,
        max_segments: int | None = None,
        max_expansions: int = 100000,
        qg: QueryGraph | None = None,
        margin: float = 0.0,
        dominance: bool = True,
        start_interval=None,
        goal_speed=(0.0, 0.0),
        validate=None,
        deadline: float | None = None,
        jerk: bool = False,
        cutoff: float = np.inf,
    ) -> RoutePlan:
        """The fastest simple route from ``start_node`` (at ṡ = ``start_speed``) to ``goal_node``, arriving
        with ṡ in ``goal_speed`` (default at rest), of at most ``max_segments`` segments (default: any).

        Complete routes go back on the queue with their bound and are timed exactly only when they come
        out first (then again with the exact time: the first exactly-timed route out is the best).
        ``validate(primitive) -> bool`` (lazy collision checking) is asked on a complete route when it
        comes out; primitives it rejects are added to ``qg.blocked``. ``deadline`` (a ``time.perf_counter()``
        value): stop expanding when it has passed. ``jerk``: as for :meth:`exact`. ``cutoff``: only a route
        faster than it is wanted (an incumbent's duration): the search ends EXHAUSTED once every label left
        is bounded below by it.

        Without a route: a :class:`SearchError` (an InfeasibleError) whose ``status`` is EXHAUSTED (the
        graph holds none), EXPANSION_LIMIT or TIMEOUT."""
        qg = QueryGraph(self.library) if qg is None else qg
        for name, node in (("start", start_node), ("goal", goal_node)):
            if node not in qg:
                raise InputError(f"{name} node {node!r} is not in the library's graph")
        goal_q = qg.node_q(goal_node)
        qa = qg.arrays(self.arrays, self._bound)
        # per node at once, the library's and the query's own: the larger of the joint distance at the speed
        # limits and the Dijkstra bound through the library and the query's edges (the start's own bound
        # above the cutoff: the search ends at once)
        bound = self.goal_bounds(qg, goal_node, cutoff)  # labels beyond the cutoff are pruned either way
        if bound[qa.id_of(start_node)] >= cutoff:  # the start's label would be: no route is faster
            raise SearchError(f"no route from {start_node} to {goal_node} in the library", SearchStatus.EXHAUSTED, 0)
        if self._node_q is None:
            self._node_q = np.asarray(self.library.node_q).reshape(len(self.nodes), -1)
        own = np.array([qg.node_q(n) for n in qa.nodes], dtype=float).reshape(len(qa.nodes), goal_q.size)
        joint = np.concatenate([self._heuristics(self._node_q, goal_q), self._heuristics(own, goal_q)])
        h = np.maximum(np.asarray(bound, dtype=float), joint)
        blocked = self.blocked_flags(qa, qg)
        ws = labels.workspace()
        ws.reset(qa.n_nodes)
        x0 = float(start_speed) ** 2
        lo, hi = (x0, x0) if start_interval is None else start_interval
        ws.push(h[qa.id_of(start_node)], 0.0, qa.id_of(start_node), lo, hi, 1.0, 1.0, -1, -1, 0, 0, labels.OPEN, -1)
        goal = qa.id_of(goal_node)
        glo, ghi = goal_speed[0] ** 2, goal_speed[1] ** 2
        gb = (self.arrays.indptr, self.arrays.dst, self.arrays.seg, self.arrays.ratio)
        tb, tx = self.arrays.segments.columns(), qa.segments.columns()
        room = qa.max_degree + 1
        cap = np.iinfo(np.int64).max if max_segments is None else int(max_segments)
        timed_routes: dict = {}
        clock = time.perf_counter
        st = ws.st
        try:
            while True:
                if deadline is not None and clock() >= deadline:
                    raise SearchError(
                        f"no route from {start_node} to {goal_node} found before the deadline ({st[labels.EXPANDED]} "
                        "expansions)",
                        SearchStatus.TIMEOUT,
                        int(st[labels.EXPANDED]),
                    )
                status = labels.run(
                    gb, qa.csr, tb, tx, h, goal, glo, ghi, cap, bool(dominance), DOMINANCE_MARGIN, blocked,
                    ws.LF, ws.LI, ws.H, ws.head, ws.KF, ws.KN, st, int(max_expansions), room, labels.POPS,
                    float(cutoff),
                )  # fmt: skip
                if status == labels.FULL:
                    ws.grow()
                elif status == labels.COMPLETE:
                    lab = int(st[labels.OUT])
                    route = self._route(qa, ws.steps(lab))
                    if lab in timed_routes:
                        timed = timed_routes[lab]
                        return RoutePlan(route, timed[0], timed[1], int(st[labels.EXPANDED]), int(st[labels.PRUNED]))
                    if validate is not None:
                        bad = {step.primitive for step in route if not validate(step.primitive)}
                        if bad:
                            qg.blocked.update(bad)
                            self._block(qa, blocked, bad)
                            continue
                    timed = self.exact(route, start_speed, qg, margin, goal_speed, jerk)
                    if timed is not None:
                        LF, LI = ws.LF, ws.LI
                        copy = ws.push(
                            timed[0], timed[0], int(LI[lab, labels.NODE]), LF[lab, labels.LO], LF[lab, labels.HI], 1.0,
                            LF[lab, labels.STEP_RATIO], int(LI[lab, labels.PARENT]), int(LI[lab, labels.SEG]),
                            int(LI[lab, labels.DEPTH]), 0, labels.TIMED, int(LI[lab, labels.LAST]),
                        )  # fmt: skip
                        timed_routes[copy] = timed
                elif status != labels.AGAIN:
                    break
            expanded = int(st[labels.EXPANDED])
            if expanded >= max_expansions:
                raise SearchError(
                    f"no route from {start_node} to {goal_node} found within {max_expansions} expansions",
                    SearchStatus.EXPANSION_LIMIT,
                    expanded,
                )
            raise SearchError(
                f"no route from {start_node} to {goal_node} in the library", SearchStatus.EXHAUSTED, expanded
            )
        finally:
            ws.trim()  # a search that grew it past TRIM labels gives the memory back

    def blocked_flags(self, qa, qg: QueryGraph) -> np.ndarray:
        """Per primitive of ``qa`` (``qg``'s arrays), is it in ``qg.blocked`` — a copy for the caller to add
        to; the flags are kept on ``qg`` and only the primitives blocked since are looked up (the set only grows:
        a query's searches ask for them again and again, with a scene's hundreds blocked)."""
        kept = qg.__dict__.get("_blocked_flags")
        if kept is None or kept[0] is not qa:
            kept = qg.__dict__["_blocked_flags"] = (qa, np.zeros(qa.n_primitives, dtype=bool), set())
        _, flags, applied = kept
        new = qg.blocked - applied
        if new:
            self._block(qa, flags, new)
            applied |= new
        return flags.copy()

    def _block(self, qa, flags: np.ndarray, pids) -> None:
        """Set ``flags`` (per primitive of ``qa``) of the primitives ``pids`` (the library's by one lookup)."""
        lookup = self.__dict__.get("_prim_lookup")
        if lookup is None or lookup[0] is not qa.base:
            ids = np.fromiter(qa.base.prim_id.keys(), dtype=np.int64, count=len(qa.base.prim_id))
            table = np.full(int(ids.max(initial=-1)) + 2, -1, dtype=np.int64)  # the last entry: unknown ids
            table[ids] = np.fromiter(qa.base.prim_id.values(), dtype=np.int64, count=ids.size)
            lookup = self.__dict__["_prim_lookup"] = (qa.base, table)
        table = lookup[1]
        lib, own = [], []
        for p in pids:
            (lib if isinstance(p, (int, np.integer)) else own).append(p)
        ids = np.asarray(lib, dtype=np.int64)
        index = table[np.where((ids >= 0) & (ids < table.size - 1), ids, table.size - 1)]
        flags[index[index >= 0]] = True
        index = [qa.prim_index(p) for p in own]
        flags[[i for i in index if i is not None]] = True

    @staticmethod
    def _route(qa, steps) -> tuple[RouteStep, ...]:
        return tuple(RouteStep(*qa.segment(r), None if np.isnan(ratio) else ratio) for r, ratio in steps)


@njit(cache=True)
def _window_min(x_upper, lo, hi, out) -> None:
    """out[i] lowered to the smallest positive x_upper[lo[i]:hi[i]] (at least one point) where x_upper[i] > 0
    (a rest is approached braking, never in a V)."""
    for i in range(x_upper.size):
        if x_upper[i] <= 0.0:
            continue
        best = np.inf
        for j in range(lo[i], max(hi[i], lo[i] + 1)):
            if x_upper[j] > 0.0 and x_upper[j] < best:
                best = x_upper[j]
        if best < out[i]:
            out[i] = best


def _eroded(s: np.ndarray, x_hi: np.ndarray, x_upper: np.ndarray, h: float, head=None, tail=None) -> np.ndarray:
    """``x_hi`` lowered at each grid point to the smallest ``x_upper`` within ±ṡ h of it in s (ṡ² = x_upper,
    a bound of the speed there), and at least over its two neighbours: a profile touching the bound at a
    grid point (a switch, the maximum-velocity curve) is flat, not V-shaped, over the filter's window
    there. ``head``/``tail``: (grid index, x) of an at-speed switch at this path's start/end — the speed
    bound at the switch (from both sides) holds over the radius (and one stage) on this side. Points past
    ``x_upper``'s end keep ``x_hi``."""
    n = x_upper.size
    r = np.sqrt(np.maximum(x_upper, 0.0)) * h
    lo = np.minimum(np.searchsorted(s[:n], s[:n] - r, side="left"), np.maximum(np.arange(n) - 1, 0))
    hi = np.maximum(np.searchsorted(s[:n], s[:n] + r, side="right"), np.minimum(np.arange(n) + 2, n))
    out = x_hi.copy()
    _window_min(np.ascontiguousarray(x_upper, dtype=float), lo, hi, out)
    # an at-speed switch: the other side's speed bound holds on this side too, over the same radius
    for cap, inward in ((head, 1), (tail, -1)):
        if cap is None:
            continue
        i0, x = cap
        reach = np.sqrt(max(x, 0.0)) * h
        j = i0
        while 0 <= j < n:  # up to the first grid point past the radius (at least one stage)
            out[j] = min(out[j], x)
            if j != i0 and abs(s[j] - s[i0]) > reach:
                break
            j += inward
    return out
