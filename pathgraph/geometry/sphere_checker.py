"""The ``"spheres"`` collision backend: batched compiled checks on the conservative sphere model, coal where
they cannot decide.

For a batch of configurations (one compiled kernel, chunks on threads without the GIL): forward kinematics
of the joints, then per link its sphere tree (pathgraph/geometry/spheres.py) against the scene's boxes,
cylinders and spheres — coarse to fine, a cleared node skipping its subtree — and against the trees of the
links it may touch (``self_collision_pairs``); the exact tests are pathgraph/geometry/narrowphase.py's.
Each configuration gets one of three verdicts, and none is a guess:

* **free** — every ball clears every obstacle and every checked link, or where a leaf ball overlaps, the
  mesh triangles it holds pieces of are separated from the obstacle (box, sphere) or from the other leaf's
  triangles by more than 1e-6 m on a separating axis (13 axes triangle-box, 17 triangle-triangle);
* **in collision** — a true point of a link (a mesh vertex, a point of a primitive) lies strictly inside an
  obstacle, or two triangles overlap by more than 1e-6 m on every separating axis: coal's verdict too;
* **uncertain** — neither: contact within 1e-6 m, a cylinder obstacle near a leaf, a robot primitive (its
  cells carry no triangles), or two links near each other over so large an area that following the trees
  costs more than ``_NODE_PAIRS`` node pairs (a leaf pair too close to tell does not end the descent: a
  contact found elsewhere still decides). Only these configurations go to coal (``coal.collide`` on the
  geometry and the obstacle shapes), and only on the flagged pairs.

So the verdicts are coal's on the exact geometry (``tests/test_spheres.py`` compares them on thousands of
configurations; ``stats`` counts each verdict). The continuous certificate, margin queries, distances and
named pairs are those of a :class:`~pathgraph.geometry.collision.CoalChecker` built on first use (plain
verdicts never build it: the checker's build is linear in the obstacles).

Obstacles are bucketed on a uniform grid (built in time linear in their number) once a scene has more
than ``_GRID_FROM`` of them; smaller scenes are scanned.
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
from numba import njit

from pathgraph import _threads
from pathgraph.errors import RobotError
from pathgraph.geometry.meshes import link_frame_of
from pathgraph.geometry.narrowphase import point_dist2, point_inside, tri_obstacle, tri_tri
from pathgraph.geometry.coal_checker import CoalChecker, _coal_shape
from pathgraph.geometry.collision import (
    _OPTIONS,
    _PARALLEL_MIN_BATCH,
    BACKENDS,
    CollisionChecker,
)

__all__ = [
    "SphereChecker", "kinematic_arrays", "obstacle_arrays", "check_one", "scratch", "FREE", "COLLISION", "UNCERTAIN",
]  # fmt: skip

FREE, COLLISION, UNCERTAIN = 0, 1, 2
_BOX, _CYLINDER, _SPHERE = 0, 1, 2
_INSIDE_EPS = 1e-6  # m: a true point this far inside an obstacle is in collision beyond round-off
_GRID_FROM = 48  # obstacles: from this many a uniform grid buckets them
_MAX_FLAGS = 16  # flagged pairs kept per configuration (more: every pair goes to coal)
_NODE_PAIRS = 256  # overlapping node pairs followed per link pair (more: coal decides)
_LEAF_PAIRS = 48  # overlapping leaf pairs decided on their triangles per link pair (more: coal decides)
_PROOF_PAIRS = 1024  # node pairs a pair table's proof of a cell may follow (pathgraph/geometry/pair_table.py)
_JOINT_TYPES = {  # pinocchio joint -> (0 revolute / 1 prismatic, axis)
    "JointModelRX": (0, (1.0, 0.0, 0.0)),
    "JointModelRY": (0, (0.0, 1.0, 0.0)),
    "JointModelRZ": (0, (0.0, 0.0, 1.0)),
    "JointModelPX": (1, (1.0, 0.0, 0.0)),
    "JointModelPY": (1, (0.0, 1.0, 0.0)),
    "JointModelPZ": (1, (0.0, 0.0, 1.0)),
}


# --------------------------------------------------------------------------- array forms
def kinematic_arrays(model: pin.Model) -> tuple[np.ndarray, ...]:
    """The kinematic tree as arrays: parent (nj,), placement rotation (nj, 3, 3) and translation (nj, 3) in
    the parent joint, kind (nj,) 0 revolute / 1 prismatic / -1 the universe, axis (nj, 3), q index (nj,).
    A RobotError for a joint kind it has no closed form of."""
    nj = model.njoints
    parent = np.zeros(nj, dtype=np.int64)
    R = np.zeros((nj, 3, 3))
    p = np.zeros((nj, 3))
    kind = np.full(nj, -1, dtype=np.int64)
    axis = np.zeros((nj, 3))
    iq = np.zeros(nj, dtype=np.int64)
    R[0] = np.eye(3)
    for j in range(1, nj):
        jm = model.joints[j]
        name = jm.shortname()
        if name in _JOINT_TYPES:
            kind[j], axis[j] = _JOINT_TYPES[name][0], _JOINT_TYPES[name][1]
        elif name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            kind[j] = 0 if "Revolute" in name else 1
            axis[j] = np.asarray(jm.extract().axis, dtype=float)
        else:
            raise RobotError(f"the spheres backend has no kinematics for joint {model.names[j]} ({name}); use 'coal'")
        parent[j] = model.parents[j]
        R[j] = model.jointPlacements[j].rotation
        p[j] = model.jointPlacements[j].translation
        iq[j] = jm.idx_q
    return parent, R, p, kind, axis, iq


def obstacle_arrays(scene) -> tuple[np.ndarray, ...]:
    """The scene as arrays: kind (m,) 0 box / 1 cylinder / 2 sphere, rotation (m, 3, 3), position (m, 3),
    half dimensions (m, 3) (box: half extents; cylinder: radius, radius, half height; sphere: radius x 3),
    and each obstacle's bounding box lower / upper corners (m, 3)."""
    m = len(scene)
    obstacles = list(scene)
    codes = {"box": _BOX, "cylinder": _CYLINDER, "sphere": _SPHERE}
    kind = np.array([codes[o.kind] for o in obstacles], dtype=np.int64)
    R, P = scene.poses()
    D = np.array([(*o.dims, 0.0, 0.0)[:3] for o in obstacles], dtype=float).reshape(m, 3)  # dims, zero-padded
    H = np.empty((m, 3))
    box, cyl, ball = kind == _BOX, kind == _CYLINDER, kind == _SPHERE
    H[box] = 0.5 * D[box]
    H[cyl] = np.stack([D[cyl, 1], D[cyl, 1], 0.5 * D[cyl, 0]], -1)  # cylinder dims: (height, radius)
    H[ball] = D[ball, :1]
    ext = np.abs(R) @ H[:, :, None] if m else np.zeros((0, 3, 1))  # half extents of the rotated box
    ext = ext.reshape(m, 3)
    ext[kind == _SPHERE] = H[kind == _SPHERE]
    return kind, R, P, H, P - ext, P + ext


def _grid(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """A uniform grid bucketing obstacle boxes [lo, hi]: (origin (3,), cell, shape (3,), CSR offsets, ids).
    Cells are sized so the grid has about as many cells as there are obstacles x 8 (at most 2**21)."""
    m = lo.shape[0]
    if m == 0:
        return np.zeros(3), 1.0, np.ones(3, dtype=np.int64), np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    a, b = lo.min(axis=0), hi.max(axis=0)
    span = np.maximum(b - a, 1e-3)
    typical = float(np.median((hi - lo).max(axis=1)))
    cell = max(typical, float(np.prod(span) / min(8 * m, 1 << 21)) ** (1 / 3), 1e-3)
    shape = np.maximum(1, np.ceil(span / cell).astype(np.int64))
    while int(np.prod(shape)) > (1 << 21):
        cell *= 1.25
        shape = np.maximum(1, np.ceil(span / cell).astype(np.int64))
    offsets, ids = _bucket(lo, hi, a, cell, shape)
    return a, cell, shape, offsets, ids


@njit(cache=True)
def _bucket(lo, hi, origin, cell, shape):
    """CSR of the cells each obstacle box overlaps: two passes over the obstacles (count, fill)."""
    ncell = shape[0] * shape[1] * shape[2]
    count = np.zeros(ncell + 1, dtype=np.int64)
    m = lo.shape[0]
    rng = np.empty((m, 6), dtype=np.int64)
    for k in range(m):
        for d in range(3):
            rng[k, d] = max(0, min(shape[d] - 1, int(np.floor((lo[k, d] - origin[d]) / cell))))
            rng[k, 3 + d] = max(0, min(shape[d] - 1, int(np.floor((hi[k, d] - origin[d]) / cell))))
        for i in range(rng[k, 0], rng[k, 3] + 1):
            for j in range(rng[k, 1], rng[k, 4] + 1):
                for c in range(rng[k, 2], rng[k, 5] + 1):
                    count[(i * shape[1] + j) * shape[2] + c + 1] += 1
    for f in range(ncell):
        count[f + 1] += count[f]
    ids = np.empty(count[ncell], dtype=np.int64)
    fill = count[:-1].copy()
    for k in range(m):
        for i in range(rng[k, 0], rng[k, 3] + 1):
            for j in range(rng[k, 1], rng[k, 4] + 1):
                for c in range(rng[k, 2], rng[k, 5] + 1):
                    f = (i * shape[1] + j) * shape[2] + c
                    ids[fill[f]] = k
                    fill[f] += 1
    return count, ids


# --------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _place_tri(WR, Wp, j, tris, t, out):
    """Triangle t of tris (T, 3, 3), in joint j's frame, placed in the world into out (3, 3)."""
    for k in range(3):
        cx, cy, cz = tris[t, k, 0], tris[t, k, 1], tris[t, k, 2]
        for a in range(3):
            out[k, a] = WR[j, a, 0] * cx + WR[j, a, 1] * cy + WR[j, a, 2] * cz + Wp[j, a]


@njit(cache=True, inline="always")
def _fk(q, parent, JR, Jp, jkind, axis, iq, WR, Wp):
    """World rotations WR (nj, 3, 3) and origins Wp (nj, 3) of every joint at q."""
    nj = parent.shape[0]
    for a in range(3):
        for b in range(3):
            WR[0, a, b] = 1.0 if a == b else 0.0
        Wp[0, a] = 0.0
    for j in range(1, nj):
        par = parent[j]
        for a in range(3):
            Wp[j, a] = Wp[par, a] + WR[par, a, 0] * Jp[j, 0] + WR[par, a, 1] * Jp[j, 1] + WR[par, a, 2] * Jp[j, 2]
        v = q[iq[j]]
        ux, uy, uz = axis[j, 0], axis[j, 1], axis[j, 2]
        revolute = jkind[j] == 0
        if revolute:  # Rodrigues: rotation by v about u
            c, s = math.cos(v), math.sin(v)
            t = 1.0 - c
            r00, r01, r02 = t * ux * ux + c, t * ux * uy - s * uz, t * ux * uz + s * uy
            r10, r11, r12 = t * ux * uy + s * uz, t * uy * uy + c, t * uy * uz - s * ux
            r20, r21, r22 = t * ux * uz - s * uy, t * uy * uz + s * ux, t * uz * uz + c
        for a in range(3):  # row a of the placement in the parent (WR[par] JR[j]), then the joint's own motion
            w0, w1, w2 = WR[par, a, 0], WR[par, a, 1], WR[par, a, 2]
            m0 = w0 * JR[j, 0, 0] + w1 * JR[j, 1, 0] + w2 * JR[j, 2, 0]
            m1 = w0 * JR[j, 0, 1] + w1 * JR[j, 1, 1] + w2 * JR[j, 2, 1]
            m2 = w0 * JR[j, 0, 2] + w1 * JR[j, 1, 2] + w2 * JR[j, 2, 2]
            if revolute:
                WR[j, a, 0] = m0 * r00 + m1 * r10 + m2 * r20
                WR[j, a, 1] = m0 * r01 + m1 * r11 + m2 * r21
                WR[j, a, 2] = m0 * r02 + m1 * r12 + m2 * r22
            else:
                WR[j, a, 0], WR[j, a, 1], WR[j, a, 2] = m0, m1, m2
                Wp[j, a] += v * (m0 * ux + m1 * uy + m2 * uz)


@njit(cache=True)
def fk_many(Q, parent, JR, Jp, jkind, axis, iq):  # pragma: no cover - compiled
    """World rotations (n, nj, 3, 3) and origins (n, nj, 3) of every joint at each row of Q: ``_fk`` over a
    batch (the kinematics of :func:`kinematic_arrays`; pinocchio's data.oMi to round-off)."""
    n, nj = Q.shape[0], parent.shape[0]
    R = np.empty((n, nj, 3, 3))
    P = np.empty((n, nj, 3))
    for k in range(n):
        _fk(Q[k], parent, JR, Jp, jkind, axis, iq, R[k], P[k])
    return R, P


@njit(cache=True, inline="always")
def _place_at(WR, Wp, j, C, i):
    """Row i of C (n, 3), a point in joint j's frame, in the world (indexing, not a view: no refcount)."""
    cx, cy, cz = C[i, 0], C[i, 1], C[i, 2]
    return (
        WR[j, 0, 0] * cx + WR[j, 0, 1] * cy + WR[j, 0, 2] * cz + Wp[j, 0],
        WR[j, 1, 0] * cx + WR[j, 1, 1] * cy + WR[j, 1, 2] * cz + Wp[j, 1],
        WR[j, 2, 0] * cx + WR[j, 2, 1] * cy + WR[j, 2, 2] * cz + Wp[j, 2],
    )


@njit(cache=True, inline="always")
def _scratch():
    """The narrow phase's scratch (two triangles, a box's corners, separating axes, two edge sets) and the
    tree descent's stack: allocated once per batch, not per configuration."""
    return (
        np.empty((3, 3)), np.empty((3, 3)), np.empty((8, 3)), np.empty((17, 3)), np.empty((3, 3)),
        np.empty((3, 3)), np.empty((128, 2), dtype=np.int64),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _verdict(q, kin, tree, obs, grid, pairs, eps, WR, Wp, X, stamp, cand, flags, scratch):  # pragma: no cover
    """Verdict of one configuration (FREE, COLLISION, UNCERTAIN) and the number of flagged pairs, written to
    ``flags`` (kind 0: link, obstacle; 1: link pair index; -1: more than its rows — a flags row of no rows
    stops at the first pair the spheres cannot clear). ``scratch``: :func:`_scratch`'s. Inlined into the
    loops that call it."""
    parent, JR, Jp, jkind, axis, iq = kin
    ncen, nrad, njoint, nskip, nleaf, root, end, pts, leaf_pts, tris, leaf_tris, tri_ids, leaf_exact = tree
    S, S2, box, axes, ea, eb, stack = scratch
    okind, oR, oP, oH, olo, ohi = obs
    gorigin, gcell, gshape, goff, gids, use_grid = grid
    _fk(q, parent, JR, Jp, jkind, axis, iq, WR, Wp)
    nflag = 0
    overflow = False
    m = okind.shape[0]
    stamp_id = stamp[m]
    for L in range(root.shape[0] - 1, -1, -1):  # distal links first: the ones most often in contact
        r0 = root[L]
        _at(X, WR, Wp, njoint, ncen, r0)
        cx, cy, cz, rr = X[r0, 0], X[r0, 1], X[r0, 2], nrad[r0]
        # candidate obstacles: their boxes meet the root ball's box
        nc = 0
        if use_grid:
            stamp_id += 1
            lo0 = max(0, min(gshape[0] - 1, int(np.floor((cx - rr - gorigin[0]) / gcell))))
            hi0 = max(0, min(gshape[0] - 1, int(np.floor((cx + rr - gorigin[0]) / gcell))))
            lo1 = max(0, min(gshape[1] - 1, int(np.floor((cy - rr - gorigin[1]) / gcell))))
            hi1 = max(0, min(gshape[1] - 1, int(np.floor((cy + rr - gorigin[1]) / gcell))))
            lo2 = max(0, min(gshape[2] - 1, int(np.floor((cz - rr - gorigin[2]) / gcell))))
            hi2 = max(0, min(gshape[2] - 1, int(np.floor((cz + rr - gorigin[2]) / gcell))))
            for i in range(lo0, hi0 + 1):
                for j in range(lo1, hi1 + 1):
                    for c in range(lo2, hi2 + 1):
                        f = (i * gshape[1] + j) * gshape[2] + c
                        for t in range(goff[f], goff[f + 1]):
                            o = gids[t]
                            if stamp[o] != stamp_id:
                                stamp[o] = stamp_id
                                cand[nc] = o
                                nc += 1
        else:
            for o in range(m):
                cand[nc] = o
                nc += 1
        for t in range(nc):
            o = cand[t]
            if (
                cx + rr < olo[o, 0]
                or cx - rr > ohi[o, 0]
                or cy + rr < olo[o, 1]
                or cy - rr > ohi[o, 1]
                or cz + rr < olo[o, 2]
                or cz - rr > ohi[o, 2]
            ):
                continue
            i = r0
            flagged = False
            while i < end[L]:
                r = nrad[i]
                _at(X, WR, Wp, njoint, ncen, i)
                if point_dist2(okind, oR, oP, oH, o, X[i, 0], X[i, 1], X[i, 2]) > r * r:
                    i = nskip[i]
                    continue
                leaf = nleaf[i]
                if leaf >= 0:
                    jn = njoint[i]
                    for k in range(leaf_pts[leaf], leaf_pts[leaf + 1]):
                        x, y, z = _place_at(WR, Wp, jn, pts, k)
                        if point_inside(okind, oR, oP, oH, o, x, y, z, eps):
                            stamp[m] = stamp_id
                            return COLLISION, 0
                    if leaf_exact[leaf]:  # decide on the leaf's triangles
                        worst = 0
                        for k in range(leaf_tris[leaf], leaf_tris[leaf + 1]):
                            _place_tri(WR, Wp, jn, tris, tri_ids[k], S)
                            v = tri_obstacle(okind, oR, oP, oH, o, S, eps, S2, box, axes, ea, eb)
                            if v == 1:
                                stamp[m] = stamp_id
                                return COLLISION, 0
                            worst = max(worst, v)
                        if worst == 0:
                            i = nskip[i]
                            continue
                    flagged = True
                    break
                i += 1
            if flagged:
                if nflag < flags.shape[0]:
                    flags[nflag, 0], flags[nflag, 1], flags[nflag, 2] = 0, L, o
                    nflag += 1
                elif flags.shape[0] == 0:  # no flags wanted: not free is all the caller asks
                    stamp[m] = stamp_id
                    return UNCERTAIN, -1
                else:
                    overflow = True
    stamp[m] = stamp_id
    link_pairs, ptab, tjoint, tlower, tstep, tcells, toffset, tpad, tstate = pairs
    for p in range(link_pairs.shape[0]):
        A, B = link_pairs[p, 0], link_pairs[p, 1]
        ra, rb = root[A], root[B]
        _at(X, WR, Wp, njoint, ncen, ra)
        _at(X, WR, Wp, njoint, ncen, rb)
        if not _overlap(X, nrad, ra, rb, 0.0):
            continue
        t = ptab[p]
        c = -1
        if t >= 0:  # the pair's joint-space table (pathgraph/geometry/pair_table.py)
            c = _cell(q, t, tjoint, tlower, tstep, tcells, toffset)
            if c >= 0 and tstate[c] == 0:  # first met: prove the cell at q, remember the outcome
                v = _apart(
                    X, WR, Wp, njoint, ncen, nrad, nskip, nleaf, tris, leaf_tris, tri_ids, leaf_exact,
                    ra, end[A], rb, end[B], tpad[t], S, S2, axes, ea, eb, stack, _PROOF_PAIRS,
                )  # fmt: skip
                tstate[c] = 1 if v == 0 else (4 if v == 1 else 2)
            if c >= 0 and tstate[c] == 1:
                continue
            if c >= 0 and tstate[c] == 4:
                return COLLISION, 0  # triangles overlapping by more than the cell's pad: in contact throughout
        if c >= 0 and tstate[c] == 3:
            v = 2  # the trees could not decide in this cell before: coal decides at once
        else:
            v = _trees_overlap(
                X, WR, Wp, njoint, ncen, nrad, nskip, nleaf, tris, leaf_tris, tri_ids, leaf_exact,
                ra, end[A], rb, end[B], eps, S, S2, axes, ea, eb, stack, 0.0, _NODE_PAIRS, _LEAF_PAIRS,
            )  # fmt: skip
            if v == 2 and c >= 0:
                tstate[c] = 3  # remembered: the next check in this cell skips the trees
        if v == 1:
            return COLLISION, 0
        if v == 2:
            if nflag < flags.shape[0]:
                flags[nflag, 0], flags[nflag, 1], flags[nflag, 2] = 1, p, 0
                nflag += 1
            elif flags.shape[0] == 0:
                return UNCERTAIN, -1
            else:
                overflow = True
    if overflow:
        return UNCERTAIN, -1
    return (UNCERTAIN, nflag) if nflag else (FREE, 0)


@njit(cache=True)
def _apart(X, WR, Wp, njoint, ncen, nrad, nskip, nleaf, tris, leaf_tris, tri_ids, leaf_exact, a0, a1, b0, b1, pad,
           S, S2, axes, e, f, stack, visits):  # fmt: skip  # pragma: no cover - compiled
    """A pair table's proof (pathgraph/geometry/pair_table.py) on trees [a0, a1) and [b0, b1) whose roots are
    placed in X: 0 apart by more than ``pad`` (balls inflated by it, triangles' gap more than it), 1 triangles
    overlapping by more than ``pad`` on every axis (they intersect), 2 not proven (or more than ``visits``
    node pairs to follow)."""
    if not _overlap(X, nrad, a0, b0, pad):
        return 0
    return _trees_overlap(
        X, WR, Wp, njoint, ncen, nrad, nskip, nleaf, tris, leaf_tris, tri_ids, leaf_exact,
        a0, a1, b0, b1, pad, S, S2, axes, e, f, stack, pad, visits, _LEAF_PAIRS,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _cell(q, t, joint, lower, step, cells, offset):
    """The index into the states of pair table ``t`` (pathgraph/geometry/pair_table.py) of the cell holding
    ``q``'s one or two joints; -1 outside the table's joint box."""
    ia = 0
    ib = 0
    for d in range(2):
        j = joint[t, d]
        if j >= 0:
            x = (q[j] - lower[t, d]) / step[t, d]
            if x < 0.0 or x > cells[t, d]:
                return -1
            i = min(int(x), cells[t, d] - 1)
            if d == 0:
                ia = i
            else:
                ib = i
    return offset[t] + ia * cells[t, 1] + ib


@njit(cache=True, inline="always")
def _overlap(X, nrad, a, b, pad):
    """Do nodes a and b come within ``pad`` of each other?"""
    dx, dy, dz = X[a, 0] - X[b, 0], X[a, 1] - X[b, 1], X[a, 2] - X[b, 2]
    r = nrad[a] + nrad[b] + pad
    return dx * dx + dy * dy + dz * dz <= r * r


@njit(cache=True, inline="always")
def _at(X, WR, Wp, njoint, ncen, i):
    """Node i's centre in the world, in X[i, :3]. Placed at every call, without a branch: a cached placement
    (a stamp per node, checked before placing) cost ~50 ns a call where this costs a few — numba could not
    prune the array reference counts around the branch of an inlined helper."""
    x, y, z = _place_at(WR, Wp, njoint[i], ncen, i)
    X[i, 0], X[i, 1], X[i, 2] = x, y, z


@njit(cache=True)
def _trees_overlap(
    X,
    WR,
    Wp,
    njoint,
    ncen,
    nrad,
    nskip,
    nleaf,
    tris,
    leaf_tris,
    tri_ids,
    leaf_exact,
    a0,
    a1,
    b0,
    b1,
    eps,
    S,
    S2,
    axes,
    e,
    f,
    stack,
    pad,
    visits,
    budget,
):  # pragma: no cover - compiled
    """Trees [a0, a1) and [b0, b1) (nodes in depth-first order: node i's children are i + 1 and nskip[i + 1]):
    0 apart (by more than ``pad``: balls inflated by it, triangles' gap by ``eps``), 1 in contact (two
    leaves' triangles intersect), 2 uncertain (or more than ``visits`` node pairs or ``budget`` leaf pairs
    to follow). A simultaneous descent over pairs of overlapping balls, splitting the larger; overlapping
    leaves are decided on their triangles."""
    stack[0, 0], stack[0, 1] = a0, b0
    top = 1
    unsure = False  # a leaf pair too close to tell: 2 at the end, unless a contact is found first
    while top > 0:
        top -= 1
        i, j = stack[top, 0], stack[top, 1]
        _at(X, WR, Wp, njoint, ncen, i)
        _at(X, WR, Wp, njoint, ncen, j)
        if not _overlap(X, nrad, i, j, pad):
            continue
        visits -= 1
        if visits < 0:
            return 2  # near each other over a large area: coal decides
        li, lj = nleaf[i], nleaf[j]
        if li >= 0 and lj >= 0:
            budget -= 1
            if budget < 0:
                return 2  # deep in each other (many overlapping leaves): coal decides
            if not (leaf_exact[li] and leaf_exact[lj]):
                unsure = True  # a primitive: coal decides, unless a contact is found elsewhere
                continue
            for s in range(leaf_tris[li], leaf_tris[li + 1]):
                _place_tri(WR, Wp, njoint[i], tris, tri_ids[s], S)
                for t in range(leaf_tris[lj], leaf_tris[lj + 1]):
                    _place_tri(WR, Wp, njoint[j], tris, tri_ids[t], S2)
                    v = tri_tri(S, S2, eps)
                    if v == 1:
                        return 1
                    if v == 2:
                        unsure = True
            continue
        if top + 2 > stack.shape[0]:
            return 2  # too deep to follow: coal decides
        if lj >= 0 or (li < 0 and nrad[i] >= nrad[j]):
            stack[top, 0], stack[top, 1] = i + 1, j
            stack[top + 1, 0], stack[top + 1, 1] = nskip[i + 1], j
        else:
            stack[top, 0], stack[top, 1] = i, j + 1
            stack[top + 1, 0], stack[top + 1, 1] = i, nskip[j + 1]
        top += 2
    return 2 if unsure else 0


@njit(cache=True, nogil=True)
def _check_serial(Q, order, kin, tree, obs, grid, pairs, eps, verdict, nflags, flags, first, WR, Wp, X, stamp, cand):
    """Verdicts of the rows of Q with one workspace (WR, Wp, X, stamp, cand: no allocation), visited in the
    order of the row indices ``order`` (empty: 0, 1, 2, ...); ``first``: stop at the first collision (the rows
    not visited FREE, undefined). Without the GIL: a batch runs as chunks on threads."""
    scratch = _scratch()
    n = Q.shape[0]
    ordered = order.shape[0] == n and n > 0
    for t in range(n):
        k = order[t] if ordered else t
        v, nf = _verdict(Q[k], kin, tree, obs, grid, pairs, eps, WR, Wp, X, stamp, cand, flags[k], scratch)
        verdict[k] = v
        nflags[k] = nf
        if first and v == COLLISION:
            for r in range(t + 1, n):
                u = order[r] if ordered else r
                verdict[u] = FREE
                nflags[u] = 0
            return


_IN_ORDER = np.zeros(0, dtype=np.int64)  # _check_serial's order for rows visited as they come
_IN_ORDER.flags.writeable = False
#: path_valid checks paths of up to this many samples in one serial compiled pass (coarse to fine, to the first
#: collision); longer ones the coarsest alone first, then the rest in a batch over threads (a free path's samples
#: are all checked: on two threads in half the time, from about as many as a batch is spread from)
_SERIAL_SAMPLES = _PARALLEL_MIN_BATCH


#: The workspace of :func:`check_one`'s narrow phase (made once per loop, not per check).
scratch = _scratch
MAX_FLAGS = _MAX_FLAGS


@njit(cache=True)
def check_one(q, kin, tree, obs, grid, pairs, eps, WR, Wp, X, stamp, cand, flags, scratch):  # pragma: no cover
    """The verdict of one configuration (FREE, COLLISION or UNCERTAIN, and the flagged-pair count), for compiled
    callers: ``check_one(q, *checker.kernel(), flags, scratch)`` with ``flags`` a (MAX_FLAGS, 3) int64 row, or a
    (0, 3) one for only "free or not", and ``scratch`` from :data:`scratch`. :func:`_verdict` called, not inlined
    (numba inlines no call with unpacked arguments)."""
    return _verdict(q, kin, tree, obs, grid, pairs, eps, WR, Wp, X, stamp, cand, flags, scratch)


_WARM = False


def warm(robot, prefill: bool = True) -> None:
    """Build ``robot``'s sphere model (kept on the robot), start proving its pair tables' blocks in the
    background (``prefill``), and, once per process, compile the kernels (or load them from numba's on-disk cache: the
    first compile in a fresh checkout takes tens of seconds) now, so that no query's budget pays for them: a
    batch, a single check and a path, in a scene large enough for the obstacle grid."""
    global _WARM
    robot.spheres
    if not _WARM:
        from pathgraph.geometry.path import LinearPath
        from pathgraph.geometry.scene import Obstacle, Scene

        far = [Obstacle(f"warm-{k}", "sphere", (0.01,), (5.0 + 0.05 * k, 5.0, 5.0)) for k in range(_GRID_FROM)]
        far += [Obstacle("warm-box", "box", (0.01, 0.01, 0.01), (-5.0, 5.0, 5.0))]
        far += [Obstacle("warm-cylinder", "cylinder", (0.01, 0.02), (-5.0, -5.0, 5.0))]
        checker = SphereChecker(robot, Scene(far))
        lo, hi = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
        q = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        checker.valid_many(np.stack([q, q]))
        checker.is_valid(q)
        checker.path_valid(LinearPath(q, q + 1e-3 * np.sign(hi - q)), 0.01)
        _WARM = True
    if prefill:
        from pathgraph.geometry.pair_table import prefill_soon

        prefill_soon(robot, SphereChecker(robot))


def _tree_arrays(t) -> tuple:
    """A SphereTree's arrays in the order the kernels take them."""
    return (
        t.node_center, t.node_radius, t.node_joint, t.node_skip, t.node_leaf, t.link_root, t.link_end,
        t.points, t.leaf_points, t.triangles, t.leaf_triangles, t.triangle_ids, t.leaf_exact,
    )  # fmt: skip


# --------------------------------------------------------------------------- the backend
class SphereChecker(CollisionChecker):
    """Collision checker on the conservative sphere model with coal as the exact tier (module docstring).

    ``padding`` (m) inflates the balls (more uncertain verdicts, same answers). Its verdicts are coal's; so
    are its continuous certificates and named pairs, which it asks the coal checker it holds. Not
    thread-safe (like every checker; the compiled batch uses ``threads`` threads, default pathgraph's).
    """

    backend = "spheres"
    continuous = True  # the coal checker's certificates

    def __init__(self, robot, scene=None, *, padding: float = 0.0, threads: int | None = None):
        self.padding = padding
        self._threads_option = threads
        super().__init__(robot, scene)

    def _options(self) -> dict:
        return {"padding": self.padding, "threads": self._threads_option}

    def _build(self) -> None:
        from pathgraph.geometry.spheres import SphereModel

        robot = self.robot
        model = robot.spheres if self.padding == 0 else SphereModel.of(robot, padding=self.padding)
        self.model = model
        self._exact = None  # the full coal checker: built when first needed (certificates, distances, names)
        # the exact tier of flagged pairs: coal on the robot's geometry and the obstacles' shapes, directly
        gm = robot.collision_model
        self._gdata = pin.GeometryData(gm)
        self._pdata = robot.model.createData()
        self._obstacles = tuple(self.scene)
        self._shapes: dict[int, tuple] = {}  # obstacle -> (coal shape, pose), made when first flagged
        self._request = coal.CollisionRequest()
        self._result = coal.CollisionResult()  # cleared before each call
        self._geoms = [go.geometry for go in gm.geometryObjects]  # (each access makes a new wrapper)
        self._tree = _tree_arrays(model.tree)
        self._kin = kinematic_arrays(robot.model)
        self._obs = obstacle_arrays(self.scene)
        kind, R, P, H, lo, hi = self._obs
        use = len(self.scene) >= _GRID_FROM
        origin, cell, shape, offsets, ids = _grid(lo, hi) if use else _grid(lo[:0], hi[:0])
        self._grid = (origin, float(cell), shape, offsets, ids, bool(use))
        # geometries per link of the model, and the link pairs of the self-collision pairs
        gm = robot.collision_model
        link_index = {name: k for k, name in enumerate(model.links)}
        frame_link = []
        for go in gm.geometryObjects:  # the link each geometry hangs from, as the model's links are found
            frame_link.append(link_index.get(robot.model.frames[link_frame_of(robot.model, go)].name, -1))
        self._geom_link = np.array(frame_link, dtype=np.int64)
        self._link_geoms = [np.flatnonzero(self._geom_link == k) for k in range(len(model.links))]
        uncovered = [k for k, li in enumerate(frame_link) if li < 0]
        pairs: dict[tuple[int, int], list[int]] = {}
        self._always = []  # pair indices (coal checker's) with an uncovered geometry: always exact
        for k, (i, j) in enumerate(self.self_pairs):
            a, b = frame_link[i], frame_link[j]
            if a < 0 or b < 0:
                self._always.append(k)
                continue
            pairs.setdefault((min(a, b), max(a, b)), []).append(k)
        self._link_pairs = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
        self._link_pair_rows = [pairs[tuple(p)] for p in self._link_pairs]
        from pathgraph.geometry.pair_table import tables_of

        self.pair_table = tables_of(robot, self._link_pairs, self._kin)
        self._pairs = (self._link_pairs, *self.pair_table.arrays())
        n_self, n_robot = len(self.self_pairs), len(self._robot_names)
        for o in range(len(self.scene)):
            self._always += [n_self + o * n_robot + g for g in uncovered]
        self._n_self, self._n_robot = n_self, n_robot
        self.threads = _threads.threads() if self._threads_option is None else int(self._threads_option)
        self.stats = {"free": 0, "collision": 0, "uncertain": 0}
        self._scratch = self._workspace()  # kept: a single check allocates nothing
        self._scratches = [self._scratch]  # one per thread of a batch
        self._one = (np.empty(1, dtype=np.int64), np.empty(1, dtype=np.int64), np.empty((1, _MAX_FLAGS, 3), np.int64))

    def _workspace(self) -> tuple:
        nj, m = self._kin[0].shape[0], len(self.scene)
        return (
            np.empty((nj, 3, 3)),
            np.empty((nj, 3)),
            # centres in columns 0-2; a (nodes, 3) array crashed the tests (some access past the last node,
            # not found yet), so the old (nodes + 1, 4) shape stays
            np.zeros((self.model.tree.node_radius.size + 1, 4)),
            np.zeros(m + 1, dtype=np.int64),
            np.empty(max(m, 1), dtype=np.int64),
        )

    def kernel(self, own: bool = False) -> tuple:
        """The arguments of :func:`check_one` after the configuration and before the flags row (this
        checker's arrays and its single-check workspace), for compiled loops of other modules that check
        configurations one at a time (planners/connect.py). Not thread-safe, as the checker — except with
        ``own``: a workspace of its own, for a loop on another thread beside the checker's (the arrays are
        read only, but for the pair tables' cell states: a race on a cell costs work, never a verdict)."""
        work = self._workspace() if own else self._scratch
        return (self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS, *work)

    # ------------------------------------------------------------- verdicts
    def verdicts(self, Q: np.ndarray, first: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(verdict (n,) 0 free / 1 collision / 2 uncertain, flagged-pair counts (n,) or -1 for "every pair",
        flags (n, 16, 3)) of the rows of Q (validated, within limits) from the sphere model alone."""
        Q = np.require(Q, np.float64, ["C", "W"])  # (a read-only array would be a second compiled signature)
        n = Q.shape[0]
        verdict = np.empty(n, dtype=np.int64)
        nflags = np.empty(n, dtype=np.int64)
        flags = np.empty((n, _MAX_FLAGS, 3), dtype=np.int64)
        if n < _PARALLEL_MIN_BATCH or self.threads < 2:
            _check_serial(
                Q, _IN_ORDER, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
                verdict, nflags, flags, bool(first), *self._scratch,
            )  # fmt: skip
            return verdict, nflags, flags
        chunks = np.array_split(np.arange(n), min(self.threads, n // (_PARALLEL_MIN_BATCH // 2)))
        while len(self._scratches) < len(chunks):
            self._scratches.append(self._workspace())

        def run(k):
            rows = chunks[k]
            a, b = int(rows[0]), int(rows[-1]) + 1
            _check_serial(
                Q[a:b], _IN_ORDER, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
                verdict[a:b], nflags[a:b], flags[a:b], bool(first), *self._scratches[k],
            )  # fmt: skip

        list(_threads.batch_pool().map(run, range(len(chunks))))
        return verdict, nflags, flags

    @property
    def exact(self) -> CoalChecker:
        """The coal checker of the same robot and scene (continuous certificates, margins, named pairs,
        distances), built on first use: plain verdicts never need it."""
        if self._exact is None:
            self._exact = CoalChecker(self.robot, self.scene, threads=self._threads_option)
        return self._exact

    def _exact_pairs(self, q: np.ndarray, nflag: int, flags: np.ndarray) -> bool:
        """coal on the flagged pairs of an uncertain configuration (every pair if ``nflag`` < 0), called on
        the geometry and the obstacles' shapes directly (pair index = n_self + obstacle * n_robot + geometry,
        as in :attr:`pairs`)."""
        if nflag < 0:
            rows = range(len(self.self_pairs) + len(self.scene) * self._n_robot)
        else:
            rows = list(self._always)
            for kind, a, b in flags[:nflag]:
                if kind == 0:
                    base = self._n_self + int(b) * self._n_robot
                    rows += [base + int(g) for g in self._link_geoms[a]]
                else:
                    rows += self._link_pair_rows[a]
        gm, gd = self.robot.collision_model, self._gdata
        pin.updateGeometryPlacements(self.robot.model, self._pdata, gm, gd, q)
        geoms, request, result = self._geoms, self._request, self._result
        placed: dict = {}  # geometry -> its coal pose at q, made once per call

        def pose(g: int):
            tf = placed.get(g)
            if tf is None:
                tf = placed[g] = coal.Transform3s(gd.oMg[g])
            return tf

        for k in rows:
            if k < self._n_self:
                i, j = self.self_pairs[k]
                other, tf = geoms[j], pose(j)
            else:
                o, i = divmod(k - self._n_self, self._n_robot)
                other, tf = self._obstacle_shape(o)
            result.clear()
            if coal.collide(geoms[i], pose(i), other, tf, request, result):
                return True
        return False

    def _obstacle_shape(self, k: int) -> tuple:
        """(coal shape, coal pose) of obstacle ``k``: built on first use, so a scene of thousands of obstacles
        costs only its arrays (obstacle_arrays) until the exact tier needs one."""
        got = self._shapes.get(k)
        if got is None:
            o = self._obstacles[k]
            got = self._shapes[k] = (_coal_shape(o), coal.Transform3s(o.rotation, np.asarray(o.position, float)))
        return got

    def _counted(self, verdict: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(collision flags, uncertain rows) of a batch's verdicts, counted in ``stats``."""
        out = verdict == COLLISION
        unsure = np.flatnonzero(verdict == UNCERTAIN)
        self.stats["free"] += int(np.sum(verdict == FREE))
        self.stats["collision"] += int(out.sum())
        self.stats["uncertain"] += int(unsure.size)
        return out, unsure

    def _collides_groups(self, Q: np.ndarray, owner: np.ndarray) -> np.ndarray:
        verdict, nflags, flags = self.verdicts(Q)
        out, unsure = self._counted(verdict)
        done = np.zeros(int(owner.max()) + 1, dtype=bool)
        done[owner[out]] = True
        for k in unsure:  # coal only where the group is not decided yet
            if not done[owner[k]] and self._exact_pairs(np.ascontiguousarray(Q[k]), int(nflags[k]), flags[k]):
                out[k] = done[owner[k]] = True
        return out

    def _collides_many(self, Q: np.ndarray, mode: str = "all") -> np.ndarray:
        verdict, nflags, flags = self.verdicts(Q, first=mode == "any")  # ("first": every row up to it exact)
        out, unsure = self._counted(verdict)
        if mode == "any" and out.any():
            return out
        if mode == "first":  # exact up to the first collision: the uncertain rows before it, in order
            hit = np.flatnonzero(out)
            unsure = unsure[unsure < (hit[0] if hit.size else Q.shape[0])]
        for k in unsure:
            if self._exact_pairs(np.ascontiguousarray(Q[k]), int(nflags[k]), flags[k]):
                out[k] = True
                if mode != "all":
                    break
        return out

    def _path_collides(self, Q: np.ndarray, order: np.ndarray) -> bool:
        """A path's samples (:meth:`CollisionChecker._path_collides`): up to ``_SERIAL_SAMPLES`` of them in one
        compiled pass, in ``order``, stopping at the first collision; coal then decides the uncertain ones (in
        the same order) until one collides. Longer paths: batches over threads."""
        n = Q.shape[0]
        if n > _SERIAL_SAMPLES:
            return super()._path_collides(Q, order)
        Q = np.require(Q, np.float64, ["C", "W"])
        verdict, nflags, flags = self._path_buffers(n)
        _check_serial(
            Q, order, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
            verdict, nflags, flags, True, *self._scratch,
        )  # fmt: skip
        out, unsure = self._counted(verdict)
        if out.any():
            return True
        unsure = order[np.isin(order, unsure)] if unsure.size > 1 else unsure  # in the order given
        return any(self._exact_pairs(np.ascontiguousarray(Q[k]), int(nflags[k]), flags[k]) for k in unsure)

    def _path_buffers(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kept verdict, flag-count and flag buffers for a path's n samples (views of ``_SERIAL_SAMPLES`` rows)."""
        buf = self.__dict__.get("_path_buf")
        if buf is None:
            m = _SERIAL_SAMPLES
            buf = self._path_buf = (
                np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64), np.empty((m, _MAX_FLAGS, 3), np.int64)
            )  # fmt: skip
        return buf[0][:n], buf[1][:n], buf[2][:n]

    def _collides(self, q: np.ndarray) -> bool:
        verdict, nflags, flags = self._one  # one configuration: the kept buffers, the serial kernel
        row = np.require(q[None, :], np.float64, ["C", "W"])  # (read-only: a second compiled signature)
        _check_serial(
            row, _IN_ORDER, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
            verdict, nflags, flags, False, *self._scratch,
        )  # fmt: skip
        v = int(verdict[0])
        if v == FREE:
            self.stats["free"] += 1
            return False
        if v == COLLISION:
            self.stats["collision"] += 1
            return True
        self.stats["uncertain"] += 1
        return self._exact_pairs(q, int(nflags[0]), flags[0])

    def _colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        return self.exact._colliding_pairs(q)

    def _pair_distances(self, q: np.ndarray) -> np.ndarray:
        return self.exact._pair_distances(q)  # coal's, on the exact geometry (a compiled bound: not yet)

    def _nearest(self, q: np.ndarray) -> tuple[float, int]:
        return self.exact._nearest(q)  # coal's, which skips pairs farther apart than the nearest found

    def _margin_collides_many(self, Q: np.ndarray, margin: float, exact: bool = False) -> np.ndarray:
        return self.exact._margin_collides_many(Q, margin, exact)

    def _clearance_setup(self):
        return self.exact._clearance_setup()

    def path_clearance(self, path, s0: float = 0.0, s1: float = 1.0, floor=None, max_queries=None):
        """The coal checker's continuous certificate (:meth:`CollisionChecker.path_clearance`)."""
        kw = {} if floor is None else {"floor": floor}
        return self.exact.path_clearance(path, s0, s1, max_queries=max_queries, **kw)


BACKENDS["spheres"] = SphereChecker
_OPTIONS["spheres"] = {"padding", "threads"}
