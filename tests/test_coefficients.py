"""The fused pass of eq. 2's coefficients (pathgraph.phase.coefficients) against pinocchio's rnea, the reference.

M = rnea₀(q, 0, q'), C = rnea₀(q, q', q'') (model without gravity), g = rnea(q, 0, 0), computed here with
pinocchio directly, row by row.
"""

from __future__ import annotations

import pickle

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from pathgraph.phase import coefficients, dynamics

TOL = 1e-10


def _example(name: str) -> pg.Robot:
    import example_robot_data as erd

    return pg.Robot(erd.load(name).model, name=name)


def _branching() -> pg.Robot:
    """A tree (two branches off joint 2) with every joint kind the fused pass handles, odd axes, odd
    placements, offset centres of mass, full rotational inertias and armature."""
    rng = np.random.default_rng(7)
    model = pin.Model()
    model.gravity.linear = np.array([0.3, -1.2, -9.7])
    kinds = [
        pin.JointModelRZ(),
        pin.JointModelRevoluteUnaligned(np.array([0.3, -0.5, 0.8]) / np.sqrt(0.98)),
        pin.JointModelPX(),
        pin.JointModelRY(),
        pin.JointModelPrismaticUnaligned(np.array([0.6, 0.0, 0.8])),
        pin.JointModelRX(),
        pin.JointModelPZ(),
        pin.JointModelPY(),
    ]
    parents = [0, 1, 2, 3, 2, 5, 4, 6]
    for k, (jm, p) in enumerate(zip(kinds, parents)):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.3, size=3))
        j = model.addJoint(p, jm, placement, f"j{k}")
        A = rng.normal(size=(3, 3))
        model.appendBodyToJoint(
            j,
            pin.Inertia(rng.uniform(0.5, 3.0), rng.normal(scale=0.2, size=3), A @ A.T + 0.1 * np.eye(3)),
            pin.SE3.Identity(),
        )
    model.addFrame(pin.Frame("ee", model.njoints - 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    model.armature = rng.uniform(0.0, 0.2, size=model.nv)
    n = model.nv
    return pg.Robot(
        model,
        name="branching",
        torque_limit=np.full(n, 200.0),
        velocity_limit=np.full(n, 3.0),
        position_lower=np.full(n, -1.0),
        position_upper=np.full(n, 1.0),
    )


def _helical() -> pg.Robot:
    """A 2-joint arm whose second joint is helical (nq = nv = 1, accepted by Robot; not by the fused pass)."""
    model = pin.Model()
    zero = np.zeros((3, 3))
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    model.appendBodyToJoint(j1, pin.Inertia(1.0, np.array([0.2, 0.0, 0.0]), 0.01 * np.eye(3)), pin.SE3.Identity())
    j2 = model.addJoint(
        j1, pin.JointModelHX(0.05), pin.SE3(pin.exp3(np.array([0.0, 1.0, 0.0])), np.array([0.3, 0.0, 0.0])), "j2"
    )
    model.appendBodyToJoint(j2, pin.Inertia(0.5, np.array([0.1, 0.05, 0.0]), zero), pin.SE3.Identity())
    model.addFrame(pin.Frame("ee", j2, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return pg.Robot(
        model,
        name="helical",
        torque_limit=[20.0, 8.0],
        velocity_limit=[2.0, 2.0],
        position_lower=[-2.0, -2.0],
        position_upper=[2.0, 2.0],
    )


ROBOTS = {
    "panda": lambda: pg.Robot.from_example("panda"),
    "ur5": lambda: pg.Robot.from_example("ur5"),
    "planar_2link": pg.Robot.planar_2link,
    "talos_arm": lambda: _example("talos_arm"),  # RX/RY/RZ joints, non-zero armature
    "z1": lambda: _example("z1"),
    "branching": _branching,
}


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot(request) -> pg.Robot:
    return ROBOTS[request.param]()


def reference(robot: pg.Robot, q, dq, ddq):
    """(M, C, g) by pinocchio's rnea, row by row: the independent reference."""
    model = robot.model
    free = model.copy()
    free.gravity.linear = np.zeros(3)
    data, free_data = model.createData(), free.createData()
    zero = np.zeros(robot.dof)
    M = np.array([pin.rnea(free, free_data, a, zero, b) for a, b in zip(q, dq)])
    C = np.array([pin.rnea(free, free_data, a, b, c) for a, b, c in zip(q, dq, ddq)])
    g = np.array([pin.rnea(model, data, a, zero, zero) for a in q])
    return M, C, g


def rel_errors(got, ref) -> list[float]:
    return [float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b))))) for a, b in zip(got, ref)]


def random_states(robot: pg.Robot, n: int, seed: int):
    rng = np.random.default_rng(seed)
    lo = np.maximum(robot.position_lower, -np.pi)
    hi = np.minimum(robot.position_upper, np.pi)
    q = lo + (hi - lo) * rng.uniform(size=(n, robot.dof))
    return q, rng.normal(scale=2.0, size=(n, robot.dof)), rng.normal(scale=5.0, size=(n, robot.dof))


def random_path(robot: pg.Robot, seed: int) -> pg.SplinePath:
    rng = np.random.default_rng(seed)
    lo = np.maximum(robot.position_lower, -np.pi)
    hi = np.minimum(robot.position_upper, np.pi)
    return pg.SplinePath(lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(5, robot.dof)))


def test_fused_pass_handles_the_robot(robot):
    assert coefficients.kernel_model(robot) is not None


@pytest.mark.parametrize("n", [1, 37, 1200])  # 1200 rows: the parallel pass
def test_random_configurations_match_pinocchio(robot, n):
    q, dq, ddq = random_states(robot, n, seed=n)
    got = dynamics.projected_coefficients(robot, q, dq, ddq, method="fused")
    errs = rel_errors(got, reference(robot, q, dq, ddq))
    assert max(errs) < TOL, errs


def test_random_paths_match_pinocchio(robot):
    s = np.linspace(0.0, 1.0, 151)
    paths = [random_path(robot, seed) for seed in range(3)]
    dyn = dynamics.stacked_dynamics(robot, paths, s)
    for k in range(len(paths)):
        d = dyn.path(k)
        errs = rel_errors((d.M, d.C, d.g), reference(robot, d.q, d.dq, d.ddq))
        assert max(errs) < TOL, errs


def test_stacked_paths_are_each_paths_own_values(robot):
    """Hermite segments (evaluated together, PolynomialPath.jets_into) among splines and lines: every path's
    q, q', q'' in the stack are the values it gives itself (a Hermite's to the bit), and its coefficients
    pinocchio's."""
    rng = np.random.default_rng(5)
    s = np.linspace(0.0, 1.0, 101)
    lo = np.maximum(robot.position_lower, -np.pi)
    hi = np.minimum(robot.position_upper, np.pi)
    a, b, t0, t1 = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(4, 6, robot.dof))
    paths = [pg.HermitePath(a[k], b[k], t0[k], t1[k]) for k in range(4)]
    paths[2:2] = [random_path(robot, 7), pg.LinearPath(a[4], b[4])]
    dyn = dynamics.stacked_dynamics(robot, paths, s)
    for k, path in enumerate(paths):
        for order, got in enumerate((dyn.q[k], dyn.dq[k], dyn.ddq[k])):
            if type(path) is pg.HermitePath:
                np.testing.assert_array_equal(got, path(s, order))
            else:  # the spline's compiled jet, not scipy's: equal to round-off
                np.testing.assert_allclose(got, path(s, order), rtol=1e-12, atol=1e-12)
        d = dyn.path(k)
        assert max(rel_errors((d.M, d.C, d.g), reference(robot, d.q, d.dq, d.ddq))) < TOL


def test_fused_equals_the_rnea_sweeps_and_keeps_small_terms(robot):
    """M and C keep full precision where q' -> 0 while g is large (the model without gravity)."""
    q, dq, ddq = random_states(robot, 50, seed=3)
    dq *= 1e-9
    ddq *= 1e-9
    fused = dynamics.projected_coefficients(robot, q, dq, ddq, method="fused")
    ref = reference(robot, q, dq, ddq)
    for a, b in zip(fused, ref):
        assert np.max(np.abs(a - b)) <= 1e-10 * max(float(np.max(np.abs(b))), 1e-300)
    rnea = dynamics.projected_coefficients(robot, q, dq, ddq, method="rnea")
    assert max(rel_errors(fused, rnea)) < TOL


def test_serial_and_parallel_passes_agree(robot):
    km = coefficients.kernel_model(robot)
    q, dq, ddq = random_states(robot, 2 * coefficients.PARALLEL_MIN_ROWS + 5, seed=11)
    one = coefficients.fused_coefficients(km, q, dq, ddq, threads=1)
    two = coefficients.fused_coefficients(km, q, dq, ddq, threads=2)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)


def test_the_fused_pass_survives_pickling(robot):
    q, dq, ddq = random_states(robot, 5, seed=5)
    before = dynamics.projected_coefficients(robot, q, dq, ddq)
    clone = pickle.loads(pickle.dumps(robot))
    assert coefficients.kernel_model(clone) is not None
    for a, b in zip(before, dynamics.projected_coefficients(clone, q, dq, ddq)):
        np.testing.assert_array_equal(a, b)


def test_reach_avoid_sets_agree_through_both_paths(robot, monkeypatch):
    path = random_path(robot, seed=1)
    names = ("torque",) if not np.any(np.isfinite(robot.velocity_limit)) else ("torque", "velocity")
    fused = pg.reach_avoid_set(robot, path, n_grid=120, constraints=names)
    monkeypatch.setattr(dynamics, "METHOD", "rnea")
    rnea = pg.reach_avoid_set(robot, path, n_grid=120, constraints=names)
    np.testing.assert_array_equal(fused.mask, rnea.mask)
    scale = max(1.0, float(rnea.x_upper.max()))
    assert np.max(np.abs(fused.x_upper - rnea.x_upper)) <= 1e-9 * scale
    assert np.max(np.abs(fused.x_lower - rnea.x_lower)) <= 1e-9 * scale


# ----------------------------------------------------------------------------- unsupported models
def test_helical_joint_falls_back_to_rnea_with_identical_sets(monkeypatch):
    robot = _helical()
    assert coefficients.kernel_model(robot) is None
    with pytest.raises(ValueError, match="fused"):
        dynamics.projected_coefficients(robot, np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2)), method="fused")
    q, dq, ddq = random_states(robot, 40, seed=2)
    auto = dynamics.projected_coefficients(robot, q, dq, ddq)
    ref = reference(robot, q, dq, ddq)
    assert max(rel_errors(auto, ref)) < TOL
    for a, b in zip(auto, dynamics.projected_coefficients(robot, q, dq, ddq, method="rnea")):
        np.testing.assert_array_equal(a, b)
    path = pg.SplinePath([[-0.5, -0.4], [0.2, 0.3], [0.6, -0.2]])
    auto_set = pg.reach_avoid_set(robot, path, n_grid=80)
    monkeypatch.setattr(dynamics, "METHOD", "rnea")
    rnea_set = pg.reach_avoid_set(robot, path, n_grid=80)
    assert not auto_set.empty
    for name in ("x_lower", "x_upper", "mask"):
        np.testing.assert_array_equal(getattr(auto_set, name), getattr(rnea_set, name))


def test_unknown_method_is_refused():
    robot = pg.Robot.planar_2link()
    with pytest.raises(ValueError, match="method"):
        dynamics.projected_coefficients(robot, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), method="fast")


@pytest.mark.parametrize(
    "make",
    [
        lambda m: m.addJoint(
            0, pin.JointModelUniversal(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), pin.SE3.Identity(), "u"
        ),
        lambda m: m.addJoint(0, pin.JointModelTranslation(), pin.SE3.Identity(), "t"),
        lambda m: m.addJoint(0, pin.JointModelHelicalUnaligned(np.array([0, 0.6, 0.8]), 0.1), pin.SE3.Identity(), "h"),
    ],
)
def test_models_the_fused_pass_does_not_handle(make):
    model = pin.Model()
    j = make(model)
    model.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    assert coefficients.build_kernel_model(model) is None


def test_robots_without_a_pinocchio_model_use_their_rnea():
    """A duck-typed robot (only ``rnea``) keeps the rnea sweeps."""
    real = pg.Robot.planar_2link()

    class Duck:
        __slots__ = ()  # not weak-referenceable either
        name = "duck"
        rnea = staticmethod(real.rnea)

    q, dq, ddq = random_states(real, 7, seed=9)
    got = dynamics.projected_coefficients(Duck(), q, dq, ddq)
    for a, b in zip(got, dynamics.projected_coefficients(real, q, dq, ddq, method="rnea")):
        np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------- the other compiled phases
def _general_rows(robot, dyn, names, margin):
    """constraints.stage_rows through its general (numpy) form."""
    from pathgraph.phase import constraints

    saved = robot.torque_symmetric
    # the compiled form serves symmetric limits only; a Robot is immutable, so the test goes round __setattr__
    object.__setattr__(robot, "torque_symmetric", False)
    try:
        return constraints.stage_rows(robot, dyn, names, margin)
    finally:
        object.__setattr__(robot, "torque_symmetric", saved)


@pytest.mark.slow
@pytest.mark.parametrize("names", [("torque",), ("torque", "velocity"), ("velocity", "torque")])
@pytest.mark.parametrize("margin", [0.0, 0.15])
def test_compiled_torque_rows_equal_the_general_rows(names, margin):
    from pathgraph.phase import constraints

    robot = pg.Robot.from_example("panda")
    s = np.linspace(0.0, 1.0, 97)
    dyn = dynamics.stacked_dynamics(robot, [random_path(robot, k) for k in range(3)], s)
    dyn.dq[0, 4, 2] = 0.0  # no cap from a joint at rest
    dyn.dq[1, 9, :] = 0.0  # no cap at all
    for d in (dyn, dyn.path(2)):
        fast = constraints.stage_rows(robot, d, names, margin)
        ref = _general_rows(robot, d, names, margin)
        for a, b in zip((fast.P, fast.R, fast.W, fast.xcap), (ref.P, ref.R, ref.W, ref.xcap)):
            assert a.shape == b.shape
            np.testing.assert_array_equal(a, b)


def test_spline_jet_matches_the_spline():
    robot = pg.Robot.from_example("ur5")
    path = random_path(robot, 4)
    s = np.concatenate([np.linspace(0.0, 1.0, 333), path.knots, [0.0, 1.0]])
    for k, arr in enumerate(path.jet(s)):
        np.testing.assert_allclose(arr, path(s, k), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("bc_type", ["not-a-knot", "natural", "clamped"])
def test_spline_is_scipys_cubic_spline(bc_type):
    """SplinePath's compiled C² cubic (pathgraph/geometry/path.py) is scipy's CubicSpline with the same end
    conditions — values and the three derivatives, at random points and at the knots, for 2 to 40 waypoints,
    chord-length and uniform knots — and its polynomial pieces (the continuous certificate's) are scipy's; a
    condition scipy has and SplinePath does not is a PathError."""
    from scipy.interpolate import CubicSpline

    from pathgraph.geometry.clearance import polynomial_segments

    rng = np.random.default_rng(11)
    for trial in range(60):
        n, dof = int(rng.integers(2, 41)), int(rng.integers(1, 8))
        w = np.cumsum(rng.normal(size=(n, dof)), axis=0)
        path = pg.SplinePath(w, knots="chord" if trial % 2 else "uniform", bc_type=bc_type)
        ref = CubicSpline(path.knots, w, bc_type="natural" if n == 2 else bc_type, axis=0)
        s = np.concatenate([rng.random(40), path.knots])
        for order in range(4):
            want = ref(s, order)
            np.testing.assert_allclose(path(s, order), want, rtol=0, atol=1e-10 * max(1.0, np.abs(want).max()))
        breaks, C = polynomial_segments(path)
        want = np.asarray(ref.c)[::-1].transpose(1, 0, 2)
        np.testing.assert_allclose(breaks, ref.x, rtol=0, atol=0)
        np.testing.assert_allclose(C, want, rtol=0, atol=1e-10 * max(1.0, np.abs(want).max()))  # cubic terms: t / dx²
    with pytest.raises(pg.PathError, match="bc_type"):
        pg.SplinePath(np.eye(3), bc_type="periodic")


def test_gauss_legendre_nodes_are_scipys():
    """The quadrature of planners/fallback.py's arc lengths (Newton on the Legendre recurrence) gives scipy's
    roots_legendre nodes and weights."""
    from scipy.special import roots_legendre

    from planners.fallback import gauss_legendre

    for n in (1, 2, 3, 7, 64, 256):
        x, w = gauss_legendre(n)
        xr, wr = roots_legendre(n)
        np.testing.assert_allclose(x, xr, rtol=0, atol=1e-15)
        np.testing.assert_allclose(w, wr, rtol=0, atol=5e-14)
