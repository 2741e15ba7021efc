"""Separation bounds: the continuous certificate's first, compiled tier (:meth:`CollisionChecker.path_clearance`).

A margin query asks whether every robot geometry is at least M from every obstacle and every self pair at
least M x its weight apart. Coal answers it with GJK on the convex hulls (~10-20 µs a configuration through
pinocchio). Here each pair is bounded both ways: for convex sets A and B and any unit vector n,
``dist(A, B) >= min_B n·x - max_A n·x`` (projection onto n is 1-Lipschitz; over a hull the extremes are at
its vertices), and ``dist(A, B) <= |x|`` for any point x of the difference B - A. With

- each robot geometry the convex hull of its points (mesh vertices, in its joint's frame) grown by a radius
  (0 for a mesh; a primitive is its centre grown by its extent, :func:`pathgraph.geometry.clearance.geometry_points`),
  with a ball and a box (in the joint's frame) holding it;
- each obstacle its support function (box ``n·c + Σ h_i |n·a_i|``, cylinder ``n·c + h |n·a| + r
  sqrt(1 - (n·a)^2)``, sphere ``n·c + r``) and support point;

a pair is tried on its balls, then along a few axes on the geometry's box (from the obstacle's closest point
to the centre, a box's face normals, a cylinder's axis; two hulls: their centres' line), then by GJK on the
vertices: a simplex of up to three points of the difference, the support point along the direction to its
point nearest the origin added at each step (Ericson's closest point of a triangle). It is **apart** once
a lower bound clears its margin, **near** once a point of the difference lies inside it (only where the
hulls are the shapes queried, not for the meshes), else undecided after 16 steps. A configuration with every
pair apart, or one pair near, needs no coal query; the rest go to coal as before, so the answers are coal's
(tested against coal's exact hull distances).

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
from pathgraph.geometry.narrowphase import point_dist2, to_frame
from pathgraph.geometry.sphere_kernels import _fk, kinematic_arrays, obstacle_arrays

__all__ = ["SeparationBounds", "MAX_BOUNDED_OBSTACLES", "APART", "NEAR", "UNDECIDED"]

#: Scenes of more obstacles skip the bounds (every obstacle is visited per geometry; coal's broad phase is
#: the better tool there).
MAX_BOUNDED_OBSTACLES = 256
_TOL = 1e-7  # m: a bound must exceed its margin by this much (round-off of the projections)
_NEAR = 1e-6  # m: a pair is certainly within its margin when a point of their difference is this much closer
_CONVERGED = 1e-7  # m: upper and lower bounds this close: no further step
_ITERATIONS = 16  # GJK steps per pair at most
APART, NEAR, UNDECIDED = 1, 2, 0


class SeparationBounds:
    """The array form of the bounds for one robot and scene: :meth:`verdicts` per configuration at a margin
    (robot-obstacle pairs at ``margin`` x the geometry's weight, self pairs at ``margin`` x the pair's weight),
    :meth:`apart` where every pair is proven farther than its margin. ``of`` gives None where the bounds do
    not apply (a joint kind without closed-form kinematics, or more than MAX_BOUNDED_OBSTACLES obstacles)."""

    def __init__(self, hulls: tuple, kin: tuple, scene, weight, pairs, pair_weight):
        self._kin = kin
        self._hulls = hulls
        self._obs = obstacle_arrays(scene)[:4]
        self._weight = np.ascontiguousarray(weight, dtype=float)
        p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self._pairs = (np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]))
        self._pair_weight = np.ascontiguousarray(pair_weight, dtype=float)

    @classmethod
    def of(cls, robot, scene, weight, pairs, pair_weight, cache: dict | None = None) -> "SeparationBounds | None":
        """The bounds of ``robot`` (its collision model) in ``scene``, or None where they do not apply.
        ``cache``: a per-robot dict to keep the hulls in (they depend on the robot alone)."""
        if len(scene) > MAX_BOUNDED_OBSTACLES or robot.collision_model is None:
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

    def verdicts(self, Q: np.ndarray, margin: float, upper: bool = True) -> np.ndarray:
        """(n,) int8 per configuration: APART (every pair proven farther than its margin), NEAR (some pair
        certainly closer: a point of the two shapes' difference is; only with ``upper``, where the hulls are the
        shapes checked) or UNDECIDED (coal decides)."""
        Q = np.ascontiguousarray(Q, dtype=float)
        out = np.zeros(Q.shape[0], dtype=np.int8)
        args = (self._kin, self._hulls, self._obs, self._weight, self._pairs, self._pair_weight)
        _verdicts(Q, *args, margin, upper, out)
        return out

    def apart(self, Q: np.ndarray, margin: float) -> np.ndarray:
        """(n,) True where every pair of Q[k] is proven farther apart than its margin."""
        return self.verdicts(Q, margin, upper=False) == APART


def hull_arrays(gmodel) -> tuple:
    """Each geometry of ``gmodel`` as (parent joint (G,), hull vertices in the joint's frame (V, 3) with
    offsets (G + 1,), growth radius (G,), centre (G, 3) of the box holding the vertices, the ball's radius (G,)
    about it holding the grown hull, the box's half sides (G, 3) (in the joint's frame), and the hull's edge
    graph as CSR over the vertices: offsets (V + 1,), neighbours)."""
    from pathgraph.geometry.clearance import _extent, geometry_points

    objects = list(gmodel.geometryObjects)
    joint = np.array([int(go.parentJoint) for go in objects], dtype=np.int64)
    verts, start, edges = [], [0], []
    grow = np.zeros(len(objects))
    centre = np.zeros((len(objects), 3))
    radius = np.zeros(len(objects))
    half = np.zeros((len(objects), 3))
    for g, go in enumerate(objects):
        pts = geometry_points(go)
        grow[g] = _extent(go)
        pairs = None
        if pts.shape[0] > 4:
            hull = _hull(go)
            if hull is not None:  # else flat or degenerate: every point, every pair an edge
                pts, pairs = hull
        if pairs is None:
            i, k = np.triu_indices(pts.shape[0], 1)
            pairs = np.stack([i, k], axis=1)
        edges.append(np.concatenate([pairs, pairs[:, ::-1]]) + start[-1])
        c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        centre[g] = c
        half[g] = 0.5 * (pts.max(axis=0) - pts.min(axis=0))
        radius[g] = float(np.max(np.linalg.norm(pts - c, axis=1))) + grow[g]
        verts.append(pts)
        start.append(start[-1] + pts.shape[0])
    V = np.ascontiguousarray(np.concatenate(verts) if verts else np.zeros((0, 3)))
    E = np.unique(np.concatenate(edges), axis=0) if edges else np.zeros((0, 2), dtype=np.int64)
    nptr = np.zeros(V.shape[0] + 1, dtype=np.int64)
    np.add.at(nptr, E[:, 0] + 1, 1)
    nbr = np.ascontiguousarray(E[:, 1], dtype=np.int64)  # sorted by the first column: CSR rows in order
    return joint, V, np.array(start, dtype=np.int64), grow, centre, radius, half, np.cumsum(nptr), nbr


def _hull(go) -> tuple[np.ndarray, np.ndarray] | None:
    """The convex hull of a mesh (or convex) geometry object, by coal's qhull: (its vertices (k, 3) in the
    parent joint's frame, its edges (m, 2) as index pairs into them), or None where qhull finds no hull (flat
    or degenerate). Coal's qhull, not scipy's: the verifier needs coal anyway, scipy.spatial would cost its
    import (~0.15-0.4 s) in every process's first certificate."""
    import coal

    g = go.geometry
    try:
        if isinstance(g, coal.BVHModelBase):
            g = g.clone()
            g.buildConvexHull(True, "Qt")  # as the verifier's coal checker does (coal_checker.py)
            c = g.convex
        else:
            c = g  # a Convex already: its points and edge graph
        local = np.asarray(c.points(), dtype=float).reshape(-1, 3)
        nb = [c.neighbors(i) for i in range(int(c.num_points))]
    except Exception:  # noqa: BLE001 - qhull's error on a flat set: every point kept instead
        return None
    if local.shape[0] < 4 or not all(nb):
        return None
    M = go.placement
    pairs = np.array([(i, k) for i, row in enumerate(nb) for k in row], dtype=np.int64).reshape(-1, 2)
    return local @ M.rotation.T + M.translation, pairs


# --------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _world(WR, Wp, j, x, y, z):
    return (
        WR[j, 0, 0] * x + WR[j, 0, 1] * y + WR[j, 0, 2] * z + Wp[j, 0],
        WR[j, 1, 0] * x + WR[j, 1, 1] * y + WR[j, 1, 2] * z + Wp[j, 1],
        WR[j, 2, 0] * x + WR[j, 2, 1] * y + WR[j, 2, 2] * z + Wp[j, 2],
    )


@njit(cache=True, inline="always")
def _climb(WR, Wp, j, V, nptr, nbr, v, nx, ny, nz):
    """(min of n·x over a hull's vertices, placed on joint j; the vertex attaining it) by steepest descent on
    the hull's edge graph from vertex v: on a convex polytope a vertex no neighbour improves on is a minimum
    of any linear function (its edges span the polytope's cone there)."""
    lx, ly, lz = to_frame(WR, j, nx, ny, nz)
    best = lx * V[v, 0] + ly * V[v, 1] + lz * V[v, 2]
    while True:
        nxt = v
        for e in range(nptr[v], nptr[v + 1]):
            u = nbr[e]
            d = lx * V[u, 0] + ly * V[u, 1] + lz * V[u, 2]
            if d < best:
                best, nxt = d, u
        if nxt == v:
            break
        v = nxt
    return best + nx * Wp[j, 0] + ny * Wp[j, 1] + nz * Wp[j, 2], v


@njit(cache=True, inline="always")
def _support(kind, R, P, H, o, nx, ny, nz):
    """max of n·x over obstacle o (n a unit vector): n at its support point."""
    sx, sy, sz = _support_point(kind, R, P, H, o, nx, ny, nz)
    return nx * sx + ny * sy + nz * sz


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
    lx, ly, lz = to_frame(R, o, dx, dy, dz)
    if kind[o] == 0:
        lx = min(max(lx, -H[o, 0]), H[o, 0])
        ly = min(max(ly, -H[o, 1]), H[o, 1])
    else:
        rr = math.sqrt(lx * lx + ly * ly)
        if rr > H[o, 0]:
            lx, ly = lx * H[o, 0] / rr, ly * H[o, 0] / rr
    lz = min(max(lz, -H[o, 2]), H[o, 2])
    return _world(R, P, o, lx, ly, lz)


@njit(cache=True, inline="always")
def _box_lowest(WR, Wp, j, centre, half, g, nx, ny, nz):
    """A lower bound of n·x over geometry g on joint j: its box (centre bc[g], half sides bh[g] in the joint's
    frame, holding its vertices)."""
    lx, ly, lz = to_frame(WR, j, nx, ny, nz)
    c = lx * centre[g, 0] + ly * centre[g, 1] + lz * centre[g, 2]
    c -= abs(lx) * half[g, 0] + abs(ly) * half[g, 1] + abs(lz) * half[g, 2]
    return c + nx * Wp[j, 0] + ny * Wp[j, 1] + nz * Wp[j, 2]


@njit(cache=True, inline="always")
def _support_point(kind, R, P, H, o, nx, ny, nz):
    """A point of obstacle o where n·x is largest (n a unit vector)."""
    if kind[o] == 2:
        return P[o, 0] + H[o, 0] * nx, P[o, 1] + H[o, 0] * ny, P[o, 2] + H[o, 0] * nz
    a0, a1, a2 = to_frame(R, o, nx, ny, nz)
    if kind[o] == 0:
        l0 = H[o, 0] if a0 >= 0.0 else -H[o, 0]
        l1 = H[o, 1] if a1 >= 0.0 else -H[o, 1]
    else:
        rr = math.sqrt(a0 * a0 + a1 * a1)
        l0, l1 = (H[o, 0] * a0 / rr, H[o, 0] * a1 / rr) if rr > 1e-12 else (0.0, 0.0)
    l2 = H[o, 2] if a2 >= 0.0 else -H[o, 2]
    return _world(R, P, o, l0, l1, l2)


@njit(cache=True, inline="always")
def _triangle_closest(ax, ay, az, bx, by, bz, cx, cy, cz):
    """The point of triangle abc closest to the origin and which corners it needs (bits 1 a, 2 b, 4 c)
    (Ericson, Real-Time Collision Detection, 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    d1 = -(abx * ax + aby * ay + abz * az)
    d2 = -(acx * ax + acy * ay + acz * az)
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 1
    d3 = -(abx * bx + aby * by + abz * bz)
    d4 = -(acx * bx + acy * by + acz * bz)
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 3
    d5 = -(abx * cx + aby * cy + abz * cz)
    d6 = -(acx * cx + acy * cy + acz * cz)
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 4
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 5
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 6
    den = va + vb + vc
    if den <= 0.0:  # degenerate (a line): its corners' nearest
        return ax, ay, az, 1
    v, w = vb / den, vc / den
    return ax + v * abx + w * acx, ay + v * aby + w * acy, az + v * abz + w * acz, 7


@njit(cache=True, inline="always")
def _keep(S, mask, a, b, c):
    """S[:k] = the rows a, b, c (3-vectors) that ``mask`` selects; returns k."""
    k = 0
    for bit, r in ((1, a), (2, b), (4, c)):
        if mask & bit:
            S[k, 0], S[k, 1], S[k, 2] = r[0], r[1], r[2]
            k += 1
    return k


@njit(cache=True, inline="always")
def _simplex_add(S, k, wx, wy, wz):
    """GJK's step: add w to the simplex S[:k] (points of the shapes' difference), keep the face of the result
    nearest the origin. Returns (its size, the nearest point); the size is 0 where w brought nothing nearer."""
    w = (wx, wy, wz)
    a = (S[0, 0], S[0, 1], S[0, 2])
    if k == 1:  # the segment a-w
        dx, dy, dz = wx - a[0], wy - a[1], wz - a[2]
        dd = dx * dx + dy * dy + dz * dz
        t = -(a[0] * dx + a[1] * dy + a[2] * dz) / dd if dd > 0.0 else 0.0
        if t <= 0.0:
            return 0, a[0], a[1], a[2]
        if t >= 1.0:
            S[0, 0], S[0, 1], S[0, 2] = wx, wy, wz
            return 1, wx, wy, wz
        S[1, 0], S[1, 1], S[1, 2] = wx, wy, wz
        return 2, a[0] + t * dx, a[1] + t * dy, a[2] + t * dz
    b = (S[1, 0], S[1, 1], S[1, 2])
    if k == 2:
        px, py, pz, mask = _triangle_closest(a[0], a[1], a[2], b[0], b[1], b[2], wx, wy, wz)
        if mask & 4 == 0:
            return 0, px, py, pz
        return _keep(S, mask, a, b, w), px, py, pz
    c = (S[2, 0], S[2, 1], S[2, 2])
    best, bx_, by_, bz_, bm, which = np.inf, 0.0, 0.0, 0.0, 0, 0
    for t in range(3):  # the faces of the tetrahedron through w (abc was the nearest before)
        u, v = (a, b) if t == 0 else ((b, c) if t == 1 else (a, c))
        px, py, pz, mask = _triangle_closest(u[0], u[1], u[2], v[0], v[1], v[2], wx, wy, wz)
        d = px * px + py * py + pz * pz
        if d < best:
            best, bx_, by_, bz_, bm, which = d, px, py, pz, mask, t
    if bm & 4 == 0:
        return 0, bx_, by_, bz_
    u, v = (a, b) if which == 0 else ((b, c) if which == 1 else (a, c))
    return _keep(S, bm, u, v, w), bx_, by_, bz_


@njit(cache=True, inline="always")
def _obstacle_pair(WR, Wp, g, o, m, hulls, obs, upper, S):
    """APART if geometry g is proven farther than m from obstacle o, NEAR if it is certainly closer (with
    ``upper``: the hull itself is the checked shape), else UNDECIDED."""
    joint, V, start, grow, centre, radius, half, nptr, nbr = hulls
    kind, R, P, H = obs
    j = joint[g]
    need = m + _TOL + grow[g]
    cx, cy, cz = _world(WR, Wp, j, centre[g, 0], centre[g, 1], centre[g, 2])
    # cheap axes on the geometry's box: from the obstacle's closest point to the centre, a box's face normals or
    # a cylinder's axis (each turned towards the centre)
    px, py, pz = _closest(kind, R, P, H, o, cx, cy, cz)
    nx, ny, nz = cx - px, cy - py, cz - pz
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    if n > 1e-12:
        nx, ny, nz = nx / n, ny / n, nz / n
        if _box_lowest(WR, Wp, j, centre, half, g, nx, ny, nz) - _support(kind, R, P, H, o, nx, ny, nz) > need:
            return APART
    else:
        nx, ny, nz = cx - P[o, 0], cy - P[o, 1], cz - P[o, 2] + 1e-9
        n = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / n, ny / n, nz / n
    if kind[o] != 2:
        for a in range(0 if kind[o] == 0 else 2, 3):
            ax, ay, az = R[o, 0, a], R[o, 1, a], R[o, 2, a]
            if ax * (cx - P[o, 0]) + ay * (cy - P[o, 1]) + az * (cz - P[o, 2]) < 0.0:
                ax, ay, az = -ax, -ay, -az
            if _box_lowest(WR, Wp, j, centre, half, g, ax, ay, az) - _support(kind, R, P, H, o, ax, ay, az) > need:
                return APART
    # GJK on D = hull - obstacle, from the hull's vertex lowest along that axis less the obstacle's point nearest it
    _, arg = _climb(WR, Wp, j, V, nptr, nbr, start[g], nx, ny, nz)
    hx, hy, hz = _world(WR, Wp, j, V[arg, 0], V[arg, 1], V[arg, 2])
    px, py, pz = _closest(kind, R, P, H, o, hx, hy, hz)
    return _gjk(WR, Wp, hulls, obs, g, arg, o, -1, hx - px, hy - py, hz - pz, m, need, upper, S)


@njit(cache=True, inline="always")
def _self_pair(WR, Wp, a, b, m, hulls, obs, upper, S):
    """APART if geometries a and b are proven farther than m apart, NEAR if certainly closer (``upper``), else
    UNDECIDED."""
    joint, V, start, grow, centre, radius, half, nptr, nbr = hulls
    ja, jb = joint[a], joint[b]
    need = m + _TOL + grow[a] + grow[b]
    ax, ay, az = _world(WR, Wp, ja, centre[a, 0], centre[a, 1], centre[a, 2])
    bx, by, bz = _world(WR, Wp, jb, centre[b, 0], centre[b, 1], centre[b, 2])
    nx, ny, nz = bx - ax, by - ay, bz - az
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    if n < 1e-12:
        return UNDECIDED
    nx, ny, nz = nx / n, ny / n, nz / n
    low = _box_lowest(WR, Wp, jb, centre, half, b, nx, ny, nz)
    if low + _box_lowest(WR, Wp, ja, centre, half, a, -nx, -ny, -nz) > need:
        return APART
    # GJK on D = B - A, from the difference of the two vertices extreme along the centres' line
    _, va = _climb(WR, Wp, ja, V, nptr, nbr, start[a], -nx, -ny, -nz)
    _, vb = _climb(WR, Wp, jb, V, nptr, nbr, start[b], nx, ny, nz)
    px, py, pz = _world(WR, Wp, ja, V[va, 0], V[va, 1], V[va, 2])
    qx, qy, qz = _world(WR, Wp, jb, V[vb, 0], V[vb, 1], V[vb, 2])
    return _gjk(WR, Wp, hulls, obs, b, vb, a, va, qx - px, qy - py, qz - pz, m, need, upper, S)


@njit(cache=True, inline="always")
def _gjk(WR, Wp, hulls, obs, b, vb, other, va, x, y, z, m, need, upper, S):
    """GJK on D = B - A from the point (x, y, z) of D: B the hull of geometry b (``vb`` its vertex there), A
    obstacle ``other`` (``va`` < 0) or the hull of geometry ``other`` (``va`` its vertex there). x is the point
    of a simplex of D nearest the origin (|x| bounds the distance from above), n = x / |x| bounds it from below
    by min over D of n·d (B's lowest vertex less A's highest point along n): APART once that clears ``need``,
    NEAR (with ``upper``) once |x| is inside the margin m, else UNDECIDED."""
    joint, V, nptr, nbr = hulls[0], hulls[1], hulls[7], hulls[8]
    kind, R, P, H = obs
    jb, ja = joint[b], joint[other] if va >= 0 else 0
    S[0, 0], S[0, 1], S[0, 2] = x, y, z
    k = 1
    for _ in range(_ITERATIONS):
        n = math.sqrt(x * x + y * y + z * z)
        if upper and n < m - _NEAR:
            return NEAR
        if n < 1e-12:
            return NEAR if upper and m > _NEAR else UNDECIDED
        nx, ny, nz = x / n, y / n, z / n
        _, vb = _climb(WR, Wp, jb, V, nptr, nbr, vb, nx, ny, nz)
        qx, qy, qz = _world(WR, Wp, jb, V[vb, 0], V[vb, 1], V[vb, 2])
        if va < 0:
            px, py, pz = _support_point(kind, R, P, H, other, nx, ny, nz)
        else:
            _, va = _climb(WR, Wp, ja, V, nptr, nbr, va, -nx, -ny, -nz)
            px, py, pz = _world(WR, Wp, ja, V[va, 0], V[va, 1], V[va, 2])
        wx, wy, wz = qx - px, qy - py, qz - pz
        lower = nx * wx + ny * wy + nz * wz
        if lower > need:
            return APART
        if n - lower < _CONVERGED:
            break
        k, x, y, z = _simplex_add(S, k, wx, wy, wz)
        if k == 0:
            break
    return UNDECIDED


@njit(cache=True, nogil=True)
def _verdicts(Q, kin, hulls, obs, weight, pairs, pair_weight, margin, upper, out):  # pragma: no cover - compiled
    """out[k]: APART (every pair proven), NEAR (some pair certainly within its margin) or UNDECIDED."""
    parent, JR, Jp, jkind, axis, iq = kin
    nj = parent.shape[0]
    WR = np.empty((nj, 3, 3))
    Wp = np.empty((nj, 3))
    S = np.empty((3, 3))  # the GJK simplex
    G, n_obs = weight.shape[0], obs[0].shape[0]
    pa, pb = pairs
    joint, centre, radius = hulls[0], hulls[4], hulls[5]
    kind, R, P, H = obs
    for k in range(Q.shape[0]):
        _fk(Q[k], parent, JR, Jp, jkind, axis, iq, WR, Wp)
        verdict = APART
        for g in range(G):
            m = margin * weight[g]
            need = m + _TOL + radius[g]
            cx, cy, cz = _world(WR, Wp, joint[g], centre[g, 0], centre[g, 1], centre[g, 2])
            for o in range(n_obs):  # the balls here (no call, no reference counting); the rest pair by pair
                if point_dist2(kind, R, P, H, o, cx, cy, cz) > need * need:
                    continue
                got = _obstacle_pair(WR, Wp, g, o, m, hulls, obs, upper, S)
                if got != APART:
                    verdict = got
                    if got == NEAR:
                        break
            if verdict == NEAR:
                break
        if verdict != NEAR:
            for p in range(pa.shape[0]):
                a, b = pa[p], pb[p]
                m = margin * pair_weight[p]
                ax, ay, az = _world(WR, Wp, joint[a], centre[a, 0], centre[a, 1], centre[a, 2])
                bx, by, bz = _world(WR, Wp, joint[b], centre[b, 0], centre[b, 1], centre[b, 2])
                reach = m + _TOL + radius[a] + radius[b]
                if (bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2 > reach * reach:
                    continue
                got = _self_pair(WR, Wp, a, b, m, hulls, obs, upper, S)
                if got != APART:
                    verdict = got
                    if got == NEAR:
                        break
        out[k] = verdict
