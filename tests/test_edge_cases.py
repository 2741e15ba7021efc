"""Edge cases of the phase-plane computations: degenerate paths, weak limits, odd targets, explicit emptiness.

Every test checks a property that a wrong implementation could violate (finite values, torque limits at
the collocation points, agreement with toppra, the exception class and message).
"""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg

REL = 1e-9  # relative slack on a limit at a grid point where the discretization enforces it

# Panda configuration well inside the joint limits (elbow bent, wrist up)
Q_PANDA = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
DIR_A = np.ones(7) / np.sqrt(7.0)
DIR_B = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0]) / np.sqrt(7.0)
DIR_C = np.array([0.3, -0.2, 0.25, 0.3, -0.4, 0.2, 0.5])


@pytest.fixture(scope="module")
def panda() -> pg.Robot:
    return pg.Robot.from_example("panda")


@pytest.fixture(scope="module")
def planar() -> pg.Robot:
    return pg.Robot.planar_2link()


@pytest.fixture(scope="module")
def weak_planar() -> pg.Robot:
    """Torque limits below the gravity load of the stretched horizontal arm (1.47 and 0.49 N·m)."""
    return pg.Robot.planar_2link(torque_limit=(0.5, 0.2))


# ----------------------------------------------------------------------------- helpers
def _assert_set_sane(ras: pg.ReachAvoidSet, allow_inf_where=None):
    """No NaN anywhere; lower <= upper; +inf in ``upper`` only where ``allow_inf_where`` is True."""
    for name in ("x_lower", "x_upper", "lower", "upper"):
        arr = getattr(ras, name)
        assert not np.isnan(arr).any(), f"{name} contains NaN"
    assert np.all(np.isfinite(ras.x_lower)), "x_lower is not finite"
    bad = ~np.isfinite(ras.x_upper)
    allowed = np.zeros_like(bad) if allow_inf_where is None else allow_inf_where[: bad.size]
    assert not np.any(bad & ~allowed), f"x_upper is infinite at s = {ras.s[bad & ~allowed]}"
    assert np.all(ras.x_lower[ras.mask] <= ras.x_upper[ras.mask])
    assert np.all(ras.x_lower >= 0.0)


def _assert_profile_within_limits(robot: pg.Robot, ras: pg.ReachAvoidSet, last_point: bool = False):
    """Time-optimal profile: finite, positive finite duration, ends in the target, τ and q̇ within limits.

    Collocation enforces the torque rows at s_0..s_{N-1} (each with its stage's s̈); the last grid point has
    no stage of its own, so its torque (with the last stage's s̈) is checked only when ``last_point``.
    """
    prof = ras.time_optimal(0.0)
    assert np.all(np.isfinite(prof.sd)) and np.all(np.isfinite(prof.sdd))
    assert np.all(prof.sd >= 0.0)
    T = prof.duration
    assert np.isfinite(T) and T > 0.0
    lo, hi = ras.target
    assert lo * (1 - 1e-9) <= prof.sd[-1] <= hi * (1 + 1e-9) + 1e-12
    traj = prof.trajectory()  # dt=None: exactly the grid samples
    assert traj.t.size == ras.s.size
    assert np.all(np.isfinite(traj.tau)) and np.all(np.isfinite(traj.dq))
    ratio = np.abs(traj.tau) / robot.torque_limit
    checked = ratio if last_point else ratio[:-1]
    assert checked.max() <= 1.0 + REL, (
        f"|tau| / limit = {checked.max():.15g} at grid index {np.unravel_index(checked.argmax(), checked.shape)}"
    )
    if "velocity" in ras.plane.constraints:
        assert np.max(np.abs(traj.dq) / robot.velocity_limit) <= 1.0 + REL
    return prof


def _toppra_controllable_sets(robot: pg.Robot, path, n: int, velocity: bool) -> np.ndarray:
    ta = pytest.importorskip("toppra")
    import toppra.constraint as tc

    logging.getLogger("toppra").setLevel(logging.ERROR)
    data = robot.model.createData()

    def inv_dyn(q, v, a):
        return pin.rnea(robot.model, data, q, v, a)

    cons = [
        tc.JointTorqueConstraint(inv_dyn, np.stack([-robot.torque_limit, robot.torque_limit], 1), np.zeros(robot.dof))
    ]
    if velocity:
        cons.append(tc.JointVelocityConstraint(np.stack([-robot.velocity_limit, robot.velocity_limit], 1)))
    inst = ta.algorithm.TOPPRA(
        cons, path, gridpoints=np.linspace(0, 1, n + 1), solver_wrapper="seidel", parametrizer="ParametrizeConstAccel"
    )
    return inst.compute_controllable_sets(0, 0)


def _short_path(kind: str, length: float):
    if kind == "linear":
        return pg.LinearPath(Q_PANDA, Q_PANDA + length * DIR_A)
    # a bent spline through three waypoints, two legs of length/2 at right angles
    return pg.SplinePath(np.stack([Q_PANDA, Q_PANDA + 0.5 * length * DIR_A, Q_PANDA + 0.5 * length * (DIR_A + DIR_B)]))


# ----------------------------------------------------------------------------- 1. very short paths
SHORT_CASES = [
    pytest.param("linear", 1e-4, id="linear-1e-4"),
    pytest.param("linear", 1e-5, id="linear-1e-5"),
    pytest.param("linear", 1e-6, id="linear-1e-6"),
    pytest.param("spline", 1e-4, id="spline-1e-4"),
    pytest.param("spline", 1e-5, id="spline-1e-5"),
    pytest.param("spline", 1e-6, id="spline-1e-6"),
]


@pytest.mark.parametrize("kind,length", SHORT_CASES)
def test_very_short_path(panda, kind, length):
    path = _short_path(kind, length)
    assert 0.9 * length <= path.length() <= 1.2 * length
    ras = pg.reach_avoid_set(panda, path, n_grid=100)
    assert not ras.empty and ras.mask.all() and ras.reason is None
    _assert_set_sane(ras)  # Panda has velocity limits: every bound is finite
    assert ras.slice(1.0) == (0.0, 0.0)
    assert ras.upper[0] > 0.0
    _assert_profile_within_limits(panda, ras)


@pytest.mark.parametrize("kind", ["linear", "spline"])
def test_very_short_path_duration_scales_like_sqrt_length(panda, kind):
    """Far below the speed limits a rest-to-rest motion is acceleration-bound: T ∝ sqrt(length)."""
    durations = {
        L: pg.reach_avoid_set(panda, _short_path(kind, L), n_grid=100).time_optimal().duration for L in (1e-4, 1e-6)
    }
    assert durations[1e-4] / durations[1e-6] == pytest.approx(10.0, rel=1e-3)


@pytest.mark.parametrize("kind", ["linear", "spline"])
def test_very_short_path_interpolation_holds_limits_at_every_grid_point(panda, kind):
    """With discretization='interpolation' each stage's s̈ is also checked at the stage's far end, so the
    torque at the final grid point (which collocation does not constrain) is within the limits too."""
    ras = pg.reach_avoid_set(panda, _short_path(kind, 1e-4), n_grid=100, discretization="interpolation")
    assert not ras.empty
    _assert_set_sane(ras)
    _assert_profile_within_limits(panda, ras, last_point=True)


@pytest.mark.parametrize("kind", ["linear", "spline"])
def test_projected_coefficients_accurate_on_short_paths(panda, kind):
    """M(s) = M_L(q) q' and C(s) = M_L q'' + C_L(q, q') q' to round-off of their own size (eq. 2), however
    small q' is: compared with pinocchio's crba and a gravity-free rnea, which never subtract g."""
    ras = pg.reach_avoid_set(panda, _short_path(kind, 1e-6), n_grid=20)
    dyn = ras.plane.dynamics
    data = panda.model.createData()
    free = panda.model.copy()
    free.gravity.linear = np.zeros(3)
    free_data = free.createData()
    M_ref, C_ref = [], []
    for q, dq, ddq in zip(dyn.q, dyn.dq, dyn.ddq):
        Ml = pin.crba(panda.model, data, q)
        Ml = np.triu(Ml) + np.triu(Ml, 1).T
        M_ref.append(Ml @ dq)
        C_ref.append(pin.rnea(free, free_data, q, dq, ddq))
    M_ref, C_ref = np.array(M_ref), np.array(C_ref)
    assert np.max(np.abs(dyn.M - M_ref)) <= 1e-12 * np.max(np.abs(M_ref))
    assert np.max(np.abs(dyn.C - C_ref)) <= 1e-12 * np.max(np.abs(C_ref))


# ----------------------------------------------------------------------------- 2. vanishing q'(s)
def _turnaround(q0, d, s_star):
    """q(s) = q0 + d (s - s*)² - d s*²: q(0) = q0, q'(s*) = 0, q''(s*) = 2 d (the path reverses at s*)."""
    c = np.zeros((q0.size, 3))
    c[:, 1] = -2.0 * s_star * d
    c[:, 2] = d
    c[:, 0] = q0
    return pg.PolynomialPath(c)


def _inflection(q_star, d, s_star):
    """q(s) = q* + d (s - s*)³: q(s*) = q*, q'(s*) = q''(s*) = 0 (a stationary inflection point)."""
    c = np.zeros((q_star.size, 4))
    c[:, 0] = q_star - d * s_star**3
    c[:, 1] = 3.0 * s_star**2 * d
    c[:, 2] = -3.0 * s_star * d
    c[:, 3] = d
    return pg.PolynomialPath(c)


Q_PLANAR = np.array([0.3, 0.4])
D_PLANAR = np.array([1.0, -0.5])

VANISHING_CASES = [
    pytest.param(
        "panda",
        lambda: pg.HermitePath(Q_PANDA, Q_PANDA + DIR_C, np.zeros(7), np.zeros(7)),
        (0.0, 1.0),
        200,
        id="panda-hermite-rest-ends",
    ),
    pytest.param(
        "planar",
        lambda: pg.HermitePath(Q_PLANAR, Q_PLANAR + D_PLANAR, np.zeros(2), np.zeros(2)),
        (0.0, 1.0),
        200,
        id="planar-hermite-rest-ends",
    ),
    pytest.param("panda", lambda: _turnaround(Q_PANDA, DIR_C, 0.4), (0.4,), 200, id="panda-turnaround"),
    pytest.param("planar", lambda: _turnaround(Q_PLANAR, D_PLANAR, 0.4), (0.4,), 200, id="planar-turnaround"),
    pytest.param("planar", lambda: _inflection(Q_PLANAR, D_PLANAR, 0.5), (0.5,), 200, id="planar-inflection"),
    pytest.param("panda", lambda: _inflection(Q_PANDA, DIR_C, 0.5), (0.5,), 200, id="panda-inflection"),
]


@pytest.mark.parametrize("robot_name,make_path,stationary,n", VANISHING_CASES)
def test_path_with_vanishing_derivative(request, robot_name, make_path, stationary, n):
    robot = request.getfixturevalue(robot_name)
    path = make_path()
    for s_star in stationary:  # the degeneracy really is there
        assert np.max(np.abs(path(s_star, 1))) <= 1e-15
    ras = pg.reach_avoid_set(robot, path, n_grid=n)
    assert not ras.empty and ras.mask.all()
    dyn = ras.plane.dynamics
    # ṡ is unbounded (x_upper = inf, the documented "no limit") only where the path is exactly at rest
    # to second order: q' = q'' = 0 makes every row independent of ṡ
    at_rest = np.all(dyn.dq == 0.0, axis=1) & np.all(dyn.ddq == 0.0, axis=1)
    _assert_set_sane(ras, allow_inf_where=at_rest)
    _assert_profile_within_limits(robot, ras)


# ----------------------------------------------------------------------------- 3. M_j(s) crosses zero
H = np.pi / 2
CROSSING_CASES = [
    # planar: M_1 = (0.01 + 0.02 c) a + 0.01 c b with c = 1 + cos q2; direction (1, -3) zeroes it at q2 = -π/2
    pytest.param("planar", [0.0, -1.0], [0.3, -1.9], ("torque",), 0, id="planar-between-grid-points"),
    pytest.param("planar", [0.0, -H + 0.45], [0.3, -H - 0.45], ("torque",), 0, id="planar-at-grid-point"),
    pytest.param(
        "panda",
        Q_PANDA,
        Q_PANDA + np.array([-0.671, -0.701, 0.251, 0.495, -0.082, -0.537, 0.437]),
        ("torque",),
        0,
        id="panda-torque",
    ),
    pytest.param(
        "panda",
        Q_PANDA,
        Q_PANDA + np.array([-0.671, -0.701, 0.251, 0.495, -0.082, -0.537, 0.437]),
        ("torque", "velocity"),
        0,
        id="panda-torque-velocity",
    ),
]


@pytest.mark.parametrize("robot_name,q0,q1,constraints,joint", CROSSING_CASES)
def test_inertia_coefficient_crossing_zero(request, robot_name, q0, q1, constraints, joint):
    robot = request.getfixturevalue(robot_name)
    path = pg.LinearPath(q0, q1)
    n = 200
    ras = pg.reach_avoid_set(robot, path, n_grid=n, constraints=constraints)
    M = ras.plane.dynamics.M[:, joint]
    assert M.min() < 0.0 < M.max(), "the chosen path must make M_j(s) change sign"
    assert not ras.empty and ras.mask.all()
    _assert_set_sane(ras)
    K = _toppra_controllable_sets(robot, path, n, velocity="velocity" in constraints)
    assert not np.isnan(K).any()
    scale = float(K[:, 1].max())
    np.testing.assert_allclose(ras.x_upper, K[:, 1], rtol=1e-6, atol=1e-9 * scale)
    np.testing.assert_allclose(ras.x_lower, K[:, 0], rtol=1e-6, atol=1e-9 * scale)
    _assert_profile_within_limits(robot, ras)


def test_inertia_coefficient_exactly_zero_at_a_grid_point(planar):
    """The crossing lands on s = 0.5 exactly (a stage row with p = 0): the set stays continuous there."""
    ras = pg.reach_avoid_set(planar, pg.LinearPath([0.0, -H + 0.45], [0.3, -H - 0.45]), n_grid=200)
    M = ras.plane.dynamics.M
    assert abs(M[100, 0]) <= 1e-15 * np.abs(M[:, 0]).max() + 1e-18
    up = ras.upper
    # no spike or dip at the zero: the neighbours bound the value at s = 0.5
    assert min(up[99], up[101]) * (1 - 1e-3) <= up[100] <= max(up[99], up[101]) * (1 + 1e-3)


# ----------------------------------------------------------------------------- 4. limits below gravity
GRAVITY_PATH = ([-0.3, 0.75], [0.3, -0.75])  # passes the stretched horizontal arm q = (0, 0) at s = 0.5


def test_torque_limits_too_weak_for_gravity(weak_planar):
    path = pg.LinearPath(*GRAVITY_PATH)
    assert np.allclose(path(0.5), 0.0)
    ras = pg.reach_avoid_set(weak_planar, path, n_grid=100)
    g = ras.plane.dynamics.g
    assert abs(g[50, 0]) == pytest.approx(1.4715, rel=1e-6)  # 0.25·9.81·0.2 + 0.25·9.81·0.4
    assert ras.empty
    assert ras.reason is not None and "gravity" in ras.reason
    for arr in (ras.lower, ras.upper, ras.x_lower, ras.x_upper):
        assert not np.isnan(arr).any()
    with pytest.raises(pg.InfeasibleError) as info:
        ras.time_optimal()
    assert ras.reason in str(info.value)
    with pytest.raises(pg.InfeasibleError, match="empty"):
        ras.profile(0.0, lam=0.5)


def test_torque_limits_too_weak_path_ending_horizontal(weak_planar):
    """The path ends at the horizontal arm moving only in the direction where joint 1's M_1 = 0: joint 1
    must hold 1.47 N·m with a 0.5 N·m limit at any speed, so the admissible region is empty at s = 1."""
    ras = pg.reach_avoid_set(weak_planar, pg.LinearPath([-0.4, 1.0], [0.0, 0.0]), n_grid=100)
    assert ras.empty
    assert "gravity" in ras.reason and "joint1" in ras.reason and "s = 1" in ras.reason
    assert not ras.plane.admissible().mask[-1]
    with pytest.raises(pg.InfeasibleError, match="gravity"):
        ras.time_optimal()


# ----------------------------------------------------------------------------- 5. bad targets
def test_target_interval_empty(planar):
    with pytest.raises(pg.InputError, match="empty"):
        pg.reach_avoid_set(planar, pg.LinearPath([0.0, 0.0], [0.5, 0.5]), target=(2.0, 1.0), n_grid=20)


def test_target_above_admissible_speeds(panda):
    path = pg.LinearPath(Q_PANDA, Q_PANDA + 0.3)
    assert "velocity" in panda.available_constraints
    with pytest.raises(pg.InputError, match="outside"):
        pg.reach_avoid_set(panda, path, target=(1e3, 2e3), n_grid=50)


@pytest.mark.parametrize("target", [(-1.0, 1.0), (-0.5, -0.1)])
def test_target_negative(planar, target):
    with pytest.raises(pg.InputError, match="lo >= 0"):
        pg.reach_avoid_set(planar, pg.LinearPath([0.0, 0.0], [0.5, 0.5]), target=target, n_grid=20)


def test_batched_target_above_admissible_speeds_is_an_input_error(panda):
    path = pg.LinearPath(Q_PANDA, Q_PANDA + 0.3)
    with pytest.raises(pg.InputError, match="outside"):
        pg.reach_avoid_sets(panda, [path], target=(1e3, 2e3), n_grid=50)


# ----------------------------------------------------------------------------- 6. non-finite input
# In the one bad-input table: tests/test_bad_input.py (CASES, the "non-finite" part).


# ----------------------------------------------------------------------------- 7. s_target < 1
@pytest.mark.parametrize("s_target", [0.5, 0.337])
@pytest.mark.parametrize("target", [(0.0, 0.0), (0.5, 1.0)])
@pytest.mark.parametrize("robot_name", ["planar", "panda"])
def test_s_target_before_path_end(request, robot_name, s_target, target):
    robot = request.getfixturevalue(robot_name)
    path = pg.LinearPath([0.0, 0.0], [0.5, 0.5]) if robot_name == "planar" else pg.LinearPath(Q_PANDA, Q_PANDA + 0.3)
    ras = pg.reach_avoid_set(robot, path, target=target, n_grid=100, s_target=s_target)
    assert ras.s[0] == 0.0
    assert ras.s[-1] == pytest.approx(s_target, abs=1e-12)
    assert np.all(np.diff(ras.s) > 0)
    assert ras.s_target == pytest.approx(s_target, abs=1e-12)
    assert ras.plane.s[-1] == 1.0 and s_target in ras.plane.s  # the grid was extended with s_target
    assert not ras.empty and ras.mask.all()
    _assert_set_sane(ras)
    w = ras.slice(s_target)
    assert w is not None
    lo, hi = target
    assert lo - 1e-9 <= w[0] <= w[1] <= hi + 1e-9
    prof = _assert_profile_within_limits(robot, ras)
    assert prof.s[-1] == pytest.approx(s_target, abs=1e-12)
    with pytest.raises(pg.InputError):
        ras.slice(min(1.0, s_target + 0.01))  # beyond the set's end


# ----------------------------------------------------------------------------- 8. explicit emptiness
def _assert_explicitly_empty_where_masked(ras):
    off = ~ras.mask
    for name in ("x_lower", "x_upper", "lower", "upper"):
        arr = getattr(ras, name)
        assert not np.isnan(arr).any()
        assert np.all(arr[off] == 0.0), f"{name} is not 0 where the set is empty"


def test_empty_set_is_explicit(weak_planar):
    ras = pg.reach_avoid_set(weak_planar, pg.LinearPath(*GRAVITY_PATH), n_grid=100)
    assert ras.empty
    assert ras.mask.dtype == bool and ras.mask.shape == ras.s.shape and not ras.mask.any()
    _assert_explicitly_empty_where_masked(ras)
    for s in (0.0, 0.25, 0.5, 0.5 + 1e-3, 1.0, float(ras.s[37])):
        assert ras.slice(s) is None
        assert not ras.contains(s, 0.0)
    reach = ras.reachable()
    assert reach.empty and not reach.mask.any()
    _assert_explicitly_empty_where_masked(reach)
    adm = ras.plane.admissible()
    assert not adm.mask.all()
    _assert_explicitly_empty_where_masked(adm)


def test_partially_empty_set_is_explicit(weak_planar):
    """Admissible only on s > 0.5 (the arm must be falling through the horizontal): R is empty on a prefix."""
    ras = pg.reach_avoid_set(weak_planar, pg.LinearPath([0.2, -0.5], [-0.2, 0.5]), target=(30.0, 50.0), n_grid=100)
    assert not ras.empty and not ras.mask.all()
    k = int(np.flatnonzero(~ras.mask)[-1])
    assert not ras.mask[: k + 1].any() and ras.mask[k + 1 :].all()  # empty on a prefix only
    assert ras.reason is not None and f"s = {ras.s[k]:.4g}" in ras.reason
    _assert_explicitly_empty_where_masked(ras)
    assert ras.slice(0.0) is None and ras.slice(float(ras.s[k])) is None
    assert ras.slice(float(ras.s[k + 1])) is not None
    assert ras.slice(1.0) is not None
    with pytest.raises(pg.InfeasibleError, match="empty there"):
        ras.time_optimal(0.0)


# ----------------------------------------------------------------------------- degenerate: zero length
@pytest.mark.parametrize("robot_name", ["planar", "panda"])
def test_zero_length_path_never_gives_nan(request, robot_name):
    robot = request.getfixturevalue(robot_name)
    q = Q_PLANAR if robot_name == "planar" else Q_PANDA
    try:
        ras = pg.reach_avoid_set(robot, pg.LinearPath(q, q), n_grid=20)
        prof = ras.time_optimal()
    except pg.PathgraphError:
        return  # rejecting the degenerate path is correct too
    assert np.all(np.isfinite(prof.sd)) and np.all(np.isfinite(prof.sdd))


def test_stage_ending_at_a_chain_joint_uses_the_left_piece(panda):
    """A chain of two Hermite edges is C¹ only: q'' jumps at its joint. With the interpolation scheme the
    stage that ends at the joint enforces the limits at its far end with the piece that ends there (the left
    limit), not with the one that starts there; the joint's own rows stay the right piece's."""
    from pathgraph.phase.constraints import stage_rows
    from pathgraph.phase.dynamics import projected_coefficients, PathDynamics
    from pathgraph.geometry.path import HermitePath, PiecewisePath
    from pathgraph.library.segment import segment_grid

    rng = np.random.default_rng(3)
    a = rng.uniform(-1, 1, 7) * 0.8
    b = a + rng.uniform(-1, 1, 7) * 0.3
    c = b + rng.uniform(-1, 1, 7) * 1.5
    t = (c - a) / np.linalg.norm(c - a)
    chain = PiecewisePath.chain(
        [HermitePath(a, b, b - a, np.linalg.norm(b - a) * t), HermitePath(b, c, np.linalg.norm(c - b) * t, c - b)]
    )
    joint = float(chain.breaks[1])
    grid = segment_grid(100, [joint])
    j = int(np.flatnonzero(grid == joint)[0])
    assert np.max(np.abs(chain(np.array([joint - 1e-9]), 2) - chain(np.array([joint]), 2))) > 10.0  # q'' jumps
    plane = pg.phase_plane(panda, chain, grid=grid, discretization="interpolation")
    rows = plane.rows
    m = rows.P.shape[1] // 2  # own rows, then the far end's
    ds = grid[j] - grid[j - 1]

    def far_rows(s):
        q, dq, ddq = (chain(np.array([s]), k) for k in (0, 1, 2))
        M, C, g = projected_coefficients(panda, q, dq, ddq)
        r = stage_rows(panda, PathDynamics(np.array([s]), q, dq, ddq, M, C, g), plane.constraints)
        return r.P[0] + 2 * ds * r.R[0], r.W[0]

    left_P, left_W = far_rows(joint - 1e-9)
    right_P, _ = far_rows(joint)
    np.testing.assert_allclose(rows.P[j - 1, m:], left_P, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(rows.W[j - 1, m:], left_W, rtol=1e-6, atol=1e-9)
    assert np.max(np.abs(rows.P[j - 1, m:] - right_P)) > 1e-3
    own = stage_rows(panda, plane.dynamics, plane.constraints)
    np.testing.assert_allclose(rows.P[j, :m], own.P[j])  # the joint's own rows: the right piece's
