"""Coefficients of eq. 2, M(s) s̈ + C(s) ṡ² + g(s) = τ, in one compiled pass per grid point.

``projected_coefficients`` (dynamics.py) needs, at each grid point, three inverse-dynamics sweeps:
g = rnea(q, 0, 0), M = rnea₀(q, 0, q') = M_L(q) q' and C = rnea₀(q, q', q'') = M_L q'' + C_L(q, q') q'
(rnea₀: no gravity). They share q, hence every joint transform. ``fused_coefficients`` computes the
transforms once and runs the three recursions of the recursive Newton-Euler algorithm (local frames,
pinocchio's conventions) on them:

    forward   (v, a) = (0, -gravity) for g,  (0, q') for M,  (q', q'') for C
    backward  f = I a + v ×* I v, accumulated from the leaves; τ_j = S_jᵀ f_j (+ armature · a_j)

Gravity enters only the g set, so M and C keep full precision where |M_L q'| << |g|.

Supported: chains/trees of 1-dof revolute and prismatic joints (RX, RY, RZ, RevoluteUnaligned, PX, PY,
PZ, PrismaticUnaligned), nq = nv. ``kernel_model(robot)`` returns None for anything else (helical,
mimic, free-flyer, spherical, ... joints), and the caller falls back to pinocchio.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
from numba import get_num_threads, njit, prange

#: pinocchio joint short names the fused pass handles, as (kind, axis): kind 1 revolute, 2 prismatic;
#: axis None = read the joint's own (unaligned) axis.
_JOINTS = {
    "JointModelRX": (1, (1.0, 0.0, 0.0)), "JointModelRY": (1, (0.0, 1.0, 0.0)),
    "JointModelRZ": (1, (0.0, 0.0, 1.0)), "JointModelRevoluteUnaligned": (1, None),
    "JointModelPX": (2, (1.0, 0.0, 0.0)), "JointModelPY": (2, (0.0, 1.0, 0.0)),
    "JointModelPZ": (2, (0.0, 0.0, 1.0)), "JointModelPrismaticUnaligned": (2, None),
}

# columns of KernelModel.geo (one row per joint)
_CM, _D, _B, _PP, _RPU, _SL, _SW, _NGEO = 0, 9, 18, 27, 30, 33, 36, 39
# columns of KernelModel.inertia: mass, lever c (3), rotational inertia about the centre of mass (9)
_NIN = 13

#: Rows below which the serial pass is used (threads cost more than they give on short grids).
PARALLEL_MIN_ROWS = 384


@dataclass(frozen=True, eq=False)
class KernelModel:
    """The arrays of a pinocchio model that the fused pass reads (joints in pinocchio's order, 0-based).

    ``geo[j]``: joint j's rotation R(q) = Cm + cos q · D + sin q · B about its axis, composed with its
    placement (Cm = Rp u uᵀ, D = Rp - Cm, B = Rp [u]×; for a prismatic joint Cm = Rp, D = B = 0), the
    placement translation, Rp u (prismatic: p(q) = pp + q Rp u), and the motion subspace S = (Sl, Sw).
    """

    parent: np.ndarray      # (nj,) int64, -1 for the universe
    col: np.ndarray         # (nj,) int64, the joint's column (idx_v = idx_q)
    geo: np.ndarray         # (nj, 39)
    inertia: np.ndarray     # (nj, 13)
    armature: np.ndarray    # (nv,)
    a0: np.ndarray          # (3,) linear acceleration of the universe in the g sweep (-gravity)


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_UNSUPPORTED = object()


def kernel_model(robot) -> KernelModel | None:
    """The robot's KernelModel, built once per robot (a weak cache: pickling the robot is unaffected);
    None when the model has a joint the fused pass does not handle."""
    km = _CACHE.get(robot)
    if km is None:
        km = build_kernel_model(robot.model)
        _CACHE[robot] = _UNSUPPORTED if km is None else km
    return None if km is _UNSUPPORTED else km


def build_kernel_model(model) -> KernelModel | None:
    """The KernelModel of a pinocchio ``Model``, or None if the fused pass cannot run it."""
    nj = model.njoints - 1
    if nj <= 0 or model.nq != model.nv or model.nv != nj:
        return None
    if np.any(np.asarray(model.gravity.angular) != 0.0):
        return None
    for attr in ("mimicking_joints", "mimicked_joints"):
        if len(getattr(model, attr, ())):
            return None
    parent = np.empty(nj, np.int64)
    col = np.empty(nj, np.int64)
    geo = np.zeros((nj, _NGEO))
    inertia = np.zeros((nj, _NIN))
    for i in range(1, model.njoints):
        joint = model.joints[i]
        spec = _JOINTS.get(joint.shortname())
        if spec is None or joint.nq != 1 or joint.nv != 1 or joint.idx_q != joint.idx_v:
            return None
        kind, axis = spec
        u = np.asarray(joint.extract().axis if axis is None else axis, dtype=float)
        u = u / np.linalg.norm(u) if axis is None else u
        j = i - 1
        parent[j] = model.parents[i] - 1
        col[j] = joint.idx_v
        X = model.jointPlacements[i]
        Rp = np.asarray(X.rotation, dtype=float)
        g = geo[j]
        if kind == 1:
            Cm = Rp @ np.outer(u, u)
            K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
            g[_CM:_D] = Cm.ravel()
            g[_D:_B] = (Rp - Cm).ravel()
            g[_B:_PP] = (Rp @ K).ravel()
            g[_SW:_NGEO] = u
        else:
            g[_CM:_D] = Rp.ravel()
            g[_RPU:_SL] = Rp @ u
            g[_SL:_SW] = u
        g[_PP:_RPU] = np.asarray(X.translation, dtype=float)
        Y = model.inertias[i]
        inertia[j, 0] = Y.mass
        inertia[j, 1:4] = np.asarray(Y.lever, dtype=float)
        inertia[j, 4:13] = np.asarray(Y.inertia, dtype=float).ravel()
    if np.any(parent >= np.arange(nj)):
        return None
    armature = np.asarray(getattr(model, "armature", np.zeros(nj)), dtype=float).reshape(-1)
    if armature.shape != (nj,):
        armature = np.zeros(nj)
    a0 = -np.asarray(model.gravity.linear, dtype=float)
    return KernelModel(parent, col, np.ascontiguousarray(geo), np.ascontiguousarray(inertia),
                       np.ascontiguousarray(armature), a0)


# ----------------------------------------------------------------------------- compiled core
@njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, inline="always")
def _rt(R, x0, x1, x2):
    """Rᵀ x for R stored row-major in R[0:9]."""
    return (R[0] * x0 + R[3] * x1 + R[6] * x2,
            R[1] * x0 + R[4] * x1 + R[7] * x2,
            R[2] * x0 + R[5] * x1 + R[8] * x2)


@njit(cache=True, inline="always")
def _r(R, x0, x1, x2):
    """R x for R stored row-major in R[0:9]."""
    return (R[0] * x0 + R[1] * x1 + R[2] * x2,
            R[3] * x0 + R[4] * x1 + R[5] * x2,
            R[6] * x0 + R[7] * x1 + R[8] * x2)


@njit(cache=True, inline="always")
def _act_inv(R, P, V):
    """Motion V (linear V[0:3], angular V[3:6]) of the parent, in the child frame (R, P): pinocchio's
    SE3.actInv: w' = Rᵀ w, v' = Rᵀ (v - P × w)."""
    w0, w1, w2 = _rt(R, V[3], V[4], V[5])
    c0, c1, c2 = _cross(P[0], P[1], P[2], V[3], V[4], V[5])
    l0, l1, l2 = _rt(R, V[0] - c0, V[1] - c1, V[2] - c2)
    return l0, l1, l2, w0, w1, w2


@njit(cache=True, inline="always")
def _inertia_mul(Y, a0, a1, a2, w0, w1, w2):
    """Spatial inertia Y (mass, lever c, rotational inertia I about the centre of mass) times the motion
    (a, w): f = m (a - c × w), n = I w + c × f."""
    m = Y[0]
    c0, c1, c2 = _cross(Y[1], Y[2], Y[3], w0, w1, w2)
    f0 = m * (a0 - c0)
    f1 = m * (a1 - c1)
    f2 = m * (a2 - c2)
    d0, d1, d2 = _cross(Y[1], Y[2], Y[3], f0, f1, f2)
    n0 = Y[4] * w0 + Y[5] * w1 + Y[6] * w2 + d0
    n1 = Y[7] * w0 + Y[8] * w1 + Y[9] * w2 + d1
    n2 = Y[10] * w0 + Y[11] * w1 + Y[12] * w2 + d2
    return f0, f1, f2, n0, n1, n2


@njit(cache=True, inline="always")
def _add_act(R, P, F, out):
    """out += the force F of a child (frame (R, P) in its parent) in the parent frame: f' = R f,
    n' = R n + P × f' (pinocchio's SE3.act on a force)."""
    f0, f1, f2 = _r(R, F[0], F[1], F[2])
    n0, n1, n2 = _r(R, F[3], F[4], F[5])
    c0, c1, c2 = _cross(P[0], P[1], P[2], f0, f1, f2)
    out[0] += f0
    out[1] += f1
    out[2] += f2
    out[3] += n0 + c0
    out[4] += n1 + c1
    out[5] += n2 + c2


@njit(cache=True)
def _rows(parent, col, geo, inertia, armature, a0, q, cq, sq, dq, ddq, M, C, g, start, stop):
    """Eq. 2 coefficients (M, C, g) of rows start..stop-1 (one kinematic pass and three RNEA recursions
    per row; see the module docstring)."""
    nj = parent.size
    R = np.empty((nj, 9))
    P = np.empty((nj, 3))
    V = np.empty((nj, 6))       # spatial velocity of the C sweep (v = q')
    AC = np.empty((nj, 6))      # acceleration of the C sweep (a = q'')
    AM = np.empty((nj, 6))      # acceleration of the M sweep (v = 0, a = q')
    AG = np.empty((nj, 3))      # linear acceleration of the g sweep (v = a = 0, universe at -gravity)
    FC = np.empty((nj, 6))
    FM = np.empty((nj, 6))
    FG = np.empty((nj, 6))
    zero = np.zeros(6)
    for r in range(start, stop):
        for j in range(nj):
            G = geo[j]
            k = col[j]
            qj = q[r, k]
            c = cq[r, k]
            s = sq[r, k]
            Rj = R[j]
            for e in range(9):
                Rj[e] = G[e] + c * G[9 + e] + s * G[18 + e]
            Pj = P[j]
            Pj[0] = G[27] + qj * G[30]
            Pj[1] = G[28] + qj * G[31]
            Pj[2] = G[29] + qj * G[32]
            sl0, sl1, sl2, sw0, sw1, sw2 = G[33], G[34], G[35], G[36], G[37], G[38]
            vd = dq[r, k]
            ad = ddq[r, k]
            p = parent[j]
            if p >= 0:
                v0, v1, v2, v3, v4, v5 = _act_inv(Rj, Pj, V[p])
                c0, c1, c2, c3, c4, c5 = _act_inv(Rj, Pj, AC[p])
                m0, m1, m2, m3, m4, m5 = _act_inv(Rj, Pj, AM[p])
                g0, g1, g2 = _rt(Rj, AG[p, 0], AG[p, 1], AG[p, 2])
            else:
                v0, v1, v2, v3, v4, v5 = _act_inv(Rj, Pj, zero)
                c0, c1, c2, c3, c4, c5 = v0, v1, v2, v3, v4, v5
                m0, m1, m2, m3, m4, m5 = v0, v1, v2, v3, v4, v5
                g0, g1, g2 = _rt(Rj, a0[0], a0[1], a0[2])
            # v_j = X v_p + S q'_j
            v0 += sl0 * vd
            v1 += sl1 * vd
            v2 += sl2 * vd
            v3 += sw0 * vd
            v4 += sw1 * vd
            v5 += sw2 * vd
            # a_j = X a_p + S q''_j + v_j × (S q'_j)   (motion cross product)
            x0, x1, x2 = _cross(v3, v4, v5, sl0 * vd, sl1 * vd, sl2 * vd)
            y0, y1, y2 = _cross(v0, v1, v2, sw0 * vd, sw1 * vd, sw2 * vd)
            z0, z1, z2 = _cross(v3, v4, v5, sw0 * vd, sw1 * vd, sw2 * vd)
            c0 += sl0 * ad + x0 + y0
            c1 += sl1 * ad + x1 + y1
            c2 += sl2 * ad + x2 + y2
            c3 += sw0 * ad + z0
            c4 += sw1 * ad + z1
            c5 += sw2 * ad + z2
            # M sweep: a_j = X a_p + S q'_j
            m0 += sl0 * vd
            m1 += sl1 * vd
            m2 += sl2 * vd
            m3 += sw0 * vd
            m4 += sw1 * vd
            m5 += sw2 * vd
            Vj = V[j]
            Vj[0], Vj[1], Vj[2], Vj[3], Vj[4], Vj[5] = v0, v1, v2, v3, v4, v5
            A = AC[j]
            A[0], A[1], A[2], A[3], A[4], A[5] = c0, c1, c2, c3, c4, c5
            A = AM[j]
            A[0], A[1], A[2], A[3], A[4], A[5] = m0, m1, m2, m3, m4, m5
            AG[j, 0], AG[j, 1], AG[j, 2] = g0, g1, g2
            Y = inertia[j]
            # forces: C sweep f = I a + v ×* (I v); M sweep f = I a; g sweep f = I a (a angular = 0)
            h0, h1, h2, h3, h4, h5 = _inertia_mul(Y, v0, v1, v2, v3, v4, v5)
            f0, f1, f2, f3, f4, f5 = _inertia_mul(Y, c0, c1, c2, c3, c4, c5)
            x0, x1, x2 = _cross(v3, v4, v5, h0, h1, h2)
            y0, y1, y2 = _cross(v3, v4, v5, h3, h4, h5)
            z0, z1, z2 = _cross(v0, v1, v2, h0, h1, h2)
            F = FC[j]
            F[0], F[1], F[2] = f0 + x0, f1 + x1, f2 + x2
            F[3], F[4], F[5] = f3 + y0 + z0, f4 + y1 + z1, f5 + y2 + z2
            F = FM[j]
            F[0], F[1], F[2], F[3], F[4], F[5] = _inertia_mul(Y, m0, m1, m2, m3, m4, m5)
            F = FG[j]
            F[0], F[1], F[2], F[3], F[4], F[5] = _inertia_mul(Y, g0, g1, g2, 0.0, 0.0, 0.0)
        for j in range(nj - 1, -1, -1):
            G = geo[j]
            k = col[j]
            Fc = FC[j]
            Fm = FM[j]
            Fg = FG[j]
            sl0, sl1, sl2, sw0, sw1, sw2 = G[33], G[34], G[35], G[36], G[37], G[38]
            C[r, k] = (sl0 * Fc[0] + sl1 * Fc[1] + sl2 * Fc[2] + sw0 * Fc[3] + sw1 * Fc[4] + sw2 * Fc[5]
                       + armature[k] * ddq[r, k])
            M[r, k] = (sl0 * Fm[0] + sl1 * Fm[1] + sl2 * Fm[2] + sw0 * Fm[3] + sw1 * Fm[4] + sw2 * Fm[5]
                       + armature[k] * dq[r, k])
            g[r, k] = sl0 * Fg[0] + sl1 * Fg[1] + sl2 * Fg[2] + sw0 * Fg[3] + sw1 * Fg[4] + sw2 * Fg[5]
            p = parent[j]
            if p >= 0:
                Rj = R[j]
                Pj = P[j]
                _add_act(Rj, Pj, Fc, FC[p])
                _add_act(Rj, Pj, Fm, FM[p])
                _add_act(Rj, Pj, Fg, FG[p])


@njit(cache=True)
def _fused_serial(parent, col, geo, inertia, armature, a0, q, cq, sq, dq, ddq, M, C, g):
    _rows(parent, col, geo, inertia, armature, a0, q, cq, sq, dq, ddq, M, C, g, 0, q.shape[0])


@njit(cache=True, parallel=True)
def _fused_parallel(parent, col, geo, inertia, armature, a0, q, cq, sq, dq, ddq, M, C, g, chunks):
    n = q.shape[0]
    for b in prange(chunks):
        _rows(parent, col, geo, inertia, armature, a0, q, cq, sq, dq, ddq, M, C, g,
              (b * n) // chunks, ((b + 1) * n) // chunks)


def fused_coefficients(km: KernelModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                       threads: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, g) of eq. 2 for rows of (n, dof) arrays q, q', q'' in one fused pass (module docstring).

    ``threads`` > 1 splits the rows over numba's threads when there are at least PARALLEL_MIN_ROWS.
    """
    q, dq, ddq = (np.ascontiguousarray(np.atleast_2d(a), dtype=float) for a in (q, dq, ddq))
    n = q.shape[0]
    M = np.empty_like(q)
    C = np.empty_like(q)
    g = np.empty_like(q)
    args = (km.parent, km.col, km.geo, km.inertia, km.armature, km.a0, q, np.cos(q), np.sin(q), dq, ddq, M, C, g)
    threads = min(int(threads), get_num_threads())
    if threads > 1 and n >= PARALLEL_MIN_ROWS:
        _fused_parallel(*args, threads)
    else:
        _fused_serial(*args)
    return M, C, g
