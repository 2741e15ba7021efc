"""The independent check of a motion (docs/DESIGN.md, decision 6): the planner proposes, this disposes.

It knows nothing of phase planes, sets or profiles. It takes the motion as a function of time — q(t),
q̇(t), q̈(t) — and checks, densely in time: joint position, velocity and acceleration limits; torques
recomputed with pinocchio's rnea on (q, q̇, q̈) against the torque limits; q and q̇ continuous at every
join between pieces; the start and goal states; the sampled trajectory equal to the motion at its sample
times and ending exactly at the goal; where the robot has jerk limits, q̈ differenced between the robot's
1 ms command ticks against them (what a controller such as libfranka's accepts); and collision at a fine
joint-space resolution (consecutive checked
configurations at most ``resolution`` rad apart in every joint).

Collisions are checked on geometry of the verifier's own: :func:`verifier_robot` reads the robot's URDF
``<collision>`` elements and mesh files again (pathgraph/geometry/meshes.py, no pinocchio or assimp mesh
loader) and the verifier builds its checkers on that model (:func:`verifier_checker`). It never receives the
planner's checker; the certificate names the geometry it checked (``collision_geometry``: digest, reader).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from pathgraph.errors import InputError
from pathgraph.plans.jerk import COMMAND_DT, command_rate_ratios

#: Relative slack on every limit (round-off of the arithmetic, not of the discretisation).
LIMIT_TOLERANCE = 1e-6
#: The default collision check (``collision=None``) proves the motion continuously with at most this many
#: margin queries per configuration the sampled check would test (and at least CONTINUOUS_MIN_QUERIES);
#: where that is not enough — long stretches within a millimetre or so of an obstacle — the motion is
#: checked by sampling instead, and the certificate says so (``collision_guarantee: "sampled"``, the reason
#: in ``checks["collision"]["continuous_reason"]``). A clearance below the floor fails the certificate.
#: 4 since the separation bounds (pathgraph/geometry/separation.py) answer margin queries in a few µs, a
#: fifth of a sampled check's coal query or less (one-off, bookshelf_small 0054's fallback plans: 2,055-2,203
#: queries, ~10 ms, where the budget of 2 allowed 1,910 and sampling took 2,590 coal checks).
CONTINUOUS_BUDGET = 4.0
CONTINUOUS_MIN_QUERIES = 500
#: Checkers the verifier keeps per thread (one per scene and backend; least recently used dropped).
_CHECKERS_KEPT = 8
_VERIFIER_ROBOTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_VERIFIER_LOCK = threading.Lock()
_LOCAL = threading.local()


def verifier_robot(robot):
    """``robot`` with the collision geometry its files give, read on the verifier's own path: every URDF
    ``<collision>`` built by :func:`pathgraph.geometry.meshes.independent_collision_model` (the text OBJ,
    numpy STL and pycollada DAE readers; no pinocchio geometry loader). A robot without source files
    (built from a GeometryModel) is returned as it is; the certificate's ``collision_geometry`` says so.
    Computed once per robot."""
    src = getattr(robot, "collision_sources", None)
    if src is None or robot.collision_model is None:
        return robot
    with _VERIFIER_LOCK:
        got = _VERIFIER_ROBOTS.get(robot)
        if got is None:
            from pathgraph.geometry.meshes import independent_collision_model

            gm = independent_collision_model(robot.model, src.urdf, src.package_dirs)
            got = _VERIFIER_ROBOTS[robot] = robot.with_limits(collision_model=gm, collision_sources=src)
    return got


def verifier_checker(robot, scene=None, backend: str = "coal"):
    """A collision checker of ``scene`` on :func:`verifier_robot`'s geometry, kept per thread (checkers are
    not thread-safe): what :func:`verify` checks collisions with, and the reference checker of benchmarks."""
    from pathgraph.geometry.collision import make_checker
    from pathgraph.geometry.scene import Scene

    scene = Scene.empty() if scene is None else scene
    if not isinstance(scene, Scene):
        raise InputError(f"scene must be a pathgraph Scene (or None), got {type(scene).__name__}")
    vrobot = verifier_robot(robot)
    cache = getattr(_LOCAL, "checkers", None)
    if cache is None:
        cache = _LOCAL.checkers = OrderedDict()
    key = (id(vrobot), scene.digest(), backend)
    got = cache.get(key)
    if got is None or got[0] is not vrobot:
        got = cache[key] = (vrobot, make_checker(vrobot, scene, backend))
        while len(cache) > _CHECKERS_KEPT:
            cache.popitem(last=False)
    cache.move_to_end(key)
    return got[1]


def _geometry(robot) -> dict | None:
    info = robot.collision_geometry() if getattr(robot, "collision_model", None) is not None else None
    return None if info is None else {"digest": info["digest"], "reader": info["reader"]}


@dataclass(frozen=True)
class Certificate:
    """What the verifier checked and found. ``passed`` only if every check passed."""

    passed: bool
    reason: str | None
    checks: dict = field(default_factory=dict)  # name -> {"passed", "value", "limit", ...}
    samples: int = 0  # dense time samples of the dynamics checks
    collision_checks: int = 0
    resolution: float = 0.0
    tolerance: float = LIMIT_TOLERANCE
    collision_guarantee: str | None = None  # "continuous", "sampled", or None (not checked)
    min_clearance: float | None = None  # m, proven at the query points (continuous only)
    collision_geometry: dict | None = None  # {"digest", "reader"} of the geometry checked (None: not checked)

    def to_dict(self) -> dict:
        return {
            "passed": self.passed,
            "reason": self.reason,
            "checks": self.checks,
            "samples": self.samples,
            "collision_checks": self.collision_checks,
            "resolution": self.resolution,
            "tolerance": self.tolerance,
            "collision_guarantee": self.collision_guarantee,
            "min_clearance": self.min_clearance,
            "collision_geometry": self.collision_geometry,
            "verifier": "pathgraph.plans.verify (pinocchio rnea, "
            f"{'continuous' if self.collision_guarantee == 'continuous' else 'dense'} collision)",
        }


def _dense_times(duration: float, step: float, extra) -> np.ndarray:
    n = max(int(np.ceil(duration / step)), 1)
    t = np.concatenate([np.linspace(0.0, duration, n + 1), np.asarray(extra, float).reshape(-1)])
    return np.unique(np.clip(t, 0.0, duration))


def verify(
    robot,
    motion,
    *,
    scene=None,
    collision_backend: str = "coal",
    checker=None,
    start=None,
    goal=None,
    start_velocity=None,
    goal_velocity=None,
    samples=None,
    step: float = 0.0025,
    resolution: float = 0.01,
    tolerance: float = LIMIT_TOLERANCE,
    continuity_tol: float = 1e-6,
    collision: str | None = None,
    floor: float | None = None,
    command_dt: float = COMMAND_DT,
    fail_fast: bool = False,
) -> Certificate:
    """Check ``motion`` for ``robot``.

    ``motion`` has ``duration``, ``state(t) -> (q, q̇, q̈)`` for an array of times (inside a piece; at a
    join the later piece) and ``joins() -> [(t, q⁻, q̇⁻, q⁺, q̇⁺)]`` (the two pieces' states at each join).
    ``samples``: the sampled trajectory handed to the user (t, q, dq), checked against the motion.
    ``scene``: the obstacles (a Scene; ``Scene.empty()`` for self-collision only); None skips the collision
    check. Collisions are checked by :func:`verifier_checker` on the robot's geometry read again from its
    files (``collision_backend`` "coal", or "fcl": sampled only); ``checker`` is refused (the verifier never
    takes the planner's). ``collision``: ``"continuous"`` — every configuration the motion visits (each
    piece's path over [s0, s1], whatever the timing) is proven free by ``path_clearance`` (``floor`` m,
    default the checker's); ``"sampled"`` — q(t) checked at configurations at most ``resolution`` rad apart;
    None (default): continuous when the checker and every piece's path support it and the proof takes at most
    CONTINUOUS_BUDGET queries per sampled configuration (else sampled; ``checks["collision"]`` says why),
    sampled otherwise. The certificate records which (``collision_guarantee``) and the smallest clearance
    proven. Where the robot has jerk limits, q̈ is sampled every ``command_dt`` (the robot's command
    period, 1 ms; the last tick at the end) and its finite differences are checked against them
    (``checks["jerk_limits"]``; the same relative ``tolerance`` as every limit). ``fail_fast``: when a
    limit, continuity, endpoint or sample check has failed, the collision check is not made (the certificate
    fails all the same; ``checks`` has no "collision" and ``collision_guarantee`` is None) — for a planner's
    candidate that it times again with a margin when a limit fails.
    """
    if collision not in (None, "continuous", "sampled"):
        raise InputError(f"collision must be 'continuous', 'sampled' or None, got {collision!r}")
    if checker is not None:
        raise InputError(
            "verify() checks collisions on geometry it reads from the robot's files itself: pass scene=, not a checker"
        )
    if collision_backend not in ("coal", "fcl"):
        raise InputError(f"collision_backend must be 'coal' or 'fcl', got {collision_backend!r}")
    checker = None if scene is None else verifier_checker(robot, scene, collision_backend)
    checks: dict = {}
    failures: list[str] = []

    def record(name, ok, value, limit, detail=None, at=None):
        checks[name] = {"passed": bool(ok), "value": float(value), "limit": float(limit)}
        if at is not None and not ok:
            checks[name]["t"] = float(at)  # where it fails first (or worst)
        if not ok:
            failures.append(detail or f"{name}: {value:.6g} exceeds {limit:.6g}")

    T = float(motion.duration)
    if not np.isfinite(T) or T < 0:
        return Certificate(False, f"duration {T} is not finite and non-negative")
    extra = [] if samples is None else samples.t
    joins = motion.joins()
    extra = np.concatenate([np.asarray(extra, float), [j[0] for j in joins]]) if joins else extra
    t = _dense_times(T, step, extra)
    q, dq, ddq = motion.state(t)
    finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq)))
    record("finite", finite, 0.0 if finite else 1.0, 0.0, "the motion has non-finite values")
    if not finite:
        return Certificate(False, failures[0], checks, t.size, 0, resolution, tolerance)
    lo, hi = robot.position_lower, robot.position_upper
    over = np.max(np.maximum(lo - q, q - hi))
    record("position_limits", over <= 1e-9, over, 0.0, f"joint position outside its limits by {over:.3g} rad")
    tau = robot.rnea(q, dq, ddq)
    names = ["torque", "velocity"]
    # torque: |τ - mid| / half-width of [lower, upper] (Robot.torque_ratio), <= 1 exactly inside the bounds
    # (|τ| / τmax for symmetric bounds), so a bound that excludes zero torque is checked on its own side
    vals = [robot.torque_ratio(tau), np.abs(dq) / robot.velocity_limit]
    if robot.acceleration_limit is not None:
        names.append("acceleration")
        vals.append(np.abs(ddq) / robot.acceleration_limit)
    # at the robot's command rate (where it has jerk limits): q̈ every command_dt, also samples of the
    # acceleration check
    rate = (
        command_rate_ratios(robot, motion, command_dt)
        if getattr(robot, "jerk_limit", None) is not None and T > 0
        else None
    )
    for name, ratio in zip(names, vals):
        k = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        r, at = float(ratio[k]), float(t[k[0]])
        detail = f"{name} {r:.4f} x its limit at t = {at:.4f} s, joint {robot.joint_names[k[1]]}"
        if name == "torque" and not robot.torque_symmetric:
            lo, hi = robot.torque_bounds[0][k[1]], robot.torque_bounds[1][k[1]]
            detail = (
                f"torque {tau[k]:.4g} N·m outside [{lo:.4g}, {hi:.4g}] at t = {at:.4f} s, joint "
                f"{robot.joint_names[k[1]]} ({r:.4f} x the half-range from the middle)"
            )
        tick = rate["acceleration"] if rate is not None and name == "acceleration" else None
        if tick is not None and tick["value"] > r:
            r, at = tick["value"], tick["t"]
            detail = f"acceleration {r:.4f} x its limit at t = {at:.4f} s, joint {tick['joint']}"
        record(f"{name}_limits", r <= 1.0 + tolerance, r, 1.0 + tolerance, detail, at=at)
    # q̈ changes between command ticks within jerk limit x command_dt
    if rate is not None:
        j = rate["jerk"]
        if j is not None:
            record(
                "jerk_limits",
                j["value"] <= 1.0 + tolerance,
                j["value"],
                1.0 + tolerance,
                f"jerk {j['value']:.4f} x its limit at t = {j['t']:.4f} s, joint {j['joint']} (q̈ "
                f"differenced between {command_dt * 1e3:g} ms command ticks)",
                at=j["t"],
            )
            checks["jerk_limits"].update(
                {
                    "command_dt": command_dt,
                    "ticks": rate["ticks"],
                    "method": "finite differences of q̈ between command ticks",
                }
            )
    # joins: q and q̇ continuous where one piece hands over to the next
    worst_q = worst_v = 0.0
    for tj, qa, va, qb, vb in joins:
        worst_q = max(worst_q, float(np.max(np.abs(qa - qb))))
        worst_v = max(worst_v, float(np.max(np.abs(va - vb))))
    record(
        "continuity_q", worst_q <= continuity_tol, worst_q, continuity_tol, f"q jumps by {worst_q:.3g} rad at a switch"
    )
    record(
        "continuity_dq",
        worst_v <= continuity_tol * 10,
        worst_v,
        continuity_tol * 10,
        f"q̇ jumps by {worst_v:.3g} rad/s at a switch",
    )
    # start and goal
    q0, v0, qT, vT = q[:1], dq[:1], q[-1:], dq[-1:]  # the dense times run from 0 to T
    for name, target, actual in (("start", start, q0[0]), ("goal", goal, qT[0])):
        if target is not None:
            err = float(np.max(np.abs(actual - np.asarray(target, float))))
            record(
                f"{name}_position",
                err <= continuity_tol,
                err,
                continuity_tol,
                f"the motion {'starts' if name == 'start' else 'ends'} {err:.3g} rad from the {name}",
            )
    for name, target, actual in (("start", start_velocity, v0[0]), ("goal", goal_velocity, vT[0])):
        if target is not None:
            err = float(np.max(np.abs(actual - np.asarray(target, float))))
            record(
                f"{name}_velocity",
                err <= continuity_tol * 10,
                err,
                continuity_tol * 10,
                f"the {name} velocity is off by {err:.3g} rad/s",
            )
    # the samples handed out are the motion, and end at the goal
    if samples is not None and len(samples.t):
        st = np.asarray(samples.t, float)
        at = np.minimum(np.searchsorted(t, st), t.size - 1)  # the sample times are dense times
        if np.array_equal(t[at], st):
            sq, sv = q[at], dq[at]
        else:
            sq, sv, _ = motion.state(st)
        err = float(max(np.max(np.abs(sq - samples.q)), np.max(np.abs(sv - samples.dq))))
        record(
            "samples",
            err <= continuity_tol and abs(samples.t[-1] - T) <= 1e-9,
            err,
            continuity_tol,
            f"the sampled trajectory differs from the motion by {err:.3g}",
        )
    # collision, along the motion as executed
    n_checks, guarantee, clearance = 0, None, None
    if fail_fast and failures:
        checker = None  # failed already: the collision check is not made (checks["collision"] absent)
    if checker is not None and T == 0:
        guarantee = "sampled"  # a motion that stays at one configuration: that configuration is checked
    elif checker is not None:
        possible = _continuous_ok(checker, motion)
        guarantee = collision or ("continuous" if possible else "sampled")
        if guarantee == "continuous" and not possible:
            raise InputError(
                "collision='continuous' needs collision_backend='coal' and a motion of pieces "
                "whose paths are piecewise polynomials (pathgraph paths)"
            )
    fallback = None  # why the default mode went back to sampling
    if guarantee == "continuous":
        worst, fail = None, None
        budget = None
        if collision is None:  # default: no dearer than CONTINUOUS_BUDGET x the sampled check
            moved = np.ceil(np.max(np.abs(np.diff(q, axis=0)), axis=1) / resolution) if q.shape[0] > 1 else 0
            budget = max(CONTINUOUS_MIN_QUERIES, int(CONTINUOUS_BUDGET * (np.sum(moved) + 1)))
        for piece in motion.pieces:
            kw = {} if floor is None else {"floor": floor}
            if budget is not None:
                kw["max_queries"] = max(1, budget - n_checks)
            c = checker.path_clearance(piece.path, piece.s0, piece.s1, **kw)
            n_checks += c.queries
            if c.min_clearance is not None:
                worst = c.min_clearance if worst is None else min(worst, c.min_clearance)
            if not c.certified and fail is None:
                fail = (piece, c)
            if fail is not None and budget is not None:
                break
        clearance = worst
        if collision is None and fail is not None and fail[1].inconclusive:
            # no violation found, only too dear to prove between samples: checked by sampling instead
            fallback = {"continuous_reason": fail[1].reason, "continuous_queries": n_checks}
            guarantee, clearance = "sampled", None
    if guarantee == "continuous":
        at = None
        if fail is not None:
            piece, c = fail
            at = piece.t0
            if c.s is not None:  # the time the piece reaches s
                ts = piece.t0 + piece.profile.times()
                at = float(np.interp(c.s, piece.profile.s, ts))
        record(
            "collision",
            fail is None,
            0.0 if worst is None else worst,
            0.0,
            None
            if fail is None
            else f"collision not certified at t = {at:.4f} s (piece {fail[0].primitive}): {fail[1].reason}",
            at=at,
        )
        checks["collision"]["guarantee"] = "continuous"
        checks["collision"]["queries"] = n_checks
    elif guarantee == "sampled":
        tc, qc = t, q
        for _ in range(4):  # subdivide until neighbours are within the resolution
            gaps = np.max(np.abs(np.diff(qc, axis=0)), axis=1)
            if gaps.size == 0 or gaps.max() <= resolution:
                break
            sub = np.maximum(np.ceil(gaps / resolution * 1.05).astype(int), 1)
            idx = np.repeat(np.arange(sub.size), sub)
            frac = (np.arange(idx.size) - np.repeat(np.cumsum(sub) - sub, sub)) / np.repeat(sub, sub)
            tc = np.append(tc[idx] + frac * (tc[idx + 1] - tc[idx]), T)
            qc = motion.state(tc)[0]
        ok = checker.valid_many(qc)
        n_checks = int(qc.shape[0])
        bad = np.flatnonzero(~ok)
        record(
            "collision",
            bad.size == 0,
            float(bad.size),
            0.0,
            None if bad.size == 0 else f"in collision (or outside the joint limits) at t = {tc[bad[0]]:.4f} s",
            at=tc[bad[0]] if bad.size else None,
        )
        gmax = float(np.max(np.abs(np.diff(qc, axis=0)))) if qc.shape[0] > 1 else 0.0
        record(
            "collision_resolution",
            gmax <= resolution * (1 + 1e-6),
            gmax,
            resolution,
            f"collision samples {gmax:.3g} rad apart, more than the resolution",
        )
        checks["collision"]["guarantee"] = "sampled"
        if fallback is not None:
            checks["collision"].update(fallback)
            n_checks += fallback["continuous_queries"]
    passed = not failures
    return Certificate(
        passed,
        None if passed else failures[0],
        checks,
        int(t.size),
        n_checks,
        resolution,
        tolerance,
        guarantee,
        clearance,
        _geometry(checker.robot) if guarantee is not None else None,
    )


def _continuous_ok(checker, motion) -> bool:
    """True if ``checker`` has a continuous check and every piece of ``motion`` a path it can bound."""
    from pathgraph.geometry.clearance import supports

    if not getattr(checker, "continuous", False) or not hasattr(checker, "path_clearance"):
        return False
    pieces = getattr(motion, "pieces", None)
    return bool(pieces) and all(hasattr(p, "path") and hasattr(p, "profile") and supports(p.path) for p in pieces)
