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

import llvmlite.binding as _llvm
import numpy as np
import pinocchio as pin
from numba import get_num_threads, njit, prange

#: pinocchio joint short names the fused pass handles, as (kind, axis): kind 1 revolute, 2 prismatic;
#: axis None = read the joint's own (unaligned) axis.
_JOINTS = {
    "JointModelRX": (1, (1.0, 0.0, 0.0)),
    "JointModelRY": (1, (0.0, 1.0, 0.0)),
    "JointModelRZ": (1, (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": (1, None),
    "JointModelPX": (2, (1.0, 0.0, 0.0)),
    "JointModelPY": (2, (0.0, 1.0, 0.0)),
    "JointModelPZ": (2, (0.0, 0.0, 1.0)),
    "JointModelPrismaticUnaligned": (2, None),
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

    parent: np.ndarray  # (nj,) int64, -1 for the universe
    col: np.ndarray  # (nj,) int64, the joint's column (idx_v = idx_q)
    geo: np.ndarray  # (nj, 39)
    inertia: np.ndarray  # (nj, 13)
    armature: np.ndarray  # (nv,)
    a0: np.ndarray  # (3,) linear acceleration of the universe in the g sweep (-gravity)


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_UNSUPPORTED = object()


def kernel_model(robot) -> KernelModel | None:
    """The robot's KernelModel, built once per robot (a weak cache: pickling the robot is unaffected);
    None when the model has a joint the fused pass does not handle."""
    try:
        km = _CACHE.get(robot)
    except TypeError:  # not weak-referenceable: no cache
        return build_kernel_model(getattr(robot, "model", None))
    if km is None:
        km = build_kernel_model(getattr(robot, "model", None))
        _CACHE[robot] = _UNSUPPORTED if km is None else km
    return None if km is _UNSUPPORTED else km


def build_kernel_model(model) -> KernelModel | None:
    """The KernelModel of a pinocchio ``Model``, or None if the fused pass cannot run it."""
    if not isinstance(model, pin.Model):
        return None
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
    return KernelModel(
        parent, col, np.ascontiguousarray(geo), np.ascontiguousarray(inertia), np.ascontiguousarray(armature), a0
    )


# ----------------------------------------------------------------------------- compiled core
# The pass runs on blocks of _L rows with the rows innermost (structure of arrays), so that LLVM
# vectorises each joint's arithmetic across rows. The scratch of a block is one flat array: slot 0 is the
# universe, slot j + 1 joint j; quantity e of row r of slot j sits at (j * _NQ + e) * _L + r. Indices are
# cast to unsigned (no negative-index wrap-around, whose selects stop the vectoriser) and the
# vectoriser may emit the runtime alias checks that this many arrays need (the options below only
# raise limits; they never change results).
_llvm.set_option("", "-runtime-memory-check-threshold=4096")
_llvm.set_option("", "-vectorize-memory-check-threshold=4096")

_L = 32  # rows per block
_U = np.uint64
# quantities per slot: R (9, row-major), P (3), V (6), AC (6), AM (6), AG (3), FC (6), FM (6), FG (6), and
# the joint's inputs q, cos q, sin q, q', q'' and outputs M, C, g (copied from and to the (n, dof) arrays)
_R, _P, _V, _AC, _AM, _AG, _FC, _FM, _FG = 0, 9, 12, 18, 24, 30, 33, 39, 45
_IQ, _IC, _IS, _ID, _IA, _OM, _OC, _OG, _NQ = 51, 52, 53, 54, 55, 56, 57, 58, 59


@njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, inline="always")
def _rt(R, x0, x1, x2):
    """Rᵀ x, R a row-major 9-tuple."""
    return (R[0] * x0 + R[3] * x1 + R[6] * x2, R[1] * x0 + R[4] * x1 + R[7] * x2, R[2] * x0 + R[5] * x1 + R[8] * x2)


@njit(cache=True, inline="always")
def _r(R, x0, x1, x2):
    """R x, R a row-major 9-tuple."""
    return (R[0] * x0 + R[1] * x1 + R[2] * x2, R[3] * x0 + R[4] * x1 + R[5] * x2, R[6] * x0 + R[7] * x1 + R[8] * x2)


@njit(cache=True, inline="always")
def _act_inv(R, P, V):
    """A parent's motion V = (linear, angular) in the child frame (R, P): pinocchio's SE3.actInv,
    w' = Rᵀ w, v' = Rᵀ (v - P × w)."""
    w0, w1, w2 = _rt(R, V[3], V[4], V[5])
    c0, c1, c2 = _cross(P[0], P[1], P[2], V[3], V[4], V[5])
    l0, l1, l2 = _rt(R, V[0] - c0, V[1] - c1, V[2] - c2)
    return l0, l1, l2, w0, w1, w2


@njit(cache=True, inline="always")
def _inertia_mul(Y, a0, a1, a2, w0, w1, w2):
    """Spatial inertia Y (mass, lever c, rotational inertia I about the centre of mass, row-major) times
    the motion (a, w): f = m (a - c × w), n = I w + c × f."""
    m = Y[0]
    c0, c1, c2 = _cross(Y[1], Y[2], Y[3], w0, w1, w2)
    f0 = m * (a0 - c0)
    f1 = m * (a1 - c1)
    f2 = m * (a2 - c2)
    d0, d1, d2 = _cross(Y[1], Y[2], Y[3], f0, f1, f2)
    return (
        f0,
        f1,
        f2,
        Y[4] * w0 + Y[5] * w1 + Y[6] * w2 + d0,
        Y[7] * w0 + Y[8] * w1 + Y[9] * w2 + d1,
        Y[10] * w0 + Y[11] * w1 + Y[12] * w2 + d2,
    )


@njit(cache=True, inline="always")
def _ld3(W, i):
    return W[_U(i)], W[_U(i + _L)], W[_U(i + 2 * _L)]


@njit(cache=True, inline="always")
def _ld6(W, i):
    return (W[_U(i)], W[_U(i + _L)], W[_U(i + 2 * _L)], W[_U(i + 3 * _L)], W[_U(i + 4 * _L)], W[_U(i + 5 * _L)])


@njit(cache=True, inline="always")
def _st3(W, i, x):
    W[_U(i)] = x[0]
    W[_U(i + _L)] = x[1]
    W[_U(i + 2 * _L)] = x[2]


@njit(cache=True, inline="always")
def _st6(W, i, x):
    W[_U(i)] = x[0]
    W[_U(i + _L)] = x[1]
    W[_U(i + 2 * _L)] = x[2]
    W[_U(i + 3 * _L)] = x[3]
    W[_U(i + 4 * _L)] = x[4]
    W[_U(i + 5 * _L)] = x[5]


@njit(cache=True, inline="always")
def _add_act(W, src, dst, R, P):
    """W[dst] += the force W[src] of a child (frame (R, P) in its parent) in the parent frame:
    f' = R f, n' = R n + P × f' (pinocchio's SE3.act on a force)."""
    F = _ld6(W, src)
    f0, f1, f2 = _r(R, F[0], F[1], F[2])
    n0, n1, n2 = _r(R, F[3], F[4], F[5])
    c0, c1, c2 = _cross(P[0], P[1], P[2], f0, f1, f2)
    D = _ld6(W, dst)
    _st6(W, dst, (D[0] + f0, D[1] + f1, D[2] + f2, D[3] + (n0 + c0), D[4] + (n1 + c1), D[5] + (n2 + c2)))


@njit(cache=True)
def _block(parent, col, geo, inertia, armature, a0, q, dq, ddq, M, C, g, W, r0, nb):
    """Eq. 2 coefficients of rows r0..r0+nb-1 (nb <= _L) of the (n, dof) arrays: one kinematic pass and
    three RNEA recursions (module docstring); W is the block's scratch."""
    nj = parent.size
    for j in range(nj):  # the block's inputs, joints outermost
        k = col[j]
        bj = (j + 1) * _NQ * _L
        for r in range(nb):
            qv = q[r0 + r, k]
            W[bj + _IQ * _L + r] = qv
            W[bj + _IC * _L + r] = math.cos(qv)
            W[bj + _IS * _L + r] = math.sin(qv)
            W[bj + _ID * _L + r] = dq[r0 + r, k]
            W[bj + _IA * _L + r] = ddq[r0 + r, k]
    for r in range(_L):  # the universe: at rest; g sweep at -gravity
        for e in range(_NQ):
            W[_U(e * _L + r)] = 0.0
        _st3(W, _AG * _L + r, (a0[0], a0[1], a0[2]))
    for j in range(nj):
        G = geo[j]
        k = col[j]
        bp = (parent[j] + 1) * _NQ * _L
        bj = (j + 1) * _NQ * _L
        Cm = (G[0], G[1], G[2], G[3], G[4], G[5], G[6], G[7], G[8])
        D = (G[9], G[10], G[11], G[12], G[13], G[14], G[15], G[16], G[17])
        B = (G[18], G[19], G[20], G[21], G[22], G[23], G[24], G[25], G[26])
        pp0, pp1, pp2, pu0, pu1, pu2 = G[27], G[28], G[29], G[30], G[31], G[32]
        sl0, sl1, sl2, sw0, sw1, sw2 = G[33], G[34], G[35], G[36], G[37], G[38]
        Y = (
            inertia[j, 0],
            inertia[j, 1],
            inertia[j, 2],
            inertia[j, 3],
            inertia[j, 4],
            inertia[j, 5],
            inertia[j, 6],
            inertia[j, 7],
            inertia[j, 8],
            inertia[j, 9],
            inertia[j, 10],
            inertia[j, 11],
            inertia[j, 12],
        )
        for r in range(nb):  # kinematics and the three forward recursions
            i = bj + r
            qj = W[_U(i + _IQ * _L)]
            c = W[_U(i + _IC * _L)]
            s = W[_U(i + _IS * _L)]
            vd = W[_U(i + _ID * _L)]
            ad = W[_U(i + _IA * _L)]
            R = (
                Cm[0] + c * D[0] + s * B[0],
                Cm[1] + c * D[1] + s * B[1],
                Cm[2] + c * D[2] + s * B[2],
                Cm[3] + c * D[3] + s * B[3],
                Cm[4] + c * D[4] + s * B[4],
                Cm[5] + c * D[5] + s * B[5],
                Cm[6] + c * D[6] + s * B[6],
                Cm[7] + c * D[7] + s * B[7],
                Cm[8] + c * D[8] + s * B[8],
            )
            P = (pp0 + qj * pu0, pp1 + qj * pu1, pp2 + qj * pu2)
            v0, v1, v2, v3, v4, v5 = _act_inv(R, P, _ld6(W, bp + _V * _L + r))
            c0, c1, c2, c3, c4, c5 = _act_inv(R, P, _ld6(W, bp + _AC * _L + r))
            m0, m1, m2, m3, m4, m5 = _act_inv(R, P, _ld6(W, bp + _AM * _L + r))
            g0, g1, g2 = _ld3(W, bp + _AG * _L + r)
            ag = _rt(R, g0, g1, g2)
            # C sweep: v_j = X v_p + S q'_j;  a_j = X a_p + S q''_j + v_j × (S q'_j)
            v0 += sl0 * vd
            v1 += sl1 * vd
            v2 += sl2 * vd
            v3 += sw0 * vd
            v4 += sw1 * vd
            v5 += sw2 * vd
            x0, x1, x2 = _cross(v3, v4, v5, sl0 * vd, sl1 * vd, sl2 * vd)
            y0, y1, y2 = _cross(v0, v1, v2, sw0 * vd, sw1 * vd, sw2 * vd)
            z0, z1, z2 = _cross(v3, v4, v5, sw0 * vd, sw1 * vd, sw2 * vd)
            c0 += sl0 * ad + x0 + y0
            c1 += sl1 * ad + x1 + y1
            c2 += sl2 * ad + x2 + y2
            c3 += sw0 * ad + z0
            c4 += sw1 * ad + z1
            c5 += sw2 * ad + z2
            # M sweep: v = 0, a_j = X a_p + S q'_j
            m0 += sl0 * vd
            m1 += sl1 * vd
            m2 += sl2 * vd
            m3 += sw0 * vd
            m4 += sw1 * vd
            m5 += sw2 * vd
            for e in range(9):
                W[_U(i + e * _L)] = R[e]
            _st3(W, i + _P * _L, P)
            _st6(W, i + _V * _L, (v0, v1, v2, v3, v4, v5))
            _st6(W, i + _AC * _L, (c0, c1, c2, c3, c4, c5))
            _st6(W, i + _AM * _L, (m0, m1, m2, m3, m4, m5))
            _st3(W, i + _AG * _L, ag)
            # the body's forces: C sweep f = I a + v ×* (I v); M sweep f = I a; g sweep f = I a (angular a = 0)
            h0, h1, h2, h3, h4, h5 = _inertia_mul(Y, v0, v1, v2, v3, v4, v5)
            f0, f1, f2, f3, f4, f5 = _inertia_mul(Y, c0, c1, c2, c3, c4, c5)
            x0, x1, x2 = _cross(v3, v4, v5, h0, h1, h2)
            y0, y1, y2 = _cross(v3, v4, v5, h3, h4, h5)
            z0, z1, z2 = _cross(v0, v1, v2, h0, h1, h2)
            _st6(W, i + _FC * _L, (f0 + x0, f1 + x1, f2 + x2, f3 + y0 + z0, f4 + y1 + z1, f5 + y2 + z2))
            _st6(W, i + _FM * _L, _inertia_mul(Y, m0, m1, m2, m3, m4, m5))
            _st6(W, i + _FG * _L, _inertia_mul(Y, ag[0], ag[1], ag[2], 0.0, 0.0, 0.0))
    for j in range(nj - 1, -1, -1):  # backward: τ_j = S_jᵀ f_j, f_parent += X f_j
        G = geo[j]
        k = col[j]
        bj = (j + 1) * _NQ * _L
        sl0, sl1, sl2, sw0, sw1, sw2 = G[33], G[34], G[35], G[36], G[37], G[38]
        arm = armature[k]
        for r in range(nb):
            i = bj + r
            F = _ld6(W, i + _FC * _L)
            W[_U(i + _OC * _L)] = (
                sl0 * F[0] + sl1 * F[1] + sl2 * F[2] + sw0 * F[3] + sw1 * F[4] + sw2 * F[5] + arm * W[_U(i + _IA * _L)]
            )
            F = _ld6(W, i + _FM * _L)
            W[_U(i + _OM * _L)] = (
                sl0 * F[0] + sl1 * F[1] + sl2 * F[2] + sw0 * F[3] + sw1 * F[4] + sw2 * F[5] + arm * W[_U(i + _ID * _L)]
            )
            F = _ld6(W, i + _FG * _L)
            W[_U(i + _OG * _L)] = sl0 * F[0] + sl1 * F[1] + sl2 * F[2] + sw0 * F[3] + sw1 * F[4] + sw2 * F[5]
        if parent[j] >= 0:
            bp = (parent[j] + 1) * _NQ * _L
            for r in range(nb):
                i = bj + r
                R = (
                    W[_U(i)],
                    W[_U(i + _L)],
                    W[_U(i + 2 * _L)],
                    W[_U(i + 3 * _L)],
                    W[_U(i + 4 * _L)],
                    W[_U(i + 5 * _L)],
                    W[_U(i + 6 * _L)],
                    W[_U(i + 7 * _L)],
                    W[_U(i + 8 * _L)],
                )
                P = _ld3(W, i + _P * _L)
                _add_act(W, i + _FC * _L, bp + _FC * _L + r, R, P)
                _add_act(W, i + _FM * _L, bp + _FM * _L + r, R, P)
                _add_act(W, i + _FG * _L, bp + _FG * _L + r, R, P)
    for j in range(nj):  # the block's outputs
        k = col[j]
        bj = (j + 1) * _NQ * _L
        for r in range(nb):
            M[r0 + r, k] = W[bj + _OM * _L + r]
            C[r0 + r, k] = W[bj + _OC * _L + r]
            g[r0 + r, k] = W[bj + _OG * _L + r]


@njit(cache=True)
def _blocks(parent, col, geo, inertia, armature, a0, q, dq, ddq, M, C, g, first, last):
    """Blocks first..last-1 of the rows."""
    n = q.shape[0]
    W = np.empty((parent.size + 1) * _NQ * _L)
    for b in range(first, last):
        r0 = b * _L
        _block(parent, col, geo, inertia, armature, a0, q, dq, ddq, M, C, g, W, r0, min(_L, n - r0))


@njit(cache=True)
def _fused_serial(parent, col, geo, inertia, armature, a0, q, dq, ddq, M, C, g):
    nblocks = (q.shape[0] + _L - 1) // _L
    _blocks(parent, col, geo, inertia, armature, a0, q, dq, ddq, M, C, g, 0, nblocks)


@njit(cache=True, parallel=True)
def _fused_parallel(parent, col, geo, inertia, armature, a0, q, dq, ddq, M, C, g, chunks):
    nblocks = (q.shape[0] + _L - 1) // _L
    for c in prange(chunks):
        _blocks(
            parent,
            col,
            geo,
            inertia,
            armature,
            a0,
            q,
            dq,
            ddq,
            M,
            C,
            g,
            (c * nblocks) // chunks,
            ((c + 1) * nblocks) // chunks,
        )


def fused_coefficients(
    km: KernelModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, threads: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, g) of eq. 2, each (n, dof), for rows of (n, dof) arrays q, q', q'' (module docstring).

    ``threads`` > 1 splits the rows over numba's threads when there are at least PARALLEL_MIN_ROWS.
    """
    q, dq, ddq = (np.ascontiguousarray(np.atleast_2d(a), dtype=float) for a in (q, dq, ddq))
    M = np.empty_like(q)
    C = np.empty_like(q)
    g = np.empty_like(q)
    args = (km.parent, km.col, km.geo, km.inertia, km.armature, km.a0, q, dq, ddq, M, C, g)
    threads = min(int(threads), get_num_threads())
    if threads > 1 and q.shape[0] >= PARALLEL_MIN_ROWS:
        _fused_parallel(*args, threads)
    else:
        _fused_serial(*args)
    return M, C, g
