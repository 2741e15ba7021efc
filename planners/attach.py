"""Attaching a query's start and goal to a library: new primitives to nearby library configurations.

A start configuration is joined to the ``k`` nearest configurations where library segments begin, by
cubic Hermite primitives that arrive tangent to the library's direction there (so the switch onto the
library can be made at speed, Theorem 1 (ii)) and by straight lines (which stop there unless aligned);
a goal is joined likewise from the nearest configurations where segments end. The direct primitive from start to
goal is a candidate too. The
new primitives get their segment data (reach-avoid sets, transfer maps) at query time, batched.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
import numpy as np
from numba import njit

from pathgraph.errors import InfeasibleError
from pathgraph.geometry.path import HermitePath
from pathgraph.library.graph import QueryPrimitive, SegmentEdge, SwitchEdge
from pathgraph.library.segment import grid_segment_data, segment_data
from pathgraph.library.switching import MIN_ALIGNMENT, tangent_ratio, tangent_ratios

from .query import CURRENT
from .search import QueryGraph

START, GOAL = ("start",), ("goal",)
_SAME = 1e-9
#: Retreats (m) of a goal's approach: goals inside a box, between shelf boards or among objects on a table
#: are left along the tool's approach axis (back along its z axis) or straight up before the library is
#: joined (a pre-grasp or lift pose, by IK seeded at the goal); the farthest free one of each direction.
APPROACH = (0.06, 0.12, 0.24)
APPROACH_DIRECTIONS = ("tool -z", "world +z")


class _Groups(Sequence):
    """Per distinct configuration, the list ``make(rows)`` of the segment rows ending there (made when read)."""

    def __init__(self, rows: np.ndarray, ptr: np.ndarray, make):
        self._rows, self._ptr, self._make, self._made = rows, ptr, make, {}

    def __len__(self) -> int:
        return int(self._ptr.size - 1)

    def __getitem__(self, i: int):
        got = self._made.get(i)
        if got is None:
            if not -len(self) <= i < len(self):
                raise IndexError(i)
            i %= len(self)
            got = self._made[i] = self._make(self._rows[self._ptr[i] : self._ptr[i + 1]])
        return got


def _group(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct rows of ``Q`` in order of first appearance, the rows grouped by them (in row order) and
    each group's slice of those (pointer array)."""
    Q = Q + 0.0  # -0.0 and 0.0 are one configuration
    uq, first, inv = np.unique(Q, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    g = rank[inv.reshape(-1)]
    rows = np.argsort(g, kind="stable")
    return uq[order], rows, np.searchsorted(g[rows], np.arange(order.size + 1))


@dataclass(frozen=True)
class NodeIndex:
    """The configurations where library segments begin (departures) and end (arrivals), the nodes and tangents
    there; the nearest ones to a configuration by :func:`_nearest` (a compiled scan: no tree to build)."""

    dep_q: np.ndarray
    dep_nodes: Sequence  # per distinct configuration: [(node, unit tangent there)]
    arr_q: np.ndarray
    arr_nodes: Sequence  # per distinct configuration: [(segment start node, node, unit tangent)]
    dep_dq: Sequence  # per distinct configuration: (m, dof) the tangents q'(s) of dep_nodes' (not unit)
    arr_dq: Sequence  # the same of arr_nodes'
    dep_ids: Sequence  # per distinct configuration: (m,) the library's node ids (its arrays') of dep_nodes'
    arr_ids: Sequence  # per distinct configuration: (m,) the node ids of arr_nodes' ends

    @classmethod
    def of(cls, library) -> "NodeIndex":
        """The index of a library's non-empty segments, from its segment endpoints (``library.endpoints``:
        rows in the order of primitive id, then s, which is the order of the graph's segment edges and of
        their table, ``library.arrays.segments``); each configuration's lists are made when first read."""
        ends, arrays = library.endpoints, library.arrays
        table = arrays.segments
        keep = np.flatnonzero(~np.asarray(table.empty, dtype=bool))
        # each segment row's edge in the graph's arrays: its first and last node ids
        j = np.flatnonzero(arrays.seg >= 0)
        src = np.repeat(np.arange(len(arrays.nodes), dtype=np.int64), np.diff(arrays.indptr))
        row_u, row_v = np.full(len(table.prim), -1, dtype=np.int64), np.full(len(table.prim), -1, dtype=np.int64)
        row_u[arrays.seg[j]], row_v[arrays.seg[j]] = src[j], arrays.dst[j]
        row_u, row_v = row_u[keep], row_v[keep]
        pid = np.asarray(library.arrays.primitives, dtype=np.int64)[table.prim][keep].tolist()
        s0, s1 = table.s0[keep].tolist(), table.s1[keep].tolist()
        T0, T1 = np.asarray(ends["dq0"])[keep], np.asarray(ends["dq1"])[keep]
        U0 = T0 / np.linalg.norm(T0, axis=1, keepdims=True) if T0.size else T0
        U1 = T1 / np.linalg.norm(T1, axis=1, keepdims=True) if T1.size else T1
        dq, d_rows, d_ptr = _group(np.round(np.asarray(ends["q0"])[keep], 12))
        aq, a_rows, a_ptr = _group(np.round(np.asarray(ends["q1"])[keep], 12))
        dn = _Groups(d_rows, d_ptr, lambda rs: [((pid[r], s0[r]), U0[r]) for r in rs.tolist()])
        an = _Groups(a_rows, a_ptr, lambda rs: [((pid[r], s0[r]), (pid[r], s1[r]), U1[r]) for r in rs.tolist()])
        d_dq = _Groups(d_rows, d_ptr, lambda rs: T0[rs])
        a_dq = _Groups(a_rows, a_ptr, lambda rs: T1[rs])
        d_ids = _Groups(d_rows, d_ptr, lambda rs: row_u[rs])
        a_ids = _Groups(a_rows, a_ptr, lambda rs: row_v[rs])
        return cls(dq, dn, aq, an, d_dq, a_dq, d_ids, a_ids)

    def leaving(self, i: int, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The switches onto the library's departures at configuration ``i`` from a path arriving there with
        tangent ``dq``, as (the library's node ids, ratios): at speed where the tangents agree (eq. 11),
        else stop-only (NaN) — for :meth:`QueryGraph.add_switches`."""
        ratio, ok = tangent_ratios(np.asarray(dq, float)[None], self.dep_dq[i])
        return self.dep_ids[i], np.where(ok, ratio, np.nan)

    def arriving(self, i: int, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The switches from the library's arrivals at configuration ``i`` onto a path leaving there with
        tangent ``dq``, as (the library's node ids, ratios; NaN stop-only)."""
        ratio, ok = tangent_ratios(self.arr_dq[i], np.asarray(dq, float)[None])
        return self.arr_ids[i], np.where(ok, ratio, np.nan)


def approach_configurations(
    robot, goal: np.ndarray, checker, resolution: float = 0.02, deadline: float | None = None
) -> list[np.ndarray]:
    """Per direction of ``APPROACH_DIRECTIONS``, the configuration that holds the tool farthest back
    from its pose at ``goal`` (``APPROACH`` distances, nearest first, stopping at the first that fails)
    and is joined to the goal by a collision-free straight line; IK seeded at the goal. Once ``deadline``
    (a ``time.perf_counter()`` value) has passed, no further IK is tried."""
    import pinocchio as pin

    from pathgraph.errors import InfeasibleError
    from pathgraph.geometry.ik import Pose, frame_pose, solve_ik

    pose = frame_pose(robot, goal).to_se3()
    out = []
    for direction in APPROACH_DIRECTIONS:
        axis = -pose.rotation[:, 2] if direction == "tool -z" else np.array([0.0, 0.0, 1.0])
        best, seed = None, goal
        for d in APPROACH:
            if deadline is not None and time.perf_counter() >= deadline:
                break
            target = pin.SE3(pose.rotation, pose.translation + d * axis)
            try:
                q = solve_ik(
                    robot, Pose.from_se3(target, robot.ee_frame), seeds=seed, n_seeds=1, checker=checker, max_iter=60
                )
            except InfeasibleError:
                break
            line = HermitePath(q, goal, goal - q, goal - q)
            if np.max(np.abs(q - goal)) > 1.0 or not checker.path_valid(line, resolution):
                break
            best, seed = q, q
        if best is not None and not any(np.max(np.abs(best - o)) <= 1e-6 for o in out):
            out.append(best)
    return out


def _retreat_links(index: NodeIndex, p: np.ndarray, along: np.ndarray, k: int, arrive: bool) -> list:
    """[(i, curve)] joining a retreat ``p`` and each of the ``k`` library configurations c nearest it where
    segments end (``arrive``: c -> p, an approach's way there) or begin (else p -> c, a departure's way on):
    cubic Hermites tangent to the library at c where aligned (else along the chord) and along ``along`` at p,
    both tangents the chord's length (the switch at p is at speed)."""
    qs, nodes = (index.arr_q, index.arr_nodes) if arrive else (index.dep_q, index.dep_nodes)
    n_along = float(np.linalg.norm(along))
    out = []
    for i in _nearest(qs, p, k):
        c = qs[i]
        chord = p - c if arrive else c - p
        L = float(np.linalg.norm(chord))
        if L <= _SAME:
            continue
        t = nodes[i][0][2] if arrive else nodes[i][0][1]  # the library's tangent at c
        cos = float(t @ chord) / L
        at_c = np.sign(cos) * L * t if abs(cos) >= MIN_ALIGNMENT else chord
        at_p = L * along / n_along
        out.append((i, HermitePath(c, p, at_c, at_p) if arrive else HermitePath(p, c, at_p, at_c)))
    return out


def _nearest(Q: np.ndarray, q: np.ndarray, k: int) -> list[int]:
    """The rows of ``Q`` nearest ``q`` (Euclidean), at most ``k``, nearest first (ties: the lower row)."""
    out = np.empty(max(0, min(int(k), Q.shape[0])), dtype=np.int64)
    Q = np.ascontiguousarray(Q, dtype=float)
    Q = Q if Q.flags.writeable else Q.copy()  # one signature (numba types read-only arrays apart)
    _k_nearest(Q, np.array(q, dtype=float), out)
    return out.tolist()


@njit(cache=True)
def _k_nearest(Q, q, out) -> None:  # pragma: no cover - compiled
    """``out`` (k,) := the k rows of Q nearest q, nearest first (ties: the lower row): one pass, a sorted
    insertion into the k kept (k is a handful; a library's few thousand configurations scan in microseconds)."""
    k = out.size
    best = np.full(k, np.inf)
    for i in range(Q.shape[0]):
        d = 0.0
        for j in range(q.size):
            e = Q[i, j] - q[j]
            d += e * e
        if k == 0 or d >= best[k - 1]:
            continue
        m = k - 1
        while m > 0 and best[m - 1] > d:
            best[m], out[m] = best[m - 1], out[m - 1]
            m -= 1
        best[m], out[m] = d, i


def attach(
    qg: QueryGraph,
    library,
    robot,
    index: NodeIndex,
    start: np.ndarray,
    goal: np.ndarray,
    k: int = 6,
    start_dq: np.ndarray | None = None,
    direct: bool = True,
    checker=None,
    resolution: float = 0.02,
    goal_side: bool = True,
    tag: str = "",
    check: bool = True,
    deadline: float | None = None,
    at_speed: float = 0.0,
    start_side: bool = True,
) -> dict:
    """Add the start and goal primitives (and the direct one) to ``qg``; START and GOAL are its nodes.

    ``start_dq``: q'(s) of the path the robot is moving along when it reaches ``start`` (the new primitives
    leave along it and START switches onto them at speed); None for a start at rest.
    ``checker``: the goal's approach retreats are found with it; with ``check`` (eager attachment) the
    candidates are also checked for collision (at ``resolution``) before their sets are computed and only
    collision-free ones are added — ``check=False`` (lazy attachment) adds them all, for the search to
    check the ones its routes use (the ways in of approaches, checked here, are collision-free either
    way). ``goal_side=False`` attaches the start only; ``tag`` prefixes
    the start side's names. ``deadline`` (a ``time.perf_counter()`` value): once it has passed, nothing
    more is made (the approaches, the checks and the sets are skipped) and nothing is added. ``at_speed``: the
    robot's ṡ (> 0) along the path of ``start_dq`` as it passes ``start``: a start primitive it can only enter at
    rest (a stop-only switch, eq. 11) or whose set does not hold the entry speed (eqs. 12-13: ratio x ṡ in
    W(R_any, 0)) is never part of a route, and is left out. ``start_side=False`` attaches the goal only. Returns
    {QueryPrimitive: "start" | "goal" | "direct" | ...} of those added."""

    def late() -> bool:
        return deadline is not None and time.perf_counter() >= deadline

    qg.q[START], qg.q[GOAL] = start, goal
    start_tangent = None if start_dq is None else start_dq / np.linalg.norm(start_dq)
    cand = []  # (QueryPrimitive, path, kind, configuration index)
    near = _nearest(index.dep_q, start, k) if start_side else []
    if start_tangent is None and near and np.linalg.norm(index.dep_q[near[0]] - start) <= _SAME:
        near = near[:1]  # at rest on a library configuration: its own primitives leave from it
    for i in near:
        c = index.dep_q[i]
        chord = c - start
        L = float(np.linalg.norm(chord))
        if L <= _SAME:
            if start_tangent is None:  # the start is a library configuration: on at rest
                ids = index.dep_ids[i]
                qg.add_switches(START, ids, np.full(ids.size, np.nan))
            continue
        t = index.dep_nodes[i][0][1]
        cos = float(t @ chord) / L
        dq0 = chord if start_tangent is None else L * start_tangent
        forward = start_tangent is None or float(start_tangent @ chord) >= MIN_ALIGNMENT * L
        if abs(cos) >= MIN_ALIGNMENT and forward:  # tangent to the library there: at-speed switches
            curve = HermitePath(start, c, dq0, np.sign(cos) * L * t)
            cand.append((QueryPrimitive("start", i, tag=tag), curve, "start", i))
        # straight there (it stops at its ends, unless aligned)
        if at_speed <= 0.0 or tangent_ratio(start_dq, chord) is not None:
            cand.append((QueryPrimitive("start-line", i, tag=tag), HermitePath(start, c, chord, chord), "start", i))
    near = _nearest(index.arr_q, goal, k) if goal_side else []
    if near and np.linalg.norm(index.arr_q[near[0]] - goal) <= _SAME:
        near = near[:1]  # a library configuration: its own primitives arrive there
    for i in near:
        c = index.arr_q[i]
        chord = goal - c
        L = float(np.linalg.norm(chord))
        if L <= _SAME:  # the goal is a library configuration
            for u, v, _ in index.arr_nodes[i]:  # the library segment u -> v, then on to the goal
                seg = next(seg for seg in library.segments[u[0]] if float(seg.s[0]) == u[1])
                qg.add_edge(u, GOAL, SegmentEdge(u[0], seg))
            continue
        t = index.arr_nodes[i][0][2]
        cos = float(t @ chord) / L
        if abs(cos) >= MIN_ALIGNMENT:
            cand.append((QueryPrimitive("goal", i), HermitePath(c, goal, np.sign(cos) * L * t, chord), "goal", i))
        cand.append((QueryPrimitive("goal-line", i), HermitePath(c, goal, chord, chord), "goal", i))
    # approaches: library -> retreat (arriving along the way in) -> goal, at speed at the retreat;
    # the way in ("approach-in", its line already checked) is candidate r, the ways there name it
    way_in: dict = {}  # approach name -> the name of its way in
    if late():
        return {}
    if goal_side and checker is not None and hasattr(robot, "ee_frame"):
        for r, p in enumerate(approach_configurations(robot, goal, checker, resolution, deadline)):
            into = goal - p
            inn = QueryPrimitive("approach-in", retreat=r)
            cand.append((inn, HermitePath(p, goal, into, into), "approach-in", r))
            for i, curve in _retreat_links(index, p, into, k, arrive=True):
                name = QueryPrimitive("approach", i, retreat=r)
                cand.append((name, curve, "approach", i))
                way_in[name] = inn
    L = float(np.linalg.norm(goal - start))
    if direct and start_side and L > _SAME:
        chord = goal - start
        if at_speed <= 0.0 or tangent_ratio(start_dq, chord) is not None:
            cand.append((QueryPrimitive("direct", tag=tag), HermitePath(start, goal, chord, chord), "direct", -1))
        if start_tangent is not None and float(start_tangent @ chord) >= MIN_ALIGNMENT * L:
            curve = HermitePath(start, goal, L * start_tangent, chord)
            cand.append((QueryPrimitive("direct-curve", tag=tag), curve, "direct", -1))
    if late():
        return {}
    if checker is not None and check:  # one batch (the ways in of approaches are checked already)
        ask = [c for c in cand if c[2] != "approach-in"]
        free = {id(c) for c, ok in zip(ask, checker.paths_valid([c[1] for c in ask], resolution)) if ok}
        cand = [c for c in cand if c[2] == "approach-in" or id(c) in free]
    if not any(c[2] == "approach" for c in cand):  # the way in is only worth it with a way there
        cand = [c for c in cand if c[2] != "approach-in"]
    # the start or goal on a library configuration counts as attached (its switches were added above)
    on_library = {}
    if qg.leaves(START):
        on_library[QueryPrimitive("start-on-library", tag=tag)] = "start"
    if goal_side and any(v == GOAL for edges in qg.extra.values() for v, _ in edges):
        on_library[QueryPrimitive("goal-on-library")] = "goal"
    if not cand:
        return on_library
    if late():
        return {}
    segs = segment_data(
        robot, [p for _, p, _, _ in cand], n_grid=library.params["n_grid"], n_starts=library.params["n_starts"]
    )
    paths = {name: path for name, path, _, _ in cand}
    kept = []
    for (name, path, kind, i), seg in zip(cand, segs):
        begin = START
        if start_dq is not None and kind in ("start", "direct"):  # moving: switch onto it at speed
            r = tangent_ratio(start_dq, path(0.0, 1))
            x = None if r is None else (r * at_speed) ** 2  # ṡ² on it, entered at speed (eq. 12)
            if at_speed > 0.0 and (x is None or seg.transfer(x, x) is None):
                continue  # never entered at this speed
            begin = (name, 0.0)
            qg.q[begin] = start
            qg.add_edge(START, begin, SwitchEdge(r))
        kept.append((name, kind))
        qg.paths[name] = (path, [0.0, 1.0])
        if kind == "start":
            end = (name, 1.0)
            qg.q[end] = path(1.0)
            qg.add_edge(begin, end, SegmentEdge(name, seg))
            qg.add_switches(end, *index.leaving(i, path(1.0, 1)))
        elif kind == "approach-in":  # retreat -> goal
            first = (name, 0.0)
            qg.q[first] = path(0.0)
            qg.add_edge(first, GOAL, SegmentEdge(name, seg))
        elif kind == "approach":  # library -> retreat, then on at speed
            first, end = (name, 0.0), (name, 1.0)
            qg.q[first], qg.q[end] = path(0.0), path(1.0)
            qg.add_edge(first, end, SegmentEdge(name, seg))
            ids, ratios = index.arriving(i, path(0.0, 1))
            qg.add_switches(ids, first, ratios)
            inn = way_in[name]
            r = tangent_ratio(path(1.0, 1), paths[inn](0.0, 1))
            qg.add_edge(end, (inn, 0.0), SwitchEdge(r))
        elif kind == "goal":
            first = (name, 0.0)
            qg.q[first] = path(0.0)
            qg.add_edge(first, GOAL, SegmentEdge(name, seg))
            ids, ratios = index.arriving(i, path(0.0, 1))
            qg.add_switches(ids, first, ratios)
        else:
            qg.add_edge(begin, GOAL, SegmentEdge(name, seg))
    return {**on_library, **dict(kept)}


def attach_moving(qg: QueryGraph, library, robot, index: NodeIndex, query, k: int, resolution: float) -> dict:
    """Retarget at speed (``query.moving``: the rest of the current piece, ṡ on it, its grid): the start and goal
    attached for a robot that passes ``query.start`` moving.

    The rest of the current piece is the query's segment START -> its end, attached there at the speed it
    ends with (and onto the library's switches where its end is a library configuration) — unless it ends at
    rest (``query.current_stops``: a stop, and stop-then-go stops as early as it can). The robot may also
    leave the piece right away along its direction, onto the primitives it can enter at its speed
    (``attach(at_speed=...)``): to the goal directly or to the library. Where neither way leaves START, nothing
    more is attached. Returns {QueryPrimitive: kind} of those added, as :func:`attach`."""
    current, sd0, grid = query.moving
    checker = query.checker
    # what every attachment here is made with
    common = dict(checker=checker, resolution=resolution, check=not query.options.lazy_attach, deadline=query.deadline)
    if not checker.path_valid(current, resolution):
        raise InfeasibleError("the rest of the current piece collides with the new scene: stop first")
    qg.grids[CURRENT] = grid
    qg.paths[CURRENT] = (current, [0.0, 1.0])
    qg.q[START] = query.start
    added: dict = {}
    end, qe = (CURRENT, 1.0), current(1.0)
    if not query.current_stops:  # on along the current piece, at speed onto what follows its end
        seg = grid_segment_data(robot, current, grid, n_starts=library.params["n_starts"])
        qg.q[end] = qe
        qg.add_edge(START, end, SegmentEdge(CURRENT, seg))
        sub = QueryGraph(library)  # attached from the end of the current piece
        added = attach(sub, library, robot, index, qe, query.goal, k, start_dq=current(1.0, 1), **common)
        for u, edges in sub.extra.items():
            for v, e in edges:
                qg.add_edge(end if u == START else u, v, e)
        qg.switches.extend((end if own == START else own, ids, r, out) for own, ids, r, out in sub.switches)
        qg.q.update({n: x for n, x in sub.q.items() if n != START})
        qg.paths.update(sub.paths)
    # or off the current piece right away, along its direction (at speed)
    now = attach(qg, library, robot, index, query.start, query.goal, k, start_dq=current(0.0, 1), goal_side=False,
                 tag="now-", at_speed=sd0, **common)  # fmt: skip
    added.update(now)
    if query.current_stops and qg.leaves(START):  # the goal side, where the piece's end did not attach it
        added.update(attach(qg, library, robot, index, query.start, query.goal, k, start_side=False, **common))
    if not query.current_stops:  # switches from the end of the piece onto the library at that configuration
        for i in _nearest(index.dep_q, qe, 1):  # (none in a library without segments)
            if np.max(np.abs(index.dep_q[i] - qe)) <= 1e-9:
                qg.add_switches(end, *index.leaving(i, current(1.0, 1)))
    return added


def departures(
    qg: QueryGraph,
    library,
    robot,
    index: NodeIndex,
    start: np.ndarray,
    checker,
    k: int = 6,
    resolution: float = 0.02,
    deadline: float | None = None,
) -> dict:
    """The start's way out, as a goal's approach is its way in: start -> retreat (a line, "depart-out": the
    retreats of :func:`approach_configurations`, checked there) -> each of the ``k`` library configurations
    nearest the retreat where segments begin ("depart": at speed at the retreat, tangent to the library
    where aligned), the collision-free ones only, with their sets. For a start at rest inside a box or
    between shelf boards (where a retargeted plan stopped, a pick's next motion), whose straight candidates
    all collide: tried before a bridge (RRTConnect). Returns {QueryPrimitive: "depart-out" | "depart"}."""
    if checker is None or not hasattr(robot, "ee_frame"):
        return {}
    cand = []  # (name, path, kind, library configuration index or -1, the way out's name)
    for r, p in enumerate(approach_configurations(robot, start, checker, resolution, deadline)):
        out = p - start
        way = QueryPrimitive("depart-out", retreat=r)
        ways = [
            (QueryPrimitive("depart", i, retreat=r), curve, "depart", i, way)
            for i, curve in _retreat_links(index, p, out, k, arrive=False)
        ]
        ways = [w for w, ok in zip(ways, checker.paths_valid([w[1] for w in ways], resolution)) if ok]
        if ways:
            cand += [(way, HermitePath(start, p, out, out), "depart-out", -1, way), *ways]
    if not cand or (deadline is not None and time.perf_counter() >= deadline):
        return {}
    segs = segment_data(
        robot, [c[1] for c in cand], n_grid=library.params["n_grid"], n_starts=library.params["n_starts"]
    )
    paths = {c[0]: c[1] for c in cand}
    for (name, path, kind, i, way), seg in zip(cand, segs):
        qg.paths[name] = (path, [0.0, 1.0])
        end = (name, 1.0)
        qg.q[end] = path(1.0)
        if kind == "depart-out":  # start -> retreat
            qg.add_edge(START, end, SegmentEdge(name, seg))
            continue
        first = (name, 0.0)  # retreat -> library, on from the way out at speed
        qg.q[first] = path(0.0)
        qg.add_edge((way, 1.0), first, SwitchEdge(tangent_ratio(paths[way](1.0, 1), path(0.0, 1))))
        qg.add_edge(first, end, SegmentEdge(name, seg))
        qg.add_switches(end, *index.leaving(i, path(1.0, 1)))
    return {c[0]: c[2] for c in cand}


def bridge(
    qg: QueryGraph,
    library,
    robot,
    index: NodeIndex,
    checker,
    q: np.ndarray,
    side: str,
    k: int = 3,
    time_limit: float = 0.1,
    resolution: float = 0.02,
    allowed: set | None = None,
    failed: set | None = None,
) -> dict:
    """Attach ``q`` (side "start" or "goal") where no short primitive reaches the library without
    collision: RRTConnect from ``q`` to each of the ``k`` nearest library configurations, smoothed inside
    the checked region (a C² spline), as a new primitive with its sets (stop-only at the library end
    unless the tangents agree). ``failed``: the query's (side, library configuration) attempts that found
    no bridge, added to here; those among the ``k`` are not tried again (RRTConnect is seeded: the same
    attempt fails the same way).
    Returns {QueryPrimitive: side} of those added."""
    from pathgraph.errors import InputError
    from pathgraph.phase.sets import make_grid

    from .rrt import rrt_connect, smooth_path

    qs = index.dep_q if side == "start" else index.arr_q
    near = _nearest(qs, q, k if allowed is None else 20 * k)
    if allowed is not None:  # only towards library configurations the other side reaches
        nodes = index.dep_nodes if side == "start" else index.arr_nodes
        near = [i for i in near if any(e[-2] in allowed for e in nodes[i])]
    failed = set() if failed is None else failed
    near = [i for i in near if checker.is_valid(qs[i])][:k]  # a library configuration free in the scene
    near = [i for i in near if (side, i) not in failed]
    added = {}
    for i in near:
        c = qs[i]
        a, b = (q, c) if side == "start" else (c, q)
        try:
            w = rrt_connect(
                robot, checker, a, b, time_limit=time_limit, resolution=resolution, simplify_time=min(0.05, time_limit)
            )
            path, smooth = smooth_path(w, checker, resolution)
        except (InfeasibleError, InputError):
            failed.add((side, i))
            continue
        if not smooth:
            failed.add((side, i))
            continue
        n = library.params["n_grid"] * max(1, min(len(w) - 1, 8))
        seg = grid_segment_data(robot, path, make_grid(n), n_starts=library.params["n_starts"])
        name = QueryPrimitive(f"{side}-bridge", i)
        qg.paths[name] = (path, [0.0, 1.0])
        qg.grids[name] = make_grid(n)
        if side == "start":
            end = (name, 1.0)
            qg.q[end] = c
            qg.add_edge(START, end, SegmentEdge(name, seg))
            qg.add_switches(end, *index.leaving(i, path(1.0, 1)))
        else:
            first = (name, 0.0)
            qg.q[first] = c
            qg.add_edge(first, GOAL, SegmentEdge(name, seg))
            ids, ratios = index.arriving(i, path(0.0, 1))
            qg.add_switches(ids, first, ratios)
        added[name] = side
        break
    return added
