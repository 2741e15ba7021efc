"""Route search over a library's switch graph by interval propagation, and the exact pass on a route.

A label is (node, interval of ṡ² reachable there, a lower bound of the time so far). Along a segment the
interval is clipped to the states from which the segment can be finished (W(R_any, s0)) and mapped by the
segment's monotone transfer map; an at-speed switch scales it by ratio² (ṡ_b = ratio ṡ_a, eqs. 12-13), a
stop-only switch keeps only rest. The goal is reached at rest through the last segment's R_rest.

Time bounds are admissible (each segment at its fastest admissible speed; to the goal, the joint distance
at the joint speed limits), so the search is a best-first branch and bound over simple routes (no primitive
twice): every complete route is timed exactly (backward sets through the route, then the time-optimal
forward profile) and the search stops when no open label's bound beats the best exact time found. It is
exact on the routes it considers; dominance pruning for large libraries is issue 5's remaining work.
"""
from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass

import numpy as np

from pathgraph.errors import InfeasibleError, InputError
from pathgraph.segment import segment_grid
from pathgraph.sets import phase_plane


@dataclass(frozen=True)
class RouteStep:
    """Primitive ``primitive`` from s0 to s1, entered with ṡ = ``ratio`` x the previous step's final ṡ
    (None: stop-only; 1.0 for the first step and for continuing along the same primitive)."""

    primitive: int
    s0: float
    s1: float
    ratio: float | None


@dataclass(frozen=True)
class RoutePlan:
    route: tuple[RouteStep, ...]
    duration: float
    profiles: tuple            # pathgraph.Profile per step (time-optimal inside the route's sets)
    expanded: int              # labels expanded by the search


def segment_time_bound(seg) -> float:
    """A lower bound of the time to traverse a segment: the sum over stages of Δs / the fastest ṡ in R_any."""
    hi = np.sqrt(np.maximum(seg.x_any_hi, 0.0))
    v = np.maximum(hi[:-1], hi[1:])
    with np.errstate(divide="ignore"):
        return float(np.sum(np.where(v > 0, np.diff(seg.s) / np.where(v > 0, v, 1.0), np.inf)))


def route_from_nodes(graph, nodes) -> tuple[RouteStep, ...] | None:
    """The RouteSteps of a node sequence of the switch graph; None if it makes two switches in a row (at
    one configuration the direct switch exists, with the product of the ratios)."""
    steps: list[RouteStep] = []
    ratio: float | None = 1.0
    switched = False
    for u, v in zip(nodes[:-1], nodes[1:]):
        d = graph.edges[u, v]
        if d["kind"] == "switch":
            if switched:
                return None
            ratio, switched = d["ratio"], True
        else:
            seg = d["segment"]
            steps.append(RouteStep(d["primitive"], float(seg.s[0]), float(seg.s[-1]), ratio))
            ratio, switched = 1.0, False
    return tuple(steps)


class RouteSearch:
    """Search data of a library for one robot (time bounds, phase planes built on demand)."""

    def __init__(self, library, robot):
        self.library = library
        self.robot = robot
        self.graph = library.graph
        self.bound = {(u, v): segment_time_bound(d["segment"]) for u, v, d in self.graph.edges(data=True)
                      if d["kind"] == "segment"}
        self._planes: dict = {}

    def _plane(self, pid: int):
        """The primitive's phase plane on the library's grid (its segment boundaries inserted)."""
        if pid not in self._planes:
            splits = [float(p.s[0]) for p in self.library.segments[pid]]
            self._planes[pid] = phase_plane(self.robot, self.library.primitives[pid],
                                            grid=segment_grid(self.library.params["n_grid"], splits))
        return self._planes[pid]

    def exact(self, route: tuple[RouteStep, ...], start_speed: float = 0.0):
        """(duration, profiles) of the time-optimal motion along ``route`` from ṡ = ``start_speed``,
        arriving at rest; None where the route cannot be traversed."""
        sets = [None] * len(route)
        target = (0.0, 0.0)
        for k in range(len(route) - 1, -1, -1):
            step = route[k]
            try:
                ras = self._plane(step.primitive).reach_avoid_set(target, s_target=step.s1)
            except InputError:                       # the target lies outside the admissible speeds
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
        sd = float(start_speed)
        if not sets[0].contains(route[0].s0, sd):
            return None
        profiles, total = [], 0.0
        for k, step in enumerate(route):
            if k > 0:
                sd = 0.0 if step.ratio is None else step.ratio * sd
                lo, hi = sets[k].slice(step.s0)
                sd = float(np.clip(sd, lo, hi))      # round-off only: the backward sets guarantee it
            prof = sets[k].time_optimal(sd, s_start=step.s0)
            profiles.append(prof)
            total += prof.duration
            sd = float(prof.sd[-1])
        return total, tuple(profiles)

    def _heuristic(self, node, goal_q) -> float:
        q = self.graph.nodes[node]["q"]
        vmax = self.robot.velocity_limit
        return float(np.max(np.abs(q - goal_q) / vmax)) if np.all(np.isfinite(vmax)) else 0.0

    def search(self, start_node, goal_node, start_speed: float = 0.0, max_segments: int | None = None,
               max_expansions: int = 100000) -> RoutePlan:
        """The fastest simple route from ``start_node`` (at ṡ = ``start_speed``) to ``goal_node``, at rest,
        of at most ``max_segments`` segments (default: any)."""
        g = self.graph
        for name, node in (("start", start_node), ("goal", goal_node)):
            if node not in g:
                raise InputError(f"{name} node {node!r} is not in the library's graph")
        goal_q = g.nodes[goal_node]["q"]
        tie = itertools.count()
        x0 = float(start_speed) ** 2
        # (f, tie, g, node, (xlo, xhi), route, pending ratio, primitives used, just switched)
        heap = [(self._heuristic(start_node, goal_q), next(tie), 0.0, start_node, (x0, x0), (), 1.0,
                 frozenset(), False)]
        best = None
        expanded = 0
        while heap and expanded < max_expansions:
            f, _, cost, node, (lo, hi), route, ratio, used, switched = heapq.heappop(heap)
            if best is not None and f >= best[0]:
                break
            expanded += 1
            for _, nxt, d in g.out_edges(node, data=True):
                if d["kind"] == "segment":
                    seg = d["segment"]
                    pid = d["primitive"]
                    if seg.empty or (pid in used and not (route and route[-1].primitive == pid)):
                        continue
                    new_route = route + (RouteStep(pid, float(seg.s[0]), float(seg.s[-1]), ratio),)
                    if max_segments is not None and len(new_route) > max_segments:
                        continue
                    if nxt == goal_node:                     # arrive at rest: entry must meet R_rest
                        if lo <= seg.x_rest_hi[0] * (1 + 1e-9) + 1e-15 and hi >= seg.x_rest_lo[0] * (1 - 1e-9):
                            timed = self.exact(new_route, start_speed)
                            if timed is not None and (best is None or timed[0] < best[0]):
                                best = (timed[0], new_route, timed[1])
                        continue
                    out = seg.transfer(lo, hi)
                    if out is None:
                        continue
                    c = cost + self.bound[(node, nxt)]
                    heapq.heappush(heap, (c + self._heuristic(nxt, goal_q), next(tie), c, nxt, out, new_route,
                                          1.0, used | {pid}, False))
                elif not switched:                           # one switch at a time between segments
                    r = d["ratio"]
                    if d["at_speed"]:
                        out = (lo * r * r, hi * r * r)
                    elif lo <= 1e-12:
                        out, r = (0.0, 0.0), None
                    else:
                        continue
                    heapq.heappush(heap, (f, next(tie), cost, nxt, out, route, r, used, True))
        if best is None:
            raise InfeasibleError(f"no route from {start_node} to {goal_node} in the library")
        return RoutePlan(best[1], best[0], best[2], expanded)
