"""Collision checking of a :class:`~pathgraph.geometry.robot.Robot` in a :class:`~pathgraph.geometry.scene.Scene`.

Backends with one interface (:class:`CollisionChecker`; the third, ``"spheres"``, in sphere_checker.py):

* :class:`CoalChecker` (default, fast; pathgraph/geometry/coal_checker.py): the robot's geometry and its
  self pairs in a copy of its pinocchio GeometryModel (``pin.computeCollisions`` on a DynamicAABBTree
  broad-phase manager); the obstacles of a small scene (``PINOCCHIO_OBSTACLES``) in that model too, those
  of a larger one in a coal broad-phase manager of their own (built in time linear in their number),
  collided with the robot's placed objects by coal on pinocchio's shapes and requests.
* :class:`FclChecker` (reference; pathgraph/geometry/fcl_checker.py): the same geometry in python-fcl —
  robot meshes as ``fcl.BVHModel`` built from the vertices and triangles of the robot's collision meshes
  (the STL files in each GeometryObject's ``meshPath``, as coal's loader read them), primitives as
  ``fcl.Box`` / ``Cylinder`` / ``Sphere``; robot-vs-scene through two FCL broad-phase managers,
  self-collision over the pair list. It gives the same verdicts as coal (tested on thousands of
  configurations) and is several times slower.

What is checked
---------------
A configuration q is *valid* when it lies within the joint limits (to 1e-9 rad) and no checked pair of
geometries intersects. The checked pairs are

* self-collision: every pair of robot geometries, minus pairs attached to the same joint (rigidly
  connected, pinocchio's ``addAllCollisionPairs`` rule), minus the SRDF's ``disable_collisions`` pairs
  (``pin.removeCollisionPairs``), minus pairs of *adjacent links* (one link is the other's parent in the
  kinematic tree), whether or not the SRDF lists them;
* robot-vs-scene: every robot geometry (the fixed base included) against every obstacle.

Obstacles are not checked against each other. No padding or security margin is applied: touching at a
single point may go either way, by a margin of floating-point rounding.

Continuous checks
-----------------
``path_valid(path, resolution)`` checks samples ``resolution`` rad apart (``guarantee="sampled"``, the
default). ``path_clearance(path, s0, s1, floor)`` (coal backend, and :class:`SceneSetChecker` of
pathgraph/geometry/scene_set.py) proves every
configuration of a stretch free: collision queries with security margins on the convex hulls of the robot
meshes, and a bound on how far any point of the robot moves for the joint motion of the path between
queries (:mod:`pathgraph.geometry.clearance`); ``path_valid(..., guarantee="continuous")`` is its verdict. The
FCL checker has no continuous check.

Threads and pickling
--------------------
A checker holds pinocchio Data / GeometryData and FCL objects whose poses it rewrites on every call: it
is **not thread-safe**. Use one checker per thread (``checker.copy()``) or per process: checkers pickle
as (robot, scene, backend options) and are rebuilt on unpickling.
"""

from __future__ import annotations

import functools
import math
import weakref

import numpy as np
import pinocchio as pin

from pathgraph import _validate
from pathgraph._validate import finite_array, finite_number, optional_positive_int, positive_number
from pathgraph.geometry.clearance import (
    Clearance,
    MotionModel,
    cover_balls,
    pair_bound_matrix,
    polynomial_segments,
    range_bounds,
    speed_bounds,
    _shift,
)
from pathgraph.errors import InputError, PathError, RobotError
from pathgraph.geometry.path import HermitePath, LinearPath, PolynomialPath, polynomial_samples
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.scene import Scene
from pathgraph.geometry.separation import APART, UNDECIDED, SeparationBounds

__all__ = [
    "CollisionChecker",
    "CoalChecker",
    "FclChecker",
    "SceneSetChecker",
    "make_checker",
    "BACKENDS",
    "self_collision_pairs",
]

_LIMIT_TOL = 1e-9
_OBSTACLE_PREFIX = "obstacle:"
_INITIAL_INTERVALS = 32  # path sampling starts from this many equal steps in s (plus any knots)
_MAX_PATH_SAMPLES = 10_000_000
_FIRST_COLLISION_CHUNK = 256
_PARALLEL_MIN_BATCH = 64  # batches spread over threads from this many configurations (coal, spheres)
_S_INITIAL = np.linspace(0.0, 1.0, _INITIAL_INTERVALS + 1)
_S_INITIAL.flags.writeable = False
_COARSE_FIRST = 16  # path_valid: the coarsest samples checked alone first (the rest only if they are free)
_TOUCH = 1e-6  # m: pairs this close have their sign (collision or not) decided by the collision test
# continuous checks (path_clearance): margins tried from the top down, a factor apart, to the floor
CLEARANCE_TOP = 0.1  # m: largest margin tried (far from obstacles: the longest stretches)
CLEARANCE_FACTOR = 4.0  # each level's margin is the previous one's / this
CLEARANCE_FLOOR = 1e-4  # m: default floor; a stretch not provable above it is not certified
_PROBES = 8  # centres failing a margin above the floor checked for collision first (path_clearance's early end)
_CLEARANCE_SUBINTERVALS = 2  # speed bounds start on this many equal parts of each polynomial segment,
_CLEARANCE_INTERVAL_MOTION = 0.3  # or more, so that no part moves a joint more than about this (rad)
_CLEARANCE_SLACK = (0.99, 1e-6)  # a ball's motion bound stays below 0.99 M - 1e-6 m (round-off, GJK tol)
_MAX_CLEARANCE_QUERIES = 2_000_000
_MIN_FLOOR = 1e-5  # m: below this the slack would swallow the margin
GUARANTEES = ("sampled", "continuous")


# --------------------------------------------------------------------------- pair selection
def _body_frame(model: pin.Model, frame_id: int) -> int | None:
    """The BODY frame (link) a frame belongs to: itself, or the nearest BODY ancestor."""
    seen = set()
    f = int(frame_id)
    while f not in seen and 0 <= f < len(model.frames):
        seen.add(f)
        if model.frames[f].type == pin.FrameType.BODY:
            return f
        f = int(model.frames[f].parentFrame)
    return None


def _parent_link(model: pin.Model, body: int) -> int | None:
    """The link whose joint (moving or fixed) carries link ``body``: the next BODY frame up the frame tree."""
    parent = int(model.frames[body].parentFrame)
    return None if parent == body else _body_frame(model, parent)


def self_collision_pairs(robot: Robot) -> list[tuple[int, int]]:
    """Index pairs (i < j) into ``robot.collision_model`` checked for self-collision (see module doc)."""
    _validate.robot(robot)
    if robot.collision_model is None:
        raise RobotError(
            f"robot {robot.name!r} has no collision model (load it with Robot.from_example or "
            f"Robot.from_urdf(..., package_dirs=...))"
        )
    cache = _robot_cache(robot)  # a function of the robot alone: made once per robot (~1 ms), every checker's
    if "self_pairs" not in cache:
        cache["self_pairs"] = tuple(_self_pairs(robot))
    return list(cache["self_pairs"])


def _self_pairs(robot: Robot) -> list[tuple[int, int]]:
    model = robot.model
    gm = robot.collision_model.copy()
    gm.removeAllCollisionPairs()
    gm.addAllCollisionPairs()  # all pairs except those on the same joint
    if robot.srdf is not None:
        try:
            pin.removeCollisionPairs(model, gm, str(robot.srdf))
        except Exception as exc:  # pinocchio raises bare RuntimeError/ValueError
            raise RobotError(
                f"cannot read the disabled collision pairs of SRDF {robot.srdf}: "
                f"{str(exc).splitlines()[0] if str(exc) else exc}"
            ) from None
    links = [_body_frame(model, g.parentFrame) for g in gm.geometryObjects]
    parent = {b: _parent_link(model, b) for b in set(links) if b is not None}
    pairs = []
    for cp in gm.collisionPairs:
        i, j = sorted((int(cp.first), int(cp.second)))
        a, b = links[i], links[j]
        if a is not None and b is not None and (a == b or parent.get(a) == b or parent.get(b) == a):
            continue  # same or adjacent links
        if gm.geometryObjects[i].parentJoint == gm.geometryObjects[j].parentJoint:
            continue  # rigidly attached to each other
        pairs.append((i, j))
    return sorted(pairs)


# --------------------------------------------------------------------------- base class
@functools.lru_cache(maxsize=256)
def coarse_to_fine(n: int) -> np.ndarray:
    """The order (read-only, n indices) in which :meth:`CollisionChecker.path_valid` checks n samples: both
    endpoints, then every sample whose index has the largest power of two as its lowest bit (halves), then
    the next (quarters), ... A path through an obstacle is usually caught among the first few."""
    k = np.arange(n)
    low_bit = np.where(k == 0, 1 << 62, k & -k)
    low_bit[-1] = 1 << 62
    order = np.argsort(-low_bit, kind="stable")
    order.flags.writeable = False
    return order


class CollisionChecker:
    """Validity of configurations and paths of ``robot`` among the obstacles of ``scene``.

    Not thread-safe (holds pinocchio Data): use :meth:`copy` per thread. Picklable (rebuilt on load).

    Parameters
    ----------
    robot : Robot
        Needs a collision model (``Robot.from_example("panda")`` has one) and ideally an SRDF.
    scene : Scene, optional
        Obstacles in the robot base frame; ``None`` means no obstacles (self-collision and limits only).
    """

    backend = "base"

    def __init__(self, robot: Robot, scene: Scene | None = None):
        self.self_pairs = self_collision_pairs(robot)  # validates the robot
        if scene is None:
            scene = Scene.empty()
        if not isinstance(scene, Scene):
            raise InputError(f"scene must be a pathgraph Scene (or None), got {type(scene).__name__}")
        self.robot = robot
        self.scene = scene
        self.dof = robot.dof
        self._shape = (robot.dof,)
        self._lower = np.asarray(robot.position_lower) - _LIMIT_TOL
        self._upper = np.asarray(robot.position_upper) + _LIMIT_TOL
        self._robot_names = [g.name for g in robot.collision_model.geometryObjects]
        self._build()

    # ------------------------------------------------------------- backend hooks
    def _build(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _collides(self, q: np.ndarray) -> bool:  # pragma: no cover - abstract
        """True if q (validated, (dof,) float array) is in collision (self or scene)."""
        raise NotImplementedError

    def _colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _collides_many(self, Q: np.ndarray, mode: str = "all") -> np.ndarray:
        """Collision flags (n,) of the rows of Q (validated). ``mode``: "all" every flag exact; "first"
        flags exact up to the first True (later ones undefined); "any" only ``flags.any()`` meaningful.
        Serial here; backends may batch."""
        out = np.zeros(Q.shape[0], dtype=bool)
        for k in range(Q.shape[0]):
            out[k] = self._collides(np.ascontiguousarray(Q[k]))
            if mode != "all" and out[k]:
                break
        return out

    def _options(self) -> dict:
        return {}

    # ------------------------------------------------------------- configurations
    @property
    def pairs(self) -> list[tuple[str, str]]:
        """Names of every checked pair: robot geometries, obstacles as ``"obstacle:<name>"``."""
        names = self._robot_names
        out = [(names[i], names[j]) for i, j in self.self_pairs]
        out += [(n, _OBSTACLE_PREFIX + o.name) for o in self.scene for n in names]
        return out

    def _q(self, q) -> np.ndarray:
        return finite_array(q, "q", shape=(self.dof,))

    def within_limits(self, q) -> bool:
        """True if q lies within the joint limits (to 1e-9 rad)."""
        q = self._q(q)
        return bool(np.all(q >= self._lower) and np.all(q <= self._upper))

    def is_valid(self, q) -> bool:
        """True if q is within the joint limits and collision-free (self and scene).

        Raises InputError if q is not a finite array of ``dof`` numbers.
        """
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == self._shape and q.flags.c_contiguous):
            q = np.ascontiguousarray(self._q(q))
        if not ((q >= self._lower) & (q <= self._upper)).all():  # NaN fails both comparisons
            if not np.isfinite(q).all():
                self._q(q)  # raises the InputError
            return False
        return not self._collides(q)

    def valid_many(self, Q) -> np.ndarray:
        """Validity of each row of Q (n, dof) as a boolean array (n,)."""
        Q = finite_array(Q, "Q", ndim=2)
        if Q.shape[1] != self.dof:
            raise InputError(f"Q must have {self.dof} columns (one per joint), got shape {Q.shape}")
        ok = np.all((Q >= self._lower) & (Q <= self._upper), axis=1)
        rows = np.flatnonzero(ok)
        if rows.size:
            ok[rows] = ~self._collides_many(Q[rows])
        return ok

    def colliding_pairs(self, q) -> list[tuple[str, str]]:
        """Every checked pair in collision at q (names as in :attr:`pairs`); ignores joint limits."""
        return self._colliding_pairs(self._q(q))

    def clearance_many(self, Q) -> tuple[np.ndarray, np.ndarray]:
        """(clearance (n,) in m, pair (n,)) of the rows of Q (n, dof): the smallest signed distance over every
        checked pair (negative = penetration, as deep as the backend's signed distance measures it; a pair
        in collision whose depth it cannot measure gives -1e-9) and the index into :attr:`pairs` of the
        pair that has it (-1 and +inf when nothing is checked). Ignores joint limits."""
        Q = finite_array(Q, "Q", ndim=2)
        if Q.shape[1] != self.dof:
            raise InputError(f"Q must have {self.dof} columns (one per joint), got shape {Q.shape}")
        out, pair = np.full(Q.shape[0], np.inf), np.full(Q.shape[0], -1, dtype=np.int64)
        for k in range(Q.shape[0]):
            out[k], pair[k] = self._nearest(np.ascontiguousarray(Q[k]))
        return out, pair

    def _nearest(self, q: np.ndarray) -> tuple[float, int]:
        """(distance, pair) of the argmin of :meth:`_pair_distances` (the first of equals; +inf, -1 when
        nothing is checked). Backends may skip pairs that cannot be the nearest (coal: a broad phase)."""
        d = self._pair_distances(q)
        if not d.size:
            return np.inf, -1
        j = int(np.argmin(d))
        return float(d[j]), j

    def _pair_distances(self, q: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Signed distances (len(pairs),) at q, in the order of :attr:`pairs`."""
        raise NotImplementedError

    # ------------------------------------------------------------- paths
    def path_samples(self, path, resolution: float = 0.01) -> np.ndarray:
        """Increasing path parameters s, from 0 to 1 inclusive, at which :meth:`path_valid` checks ``path``.

        Guarantee: consecutive samples differ by at most ``resolution`` rad in every joint,
        ``max_j |q_j(s_{k+1}) - q_j(s_k)| <= resolution``, and both endpoints are samples. The samples come
        from refining an initial grid (32 equal steps in s, plus the path's ``knots`` if it has them) by
        splitting every step that moves too much into equal sub-steps until none does. Between two
        samples the path is assumed not to swing further than its endpoints do, which holds for linear
        paths and for smooth paths whose joints are monotone over 1/32 of s.
        """
        return self._samples(path, resolution)[0]

    def _samples(self, path, resolution) -> tuple[np.ndarray, np.ndarray]:
        """(s, q(s)) of :meth:`path_samples`: the configurations checked are exactly these rows."""
        res = self._resolution(resolution)
        self._check_path(path)
        s = _S_INITIAL
        if type(path) is LinearPath:  # the refinement below in closed form: each initial step moves max |q1 - q0| / 32
            gap = float(np.max(np.abs(path.direction))) / _INITIAL_INTERVALS
            m = math.ceil(gap / res * (1 + 1e-12)) if gap > res else 1
            if _INITIAL_INTERVALS * m + 1 > _MAX_PATH_SAMPLES:
                raise _too_many_samples(res)
            s = _S_INITIAL if m == 1 else np.linspace(0.0, 1.0, _INITIAL_INTERVALS * m + 1)
            return s, path._eval(s, 0)  # validated when made: its own formula, without __call__'s checks
        knots = getattr(path, "knots", None)
        if knots is None and type(path) in (HermitePath, PolynomialPath):  # the refinement below, compiled
            coeffs = np.ascontiguousarray(path._poly.coeffs if type(path) is HermitePath else path.coeffs)
            s, q, status, at = polynomial_samples(coeffs, _S_INITIAL, res, _MAX_PATH_SAMPLES)
            if status == 0 and not np.all(np.isfinite(q)):
                raise InputError("path returned non-finite configurations")
            if status == 1:
                step = float(np.max(np.abs(q[at + 1] - q[at])))
                raise _jump(step, float(s[at]), res)
            if status == 2:
                raise _too_many_samples(res)
            return s, q
        if knots is not None:
            k = np.asarray(knots, dtype=float).reshape(-1)
            s = np.union1d(s, np.clip(k[np.isfinite(k)], 0.0, 1.0))
        q = self._eval_path(path, s)
        while True:
            step = np.max(np.abs(np.diff(q, axis=0)), axis=1)
            bad = np.flatnonzero(step > res)
            if bad.size == 0:
                return s, q
            width = s[bad + 1] - s[bad]
            if np.any(width < 1e-12):
                j = bad[np.argmin(width)]
                raise _jump(float(step[j]), float(s[j]), res)
            m = np.ceil(step[bad] / res * (1 + 1e-12)).astype(int)  # sub-steps per bad step
            if s.size + int(m.sum()) > _MAX_PATH_SAMPLES:
                raise _too_many_samples(res)
            # m - 1 new samples inside each bad step, s[i] + (s[i+1] - s[i]) * (1..m-1) / m, all at once
            reps = m - 1
            at = np.repeat(bad, reps)
            k = np.arange(1, reps.sum() + 1) - np.repeat(np.cumsum(reps) - reps, reps)
            new = s[at] + (s[at + 1] - s[at]) * k / np.repeat(m, reps)
            s_all = np.concatenate([s, new])
            order = np.argsort(s_all, kind="stable")
            s = s_all[order]
            q_new = self._eval_path(path, new)
            q = np.concatenate([q, q_new])[order]

    def path_valid(self, path, resolution: float = 0.01, guarantee: str = "sampled") -> bool:
        """``guarantee="sampled"`` (default): True if every configuration of :meth:`path_samples`
        (``resolution`` rad apart in every joint, endpoints included) is valid; samples are checked
        coarse-to-fine, so collisions are found early. ``guarantee="continuous"``: True if
        :meth:`path_clearance` certifies the whole path (every configuration between samples too;
        ``resolution`` is then unused)."""
        if guarantee == "continuous":
            self._resolution(resolution)
            return self.path_clearance(path).certified
        if guarantee != "sampled":
            raise InputError(f"guarantee must be one of {GUARANTEES}, got {guarantee!r}")
        Q = self._samples(path, resolution)[1]
        if not np.all((Q >= self._lower) & (Q <= self._upper)):
            return False
        return not self._path_collides(Q, coarse_to_fine(Q.shape[0]))

    def _path_collides(self, Q: np.ndarray, order: np.ndarray) -> bool:
        """Does a row of a path's samples Q (validated, within the limits) collide? Rows checked in ``order``
        (coarse to fine: both endpoints, then halves, quarters, ...)."""
        Q = Q[order]
        # the coarsest samples alone first: a path through an obstacle is usually caught among them, before
        # a batch of every sample (spread over threads, each chunk to its end) is paid for
        head = _COARSE_FIRST if Q.shape[0] > 2 * _COARSE_FIRST else Q.shape[0]
        if np.any(self._collides_many(Q[:head], "any")):
            return True
        return head != Q.shape[0] and bool(np.any(self._collides_many(Q[head:], "any")))

    def paths_valid(self, paths, resolution: float = 0.01) -> np.ndarray:
        """:meth:`path_valid` (``guarantee="sampled"``) of each of ``paths``, as a boolean array: the same
        samples, checked in one batch — for paths expected to be free (attachment candidates, a polyline's
        segments), where one batch costs less than a call per path with its coarse-first early exit."""
        res = self._resolution(resolution)
        parts = [self._samples(path, res)[1] for path in paths]
        ok = np.array([bool(np.all((Q >= self._lower) & (Q <= self._upper))) for Q in parts], dtype=bool)
        rows = [Q for Q, good in zip(parts, ok) if good]
        if rows:
            owner = np.repeat(np.flatnonzero(ok), [Q.shape[0] for Q in rows])
            ok[np.unique(owner[self._collides_groups(np.concatenate(rows), owner)])] = False
        return ok

    def _collides_groups(self, Q: np.ndarray, owner: np.ndarray) -> np.ndarray:
        """Collision flags (n,) of the rows of Q (validated), exact enough that a group of rows (one
        ``owner``) has a True if and only if one of its rows collides (backends may skip the rest of a group
        once one row of it collides)."""
        return self._collides_many(Q, "all")

    def first_collision(self, path, resolution: float = 0.01) -> float | None:
        """The smallest s among :meth:`path_samples` whose configuration is invalid (in collision or
        outside the joint limits), or None if the path is valid at this resolution."""
        s, Q = self._samples(path, resolution)
        bad = ~np.all((Q >= self._lower) & (Q <= self._upper), axis=1)
        stop = int(np.argmax(bad)) if bad.any() else s.size  # first sample outside the limits
        for start in range(0, stop, _FIRST_COLLISION_CHUNK):  # in order of s, a chunk at a time
            hit = self._collides_many(Q[start : min(stop, start + _FIRST_COLLISION_CHUNK)], "first")
            if hit.any():
                return float(s[start + int(np.argmax(hit))])
        return float(s[stop]) if stop < s.size else None

    # ------------------------------------------------------------- continuous certificates
    continuous = False  # backends with margin queries set True

    def _margin_collides_many(
        self, Q: np.ndarray, margin: float, exact: bool = False
    ) -> np.ndarray:  # pragma: no cover
        """Flags (n,): True where some checked pair is closer than its margin (``margin`` x its weight);
        ``exact``: on the meshes themselves rather than on a cheaper enclosing model."""
        raise NotImplementedError

    def _margin_hits(self, Q: np.ndarray, margin: float, exact: bool) -> np.ndarray:
        """The margin query of the continuous check (True: some pair closer than its margin). The separation
        bounds (:mod:`pathgraph.geometry.separation`, compiled, on this checker's own geometry) decide what they
        can — every pair proven apart, or one certainly nearer (on the hulls only, not for ``exact``) — and
        coal's query (:meth:`_margin_collides_many`) the rest."""
        sep = self.__dict__.get("_separation", False)
        if sep is False:
            sep = self._separation = SeparationBounds.of(
                self.robot, self.scene, self._robot_weight, self.self_pairs, self._self_weight, _robot_cache(self.robot)
            )
        if sep is None or Q.shape[0] == 0:
            return self._margin_collides_many(Q, margin, exact)
        verdict = sep.verdicts(Q, margin, upper=not exact)  # certainly near: a point of the hulls' difference is
        hit = verdict != APART
        rest = np.flatnonzero(verdict == UNDECIDED)
        if rest.size:
            hit[rest] = self._margin_collides_many(np.ascontiguousarray(Q[rest]), margin, exact)
        return hit

    def _centres_collide(self, Q: np.ndarray) -> bool:
        """Whether some row of Q is in collision: rows the separation bounds prove apart at margin 0 are not
        (their hulls are disjoint, so are the meshes); the collision check decides the rest."""
        sep = self.__dict__.get("_separation")
        if sep is not None:
            Q = Q[~sep.apart(Q, 0.0)]
        return Q.shape[0] > 0 and bool(self._collides_many(np.ascontiguousarray(Q), "any").any())

    def _clearance_setup(self):
        """The motion model and pair weights of the continuous check (computed once; see
        :mod:`pathgraph.geometry.clearance`): robot-obstacle pairs of moving geometry have weight 1, self pairs in
        proportion to how fast their distance can change (at most 1); a pair's margin at level M is
        M x its weight, and geometry that never moves gets margin 0 (checking it once suffices)."""
        if getattr(self, "_motion", None) is None:
            cache = _robot_cache(self.robot)
            if "motion" not in cache:  # per robot: every checker of it shares these
                mm = MotionModel(self.robot)
                cache["motion"] = (mm, pair_bound_matrix(self.robot, self.self_pairs, mm.R))
            mm, (B, common) = cache["motion"]
            R = mm.R
            scale = float(np.max(R.sum(axis=1))) or 1.0
            self._robot_weight = (R.sum(axis=1) > 0).astype(float)
            self._self_weight = np.minimum(1.0, B.sum(axis=1) / scale)
            keep = self._self_weight > 0
            pairs = np.array(self.self_pairs, dtype=int).reshape(-1, 2)[keep]
            self._self_rows = tuple(  # (first, second, the joints that change their distance, weight)
                np.ascontiguousarray(a) for a in (pairs[:, 0], pairs[:, 1], ~common[keep], self._self_weight[keep])
            )
            self._moving = np.flatnonzero(self._robot_weight > 0)
            self._motion = mm
        return self._motion

    def path_clearance(
        self, path, s0: float = 0.0, s1: float = 1.0, floor: float = CLEARANCE_FLOOR, max_queries: int | None = None
    ) -> Clearance:
        """Continuous certificate of the stretch s in [s0, s1] of ``path``: every configuration of it
        (not only samples) is proven collision-free and within the joint limits, or the result says
        why not and where.

        Proof: around a query centre c with a margin-M collision query passing (on the convex hulls of
        the robot meshes: every robot-obstacle pair at least M apart, every self pair M x its weight),
        a ball |s - c| <= r is free when every pair's motion bound over it stays below its margin
        (0.99 M - 1e-6 m, for round-off): the bound is the motion-bound row of the pair on the
        interval's box times v r, v bounding |q'| there (:mod:`pathgraph.geometry.clearance`). Margins go from
        0.1 m down by 4x to ``floor`` (m, at least 1e-5); far from obstacles the balls are long, near
        them short; a failing ball is covered again by smaller ones at the next margin. Balls the hulls
        cannot prove above the floor are tried again on the meshes themselves (slower BVH queries).
        The floor is a clearance: in joint space the smallest step is floor / (motion bound). A ball that
        fails at the floor is *not certified*: ``reason`` says whether its centre is in collision or only
        closer than the floor, ``s`` where. Joint limits: exact range of each
        cubic segment (an enclosure for higher degrees).

        ``max_queries``: a budget of margin queries (default and upper bound 2,000,000); a stretch that
        needs more is *not certified* and ``inconclusive`` (a clearance below the floor is conclusive:
        it may hide a collision between samples).

        Raises InputError for a bad path, s0/s1, floor or budget, PathError for a path that is not a
        piecewise polynomial (pathgraph's path classes are), and InputError on a backend without margin
        queries.
        """
        if not self.continuous:
            raise InputError(
                f"the {self.backend} checker has no continuous check (use the coal backend, "
                f"or path_valid(..., guarantee='sampled'))"
            )
        self._check_path(path)
        fl = finite_number(floor, "floor")
        if fl < _MIN_FLOOR:
            raise InputError(
                f"floor must be a finite clearance of at least {_MIN_FLOOR:g} m (the query tolerance), got {floor!r}"
            )
        try:
            a, b = float(s0), float(s1)
        except (TypeError, ValueError):
            raise InputError(f"s0 and s1 must be numbers, got {s0!r}, {s1!r}") from None
        if not (math.isfinite(a) and math.isfinite(b) and 0.0 <= a <= b <= 1.0):
            raise InputError(f"need 0 <= s0 <= s1 <= 1, got s0 = {s0!r}, s1 = {s1!r}")
        max_queries = optional_positive_int(max_queries, "max_queries")
        budget = _MAX_CLEARANCE_QUERIES if max_queries is None else min(max_queries, _MAX_CLEARANCE_QUERIES)
        self._clearance_setup()
        breaks, C = polynomial_segments(path)
        levels = [CLEARANCE_TOP]
        while levels[-1] / CLEARANCE_FACTOR > fl:
            levels.append(levels[-1] / CLEARANCE_FACTOR)
        if fl < CLEARANCE_TOP:
            levels.append(fl)
        else:
            levels = [fl]
        # the stretch as intervals inside polynomial segments (a point stretch: one empty interval)
        seg = np.arange(breaks.size - 1)
        lo = np.maximum(breaks[:-1], a)
        hi = np.minimum(breaks[1:], b)
        keep = hi > lo
        if not keep.any():
            k = int(np.clip(np.searchsorted(breaks, a, side="right") - 1, 0, breaks.size - 2))
            seg, lo, hi = np.array([k]), np.array([a]), np.array([a])
        else:
            seg, lo, hi = seg[keep], lo[keep], hi[keep]
        Cs = _shift(C[seg], lo - breaks[seg])  # intervals of at most ~0.1 rad of motion
        moves = np.max(speed_bounds(Cs, hi - lo), axis=1) * (hi - lo)
        m = np.maximum(_CLEARANCE_SUBINTERVALS, np.ceil(moves / _CLEARANCE_INTERVAL_MOTION)).astype(np.int64)
        seg = np.repeat(seg, m)
        j = np.arange(seg.size) - np.repeat(np.cumsum(m) - m, m)
        L = np.repeat((hi - lo) / m, m)
        u0 = np.repeat(lo, m) + j * L
        Cu = _shift(C[seg], u0 - breaks[seg])
        # joint limits over every interval: a cheap enclosure, the exact range where it is not enough
        span = speed_bounds(Cu, L) * L[:, None]
        out = (Cu[:, 0] - span < self._lower) | (Cu[:, 0] + span > self._upper)
        near = np.flatnonzero(out.any(axis=1))
        if near.size:
            qmin, qmax = range_bounds(Cu[near], L[near])
            out = np.zeros_like(out)
            out[near] = (qmin < self._lower) | (qmax > self._upper)
        if out.any():
            k, j = np.argwhere(out)[0]
            return Clearance(
                False,
                None,
                0,
                f"outside the limits of joint {self.robot.joint_names[j]} on s in [{u0[k]:.6g}, {u0[k] + L[k]:.6g}]",
                float(u0[k]),
            )
        # motion-bound rows on each interval's box (sub-intervals keep their parent's: its box holds them)
        rows = self._motion.rows(Cu[:, 0], span)
        kind, queries, proven, info = self._cover(u0, L, Cu, rows, levels, False, budget)
        if kind == "floor":
            # the hulls are closer than the floor there: the meshes themselves (BVH, slower) may prove it
            u0, L, Cu, rows = info
            kind, more, proven2, info = self._cover(u0, L, Cu, rows, levels, True, budget - queries)
            queries += more
            proven = proven2 if proven is None else proven if proven2 is None else min(proven, proven2)
        if kind == "certified":
            return Clearance(True, proven, queries)
        if kind == "collision":
            return Clearance(False, proven, queries, f"in collision at s = {info:.6g}", float(info))
        if kind == "floor":
            u0 = info[0]
            return Clearance(
                False,
                proven,
                queries,
                f"not certified: clearance below the floor {fl:g} m near s = {float(np.min(u0)):.6g}",
                float(np.min(u0)),
            )
        return Clearance(
            False,
            proven,
            queries,
            f"not certified: proving the stretch near s = {info:.6g} needs more than {budget} queries",
            float(info),
            inconclusive=True,
        )

    def _cover(self, u0, L, Cu, rows, levels, exact: bool, budget: int = _MAX_CLEARANCE_QUERIES):
        """Cover the intervals [u0, u0 + L] (coefficients Cu about u0, motion-bound rows) with balls proven
        free by margin queries, level after level (on the hulls, or on the meshes if ``exact``).
        Returns (kind, queries, smallest margin proven or None, info): "certified"; "collision" with the s
        of a centre in collision; "floor" with (u0, L, Cu, rows) of the balls failing at the floor;
        "budget" with an s where the query budget ran out."""
        queries, proven = 0, None
        slack, absolute = _CLEARANCE_SLACK
        for M in levels:
            allowed = slack * M - absolute  # > 0: the floor is at least _MIN_FLOOR
            raw, idx, off, r, Q = cover_balls(Cu, L, rows, self._moving, *self._self_rows, allowed, budget - queries)
            if raw > budget - queries:  # balls of radius <= allowed / (margin used per unit radius)
                return "budget", queries, proven, float(u0[0])
            hit = self._margin_hits(Q, M, exact)
            queries += int(idx.size)
            if not hit.all():
                proven = M
            bad = np.flatnonzero(hit)
            if bad.size == 0:
                return "certified", queries, proven, None
            centre_s = (u0[idx] + off)[bad]
            last = M == levels[-1]
            if last or M >= levels[0] / CLEARANCE_FACTOR or bad.size >= max(8, idx.size // 4):
                # a centre in collision ends it early (tried on the two top levels, at the floor, and when
                # many fail): at the floor every failing centre; above it an even spread of _PROBES of them,
                # and all only where one of those collides — a motion through an obstacle collides at many
                # centres, and one that does not (a planner's, nearly always) pays a few exact checks per
                # level, not one per ball that failed its margin
                probe = bad
                if not last and bad.size > _PROBES:
                    probe = bad[np.unique(np.linspace(0, bad.size - 1, _PROBES).round().astype(np.int64))]
                queries += int(probe.size)
                if self._centres_collide(Q[probe]):
                    if probe.size < bad.size:
                        queries += int(bad.size)
                    coll = self._collides_many(np.ascontiguousarray(Q[bad]), "all")
                    return "collision", queries, proven, float(np.min(np.where(coll, centre_s, np.inf)))
            start = off[bad] - r[bad]
            u0 = u0[idx[bad]] + start
            Cu = _shift(Cu[idx[bad]], start)
            rows = rows[idx[bad]]
            L = 2.0 * r[bad]
        return "floor", queries, proven, (u0, L, Cu, rows)

    @staticmethod
    def _resolution(resolution) -> float:
        return positive_number(resolution, "resolution")

    def _check_path(self, path) -> None:
        if not callable(path) or not hasattr(path, "dof"):
            raise InputError(f"path must be a pathgraph path (callable with a dof), got {type(path).__name__}")
        if path.dof != self.dof:
            raise InputError(f"path has {path.dof} joints, the robot has {self.dof}")

    def _eval_path(self, path, s: np.ndarray) -> np.ndarray:
        try:
            q = np.asarray(path(s), dtype=float)
        except PathError:
            raise
        except Exception as exc:
            raise InputError(f"cannot evaluate path at {s.size} points: {exc}") from None
        if q.shape != (s.size, self.dof):
            raise InputError(f"path(s) must return an array of shape ({s.size}, {self.dof}), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise InputError("path returned non-finite configurations")
        return q

    # ------------------------------------------------------------- copies, pickling
    def copy(self) -> "CollisionChecker":
        """An independent checker (own Data) on the same robot and scene: one per thread."""
        return type(self)(self.robot, self.scene, **self._options())

    def __reduce__(self):
        return (_rebuild, (self.backend, self.robot, self.scene, self._options()))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.robot.name!r}, {len(self.scene)} obstacles, "
            f"{len(self.self_pairs)} self pairs)"
        )


_ROBOT_CACHES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _robot_cache(robot: Robot) -> dict:
    """What the continuous check derives from the robot alone (motion model, hulls), shared by its checkers."""
    try:
        return _ROBOT_CACHES.setdefault(robot, {})
    except TypeError:  # not weak-referenceable: no sharing
        return {}


def _signed(d: np.ndarray, collides) -> np.ndarray:
    """Pair distances ``d`` whose sign, within _TOUCH of contact, is the collision test's (``collides(k)``):
    -1e-9 at most for a pair in collision, 0 at least for one that is not (:meth:`clearance_many`)."""
    for k in np.flatnonzero(d <= _TOUCH):
        d[k] = min(d[k], -1e-9) if collides(int(k)) else max(d[k], 0.0)
    return d


def _rebuild(backend, robot, scene, options):
    return make_checker(robot, scene, backend=backend, **options)


def _too_many_samples(res: float) -> InputError:
    return InputError(
        f"checking this path at resolution {res} needs more than {_MAX_PATH_SAMPLES} samples; use a coarser resolution"
    )


def _jump(step: float, s: float, res: float) -> PathError:
    return PathError(
        f"path jumps by {step:.4g} rad at s = {s:.12g}: it is not continuous, no sampling can meet resolution {res}"
    )


def warm_samples() -> None:
    """Load (on a first run, compile) the compiled refinement of polynomial paths' samples (with the read-only
    initial grid every check passes it)."""
    polynomial_samples(np.zeros((1, 4)), _S_INITIAL, 0.5, _MAX_PATH_SAMPLES)


# --------------------------------------------------------------------------- coal
BACKENDS: dict = {}  # "coal", "fcl" and "spheres": registered by coal_checker.py, fcl_checker.py, sphere_checker.py
_OPTIONS: dict = {}


def make_checker(robot: Robot, scene: Scene | None = None, backend: str = "coal", **options) -> CollisionChecker:
    """A collision checker for ``robot`` in ``scene``: ``backend="coal"`` (default, fast) or ``"fcl"``."""
    cls = BACKENDS.get(backend) if isinstance(backend, str) else None
    if cls is None:
        raise InputError(f"unknown collision backend {backend!r} (expected one of {', '.join(BACKENDS)})")
    unknown = sorted(set(options) - _OPTIONS[backend])
    if unknown:
        raise InputError(
            f"unknown option(s) {unknown} for the {backend} checker (allowed: {sorted(_OPTIONS[backend]) or 'none'})"
        )
    return cls(robot, scene, **options)


from pathgraph.geometry.coal_checker import CoalChecker  # noqa: E402  (registers the "coal" backend)
from pathgraph.geometry.fcl_checker import FclChecker  # noqa: E402  (registers the "fcl" backend)
from pathgraph.geometry.scene_set import SceneSetChecker  # noqa: E402
import pathgraph.geometry.sphere_checker  # noqa: E402, F401  (registers the "spheres" backend, a CollisionChecker)
