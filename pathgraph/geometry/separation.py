"""Separation bounds: the continuous certificate's first, compiled tier (:meth:`CollisionChecker.path_clearance`).

A margin query asks whether every robot geometry is at least M from every obstacle and every self pair at
least M x its weight apart. Coal answers it with GJK on the convex hulls (~10 µs a configuration); most of
its pairs are far apart, and a lower bound on their distance settles them. For two convex sets A and B and
any unit vector n, ``dist(A, B) >= min_A n·x - max_B n·x`` (projection onto n is 1-Lipschitz), and the
maximum of a linear function over a convex hull is its maximum over the hull's vertices. So with

- each robot geometry as the convex hull of its points (mesh vertices, in its joint's frame) grown by a
  radius (0 for a mesh; a primitive's extent, :func:`pathgraph.geometry.clearance.geometry_points`), and a
  ball holding it;
- each obstacle by its support function (box ``n·c + Σ h_i |n·a_i|``, cylinder ``n·c + h |n·a| + r
  sqrt(1 - (n·a)^2)``, sphere ``n·c + r``);

a pair is proven apart by more than its margin when its balls are (a point's distance to the obstacle less
the ball's radius), or along one of a few axes: from the obstacle's closest point to the hull's centre, then
to the hull's vertex that came closest (a step of GJK), and the box's face normals or the cylinder's axis; two
hulls along the line of their centres, then between their closest vertices. A configuration whose every pair
is proven needs no coal query; the rest go to coal as before — a bound can only decline, never pass a pair
coal would fail (tested against coal's distances).

The model is the checker's robot's own geometry (for the verifier: its independent read of the files,
pathgraph/plans/verify.py), hulled here by scipy's qhull — not the planner's sphere model or checker.
Forward kinematics is :func:`pathgraph.geometry.sphere_kernels.kinematic_arrays`' (pinocchio's model, its
oMi to round-off).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pathgraph.errors import RobotError
from pathgraph.geometry.narrowphase import point_dist2
from pathgraph.geometry.sphere_kernels import _fk, kinematic_arrays, obstacle_arrays

__all__ = ["SeparationBounds", "MAX_OBSTACLES"]

#: Scenes of more obstacles skip the bounds (every obstacle is visited per geometry; coal's broad phase is
#: the better tool there).
MAX_OBSTACLES = 256
_TOL = 1e-7  # m: a bound must exceed its margin by this much (round-off of the projections)


class SeparationBounds:
    """The array form of the bounds for one robot and scene. ``apart(Q, margin)`` (n,) is True where every
    robot-obstacle pair of configuration Q[k] is proven farther apart than ``margin`` x the geometry's weight
    and every self pair farther than ``margin`` x the pair's weight. ``of`` gives None where the bounds do
    not apply (a joint kind without closed-form kinematics, or more than MAX_OBSTACLES obstacles)."""

    def __init__(self, hulls: tuple, kin: tuple, scene, weight, pairs, pair_weight):
        self._kin = kin
        self._hulls = hulls
        self._obs = obstacle_arrays(scene)[:4]
        self._weight = np.ascontiguousarray(weight, dtype=float)
        p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self._pairs = (np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]))
        self._pair_weight = np.ascontiguousarray(pair_weight, dtype=float)
        self.stats = {"proven": 0, "declined": 0}  # configurations settled here / left to coal

    @classmethod
    def of(cls, robot, scene, weight, pairs, pair_weight, cache: dict | None = None) -> "SeparationBounds | None":
        """The bounds of ``robot`` (its collision model) in ``scene``, or None where they do not apply.
        ``cache``: a per-robot dict to keep the hulls in (they depend on the robot alone)."""
        if len(scene) > MAX_OBSTACLES or robot.collision_model is None:
            return None
        cache = {} if cache is None else cache
        if "separation" not in cache:
            try:
                cache["separation"] = (hull_arrays(robot.collision_model), kinematic_arrays(robot.model))
            except RobotError:
                cache["separation"] = None
        got = cache["separation"]
        if got is None:
            return None
        return cls(got[0], got[1], scene, weight, pairs, pair_weight)

    def apart(self, Q: np.ndarray, margin: float) -> np.ndarray:
        Q = np.ascontiguousarray(Q, dtype=float)
        out = np.zeros(Q.shape[0], dtype=np.bool_)
        _apart_many(Q, self._kin, self._hulls, self._obs, self._weight, self._pairs, self._pair_weight, margin, out)
        proven = int(out.sum())
        self.stats["proven"] += proven
        self.stats["declined"] += Q.shape[0] - proven
        return out


def hull_arrays(gmodel) -> tuple:
    """Each geometry of ``gmodel`` as (parent joint (G,), hull vertices in the joint's frame (V, 3) with
    offsets (G + 1,), growth radius (G,), ball centre (G, 3) and radius (G,) holding the grown hull, and the
    box holding the vertices: centre (G, 3), half sides (G, 3), in the joint's frame)."""
    from scipy.spatial import ConvexHull, QhullError

    from pathgraph.geometry.clearance import _extent, geometry_points

    objects = list(gmodel.geometryObjects)
    joint = np.array([int(go.parentJoint) for go in objects], dtype=np.int64)
    verts, start = [], [0]
    grow = np.zeros(len(objects))
    centre = np.zeros((len(objects), 3))
    radius = np.zeros(len(objects))
    half = np.zeros((len(objects), 3))
    for g, go in enumerate(objects):
        pts = geometry_points(go)
        grow[g] = _extent(go)
        if pts.shape[0] > 4:
            try:
                pts = pts[ConvexHull(pts).vertices]  # the same hull, fewer points to project
            except QhullError:  # flat or degenerate: every point
                pass
        c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        centre[g] = c
        half[g] = 0.5 * (pts.max(axis=0) - pts.min(axis=0))
        radius[g] = float(np.max(np.linalg.norm(pts - c, axis=1))) + grow[g]
        verts.append(pts)
        start.append(start[-1] + pts.shape[0])
    V = np.ascontiguousarray(np.concatenate(verts) if verts else np.zeros((0, 3)))
    return joint, V, np.array(start, dtype=np.int64), grow, centre, radius, centre.copy(), half


# --------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _world(WR, Wp, j, x, y, z):
    return (
        WR[j, 0, 0] * x + WR[j, 0, 1] * y + WR[j, 0, 2] * z + Wp[j, 0],
        WR[j, 1, 0] * x + WR[j, 1, 1] * y + WR[j, 1, 2] * z + Wp[j, 1],
        WR[j, 2, 0] * x + WR[j, 2, 1] * y + WR[j, 2, 2] * z + Wp[j, 2],
    )


@njit(cache=True)
def _lowest(WR, Wp, j, V, v0, v1, nx, ny, nz, floor):
    """(min of n·x over the vertices V[v0:v1] of a geometry on joint j, placed; the vertex attaining it), or
    as soon as a vertex is at or below ``floor``: (its n·x, it) — the bound has failed there."""
    lx = WR[j, 0, 0] * nx + WR[j, 1, 0] * ny + WR[j, 2, 0] * nz  # n in the joint's frame
    ly = WR[j, 0, 1] * nx + WR[j, 1, 1] * ny + WR[j, 2, 1] * nz
    lz = WR[j, 0, 2] * nx + WR[j, 1, 2] * ny + WR[j, 2, 2] * nz
    shift = nx * Wp[j, 0] + ny * Wp[j, 1] + nz * Wp[j, 2]
    stop = floor - shift
    best, arg = np.inf, v0
    for v in range(v0, v1):
        d = lx * V[v, 0] + ly * V[v, 1] + lz * V[v, 2]
        if d < best:
            best, arg = d, v
            if d <= stop:
                break
    return best + shift, arg


@njit(cache=True, inline="always")
def _support(kind, R, P, H, o, nx, ny, nz):
    """max of n·x over obstacle o (n a unit vector)."""
    c = nx * P[o, 0] + ny * P[o, 1] + nz * P[o, 2]
    if kind[o] == 2:
        return c + H[o, 0]
    a0 = nx * R[o, 0, 0] + ny * R[o, 1, 0] + nz * R[o, 2, 0]
    a1 = nx * R[o, 0, 1] + ny * R[o, 1, 1] + nz * R[o, 2, 1]
    a2 = nx * R[o, 0, 2] + ny * R[o, 1, 2] + nz * R[o, 2, 2]
    if kind[o] == 0:
        return c + H[o, 0] * abs(a0) + H[o, 1] * abs(a1) + H[o, 2] * abs(a2)
    return c + H[o, 2] * abs(a2) + H[o, 0] * math.sqrt(max(0.0, 1.0 - a2 * a2))


@njit(cache=True, inline="always")
def _closest(kind, R, P, H, o, x, y, z):
    """The point of obstacle o closest to (x, y, z) (the point itself inside)."""
    dx, dy, dz = x - P[o, 0], y - P[o, 1], z - P[o, 2]
    if kind[o] == 2:
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d <= H[o, 0]:
            return x, y, z
        f = H[o, 0] / d
        return P[o, 0] + f * dx, P[o, 1] + f * dy, P[o, 2] + f * dz
    lx = R[o, 0, 0] * dx + R[o, 1, 0] * dy + R[o, 2, 0] * dz
    ly = R[o, 0, 1] * dx + R[o, 1, 1] * dy + R[o, 2, 1] * dz
    lz = R[o, 0, 2] * dx + R[o, 1, 2] * dy + R[o, 2, 2] * dz
    if kind[o] == 0:
        lx = min(max(lx, -H[o, 0]), H[o, 0])
        ly = min(max(ly, -H[o, 1]), H[o, 1])
    else:
        rr = math.sqrt(lx * lx + ly * ly)
        if rr > H[o, 0]:
            lx, ly = lx * H[o, 0] / rr, ly * H[o, 0] / rr
    lz = min(max(lz, -H[o, 2]), H[o, 2])
    return (
        P[o, 0] + R[o, 0, 0] * lx + R[o, 0, 1] * ly + R[o, 0, 2] * lz,
        P[o, 1] + R[o, 1, 0] * lx + R[o, 1, 1] * ly + R[o, 1, 2] * lz,
        P[o, 2] + R[o, 2, 0] * lx + R[o, 2, 1] * ly + R[o, 2, 2] * lz,
    )


@njit(cache=True, inline="always")
def _box_lowest(WR, Wp, j, bc, bh, g, nx, ny, nz):
    """A lower bound of n·x over geometry g on joint j: its box (centre bc[g], half sides bh[g] in the joint's
    frame, holding its vertices)."""
    lx = WR[j, 0, 0] * nx + WR[j, 1, 0] * ny + WR[j, 2, 0] * nz
    ly = WR[j, 0, 1] * nx + WR[j, 1, 1] * ny + WR[j, 2, 1] * nz
    lz = WR[j, 0, 2] * nx + WR[j, 1, 2] * ny + WR[j, 2, 2] * nz
    c = lx * bc[g, 0] + ly * bc[g, 1] + lz * bc[g, 2] - abs(lx) * bh[g, 0] - abs(ly) * bh[g, 1] - abs(lz) * bh[g, 2]
    return c + nx * Wp[j, 0] + ny * Wp[j, 1] + nz * Wp[j, 2]


@njit(cache=True, inline="always")
def _obstacle_apart(WR, Wp, g, o, m, hulls, obs, axes):
    """True if geometry g is proven farther than m from obstacle o (``axes`` (4, 3) scratch)."""
    joint, V, start, grow, centre, radius, bc, bh = hulls
    kind, R, P, H = obs
    j = joint[g]
    cx, cy, cz = _world(WR, Wp, j, centre[g, 0], centre[g, 1], centre[g, 2])
    if math.sqrt(point_dist2(kind, R, P, H, o, cx, cy, cz)) - radius[g] > m + _TOL:
        return True
    # axes: from the obstacle's closest point to the centre, a box's face normals or a cylinder's axis (each
    # turned towards the centre); tried on the geometry's box first, then on its vertices
    na = 0
    px, py, pz = _closest(kind, R, P, H, o, cx, cy, cz)
    nx, ny, nz = cx - px, cy - py, cz - pz
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    if n > 1e-12:
        axes[0, 0], axes[0, 1], axes[0, 2] = nx / n, ny / n, nz / n
        na = 1
    if kind[o] != 2:
        for a in range(0 if kind[o] == 0 else 2, 3):
            nx, ny, nz = R[o, 0, a], R[o, 1, a], R[o, 2, a]
            if nx * (cx - P[o, 0]) + ny * (cy - P[o, 1]) + nz * (cz - P[o, 2]) < 0.0:
                nx, ny, nz = -nx, -ny, -nz
            axes[na, 0], axes[na, 1], axes[na, 2] = nx, ny, nz
            na += 1
    need = m + _TOL + grow[g]
    for a in range(na):
        nx, ny, nz = axes[a, 0], axes[a, 1], axes[a, 2]
        if _box_lowest(WR, Wp, j, bc, bh, g, nx, ny, nz) - _support(kind, R, P, H, o, nx, ny, nz) > need:
            return True
    v0, v1 = start[g], start[g + 1]
    arg = v0
    for a in range(na):
        nx, ny, nz = axes[a, 0], axes[a, 1], axes[a, 2]
        sup = _support(kind, R, P, H, o, nx, ny, nz) + need
        low, at = _lowest(WR, Wp, j, V, v0, v1, nx, ny, nz, sup)
        if low > sup:
            return True
        if a == 0:
            arg = at
    if na == 0:
        return False
    # a step of GJK: the direction from the obstacle's point closest to the vertex that came closest
    x, y, z = _world(WR, Wp, j, V[arg, 0], V[arg, 1], V[arg, 2])
    px, py, pz = _closest(kind, R, P, H, o, x, y, z)
    nx, ny, nz = x - px, y - py, z - pz
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    if n < 1e-12:
        return False
    nx, ny, nz = nx / n, ny / n, nz / n
    sup = _support(kind, R, P, H, o, nx, ny, nz) + need
    low, _ = _lowest(WR, Wp, j, V, v0, v1, nx, ny, nz, sup)
    return low > sup


@njit(cache=True, inline="always")
def _self_apart(WR, Wp, a, b, m, hulls):
    """True if geometries a and b are proven farther than m apart."""
    joint, V, start, grow, centre, radius, bc, bh = hulls
    ja, jb = joint[a], joint[b]
    ax, ay, az = _world(WR, Wp, ja, centre[a, 0], centre[a, 1], centre[a, 2])
    bx, by, bz = _world(WR, Wp, jb, centre[b, 0], centre[b, 1], centre[b, 2])
    nx, ny, nz = bx - ax, by - ay, bz - az
    for it in range(2):  # the centres' line, then the line between the vertices that came closest
        n = math.sqrt(nx * nx + ny * ny + nz * nz)
        if n < 1e-12:
            return False
        nx, ny, nz = nx / n, ny / n, nz / n
        if it == 0:
            if n - radius[a] - radius[b] > m + _TOL:
                return True
            low = _box_lowest(WR, Wp, jb, bc, bh, b, nx, ny, nz) + _box_lowest(WR, Wp, ja, bc, bh, a, -nx, -ny, -nz)
            if low - grow[a] - grow[b] > m + _TOL:
                return True
        neg_a, va = _lowest(WR, Wp, ja, V, start[a], start[a + 1], -nx, -ny, -nz, -np.inf)
        need = m + _TOL + grow[a] + grow[b] - neg_a
        low_b, vb = _lowest(WR, Wp, jb, V, start[b], start[b + 1], nx, ny, nz, need)
        if low_b > need:
            return True
        px, py, pz = _world(WR, Wp, ja, V[va, 0], V[va, 1], V[va, 2])
        qx, qy, qz = _world(WR, Wp, jb, V[vb, 0], V[vb, 1], V[vb, 2])
        nx, ny, nz = qx - px, qy - py, qz - pz
    return False


@njit(cache=True, nogil=True)
def _apart_many(Q, kin, hulls, obs, weight, pairs, pair_weight, margin, out):  # pragma: no cover - compiled
    parent, JR, Jp, jkind, axis, iq = kin
    nj = parent.shape[0]
    WR = np.empty((nj, 3, 3))
    Wp = np.empty((nj, 3))
    G, n_obs = weight.shape[0], obs[0].shape[0]
    axes = np.empty((4, 3))
    pa, pb = pairs
    joint, centre, radius = hulls[0], hulls[4], hulls[5]
    kind, R, P, H = obs
    for k in range(Q.shape[0]):
        _fk(Q[k], parent, JR, Jp, jkind, axis, iq, WR, Wp)
        ok = True
        for g in range(G):
            need = margin * weight[g] + _TOL + radius[g]
            cx, cy, cz = _world(WR, Wp, joint[g], centre[g, 0], centre[g, 1], centre[g, 2])
            for o in range(n_obs):  # the balls here (no call, no reference counting); the rest by axes
                d2 = point_dist2(kind, R, P, H, o, cx, cy, cz)
                if d2 > need * need:
                    continue
                if not _obstacle_apart(WR, Wp, g, o, margin * weight[g], hulls, obs, axes):
                    ok = False
                    break
            if not ok:
                break
        if ok:
            for p in range(pa.shape[0]):
                a, b = pa[p], pb[p]
                ax, ay, az = _world(WR, Wp, joint[a], centre[a, 0], centre[a, 1], centre[a, 2])
                bx, by, bz = _world(WR, Wp, joint[b], centre[b, 0], centre[b, 1], centre[b, 2])
                reach = margin * pair_weight[p] + _TOL + radius[a] + radius[b]
                if (bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2 > reach * reach:
                    continue
                if not _self_apart(WR, Wp, pa[p], pb[p], margin * pair_weight[p], hulls):
                    ok = False
                    break
        out[k] = ok
