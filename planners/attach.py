"""Attaching a query's start and goal to a library: new primitives to nearby library configurations.

A start configuration is joined to the ``k`` nearest configurations where library segments begin, by
cubic Hermite primitives that arrive tangent to the library's direction there (so the switch onto the
library can be made at speed, Theorem 1 (ii)) and by straight lines (which stop there unless aligned);
a goal is joined likewise from the nearest configurations where segments end. The direct primitive from start to goal is a candidate too. The
new primitives get their segment data (reach-avoid sets, transfer maps) at query time, batched.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pathgraph.path import HermitePath
from pathgraph.segment import segment_data
from pathgraph.switching import tangent_ratio

from .roadmap import MIN_ALIGNMENT
from .search import QueryGraph

START, GOAL = ("start",), ("goal",)
_SAME = 1e-9


@dataclass(frozen=True)
class NodeIndex:
    """k-d trees over the configurations where library segments begin (departures) and end (arrivals)."""

    dep_q: np.ndarray
    dep_nodes: list            # per distinct configuration: [(node, unit tangent there)]
    arr_q: np.ndarray
    arr_nodes: list            # per distinct configuration: [(segment start node, node, unit tangent)]
    dep_tree: cKDTree
    arr_tree: cKDTree

    @classmethod
    def of(cls, library) -> "NodeIndex":
        g = library.graph
        dep: dict = {}
        arr: dict = {}
        for u, v, d in g.edges(data=True):
            if d["kind"] != "segment" or d["segment"].empty:
                continue
            path = library.primitives[d["primitive"]]
            qu, qv = g.nodes[u]["q"], g.nodes[v]["q"]
            tu, tv = path(u[1], 1), path(v[1], 1)
            dep.setdefault(tuple(np.round(qu, 12)), []).append((u, tu / np.linalg.norm(tu)))
            arr.setdefault(tuple(np.round(qv, 12)), []).append((u, v, tv / np.linalg.norm(tv)))
        dq, dn = np.array(list(dep)), list(dep.values())
        aq, an = np.array(list(arr)), list(arr.values())
        return cls(dq, dn, aq, an, cKDTree(dq), cKDTree(aq))


def _nearest(tree: cKDTree, q: np.ndarray, k: int) -> list[int]:
    k = min(k, tree.n)
    _, idx = tree.query(q, k)
    return [int(i) for i in np.atleast_1d(idx)]


def attach(qg: QueryGraph, library, robot, index: NodeIndex, start: np.ndarray, goal: np.ndarray, k: int = 6,
           start_dq: np.ndarray | None = None, direct: bool = True, checker=None, resolution: float = 0.02,
           goal_side: bool = True, tag: str = "") -> dict:
    """Add the start and goal primitives (and the direct one) to ``qg``; START and GOAL are its nodes.

    ``start_dq``: q'(s) of the path the robot is moving along when it reaches ``start`` (the new primitives
    leave along it and START switches onto them at speed); None for a start at rest.
    ``checker``: candidates are checked for collision (at ``resolution``) before their sets are computed,
    and only collision-free ones are added. ``goal_side=False`` attaches the start only; ``tag`` prefixes
    the start side's names. Returns {name: "start" | "goal" | "direct"} of those added."""
    qg.q[START], qg.q[GOAL] = start, goal
    start_tangent = None if start_dq is None else start_dq / np.linalg.norm(start_dq)
    cand = []                          # (name, path, kind, configuration index)
    for i in _nearest(index.dep_tree, start, k):
        c = index.dep_q[i]
        chord = c - start
        L = float(np.linalg.norm(chord))
        if L <= _SAME:
            for node, _ in index.dep_nodes[i]:       # the start is a library configuration
                if start_tangent is None:
                    qg.add_edge(START, node, kind="switch", ratio=None, at_speed=False)
            continue
        t = index.dep_nodes[i][0][1]
        cos = float(t @ chord) / L
        dq0 = chord if start_tangent is None else L * start_tangent
        forward = start_tangent is None or float(start_tangent @ chord) >= MIN_ALIGNMENT * L
        if abs(cos) >= MIN_ALIGNMENT and forward:     # tangent to the library there: at-speed switches
            cand.append((f"{tag}start-{i}", HermitePath(start, c, dq0, np.sign(cos) * L * t), "start", i))
        # straight there (it stops at its ends, unless aligned)
        cand.append((f"{tag}start-line-{i}", HermitePath(start, c, chord, chord), "start", i))
    for i in (_nearest(index.arr_tree, goal, k) if goal_side else ()):
        c = index.arr_q[i]
        chord = goal - c
        L = float(np.linalg.norm(chord))
        if L <= _SAME:                                # the goal is a library configuration
            for u, v, _ in index.arr_nodes[i]:
                d = library.graph.edges[u, v]
                qg.add_edge(u, GOAL, **d)
            continue
        t = index.arr_nodes[i][0][2]
        cos = float(t @ chord) / L
        if abs(cos) >= MIN_ALIGNMENT:
            cand.append((f"goal-{i}", HermitePath(c, goal, np.sign(cos) * L * t, chord), "goal", i))
        cand.append((f"goal-line-{i}", HermitePath(c, goal, chord, chord), "goal", i))
    L = float(np.linalg.norm(goal - start))
    if direct and L > _SAME:
        chord = goal - start
        cand.append((f"{tag}direct", HermitePath(start, goal, chord, chord), "direct", -1))
        if start_tangent is not None and float(start_tangent @ chord) >= MIN_ALIGNMENT * L:
            cand.append((f"{tag}direct-curve", HermitePath(start, goal, L * start_tangent, chord), "direct", -1))
    if checker is not None:
        cand = [c for c in cand if checker.path_valid(c[1], resolution)]
    if not cand:
        return {}
    segs = segment_data(robot, [p for _, p, _, _ in cand], n_grid=library.params["n_grid"],
                        n_starts=library.params["n_starts"])
    for (name, path, kind, i), seg in zip(cand, segs):
        qg.paths[name] = (path, [0.0, 1.0])
        begin = START
        if start_dq is not None and kind in ("start", "direct"):      # moving: switch onto it at speed
            begin = (name, 0.0)
            qg.q[begin] = start
            r = tangent_ratio(start_dq, path(0.0, 1))
            qg.add_edge(START, begin, kind="switch", ratio=r, at_speed=r is not None)
        if kind == "start":
            end = (name, 1.0)
            qg.q[end] = path(1.0)
            qg.add_edge(begin, end, kind="segment", primitive=name, segment=seg)
            for node, t in index.dep_nodes[i]:
                r = tangent_ratio(path(1.0, 1), library.primitives[node[0]](node[1], 1))
                qg.add_edge(end, node, kind="switch", ratio=r, at_speed=r is not None)
        elif kind == "goal":
            first = (name, 0.0)
            qg.q[first] = path(0.0)
            qg.add_edge(first, GOAL, kind="segment", primitive=name, segment=seg)
            for u, v, t in index.arr_nodes[i]:
                r = tangent_ratio(library.primitives[v[0]](v[1], 1), path(0.0, 1))
                qg.add_edge(v, first, kind="switch", ratio=r, at_speed=r is not None)
        else:
            qg.add_edge(begin, GOAL, kind="segment", primitive=name, segment=seg)
    return {name: kind for name, _, kind, _ in cand}


def bridge(qg: QueryGraph, library, robot, index: NodeIndex, checker, q: np.ndarray, side: str, k: int = 3,
           time_limit: float = 0.1, resolution: float = 0.02) -> dict:
    """Attach ``q`` (side "start" or "goal") where no short primitive reaches the library without
    collision: RRTConnect from ``q`` to each of the ``k`` nearest library configurations, smoothed inside
    the checked region (a C² spline), as a new primitive with its sets (stop-only at the library end
    unless the tangents agree). Returns {name: side} of those added."""
    from pathgraph.errors import InfeasibleError, InputError
    from pathgraph.segment import grid_segment_data
    from pathgraph.sets import make_grid

    from .rrt import rrt_connect, smooth_path
    tree, qs = (index.dep_tree, index.dep_q) if side == "start" else (index.arr_tree, index.arr_q)
    added = {}
    for i in _nearest(tree, q, k):
        c = qs[i]
        a, b = (q, c) if side == "start" else (c, q)
        try:
            w = rrt_connect(robot, checker, a, b, time_limit=time_limit, resolution=resolution,
                            simplify_time=min(0.05, time_limit))
            path, smooth = smooth_path(w, checker, resolution)
        except (InfeasibleError, InputError):
            continue
        if not smooth:
            continue
        n = library.params["n_grid"] * max(1, min(len(w) - 1, 8))
        seg = grid_segment_data(robot, path, make_grid(n), n_starts=library.params["n_starts"])
        name = f"{side}-bridge-{i}"
        qg.paths[name] = (path, [0.0, 1.0])
        qg.grids[name] = make_grid(n)
        if side == "start":
            end = (name, 1.0)
            qg.q[end] = c
            qg.add_edge(START, end, kind="segment", primitive=name, segment=seg)
            for node, _ in index.dep_nodes[i]:
                r = tangent_ratio(path(1.0, 1), library.primitives[node[0]](node[1], 1))
                qg.add_edge(end, node, kind="switch", ratio=r, at_speed=r is not None)
        else:
            first = (name, 0.0)
            qg.q[first] = c
            qg.add_edge(first, GOAL, kind="segment", primitive=name, segment=seg)
            for u, v, _ in index.arr_nodes[i]:
                r = tangent_ratio(library.primitives[v[0]](v[1], 1), path(0.0, 1))
                qg.add_edge(v, first, kind="switch", ratio=r, at_speed=r is not None)
        added[name] = side
        break
    return added
