"""Path switching (§3 of the paper): where two paths meet (Theorem 1, condition i), whether the robot can
switch there at speed (condition ii, eqs. 11-13) or only at rest, and the switching interval I* of path
speeds that satisfy conditions iii-iv.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pathgraph.errors import InputError, PathError
from pathgraph._validate import positive_number
from pathgraph.geometry.path import LinearPath, PolynomialPath, check_path

#: Tangents within this angle (rad) count as parallel (eq. 11).
ANGLE_TOL = 1e-3

#: The smallest |cos| between a vertex's tangent and a chord leaving it that a primitive is built along:
#: the builder's roadmap edges (library_builders/roadmap.py) and a query's attachments
#: (planners/attach.py). A Hermite segment forced along a nearly perpendicular tangent loops far from its
#: chord.
MIN_ALIGNMENT = 0.3


@dataclass(frozen=True)
class Switch:
    """A point where q_A(s_a) = q_B(s_b) (within ``tol``), or a stretch where the paths overlap.

    ``at_speed``: the tangents are parallel and point the same way (eq. 11), so the robot can switch
    moving, with ṡ_B = ``ratio`` · ṡ_A (eqs. 12-13, ratio = |q_A'| / |q_B'|); otherwise only at rest
    (ṡ_A = ṡ_B = 0) and ``ratio`` is None. ``s_a_range``/``s_b_range`` are set for an overlap: every
    s_a in the range meets B (s_a, s_b are then the range's start).
    """

    s_a: float
    s_b: float
    ratio: float | None
    at_speed: bool
    distance: float
    tol: float
    s_a_range: tuple[float, float] | None = None
    s_b_range: tuple[float, float] | None = None
    path_a: object = field(default=None, repr=False, compare=False)
    path_b: object = field(default=None, repr=False, compare=False)

    @property
    def overlap(self) -> bool:
        return self.s_a_range is not None


def tangent_ratios(dq_a: np.ndarray, dq_b: np.ndarray, angle_tol: float = ANGLE_TOL):
    """Rows of (n, dof) tangents: (ratio |q_A'| / |q_B'|, at_speed) where the tangents are parallel and
    point the same way (eq. 11); ratio is 0 where the switch is stop-only (at_speed False)."""
    na, nb = np.linalg.norm(dq_a, axis=-1), np.linalg.norm(dq_b, axis=-1)
    scale = np.maximum(np.maximum(na, nb), 1e-300)
    moving = (na > 1e-12 * scale) & (nb > 1e-12 * scale)  # a vanishing tangent: at rest there anyway
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.einsum("...j,...j->...", dq_a, dq_b) / (na * nb)
        ok = moving & (cos >= np.cos(angle_tol))
        ratio = np.where(ok, na / np.where(ok, nb, 1.0), 0.0)
    return ratio, ok


def tangent_ratio(dq_a: np.ndarray, dq_b: np.ndarray, angle_tol: float = ANGLE_TOL) -> float | None:
    """ratio = |q_A'| / |q_B'| when the tangents are parallel and point the same way (eq. 11), else None."""
    ratio, ok = tangent_ratios(np.asarray(dq_a, float)[None], np.asarray(dq_b, float)[None], angle_tol)
    return float(ratio[0]) if ok[0] else None


def _make_switch(pa, pb, s_a, s_b, tol, angle_tol, s_a_range=None, s_b_range=None) -> Switch:
    ratio = tangent_ratio(pa(s_a, 1), pb(s_b, 1), angle_tol)
    dist = float(np.linalg.norm(pa(s_a) - pb(s_b)))
    return Switch(float(s_a), float(s_b), ratio, ratio is not None, dist, tol, s_a_range, s_b_range, pa, pb)


def _check_pair(path_a, path_b, tol, angle_tol) -> tuple[float, float]:
    check_path(path_a)
    check_path(path_b, int(path_a.dof))
    return positive_number(tol, "tol"), positive_number(angle_tol, "angle_tol")


# ----------------------------------------------------------------------------- closed forms (§3.1)
def switches_linear_linear(
    a: LinearPath, b: LinearPath, tol: float = 1e-6, angle_tol: float = ANGLE_TOL
) -> list[Switch]:
    """Eq. 16: x d_A - y d_B = B_s - A_s. A crossing, or for collinear lines their overlap (eqs. 17-19)."""
    tol, angle_tol = _check_pair(a, b, tol, angle_tol)
    dA, dB, rhs = a.direction, b.direction, b.q0 - a.q0
    J = np.stack([dA, -dB], axis=1)
    sv = np.linalg.svd(J, compute_uv=False)
    if sv[-1] > 1e-12 * max(sv[0], 1e-300):  # not parallel: at most one point
        (x, y), *_ = np.linalg.lstsq(J, rhs, rcond=None)
        x, y = float(np.clip(x, 0, 1)), float(np.clip(y, 0, 1))
        if np.linalg.norm(a(x) - b(y)) <= tol:
            return [_make_switch(a, b, x, y, tol, angle_tol)]
        return []
    # parallel: collinear if B's start lies on A's line; overlap in A's coordinates
    u = dA / (dA @ dA)
    t0, t1 = float(u @ (b.q0 - a.q0)), float(u @ (b.q1 - a.q0))
    if np.linalg.norm(a.q0 + t0 * dA - b.q0) > tol:
        return []
    lo, hi = max(0.0, min(t0, t1)), min(1.0, max(t0, t1))
    if lo > hi + tol / np.linalg.norm(dA):
        return []
    hi = max(lo, hi)
    to_b = lambda x: float(np.clip((x - t0) / (t1 - t0), 0.0, 1.0))  # noqa: E731  (t1 != t0: B moves)
    ya, yb = to_b(lo), to_b(hi)
    if hi - lo <= 1e-12:
        return [_make_switch(a, b, lo, ya, tol, angle_tol)]
    return [_make_switch(a, b, lo, ya, tol, angle_tol, (lo, hi), (min(ya, yb), max(ya, yb)))]


def _quadratic_coeffs(p) -> np.ndarray | None:
    """(dof, 3) power coefficients of a path of degree <= 2, or None."""
    if isinstance(p, LinearPath):
        return np.stack([p.q0, p.direction, np.zeros(p.dof)], axis=1)
    if isinstance(p, PolynomialPath):
        c = p.coeffs
        if c.shape[1] <= 3:
            return np.pad(c, ((0, 0), (0, 3 - c.shape[1])))
        if np.all(c[:, 3:] == 0):
            return c[:, :3]
    return None


def switches_linear_quadratic(a: LinearPath, b, tol: float = 1e-6, angle_tol: float = ANGLE_TOL) -> list[Switch]:
    """Linear A and B of degree <= 2 (eq. 20): x is eliminated by projecting onto A's line; the residual
    r(y) perpendicular to it is quadratic in y and vanishes at the switch points (the quadratic's roots)."""
    tol, angle_tol = _check_pair(a, b, tol, angle_tol)
    c = _quadratic_coeffs(b)
    if c is None:
        raise InputError("switches_linear_quadratic needs a path of degree <= 2 as b")
    d = a.direction
    Pp = np.eye(a.dof) - np.outer(d, d) / (d @ d)  # projector perpendicular to A
    r0, r1, r2 = Pp @ (c[:, 0] - a.q0), Pp @ c[:, 1], Pp @ c[:, 2]
    if max(np.linalg.norm(r2), np.linalg.norm(r1)) <= 1e-12:  # B lies on A's line: an overlap
        return _dedupe(_general(a, b, tol, angle_tol))
    # |r(y)|² is a quartic; its stationary points (roots of a cubic) hold every local closest approach,
    # so exact crossings (|r| = 0) and touchings within tol are both found
    cubic = [2 * (r2 @ r2), 3 * (r1 @ r2), (r1 @ r1) + 2 * (r0 @ r2), r0 @ r1]
    roots = np.append(np.roots(cubic) if np.any(cubic) else [], [0.0, 1.0])
    out = []
    for y in roots:
        if abs(np.imag(y)) > 1e-9 or not (-1e-12 <= np.real(y) <= 1 + 1e-12):
            continue
        y = float(np.clip(np.real(y), 0, 1))
        x = float(np.clip(d @ (b(y) - a.q0) / (d @ d), 0, 1))
        if np.linalg.norm(a(x) - b(y)) <= tol:
            out.append(_make_switch(a, b, x, y, tol, angle_tol))
    return _dedupe(out)


def switches_reversal(a, b, tol: float = 1e-6, angle_tol: float = ANGLE_TOL, samples: int = 64) -> list[Switch]:
    """B = A reversed (q_B(y) = q_A(1 - y)): every pair (x, 1 - x) meets, only at rest (§3.1)."""
    tol, angle_tol = _check_pair(a, b, tol, angle_tol)
    s = np.linspace(0, 1, samples)
    if np.max(np.linalg.norm(a(s) - b(1 - s), axis=1)) > tol:
        return []
    return [Switch(0.0, 1.0, None, False, float(np.linalg.norm(a(0.0) - b(1.0))), tol, (0.0, 1.0), (0.0, 1.0), a, b)]


# ----------------------------------------------------------------------------- the general method
def _refine(pa, pb, sa: float, sb: float, iterations: int = 40) -> tuple[float, float, float]:
    """Levenberg-Marquardt on F = q_A(s_a) - q_B(s_b) over [0, 1]²; returns (s_a, s_b, |F|)."""
    mu = 1e-9
    F = pa(sa) - pb(sb)
    f2 = F @ F
    for _ in range(iterations):
        J = np.stack([pa(sa, 1), -pb(sb, 1)], axis=1)
        H = J.T @ J
        g = J.T @ F
        scale = max(np.trace(H), 1e-300)
        step = -np.linalg.solve(H + mu * scale * np.eye(2), g)
        na, nb = float(np.clip(sa + step[0], 0, 1)), float(np.clip(sb + step[1], 0, 1))
        Fn = pa(na) - pb(nb)
        fn = Fn @ Fn
        if fn < f2:
            moved = abs(na - sa) + abs(nb - sb)
            sa, sb, F, f2 = na, nb, Fn, fn
            mu = max(mu * 0.3, 1e-12)
            if moved < 1e-14 or f2 < 1e-30:
                break
        else:
            mu *= 10.0
            if mu > 1e8:
                break
    return sa, sb, float(np.sqrt(f2))


def _project(pa, pb, sa: float, sb: float, iterations: int = 30) -> tuple[float, float]:
    """s_b nearest to q_A(s_a) near ``sb`` (Newton on q_B'·(q_B(s_b) - q_A(s_a)) = 0); returns (s_b, dist)."""
    qa = pa(sa)
    for _ in range(iterations):
        e = pb(sb) - qa
        d1 = pb(sb, 1)
        h = d1 @ d1 + pb(sb, 2) @ e
        if h <= 0:
            break
        new = float(np.clip(sb - (d1 @ e) / h, 0, 1))
        if abs(new - sb) < 1e-15:
            break
        sb = new
    return float(sb), float(np.linalg.norm(pb(sb) - qa))


def _samples(p, n_min: int = 64, n_max: int = 20000, spacing: float = 0.01):
    """Samples of a path dense enough that consecutive points are about ``spacing`` rad apart."""
    s = np.linspace(0, 1, n_min)
    n = int(np.clip(np.ceil(p.length(64) / spacing), n_min, n_max))
    s = np.linspace(0, 1, n)
    q = p(s)
    h = float(np.max(np.linalg.norm(np.diff(q, axis=0), axis=1))) if n > 1 else 0.0
    return s, q, h


def _general(pa, pb, tol: float, angle_tol: float) -> list[Switch]:
    sA, qA, hA = _samples(pa)
    sB, qB, hB = _samples(pb)
    radius = tol + 0.5 * (hA + hB) + 1e-12
    from scipy.spatial import cKDTree  # scipy loaded by the build, not by import pathgraph

    tree = cKDTree(qB)
    hits = tree.query_ball_point(qA, radius)
    ii = np.repeat(np.arange(len(hits)), [len(h) for h in hits])
    if ii.size == 0:
        return []
    jj = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits])
    # clusters: pairs adjacent in (i, j) index space
    key = {(int(i), int(j)): k for k, (i, j) in enumerate(zip(ii, jj))}
    rows, cols = [], []
    for (i, j), k in key.items():
        for di in (0, 1):
            for dj in (-1, 0, 1):
                if (di, dj) in ((0, -1), (0, 0)):
                    continue
                other = key.get((i + di, j + dj))
                if other is not None:
                    rows.append(k)
                    cols.append(other)
    n = len(key)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    d_pair = np.linalg.norm(qA[ii] - qB[jj], axis=1)
    out: list[Switch] = []
    for c in np.unique(label):
        members = np.flatnonzero(label == c)
        ci = ii[members]
        # the best pair of each row i of the cluster, in order of i
        order = np.lexsort((d_pair[members], ci))
        first = np.concatenate([[True], np.diff(ci[order]) != 0])
        best = members[order[first]]
        bi, bj = ii[best], jj[best]
        if bi[-1] - bi[0] >= 6:
            out += _long_cluster(pa, pb, sA, sB, bi, bj, tol, angle_tol)
        else:
            k = best[np.argmin(d_pair[best])]
            sa, sb, dist = _refine(pa, pb, sA[ii[k]], sB[jj[k]])
            if dist <= tol:
                out.append(_make_switch(pa, pb, sa, sb, tol, angle_tol))
    return out


def _long_cluster(pa, pb, sA, sB, bi, bj, tol, angle_tol) -> list[Switch]:
    """A cluster along many samples: an overlap where the rows project onto B at distance ~0 (at most
    tol/2 away from the run's ends), else a shallow crossing or a near-tangent touching at the minimum."""
    proj = [_project(pa, pb, sA[i], sB[j]) for i, j in zip(bi, bj)]
    sb_row = np.array([p[0] for p in proj])
    dist = np.array([p[1] for p in proj])
    inside = dist <= tol
    out = []
    k = 0
    while k < inside.size:  # maximal runs of rows inside tol
        if not inside[k]:
            k += 1
            continue
        e = k
        while e + 1 < inside.size and inside[e + 1]:
            e += 1
        core = dist[k + (e - k) // 10 : e + 1 - (e - k) // 10]
        if e - k >= 2 and core.max() <= 0.5 * tol:  # distance ~0 along the run: a true overlap
            lo = _edge(pa, pb, sA, bi, sb_row, k, -1, tol)
            hi = _edge(pa, pb, sA, bi, sb_row, e, +1, tol)
            slo, _ = _project(pa, pb, lo, sb_row[k])
            shi, _ = _project(pa, pb, hi, sb_row[e])
            out.append(
                _make_switch(
                    pa,
                    pb,
                    lo,
                    slo,
                    tol,
                    angle_tol,
                    (float(lo), float(hi)),
                    (float(min(slo, shi)), float(max(slo, shi))),
                )
            )
        else:
            m = k + int(np.argmin(dist[k : e + 1]))
            sa, sb, d = _refine(pa, pb, sA[bi[m]], sb_row[m])
            if d <= tol:
                out.append(_make_switch(pa, pb, sa, sb, tol, angle_tol))
        k = e + 1
    # shallow crossings outside runs: local minima of distance
    for m in range(1, dist.size - 1):
        if not inside[m] and dist[m] <= dist[m - 1] and dist[m] <= dist[m + 1]:
            sa, sb, d = _refine(pa, pb, sA[bi[m]], sb_row[m])
            if d <= tol:
                out.append(_make_switch(pa, pb, sa, sb, tol, angle_tol))
    return out


def _edge(pa, pb, sA, bi, sb_row, k, direction, tol) -> float:
    """The s_a where the overlap run that ends at row k (going ``direction``) leaves ``tol`` (bisection)."""
    inside = float(sA[bi[k]])
    nxt = k + direction
    outside = float(sA[bi[nxt]]) if 0 <= nxt < bi.size else (0.0 if direction < 0 else 1.0)
    sb = sb_row[k]
    if _project(pa, pb, outside, sb)[1] <= tol:
        return outside
    for _ in range(50):
        mid = 0.5 * (inside + outside)
        if _project(pa, pb, mid, sb)[1] <= tol:
            inside = mid
        else:
            outside = mid
    return inside


def _dedupe(switches: list[Switch], eps: float = 1e-7) -> list[Switch]:
    """One switch per contact: refinements that ended within 1e-3 of each other in s, with the paths
    within tol all the way between them, are the same contact (the closer one is kept); points inside a
    reported overlap are dropped."""
    out: list[Switch] = []
    for sw in sorted(switches, key=lambda w: (w.s_a, w.s_b)):
        if any(o.overlap and o.s_a_range[0] - eps <= sw.s_a <= o.s_a_range[1] + eps and not sw.overlap for o in out):
            continue
        prev = out[-1] if out else None
        if prev is not None and not (sw.overlap or prev.overlap) and _same_contact(prev, sw):
            if sw.distance < prev.distance:
                out[-1] = sw
            continue
        out.append(sw)
    return out


def _same_contact(u: Switch, w: Switch) -> bool:
    if abs(u.s_a - w.s_a) > 1e-3 or abs(u.s_b - w.s_b) > 1e-3:
        return False
    t = np.linspace(0.0, 1.0, 9)
    sa, sb = u.s_a + t * (w.s_a - u.s_a), u.s_b + t * (w.s_b - u.s_b)
    gap = np.linalg.norm(u.path_a(sa) - u.path_b(sb), axis=1) if u.path_a is not None else np.zeros(1)
    return bool(np.all(gap <= u.tol))


def find_switches(
    path_a, path_b, tol: float = 1e-6, angle_tol: float = ANGLE_TOL, method: str = "auto"
) -> list[Switch]:
    """Every (s_a, s_b) with |q_A(s_a) - q_B(s_b)| <= ``tol`` (Theorem 1, condition i), with condition ii.

    ``method="general"``: dense samples of both paths (about 0.01 rad apart), a k-d tree for candidate
    pairs within tol + half the sample spacings (no meeting can fall between samples), clusters of
    candidates refined by Levenberg-Marquardt; clusters along many samples are overlaps, reported as
    one Switch with ``s_a_range``. ``"closed"``: the §3.1 forms (linear-linear, linear-quadratic).
    ``"auto"``: closed forms where the path types allow, else general.
    """
    tol, angle_tol = _check_pair(path_a, path_b, tol, angle_tol)
    if method not in ("auto", "general", "closed"):
        raise InputError(f"method must be 'auto', 'general' or 'closed', got {method!r}")
    closed = None
    if isinstance(path_a, LinearPath) and isinstance(path_b, LinearPath):
        closed = lambda: switches_linear_linear(path_a, path_b, tol, angle_tol)  # noqa: E731
    elif isinstance(path_a, LinearPath) and _quadratic_coeffs(path_b) is not None:
        closed = lambda: switches_linear_quadratic(path_a, path_b, tol, angle_tol)  # noqa: E731
    elif isinstance(path_b, LinearPath) and _quadratic_coeffs(path_a) is not None:
        closed = lambda: [_swap(w) for w in switches_linear_quadratic(path_b, path_a, tol, angle_tol)]  # noqa: E731
    if method == "closed":
        if closed is None:
            raise InputError("no closed form for these path types (use method='general')")
        return closed()
    if method == "auto" and closed is not None:
        return closed()
    return _dedupe(_general(path_a, path_b, tol, angle_tol))


def _swap(w: Switch) -> Switch:
    ratio = None if w.ratio is None else 1.0 / w.ratio
    return Switch(w.s_b, w.s_a, ratio, w.at_speed, w.distance, w.tol, w.s_b_range, w.s_a_range, w.path_b, w.path_a)


# ----------------------------------------------------------------------------- switching interval (iii-iv)
@dataclass(frozen=True)
class SwitchingSlices:
    """The intervals behind I*: I_A = W(R_A, s_a), I_B = W(R_B, s_b), I_B in A's speed (I_B / ratio),
    the speeds at s_a reachable from the start (condition iv), and I* itself (None where empty)."""

    I_A: tuple[float, float] | None
    I_B: tuple[float, float] | None
    I_B_in_A: tuple[float, float] | None
    reachable: tuple[float, float] | None
    I_star: tuple[float, float] | None


def _intersect(*intervals):
    lo, hi = 0.0, np.inf
    for w in intervals:
        if w is None:
            return None
        lo, hi = max(lo, w[0]), min(hi, w[1])
    if lo > hi * (1 + 1e-12) + 1e-12:
        return None
    return (lo, max(lo, hi))


def switching_slices(ras_a, ras_b, switch: Switch, start=None) -> SwitchingSlices:
    """All intervals of :func:`switching_interval`, for inspection and figures."""
    if not isinstance(switch, Switch):
        raise InputError(f"switch must be a pathgraph Switch, got {type(switch).__name__}")
    pa, pb = ras_a.plane.path, ras_b.plane.path
    if switch.path_a is not None and (pa is not switch.path_a or pb is not switch.path_b):
        raise InputError(
            "the reach-avoid sets belong to other paths than the switch "
            "(ras_a must be of the switch's path_a, ras_b of its path_b)"
        )
    if ras_a.plane.robot is not ras_b.plane.robot:
        raise InputError("the two reach-avoid sets are of different robots")
    for name, s, ras in (("s_a", switch.s_a, ras_a), ("s_b", switch.s_b, ras_b)):
        if not (ras.s[0] - 1e-12 <= s <= ras.s[-1] + 1e-12):
            raise InputError(f"{name} = {s:g} lies outside its set's interval [0, {ras.s[-1]:g}]")
    gap = float(np.linalg.norm(pa(switch.s_a) - pb(switch.s_b)))
    if gap > max(switch.tol, 1e-9) * (1 + 1e-9):
        raise PathError(f"the switch is not on both paths: |q_A(s_a) - q_B(s_b)| = {gap:.3g} > tol {switch.tol:g}")
    start = (0.0, 0.0) if start is None else start
    I_A = ras_a.slice(switch.s_a)
    I_B = ras_b.slice(switch.s_b)
    reach = ras_a.reachable(start).slice(switch.s_a) if switch.s_a > 0 else _intersect(tuple(start), I_A)
    if switch.at_speed:
        I_B_in_A = None if I_B is None else (I_B[0] / switch.ratio, I_B[1] / switch.ratio)
        star = _intersect(I_A, I_B_in_A, reach)
    else:  # stop-only: ṡ_A = ṡ_B = 0
        I_B_in_A = None if I_B is None or I_B[0] > 1e-12 else (0.0, 0.0)
        star = _intersect(I_A, I_B_in_A, reach, (0.0, 0.0))
    return SwitchingSlices(I_A, I_B, I_B_in_A, reach, star)


def switching_interval(ras_a, ras_b, switch: Switch, start=None) -> tuple[float, float] | None:
    """I*: the ṡ_A at the switch with ratio·ṡ_A in W(R_B, s_b) (condition iii), ṡ_A in W(R_A, s_a), and
    reachable from ṡ in ``start`` at s = 0 along A (condition iv; default at rest); None if empty.

    The paper's §4 maps I_B into A's coordinates by multiplying by the ratio 0.7943; with ṡ_B = ratio·ṡ_A
    (eq. 27) the consistent map divides, ṡ_A = ṡ_B / ratio, which is what is computed here.
    """
    return switching_slices(ras_a, ras_b, switch, start).I_star


#: Primitives that meet at a shared roadmap vertex meet exactly.
ENDPOINT_TOL = 1e-9


def find_endpoint_switches(
    starts: np.ndarray, ends: np.ndarray, d_start: np.ndarray, d_end: np.ndarray, tol: float = ENDPOINT_TOL
) -> list[tuple[int, int, float | None]]:
    """(a, b, ratio) for every primitive a whose end meets primitive b's start (a k-d tree over endpoints,
    not all pairs); ratio = |q_a'(1)| / |q_b'(0)| where the tangents agree (eq. 11), None for stop-only."""
    from scipy.spatial import cKDTree

    hits = cKDTree(ends).query_ball_tree(cKDTree(starts), tol)
    a = np.repeat(np.arange(len(hits)), [len(h) for h in hits])
    b = np.fromiter((j for h in hits for j in sorted(h)), dtype=np.int64, count=a.size)
    keep = a != b
    a, b = a[keep], b[keep]
    ratio, ok = tangent_ratios(d_end[a], d_start[b])
    return [(int(i), int(j), float(r) if k else None) for i, j, r, k in zip(a, b, ratio, ok)]


def user_switches(
    paths: list, user_ids: list[int], tol: float = 1e-6
) -> list[tuple[int, int, float, float, float | None]]:
    """Switches of user primitives with every primitive, anywhere along them: candidate pairs from a k-d
    tree over dense samples (about 0.02 rad apart), then ``find_switches`` on each candidate pair."""
    if not user_ids:
        return []
    samples, owner = [], []
    for pid, p in enumerate(paths):
        n = int(np.clip(np.ceil(p.length(32) / 0.02), 8, 2000))
        q = p(np.linspace(0, 1, n))
        samples.append(q)
        owner.append(np.full(n, pid))
    pts, who = np.concatenate(samples), np.concatenate(owner)
    step = max(float(np.max(np.linalg.norm(np.diff(s, axis=0), axis=1))) for s in samples)
    from scipy.spatial import cKDTree

    tree = cKDTree(pts)
    pairs = set()
    for u in user_ids:
        for hits in tree.query_ball_point(samples[u], tol + step):
            pairs.update((min(u, int(o)), max(u, int(o))) for o in set(who[hits]) if o != u)
    out = []
    for a, b in sorted(pairs):
        for w in find_switches(paths[a], paths[b], tol=tol, method="general"):
            points = (
                [(w.s_a, w.s_b)]
                if not w.overlap
                else [(w.s_a_range[0], w.s_b_range[0]), (w.s_a_range[1], w.s_b_range[1])]
            )
            for s_a, s_b in points:
                r = tangent_ratio(paths[a](s_a, 1), paths[b](s_b, 1))
                if s_a > 0.0 and s_b < 1.0:  # leave a after moving on it, onto what is left of b
                    out.append((a, b, float(s_a), float(s_b), r))
                if s_b > 0.0 and s_a < 1.0:
                    out.append((b, a, float(s_b), float(s_a), None if r is None else 1.0 / r))
    return out
