"""The compiled verdict of the ``"spheres"`` backend (pathgraph/geometry/sphere_checker.py): the array forms it
checks on, and the kernels.

Array forms: the kinematic tree (:func:`kinematic_arrays`), the scene's boxes, cylinders and spheres
(:func:`obstacle_arrays`), a uniform grid bucketing them (:func:`_grid`, built in time linear in their number,
used from ``_GRID_FROM`` obstacles on) and a sphere model's tree (:func:`_tree_arrays`). Kernels: forward
kinematics of the joints (:func:`fk_many` for a batch), then per link its sphere tree against the obstacles —
coarse to fine, a cleared node skipping its subtree — and against the trees of the links it may touch, the
pair tables (pathgraph/geometry/pair_table.py) first; the exact tests are pathgraph/geometry/narrowphase.py's.
One configuration's verdict is :func:`_verdict` (FREE, COLLISION, UNCERTAIN and the flagged pairs: the
backend's module docstring says what each means), a batch's :func:`_check_serial` (without the GIL: chunks
run on threads), a compiled caller's :func:`check_one`.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numba import njit

from pathgraph.errors import RobotError
from pathgraph.geometry.narrowphase import point_dist2, point_inside, tri_obstacle, tri_tri

__all__ = [
    "kinematic_arrays", "obstacle_arrays", "fk_many", "check_one", "scratch", "FREE", "COLLISION", "UNCERTAIN",
    "MAX_FLAGS",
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


def _tree_arrays(t) -> tuple:
    """A SphereTree's arrays in the order the kernels take them."""
    return (
        t.node_center, t.node_radius, t.node_joint, t.node_skip, t.node_leaf, t.link_root, t.link_end,
        t.points, t.leaf_points, t.triangles, t.leaf_triangles, t.triangle_ids, t.leaf_exact,
    )  # fmt: skip
