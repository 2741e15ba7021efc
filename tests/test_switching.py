"""Path switching (§3): switch points and their kind, the special cases of §3.1, switching intervals."""

from __future__ import annotations

import numpy as np
import pytest

import pathgraph as pg
from pathgraph.library.switching import (
    Switch,
    find_switches,
    switches_linear_quadratic,
    switches_reversal,
    switching_interval,
    switching_slices,
)


def _points(switches):
    return sorted((round(w.s_a, 6), round(w.s_b, 6)) for w in switches)


# ----------------------------------------------------------------------------- §3.1 special cases
@pytest.mark.parametrize("method", ["closed", "general"])
def test_parallel_linear_paths_switch_at_speed_with_length_ratio(method):
    a = pg.LinearPath([0.0, 0.0, 0.0], [1.0, 2.0, -1.0])
    b = pg.LinearPath([0.5, 1.0, -0.5], [2.0, 4.0, -2.0])  # same line, same direction, 3x longer
    (w,) = find_switches(a, b, method=method)
    assert w.at_speed and w.overlap
    assert w.ratio == pytest.approx(np.linalg.norm(a.direction) / np.linalg.norm(b.direction), rel=1e-9)
    assert w.s_a_range == pytest.approx((0.5, 1.0), abs=1e-5)
    assert w.s_b_range == pytest.approx((0.0, 1 / 3), abs=1e-5)


@pytest.mark.parametrize("method", ["closed", "general"])
def test_non_parallel_linear_paths_switch_only_at_rest(method):
    a = pg.LinearPath([0.0, 0.0, 0.0], [1.0, 1.0, 0.0])
    b = pg.LinearPath([0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    (w,) = find_switches(a, b, method=method)
    assert not w.at_speed and w.ratio is None and not w.overlap
    assert (w.s_a, w.s_b) == pytest.approx((0.5, 0.5), abs=1e-7)


def test_parallel_offset_lines_never_meet():
    a = pg.LinearPath([0.0, 0.0], [1.0, 1.0])
    b = pg.LinearPath([0.0, 0.1], [1.0, 1.1])
    assert find_switches(a, b, method="closed") == [] == find_switches(a, b, method="general")


def test_paths_that_never_meet_give_none():
    a = pg.SplinePath([[0, 0, 0], [1, 0.5, 0], [2, 0, 0]])
    b = pg.SplinePath([[0, 0, 1], [1, 0.5, 1], [2, 0, 1]])
    assert find_switches(a, b) == []


@pytest.mark.parametrize(
    "path", [pg.LinearPath([0, 0], [1, 2]), pg.SplinePath([[0, 0, 0], [0.5, 1, 0.2], [1.2, 0.4, 0.9], [2, 0, 0]])]
)
def test_reversal_switches_only_at_rest_everywhere(path):
    back = pg.SplinePath(path.waypoints[::-1]) if isinstance(path, pg.SplinePath) else pg.LinearPath(path.q1, path.q0)
    (closed,) = switches_reversal(path, back, tol=1e-9)
    assert closed.overlap and not closed.at_speed and closed.s_a_range == (0.0, 1.0)
    general = find_switches(path, back, tol=1e-6, method="general")
    assert len(general) == 1 and general[0].overlap and not general[0].at_speed
    assert general[0].s_a_range == pytest.approx((0.0, 1.0), abs=1e-6)


def _linear_quadratic(a2, b1, c0):
    """A: q = (x, x, 0); B: q = (y, y, a2 y² + b1 y + c0) as eq. 20: they meet at the quadratic's roots."""
    return pg.LinearPath([0, 0, 0], [1, 1, 0]), pg.PolynomialPath([[0, 1, 0], [0, 1, 0], [c0, b1, a2]])


@pytest.mark.parametrize("method", ["closed", "general"])
def test_linear_quadratic_switch_points_are_the_roots(method):
    a, b = _linear_quadratic(1.0, -1.0, 0.21)  # roots 0.3 and 0.7
    sw = find_switches(a, b, tol=1e-9, method=method)
    assert _points(sw) == [(0.3, 0.3), (0.7, 0.7)]
    assert all(not w.at_speed for w in sw)  # q_B' has 2 a y + b != 0 in its last joint
    swapped = find_switches(b, a, tol=1e-9, method=method)
    assert _points(swapped) == [(0.3, 0.3), (0.7, 0.7)]


@pytest.mark.parametrize("method", ["closed", "general"])
def test_linear_quadratic_double_root_is_a_tangent_switch_at_speed(method):
    a, b = _linear_quadratic(1.0, -1.0, 0.25)  # double root at 0.5, tangent there
    (w,) = find_switches(a, b, tol=1e-9, method=method)
    assert (w.s_a, w.s_b) == pytest.approx((0.5, 0.5), abs=1e-4)
    assert w.at_speed and w.ratio == pytest.approx(1.0, rel=1e-6)


def test_general_method_agrees_with_closed_forms_on_random_pairs():
    rng = np.random.default_rng(7)
    for _ in range(30):
        p, d1, d2 = rng.normal(size=(3, 4))
        x, y = rng.uniform(0.05, 0.95, size=2)
        a = pg.LinearPath(p - x * d1, p + (1 - x) * d1)  # both pass through p
        b = pg.LinearPath(p - y * d2, p + (1 - y) * d2)
        closed, general = find_switches(a, b, method="closed"), find_switches(a, b, method="general")
        assert len(closed) == len(general) == 1
        assert (general[0].s_a, general[0].s_b) == pytest.approx((closed[0].s_a, closed[0].s_b), abs=1e-7)
        assert general[0].at_speed == closed[0].at_speed
    for _ in range(20):
        a2, r1 = rng.uniform(0.5, 2.0), rng.uniform(0.1, 0.45)
        r2 = rng.uniform(0.55, 0.9)
        a, b = _linear_quadratic(a2, -a2 * (r1 + r2), a2 * r1 * r2)
        assert (
            _points(find_switches(a, b, tol=1e-9, method="general"))
            == _points(switches_linear_quadratic(a, b, tol=1e-9))
            == [(round(r1, 6),) * 2, (round(r2, 6),) * 2]
        )


def test_splines_crossing_at_a_known_point():
    a = pg.SplinePath([[0, 0, 0], [0.6, 0.8, 0.1], [1.5, 0.4, 0.6], [2.0, 1.0, 1.0]])
    p = a(0.37)
    b = pg.SplinePath([p + [-1.0, 0.5, 0.2], p, p + [0.8, -0.7, 0.9]])
    sw = find_switches(a, b, tol=1e-9)
    assert len(sw) == 1
    assert sw[0].s_a == pytest.approx(0.37, abs=1e-7)
    assert np.linalg.norm(a(sw[0].s_a) - b(sw[0].s_b)) <= 1e-9


def test_tangent_primitives_through_a_shared_vertex_switch_at_speed():
    """The library's construction (docs/DESIGN.md, decision 4): both primitives tangent to the vertex's direction."""
    v, t = np.array([0.2, -0.4, 0.9]), np.array([1.0, 0.5, -0.3])
    a = pg.HermitePath([-1.0, 0.0, 0.5], v, [0.5, 0.5, 0.5], 1.5 * t)
    b = pg.HermitePath(v, [1.0, 1.0, 0.0], 0.6 * t, [0.0, 1.0, 0.0])
    (w,) = find_switches(a, b, tol=1e-9)
    assert (w.s_a, w.s_b) == pytest.approx((1.0, 0.0), abs=1e-9)
    assert w.at_speed and w.ratio == pytest.approx(1.5 / 0.6, rel=1e-9)


def test_overlap_is_one_interval_not_thousands_of_points():
    a = pg.LinearPath([0, 0, 0, 0], [10.0, 0, 0, 0])  # 1000 samples along the overlap
    b = pg.LinearPath([2.0, 0, 0, 0], [8.0, 0, 0, 0])
    sw = find_switches(a, b, method="general")
    assert len(sw) == 1 and sw[0].overlap
    assert sw[0].s_a_range == pytest.approx((0.2, 0.8), abs=1e-6)


# ----------------------------------------------------------------------------- the paper's example
def test_paper_switch_point_and_ratio():
    from pathgraph.faces.paper import PATH_A_COEFFS, PATH_B_ENDS, SWITCH_TOL

    a, b = pg.PolynomialPath(PATH_A_COEFFS), pg.LinearPath(*PATH_B_ENDS)
    for method in ("closed", "general"):
        (w,) = find_switches(a, b, tol=SWITCH_TOL, method=method)
        assert (w.s_a, w.s_b) == pytest.approx((0.5, 0.5), abs=1e-3)
        assert w.at_speed and w.ratio == pytest.approx(0.7943, abs=1e-3)


@pytest.fixture(scope="module")
def paper():
    from pathgraph.faces.paper import run

    return run()


@pytest.mark.slow
def test_paper_intervals(paper):
    sl, sw = paper.slices, paper.switch
    assert sl.I_A == pytest.approx((0.0, 5.75), abs=0.06)  # the torque limits were chosen for this
    # the consistent map divides by the ratio (the paper multiplies)
    assert sl.I_B_in_A == pytest.approx((sl.I_B[0] / sw.ratio, sl.I_B[1] / sw.ratio), rel=1e-12)
    lo, hi = sl.I_star
    assert lo == max(sl.I_A[0], sl.I_B_in_A[0], sl.reachable[0])
    assert hi == min(sl.I_A[1], sl.I_B_in_A[1], sl.reachable[1])
    assert switching_interval(paper.ras_a, paper.ras_b, sw) == sl.I_star


@pytest.mark.slow
def test_paper_switched_closed_loop(paper):
    robot, sw, a, b = paper.robot, paper.switch, paper.on_a, paper.on_b
    lo, hi = paper.slices.I_star
    assert a.outcome == "reached_end" and lo <= a.sd[-1] <= hi  # arrived in I*
    assert b.outcome == "reached_end" and 4.0 - 0.03 <= b.final[1] <= 6.0  # reached X_T^B
    assert a.inadmissible == 0 and b.inadmissible == 0
    for res in (a, b):
        assert res.torque_ratio(robot.torque_limit, feedforward=True) <= 1 + 1e-9
        assert res.torque_ratio(robot.torque_limit) <= 1.01
    # joint position and velocity continuous at the switch: the path states on both sides agree
    assert np.linalg.norm(paper.path_a(a.s[-1]) - paper.path_b(b.s[0])) <= 2e-3
    va = paper.path_a(a.s[-1], 1) * a.sd[-1]
    vb = paper.path_b(b.s[0], 1) * b.sd[0]
    assert np.linalg.norm(va - vb) <= 0.02 * np.linalg.norm(va)
    assert b.sd[0] == pytest.approx(sw.ratio * a.sd[-1], rel=0.01)  # eqs. 12-13
    act = paper.actuation
    assert act.feasible and act.D_b <= act.u_b <= act.A_b  # eq. 24


def test_starts_just_outside_fail(paper):
    from pathgraph.phase.control import ActuationLaw, MaxBraking
    from pathgraph.phase.simulation import simulate

    sw, star = paper.switch, paper.ras_a_star
    lo, hi = paper.slices.I_star
    # on A: above R_A(I*) at s = 0, the feedback cannot bring the robot into I* at the switch
    sd0 = 1.02 * star.upper[0]
    res = simulate(star.plane, ActuationLaw(star), 0.0, sd0, s_end=sw.s_a, dt=5e-4)
    assert res.inadmissible > 0 or res.sd[-1] > hi
    # on B: entering just above I_B, maximal braking cannot reach X_T^B within the limits
    ib_hi = paper.slices.I_B[1]
    res = simulate(paper.ras_b.plane, MaxBraking(), sw.s_b, 1.02 * ib_hi, dt=5e-4)
    assert res.inadmissible > 0 or res.final[1] > 6.0


# ----------------------------------------------------------------------------- bad input
def test_bad_input():
    a2, a3 = pg.LinearPath([0, 0], [1, 1]), pg.LinearPath([0, 0, 0], [1, 1, 1])
    with pytest.raises(pg.PathError, match="joints"):
        find_switches(a2, a3)
    for tol in (float("nan"), float("inf"), -1.0, 0.0, "x"):
        with pytest.raises(pg.InputError, match="tol"):
            find_switches(a2, a2, tol=tol)
    with pytest.raises(pg.InputError, match="method"):
        find_switches(a2, a2, method="magic")
    with pytest.raises(pg.InputError, match="no closed form"):
        find_switches(pg.SplinePath([[0, 0], [1, 1], [2, 0]]), a2, method="closed")


def test_switching_interval_rejects_foreign_sets_and_off_path_switches(paper):
    sw = paper.switch
    with pytest.raises(pg.InputError, match="other paths"):
        switching_interval(paper.ras_b, paper.ras_a, sw)
    moved = Switch(sw.s_a + 0.1, sw.s_b, sw.ratio, True, 0.0, sw.tol, path_a=sw.path_a, path_b=sw.path_b)
    with pytest.raises(pg.PathError, match="not on both paths"):
        switching_interval(paper.ras_a, paper.ras_b, moved)
    with pytest.raises(pg.InputError, match="Switch"):
        switching_slices(paper.ras_a, paper.ras_b, (0.5, 0.5))


def test_actuation_law_is_lipschitz_inside_the_set(paper):
    """λ(s, ṡ²) of the feedback changes at most proportionally to the change of state (Lipschitz)."""
    from pathgraph.phase.control import ActuationLaw

    ras = paper.ras_b
    law = ActuationLaw(ras)
    rng = np.random.default_rng(3)
    s = rng.uniform(0.05, 0.8, 400)  # where W(R_B, s) is wide
    lo = np.interp(s, ras.s, ras.x_lower)
    hi = np.interp(s, ras.s, ras.x_upper)
    x = lo + rng.uniform(0, 1, s.size) * (hi - lo)
    h = 1e-6
    lam = np.array([law.lam(a, np.sqrt(b)) for a, b in zip(s, x)])
    d_s = np.array([law.lam(a + h, np.sqrt(b)) for a, b in zip(s, x)]) - lam
    d_x = np.array([law.lam(a, np.sqrt(b + h)) for a, b in zip(s, x)]) - lam
    width = np.min(hi - lo)
    bound = 1.0 / ((1 - 2 * law.band) * width)  # |∂λ/∂x| <= 1 / ((1 - 2 band) width)
    assert np.max(np.abs(d_x)) / h <= bound * (1 + 1e-3)
    assert np.max(np.abs(d_s)) / h < 50 * bound  # ∂λ/∂s: the slice bounds' slopes times the same factor
    assert np.all((0 <= lam) & (lam <= 1))


# ----------------------------------------------------------------------------- no crossing or touching missed
from hypothesis import given, settings, strategies as st  # noqa: E402

_A_WAYPOINTS = np.array([[0, 0, 0], [0.6, 0.8, 0.1], [1.5, 0.4, 0.6], [2.0, 1.0, 1.0], [2.4, 0.2, 1.4]])


@settings(max_examples=40, deadline=None)
@given(s_star=st.floats(0.02, 0.98), y_star=st.floats(0.02, 0.98), seed=st.integers(0, 10**6))
def test_general_method_finds_random_crossings(s_star, y_star, seed):
    a = pg.SplinePath(_A_WAYPOINTS)
    p = a(s_star)
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    b = pg.PolynomialPath(np.stack([p - y_star * d, d, 0.3 * rng.normal(size=3)], axis=1))
    b = pg.PolynomialPath(b.coeffs - np.outer(b(y_star) - p, [1, 0, 0]))  # exactly through p at y*
    sw = find_switches(a, b, tol=1e-8, method="general")
    assert any(abs(w.s_a - s_star) < 1e-6 and abs(w.s_b - y_star) < 1e-6 for w in sw)


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(s_star=st.floats(0.05, 0.95), y_star=st.floats(0.05, 0.95), k=st.floats(0.2, 3.0), seed=st.integers(0, 10**6))
def test_general_method_finds_random_tangent_touchings_at_speed(s_star, y_star, k, seed):
    """B touches A tangentially at one point (the at-speed case): B(y) = p + (y - y*) v + k (y - y*)² n."""
    a = pg.SplinePath(_A_WAYPOINTS)
    p, v = a(s_star), a(s_star, 1)
    n = np.cross(v, np.random.default_rng(seed).normal(size=3))
    n /= np.linalg.norm(n)
    c0 = p - y_star * v + k * y_star**2 * n
    b = pg.PolynomialPath(np.stack([c0, v - 2 * k * y_star * n, k * n], axis=1))
    assert np.linalg.norm(b(y_star) - p) < 1e-12
    sw = find_switches(a, b, tol=1e-6, method="general")
    hit = [w for w in sw if abs(w.s_a - s_star) < 1e-3 and abs(w.s_b - y_star) < 1e-3]
    assert len(hit) == 1 and hit[0].at_speed and hit[0].ratio == pytest.approx(1.0, rel=1e-3)
