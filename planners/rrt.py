"""Geometric planning by RRTConnect on a pathgraph collision checker, and smoothing of its paths.

:func:`rrt_connect` plans in the robot's joint box (its position limits). On the ``"spheres"`` backend the
search is compiled over the sphere kernel (planners/connect.py), its path shortened by :func:`shortcut`
instead of OMPL's simplifier; on the others it is OMPL's RRTConnect with ``checker.is_valid`` as the state
validity callback. Motions are checked in one batched call each, ``checker.path_valid(LinearPath(a,
b), resolution)`` (:class:`_Motions`, an OMPL MotionValidator): not a Python callback per interpolated state,
and the same samples the result is checked against. Every segment of the result is still checked again with
``path_valid`` (a guard, for checkers whose verdicts could change between calls); a segment that fails is
planned again at a finer resolution and spliced in. Every returned segment passes
``checker.path_valid(LinearPath(a, b), resolution)``. OMPL's own resolution (a fraction of the joint box's
diagonal: ``resolution / extent``) is still set, for the planners that interpolate themselves.

Random numbers: OMPL seeds every generator it creates from one process-wide seed generator, which must
be seeded (``ou.RNG.setSeed``) before anything draws from it; once it has been used OMPL logs an error
("Random number generation already started") on the next ``setSeed``, but it still reseeds the
generator (measured with OMPL 2.0.1: the same seed then gives the same path). So ``seed=None`` seeds
OMPL once per process with :data:`DEFAULT_SEED` (a run of the same calls is reproducible), and an integer
``seed`` reseeds before the planner and simplifier are built (that call is reproducible whatever ran
before; the error message is silenced). Results stay reproducible as long as RRTConnect finds its path
and the simplifier converges within their time limits.

:func:`smooth_path` turns waypoints into a C² spline (:class:`~pathgraph.geometry.path.SplinePath`) that is
checked densely; where the spline cuts a corner into an obstacle, the waypoints near the collision are
densified along the polyline (segment midpoints) so the spline hugs it, a few rounds at most. Failing
that it returns the polyline itself, which has corners (the robot must stop at each).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from pathgraph._validate import finite_array, positive_number
from pathgraph.errors import InfeasibleError, InputError
from pathgraph.geometry.path import LinearPath, Path, PiecewisePath, SplinePath

__all__ = [
    "RRTResult",
    "OutOfTime",
    "plan_rrt_connect",
    "rrt_connect",
    "smooth_path",
    "shortcut",
    "polyline",
    "DEFAULT_SEED",
]

#: The seed OMPL gets on first use when no seed is given.
DEFAULT_SEED = 1
_SEEDED = False
_DUP_TOL = 1e-12  # consecutive waypoints closer than this (rad, max norm) are merged
_REPAIR_ROUNDS = 3  # re-planning rounds for segments that fail checker.path_valid
_REPAIR_TIME = 0.5  # s per re-planned segment
_MAX_REPAIRED = 8  # segments re-planned per call at most
_MAX_EXTENT_FRACTION = 0.5  # OMPL wants the fraction strictly below 1
SHORTCUT_ROUNDS = 40  # random shortcuts after the greedy pass, for the compiled RRTConnect's paths


@dataclass(frozen=True)
class RRTResult:
    """What :func:`plan_rrt_connect` found: ``waypoints`` (n, dof) from start to goal (simplified if asked),
    ``raw`` (RRTConnect's own path), and wall-clock seconds of the solve, the simplification and the
    final segment check; ``repaired`` counts segments planned again because ``path_valid`` rejected them."""

    waypoints: np.ndarray
    raw: np.ndarray
    solve_time: float
    simplify_time: float
    check_time: float
    repaired: int


# --------------------------------------------------------------------------- OMPL plumbing
@contextmanager
def _ompl_log(level):
    """OMPL's log level set to ``level`` (at most as verbose as it was) for the block."""
    old = ou.getLogLevel()
    ou.setLogLevel(max(level, old, key=lambda v: v.value))
    try:
        yield
    finally:
        ou.setLogLevel(old)


def _seed(seed: int | None) -> None:
    """Seed OMPL's seed generator: once per process with DEFAULT_SEED, or with ``seed`` now."""
    global _SEEDED
    if seed is None:
        if not _SEEDED:
            with _ompl_log(ou.LOG_NONE):  # someone else may have drawn already: OMPL would log
                ou.RNG.setSeed(DEFAULT_SEED)
            _SEEDED = True
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer or None, got {seed!r}")
    with _ompl_log(ou.LOG_NONE):  # "already started" is logged, the reseed still happens
        ou.RNG.setSeed(int(seed) % (2**32 - 1) + 1)  # OMPL ignores 0
    _SEEDED = True


def _endpoint(robot, checker, q, what: str) -> np.ndarray:
    """``q`` as a float array, or an InputError saying why it cannot start or end a plan."""
    q = finite_array(q, what, shape=(robot.dof,))
    if not checker.within_limits(q):
        lo, hi = np.asarray(robot.position_lower), np.asarray(robot.position_upper)
        bad = [
            f"{robot.joint_names[j]} = {q[j]:.6g} not in [{lo[j]:.6g}, {hi[j]:.6g}]"
            for j in range(robot.dof)
            if not (lo[j] - 1e-9 <= q[j] <= hi[j] + 1e-9)
        ]
        raise InputError(f"{what} configuration is outside the joint limits: {'; '.join(bad)}")
    if not checker.is_valid(q):
        pairs = checker.colliding_pairs(q)
        shown = ", ".join(f"{a} / {b}" for a, b in pairs[:4])
        if len(pairs) > 4:
            shown += f" and {len(pairs) - 4} more"
        raise InputError(f"{what} configuration is in collision: {shown or 'the checker rejects it'}")
    return q


def _check_pair(robot, checker) -> None:
    if not hasattr(checker, "is_valid") or not hasattr(checker, "path_valid"):
        raise InputError(f"checker must be a pathgraph collision checker, got {type(checker).__name__}")
    if checker.dof != robot.dof:
        raise InputError(f"checker has {checker.dof} joints, the robot has {robot.dof}")
    lo, hi = np.asarray(robot.position_lower), np.asarray(robot.position_upper)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        j = int(np.flatnonzero(~(np.isfinite(lo) & np.isfinite(hi)))[0])
        raise InputError(
            f"joint {robot.joint_names[j]} has no finite position limits: RRTConnect samples "
            "in the box of the joint limits"
        )


def _setup(robot, checker, a: np.ndarray, b: np.ndarray, resolution: float):
    """A SimpleSetup with RRTConnect from a to b in the joint box, motions checked every ``resolution``."""
    dof = robot.dof
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    for j in range(dof):
        bounds.setLow(j, float(robot.position_lower[j]))
        bounds.setHigh(j, float(robot.position_upper[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    is_valid = checker.is_valid
    ss.setStateValidityChecker(lambda s: is_valid(np.array(s[0:dof])))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(min(resolution / space.getMaximumExtent(), _MAX_EXTENT_FRACTION))
    si.setMotionValidator(_Motions(si, checker, dof, resolution))
    start, goal = space.allocState(), space.allocState()
    start[0:dof] = a.tolist()
    goal[0:dof] = b.tolist()
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    return ss


class _Motions(ob.MotionValidator):
    """OMPL's motion check as one batched call: ``checker.path_valid`` on the straight segment (its samples
    ``resolution`` rad apart in every joint, coarse-to-fine, in one compiled or pooled batch), instead of a
    Python callback per interpolated state. The motions RRTConnect and the simplifier accept are then the
    ones the result is checked against afterwards."""

    def __init__(self, si, checker, dof: int, resolution: float):
        super().__init__(si)
        self._path_valid, self._dof, self._resolution = checker.path_valid, dof, resolution

    def checkMotion(self, s1, s2, *last_valid) -> bool:
        if last_valid:  # the overload reporting the last valid state: no planner pathgraph runs calls it
            raise NotImplementedError("checkMotion with a last valid state")
        dof = self._dof
        return self._path_valid(LinearPath(np.array(s1[0:dof]), np.array(s2[0:dof])), self._resolution)


def _states(p, dof: int) -> np.ndarray:
    """The states (n, dof) of an OMPL PathGeometric."""
    return np.array([p.getState(i)[0:dof] for i in range(p.getStateCount())], dtype=float)


def _dedupe(w: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.max(np.abs(np.diff(w, axis=0)), axis=1) > _DUP_TOL])
    w = w[keep]
    return w if len(w) > 1 else np.vstack([w, w])


def _left(deadline: float | None, limit: float) -> float:
    """``limit`` seconds, or fewer if ``deadline`` (a perf_counter value) comes first (<= 0: none left)."""
    return limit if deadline is None else min(limit, deadline - time.perf_counter())


def _solve(
    robot,
    checker,
    a,
    b,
    time_limit: float,
    resolution: float,
    simplify: bool,
    simplify_time: float,
    deadline: float | None = None,
    seed: int | None = None,
    explore: float | None = None,
):
    """(raw waypoints, simplified waypoints, search s, simplification s); (None, None, ...) if none found.
    The compiled search checks its motions every ``explore`` rad (default ``EXPLORE * resolution``: the caller
    checks the result at ``resolution``); OMPL's every ``resolution``."""
    if getattr(checker, "backend", None) == "spheres" and hasattr(checker, "kernel"):
        from .connect import EXPLORE

        explore = EXPLORE * resolution if explore is None else explore
        return _solve_compiled(checker, a, b, time_limit, resolution, explore, simplify, simplify_time, deadline, seed)
    ss = _setup(robot, checker, a, b, resolution)
    t0 = time.perf_counter()
    ss.solve(time_limit)
    t1 = time.perf_counter()
    if not ss.haveExactSolutionPath():
        return None, None, t1 - t0, 0.0
    path = ss.getSolutionPath()
    raw = _states(path, robot.dof)
    simplify_time = _left(deadline, simplify_time)
    simplify = simplify and simplify_time > 0  # past the deadline: RRTConnect's own path
    if simplify:
        # under a deadline not one pass more than the time left (OMPL's default runs a whole pass first,
        # however long it takes: hundreds of motion checks)
        ss.getPathSimplifier().simplify(path, simplify_time, deadline is None)
    t2 = time.perf_counter()
    w = _states(path, robot.dof) if simplify else raw.copy()
    for arr in (raw, w):
        arr[0], arr[-1] = a, b  # OMPL's copies are exact, but be sure
    return _dedupe(raw), _dedupe(w), t1 - t0, t2 - t1


def _solve_compiled(
    checker, a, b, time_limit: float, resolution: float, explore: float, simplify: bool, simplify_time: float,
    deadline, seed,
):  # fmt: skip
    """:func:`_solve` by the compiled RRTConnect of planners/connect.py (the spheres backend; its trees grow
    with motions checked every ``explore`` rad), its path shortened by :func:`shortcut` at ``resolution``
    (greedy, then SHORTCUT_ROUNDS random tries; seeded) instead of OMPL's simplifier — as there, not once the
    deadline has passed during the search. Where the trees grow coarser than ``resolution``, a path they find
    with a segment that fails at ``resolution`` (a contact between their samples, where a gap is narrow) has
    that edge cut from its tree and the search goes on (planners/connect.py)."""
    from .connect import connect

    t0 = time.perf_counter()
    seed = DEFAULT_SEED if seed is None else int(seed)
    check = (lambda w: _bad_segments(checker, w, resolution)) if explore > resolution else None  # w's segments
    raw, _ = connect(checker, a, b, time_limit, explore, seed, bad_segments=check)
    if raw is not None:
        raw[0], raw[-1] = a, b
        raw = _dedupe(raw)
    t1 = time.perf_counter()
    if raw is None:
        return None, None, t1 - t0, 0.0
    simplify = simplify and _left(deadline, simplify_time) > 0  # past the deadline: the tree's own path
    w = shortcut(raw, checker, resolution, np.random.default_rng(0), SHORTCUT_ROUNDS) if simplify else raw.copy()
    return raw, _dedupe(w), t1 - t0, time.perf_counter() - t1


def _bad_segments(checker, w: np.ndarray, resolution: float) -> list[int]:
    ok = checker.paths_valid([LinearPath(w[k], w[k + 1]) for k in range(len(w) - 1)], resolution)
    return [int(k) for k in np.flatnonzero(~ok)]


# --------------------------------------------------------------------------- planning
def plan_rrt_connect(
    robot,
    checker,
    start,
    goal,
    time_limit: float = 1.0,
    resolution: float = 0.01,
    simplify: bool = True,
    simplify_time: float = 1.0,
    seed: int | None = None,
    deadline: float | None = None,
) -> RRTResult:
    """RRTConnect from ``start`` to ``goal`` with timings (see :func:`rrt_connect`)."""
    _check_pair(robot, checker)
    time_limit = positive_number(time_limit, "time_limit")
    resolution = positive_number(resolution, "resolution")
    simplify_time = positive_number(simplify_time, "simplify_time")
    if deadline is not None:
        deadline = float(deadline)
    a = _endpoint(robot, checker, start, "start")
    b = _endpoint(robot, checker, goal, "goal")
    _seed(seed)
    with _ompl_log(ou.LOG_WARN):
        raw, w, t_solve, t_simplify = _solve(
            robot, checker, a, b, time_limit, resolution, simplify, simplify_time, deadline, seed
        )
        if w is None:
            raise InfeasibleError(f"RRTConnect found no path within {time_limit:.3g} s")
        t0 = time.perf_counter()
        repaired = 0
        for _ in range(_REPAIR_ROUNDS):
            bad = _bad_segments(checker, w, resolution)
            if not bad:
                break
            if repaired + len(bad) > _MAX_REPAIRED:
                raise InfeasibleError(
                    f"RRTConnect's path has {len(bad)} segments that fail the collision check at "
                    f"resolution {resolution:g} rad although OMPL's motion check passed them "
                    f"({repaired} re-planned already)"
                )
            repair_time = _left(deadline, _REPAIR_TIME)
            if repair_time <= 0:
                raise InfeasibleError(
                    f"RRTConnect's path has {len(bad)} segments that fail the collision check at "
                    f"resolution {resolution:g} rad and no time is left to re-plan them"
                )
            pieces, last = [], 0
            for k in bad:  # plan each rejected segment again: OMPL 4x finer, the compiled search at resolution
                a, b, fine = w[k], w[k + 1], resolution / 4
                _, sub, _, _ = _solve(robot, checker, a, b, repair_time, fine, False, 1.0, explore=resolution)
                pieces.append(w[last:k])
                pieces.append(sub if sub is not None else w[k : k + 2])
                last = k + 2
                repaired += 1
            pieces.append(w[last:])
            w = _dedupe(np.vstack([p for p in pieces if len(p)]))
        else:
            if _bad_segments(checker, w, resolution):
                raise InfeasibleError(
                    f"RRTConnect's path has segments that fail the collision check at "
                    f"resolution {resolution:g} rad after {_REPAIR_ROUNDS} repair rounds"
                )
        t_check = time.perf_counter() - t0
    return RRTResult(w, raw, t_solve, t_simplify, t_check, repaired)


def rrt_connect(
    robot,
    checker,
    start,
    goal,
    time_limit: float = 1.0,
    resolution: float = 0.01,
    simplify: bool = True,
    simplify_time: float = 1.0,
    seed: int | None = None,
    deadline: float | None = None,
) -> np.ndarray:
    """Collision-free waypoints (n, dof) from ``start`` to ``goal`` found by OMPL's RRTConnect.

    Parameters
    ----------
    robot : Robot
        Its joint limits bound the sampling box.
    checker : CollisionChecker
        ``checker.is_valid`` is the state validity callback; ``checker.path_valid`` checks the result.
    start, goal : array (dof,)
        Must be valid: an InputError says which one is not, and whether it is outside the joint limits
        (which joints) or in collision (which pairs).
    time_limit : float
        Seconds RRTConnect may take; InfeasibleError if it finds no path in time.
    resolution : float
        Radians between checked configurations along every motion (converted to OMPL's fraction of the
        joint box's diagonal); every returned segment passes ``checker.path_valid`` at this resolution.
    simplify, simplify_time : bool, float
        Run OMPL's path simplifier (shortcuts, vertex reduction, B-spline smoothing) for at most
        ``simplify_time`` seconds; it usually converges in a few tens of milliseconds.
    seed : int, optional
        Reseed OMPL for this call (see the module doc); None seeds once per process.
    deadline : float, optional
        A ``time.perf_counter()`` value: simplification and the re-planning of rejected segments are cut
        short so as to end by then (the solve itself is bounded by ``time_limit``).
    """
    return plan_rrt_connect(
        robot, checker, start, goal, time_limit, resolution, simplify, simplify_time, seed, deadline
    ).waypoints


# --------------------------------------------------------------------------- smoothing
def polyline(waypoints) -> PiecewisePath:
    """The waypoints joined by straight segments, s shared in proportion to the segments' lengths."""
    w = _dedupe(finite_array(waypoints, "waypoints", ndim=2))
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if len(w) == 2 and seg[0] == 0.0:
        return PiecewisePath([LinearPath(w[0], w[1])], [0.0, 1.0])
    breaks = np.concatenate([[0.0], np.cumsum(seg) / seg.sum()])
    breaks[-1] = 1.0
    return PiecewisePath([LinearPath(p, q) for p, q in zip(w[:-1], w[1:])], breaks)


def _insert_midpoints(w: np.ndarray, segments: np.ndarray) -> np.ndarray:
    mids = 0.5 * (w[segments] + w[segments + 1])
    return np.insert(w, segments + 1, mids, axis=0)


def smooth_path(
    waypoints,
    checker,
    resolution: float = 0.01,
    max_rounds: int = 8,
    deadline: float | None = None,
    check_waypoints: bool = True,
) -> tuple[Path, bool]:
    """A collision-free curve through ``waypoints`` and whether it is smooth: ``(path, smooth)``.

    ``smooth=True``: a C² :class:`SplinePath` (chord-length knots) through the waypoints and the midpoints
    added near collisions; ``smooth=False``: the polyline (:func:`polyline`), whose corners need stops.
    Either passes ``checker.path_valid(path, resolution)``. Two waypoints give their straight segment
    (smooth). Raises InputError if a segment of the waypoints themselves fails the collision check (with
    ``check_waypoints=False`` they are not checked first: the curve's own checks still decide, and a
    polyline that fails is an InfeasibleError), and :class:`OutOfTime` (an InfeasibleError) when
    ``deadline`` (a perf_counter value) passes before a round.
    """
    w = _dedupe(finite_array(waypoints, "waypoints", ndim=2))
    if w.shape[1] != checker.dof:
        raise InputError(f"waypoints have {w.shape[1]} columns, the checker's robot has {checker.dof} joints")
    resolution = positive_number(resolution, "resolution")
    if isinstance(max_rounds, bool) or not isinstance(max_rounds, (int, np.integer)) or max_rounds < 0:
        raise InputError(f"max_rounds must be a non-negative integer, got {max_rounds!r}")
    _in_time(deadline)
    bad = _bad_segments(checker, w, resolution) if check_waypoints or len(w) == 2 else []
    if bad:
        raise InputError(
            f"waypoint segment {bad[0]} (of {len(w) - 1}) is not collision-free at resolution "
            f"{resolution:g} rad: no curve along these waypoints is"
        )
    if len(w) == 2:
        return LinearPath(w[0], w[1]), True
    for _ in range(max_rounds + 1):
        _in_time(deadline)
        spline = SplinePath(w)
        s = checker.path_samples(spline, resolution)
        ok = checker.valid_many(spline(s))
        if ok.all():
            return spline, True
        k = np.clip(np.searchsorted(spline.knots, s[~ok], side="right") - 1, 0, len(w) - 2)
        near = np.unique(np.clip(np.concatenate([k - 1, k, k + 1]), 0, len(w) - 2))
        w = _insert_midpoints(w, near)
    line = polyline(waypoints)
    if not checker.path_valid(line, resolution):  # every segment passed alone; only sampling differs
        raise InfeasibleError(
            f"neither a spline nor the polyline through the waypoints passes the collision "
            f"check at resolution {resolution:g} rad"
        )
    return line, False


class OutOfTime(InfeasibleError):
    """The deadline given to :func:`smooth_path` passed before it found a curve."""


def _in_time(deadline: float | None) -> None:
    if deadline is not None and time.perf_counter() >= deadline:
        raise OutOfTime("the deadline passed while smoothing the path")


def shortcut(
    waypoints: np.ndarray, checker, resolution: float, rng: np.random.Generator | None = None, rounds: int = 0
) -> np.ndarray:
    """Shortcutting that does not depend on the clock (unlike OMPL's simplifier): greedily from the start,
    the farthest of the waypoints n-1, then halfway, a quarter of the way, ... that a free straight line
    reaches (O(log n) checks a step); then ``rounds`` random shortcuts drawn from ``rng``, joined where the
    straight line is free. On the spheres backend both passes run compiled over its kernel
    (planners/connect.py ``shortcut_indices``, numba's generator seeded from ``rng``), a line with a sample
    only coal could decide left untaken; elsewhere each line is a ``checker.path_valid`` call."""
    if getattr(checker, "backend", None) == "spheres" and hasattr(checker, "kernel"):
        from .connect import shortcut_indices

        seed = 0 if rng is None else int(rng.integers(2**31 - 1))
        W = np.asarray(waypoints, dtype=float)
        return W[shortcut_indices(checker, W, resolution, rounds, seed)]
    n = len(waypoints)
    w, i = [waypoints[0]], 0
    while i < n - 1:
        tries, gap = [], n - 1 - i
        while gap >= 1:
            tries.append(i + gap)
            gap //= 2
        j = next(
            j for j in tries if j == i + 1 or checker.path_valid(LinearPath(waypoints[i], waypoints[j]), resolution)
        )
        w.append(waypoints[j])
        i = j
    for _ in range(rounds):
        if len(w) < 3:
            break
        i, j = sorted(int(x) for x in rng.choice(len(w), 2, replace=False))
        if j - i >= 2 and checker.path_valid(LinearPath(w[i], w[j]), resolution):
            w = w[: i + 1] + w[j:]
    return np.array(w)
