"""Inverse kinematics: poses of random configurations are recovered, limits and collisions respected."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from pathgraph.errors import InfeasibleError, InputError, RobotError
from pathgraph.geometry.ik import Pose, _wrap_towards, frame_pose, pose_error, solve_ik, solve_ik_all
from pathgraph.geometry.scene import Obstacle, Scene, quaternion_matrix

Q_READY = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])  # the SRDF's "default" state
TOL_P, TOL_R = 1e-4, 1e-3


def fk(robot: pg.Robot, q, frame: str | None = None) -> pin.SE3:
    """Placement of ``frame`` at q, computed here independently of pathgraph.geometry.ik."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, float))
    fid = robot.model.getFrameId(frame or robot.ee_frame)
    return data.oMf[fid].copy()


def assert_reaches(robot: pg.Robot, q, pose: Pose, tol_p=TOL_P, tol_r=TOL_R):
    assert q.shape == (robot.dof,)
    assert np.all(q >= robot.position_lower) and np.all(q <= robot.position_upper)
    M = fk(robot, q, pose.frame)
    target = pose.to_se3()
    assert np.linalg.norm(M.translation - target.translation) <= tol_p
    angle = np.linalg.norm(pin.log3(M.rotation.T @ target.rotation))
    assert angle <= tol_r


@pytest.fixture(scope="module")
def targets(panda):
    """Random in-limit Panda configurations (collision-free) and their end-effector poses."""
    checker = pg.make_checker(panda)
    rng = np.random.default_rng(20240617)
    Q = rng.uniform(panda.position_lower, panda.position_upper, size=(60, panda.dof))
    Q = Q[checker.valid_many(Q)][:30]
    return Q, [frame_pose(panda, q) for q in Q]


@pytest.fixture(scope="module")
def self_checker(panda):
    return pg.make_checker(panda)


# --------------------------------------------------------------------------- the compiled SE(3) log
def test_compiled_log6_and_jlog6_are_pinocchios():
    """The kernel's log6 and Jlog6 against pinocchio's, for generic, tiny (Taylor branch) and near-pi rotations;
    and its Jacobian against a finite difference of its own log (so a sign slip shows even where both agree)."""
    from pathgraph.geometry.ik import _jlog6, _log6

    rng = np.random.default_rng(11)
    for k in range(600):
        kind = k % 3
        if kind == 0:
            M = pin.exp6(pin.Motion(rng.normal(size=6)))
        elif kind == 1:
            M = pin.exp6(pin.Motion(rng.normal(size=6) * 10 ** rng.uniform(-8, -3)))
        else:
            axis = rng.normal(size=3)
            M = pin.SE3(
                pin.exp3(axis / np.linalg.norm(axis) * (math.pi - 10 ** rng.uniform(-9, -2))), rng.normal(size=3)
            )
        e, J = np.empty(6), np.empty((6, 6))
        _log6(M.rotation, M.translation, e)
        _jlog6(M.rotation, M.translation, J)
        assert np.allclose(e, pin.log6(M).vector, atol=1e-9), (kind, e, pin.log6(M).vector)
        assert np.allclose(J, pin.Jlog6(M), atol=1e-6), kind
        if kind == 0:  # d log6(M exp(d)) / dd = Jlog6(M)
            h, fd = 1e-6, np.empty((6, 6))
            for i in range(6):
                d = np.zeros(6)
                d[i] = h
                Mp, Mm = M * pin.exp6(pin.Motion(d)), M * pin.exp6(pin.Motion(-d))
                ep, em = np.empty(6), np.empty(6)
                _log6(Mp.rotation, Mp.translation, ep)
                _log6(Mm.rotation, Mm.translation, em)
                fd[:, i] = (ep - em) / (2 * h)
            assert np.allclose(fd, J, atol=1e-5)


# --------------------------------------------------------------------------- poses
def test_pose_round_trips_and_normalises():
    p = Pose.from_dict({"frame": "ee", "position": [0.1, 0.2, 0.3], "quaternion": [0, 0, 2, 0]})
    assert p.frame == "ee"
    np.testing.assert_allclose(p.quaternion, [0, 0, 1, 0])
    assert not p.position.flags.writeable and not p.quaternion.flags.writeable
    assert Pose.from_dict(p.to_dict()) == p
    # "orientation" is an alias; q and -q are one orientation; no frame means the robot's ee_frame
    q = Pose.from_dict({"position": (0.1, 0.2, 0.3), "orientation": np.array([0, 0, -1.0, 0])})
    assert q.frame is None and q.with_frame("ee") == p and hash(q.with_frame("ee")) == hash(p)
    assert Pose.from_dict({"position": [0, 0, 0], "quaternion": [0, 0, 0, 1]}, frame="x").frame == "x"
    # to_se3 agrees with scene.quaternion_matrix and with pinocchio's own quaternion convention
    quat = np.array([0.1, -0.3, 0.5, 0.8])
    pose = Pose("ee", [1.0, 2.0, 3.0], quat)
    M = pose.to_se3()
    np.testing.assert_allclose(M.rotation, quaternion_matrix(quat / np.linalg.norm(quat)), atol=1e-12)
    np.testing.assert_allclose(
        M.rotation, pin.Quaternion(*(quat[[3, 0, 1, 2]] / np.linalg.norm(quat))).toRotationMatrix(), atol=1e-12
    )
    np.testing.assert_allclose(M.translation, [1, 2, 3])
    back = Pose.from_se3(M, "ee")
    assert np.allclose(back.position, pose.position) and abs(abs(back.quaternion @ pose.quaternion) - 1) < 1e-12


@pytest.mark.parametrize(
    "data, message",
    [
        ({"position": [0, float("nan"), 0], "quaternion": [0, 0, 0, 1]}, "pose position[1] must be finite"),
        ({"position": [0, 0, float("inf")], "quaternion": [0, 0, 0, 1]}, "pose position[2] must be finite"),
        ({"position": [0, 0], "quaternion": [0, 0, 0, 1]}, "pose position must have 3 entries [x, y, z], got 2"),
        ({"position": [0, 0, 0, 0], "quaternion": [0, 0, 0, 1]}, "pose position must have 3 entries"),
        ({"position": [0, 0, 0], "quaternion": [0, 0, 1]}, "pose quaternion must have 4 entries [x, y, z, w], got 3"),
        ({"position": [0, 0, 0], "quaternion": [0, 0, 0, 0]}, "pose quaternion must be non-zero"),
        ({"position": [0, 0, 0], "quaternion": [0, 0, 0, float("nan")]}, "pose quaternion[3] must be finite"),
        ({"position": "zero", "quaternion": [0, 0, 0, 1]}, "pose position must be a list of 3 numbers"),
        ({"position": ["left", 0, 0], "quaternion": [0, 0, 0, 1]}, "pose position[0] must be a number, got 'left'"),
        ({"position": [0, 0, 0], "quaternion": "identity"}, "pose quaternion must be a list of 4 numbers"),
        ({"position": [0, None, 0], "quaternion": [0, 0, 0, 1]}, "pose position[1] must be a number, got None"),
        ({"position": [0, True, 0], "quaternion": [0, 0, 0, 1]}, "pose position[1] must be a number, got True"),
        ({"position": 3.0, "quaternion": [0, 0, 0, 1]}, "pose position must be a list of 3 numbers"),
        ({"quaternion": [0, 0, 0, 1]}, "pose needs a 'position'"),
        ({"position": [0, 0, 0]}, "pose needs a 'quaternion'"),
        ({"position": [0, 0, 0], "quaternion": [0, 0, 0, 1], "orientation": [0, 0, 0, 1]}, "gives both"),
        ({"position": [0, 0, 0], "quaternion": [0, 0, 0, 1], "rotation": 1}, "unknown key(s) 'rotation'"),
        ({"frame": 3, "position": [0, 0, 0], "quaternion": [0, 0, 0, 1]}, "pose frame must be a frame name"),
        ([0, 0, 0], "pose must be a mapping"),
        ("up", "pose must be a mapping"),
    ],
)
def test_malformed_poses_are_input_errors(data, message):
    with pytest.raises(InputError) as info:
        Pose.from_dict(data)
    assert message in str(info.value)
    assert not isinstance(info.value, RobotError)


def test_numeric_strings_are_numbers():
    p = Pose.from_dict({"position": ["0.1", "2e-1", 0.3], "quaternion": [0, 0, 0, "1"]})
    np.testing.assert_allclose(p.position, [0.1, 0.2, 0.3])


# --------------------------------------------------------------------------- solving
def test_random_poses_are_recovered_from_the_default_seeds(panda, targets):
    Q, poses = targets
    for k, pose in enumerate(poses):
        q = solve_ik(panda, pose, rng_seed=k)
        assert_reaches(panda, q, pose)


def test_nearby_seed_gives_the_nearby_solution(panda, targets):
    Q, poses = targets
    rng = np.random.default_rng(3)
    for q_true, pose in zip(Q, poses):
        seed = np.clip(q_true + 0.05 * rng.standard_normal(panda.dof), panda.position_lower, panda.position_upper)
        q = solve_ik(panda, pose, seeds=seed)
        assert_reaches(panda, q, pose)
        # the solution found from the seed, not a far-away branch (7 dof: a continuum of solutions)
        assert np.linalg.norm(q - q_true) < 0.3
    # a random seed (with the random fallback seeds), and a seed outside the limits (clamped into them)
    for k, pose in enumerate(poses[:10]):
        assert_reaches(
            panda, solve_ik(panda, pose, seeds=rng.uniform(panda.position_lower, panda.position_upper)), pose
        )
    outside = Q[0] + np.where(np.arange(panda.dof) % 2, 0.5, -0.5) * 10
    assert_reaches(panda, solve_ik(panda, poses[0], seeds=outside), poses[0])


def test_dict_pose_other_frame_and_tighter_tolerances(panda, targets):
    Q, _ = targets
    M = fk(panda, Q[0], "panda_link6")
    xyzquat = pin.SE3ToXYZQUAT(M)
    pose = {"frame": "panda_link6", "position": list(xyzquat[:3]), "orientation": list(xyzquat[3:])}
    q = solve_ik(panda, pose, seeds=Q_READY, tol_position=1e-8, tol_rotation=1e-8)
    assert_reaches(panda, q, Pose.from_dict(pose), 1e-8, 1e-8)
    p_err, r_err = pose_error(panda, q, pose)
    assert p_err <= 1e-8 and r_err <= 1e-8


def test_solutions_respect_the_joint_limits_near_a_limit(panda):
    # a target whose configuration has joints on their limits: the solver clamps, never leaves them
    q_true = np.array(Q_READY)
    q_true[3] = panda.position_upper[3]
    q_true[5] = panda.position_lower[5] + 1e-3
    pose = frame_pose(panda, q_true)
    for k in range(3):
        q = solve_ik(panda, pose, rng_seed=k)
        assert_reaches(panda, q, pose)


def test_the_closest_valid_solution_to_the_first_seed_is_chosen(panda, targets):
    Q, poses = targets
    pose = poses[1]
    sols = solve_ik_all(panda, pose, seeds=Q_READY, n_seeds=24)
    assert len(sols) >= 2
    d = np.linalg.norm(sols - Q_READY, axis=1)
    assert np.all(np.diff(d) >= 0)  # closest first
    for q in sols:
        assert_reaches(panda, q, pose)
    assert all(np.max(np.abs(a - b)) >= 1e-2 for i, a in enumerate(sols) for b in sols[:i])  # distinct

    # a checker that rejects the first choice: the next valid solution, still closest to the first seed
    first = solve_ik(panda, pose, seeds=Q_READY, n_seeds=24)
    seen = []

    class RejectFirst:
        dof = panda.dof

        def is_valid(self, q):
            seen.append(np.array(q))
            return bool(np.max(np.abs(q - first)) > 1e-2)

    q = solve_ik(panda, pose, seeds=Q_READY, n_seeds=24, checker=RejectFirst())
    assert_reaches(panda, q, pose)
    assert np.max(np.abs(q - first)) > 1e-2
    valid = solve_ik_all(panda, pose, seeds=Q_READY, n_seeds=24, checker=RejectFirst())
    np.testing.assert_allclose(q, valid[0])

    class RejectAll:
        def is_valid(self, q):
            return False

    with pytest.raises(InfeasibleError, match=r"no collision-free IK solution from 24 seeds .*in collision"):
        solve_ik(panda, pose, seeds=Q_READY, n_seeds=24, checker=RejectAll())
    assert len(solve_ik_all(panda, pose, seeds=Q_READY, n_seeds=24, checker=RejectAll())) == 0


def test_collision_free_solutions_with_a_checker(panda, targets, self_checker):
    Q, poses = targets
    for k, pose in enumerate(poses[:10]):
        q = solve_ik(panda, pose, checker=self_checker, rng_seed=k)
        assert_reaches(panda, q, pose)
        assert self_checker.is_valid(q)
    # an obstacle on the elbow of the solution found without it: another, collision-free, solution
    pose = frame_pose(panda, Q_READY + np.array([0.3, 0.2, -0.2, 0.3, 0.1, -0.2, 0.1]))
    free = solve_ik(panda, pose, seeds=Q_READY)
    elbow = panda.frame_position(free, "panda_link4")[0]
    checker = pg.make_checker(panda, Scene([Obstacle("ball", "sphere", (0.06,), tuple(elbow))]))
    assert not checker.is_valid(free)
    q = solve_ik(panda, pose, seeds=Q_READY, checker=checker)
    assert checker.is_valid(q)
    assert_reaches(panda, q, pose)
    # every solution in collision (the target inside a box): InfeasibleError saying so
    box = Scene([Obstacle("block", "box", (0.2, 0.2, 0.2), tuple(pose.position))])
    with pytest.raises(InfeasibleError, match="in collision"):
        solve_ik(panda, pose, seeds=Q_READY, checker=pg.make_checker(panda, box), n_seeds=4)


def test_seeds_are_deterministic_and_calls_thread_safe(panda, targets):
    Q, poses = targets
    serial = [solve_ik(panda, p, rng_seed=7) for p in poses[:8]]
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(lambda p: solve_ik(panda, p, rng_seed=7), poses[:8]))
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------- planar arm
def test_planar_2link_reachability():
    arm = pg.Robot.planar_2link()
    rng = np.random.default_rng(1)
    for q_true in rng.uniform(-np.pi, np.pi, size=(10, 2)):
        pose = frame_pose(arm, q_true)
        q = solve_ik(arm, pose, rng_seed=1)
        assert_reaches(arm, q, pose)
        # elbow frame: its orientation fixes q1 + q2, its position q1 only
        elbow = frame_pose(arm, q_true, "elbow")
        q = solve_ik(arm, elbow)
        assert_reaches(arm, q, elbow)
    # a planar pose with the right orientation (angle q1 + q2 about z) at 0.3 m is reachable
    c1, c2 = 0.3, 1.1
    pos = [0.2 * math.cos(c1) + 0.2 * math.cos(c1 + c2), 0.2 * math.sin(c1) + 0.2 * math.sin(c1 + c2), 0.0]
    quat = [0.0, 0.0, math.sin((c1 + c2) / 2), math.cos((c1 + c2) / 2)]
    q = solve_ik(arm, {"position": pos, "quaternion": quat})
    np.testing.assert_allclose(q, [c1, c2], atol=1e-3)
    # beyond the 0.4 m reach: infeasible, and the message says how close it got
    with pytest.raises(InfeasibleError) as info:
        solve_ik(arm, {"position": [0.45, 0.0, 0.0], "quaternion": [0, 0, 0, 1]})
    msg = str(info.value)
    assert "end-effector pose of 'ee'" in msg and "unreachable" in msg
    assert "no collision-free IK solution from 16 seeds" in msg
    assert "(closest: position error 0.05 m" in msg
    assert info.value.position_error == pytest.approx(0.05, abs=1e-4)
    # out of the plane: unreachable too
    with pytest.raises(InfeasibleError, match="from 3 seeds"):
        solve_ik(arm, {"position": [0.2, 0.0, 0.1], "quaternion": [0, 0, 0, 1]}, n_seeds=3)


def test_wrapping_joints_are_moved_towards_the_first_seed():
    lo, hi = np.full(2, -2 * np.pi), np.full(2, 2 * np.pi)
    Q = np.array([[3.0, -3.0], [6.0, 0.1]])
    out = _wrap_towards(Q, np.array([-2.9, 3.0]), lo, hi, np.array([True, False]))
    np.testing.assert_allclose(out, [[3.0 - 2 * np.pi, -3.0], [6.0 - 2 * np.pi, 0.1]])


def test_ur5_wide_limits(ur5):
    rng = np.random.default_rng(2)
    for k in range(5):
        q_true = rng.uniform(-np.pi, np.pi, size=ur5.dof)
        pose = frame_pose(ur5, q_true)
        seed = q_true + 0.05 * rng.standard_normal(ur5.dof)
        seed[0] += 2 * np.pi if seed[0] < 0 else -2 * np.pi  # the same angle, one turn away
        q = solve_ik(ur5, pose, seeds=seed, rng_seed=k)
        assert_reaches(ur5, q, pose)
        assert abs(q[0] - seed[0]) < 0.5  # stays on the seed's turn


# --------------------------------------------------------------------------- errors
def test_unknown_frame_is_a_robot_error(panda):
    with pytest.raises(RobotError, match=r"robot 'panda' has no frame 'x'"):
        solve_ik(panda, Pose("x", [0.3, 0, 0.5], [0, 0, 0, 1]))
    with pytest.raises(RobotError, match=r"robot 'panda' has no frame 'nope'"):
        solve_ik(panda, {"frame": "nope", "position": [0.3, 0, 0.5], "quaternion": [0, 0, 0, 1]})
    with pytest.raises(RobotError, match="has no frame"):
        frame_pose(panda, Q_READY, "x")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(seeds=[0.0, 1.0]), "seeds must be a configuration (7 numbers) or an array (k, 7), got shape (1, 2)"),
        (dict(seeds=[[np.nan] * 7]), "seeds must be finite"),
        (dict(seeds="home"), "seeds must be a configuration"),
        (dict(n_seeds=0), "n_seeds must be a positive integer"),
        (dict(max_iter=2.5), "max_iter must be a positive integer"),
        (dict(tol_position=-1.0), "tol_position must be positive"),
        (dict(tol_rotation=float("nan")), "tol_rotation must be finite"),
        (dict(checker=object()), "checker must have an is_valid(q) method"),
        (dict(rng_seed="x"), "rng_seed must be an integer"),
    ],
)
def test_bad_arguments_are_input_errors(panda, kwargs, message):
    pose = frame_pose(panda, Q_READY)
    with pytest.raises(InputError) as info:
        solve_ik(panda, pose, **kwargs)
    assert message in str(info.value)


def test_bad_pose_and_robot_arguments(panda):
    with pytest.raises(InputError, match="pose must be a pathgraph.geometry.ik.Pose or a mapping"):
        solve_ik(panda, [0.3, 0.0, 0.5])
    with pytest.raises(InputError, match="pose quaternion must be non-zero"):
        solve_ik(panda, {"position": [0.3, 0.0, 0.5], "quaternion": [0, 0, 0, 0]})
    with pytest.raises(InputError, match="robot must be a pathgraph.Robot"):
        solve_ik("panda", frame_pose(panda, Q_READY))
