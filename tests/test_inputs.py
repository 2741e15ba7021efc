"""Bad inputs: every one must raise a specific pathgraph error whose message names the problem.

Table-driven: (id, callable, expected exception class, message substring). The class is checked exactly
(a RobotError where a RobotError is due, not just any InputError) and never a bare ValueError/TypeError
from numpy, Python or pinocchio.
"""
from __future__ import annotations

import functools
from pathlib import Path as FsPath

import numpy as np
import pytest

import pathgraph as pg

NAN, INF = float("nan"), float("inf")
Q_PANDA = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])


# Lazily built, shared objects (the table is built at import time; robots load on first use only).
@functools.lru_cache(maxsize=None)
def planar() -> pg.Robot:
    return pg.Robot.planar_2link()


@functools.lru_cache(maxsize=None)
def panda() -> pg.Robot:
    return pg.Robot.from_example("panda")


@functools.lru_cache(maxsize=None)
def line2() -> pg.LinearPath:
    return pg.LinearPath([0.0, 0.0], [0.5, 0.5])


@functools.lru_cache(maxsize=None)
def line7() -> pg.LinearPath:
    return pg.LinearPath(Q_PANDA, Q_PANDA + 0.3)


@functools.lru_cache(maxsize=None)
def ras2() -> pg.ReachAvoidSet:
    return pg.reach_avoid_set(planar(), line2(), n_grid=50)


@functools.lru_cache(maxsize=None)
def prof2() -> pg.Profile:
    return ras2().time_optimal(0.0)


def ras(**kw):
    """reach_avoid_set on the planar arm and a straight line, with keyword overrides."""
    args = dict(robot=planar(), path=line2(), n_grid=20)
    args.update(kw)
    return pg.reach_avoid_set(args.pop("robot"), args.pop("path"), **args)


RobotE, PathE, InputE, InfE = pg.RobotError, pg.PathError, pg.InputError, pg.InfeasibleError

CASES = [
    # ------------------------------------------------------------------ Robot construction
    ("example-unknown", lambda: pg.Robot.from_example("no_such_robot"), RobotE, "unknown robot 'no_such_robot'"),
    ("example-none", lambda: pg.Robot.from_example(None), RobotE, "unknown robot"),
    ("example-bad-limit-length", lambda: pg.Robot.from_example("ur5", torque_limit=[1.0, 2.0]), RobotE,
     "torque_limit must have 6 entries"),
    ("urdf-missing", lambda: pg.Robot.from_urdf("/nonexistent/robot.urdf"), RobotE, "URDF file not found"),
    ("urdf-directory", lambda: pg.Robot.from_urdf(FsPath(__file__).parent), RobotE, "URDF file not found"),
    ("urdf-not-xml", lambda: pg.Robot.from_urdf(__file__), RobotE, "cannot read URDF"),
    pytest.param("urdf-none", lambda: pg.Robot.from_urdf(None), RobotE, "urdf must be a file path"),
    ("model-not-pinocchio", lambda: pg.Robot("model"), RobotE, "must be a pinocchio.Model"),
    ("torque-wrong-length", lambda: planar().with_limits(torque_limit=[1.0, 2.0, 3.0]), RobotE,
     "torque_limit must have 2 entries, got 3"),
    ("torque-empty", lambda: planar().with_limits(torque_limit=[]), RobotE, "torque_limit must have 2 entries"),
    ("torque-zero", lambda: planar().with_limits(torque_limit=[0.0, 1.0]), RobotE,
     "torque_limit must be positive"),
    ("torque-negative", lambda: planar().with_limits(torque_limit=[-1.0, 1.0]), RobotE,
     "torque_limit must be positive"),
    ("torque-strings", lambda: planar().with_limits(torque_limit=["a", "b"]), RobotE,
     "torque_limit must be numeric"),
    ("torque-string-scalar", lambda: planar().with_limits(torque_limit="strong"), RobotE,
     "torque_limit must be numeric"),
    ("torque-dict", lambda: planar().with_limits(torque_limit={"joint1": 1.0}), RobotE,
     "torque_limit must be numeric"),
    ("torque-nan", lambda: planar().with_limits(torque_limit=[NAN, 1.0]), RobotE, "torque_limit must be finite"),
    ("torque-inf", lambda: planar().with_limits(torque_limit=[1.0, INF]), RobotE, "torque_limit must be finite"),
    ("velocity-negative", lambda: planar().with_limits(velocity_limit=[-1.0, 1.0]), RobotE,
     "velocity_limit must be positive"),
    ("velocity-wrong-length", lambda: panda().with_limits(velocity_limit=[1.0] * 6), RobotE,
     "velocity_limit must have 7 entries, got 6"),
    ("acceleration-zero", lambda: planar().with_limits(acceleration_limit=[0.0, 1.0]), RobotE,
     "acceleration_limit must be positive"),
    ("energy-negative", lambda: planar().with_limits(energy_limit=-1.0), RobotE,
     "energy_limit must be positive and finite"),
    ("energy-string", lambda: planar().with_limits(energy_limit="x"), RobotE, "energy_limit must be a number"),
    ("ee-speed-zero", lambda: planar().with_limits(ee_speed_limit=0.0), RobotE,
     "ee_speed_limit must be positive and finite"),
    ("ee-frame-unknown", lambda: planar().with_limits(ee_frame="no_frame"), RobotE, "has no frame 'no_frame'"),
    pytest.param("ee-frame-int", lambda: planar().with_limits(ee_frame=3), RobotE, "frame"),
    ("position-limits-crossed", lambda: planar().with_limits(position_lower=[0.0, 0.0],
                                                              position_upper=[-1.0, -1.0]), RobotE,
     "inconsistent position limits"),
    ("position-limits-length", lambda: planar().with_limits(position_lower=[0.0], position_upper=[1.0]), RobotE,
     "position limits must have 2 entries"),
    pytest.param("position-limits-strings", lambda: planar().with_limits(position_lower=["a", "b"]), RobotE,
                 "position"),
    # ------------------------------------------------------------------ paths
    ("linear-q0-2d", lambda: pg.LinearPath([[0.0, 0.0]], [[1.0, 1.0]]), PathE, "q0 must have 1 dimension"),
    ("linear-q0-scalar", lambda: pg.LinearPath(0.0, 1.0), PathE, "q0 must have 1 dimension"),
    ("linear-dof-mismatch", lambda: pg.LinearPath([0.0, 0.0], [1.0, 1.0, 1.0]), PathE,
     "q1 must have shape (2,), got (3,)"),
    ("linear-strings", lambda: pg.LinearPath(["a", "b"], [1.0, 1.0]), PathE, "q0 must be numeric"),
    ("linear-ragged", lambda: pg.LinearPath([[0.0, 0.0], [1.0]], [0.0, 0.0]), PathE, "q0 must be numeric"),
    ("spline-one-waypoint", lambda: pg.SplinePath([[0.0, 0.0]]), PathE, "at least 2 waypoints, got 1"),
    ("spline-1d-waypoints", lambda: pg.SplinePath([0.0, 1.0, 2.0]), PathE, "waypoints must have 2 dimension"),
    ("spline-3d-waypoints", lambda: pg.SplinePath(np.zeros((3, 2, 2))), PathE, "waypoints must have 2 dimension"),
    ("spline-duplicate-waypoints", lambda: pg.SplinePath([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]), PathE,
     "consecutive waypoints coincide"),
    ("spline-ragged", lambda: pg.SplinePath([[0.0, 0.0], [1.0, 0.0, 3.0]]), PathE, "waypoints must be numeric"),
    ("spline-knots-name", lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1]], knots="foo"), PathE,
     "knots must be 'chord', 'uniform' or an array"),
    ("spline-knots-decreasing", lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1]], knots=[0.0, 2.0, 1.0]), PathE,
     "knots must be strictly increasing"),
    ("spline-knots-length", lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1]], knots=[0.0, 1.0]), PathE,
     "knots must have shape (3,)"),
    ("spline-bc-type", lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1], [2, 2]], bc_type="foo"), PathE,
     "cannot build spline"),
    pytest.param("spline-zero-dof", lambda: pg.SplinePath(np.zeros((3, 0))), PathE, "waypoints"),
    ("poly-1d", lambda: pg.PolynomialPath([1.0, 2.0, 3.0]), PathE, "coeffs must be a (dof, degree + 1) array"),
    ("poly-no-columns", lambda: pg.PolynomialPath(np.zeros((2, 0))), PathE,
     "coeffs must be a (dof, degree + 1) array"),
    ("poly-string", lambda: pg.PolynomialPath("abc"), PathE, "coeffs must be numeric"),
    ("hermite-dq0-shape", lambda: pg.HermitePath([0, 0], [1, 1], [0.0], [0, 0]), PathE,
     "dq0 must have shape (2,), got (1,)"),
    ("hermite-q1-shape", lambda: pg.HermitePath([0, 0], [1, 1, 1], [0, 0], [0, 0]), PathE,
     "q1 must have shape (2,), got (3,)"),
    ("eval-order-5", lambda: line2()(0.5, 5), PathE, "order must be 0, 1, 2 or 3, got 5"),
    ("eval-order-negative", lambda: line2()(0.5, -1), PathE, "order must be 0, 1, 2 or 3"),
    ("eval-order-string", lambda: line2()(0.5, "1"), PathE, "order must be 0, 1, 2 or 3"),
    ("eval-s-above-1", lambda: line2()(1.5), PathE, "must lie in [0, 1]"),
    ("eval-s-below-0", lambda: line2()(-0.1), PathE, "must lie in [0, 1]"),
    ("eval-s-array-out", lambda: line2()(np.array([0.2, 1.01])), PathE, "must lie in [0, 1]"),
    ("eval-s-string", lambda: line2()("half"), PathE, "path parameter s must be numeric"),
    ("eval-s-none", lambda: line2()(None), PathE, "path parameter s must be finite"),
    # ------------------------------------------------------------------ reach_avoid_set
    ("ras-path-dof", lambda: ras(robot=panda()), PathE, "path has 2 joints, the robot has 7"),
    ("ras-not-a-path", lambda: ras(path=3), PathE, "a path must be callable"),
    ("ras-not-a-robot", lambda: ras(robot="panda"), InputE, "robot must be a pathgraph.Robot"),
    ("ras-n-grid-0", lambda: ras(n_grid=0), InputE, "n_grid must be a positive integer, got 0"),
    ("ras-n-grid-negative", lambda: ras(n_grid=-3), InputE, "n_grid must be a positive integer, got -3"),
    ("ras-n-grid-float", lambda: ras(n_grid=2.5), InputE, "n_grid must be a positive integer, got 2.5"),
    ("ras-n-grid-bool", lambda: ras(n_grid=True), InputE, "n_grid must be a positive integer, got True"),
    ("ras-n-grid-string", lambda: ras(n_grid="10"), InputE, "n_grid must be a positive integer"),
    ("ras-constraint-unknown", lambda: ras(constraints=("torque", "jerk")), InputE, "unknown constraint 'jerk'"),
    ("ras-constraint-acceleration-missing", lambda: ras(constraints=("torque", "acceleration")), InputE,
     "constraint 'acceleration' selected but robot 'planar_2link' has no such limit"),
    ("ras-constraint-velocity-missing", lambda: ras(constraints=("torque", "velocity")), InputE,
     "constraint 'velocity' selected"),
    ("ras-constraint-energy-missing", lambda: ras(constraints=("torque", "energy")), InputE,
     "constraint 'energy' selected"),
    ("ras-constraint-no-acceleration-bound", lambda: ras(robot=panda(), path=line7(), constraints=("velocity",)),
     InputE, "select 'torque' or 'acceleration'"),
    ("ras-constraint-empty", lambda: ras(constraints=()), InputE, "select 'torque' or 'acceleration'"),
    pytest.param("ras-constraint-int", lambda: ras(constraints=3), InputE, "constraint"),
    pytest.param("ras-constraint-unhashable", lambda: ras(constraints=[["torque"]]), InputE, "constraint"),
    ("ras-margin-negative", lambda: ras(margin=-0.1), InputE, "margin must lie in [0, 1), got -0.1"),
    ("ras-margin-one", lambda: ras(margin=1.0), InputE, "margin must lie in [0, 1), got 1.0"),
    ("ras-margin-string", lambda: ras(margin="x"), InputE, "margin must be a number"),
    ("ras-s-target-zero", lambda: ras(s_target=0), InputE, "s_target must lie in (0, 1], got 0.0"),
    ("ras-s-target-above-1", lambda: ras(s_target=1.5), InputE, "s_target must lie in (0, 1], got 1.5"),
    pytest.param("ras-s-target-string", lambda: ras(s_target="end"), InputE, "s_target"),
    pytest.param("ras-s-target-none", lambda: ras(s_target=None), InputE, "s_target"),
    ("ras-s-target-off-grid", lambda: ras(grid=[0.0, 0.5, 1.0], s_target=0.3), InputE,
     "s_target = 0.3 is not a grid point"),
    ("ras-discretization", lambda: ras(discretization="foo"), InputE, "discretization must be one of"),
    ("ras-grid-not-from-0", lambda: ras(grid=[0.1, 0.5, 1.0]), InputE, "grid must increase strictly from 0 to 1"),
    ("ras-grid-not-to-1", lambda: ras(grid=[0.0, 0.5, 0.9]), InputE, "grid must increase strictly from 0 to 1"),
    ("ras-grid-decreasing", lambda: ras(grid=[0.0, 0.6, 0.5, 1.0]), InputE,
     "grid must increase strictly from 0 to 1"),
    ("ras-grid-repeated", lambda: ras(grid=[0.0, 0.5, 0.5, 1.0]), InputE, "grid must increase strictly"),
    ("ras-grid-2d", lambda: ras(grid=[[0.0, 1.0]]), InputE, "grid must have 1 dimension"),
    ("ras-target-empty", lambda: ras(target=(2.0, 1.0)), InputE, "target is empty: lo = 2.0 > hi = 1.0"),
    ("ras-target-negative", lambda: ras(target=(-1.0, 1.0)), InputE, "target must have lo >= 0"),
    ("ras-target-triple", lambda: ras(target=(0.0, 1.0, 2.0)), InputE, "target must be a pair (lo, hi)"),
    ("ras-target-none", lambda: ras(target=None), InputE, "target must be a pair (lo, hi)"),
    ("ras-target-outside", lambda: ras(robot=panda(), path=line7(), target=(1e3, 2e3)), InputE,
     "lies outside the admissible speeds"),
    ("ras-batch-no-paths", lambda: pg.reach_avoid_sets(planar(), [], n_grid=10), InputE, "no paths given"),
    # ------------------------------------------------------------------ sets
    ("slice-above", lambda: ras2().slice(1.5), InputE, "lies outside the set's interval"),
    pytest.param("slice-string", lambda: ras2().slice("end"), InputE, "'end'"),
    pytest.param("contains-string", lambda: ras2().contains(0.5, "fast"), InputE, "'fast'"),
    ("reachable-start-negative", lambda: ras2().reachable(start=(-1.0, 0.0)), InputE, "start must have lo >= 0"),
    ("reachable-start-empty", lambda: ras2().reachable(start=(2.0, 1.0)), InputE, "start is empty"),
    ("plane-reachable-backwards", lambda: ras2().plane.reachable_set(s_start=0.5, s_end=0.2), InputE,
     "s_end = 0.2 must exceed s_start = 0.5"),
    ("forward-n-grid-0", lambda: pg.forward_reachable_set(planar(), line2(), n_grid=0), InputE,
     "n_grid must be a positive integer"),
    # ------------------------------------------------------------------ profiles
    ("profile-sd-start-negative", lambda: ras2().time_optimal(-1.0), InputE, "sd_start >= 0"),
    ("profile-sd-start-far-above", lambda: ras2().time_optimal(1e3), InfE, "outside the reach-avoid set"),
    ("profile-sd-start-string", lambda: ras2().time_optimal("fast"), InputE, "sd_start and lam must be numbers"),
    ("profile-lam-above-1", lambda: ras2().profile(0.0, lam=1.5), InputE, "lam in [0, 1]"),
    ("profile-lam-negative", lambda: ras2().profile(0.0, lam=-0.1), InputE, "lam in [0, 1]"),
    ("profile-s-start-off-grid", lambda: ras2().time_optimal(0.0, s_start=0.33), InputE,
     "s_start = 0.33 is not a grid point"),
    ("profile-s-start-at-target", lambda: ras2().time_optimal(0.0, s_start=1.0), InputE,
     "must lie before the target"),
    pytest.param("profile-s-start-string", lambda: ras2().time_optimal(0.0, s_start="begin"), InputE, "s_start"),
    ("trajectory-dt-zero", lambda: prof2().trajectory(dt=0), InputE, "dt must be positive and finite, got 0.0"),
    ("trajectory-dt-negative", lambda: prof2().trajectory(dt=-1), InputE,
     "dt must be positive and finite, got -1.0"),
    ("trajectory-dt-nan", lambda: prof2().trajectory(dt=NAN), InputE, "dt must be positive and finite, got nan"),
    ("trajectory-dt-inf", lambda: prof2().trajectory(dt=INF), InputE, "dt must be positive and finite"),
    pytest.param("trajectory-dt-string", lambda: prof2().trajectory(dt="fine"), InputE, "dt"),
]


def _case_id(case) -> str:
    return case.values[0] if hasattr(case, "values") else case[0]


@pytest.mark.parametrize("case_id,call,exc,fragment", CASES, ids=[_case_id(c) for c in CASES])
def test_bad_input_raises_specific_error(case_id, call, exc, fragment):
    with pytest.raises(pg.PathgraphError) as info:
        call()
    err = info.value
    assert type(err) is exc, f"{case_id}: expected {exc.__name__}, got {type(err).__name__}: {err}"
    assert fragment in str(err), f"{case_id}: {fragment!r} not in message {str(err)!r}"


def test_table_is_large_and_ids_unique():
    ids = [_case_id(c) for c in CASES]
    assert len(ids) >= 25
    assert len(set(ids)) == len(ids)


def test_error_hierarchy():
    """Callers can catch every pathgraph error, and the input errors as ValueError."""
    assert issubclass(pg.RobotError, pg.InputError) and issubclass(pg.PathError, pg.InputError)
    assert issubclass(pg.InputError, ValueError) and issubclass(pg.InputError, pg.PathgraphError)
    assert issubclass(pg.InfeasibleError, pg.PathgraphError) and not issubclass(pg.InfeasibleError, ValueError)


def test_public_names_of_the_issues_are_importable():
    """The names the issues spell out are the public contract."""
    for name in ("Robot", "LinearPath", "PolynomialPath", "SplinePath", "HermitePath", "reach_avoid_set",
                 "ReachAvoidSet", "find_switches", "Switch", "switching_interval", "Scene", "Library"):
        assert hasattr(pg, name), name
    for attr in ("model", "dof", "torque_limit", "velocity_limit", "acceleration_limit"):
        assert hasattr(pg.Robot.planar_2link(), attr)
