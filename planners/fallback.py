"""Paths made at query time (planners/planner.py): stage "fallback" — RRTConnect for what is left of the
budget, smoothed, timed and certified as any route — and a library route drawn tight (stage "time", once
more: shortcut and splined in the scene, certified on demand)."""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, replace

import numpy as np

from pathgraph.errors import InfeasibleError, InputError
from pathgraph.library.graph import QueryPrimitive
from pathgraph.plans.plan import Plan

from .margins import FIRST_MARGIN, with_margins
from .query import Query
from .search import QueryGraph, RouteStep

__all__ = ["fallback", "fallback_graph", "tight", "tight_plan", "Tight", "FALLBACK_REFINE", "MIN_RRT_TIME"]

#: A fallback path the certificate finds in collision between its samples is smoothed once more against
#: samples this many times closer.
FALLBACK_REFINE = 4
#: RRTConnect (fallback, bridges) is not started with less than this (s).
MIN_RRT_TIME = 1e-3
#: Sample spacing (rad, along the path) of a library route drawn tight by :func:`tight`.
SMOOTH_STEP = 0.25
SMOOTH_ROUNDS = 40  # random shortcuts after the greedy pass (seeded: the same route, the same result)


def fallback(planner, query: Query, seed: int | None = None, tries: int = 2) -> Plan:
    """Stage "fallback": RRTConnect for what is left of the budget (less a reserve to smooth, time and
    certify its path), smoothed inside the checked region, then timed and certified as any route. Where the
    certificate still finds the path too close to an obstacle after its refinement (a waypoint segment of
    RRTConnect's own within a tenth of a millimetre, between every set of samples: no smoothing helps), RRTConnect
    searches again with the next seed in the time left (``tries`` searches at most)."""
    from .rrt import DEFAULT_SEED, OutOfTime, _bad_segments, rrt_connect, smooth_path

    method = "fallback (RRTConnect)"
    used = DEFAULT_SEED if seed is None else seed
    left = query.left()
    reserve = query.reserve()

    def search(time_limit: float, resolution: float) -> np.ndarray:
        return rrt_connect(
            planner.robot,
            query.checker,
            query.start,
            query.goal,
            time_limit=time_limit,
            resolution=resolution,
            deadline=query.deadline - reserve / 2,
            seed=used,
        )

    if left - reserve < MIN_RRT_TIME:
        return query.out_of_time("no route in the library, and no time left for RRTConnect", method)
    error, limit = None, left - reserve
    with query.stage("fallback"):
        t = time.perf_counter()
        try:
            waypoints = search(limit, planner.resolution)
        except InfeasibleError as exc:
            error = f"no route in the library, and {exc}"
            gave_up = time.perf_counter() - t >= 0.9 * limit  # it had all the budget left
    if error is not None and gave_up:
        return query.out_of_time(error, method)
    if error is not None:
        return query.no_plan(error, method)
    plan = None
    for resolution in (planner.resolution, planner.resolution / FALLBACK_REFINE):
        # a curve free at the samples may still graze an obstacle between them, which the certificate
        # finds: smoothed once more against samples FALLBACK_REFINE x closer (the waypoints' segments too;
        # where one of those grazes as well, RRTConnect searches again at that resolution in the time left)
        with query.stage("fallback"):
            if plan is not None and _bad_segments(query.checker, waypoints, resolution):
                try:
                    waypoints = search(max(query.left() - reserve, MIN_RRT_TIME), resolution)
                except InfeasibleError:
                    return plan
            try:
                path, smooth = smooth_path(waypoints, query.checker, resolution, deadline=query.deadline)
            except OutOfTime:  # also when RRTConnect used the budget up: smooth_path looks first
                if plan is not None:
                    return query.no_time_for(plan, "smoothing it again")
                return query.out_of_time(
                    "RRTConnect found a path, but no time was left to smooth, time and certify it", method
                )
            except (InfeasibleError, InputError) as exc:  # RRTConnect's waypoints, not the caller's input
                if plan is not None:
                    return plan
                error = f"no route in the library, and the RRTConnect path cannot be smoothed: {exc}"
                return query.no_plan(error, method)
            qg, route = fallback_graph(planner, path, smooth)
        if query.expired():
            if plan is not None:
                return query.no_time_for(plan, "timing and certifying it smoothed again")
            return query.out_of_time("RRTConnect found a path, but no time was left to time and certify it", method)
        got = with_margins(planner, query, route, 0.0, qg, method, (0.0, 0.0), at_rest=True)
        if got is None:
            if plan is not None:
                return plan
            return query.no_plan(
                "no route in the library, and the RRTConnect path cannot be timed within the limits", method
            )
        plan = replace(got, info={**got.info, "fallback_resolution": resolution, "fallback_seed": used})
        if plan.ok or plan.certificate is None or plan.certificate.checks.get("collision", {}).get("passed", True):
            return plan
    if tries > 1 and query.left() - reserve >= MIN_RRT_TIME:
        again = fallback(planner, query, seed=used + 1, tries=tries - 1)
        if again.ok:
            return again
    return plan


def fallback_graph(planner, path, smooth: bool, role: str = "fallback") -> tuple[QueryGraph, tuple]:
    """The query graph and route of a path made at query time (the fallback's, a smoothed route): one
    spline, or the polyline's segments with stops."""
    qg = QueryGraph(planner.library)
    if smooth:
        name = QueryPrimitive(role)
        qg.paths[name] = (path, [0.0, 1.0])
        qg.grids[name] = long_grid(planner, path)
        return qg, (RouteStep(name, 0.0, 1.0, 1.0),)
    route = []
    for k, piece in enumerate(path.pieces):
        name = QueryPrimitive(role, k)
        qg.paths[name] = (piece, [0.0, 1.0])
        qg.grids[name] = long_grid(planner, piece)
        route.append(RouteStep(name, 0.0, 1.0, 1.0 if k == 0 else None))
    return qg, tuple(route)


def tight(planner, query: Query, route, qg: QueryGraph) -> "Tight | None":
    """Stage "time", once more: the library's route drawn tight — sampled every ``SMOOTH_STEP`` rad,
    shortcut where straight lines are free in the scene, a C² spline through what is left (checked
    densely) — and timed at FIRST_MARGIN (not yet certified: :meth:`_Tight.certified`). Library routes turn
    where the roadmap does and stop at its stop-only switches; the tightened route keeps the route's
    way through the obstacles without them. The faster of the two certified plans is returned. For
    plans from rest to rest only (not while retargeting at speed); None where it does not apply."""
    from .rrt import shortcut, smooth_path

    if (
        not query.options.smooth
        or query.moving is not None
        or len(route) < 2
        or query.goal_speed != (0.0, 0.0)
        or query.left() < 2 * query.reserve()
    ):
        return None
    with query.stage("time"):
        pts = [query.start]
        lengths = planner.arc_lengths
        for step in route:
            if step.primitive in qg.paths:
                path = qg.paths[step.primitive][0]
                length = arc_length(path)
            else:  # a library primitive: its length once per planner
                path = planner.library.primitives[step.primitive]
                length = lengths.get(step.primitive)
                if length is None:
                    length = lengths[step.primitive] = arc_length(path)
            s = np.linspace(step.s0, step.s1, max(2, int(np.ceil(length * (step.s1 - step.s0) / SMOOTH_STEP)) + 1))
            pts.extend(path(s[1:]))
        try:
            w = shortcut(np.array(pts), query.checker, planner.resolution, np.random.default_rng(0), SMOOTH_ROUNDS)
            # the curve is checked densely: the chords between the route's samples need no check first
            path, smooth = smooth_path(w, query.checker, planner.resolution, check_waypoints=False)
        except (InfeasibleError, InputError):
            return None
        tqg, troute = fallback_graph(planner, path, smooth, "smoothed")
        timed = planner.search.exact(troute, 0.0, tqg, FIRST_MARGIN, (0.0, 0.0), query.jerk)
    if timed is None:
        return None
    return Tight(planner, query, tqg, troute, timed[0], timed[1])


def tight_plan(tight: "Tight", route, route_duration: float) -> Plan:
    """The certified plan of the route drawn tight, saying what it was drawn from (``smoothed_from``) and
    the route's own time-optimal duration (``route_duration``, at FIRST_MARGIN)."""
    info = {
        **tight.plan.info,
        "route_duration": route_duration,
        "smoothed_from": [{"primitive": st.primitive, "s0": st.s0, "s1": st.s1} for st in route],
    }
    return replace(tight.plan, timings=tight.query.done(), info=info)


@dataclass
class Tight:
    """A route drawn tight (:func:`tight`), timed at FIRST_MARGIN; certified (margins raised as needed) once,
    on demand: ``certified()`` gives the Plan (None if it cannot be timed), ``duration`` its duration."""

    planner: object  # the Planner
    query: Query
    qg: QueryGraph
    route: tuple
    duration: float
    profiles: tuple
    plan: Plan | None = None

    def certified(self) -> "Tight | None":
        if self.plan is None:
            self.plan = with_margins(
                self.planner,
                self.query,
                self.route,
                0.0,
                self.qg,
                "library",
                (0.0, 0.0),
                profiles=self.profiles,
                at_rest=True,
            )
            if self.plan is None:
                return None
            self.duration = self.plan.duration
        return self

    @property
    def ok(self) -> bool:
        return self.plan is not None and self.plan.ok


def long_grid(planner, path) -> np.ndarray:
    """The exact pass's grid for a path made at query time: as fine per radian as a library primitive's."""
    from pathgraph.phase.sets import make_grid

    return make_grid(grid_steps(arc_length(path), planner.library.params["n_grid"] * planner.search.refine))


@functools.lru_cache(maxsize=4)
def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The n-point Gauss-Legendre nodes (ascending) and weights on [-1, 1]: Newton's method on P_n from
    Tricomi's initial guesses, P_n and P_n' by the three-term recurrence (no eigenproblem, no scipy.special:
    equal to scipy's roots_legendre to round-off, tests/test_coefficients.py)."""
    k = np.arange(1, n + 1)
    x = np.cos(np.pi * (k - 0.25) / (n + 0.5)) * (1 - (n - 1) / (8.0 * n**3))
    for _ in range(20):  # quadratic convergence from these guesses: 3-5 steps
        p0, p1 = np.ones_like(x), x.copy()
        for m in range(2, n + 1):
            p0, p1 = p1, ((2 * m - 1) * x * p1 - (m - 1) * p0) / m
        dp = n * (p0 - x * p1) / (1.0 - x * x)
        step = p1 / dp
        x = x - step
        if np.max(np.abs(step)) <= 1e-15:
            break
    p0, p1 = np.ones_like(x), x.copy()
    for m in range(2, n + 1):
        p0, p1 = p1, ((2 * m - 1) * x * p1 - (m - 1) * p0) / m
    dp = n * (p0 - x * p1) / (1.0 - x * x)
    return x[::-1].copy(), (2.0 / ((1.0 - x * x) * dp * dp))[::-1].copy()


def arc_length(path, n: int = 256) -> float:
    """``path.length()`` (Gauss-Legendre quadrature of |q'(s)|) with the nodes computed once: numpy's
    ``leggauss`` solves an eigenproblem each call, which takes ~0.5 s when OpenBLAS threads contend."""
    x, w = gauss_legendre(n)
    return float(0.5 * np.sum(w * np.linalg.norm(path(0.5 * (x + 1.0), 1), axis=1)))


def grid_steps(length: float, base: int) -> int:
    """Grid steps for a path of joint-space ``length`` rad: ``base`` per 1.5 rad (at least ``base``)."""
    return int(min(10 * base, base * max(1.0, np.ceil(length / 1.5))))
