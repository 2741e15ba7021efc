"""Answering queries on a library: attach, search, validate lazily against the scene, time exactly, sample,
certify — and fall back to RRTConnect when the library holds no route.

A :class:`Planner` is the per-library workspace beside the immutable library (pinocchio's Data beside
its Model): the node index, the exact pass's phase planes and the per-scene validation caches. It is
safe to share between threads (caches are filled idempotently; nothing is mutated in place).
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict

import numpy as np

from pathgraph._validate import positive_number, speed_interval
from pathgraph.collision import make_checker
from pathgraph.control import ActuationLaw
from pathgraph.errors import InfeasibleError, InputError
from pathgraph.path import SubPath
from pathgraph.plan import Piece, Plan, sample_pieces
from pathgraph.scene import Scene
from pathgraph.segment import grid_segment_data
from pathgraph.switching import tangent_ratio
from pathgraph.verify import verify

from .attach import GOAL, START, NodeIndex, attach, bridge
from .search import QueryGraph, RouteSearch

#: Timings of a route tried with growing margins until the verifier passes it (limits between grid points).
MARGIN_TRIALS = 5
MAX_MARGIN = 0.3
DYNAMIC_LIMITS = ("torque_limits", "velocity_limits", "acceleration_limits")
#: Scenes whose collision checkers and validation results are kept (least recently used dropped).
MAX_SCENES = 32


class Planner:
    """Planning workspace of one library for one robot."""

    def __init__(self, library, robot, *, attach_k: int = 6, refine: int = 2,
                 discretization: str = "interpolation", backend: str = "coal", bridge_time: float = 0.0):
        self.library = library
        self.robot = robot
        self.attach_k = int(attach_k)
        self.bridge_time = float(bridge_time)
        self.backend = backend
        self.resolution = float(library.params["resolution"])
        self.search = RouteSearch(library, robot, refine=refine, discretization=discretization)
        self.index = NodeIndex.of(library)
        self._local = threading.local()      # per thread: scene digest -> checker (pinocchio data)
        self._valid: OrderedDict = OrderedDict()   # scene digest -> {primitive: bool}, least recent first

    # ----------------------------------------------------------------- scenes
    def scene(self, scene) -> Scene:
        if scene is None:
            return Scene.empty()
        if isinstance(scene, Scene):
            return scene
        if isinstance(scene, dict):
            return Scene.from_dict(scene)
        return Scene.from_file(scene)

    def checker(self, scene: Scene):
        """A collision checker for ``scene`` owned by the calling thread (pinocchio data is not shared)."""
        cache = getattr(self._local, "checkers", None)
        if cache is None:
            cache = self._local.checkers = OrderedDict()
        key = scene.digest()
        c = cache.get(key)
        if c is None:
            c = cache[key] = make_checker(self.robot, scene, self.backend)
            while len(cache) > MAX_SCENES:
                cache.popitem(last=False)
        cache.move_to_end(key)
        return c

    def validity(self, scene: Scene) -> dict:
        """The per-scene cache {primitive: collision-free?} (the last MAX_SCENES scenes are kept)."""
        key = scene.digest()
        v = self._valid.get(key)
        if v is None:
            v = self._valid[key] = {}
            while len(self._valid) > MAX_SCENES:
                self._valid.popitem(last=False)
        else:
            try:
                self._valid.move_to_end(key)
            except KeyError:                  # evicted by another thread meanwhile
                pass
        return v

    def primitive_valid(self, pid, scene: Scene) -> bool:
        """Is library primitive ``pid`` free of collision in ``scene`` (dense check, cached per scene)?"""
        cache = self.validity(scene)
        ok = cache.get(pid)
        if ok is None:
            ok = cache[pid] = bool(self.checker(scene).path_valid(self.library.primitives[pid], self.resolution))
        return ok

    def prepare(self, scene) -> int:
        """Validate every library primitive against ``scene`` now (a scene known in advance: warm
        queries); returns how many are blocked."""
        scene = self.scene(scene)
        return sum(not self.primitive_valid(pid, scene) for pid in range(len(self.library.primitives)))

    # ----------------------------------------------------------------- queries
    def resolve(self, value, name: str, checker, seeds=()) -> np.ndarray:
        """A joint configuration from a configuration or an end-effector pose (IK), checked."""
        if isinstance(value, dict) or hasattr(value, "quaternion"):
            from pathgraph.ik import Pose, solve_ik
            pose = value if hasattr(value, "quaternion") else Pose.from_dict(value)
            q = solve_ik(self.robot, pose, seeds=[s for s in seeds if s is not None], checker=checker)
        else:
            q = self.robot.check_configuration(value, name)
        g = self.robot.rnea(q[None], np.zeros((1, q.size)), np.zeros((1, q.size)))[0]
        over = np.abs(g) > self.robot.torque_limit
        if np.any(over):
            j = int(np.flatnonzero(over)[0])
            raise InfeasibleError(f"the torque limits cannot hold the robot against gravity at the {name}: "
                                  f"{self.robot.joint_names[j]} needs |g| = {abs(g[j]):.4g} N·m, limit "
                                  f"{self.robot.torque_limit[j]:.4g}")
        if not checker.is_valid(q):
            pairs = checker.colliding_pairs(q)
            what = ", ".join(f"{a}-{b}" for a, b in pairs[:3]) or "outside the limits"
            raise InputError(f"the {name} configuration is in collision ({what})")
        return q

    def plan(self, start, goal, scene=None, *, dt: float = 0.01, goal_speed=(0.0, 0.0), fallback: bool = True,
             max_expansions: int = 5000, fallback_time: float = 1.0, verify_plan: bool = True,
             dominance: bool = True, direct: bool = True, use_library: bool = True,
             prefer_direct: bool = True) -> Plan:
        """A certified plan from ``start`` to ``goal`` (joint configurations or end-effector poses), at rest
        at both ends, in ``scene``. Infeasible queries give ``Plan(ok=False, reason=...)``; malformed
        ones an InputError."""
        t0 = time.perf_counter()
        dt = positive_number(dt, "dt")
        scene = self.scene(scene)
        checker = self.checker(scene)
        q0 = self.resolve(start, "start", checker)
        qT = self.resolve(goal, "goal", checker, seeds=[q0])
        timings = {"resolve": time.perf_counter() - t0}
        return self._plan_from(q0, None, qT, scene, checker, dt, goal_speed, fallback, max_expansions,
                               fallback_time, verify_plan, dominance, timings, t0, direct=direct,
                               use_library=use_library, prefer_direct=prefer_direct)

    def retarget(self, plan: Plan, t: float, goal, scene=None, **options) -> Plan:
        """A plan that continues ``plan`` from its state at time ``t`` to a new ``goal`` — without stopping
        when the new route can be joined at speed. Its time 0 is ``t`` of the old plan."""
        t0 = time.perf_counter()
        if not isinstance(plan, Plan) or not plan.ok:
            raise InputError("retarget needs an ok Plan that is being executed")
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise InputError(f"t must be a time in seconds, got {t!r}") from None
        if not np.isfinite(t) or not 0.0 <= t <= plan.duration:
            raise InputError(f"t = {t} lies outside the plan [0, {plan.duration:.6g}] s")
        dt = positive_number(options.pop("dt", plan.dt), "dt")
        scene = self.scene(scene)
        checker = self.checker(scene)
        qT = self.resolve(goal, "goal", checker, seeds=[plan.goal])
        timings = {"resolve": time.perf_counter() - t0}
        q, dq, _, k, s, sd = plan.state(t)
        opts = dict(goal_speed=options.pop("goal_speed", (0.0, 0.0)), fallback=options.pop("fallback", True),
                    max_expansions=options.pop("max_expansions", 5000),
                    fallback_time=options.pop("fallback_time", 1.0), verify_plan=options.pop("verify_plan", True),
                    dominance=options.pop("dominance", True))
        if options:
            raise InputError(f"unknown retarget options: {', '.join(sorted(options))}")
        # keep to the current piece up to its next grid point (a few ms), then the new route: the lead-in
        # ends on the grid the old plan was timed on, so its state lies in the new sets there
        piece = plan.pieces[k] if k >= 0 else None
        j = None
        if piece is not None and sd > 1e-9:
            j = int(np.searchsorted(piece.profile.s, s + 1e-12))
            if j >= piece.profile.s.size - 1:
                j = None
        if j is None:
            if sd > 1e-9 and t < plan.duration:       # moving, at the last grid point of a piece
                raise InfeasibleError(f"cannot retarget at t = {t:.6g} s: the plan is at a switch; retarget a "
                                      "moment later")
            # at rest (before the start, at a stop, at the goal): a fresh plan from where the robot is
            return self._plan_from(q, None, qT, scene, checker, dt, opts["goal_speed"], opts["fallback"],
                                   opts["max_expansions"], opts["fallback_time"], opts["verify_plan"],
                                   opts["dominance"], timings, t0)
        prof = piece.profile
        lead_profile = type(prof)(prof.ras, prof.s[:j + 1], prof.sd[:j + 1], prof.sdd[:j], prof.lam)
        lead = Piece(piece.primitive, piece.path, lead_profile, piece.t0 - t, piece.entry, piece.ratio)
        sj, sdj = float(prof.s[j]), float(prof.sd[j])
        h = piece.s1 - sj
        grid = (prof.s[j:] - sj) / h
        grid[-1] = 1.0
        current = (SubPath(piece.path, sj, piece.s1), sdj / h, grid)
        new = self._plan_from(piece.path(sj), current, qT, scene, checker, dt, opts["goal_speed"], opts["fallback"],
                              opts["max_expansions"], opts["fallback_time"], opts["verify_plan"], opts["dominance"],
                              timings, t0, start_velocity=dq, lead=lead, start_q=q)
        if new.ok or not opts["fallback"]:
            return new
        return self._stop_then_go(lead, current, q, dq, qT, scene, checker, dt, opts, timings, t0, new)

    def _stop_then_go(self, lead, current, q, dq, qT, scene, checker, dt, opts, timings, t0, failed) -> Plan:
        """No route continues at speed: brake to rest at the end of the current piece, then a fresh plan
        (library or fallback) from there; the whole motion is certified."""
        from dataclasses import replace
        from .search import RouteStep
        path, sd0, grid = current
        qg = QueryGraph(self.library.graph)
        qg.paths["current"] = (path, [0.0, 1.0])
        qg.grids["current"] = grid
        route = (RouteStep("current", 0.0, 1.0, 1.0),)
        qe = path(1.0)
        rest = None
        if np.max(np.abs(qe - qT)) > 1e-12:
            rest = self._plan_from(qe, None, qT, scene, checker, dt, opts["goal_speed"], True, opts["max_expansions"],
                                   opts["fallback_time"], opts["verify_plan"], opts["dominance"], {}, time.perf_counter())
            if not rest.ok:
                return failed
        def make(profiles, margin):
            brake = self._pieces(route, profiles, qg, lead)
            T1 = brake[-1].t0 + brake[-1].duration
            after = [] if rest is None else [replace(p, t0=p.t0 + T1, entry="stop" if i == 0 else p.entry)
                                             for i, p in enumerate(rest.pieces)]
            method = "stop, then " + ("empty" if rest is None else rest.method)
            return self._finish(brake + after, None, q, qT, dq, checker, dt, timings, t0, margin, method,
                                opts["verify_plan"])
        plan = self._with_margins(route, sd0, qg, (0.0, 0.0), make)
        return failed if plan is None else plan

    def route_duration(self, plan: Plan, margin: float = 0.0, stop_at_switches: bool = False) -> float | None:
        """The time-optimal duration of ``plan``'s own route (with ``margin``; stopping at every switch if
        ``stop_at_switches``); None if the route cannot be traversed so. For plans from rest only."""
        from .search import RouteStep
        if not plan.ok or not plan.pieces or plan.pieces[0].entry != "start":
            return None
        qg = QueryGraph(self.library.graph)
        route = []
        for k, p in enumerate(plan.pieces):
            if not isinstance(p.primitive, (int, np.integer)):
                qg.paths[p.primitive] = (p.path, [0.0, 1.0])
                qg.grids[p.primitive] = p.profile.ras.plane.s
            ratio = p.ratio if k == 0 or p.entry == "continue" or not stop_at_switches else None
            route.append(RouteStep(p.primitive, p.s0, p.s1, 1.0 if k == 0 else ratio))
        timed = self.search.exact(tuple(route), 0.0, qg, margin)
        return None if timed is None else timed[0]

    # ----------------------------------------------------------------- the pipeline
    def _plan_from(self, q0, moving, qT, scene, checker, dt, goal_speed, fallback, max_expansions,
                   fallback_time, verify_plan, dominance, timings, t_start, start_velocity=None,
                   direct: bool = True, lead=None, start_q=None,
                   use_library: bool = True, prefer_direct: bool = True) -> Plan:
        names = tuple(self.robot.joint_names)
        gs = _goal_speed(goal_speed)
        if moving is None and np.max(np.abs(q0 - qT)) <= 1e-12:
            return _empty_plan(self.robot, q0, dt, timings, t_start)
        if moving is None and direct and prefer_direct:
            plan = self._direct(q0, qT, checker, dt, gs, timings, t_start, verify_plan)
            if plan is not None:
                return plan
        qg = QueryGraph(self.library.graph)
        start_speed = 0.0
        if moving is not None:
            current, sd0, grid = moving
            if not checker.path_valid(current, self.resolution):
                raise InfeasibleError("the rest of the current piece collides with the new scene: stop first")
            seg = grid_segment_data(self.robot, current, grid, n_starts=self.library.params["n_starts"])
            qg.grids["current"] = grid
            qg.paths["current"] = (current, [0.0, 1.0])
            prefix_end = ("current", 1.0)
            qe = current(1.0)
            qg.q[START], qg.q[prefix_end] = q0, qe
            qg.add_edge(START, prefix_end, kind="segment", primitive="current", segment=seg)
            start_speed = sd0
            sub = QueryGraph(self.library.graph)      # attach from the end of the current piece
            added_sub = attach(sub, self.library, self.robot, self.index, qe, qT, self.attach_k,
                               start_dq=current(1.0, 1), checker=checker, resolution=self.resolution)
            for u, edges in sub.extra.items():
                for v, d in edges:
                    qg.add_edge(prefix_end if u == START else u, v, **d)
            qg.q.update({n: x for n, x in sub.q.items() if n != START})
            qg.paths.update(sub.paths)
            # or leave the current piece right away, along its direction (at speed): to the goal directly
            # or to the library
            now = attach(qg, self.library, self.robot, self.index, q0, qT, self.attach_k, start_dq=current(0.0, 1),
                         checker=checker, resolution=self.resolution, goal_side=False, tag="now-")
            added_sub.update(now)
            # switches from the end of the current piece onto the library at that configuration
            i = int(self.index.dep_tree.query(qe)[1])
            if np.max(np.abs(self.index.dep_q[i] - qe)) <= 1e-9:
                for node, _ in self.index.dep_nodes[i]:
                    r = tangent_ratio(current(1.0, 1), self.library.primitives[node[0]](node[1], 1))
                    qg.add_edge(prefix_end, node, kind="switch", ratio=r, at_speed=r is not None)
            added = {name: kind for name, kind in added_sub.items()}
        else:
            added = attach(qg, self.library, self.robot, self.index, q0, qT, self.attach_k, direct=direct,
                           checker=checker, resolution=self.resolution)
        kinds = set(added.values())
        if use_library and self.bridge_time > 0 and "direct" not in kinds:
            for side, q in (("start", q0), ("goal", qT)):
                if side not in kinds and not (side == "start" and moving is not None):
                    added.update(bridge(qg, self.library, self.robot, self.index, checker, q, side,
                                        time_limit=self.bridge_time, resolution=self.resolution))
        timings["attach"] = time.perf_counter() - t_start - sum(timings.values())
        valid_query: dict = {name: True for name in added}
        valid_query["current"] = True

        def validate(pid) -> bool:                      # lazy collision checking, cached per scene
            if pid in qg.paths:
                if pid not in valid_query:
                    valid_query[pid] = bool(checker.path_valid(qg.paths[pid][0], self.resolution))
                return valid_query[pid]
            return self.primitive_valid(pid, scene)

        known = self.validity(scene)
        qg.blocked.update(pid for pid, ok in known.items() if not ok)
        verified, last_reason = None, None
        rp = None
        t = time.perf_counter()
        for _ in range(3 if use_library else 0):   # again if routes were pruned by labels later blocked
            n_blocked = len(qg.blocked)
            try:
                rp = self.search.search(START, GOAL, start_speed, qg=qg, max_expansions=max_expansions,
                                        dominance=dominance, goal_speed=gs, validate=validate)
                break
            except InfeasibleError as exc:
                last_reason = str(exc)
                if len(qg.blocked) == n_blocked or "expansions" in last_reason:
                    break
        timings["search"] = time.perf_counter() - t
        if rp is not None:
            route, profiles = rp.route, rp.profiles
            method = "direct" if [s.primitive for s in route] == ["direct"] else "library"
            def make(profiles, margin):
                return self._finish(self._pieces(route, profiles, qg, lead), rp,
                                    q0 if start_q is None else start_q, qT, start_velocity, checker, dt,
                                    timings, t_start, margin, method, verify_plan, at_rest=gs == (0.0, 0.0))
            plan = self._with_margins(route, start_speed, qg, gs, make, profiles)
            if plan.ok:
                return plan
            verified = plan
        if fallback and moving is None:
            fb = self._fallback(q0, qT, checker, dt, timings, t_start, fallback_time, verify_plan)
            if fb.ok or verified is None:
                return fb
        if verified is not None:
            return verified
        return Plan(False, last_reason or "no route", names, q0, qT, timings=_done(timings, t_start))

    def _direct(self, q0, qT, checker, dt, gs, timings, t_start, verify_plan) -> Plan | None:
        """The straight line from start to goal, when it is collision-free: the shortest path in joint
        space, taken without searching the library (``prefer_direct=False`` searches anyway)."""
        from pathgraph.path import HermitePath
        from .search import RouteStep
        t = time.perf_counter()
        line = HermitePath(q0, qT, qT - q0, qT - q0)
        free = checker.path_valid(line, self.resolution)
        timings["attach"] = time.perf_counter() - t
        if not free:
            return None
        qg = QueryGraph(self.library.graph)
        qg.paths["direct"] = (line, [0.0, 1.0])
        route = (RouteStep("direct", 0.0, 1.0, 1.0),)

        def make(profiles, margin):
            return self._finish(self._pieces(route, profiles, qg), None, q0, qT, None, checker, dt, timings,
                                t_start, margin, "direct", verify_plan, at_rest=gs == (0.0, 0.0))
        plan = self._with_margins(route, 0.0, qg, gs, make)
        return plan if plan is not None and plan.ok else None

    def _long_grid(self, path) -> np.ndarray:
        """The exact pass's grid for a path made at query time: as fine per radian as a library primitive's."""
        from pathgraph.sets import make_grid
        return make_grid(_grid_steps(path.length(), self.library.params["n_grid"] * self.search.refine))

    def _with_margins(self, route, start_speed, qg, gs, make, profiles=None) -> Plan | None:
        """Time ``route`` and certify it, raising the margin until the verifier passes the limits between
        samples: margin' = 1 - (1 - margin) / (worst value/limit) + 0.1 %, at most MARGIN_TRIALS times.
        ``make(profiles, margin) -> Plan``; None if the route cannot be timed at all."""
        margin, plan = 0.0, None
        for _ in range(MARGIN_TRIALS):
            if profiles is None or margin > 0:
                timed = self.search.exact(route, start_speed, qg, margin, gs)
                if timed is None:
                    return plan
                profiles = timed[1]
            plan = make(profiles, margin)
            if plan.ok or not _limit_failure(plan.certificate):
                return plan
            worst = max(plan.certificate.checks[k]["value"] for k in DYNAMIC_LIMITS if k in plan.certificate.checks)
            margin = min(MAX_MARGIN, max(margin + 0.002, 1.0 - (1.0 - margin) / worst + 0.001))
        return plan

    def _pieces(self, route, profiles, qg, lead=None) -> list[Piece]:
        """Timed pieces of a route (after the ``lead`` piece of a retargeted plan, if any)."""
        pieces, t = ([], 0.0) if lead is None else ([lead], lead.t0 + lead.duration)
        for k, (step, prof) in enumerate(zip(route, profiles)):
            path = qg.paths[step.primitive][0] if step.primitive in qg.paths else self.library.primitives[step.primitive]
            entry = ("start" if lead is None else "continue") if k == 0 else ("stop" if step.ratio is None else
                                            "continue" if route[k - 1].primitive == step.primitive else "at-speed")
            pieces.append(Piece(step.primitive, path, prof, t, entry, step.ratio))
            t += prof.duration
        return pieces

    def _finish(self, pieces, rp, q0, qT, v0, checker, dt, timings, t_start, margin, method, verify_plan,
                at_rest: bool = True) -> Plan:
        t = time.perf_counter()
        traj = sample_pieces(self.robot, pieces, dt)
        timings["trajectory"] = time.perf_counter() - t
        t = time.perf_counter()
        cert = None
        if verify_plan:
            from pathgraph.plan import Motion
            cert = verify(self.robot, Motion(tuple(pieces)), checker=checker, start=q0, goal=qT,
                          start_velocity=np.zeros_like(q0) if v0 is None else v0,
                          goal_velocity=np.zeros_like(qT) if at_rest else None, samples=traj,
                          resolution=self.resolution)
        timings["verify"] = time.perf_counter() - t
        ok = cert is None or cert.passed
        info = {"margin": margin, "expanded": getattr(rp, "expanded", 0), "pruned": getattr(rp, "pruned", 0),
                "switches_at_speed": sum(p.entry == "at-speed" for p in pieces),
                "stops": sum(p.entry == "stop" for p in pieces)}
        return Plan(ok, None if ok else f"the verifier rejected the plan: {cert.reason}", tuple(self.robot.joint_names),
                    q0, qT, tuple(pieces), traj, tuple(ActuationLaw(p.profile.ras) for p in pieces), cert, method,
                    dt, _done(timings, t_start), info)

    def _fallback(self, q0, qT, checker, dt, timings, t_start, time_limit, verify_plan) -> Plan:
        """RRTConnect, smoothed inside the checked region, timed with the reach-avoid machinery."""
        from .rrt import rrt_connect, smooth_path
        t = time.perf_counter()
        names = tuple(self.robot.joint_names)
        try:
            waypoints = rrt_connect(self.robot, checker, q0, qT, time_limit=time_limit, resolution=self.resolution)
        except InfeasibleError as exc:
            return Plan(False, f"no route in the library, and {exc}", names, q0, qT, method="fallback (RRTConnect)",
                        timings=_done(timings, t_start))
        try:
            path, smooth = smooth_path(waypoints, checker, self.resolution)
        except (InfeasibleError, InputError) as exc:      # RRTConnect's waypoints, not the caller's input
            return Plan(False, f"no route in the library, and the RRTConnect path cannot be smoothed: {exc}",
                        names, q0, qT, method="fallback (RRTConnect)", timings=_done(timings, t_start))
        timings["fallback"] = time.perf_counter() - t
        qg = QueryGraph(self.library.graph)
        from .search import RouteStep
        if smooth:
            qg.paths["fallback"] = (path, [0.0, 1.0])
            qg.grids["fallback"] = self._long_grid(path)
            route = (RouteStep("fallback", 0.0, 1.0, 1.0),)
        else:
            route = []
            for k, piece in enumerate(path.pieces):
                qg.paths[f"fallback-{k}"] = (piece, [0.0, 1.0])
                qg.grids[f"fallback-{k}"] = self._long_grid(piece)
                route.append(RouteStep(f"fallback-{k}", 0.0, 1.0, 1.0 if k == 0 else None))
            route = tuple(route)

        def make(profiles, margin):
            return self._finish(self._pieces(route, profiles, qg), None, q0, qT, None, checker, dt, timings,
                                t_start, margin, "fallback (RRTConnect)", verify_plan)
        plan = self._with_margins(route, 0.0, qg, (0.0, 0.0), make)
        if plan is None:
            return Plan(False, "no route in the library, and the RRTConnect path cannot be timed within the "
                        "limits", names, q0, qT, method="fallback (RRTConnect)", timings=_done(timings, t_start))
        return plan


def _grid_steps(length: float, base: int) -> int:
    """Grid steps for a path of joint-space ``length`` rad: ``base`` per 1.5 rad (at least ``base``)."""
    return int(min(10 * base, base * max(1.0, np.ceil(length / 1.5))))


def _limit_failure(cert) -> bool:
    """The certificate failed on torque, velocity or acceleration only (a margin can cure that)."""
    return cert is not None and not cert.passed and all(
        v["passed"] for k, v in cert.checks.items() if k not in DYNAMIC_LIMITS)


def _done(timings: dict, t_start: float) -> dict:
    timings = dict(timings)
    timings["total"] = time.perf_counter() - t_start
    return timings


def _goal_speed(value) -> tuple[float, float]:
    lo, hi = speed_interval(value, "goal_speed")
    if not np.isfinite(hi):
        raise InputError(f"goal_speed must be finite, got ({lo}, {hi})")
    return lo, hi


def _empty_plan(robot, q, dt, timings, t_start) -> Plan:
    """Goal equal to start: a valid plan of one point, nothing to move."""
    from pathgraph.trajectory import Trajectory
    from pathgraph.verify import Certificate
    z = np.zeros((1, robot.dof))
    tau = robot.rnea(q[None], z, z)
    traj = Trajectory(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), q[None].copy(), z, z, tau,
                      tuple(robot.joint_names))
    ok = bool(np.all(np.abs(tau[0]) <= robot.torque_limit))
    cert = Certificate(ok, None if ok else "the robot cannot hold the start against gravity",
                       {"torque_limits": {"passed": ok, "value": float(np.max(np.abs(tau[0]) / robot.torque_limit)),
                                          "limit": 1.0}}, 1)
    return Plan(ok, cert.reason, tuple(robot.joint_names), q, q.copy(), (), traj, (), cert, "empty", dt,
                _done(timings, t_start))
