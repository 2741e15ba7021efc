"""Answering queries on a library: attach, search, validate lazily against the scene, time exactly, sample,
certify — and fall back to RRTConnect when the library holds no route.

A query is a :class:`~planners.query.Query` (its start, goal, scene, checker, :class:`PlanOptions` and
budget) passed through named stages: resolve -> attach -> search -> time -> certify -> fallback (the
straight line is tried first: attach, time, certify). Each stage adds its wall time to
``plan.timings[stage]``; "other" is the rest, and the parts add up to ``timings["total"]``.
``options.timeout`` is one budget for all of it: every stage checks the deadline, the search and
RRTConnect get what is left (less a reserve to time and certify what they find), and a query that runs out
is ``Plan(ok=False, reason="no plan within the ... s budget: ...")``. Answers are never cached (the
per-scene validation results are). Resolve, attach and search are here; time and certify in
planners/margins.py, the fallback and the drawn-tight route in planners/fallback.py.

A :class:`Planner` is the per-library workspace beside the immutable library (pinocchio's Data beside
its Model): the node index, the exact pass's phase planes and the per-scene validation caches. It is
safe to share between threads (caches are filled idempotently; nothing is mutated in place).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import OrderedDict
from dataclasses import replace

import numpy as np

from pathgraph.geometry.collision import make_checker
from pathgraph.errors import InfeasibleError, InputError
from pathgraph.plans.jerk import resolve_profile
from pathgraph.geometry.path import SubPath
from pathgraph.library.graph import QueryPrimitive
from pathgraph.plans.plan import Piece, Plan
from pathgraph.geometry.scene import Scene
from pathgraph.library.sweep import BLOCKED, FREE, UNCERTAIN, Prepared

from . import bridges
from .attach import GOAL, START, NodeIndex, attach, attach_moving
from .fallback import FALLBACK_REFINE, fallback, tight_plan
from .scenes import MAX_SCENES, Validity, cached  # noqa: F401  (MAX_SCENES: a name of this module too)
from .fallback import tight as draw_tight
from .margins import FIRST_MARGIN, failing_primitive, with_margins
from .options import MAX_TIMEOUT, PlanOptions
from .query import CURRENT, DIRECT, Query
from .warmup import warm_up
from .search import QueryGraph, RoutePlan, RouteSearch, RouteStep, SearchError, SearchStatus

log = logging.getLogger("pathgraph.planner")

__all__ = ["Planner", "PlanOptions", "Prepared", "MAX_TIMEOUT", "FIRST_MARGIN", "FALLBACK_REFINE"]

#: Routes tried when the verifier rejects one that no margin cures (its failing primitive left out).
ROUTE_TRIES = 3


class Planner:
    """Planning workspace of one library for one robot."""

    def __init__(
        self,
        library,
        robot,
        *,
        attach_k: int = 6,
        refine: int = 2,
        discretization: str = "interpolation",
        backend: str = "spheres",
        bridge_time: float = 0.1,
        sweep: bool = True,
        warm: bool = True,
    ):
        for name, value in (("sweep", sweep), ("warm", warm)):
            if not isinstance(value, bool):
                raise InputError(f"{name} must be True or False, got {value!r}")
        self.library = library
        self.robot = robot
        self.attach_k = int(attach_k)
        self.bridge_time = float(bridge_time)
        self.backend = backend
        self.resolution = float(library.params["resolution"])
        self.search = RouteSearch(library, robot, refine=refine, discretization=discretization)
        self._index: NodeIndex | None = None
        self._index_lock = threading.Lock()
        self._local = threading.local()  # per thread: scene digest -> checker (pinocchio data)
        self._valid: OrderedDict = OrderedDict()  # scene digest -> {primitive: bool}, least recent first
        self._scene_files: OrderedDict = OrderedDict()  # (path, size, mtime, inode) -> Scene
        #: the library's swept-volume index (pathgraph.library.sweep), used unless ``sweep=False``
        self.sweep_index = getattr(library, "sweep", None) if sweep else None
        self._warmed = threading.Event()  # set once what queries wait for is warm (planners/warmup.py)
        self._finished = threading.Event()  # set once the whole warm-up has ended (the fallback's kernels too)
        if warm:
            args = (self, self._warmed, self._finished)
            threading.Thread(target=warm_up, args=args, name="pathgraph-warm", daemon=True).start()
        else:
            self._warmed.set()
            self._finished.set()
        self._verdicts: OrderedDict = OrderedDict()  # scene digest -> index verdicts (int8 per primitive)
        self._index_blocked: OrderedDict = OrderedDict()  # scene digest -> the primitives the index blocks
        #: library primitive -> its joint-space arc length (the tight drawing's sampling: fallback.tight)
        self.arc_lengths: dict = {}

    # ----------------------------------------------------------------- warm-up
    def ready(self, timeout: float | None = None) -> bool:
        """Wait (at most ``timeout`` s; None: as long as it takes) for the warm-up begun by the constructor to
        end; True once it has (at once with ``warm=False``). A query waits only for its own part (the library
        query's kernels, ``plan.timings["warm"]``; its budget starts after), not for the fallback's."""
        return self._finished.wait(timeout)

    def _wait_warm(self) -> float:
        """Seconds this query waited for the warm-up of a library query (0.0 once it is done)."""
        if self._warmed.is_set():
            return 0.0
        t = time.perf_counter()
        self._warmed.wait()
        return time.perf_counter() - t

    @property
    def index(self) -> NodeIndex:
        """The node index of the library's segment ends (planners/attach.py), built on first use."""
        if self._index is None:
            with self._index_lock:
                if self._index is None:
                    self._index = NodeIndex.of(self.library)
        return self._index

    # ----------------------------------------------------------------- scenes
    def scene(self, scene) -> Scene:
        """``scene`` as a Scene (see ``Scene.of``). A scene file is parsed once: it is recognised by its
        path, size, modification time and inode before any parse (the last MAX_SCENES files are kept)."""
        if not isinstance(scene, (str, os.PathLike)):
            return Scene.of(scene)
        try:
            st = os.stat(scene)
        except (OSError, ValueError):
            return Scene.of(scene)  # Scene.of says what is wrong with the path
        key = (os.path.realpath(scene), st.st_size, st.st_mtime_ns, st.st_ino)
        return cached(self._scene_files, key, lambda: Scene.of(scene))

    def checker(self, scene: Scene):
        """A collision checker for ``scene`` owned by the calling thread (pinocchio data is not shared)."""
        cache = getattr(self._local, "checkers", None)
        if cache is None:
            cache = self._local.checkers = OrderedDict()
        return cached(cache, scene.digest(), lambda: make_checker(self.robot, scene, self.backend))

    def validity(self, scene: Scene) -> dict:
        """The per-scene cache {primitive: collision-free?} (the last MAX_SCENES scenes are kept)."""
        return cached(self._valid, scene.digest(), Validity)

    def verdicts(self, scene: Scene) -> np.ndarray | None:
        """The swept-volume index's verdicts on every library primitive in ``scene`` (int8 array:
        pathgraph.library.sweep FREE 1 / BLOCKED 0 / UNCERTAIN -1; computed once per scene), or None without an
        index."""
        if self.sweep_index is None:
            return None

        def classify() -> np.ndarray:
            v = self.sweep_index.classify(scene, len(self.library.primitives))
            v.setflags(write=False)
            return v

        return cached(self._verdicts, scene.digest(), classify)

    def index_blocked(self, scene: Scene) -> list:
        """The library primitives the swept-volume index finds certainly blocked in ``scene`` (the dense
        check's own answer: pathgraph/library/sweep.py), listed once per scene; [] without an index."""
        v = self.verdicts(scene)
        if v is None:
            return []
        return cached(self._index_blocked, scene.digest(), lambda: np.flatnonzero(v == BLOCKED).tolist())

    def primitive_valid(self, pid, scene: Scene) -> bool:
        """Is library primitive ``pid`` free of collision in ``scene`` (dense check, cached per scene)? The
        swept-volume index answers first where it is certain (free or blocked: the dense check's own answer,
        pathgraph/library/sweep.py); only uncertain primitives are checked."""
        cache = self.validity(scene)
        ok = cache.get(pid)
        if ok is None:
            v = self.verdicts(scene)
            if v is not None and v[pid] != UNCERTAIN:
                ok = cache[pid] = bool(v[pid] == FREE)
            else:
                ok = cache[pid] = bool(self.checker(scene).path_valid(self.library.primitives[pid], self.resolution))
        return ok

    def prepare(self, scene, exact: bool = True) -> "Prepared":
        """Classify every library primitive in ``scene`` now (a scene known in advance: warm queries).

        ``exact=True``: every primitive decided exactly (the index first, then the dense check of those it
        leaves uncertain); ``exact=False``: the index alone (uncertain ones are checked later, lazily, when a
        route needs them). Returns a :class:`Prepared` — an int, the number of primitives found blocked
        (certainly blocked for ``exact=False``), with the counts ``free``, ``blocked``, ``uncertain``."""
        if not isinstance(exact, bool):
            raise InputError(f"exact must be True or False, got {exact!r}")
        self._wait_warm()
        scene = self.scene(scene)
        n = len(self.library.primitives)
        v = self.verdicts(scene)
        if v is None:
            v = np.full(n, UNCERTAIN, dtype=np.int8)
        idx = (int(np.sum(v == FREE)), int(np.sum(v == BLOCKED)), int(np.sum(v == UNCERTAIN)))
        if not exact:
            return Prepared(idx[1], free=idx[0], blocked=idx[1], uncertain=idx[2], exact=False, index=idx)
        blocked = sum(not self.primitive_valid(pid, scene) for pid in range(n))
        return Prepared(blocked, free=n - blocked, blocked=blocked, uncertain=0, exact=True, index=idx)

    # ----------------------------------------------------------------- queries
    def resolve(self, value, name: str, checker, seeds=()) -> np.ndarray:
        """A joint configuration from a configuration or an end-effector pose (IK), checked."""
        if isinstance(value, dict) or hasattr(value, "quaternion"):
            from pathgraph.geometry.ik import Pose, solve_ik

            pose = value if hasattr(value, "quaternion") else Pose.from_dict(value)
            q = solve_ik(self.robot, pose, seeds=[s for s in seeds if s is not None], checker=checker)
        else:
            q = self.robot.check_configuration(value, name)
        g = self.robot.rnea(q[None], np.zeros((1, q.size)), np.zeros((1, q.size)))[0]
        lower, upper = self.robot.torque_bounds
        over = (g < lower) | (g > upper)  # at rest τ = g(q): it must lie in [lower, upper]
        if np.any(over):
            j = int(np.flatnonzero(over)[0])
            need = (
                f"|g| = {abs(g[j]):.4g} N·m, limit {upper[j]:.4g}"
                if self.robot.torque_symmetric
                else f"g = {g[j]:.4g} N·m, bounds [{lower[j]:.4g}, {upper[j]:.4g}]"
            )
            raise InfeasibleError(
                f"the torque limits cannot hold the robot against gravity at the {name}: "
                f"{self.robot.joint_names[j]} needs {need}"
            )
        if not checker.is_valid(q):
            pairs = checker.colliding_pairs(q)
            what = ", ".join(f"{a}-{b}" for a, b in pairs[:3]) or "outside the limits"
            raise InputError(f"the {name} configuration is in collision ({what})")
        return q

    def plan(self, start, goal, scene=None, *, options: PlanOptions | None = None, **kwargs) -> Plan:
        """A certified plan from ``start`` to ``goal`` (joint configurations or end-effector poses), at rest
        at both ends, in ``scene``. ``options`` (a :class:`PlanOptions`) and/or its fields as keywords.
        Infeasible queries, and queries that run out of their ``timeout``, give ``Plan(ok=False,
        reason=...)``; malformed ones an InputError."""
        t0 = time.perf_counter()
        return self._plan(start, goal, scene, PlanOptions.of(options, **kwargs), t0, self._wait_warm())

    def _plan(self, start, goal, scene, options: PlanOptions, t0: float, waited: float = 0.0) -> Plan:
        query = self._query(scene, options, t0, waited)
        try:
            with query.stage("resolve"):
                query.origin = query.start = self.resolve(start, "start", query.checker)
                query.goal = self.resolve(goal, "goal", query.checker, seeds=[query.start])
        except InfeasibleError as exc:  # an unreachable pose, an end the torques cannot hold: an answer
            return query.no_plan(str(exc))
        return self._run(query)

    def retarget(self, plan: Plan, t: float, goal, scene=None, *, options: PlanOptions | None = None, **kwargs) -> Plan:
        """A plan that continues ``plan`` from its state at time ``t`` to a new ``goal`` — without stopping
        when the new route can be joined at speed. Its time 0 is ``t`` of the old plan. Options as for
        :meth:`plan`; ``dt`` defaults to the old plan's unless ``options`` is given."""
        t0 = time.perf_counter()
        waited = self._wait_warm()
        if not isinstance(plan, Plan) or not plan.ok:
            raise InputError("retarget needs an ok Plan that is being executed")
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise InputError(f"t must be a time in seconds, got {t!r}") from None
        if not np.isfinite(t) or not 0.0 <= t <= plan.duration:
            raise InputError(f"t = {t} lies outside the plan [0, {plan.duration:.6g}] s")
        if options is None:
            kwargs.setdefault("dt", plan.dt)
        query = self._query(scene, PlanOptions.of(options, **kwargs), t0, waited)
        try:
            with query.stage("resolve"):
                query.goal = self.resolve(goal, "goal", query.checker, seeds=[plan.goal])
        except InfeasibleError as exc:  # as in plan()
            return query.no_plan(str(exc))
        with query.stage("resolve"):
            q, dq, _, k, s, sd = plan.state(t)
            # keep to the current piece up to its next grid point (a few ms), then the new route: the lead-in
            # ends on the grid the old plan was timed on, so its state lies in the new sets there
            piece = plan.pieces[k] if k >= 0 else None
            j = None
            if piece is not None and sd > 1e-9:
                j = int(np.searchsorted(piece.profile.s, s + 1e-12))
                if j >= piece.profile.s.size - 1:
                    j = None
        query.origin = q
        if j is None:
            if sd > 1e-9 and t < plan.duration:  # moving, at the last grid point of a piece
                raise InfeasibleError(
                    f"cannot retarget at t = {t:.6g} s: the plan is at a switch; retarget a moment later"
                )
            # at rest (before the start, at a stop, at the goal): a fresh plan from where the robot is
            query.start = q
            return self._run(query)
        with query.stage("resolve"):
            prof = piece.profile
            lead_profile = prof.head(j)
            sj, sdj = float(prof.s[j]), float(prof.sd[j])
            h = piece.s1 - sj
            grid = (prof.s[j:] - sj) / h
            grid[-1] = 1.0
            query.lead = Piece(piece.primitive, piece.path, lead_profile, piece.t0 - t, piece.entry, piece.ratio)
            query.moving = (SubPath(piece.path, sj, piece.s1), sdj / h, grid)
            query.current_stops = bool(prof.sd[-1] <= 1e-9) and query.options.fallback
            query.start, query.velocity = piece.path(sj), dq
        new = self._run(query)
        if new.ok or not query.options.fallback or new.info.get("out_of_time"):
            return new
        return self._stop_then_go(query, new)

    def _query(self, scene, options: PlanOptions, t_start: float, waited: float = 0.0) -> Query:
        """A query in flight: its scene and checker resolved (stage "resolve"), its budget running (from
        ``waited`` s after ``t_start``: the time it waited for the warm-up, stage "warm")."""
        query = Query(
            options=options,
            t_start=t_start,
            waited=waited,
            names=tuple(self.robot.joint_names),
            profile=resolve_profile(self.robot, options.profile),
        )
        with query.stage("resolve"):
            query.scene = self.scene(scene)
            query.checker = self.checker(query.scene)
        return query

    def _stop_then_go(self, query: Query, failed: Plan) -> Plan:
        """No route continues at speed: brake to rest on the current piece as early as it can
        (:meth:`_earliest_stop`; at its end where that braking fails to certify, and always for a
        jerk-limited profile, whose filter turns the sudden full braking into accelerations over the limits
        that no margin cures), then a fresh plan (library or fallback) from there; the whole motion is
        certified."""
        path, sd0, _ = query.moving
        earliest = 1.0 if query.jerk else self._earliest_stop(query)
        for s_stop in (earliest, 1.0) if earliest < 1.0 else (1.0,):
            qg, route = self._current_graph(query.moving, s_stop)
            if s_stop < 1.0 and self.search.exact(route, sd0, qg, FIRST_MARGIN, (0.0, 0.0), query.jerk) is None:
                continue  # (a jerk-limited timing need not brake that hard)
            qe = path(s_stop)
            # the plan on from the stop is first made uncertified: the whole motion is certified below (its
            # part after the stop too); only where that fails is the rest planned again, certified on its own
            for verify_rest in (False, True) if query.options.verify_plan else (False,):
                rest = None
                if np.max(np.abs(qe - query.goal)) > 1e-12:
                    sub = replace(
                        query,
                        start=qe,
                        origin=qe,
                        velocity=None,
                        moving=None,
                        lead=None,
                        options=replace(query.options, fallback=True, verify_plan=verify_rest),
                    )  # same budget, same timings
                    rest = self._run(sub)
                    if not rest.ok:
                        if query.expired():
                            return query.out_of_time("no route to the new goal at speed, and none after a stop")
                        break
                if query.expired():
                    return query.out_of_time("no route to the new goal at speed, and no time left to stop first")
                method = "stop, then " + ("empty" if rest is None else rest.method)
                plan = with_margins(
                    self,
                    query,
                    route,
                    sd0,
                    qg,
                    method,
                    (0.0, 0.0),
                    lead=query.lead,
                    after=() if rest is None else rest.pieces,
                    at_rest=True,
                    trials=1 if not verify_rest and query.options.verify_plan else None,
                )
                if plan is not None and plan.ok:
                    return plan
                if rest is None:
                    break
        return failed

    def _current_graph(self, moving, s1: float = 1.0) -> tuple[QueryGraph, tuple]:
        """A query graph holding only the rest of the current piece, and the one-step route along it to ``s1``."""
        path, _, grid = moving
        qg = QueryGraph(self.library)
        qg.paths[CURRENT] = (path, [0.0, 1.0])
        qg.grids[CURRENT] = grid
        return qg, (RouteStep(CURRENT, 0.0, float(s1), 1.0),)

    def _earliest_stop(self, query: Query) -> float:
        """Where stop-then-go brakes to rest on the current piece: the first of its grid points at which the
        robot, at ṡ0 on it now, can be at rest (its reach-avoid set for rest there holds ṡ0 at the start),
        at the margin a route is first timed with — or the piece's end. Before, the brake came at the end of the
        piece: for a drawn-tight plan, one spline, that was the old goal."""
        path, sd0, grid = query.moving
        plane = self.search.plane(CURRENT, FIRST_MARGIN, path, [0.0, 1.0], grid)

        def stops(i: int) -> bool:
            try:
                ras = plane.reach_avoid_set((0.0, 0.0), s_target=float(grid[i]))
            except InputError:
                return False
            w = None if ras.empty else ras.slice(0.0)
            return w is not None and w[0] - 1e-9 <= sd0 <= w[1] * (1 + 1e-9)

        lo, hi = 1, len(grid) - 1
        if hi < 1 or not stops(hi):
            return 1.0
        while lo < hi:  # the first grid point where it can stop (stopping later is possible once it is)
            mid = (lo + hi) // 2
            if stops(mid):
                hi = mid
            else:
                lo = mid + 1
        return float(grid[lo])

    def route_duration(
        self, plan: Plan, margin: float = 0.0, stop_at_switches: bool = False, profile: str | None = None
    ) -> float | None:
        """The time-optimal duration of ``plan``'s own route (with ``margin``; stopping at every switch if
        ``stop_at_switches``); None if the route cannot be traversed so. For plans from rest only.
        ``profile``: as in PlanOptions (default: the robot's); for "jerk-limited" the route is timed as the
        search times it (at-speed switches capped, the sets eroded), before the filter."""
        jerk = resolve_profile(self.robot, profile) == "jerk-limited"
        if not plan.ok or not plan.pieces or plan.pieces[0].entry != "start":
            return None
        qg = QueryGraph(self.library)
        route = []
        for k, p in enumerate(plan.pieces):
            if isinstance(p.primitive, QueryPrimitive):
                qg.paths[p.primitive] = (p.path, [0.0, 1.0])
                qg.grids[p.primitive] = p.profile.ras.plane.s
            ratio = p.ratio if k == 0 or p.entry == "continue" or not stop_at_switches else None
            route.append(RouteStep(p.primitive, p.s0, p.s1, 1.0 if k == 0 else ratio))
        timed = self.search.exact(tuple(route), 0.0, qg, margin, jerk=jerk)
        return None if timed is None else timed[0]

    # ----------------------------------------------------------------- the pipeline
    def _run(self, query: Query) -> Plan:
        """The stages after resolve: (direct) -> attach -> search -> time -> certify -> fallback."""
        opts = query.options
        if query.moving is None and np.max(np.abs(query.start - query.goal)) <= 1e-12:
            return self._empty(query)
        if query.expired():
            return query.out_of_time("resolving the start and goal took all of it")
        if query.moving is None and opts.direct and opts.prefer_direct:
            plan = self._direct(query)
            if plan is not None:
                return plan
        verified, reason = None, "no route (use_library=False)"
        if opts.use_library:
            if query.expired():
                return query.out_of_time("no time left to search the library")
            qg, added, start_speed = self._attach(query)
            if query.expired():
                return query.out_of_time("attaching the start and goal to the library took all of it")
            if query.moving is not None and not qg.leaves(START):
                return query.no_plan("no route at speed: no primitive can be entered at the current speed")
            found, error = self._search(query, qg, start_speed)
            if (
                found is None
                and error.status is not SearchStatus.TIMEOUT
                and opts.lazy_attach
                and bridges.lazy(self, query, qg, added)
            ):
                found, error = self._search(query, qg, start_speed)
            if found is None and error.status is not SearchStatus.TIMEOUT and bridges.to_goal(self, query, qg, added):
                found, error = self._search(query, qg, start_speed, interval=False)
            for trial in range(ROUTE_TRIES):
                if found is None:
                    break
                tight = draw_tight(self, query, found.route, qg)
                if trial == 0 and found.expanded == 0:  # a faster library route than both, if there is one
                    faster = self._faster(
                        query, qg, start_speed, found, min(found.duration, np.inf if tight is None else tight.duration)
                    )
                    if faster.route != found.route:
                        tight = draw_tight(self, query, faster.route, qg)
                    found = faster
                method = "direct" if [s.primitive for s in found.route] == [DIRECT] else "library"
                if tight is not None and tight.duration < found.duration:
                    # drawn tight it is faster untimed by margins: certified first, the route only if needed
                    tight = tight.certified()
                    if tight is not None and tight.ok and tight.duration < found.duration:
                        return tight_plan(tight, found.route, found.duration)
                plan = with_margins(
                    self,
                    query,
                    found.route,
                    start_speed,
                    qg,
                    method,
                    query.goal_speed,
                    profiles=found.profiles,
                    found=found,
                    lead=query.lead,
                )
                if plan is not None and plan.ok:
                    if tight is not None and tight.duration < plan.duration:
                        tight = tight.certified()
                        if tight is not None and tight.ok and tight.duration < plan.duration:
                            return tight_plan(tight, found.route, found.duration)
                    return replace(plan, timings=query.done())
                verified = plan
                # the verifier rejected the route where no margin cures it: leave out the primitive where
                # it fails and search again (another route, if the library has one)
                culprit = failing_primitive(plan)
                if culprit is None or culprit == CURRENT or query.expired():
                    break
                qg.blocked.add(culprit)
                found, error = self._search(query, qg, start_speed, interval=False)
            if found is None and verified is None and error.status is SearchStatus.TIMEOUT:
                return query.out_of_time(f"the library search found no route in time ({error.expanded} expansions)")
            else:
                reason = str(error)
        if opts.fallback and query.moving is None:
            fb = fallback(self, query)
            if fb.ok or verified is None:
                return fb
        if verified is not None:
            return replace(verified, timings=query.done())
        return query.no_plan(reason)

    def _direct(self, query: Query) -> Plan | None:
        """The straight line from start to goal, when it is collision-free: the shortest path in joint
        space, taken without searching the library (``prefer_direct=False`` searches anyway)."""
        from pathgraph.geometry.path import HermitePath

        q0, qT = query.start, query.goal
        with query.stage("attach"):
            line = HermitePath(q0, qT, qT - q0, qT - q0)
            free = query.valid[DIRECT] = query.checker.path_valid(line, self.resolution)
        if not free:
            return None
        qg = QueryGraph(self.library)
        qg.paths[DIRECT] = (line, [0.0, 1.0])
        route = (RouteStep(DIRECT, 0.0, 1.0, 1.0),)
        plan = with_margins(self, query, route, 0.0, qg, "direct", query.goal_speed)
        return plan if plan is not None and plan.ok else None

    def _attach(self, query: Query) -> tuple[QueryGraph, dict, float]:
        """Stage "attach": the query's graph with the start and goal joined to the library (and, when
        retargeting at speed, the rest of the current piece); ({name: kind} added, the start's ṡ)."""
        opts, checker = query.options, query.checker
        q0, qT = query.start, query.goal
        eager = not opts.lazy_attach
        with query.stage("attach"):
            qg = QueryGraph(self.library)
            start_speed = 0.0
            if query.moving is not None:
                start_speed = query.moving[1]
                added = attach_moving(qg, self.library, self.robot, self.index, query, self.attach_k, self.resolution)
            else:
                added = attach(
                    qg,
                    self.library,
                    self.robot,
                    self.index,
                    q0,
                    qT,
                    self.attach_k,
                    direct=opts.direct,
                    checker=checker,
                    resolution=self.resolution,
                    check=eager,
                    deadline=query.deadline,
                )
            # what attach checked: every candidate when eager; the ways in of approaches always
            query.valid.update({name: True for name, kind in added.items() if eager or kind == "approach-in"})
            if eager:
                bridges.unattached(self, query, qg, added)
        return qg, added, start_speed

    def _query_valid(self, query: Query, qg: QueryGraph, name) -> bool:
        """Is the query's own primitive ``name`` collision-free in its scene (checked once per query)?"""
        ok = query.valid.get(name)
        if ok is None:
            ok = query.valid[name] = name not in qg.paths or bool(
                query.checker.path_valid(qg.paths[name][0], self.resolution)
            )
        return ok

    def _search(self, query: Query, qg: QueryGraph, start_speed: float, interval: bool = True):
        """Stage "search": (RoutePlan or None, the SearchError that says why there is none — or would be).
        Collision checking is lazy (cached per scene); the search stops a reserve before the deadline.
        The shortest collision-free route by time bounds, timed exactly (planners/lazy.py); where there is
        none that can be timed, the interval search (unless ``interval=False``). A faster route is looked
        for once the route is known (:meth:`_faster`)."""
        with query.stage("search"):
            validate = self._validator(query, qg)
            found = self._lazy(query, qg, start_speed, validate)
            status = SearchStatus.TIMEOUT if time.perf_counter() >= query.deadline - query.reserve() else None
            error = SearchError(
                "no route from the start to the goal in the library "
                + ("found in time" if status else f"({len(qg.blocked)} primitives found blocked by the scene)"),
                status or SearchStatus.EXHAUSTED,
                0,
            )
            if found is None and interval and status is None:
                found, error = self._interval(query, qg, start_speed, validate, np.inf, error)
        return found, error

    def _faster(self, query: Query, qg: QueryGraph, start_speed: float, found: RoutePlan, cutoff: float) -> RoutePlan:
        """Stage "search", again: the interval search (time-optimal over simple routes) for a route faster than
        ``cutoff`` (the duration of the route ``found``, or of the route drawn tight where that is less) —
        it stops as soon as no label left can beat it; ``found`` (its expansions recorded) where there is
        none, or none within the search's expansions."""
        with query.stage("search"):
            better, error = self._interval(query, qg, start_speed, self._validator(query, qg), cutoff, None)
        return better if better is not None else replace(found, expanded=error.expanded)

    def _validator(self, query: Query, qg: QueryGraph):
        """``validate(primitive) -> bool`` of the query's searches (checked once per query or scene), the
        scene's blocked primitives added to ``qg.blocked``."""
        query.valid[CURRENT] = True  # checked when the query was attached
        scene = query.scene
        qg.blocked.update(self.validity(scene).blocked())
        qg.blocked.update(self.index_blocked(scene))  # known without a check: no lazy round finds them
        # the query's own found in collision already (the direct line, when it was tried first)
        qg.blocked.update(name for name, ok in query.valid.items() if not ok and name in qg.paths)

        def validate(pid) -> bool:
            if pid in qg.paths:
                return self._query_valid(query, qg, pid)
            return self.primitive_valid(pid, scene)

        return validate

    def _interval(self, query: Query, qg: QueryGraph, start_speed: float, validate, cutoff: float, error):
        """The interval search (planners/search.py) for a route faster than ``cutoff``: (RoutePlan, None) or
        (None, the SearchError); again if routes were pruned by labels of primitives blocked later."""
        opts = query.options
        for _ in range(3):
            n_blocked = len(qg.blocked)
            try:
                found = self.search.search(
                    START,
                    GOAL,
                    start_speed,
                    qg=qg,
                    max_expansions=opts.max_expansions,
                    dominance=opts.dominance,
                    goal_speed=query.goal_speed,
                    validate=validate,
                    deadline=query.deadline - query.reserve(),
                    jerk=query.jerk,
                    margin=FIRST_MARGIN,
                    cutoff=cutoff,
                )
                return found, None
            except SearchError as exc:
                error = exc
                if exc.status is not SearchStatus.EXHAUSTED or len(qg.blocked) == n_blocked:
                    break
        return None, error

    def _lazy(self, query: Query, qg: QueryGraph, start_speed: float, validate) -> RoutePlan | None:
        """The shortest collision-free route by time bounds (planners/lazy.py), timed exactly — at speed
        where its switches allow, else with stops; None if there is none (or no time is left)."""
        from .lazy import lazy_route

        route = lazy_route(self.search, qg, START, GOAL, validate, deadline=query.deadline - query.reserve())
        if route is None:
            return None
        for r in (route, tuple(replace(st, ratio=None) if k else st for k, st in enumerate(route))):
            timed = self.search.exact(r, start_speed, qg, FIRST_MARGIN, query.goal_speed, query.jerk)
            if timed is not None:
                return RoutePlan(r, timed[0], timed[1], 0)
        return None

    def _empty(self, query: Query) -> Plan:
        """Goal equal to start: a valid plan of one point, nothing to move."""
        from pathgraph.phase.trajectory import Trajectory
        from pathgraph.plans.verify import Certificate

        robot, q = self.robot, query.start
        z = np.zeros((1, robot.dof))
        tau = robot.rnea(q[None], z, z)
        traj = Trajectory(
            np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), q[None].copy(), z, z, tau, tuple(robot.joint_names)
        )
        lower, upper = robot.torque_bounds
        ok = bool(np.all((lower <= tau[0]) & (tau[0] <= upper)))
        cert = Certificate(
            ok,
            None if ok else "the robot cannot hold the start against gravity",
            {"torque_limits": {"passed": ok, "value": float(np.max(robot.torque_ratio(tau[0]))), "limit": 1.0}},
            1,
        )
        return Plan(
            ok, cert.reason, query.names, q, q.copy(), (), traj, (), cert, "empty", query.options.dt, query.done()
        )
