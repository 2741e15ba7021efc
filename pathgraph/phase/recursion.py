"""Stagewise set recursions in x = ṡ², compiled with numba.

Stage i holds rows ``p u + r x <= w`` (eqs. 3-4 in (u, x)) and the grid dynamics x_{i+1} = x_i + 2 Δ_i u_i
(docs/DESIGN.md, decision 1). Eliminating u (backward) or x (forward) by Fourier-Motzkin over pairs of rows
is exact for a 2-D polygon, so each stage is O(rows) arithmetic on half-lines: no LP solver.
An empty stage is reported by index, never as NaN.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_REL_TOL = 1e-10  # lo may exceed hi by this much (relative) before a set counts as empty


@njit(cache=True, inline="always")
def _apply(coef, rhs, lo, hi):
    """Intersect [lo, hi] with {x : coef x <= rhs}; lo > hi signals empty."""
    if coef > 0.0:
        v = rhs / coef
        if v < hi:
            hi = v
    elif coef < 0.0:
        v = rhs / coef
        if v > lo:
            lo = v
    elif rhs < 0.0:
        lo = np.inf
        hi = -np.inf
    return lo, hi


@njit(cache=True, inline="always")
def _close(lo, hi):
    """Resolve round-off: a set whose ends crossed by less than the tolerance is the point between them."""
    if lo > hi:
        if lo - hi <= _REL_TOL * max(1.0, abs(hi)) and np.isfinite(lo):
            mid = 0.5 * (lo + hi)
            return mid, mid, True
        return lo, hi, False
    return lo, hi, True


@njit(cache=True, inline="always")
def _mark_empty(lo_arr, hi_arr, start, stop):
    """Write the empty interval (1, 0) into entries start..stop-1."""
    for j in range(start, stop):
        lo_arr[j] = 1.0
        hi_arr[j] = 0.0


@njit(cache=True)
def admissible_one(P, R, W, xcap, lo_out, hi_out):
    """x-range of the admissible region X at each stage (eq. 4): D(x) <= A(x) and the caps on x.

    Every row bounding u above (p > 0) is paired with every row bounding it below (p < 0).
    """
    n, m = P.shape
    up = np.empty(m, np.int64)
    down = np.empty(m, np.int64)
    for i in range(n):
        lo = 0.0
        hi = xcap[i]
        nu = 0
        nd = 0
        for j in range(m):
            pj = P[i, j]
            if pj > 0.0:
                up[nu] = j
                nu += 1
            elif pj < 0.0:
                down[nd] = j
                nd += 1
            else:
                lo, hi = _apply(R[i, j], W[i, j], lo, hi)
        for a in range(nu):
            j = up[a]
            pj = P[i, j]
            rj = R[i, j]
            wj = W[i, j]
            for b in range(nd):
                k = down[b]
                pk = P[i, k]
                lo, hi = _apply(pj * R[i, k] - pk * rj, pj * W[i, k] - pk * wj, lo, hi)
        lo, hi, ok = _close(lo, hi)
        if ok:
            lo_out[i] = lo
            hi_out[i] = hi
        else:
            _mark_empty(lo_out, hi_out, i, i + 1)


@njit(cache=True)
def backward_one(P, R, W, alo, ahi, ds, it, tlo, thi, Klo, Khi):
    """Reach-avoid sets K_i (Definition 1, eq. 8 on the grid) from the target [tlo, thi] (x) at stage it.

    K_i = {x in X_i : exists u in [D_i(x), A_i(x)] with x + 2 Δ_i u in K_{i+1}}. Returns the largest index
    whose set is empty (-1 if none); entries at and below it are left as (1, 0).
    """
    m = P.shape[1]
    lo = max(tlo, alo[it])
    hi = min(thi, ahi[it])
    lo, hi, ok = _close(lo, hi)
    if not ok or alo[it] > ahi[it]:
        _mark_empty(Klo, Khi, 0, it + 1)
        return it
    Klo[it] = lo
    Khi[it] = hi
    for i in range(it - 1, -1, -1):
        xl = Klo[i + 1]
        xh = Khi[i + 1]
        d2 = 2.0 * ds[i]
        lo = alo[i]
        hi = ahi[i]
        if lo > hi:
            ok = False
        else:
            for k in range(m):
                p = P[i, k]
                if p == 0.0:
                    continue
                coef = d2 * R[i, k] - p
                if p < 0.0:  # u >= (w - r x)/p  paired with  x + 2Δu <= xh
                    rhs = d2 * W[i, k] - p * xh
                else:  # u <= (w - r x)/p  paired with  x + 2Δu >= xl
                    rhs = d2 * W[i, k] - p * xl
                lo, hi = _apply(coef, rhs, lo, hi)
            lo, hi, ok = _close(lo, hi)
        if not ok:
            _mark_empty(Klo, Khi, 0, i + 1)
            return i
        Klo[i] = lo
        Khi[i] = hi
    return -1


@njit(cache=True)
def forward_one(P, R, W, Blo, Bhi, ds, i0, it, l0, h0, Llo, Lhi):
    """Forward-reachable sets L_i from [l0, h0] (x) at stage i0 up to stage it, kept inside [Blo, Bhi].

    L_{i+1} = {x + 2 Δ_i u : x in L_i, u in [D_i(x), A_i(x)]} ∩ B_{i+1}: substitute u = (y - x) / (2 Δ_i)
    and eliminate x. Returns the first empty index (-1 if none); entries from it on are (1, 0).
    """
    m = P.shape[1]
    a = np.empty(m + 2)
    b = np.empty(m + 2)
    w = np.empty(m + 2)
    lo = max(l0, Blo[i0])
    hi = min(h0, Bhi[i0])
    lo, hi, ok = _close(lo, hi)
    if not ok:
        _mark_empty(Llo, Lhi, i0, it + 1)
        return i0
    Llo[i0] = lo
    Lhi[i0] = hi
    for i in range(i0, it):
        inv = 0.5 / ds[i]
        for k in range(m):
            p = P[i, k]
            a[k] = p * inv
            b[k] = R[i, k] - p * inv
            w[k] = W[i, k]
        a[m] = 0.0
        b[m] = 1.0
        w[m] = Lhi[i]
        a[m + 1] = 0.0
        b[m + 1] = -1.0
        w[m + 1] = -Llo[i]
        ylo = Blo[i + 1]
        yhi = Bhi[i + 1]
        for j in range(m + 2):
            bj = b[j]
            if bj > 0.0:
                for k in range(m + 2):
                    bk = b[k]
                    if bk < 0.0:
                        ylo, yhi = _apply(bj * a[k] - bk * a[j], bj * w[k] - bk * w[j], ylo, yhi)
            elif bj == 0.0:
                ylo, yhi = _apply(a[j], w[j], ylo, yhi)
        if ylo < 0.0:
            ylo = 0.0
        ylo, yhi, ok = _close(ylo, yhi)
        if not ok:
            _mark_empty(Llo, Lhi, i + 1, it + 1)
            return i + 1
        Llo[i + 1] = ylo
        Lhi[i + 1] = yhi
    return -1


@njit(cache=True)
def profile_one(P, R, W, Klo, Khi, ds, i0, it, x0, lam, xs, us):
    """A velocity profile inside K from x0 at stage i0: u = D̃ + λ (Ã - D̃) (eq. 6), λ = 1 time-optimal.

    D̃, Ã are eq. 3's bounds further restricted so that x_{i+1} stays in K_{i+1}. Returns the number of
    stages where round-off made D̃ exceed Ã (the midpoint was used there).
    """
    return _profile(P, R, W, Klo, Khi, ds, i0, it, x0, lam, xs, us, xs, False)[0]


@njit(cache=True, inline="always")
def _profile(P, R, W, Klo, Khi, ds, i0, it, x0, lam, xs, us, prev, merge):
    """:func:`profile_one`, and with ``merge`` stopping at the first stage i > i0 where it meets ``prev`` (a
    profile of the same λ in the same K): from one state the recursion is one sequence of operations, so the
    rest of it is ``prev``'s, bit for bit (copied into xs; us is left unset there). (slips, that stage or -1)."""
    m = P.shape[1]
    xs[i0] = x0
    slips = 0
    for i in range(i0, it):
        x = xs[i]
        if merge and i > i0 and x == prev[i]:
            for j in range(i + 1, it + 1):
                xs[j] = prev[j]
            return slips, i
        d2 = 2.0 * ds[i]
        D = (Klo[i + 1] - x) / d2
        A = (Khi[i + 1] - x) / d2
        for k in range(m):
            p = P[i, k]
            if p > 0.0:
                v = (W[i, k] - R[i, k] * x) / p
                if v < A:
                    A = v
            elif p < 0.0:
                v = (W[i, k] - R[i, k] * x) / p
                if v > D:
                    D = v
        if D > A:
            slips += 1
            u = 0.5 * (D + A)
        else:
            u = D + lam * (A - D)
        xn = x + d2 * u
        if xn > Khi[i + 1]:
            xn = Khi[i + 1]
        if xn < Klo[i + 1]:
            xn = Klo[i + 1]
        if xn < 0.0:
            xn = 0.0
        xs[i + 1] = xn
        us[i] = (xn - x) / d2
    return slips, -1


@njit(cache=True, parallel=True)
def admissible_many(P, R, W, xcap, lo_out, hi_out):
    """``admissible_one`` over a batch of paths (leading axis), in parallel."""
    for b in prange(P.shape[0]):
        admissible_one(P[b], R[b], W[b], xcap[b], lo_out[b], hi_out[b])


@njit(cache=True, parallel=True)
def backward_many(P, R, W, alo, ahi, ds, it, tlo, thi, Klo, Khi, empty_at):
    """``backward_one`` over a batch of paths sharing a grid and a target, in parallel."""
    for b in prange(P.shape[0]):
        empty_at[b] = backward_one(P[b], R[b], W[b], alo[b], ahi[b], ds, it, tlo, thi, Klo[b], Khi[b])


@njit(cache=True, parallel=True)
def transfer_many(P, R, W, Klo, Khi, ds, i0, it, X0, lam, out):
    """End states x_it of λ-profiles (eq. 6) from each start x0 = X0[b, k] at stage i0, inside K[b].

    λ = 1 gives the largest reachable end state and λ = 0 the smallest (the extreme profiles bound every
    trajectory that stays inside K): the monotone transfer map of a segment (docs/DESIGN.md, decision 3).
    """
    B, n0 = X0.shape
    for b in prange(B):
        xs, prev = np.empty(it + 1), np.empty(it + 1)
        us = np.empty(it)
        for k in range(n0):
            if Klo[b, i0] > Khi[b, i0]:  # an empty set has no transfer map: -1 marks it
                out[b, k] = -1.0
                continue
            # from the second start on, a profile that meets the one before ends as it does (most meet
            # where both run along K's boundary)
            _profile(P[b], R[b], W[b], Klo[b], Khi[b], ds, i0, it, X0[b, k], lam, xs, us, prev, k > 0)
            out[b, k] = xs[it]
            xs, prev = prev, xs


@njit(cache=True)
def torque_rows(M, C, g, dq, tau, vmax, velocity, P, R, W, xcap):
    """Stage rows of symmetric torque limits, ±(M u + C x) <= tau ∓ g (eqs. 2-3), for rows of (n, dof)
    arrays into (n, 2 dof) P, R, W, and the velocity caps x <= min_j (vmax_j / |q'_j|)² (where q'_j != 0)
    into xcap when ``velocity``, else inf: the arithmetic of constraints.stage_rows, one pass."""
    n, dof = M.shape
    for i in range(n):
        cap = np.inf
        for j in range(dof):
            m = M[i, j]
            c = C[i, j]
            gj = g[i, j]
            P[i, j] = m
            P[i, dof + j] = -m
            R[i, j] = c
            R[i, dof + j] = -c
            W[i, j] = tau[j] - gj
            W[i, dof + j] = tau[j] + gj
            if velocity:
                d = dq[i, j]
                if d != 0.0:
                    v = vmax[j] / abs(d)
                    v = v * v
                    if v < cap or v != v:  # a NaN stays, as in numpy's min
                        cap = v
        xcap[i] = cap
