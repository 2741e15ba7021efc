"""Bounds behind continuous collision certificates: how far robot geometry can move for a joint step,
and how far a path can move over a stretch of s.

Motion bound (:func:`motion_bound_matrix`)
    For robot geometry g carried by joint j and any two configurations q, q', every point p of g obeys
    ``|p(q') - p(q)| <= sum_i R[g, i] |q'_i - q_i|``. Changing one joint at a time, a revolute joint i
    moves the point along an arc about its axis, no longer than (distance from the axis) x |Δq_i|, and
    that distance is at most ``R[g, i]`` = the norms of the joint-placement offsets from joint i down to
    j plus the largest distance of g's vertices from joint j's origin (a configuration-independent
    bound, by the triangle inequality along the chain; prismatic joints on the way add their largest
    |q|). A prismatic joint i contributes 1. Non-ancestors contribute 0. The bound is path-independent.

Pair bound (:func:`pair_bound_matrix`)
    Robot-vs-obstacle pair: the obstacle is fixed, the row is R[g]. Self pair (g1, g2): joints that are
    ancestors of both move the two rigidly together and leave their distance unchanged, so the distance
    changes by at most ``sum_{i not common} (R[g1, i] + R[g2, i]) |Δq_i|``.

Path stretch bound (:func:`polynomial_segments`)
    pathgraph's paths are piecewise polynomials in s. They are converted exactly into segments
    (breaks, power-basis coefficients about each break); on an interval [u, u + L] inside one segment,
    ``sup |q'(s)| <= sum_k k |c_k(u)| L^(k-1)`` (c the coefficients about u), so within a ball of radius r
    about a centre c in that interval, ``|q(s) - q(c)| <= v r`` per joint. Paths that are not piecewise
    polynomials (user callables) cannot be bounded: a :class:`~pathgraph.errors.PathError` says so.

Compiled here for :meth:`CollisionChecker.path_clearance`'s loop: the sharpened rows (:meth:`MotionModel.rows`,
:func:`_motion_rows`), each margin level's balls and their configurations (:func:`cover_balls`) and the
polynomial shift (:func:`_shift`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
import pinocchio as pin
from numba import njit

from pathgraph.errors import PathError, RobotError
from pathgraph.geometry.sphere_kernels import _fk, kinematic_arrays

__all__ = ["Clearance", "motion_bound_matrix", "pair_bound_matrix", "polynomial_segments", "geometry_points"]


@dataclass(frozen=True)
class Clearance:
    """The outcome of a continuous check of a stretch [s0, s1] of a path (:meth:`path_clearance`).

    ``certified``: every configuration of the stretch is proven collision-free (and within the joint
    limits). ``min_clearance``: the smallest margin (m) proven at a distance query point — every
    robot-obstacle pair was at least that far apart there, every self pair at least that times its
    relative-speed weight (None if no query passed). ``queries``: margin collision queries made.
    ``reason`` / ``s``: why and where (path parameter) certification failed, else None. ``inconclusive``:
    it failed only because the query budget ran out (a collision, a clearance below the floor or a joint
    limit is conclusive).
    """

    certified: bool
    min_clearance: float | None
    queries: int
    reason: str | None = None
    s: float | None = None
    inconclusive: bool = False

    def to_dict(self) -> dict:
        return {
            "certified": self.certified,
            "min_clearance": self.min_clearance,
            "queries": self.queries,
            "reason": self.reason,
            "s": self.s,
            "inconclusive": self.inconclusive,
            "collision_guarantee": "continuous",
        }


# --------------------------------------------------------------------------- motion bound
def geometry_points(geometry_object) -> np.ndarray:
    """Points (k, 3) in the parent joint's frame whose farthest one from any point bounds the geometry:
    the mesh vertices (or convex points), or for a primitive its centre (with :func:`_extent`)."""
    import coal

    g = geometry_object.geometry
    M = geometry_object.placement
    if isinstance(g, coal.BVHModelBase):
        v = np.asarray(g.vertices(), dtype=float)
    elif isinstance(g, coal.ConvexBase):
        v = np.asarray(g.points(), dtype=float)
    else:
        v = np.zeros((1, 3))
    if v.size == 0:
        raise RobotError(f"collision geometry {geometry_object.name!r} has no vertices")
    return v @ M.rotation.T + M.translation


def _extent(geometry_object) -> float:
    """Radius to add to the points of :func:`geometry_points` to enclose the geometry."""
    import coal

    g = geometry_object.geometry
    if isinstance(g, (coal.BVHModelBase, coal.ConvexBase)):
        return 0.0
    if isinstance(g, coal.Sphere):
        return float(g.radius)
    if isinstance(g, coal.Box):
        return float(np.linalg.norm(g.halfSide))
    if isinstance(g, coal.Cylinder):
        return float(np.hypot(g.radius, g.halfLength))
    if isinstance(g, coal.Capsule):
        return float(g.radius + g.halfLength)
    if isinstance(g, coal.Cone):
        return float(np.hypot(g.radius, g.halfLength))
    if isinstance(g, coal.Ellipsoid):
        return float(np.max(g.radii))
    raise RobotError(
        f"collision geometry {geometry_object.name!r} of type {type(g).__name__}: its extent is "
        f"unknown, the continuous check cannot bound its motion"
    )


def _joint_kind(model: pin.Model, k: int) -> str:
    j = model.joints[k]
    name = j.shortname()
    if j.nq != 1 or j.nv != 1:
        raise RobotError(
            f"joint {model.names[k]!r} ({name}) is not a 1-DoF revolute or prismatic joint: "
            f"the continuous check cannot bound its motion"
        )
    if "Prismatic" in name or name.startswith("JointModelP"):
        return "P"
    if "Revolute" in name or name.startswith("JointModelR"):
        return "R"
    raise RobotError(f"joint {model.names[k]!r} ({name}) is neither revolute nor prismatic")


def _ancestors(model: pin.Model, j: int) -> list[int]:
    """Moving joints from j up to the root (j first), universe excluded."""
    out = []
    while j > 0:
        out.append(j)
        j = int(model.parents[j])
    return out


def motion_bound_matrix(robot) -> np.ndarray:
    """R (n_geometries, dof): ``|p(q') - p(q)| <= R[g] @ |q' - q|`` for every point p of robot geometry g
    of ``robot.collision_model`` and any q, q' (see module doc). Row of a geometry on the universe: 0."""
    model, gm = robot.model, robot.collision_model
    lo, hi = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
    R = np.zeros((len(gm.geometryObjects), model.nv))
    kinds = {k: _joint_kind(model, k) for k in range(1, model.njoints)}
    offset = [float(np.linalg.norm(model.jointPlacements[k].translation)) for k in range(model.njoints)]
    for g, go in enumerate(gm.geometryObjects):
        j = int(go.parentJoint)
        pts = geometry_points(go)
        rho = float(np.max(np.linalg.norm(pts, axis=1))) + _extent(go)
        chain = _ancestors(model, j)  # j, parent(j), ..., first moving joint
        reach = rho  # bound on |point - origin of joint chain[m]|
        for m, k in enumerate(chain):
            col = model.joints[k].idx_v
            R[g, col] = 1.0 if kinds[k] == "P" else reach
            # moving up: origin of k is its placement offset away from its parent's origin, plus the
            # prismatic travel of k itself
            travel = max(abs(lo[col]), abs(hi[col])) if kinds[k] == "P" else 0.0
            reach += offset[k] + travel
    return R


def pair_bound_matrix(robot, self_pairs, R: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows bounding the change of distance of each self pair: (B (n_pairs, dof), common (n_pairs, dof)
    bool: joints moving both geometries rigidly, which contribute nothing)."""
    model, gm = robot.model, robot.collision_model
    if R is None:
        R = motion_bound_matrix(robot)
    anc = []
    for go in gm.geometryObjects:
        a = np.zeros(model.nv, dtype=bool)
        for k in _ancestors(model, int(go.parentJoint)):
            a[model.joints[k].idx_v] = True
        anc.append(a)
    B = np.zeros((len(self_pairs), model.nv))
    common = np.zeros((len(self_pairs), model.nv), dtype=bool)
    for p, (i, j) in enumerate(self_pairs):
        c = anc[i] & anc[j]
        common[p] = c
        B[p] = np.where(c, 0.0, R[i] + R[j])
    return B, common


# --------------------------------------------------------------------------- path segments
def _shift(C: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Coefficients about x0 + delta of polynomials with coefficients C (n, d+1, dof) about x0:
    ``C'_k = sum_{j >= k} binom(j, k) delta^(j-k) C_j``."""
    C = np.ascontiguousarray(C, dtype=float)
    return _shift_kernel(C, np.ascontiguousarray(np.broadcast_to(np.asarray(delta, float), C.shape[:1])))


@njit(cache=True, nogil=True)
def _shift_kernel(C, delta):  # pragma: no cover - compiled
    n, d1, dof = C.shape
    out = np.zeros_like(C)
    for i in range(n):  # the Taylor shift by repeated synthetic division (Horner), O(d^2) a joint
        for j in range(dof):
            for k in range(d1):
                out[i, k, j] = C[i, k, j]
            for m in range(d1 - 1):
                for k in range(d1 - 2, m - 1, -1):
                    out[i, k, j] += delta[i] * out[i, k + 1, j]
    return out


@njit(cache=True, nogil=True)
def cover_balls(C, L, rows, moving, i1, i2, mask, weight, allowed, budget):  # pragma: no cover - compiled
    """The balls of one margin level of a continuous check (:meth:`CollisionChecker.path_clearance`): for
    intervals [u, u + L] with coefficients C (n, d+1, dof) about u and motion-bound rows (n, G, dof), per
    interval the speed bound v (:func:`speed_bounds`), the margin used per unit radius w (the largest over
    moving geometries of rows·v, and over self pairs of their non-common rows·v over their weight), and
    ceil(L w / (2 allowed)) balls of radius <= allowed / w (at least one). Returns (how many before the
    "at least one", interval of each ball, its centre's offset from u, its radius, its configuration); with
    more than ``budget`` balls only the count (empty arrays)."""
    n, d1, dof = C.shape
    nb = np.empty(n, dtype=np.int64)
    v = np.empty(dof)
    raw = 0
    for k in range(n):
        for j in range(dof):
            acc = 0.0
            for m in range(d1 - 1, 0, -1):
                acc = acc * L[k] + m * abs(C[k, m, j])
            v[j] = acc
        w = 0.0
        for g in moving:
            t = 0.0
            for j in range(dof):
                t += rows[k, g, j] * v[j]
            w = max(w, t)
        for p in range(i1.shape[0]):
            t = 0.0
            for j in range(dof):
                if mask[p, j]:
                    t += (rows[k, i1[p], j] + rows[k, i2[p], j]) * v[j]
            w = max(w, t / weight[p])
        c = math.ceil(L[k] * w / (2.0 * allowed))
        raw += c
        nb[k] = max(c, 1)
    total = int(nb.sum())
    if raw > budget:
        return raw, np.empty(0, np.int64), np.empty(0), np.empty(0), np.empty((0, dof))
    idx = np.empty(total, dtype=np.int64)
    off = np.empty(total)
    r = np.empty(total)
    Q = np.empty((total, dof))
    b = 0
    for k in range(n):
        rk = L[k] / (2.0 * nb[k])
        for jj in range(nb[k]):
            t = (2 * jj + 1) * rk
            idx[b], off[b], r[b] = k, t, rk
            for j in range(dof):
                acc = 0.0
                for m in range(d1 - 1, -1, -1):
                    acc = acc * t + C[k, m, j]
                Q[b, j] = acc
            b += 1
    return raw, idx, off, r, Q


def _pad(C: np.ndarray, degree: int) -> np.ndarray:
    if C.shape[1] > degree + 1:
        return C
    return np.concatenate([C, np.zeros((C.shape[0], degree + 1 - C.shape[1], C.shape[2]))], axis=1)


def polynomial_segments(path) -> tuple[np.ndarray, np.ndarray]:
    """(breaks (m+1,), C (m, d+1, dof)): on [breaks[i], breaks[i+1]] the path is exactly
    ``sum_k C[i, k] (s - breaks[i])^k``. PathError for paths that are not piecewise polynomials."""
    from pathgraph.geometry.path import HermitePath, LinearPath, PiecewisePath, PolynomialPath, SplinePath, SubPath

    if isinstance(path, LinearPath):
        return np.array([0.0, 1.0]), np.stack([path.q0, path.direction])[None]
    if isinstance(path, HermitePath):
        return polynomial_segments(path._poly)
    if isinstance(path, PolynomialPath):
        return np.array([0.0, 1.0]), path.coeffs.T[None].copy()
    if isinstance(path, SplinePath):
        return path.knots.copy(), np.ascontiguousarray(path._coeffs[:, ::-1, :])  # lowest power first
    if isinstance(path, PiecewisePath):
        parts_b, parts_c = [np.zeros(1)], []
        for i, piece in enumerate(path.pieces):
            b, C = polynomial_segments(piece)
            h = path.breaks[i + 1] - path.breaks[i]
            parts_b.append(path.breaks[i] + h * b[1:])
            parts_c.append(C / (h ** np.arange(C.shape[1]))[None, :, None])
        deg = max(C.shape[1] for C in parts_c) - 1
        breaks = np.concatenate(parts_b)
        breaks[-1] = 1.0
        return breaks, np.concatenate([_pad(C, deg) for C in parts_c])
    if isinstance(path, SubPath):
        b, C = polynomial_segments(path.base)
        a, e = path.a, path.b
        first = max(int(np.searchsorted(b, a, side="right")) - 1, 0)
        last = min(int(np.searchsorted(b, e, side="left")), b.size - 1)
        bb = np.concatenate([[a], b[first + 1 : last], [e]])
        CC = C[first:last].copy()
        CC[0] = _shift(CC[:1], np.array([a - b[first]]))[0]
        h = e - a
        return (bb - a) / h, CC * (h ** np.arange(CC.shape[1]))[None, :, None]
    raise PathError(
        f"cannot bound the motion of a {type(path).__name__} between samples: the continuous "
        f"check needs a pathgraph LinearPath, PolynomialPath, HermitePath, SplinePath, "
        f"PiecewisePath or SubPath (use guarantee='sampled' for other paths)"
    )


def supports(path) -> bool:
    """True if :func:`polynomial_segments` can represent ``path``."""
    try:
        polynomial_segments(path)
    except PathError:
        return False
    return True


def speed_bounds(C: np.ndarray, L: np.ndarray) -> np.ndarray:
    """(n, dof) bounds of |q'(s)| on [u, u + L] for polynomials with coefficients C (n, d+1, dof) about u:
    ``sum_k k |C_k| L^(k-1)``."""
    d = C.shape[1] - 1
    v = np.zeros((C.shape[0], C.shape[2]))
    for k in range(d, 0, -1):
        v = v * L[:, None] + k * np.abs(C[:, k])
    return v


def range_bounds(C: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (n, dof) of the polynomials C (about u) over [u, u + L]: exact for degree <= 3
    (ends and interior stationary points), an enclosure (value at u ± speed bound x L) above."""
    n, d1, dof = C.shape
    if d1 - 1 > 3:
        q0 = C[:, 0]
        span = speed_bounds(C, L) * L[:, None]
        return q0 - span, q0 + span
    Cp = _pad(C, 3)
    c1, c2, c3 = Cp[:, 1], Cp[:, 2], Cp[:, 3]
    Lb = np.broadcast_to(L[:, None], c1.shape)
    cand = [np.zeros_like(c1), Lb]
    a, b, c = 3 * c3, 2 * c2, c1  # q'(t) = a t^2 + b t + c
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        lin = np.where(b != 0, -c / np.where(b != 0, b, 1.0), 0.0)
        r1 = np.where(a != 0, (-b + sq) / np.where(a != 0, 2 * a, 1.0), lin)
        r2 = np.where(a != 0, (-b - sq) / np.where(a != 0, 2 * a, 1.0), lin)
    for r in (r1, r2):
        cand.append(np.where(np.isfinite(r) & (disc >= 0) | (a == 0), np.clip(r, 0.0, Lb), 0.0))
    vals = [((c3 * t + c2) * t + c1) * t + Cp[:, 0] for t in cand]
    return np.minimum.reduce(vals), np.maximum.reduce(vals)


# --------------------------------------------------------------------------- local (configuration-dependent) bound
def _axis(model: pin.Model, k: int) -> np.ndarray:
    j = model.joints[k]
    name = j.shortname()
    for suffix, ax in (("X", (1.0, 0.0, 0.0)), ("Y", (0.0, 1.0, 0.0)), ("Z", (0.0, 0.0, 1.0))):
        if name in (f"JointModelR{suffix}", f"JointModelP{suffix}"):
            return np.array(ax)
    axis = getattr(j, "axis", None)
    if axis is None:
        raise RobotError(f"joint {model.names[k]!r} ({name}): unknown axis, the continuous check cannot bound it")
    a = np.asarray(axis, float).reshape(3)
    return a / np.linalg.norm(a)


class MotionModel:
    """The motion bound of :func:`motion_bound_matrix`, sharpened near a configuration.

    ``rows(Q0, D)`` bounds, for configurations within ``|q - q0| <= D`` (per joint) of each row of Q0, the
    distance of every point of geometry g from the axis of each ancestor revolute joint i: its distance at
    q0 (bounding sphere about the centroid of g's points, from a batched forward kinematics) plus how far
    g can move relative to joint i's frame, ``sum_{k below i} R[g, k] D_k`` (joints above i move g and the
    axis together). The result, capped by the global R, replaces R in the motion bound on that box.
    """

    def __init__(self, robot):
        model, gm = robot.model, robot.collision_model
        self.R = motion_bound_matrix(robot)
        self.kinds = [None] + [_joint_kind(model, k) for k in range(1, model.njoints)]
        self.axes = [None] + [_axis(model, k) for k in range(1, model.njoints)]
        self.cols = [None] + [int(model.joints[k].idx_v) for k in range(1, model.njoints)]
        dof = model.nv
        n = len(gm.geometryObjects)
        self.gjoint = np.array([int(go.parentJoint) for go in gm.geometryObjects])
        self.centre = np.zeros((n, 3))
        self.radius = np.zeros(n)
        for g, go in enumerate(gm.geometryObjects):
            pts = geometry_points(go)
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            self.centre[g] = c
            self.radius[g] = float(np.max(np.linalg.norm(pts - c, axis=1))) + _extent(go)
        self.anc = np.zeros((n, dof), dtype=bool)
        self.U = np.zeros((n, dof, dof))  # U[g, i, k] = R[g, k] for k strictly below i
        for g in range(n):
            chain = _ancestors(model, int(self.gjoint[g]))  # deepest first
            for m, k in enumerate(chain):
                self.anc[g, self.cols[k]] = True
                for kk in chain[:m]:  # strictly below k, on the way to g
                    self.U[g, self.cols[k], self.cols[kk]] = self.R[g, self.cols[kk]]
        colorder = [self.cols[k] for k in range(1, model.njoints)]
        revolute = np.zeros(dof, dtype=bool)
        revolute[colorder] = [self.kinds[k] == "R" for k in range(1, model.njoints)]
        self._sharp = self.anc & revolute[None, :]  # entries the local bound may sharpen
        self._plain = np.where(self.anc, self.R, 0.0)  # the rest: the global bound (prismatic: 1)
        self._axes_arr = np.zeros((model.njoints, 3))  # each joint's axis in its own frame (unit)
        self._axes_arr[1:] = np.stack(self.axes[1:])
        self._col_joint = np.zeros(dof, dtype=np.int64)  # the joint of each column
        self._col_joint[colorder] = np.arange(1, model.njoints)
        self._kin = kinematic_arrays(model)

    def rows(self, Q0: np.ndarray, D: np.ndarray) -> np.ndarray:
        """(n, n_geometries, dof): motion-bound rows valid on the boxes ``|q - Q0[n]| <= D[n]`` (compiled:
        :func:`_motion_rows`, the joints placed by :func:`pathgraph.geometry.sphere_kernels.kinematic_arrays`'
        kinematics)."""
        Q0 = np.ascontiguousarray(Q0, dtype=float)
        D = np.ascontiguousarray(D, dtype=float)
        out = np.empty((Q0.shape[0], self.gjoint.size, self.R.shape[1]))
        _motion_rows(Q0, D, self._kin, self._axes_arr, self._col_joint, self.gjoint, self.centre, self.radius,
                     self.U, self._sharp, self._plain, self.R, out)  # fmt: skip
        return out


@njit(cache=True, nogil=True)
def _motion_rows(Q0, D, kin, axes, col_joint, gjoint, centre, radius, U, sharp, plain, R, out):  # pragma: no cover
    """:meth:`MotionModel.rows` for each row of Q0: where the bound may be sharpened (an ancestor revolute
    joint i of geometry g), min(R[g, i], |(c_g - o_i) x a_i| + radius_g + sum_k U[g, i, k] D_k), else R's."""
    parent, JR, Jp, jkind, axis, iq = kin
    nj = parent.shape[0]
    WR = np.empty((nj, 3, 3))
    Wp = np.empty((nj, 3))
    G, dof = gjoint.shape[0], D.shape[1]
    for k in range(Q0.shape[0]):
        _fk(Q0[k], parent, JR, Jp, jkind, axis, iq, WR, Wp)
        for g in range(G):
            j = gjoint[g]
            cx = WR[j, 0, 0] * centre[g, 0] + WR[j, 0, 1] * centre[g, 1] + WR[j, 0, 2] * centre[g, 2] + Wp[j, 0]
            cy = WR[j, 1, 0] * centre[g, 0] + WR[j, 1, 1] * centre[g, 1] + WR[j, 1, 2] * centre[g, 2] + Wp[j, 1]
            cz = WR[j, 2, 0] * centre[g, 0] + WR[j, 2, 1] * centre[g, 1] + WR[j, 2, 2] * centre[g, 2] + Wp[j, 2]
            for i in range(dof):
                if not sharp[g, i]:
                    out[k, g, i] = plain[g, i]
                    continue
                t = col_joint[i]
                ax = WR[t, 0, 0] * axes[t, 0] + WR[t, 0, 1] * axes[t, 1] + WR[t, 0, 2] * axes[t, 2]
                ay = WR[t, 1, 0] * axes[t, 0] + WR[t, 1, 1] * axes[t, 1] + WR[t, 1, 2] * axes[t, 2]
                az = WR[t, 2, 0] * axes[t, 0] + WR[t, 2, 1] * axes[t, 1] + WR[t, 2, 2] * axes[t, 2]
                rx, ry, rz = cx - Wp[t, 0], cy - Wp[t, 1], cz - Wp[t, 2]
                ex, ey, ez = ry * az - rz * ay, rz * ax - rx * az, rx * ay - ry * ax
                local = math.sqrt(ex * ex + ey * ey + ez * ez) + radius[g]
                for kk in range(dof):
                    local += U[g, i, kk] * D[k, kk]
                out[k, g, i] = min(R[g, i], local)
