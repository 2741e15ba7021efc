"""Robot limits: asymmetric torque bounds (the bounds are the truth) and manufacturer limits by default
(Franka's, UR's, MoveIt joint_limits.yaml files, limits stored in a library's robot identity)."""

from __future__ import annotations

import json
import re
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.errors import RobotError
from pathgraph.geometry.robot import FRANKA_JOINT_LIMITS
from pathgraph.phase.control import TrackingLaw
from pathgraph.phase.simulation import simulate
from pathgraph.phase.trajectory import Trajectory
from pathgraph.plans.verify import verify
from conftest import needs_mbm, random_spline, shared_path, toppra_instance
from test_toppra import _close, interpolation_difference

MBM_URDF = shared_path("data", "motionbenchmaker", "robots", "panda", "panda.urdf")

FRANKA = {
    "position_lower": [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
    "position_upper": [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
    "velocity_limit": [2.175] * 4 + [2.61] * 3,
    "acceleration_limit": [15, 7.5, 10, 12.5, 15, 20, 20],
    "jerk_limit": [7500, 3750, 5000, 6250, 7500, 10000, 10000],
    "torque_limit": [87] * 4 + [12] * 3,
}

#: Asymmetric Panda bounds (N·m): every joint's interval contains the gravity load of the paths below.
PANDA_LOWER = [-60.0, -80.0, -40.0, -70.0, -9.0, -12.0, -5.0]
PANDA_UPPER = [87.0, 50.0, 87.0, 30.0, 12.0, 7.0, 12.0]


def _asym_panda(panda):
    return panda.with_limits(torque_bounds=(PANDA_LOWER, PANDA_UPPER), acceleration_limit=None, jerk_limit=None)


def _lifting_planar(lower1=0.5):
    """The paper's planar arm with joint 1 only able to push up (lower > 0: zero torque excluded)."""
    return pg.Robot.planar_2link(torque_bounds=([lower1, -3.5], [6.5, 3.5]), velocity_limit=[3.0, 3.0])


def _planar_path():
    """Joint 1 near horizontal (its gravity torque stays in [1.3, 1.47] N·m, above a 0.5 N·m lower bound);
    no singular point (M_1(s) keeps its sign), so tracking needs no margin."""
    return pg.SplinePath(np.array([[-0.6, 0.6], [-0.1, 0.2], [0.4, -0.3]]))


# ----------------------------------------------------------------------------- asymmetric bounds
@pytest.mark.parametrize("seed", [101, 102, 103, 104])
def test_asymmetric_sets_match_toppra(panda, seed):
    robot = _asym_panda(panda)
    path = random_spline(robot, seed, n_waypoints=4, spread=0.4)
    grid = np.linspace(0.0, 1.0, 201)
    inst = toppra_instance(robot, path, grid)
    K = inst.compute_controllable_sets(0.0, 0.0)
    assert not np.isnan(K).any()
    ras = pg.reach_avoid_set(robot, path, n_grid=200, constraints=("torque", "velocity"))
    assert not ras.empty and ras.mask.all()
    scale = float(np.sqrt(K[:, 1]).max())
    assert _close(ras.x_upper, K[:, 1], scale) < 1e-6
    assert _close(ras.x_lower, K[:, 0], scale) < 1e-6
    # the asymmetry matters: the symmetric envelope max(-lower, upper) gives other sets
    loose = pg.reach_avoid_set(
        robot.with_limits(torque_limit=robot.torque_limit), path, n_grid=200, constraints=("torque", "velocity")
    )
    assert np.max(np.abs(loose.x_upper - ras.x_upper)) > 1e-3 * scale**2


def test_asymmetric_interpolation_scheme_matches_toppra(panda):
    robot = _asym_panda(panda)
    assert interpolation_difference(robot, random_spline(robot, 105, n_waypoints=4, spread=0.4)) < 1e-6


@pytest.mark.slow
def test_bound_excluding_zero_matches_toppra_and_holds_in_closed_loop():
    robot = _lifting_planar()
    assert robot.torque_bounds[0][0] > 0 and not robot.torque_symmetric
    path = _planar_path()
    grid = np.linspace(0.0, 1.0, 301)
    plane = pg.phase_plane(robot, path, n_grid=300)
    assert np.all(plane.dynamics.g[:, 0] > robot.torque_bounds[0][0])  # gravity makes it feasible
    K = toppra_instance(robot, path, grid).compute_controllable_sets(0.0, 0.0)
    ras = plane.reach_avoid_set()
    assert not ras.empty and ras.mask.all()
    scale = float(np.sqrt(K[:, 1]).max())
    assert _close(ras.x_upper, K[:, 1], scale) < 1e-6
    assert _close(ras.x_lower, K[:, 0], scale) < 1e-6
    profile = ras.time_optimal(0.0)
    traj = Trajectory.from_profile(profile)
    lower, upper = robot.torque_bounds
    tau = traj.tau[:-1]  # each grid point with its stage's s̈ (the last point has no stage)
    assert np.all(tau >= lower - 1e-9) and np.all(tau <= upper + 1e-9)
    assert np.min(tau[:, 0]) < lower[0] + 1e-6  # the lower bound is active somewhere: the test bites
    res = simulate(plane, TrackingLaw(profile), 0.0, 0.0, dt=5e-4, t_max=3 * profile.duration + 1)
    assert res.outcome in ("reached_end", "stopped") and res.final[0] == pytest.approx(1.0, abs=1e-3)
    assert res.inadmissible == 0
    assert res.torque_ratio(robot, feedforward=True) <= 1 + 1e-9  # feedforward within [lower, upper]
    assert res.torque_ratio(robot) <= 1 + 1e-2  # + the joint PD's correction
    assert np.all(res.tau_ff >= lower - 1e-9 * np.abs(lower)) and np.all(res.tau_ff <= upper * (1 + 1e-9))


def test_margin_shrinks_bounds_toward_their_middle():
    robot = _lifting_planar()
    lo, hi = robot.scaled_torque_bounds(0.1)
    np.testing.assert_allclose(lo, [0.5 + 0.1 * 3.0, -3.15])
    np.testing.assert_allclose(hi, [6.5 - 0.1 * 3.0, 3.15])
    assert robot.scaled_torque_bounds(0.0)[0] is robot.torque_bounds[0]  # margin 0: exactly the bounds
    sym = pg.Robot.planar_2link()
    np.testing.assert_array_equal(sym.scaled_torque_bounds(0.2)[1], 0.8 * sym.torque_limit)
    # the torque ratio is 1 - margin on the shrunk bounds, so safe_margin's update stays consistent
    np.testing.assert_allclose(robot.torque_ratio(np.array([lo, hi])), 0.9)
    ras = pg.reach_avoid_set(robot, _planar_path(), n_grid=200, margin=0.05)
    tr = Trajectory.from_profile(ras.time_optimal(0.0))
    assert np.max(robot.torque_ratio(tr.tau)) <= 0.95 + 1e-6


class _Still:
    """A motion holding q for ``duration`` seconds."""

    def __init__(self, q, duration=0.5):
        self.q, self.duration = np.asarray(q, float), duration

    def state(self, t):
        n = np.size(t)
        return np.tile(self.q, (n, 1)), np.zeros((n, self.q.size)), np.zeros((n, self.q.size))

    def joins(self):
        return []


def test_verifier_rejects_a_violation_a_symmetric_check_would_pass():
    robot = _lifting_planar(lower1=1.0)
    q = np.array([1.2, 0.5])  # gravity torque on joint 1 below 1 N·m, above -6.5
    g = robot.rnea(q[None], np.zeros((1, 2)), np.zeros((1, 2)))[0]
    assert 0 < g[0] < 1.0 and np.all(np.abs(g) <= robot.torque_limit)
    cert = verify(robot, _Still(q))
    assert not cert.passed and "torque" in cert.reason and "outside [1, 6.5]" in cert.reason
    assert cert.checks["torque_limits"]["value"] > 1
    symmetric = robot.with_limits(torque_limit=robot.torque_limit)
    assert verify(symmetric, _Still(q)).passed


def test_gravity_outside_the_bounds_is_reported():
    """The path ends at the stretched horizontal arm moving where M_1 = 0 (as in test_edge_cases): joint 1
    needs 1.47 N·m at any speed there, above its upper bound 0.6; the message gives the bounds."""
    robot = pg.Robot.planar_2link(torque_bounds=([-0.5, -0.2], [0.6, 0.25]))
    ras = pg.reach_avoid_set(robot, pg.LinearPath([-0.4, 1.0], [0.0, 0.0]), n_grid=100)
    assert ras.empty and "gravity" in ras.reason and "bounds [-0.5, 0.6]" in ras.reason and "s = 1" in ras.reason


@pytest.mark.parametrize(
    "bounds,match",
    [
        (([1.0, -1.0], [1.0, 2.0]), "lower < upper"),
        (([2.0, -1.0], [1.0, 2.0]), "lower < upper"),
        (([np.nan, -1.0], [1.0, 2.0]), "must be finite"),
        (([-1.0, -1.0, -1.0], [1.0, 2.0]), "lower must have 2 entries"),
        (([-1.0, -1.0], [[1.0, 2.0], [1.0, 2.0]]), "upper must have 2 entries"),
        (([-1.0, -1.0],), "pair"),
        (("a", "b"), "pair"),
    ],
)
def test_bad_torque_bounds(bounds, match):
    with pytest.raises(RobotError, match=match):
        pg.Robot.planar_2link(torque_bounds=bounds)


# ----------------------------------------------------------------------------- manufacturer limits
def test_panda_has_frankas_figures(panda):
    for key, value in FRANKA.items():
        np.testing.assert_array_equal(getattr(panda, key), value, err_msg=key)
    assert panda.torque_symmetric
    assert "acceleration" in panda.available_constraints
    assert pg.Robot.from_example("panda", acceleration_limit=3.0).acceleration_limit[0] == 3.0  # keywords win


def test_ur5_has_universal_robots_figures(ur5):
    np.testing.assert_array_equal(ur5.torque_limit, [150, 150, 150, 28, 28, 28])
    np.testing.assert_array_equal(ur5.velocity_limit, [np.pi] * 6)
    assert ur5.acceleration_limit is None and ur5.jerk_limit is None


@pytest.mark.slow
@needs_mbm
def test_mbm_urdf_with_the_shipped_franka_file():
    plain = pg.Robot.from_urdf(MBM_URDF)
    assert plain.velocity_limit[0] == 2.3925 and plain.acceleration_limit is None  # the URDF's own
    robot = pg.Robot.from_urdf(MBM_URDF, joint_limits=FRANKA_JOINT_LIMITS)
    for key, value in FRANKA.items():
        np.testing.assert_array_equal(getattr(robot, key), value, err_msg=key)
    same = pg.Robot.from_example("panda", joint_limits=FRANKA_JOINT_LIMITS)
    assert same.identity() == pg.Robot.from_example("panda").identity()


def _yaml(tmp_path, text, name="limits.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.slow
def test_moveit_file_round_trips(tmp_path, ur5):
    names = ur5.joint_names
    vel = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
    acc = [5.0, 4.0, 3.0, 6.0, 7.0, 8.0]
    lines = ["default_velocity_scaling_factor: 0.1", "default_acceleration_scaling_factor: 0.1", "joint_limits:"]
    for j, n in enumerate(names):
        lines += [
            f"  {n}:",
            "    has_velocity_limits: true",
            f"    max_velocity: {vel[j]}",
            "    has_acceleration_limits: true",
            f"    max_acceleration: {acc[j]}",
            "    has_jerk_limits: false",
            "    max_jerk: 0",
        ]
    robot = pg.Robot.from_example("ur5", joint_limits=_yaml(tmp_path, "\n".join(lines)))
    np.testing.assert_array_equal(robot.velocity_limit, vel)  # scaling factors ignored (documented)
    np.testing.assert_array_equal(robot.acceleration_limit, acc)
    assert robot.jerk_limit is None
    np.testing.assert_array_equal(robot.torque_limit, ur5.torque_limit)  # not in the file: kept
    # write the robot's limits back as a MoveIt file and load it: the same limits
    doc = {
        "joint_limits": {
            n: {
                "has_velocity_limits": True,
                "max_velocity": float(robot.velocity_limit[j]),
                "has_acceleration_limits": True,
                "max_acceleration": float(acc[j]),
                "has_jerk_limits": False,
                "has_effort_limits": True,
                "max_effort": float(robot.torque_limit[j]),
            }
            for j, n in enumerate(names)
        }
    }
    import yaml

    again = pg.Robot.from_example("ur5", joint_limits=_yaml(tmp_path, yaml.safe_dump(doc), "back.yaml"))
    assert again.identity() == robot.identity()
    # has_velocity_limits: false -> no velocity limit on that joint
    one = pg.Robot.from_example(
        "ur5",
        joint_limits=_yaml(
            tmp_path,
            f"joint_limits:\n  {names[2]}:\n    has_velocity_limits: false\n    max_velocity: 0\n",
            "none.yaml",
        ),
    )
    assert one.velocity_limit[2] == np.inf and one.velocity_limit[0] == np.pi


@needs_mbm
def test_unmoved_joints_of_the_file_are_ignored(tmp_path):
    text = (
        "joint_limits:\n  panda_finger_joint1: {has_velocity_limits: true, max_velocity: 0.2}\n"
        "  panda_hand_joint: {has_velocity_limits: true, max_velocity: 0.2}\n"
        "  panda_joint1: {has_velocity_limits: true, max_velocity: 1.0}\n"
    )
    robot = pg.Robot.from_urdf(MBM_URDF, joint_limits=_yaml(tmp_path, text))
    assert robot.velocity_limit[0] == 1.0 and robot.velocity_limit[1] == 2.3925


BAD_FILES = [
    (
        "unknown-joint",
        "joint_limits:\n  elbow_joint: {has_velocity_limits: true, max_velocity: 1.0}\n",
        "joint 'elbow_joint' is not a joint of robot 'panda'",
    ),
    (
        "negative",
        "joint_limits:\n  panda_joint2: {has_velocity_limits: true, max_velocity: -1.0}\n",
        "panda_joint2.max_velocity must be positive",
    ),
    (
        "zero",
        "joint_limits:\n  panda_joint2: {has_acceleration_limits: true, max_acceleration: 0}\n",
        "panda_joint2.max_acceleration must be positive",
    ),
    (
        "text",
        "joint_limits:\n  panda_joint2: {has_velocity_limits: true, max_velocity: fast}\n",
        "max_velocity must be a number",
    ),
    ("malformed", "joint_limits:\n  panda_joint1: {has_velocity_limits: true\n  bad: [\n", "malformed YAML"),
    ("no-mapping", "- panda_joint1\n", "top-level 'joint_limits:'"),
    ("missing-max", "joint_limits:\n  panda_joint1: {has_jerk_limits: true}\n", "max_jerk is missing"),
    (
        "typo",
        "joint_limits:\n  panda_joint1: {has_velocity_limits: true, max_velocty: 1.0}\n",
        "unknown key panda_joint1.max_velocty",
    ),
    ("flag", "joint_limits:\n  panda_joint1: {has_velocity_limits: 3, max_velocity: 1.0}\n", "true or false"),
    (
        "position-order",
        "joint_limits:\n  panda_joint1: {has_position_limits: true, min_position: 1, max_position: 0}\n",
        "min_position 1 must be below max_position 0",
    ),
    (
        "position-missing",
        "joint_limits:\n  panda_joint1: {has_position_limits: true, min_position: -1}\n",
        "no max_position",
    ),
    (
        "some-acceleration",
        "joint_limits:\n  panda_joint1: {has_acceleration_limits: true, max_acceleration: 1}\n",
        "given for some joints but not for panda_joint2",
    ),
]


@needs_mbm
@pytest.mark.parametrize("case,text,match", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_joint_limits_files(tmp_path, case, text, match):
    with pytest.raises(RobotError, match=match) as err:
        pg.Robot.from_urdf(MBM_URDF, joint_limits=_yaml(tmp_path, text))
    assert "\n" not in str(err.value)
    if case == "some-acceleration":  # a robot with acceleration limits takes a partial override
        assert pg.Robot.from_example("panda", joint_limits=_yaml(tmp_path, text)).acceleration_limit[0] == 1.0


@needs_mbm
def test_missing_joint_limits_file(tmp_path):
    with pytest.raises(RobotError, match="joint limits file not found"):
        pg.Robot.from_example("panda", joint_limits=str(tmp_path / "missing.yaml"))
    with pytest.raises(RobotError, match="joint_limits must be a file path"):
        pg.Robot.from_urdf(MBM_URDF, joint_limits=3)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "pathgraph", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_bad_joint_limits_file(tmp_path):
    bad = _yaml(tmp_path, "joint_limits:\n  panda_joint2: {has_velocity_limits: true, max_velocity: -1.0}\n")
    for limits in (bad, str(tmp_path / "missing.yaml"), _yaml(tmp_path, "joint_limits: [\n", "m.yaml")):
        r = _cli(
            "build", "--robot", "panda", "--joint-limits", limits, "--primitives", "4", "--out", str(tmp_path / "x.db")
        )
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and r.stderr.startswith("pathgraph: ") and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- libraries
@pytest.mark.slow
@needs_mbm
@pytest.mark.subprocess
def test_library_rebuilds_the_robot_with_its_limits(tmp_path):
    out = str(tmp_path / "mbm.db")
    r = _cli(
        "build",
        "--robot",
        str(MBM_URDF),
        "--joint-limits",
        FRANKA_JOINT_LIMITS,
        "--primitives",
        "6",
        "--n-grid",
        "20",
        "--seed",
        "3",
        "--out",
        out,
    )
    assert r.returncode == 0, r.stderr
    lib = pg.Library.open(out)
    for key, value in FRANKA.items():
        np.testing.assert_array_equal(getattr(lib.robot, key), value, err_msg=key)
    assert lib.robot.identity() == pg.Robot.from_urdf(MBM_URDF, joint_limits=FRANKA_JOINT_LIMITS).identity()
    info = _cli("info", out)
    assert info.returncode == 0, info.stderr
    assert "panda_joint2: torque [-87, 87], velocity 2.175, acceleration 7.5, jerk 3750" in info.stdout
    data = json.loads(_cli("info", out, "--json").stdout)
    assert data["limits"]["jerk"] == FRANKA["jerk_limit"]


@pytest.mark.slow
@needs_mbm
def test_one_robot_lookup_for_the_cli_and_library_open(tmp_path, panda):
    from pathgraph.faces.cli import _load_robot
    from pathgraph.faces.facade import library_robot
    from pathgraph.geometry.robot import is_urdf_path, robot_by_name

    assert [is_urdf_path(n) for n in ("panda", "ur5", "arm.urdf", "models/arm", tmp_path / "arm")] == [
        False,
        False,
        True,
        True,
        True,
    ]
    urdf = pg.Robot.from_urdf(MBM_URDF, package_dirs=[str(MBM_URDF.parent)])
    for name, robot in (("panda", panda), (str(MBM_URDF), urdf)):
        assert robot_by_name(name).identity() == robot.identity()
        found, stored = _load_robot(name, None)  # the CLI's --robot
        assert found.identity() == robot.identity() and is_urdf_path(stored) == (name != "panda")
        params = {"robot": stored, "robot_identity": robot.identity(), **robot.limit_params()}
        assert library_robot(params).identity() == robot.identity()  # Library.open's rebuild
    with pytest.raises(RobotError, match=r"unknown robot 'pandas'.*URDF.*the closest names: panda, ") as info:
        _load_robot("pandas", None)  # one line, three names (difflib), not every example-robot-data robot
    assert str(info.value).count("\n") == 0 and len(str(info.value)) < 250
    with pytest.raises(RobotError, match="--srdf"):
        _load_robot("panda", "panda.srdf")


@pytest.mark.slow
@pytest.mark.subprocess
def test_library_with_torque_bounds(tmp_path, panda):
    robot = _asym_panda(panda)
    out = str(tmp_path / "asym.db")
    build_library(robot, out, BuildOptions(primitives=6, seed=1, n_grid=20), robot_name="panda")
    lib = pg.Library.open(out)
    assert lib.robot.identity() == robot.identity() != panda.identity()
    np.testing.assert_array_equal(lib.robot.torque_bounds[0], PANDA_LOWER)
    np.testing.assert_array_equal(lib.robot.torque_bounds[1], PANDA_UPPER)
    assert lib.robot.acceleration_limit is None and lib.robot.jerk_limit is None
    info = _cli("info", out)
    assert "panda_joint2: torque [-80, 50], velocity 2.175, acceleration none, jerk none" in info.stdout
    # the planner's gravity check at the start reads the bounds: joint 4 holds 22 N·m at START, inside the
    # symmetric envelope ±30 but below a lower bound of 25
    from planners.planner import Planner

    start = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    lifting = robot.with_limits(torque_bounds=(PANDA_LOWER[:3] + [25.0] + PANDA_LOWER[4:], PANDA_UPPER))
    plan = Planner(lib.data, lifting).plan(start, [0.1] + start[1:])  # no plan, saying why
    assert not plan.ok and re.search(r"panda_joint4 needs g = 22.02 N·m, bounds \[25, 30\]", plan.reason)


@pytest.mark.slow
@pytest.mark.subprocess
def test_old_format_library_still_opens(tmp_path, panda):
    """A library stored before the limits were (torque_limit and velocity_limit only), built with the
    example Panda as it was then (no acceleration or jerk limit), rebuilds exactly that robot."""
    old = panda.with_limits(acceleration_limit=None, jerk_limit=None)
    out = str(tmp_path / "old.db")
    build_library(old, out, BuildOptions(primitives=6, seed=1, n_grid=20), robot_name="panda")
    with sqlite3.connect(out) as c:
        params = json.loads(c.execute("SELECT value FROM meta WHERE key = 'params'").fetchone()[0])
        for key in (
            "torque_bounds",
            "acceleration_limit",
            "jerk_limit",
            "position_lower",
            "position_upper",
            "energy_limit",
            "ee_speed_limit",
            "ee_frame",
        ):
            params.pop(key)
        c.execute("UPDATE meta SET value = ? WHERE key = 'params'", (json.dumps(params),))
    lib = pg.Library.open(out)
    assert lib.robot.identity() == old.identity()
    assert lib.robot.acceleration_limit is None and lib.robot.jerk_limit is None
    info = _cli("info", out)
    assert info.returncode == 0 and "acceleration none, jerk none" in info.stdout


@pytest.mark.parametrize("name", ["workcell-robot-only-panda-3000.db"])
def test_cached_benchmark_library_still_opens(tmp_path, name):
    """A real library built before this change (read from a copy: benchmarks/.cache is never written)."""
    import shutil
    from pathlib import Path

    for cache in (
        Path(__file__).resolve().parent.parent / "benchmarks" / ".cache",
        Path("/work/main/benchmarks/.cache"),
    ):
        if (cache / name).is_file():
            break
    else:
        pytest.skip("no cached benchmark library here")
    copy = tmp_path / name
    shutil.copyfile(cache / name, copy)
    lib = pg.Library.open(str(copy))
    assert lib.robot.identity() == lib.params["robot_identity"]
    assert lib.robot.acceleration_limit is None
