"""MoveIt in (issue 24, items 2 and 6): MotionBenchMaker's request files through ``MotionRequest``,
``Library.plan_request`` and ``pathgraph plan --request``; pose goals on the command line; the SRDF's named
states in Python, on the command line and over HTTP; ``pathgraph info``'s end-effector frame; and the small
items (unknown robot names, degrees, ``--primitives``' default, an unreachable pose as no plan).

Real files (the dataset's URDF, SRDF, requests and scenes), real pinocchio: the checks compute what a plan must
satisfy with pinocchio directly or from the YAML files as PyYAML reads them.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.faces import cli
from pathgraph.geometry.problem import mbm_robot, read_request
from pathgraph.geometry.request import MotionRequest, held_joints
from pathgraph.geometry.srdf import named_states, planning_groups, root_frames
from pathgraph.geometry.tasks import load_tasks

from conftest import MBM, needs_mbm, shared_path  # noqa: E402  (shared/ beside the checkout)

pytestmark = needs_mbm

ROOT = Path(__file__).resolve().parent.parent
DATA = shared_path("data", "motionbenchmaker")
URDF = DATA / "robots" / "panda" / "panda.urdf"
SRDF = DATA / "robots" / "panda" / "panda.srdf"
BOX = MBM / "box_panda"
REQUEST, SCENE = BOX / "request0001.yaml", BOX / "scene0001.yaml"
ARM = [f"panda_joint{k}" for k in range(1, 8)]


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def robot() -> pg.Robot:
    return mbm_robot(DATA)


@pytest.fixture(scope="module")
def library(robot, tmp_path_factory) -> str:
    """A small library of the dataset's Panda (its URDF and SRDF stored: named states, planning groups)."""
    out = str(tmp_path_factory.mktemp("moveit") / "mbm.db")
    build_library(robot, out, BuildOptions(primitives=40, seed=3, n_grid=20), robot_name=str(URDF))
    return out


@pytest.fixture(scope="module")
def lib(library) -> pg.Library:
    return pg.Library.open(library)


@pytest.fixture(scope="module")
def example(panda, tmp_path_factory) -> str:
    """A small library of example-robot-data's Panda (fingers held closed, SRDF group "arm", limits with
    accelerations)."""
    out = str(tmp_path_factory.mktemp("moveit-example") / "panda.db")
    build_library(panda, out, BuildOptions(primitives=40, seed=3, n_grid=20), robot_name="panda")
    return out


def _yaml(path) -> dict:
    return yaml.safe_load(Path(path).read_text())


def _request(tmp_path, name="request.yaml", **changes) -> Path:
    """request0001 with top-level fields replaced (None: removed)."""
    data = _yaml(REQUEST)
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    f = tmp_path / name
    f.write_text(yaml.safe_dump(data))
    return f


def _fk(robot: pg.Robot, q, frame: str) -> pin.SE3:
    """The placement of ``frame`` at ``q``, by pinocchio directly."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, float))
    return data.oMf[robot.model.getFrameId(frame)]


def _pose_goal(placement: pin.SE3, link: str, offset=(0.0, 0.0, 0.0), radius=5e-4, frame="panda_link0") -> list:
    """goal_constraints putting the point ``offset`` (in ``link``'s frame) of ``link`` at ``placement``'s
    origin + R offset, with ``placement``'s rotation, as MoveIt writes them (ROS message mappings)."""
    R = placement.rotation
    centre = placement.translation + R @ np.asarray(offset)
    x, y, z, w = pin.Quaternion(R).coeffs()
    header = {"frame_id": frame}
    return [
        {
            "position_constraints": [
                {
                    "header": header,
                    "link_name": link,
                    "target_point_offset": dict(zip("xyz", map(float, offset))),
                    "constraint_region": {
                        "primitives": [{"type": 2, "dimensions": [radius]}],
                        "primitive_poses": [
                            {"position": dict(zip("xyz", map(float, centre))), "orientation": {"w": 1.0}}
                        ],
                    },
                    "weight": 1.0,
                }
            ],
            "orientation_constraints": [
                {
                    "header": header,
                    "link_name": link,
                    "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)},
                    "absolute_x_axis_tolerance": 0.01,
                    "absolute_y_axis_tolerance": 0.01,
                    "absolute_z_axis_tolerance": 0.01,
                    "weight": 1.0,
                }
            ],
        }
    ]


def _main(capsys, *argv) -> tuple[int, str, str]:
    capsys.readouterr()
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------- reading a request
def test_a_motionbenchmaker_request_as_read(robot):
    data = _yaml(REQUEST)
    req = MotionRequest.from_moveit(REQUEST)
    js = data["start_state"]["joint_state"]
    assert req.start == dict(zip(js["name"], js["position"]))  # fingers included: the robot decides
    np.testing.assert_array_equal(req.start_for(robot), js["position"][:7])
    goal = {c["joint_name"]: c["position"] for c in data["goal_constraints"][0]["joint_constraints"]}
    np.testing.assert_array_equal(req.goal_for(robot), [goal[n] for n in ARM])
    assert req.group == data["group_name"] == "panda_arm" and "panda_arm" in planning_groups(robot)
    assert req.budget == data["allowed_planning_time"] == 60
    assert data["max_velocity_scaling_factor"] == data["max_acceleration_scaling_factor"] == 0
    assert req.velocity_scaling == req.acceleration_scaling == 1.0  # 0 means 1, as in MoveIt
    assert req.scaled(robot) is robot
    assert req.ignored == ("planner_id BKPIECEGood", "num_planning_attempts 2", "workspace_parameters")
    assert req.warnings(robot) == []  # the dataset's URDF holds the fingers where the requests put them
    # the other readers follow the same rule: build --tasks and read_request
    (task,) = load_tasks(REQUEST, robot)
    np.testing.assert_array_equal(task.start, req.start_for(robot))
    np.testing.assert_array_equal(read_request(REQUEST, ARM)[1], task.goal)


def test_scaling_and_budget_are_read(tmp_path, robot, panda):
    f = _request(
        tmp_path, max_velocity_scaling_factor=0.5, max_acceleration_scaling_factor=0.25, allowed_planning_time=0
    )
    req = MotionRequest.from_moveit(f)
    assert (req.velocity_scaling, req.acceleration_scaling, req.budget) == (0.5, 0.25, None)
    slow = req.scaled(panda)
    np.testing.assert_allclose(slow.velocity_limit, 0.5 * panda.velocity_limit)
    np.testing.assert_allclose(slow.acceleration_limit, 0.25 * panda.acceleration_limit)
    np.testing.assert_array_equal(slow.jerk_limit, panda.jerk_limit)  # MoveIt scales no jerk
    with pytest.raises(pg.InputError, match="has no acceleration limits to scale"):
        req.scaled(robot)  # the dataset's URDF gives none


REFUSED = [  # (id, changes to request0001, message fragment)
    (
        "path-constraints",
        {"path_constraints": {"joint_constraints": [{"joint_name": "panda_joint1"}]}},
        "path_constraints",
    ),
    ("trajectory-constraints", {"trajectory_constraints": {"constraints": [{"name": "x"}]}}, "trajectory"),
    ("cartesian-speed", {"max_cartesian_speed": 0.2}, "Cartesian speed"),
    ("unknown-key", {"goals": []}, "unknown key(s) ['goals']"),
    ("several-goal-sets", "goals*2", "holds 2 goal sets"),
    ("visibility", "visibility", "visibility_constraints"),
    ("mixed", "mixed", "mixes joint and pose constraints"),
    ("velocity-scaling-2", {"max_velocity_scaling_factor": 2.0}, "max_velocity_scaling_factor must be in [0, 1]"),
    ("budget-over-the-bound", {"allowed_planning_time": 1000}, "MAX_TIMEOUT"),
    ("virtual-joint-moved", "virtual", "the virtual joint is not the identity"),
    ("two-virtual-joints", "virtual*2", "has 2 transforms"),
    ("attached-object", "attached", "attached objects"),
    ("region-wider-than-a-point", "wide", "is wider than a point"),
]


def _refused_file(tmp_path, robot, changes) -> Path:
    data = _yaml(REQUEST)
    goal = data["goal_constraints"][0]
    mdof = data["start_state"]["multi_dof_joint_state"]
    if changes == "goals*2":
        data["goal_constraints"] = [goal, goal]
    elif changes == "visibility":
        goal["visibility_constraints"] = [{"target_radius": 0.1}]
    elif changes == "mixed":
        goal.update(_pose_goal(_fk(robot, np.zeros(7), "panda_hand"), "panda_hand")[0])
    elif changes == "virtual":
        mdof["transforms"] = [{"translation": [0.1, 0, 0], "rotation": [0, 0, 0, 1]}]
    elif changes == "virtual*2":
        mdof["transforms"] = mdof["transforms"] * 2
    elif changes == "attached":
        data["start_state"]["attached_collision_objects"] = [{"link_name": "panda_hand"}]
    elif changes == "wide":
        data["goal_constraints"] = _pose_goal(_fk(robot, np.zeros(7), "panda_hand"), "panda_hand", radius=0.05)
    else:
        data.update(changes)
    f = tmp_path / "refused.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


@pytest.mark.parametrize("case", REFUSED, ids=[c[0] for c in REFUSED])
def test_refusals_are_one_line_and_exit_2(case, tmp_path, robot, library, capsys, monkeypatch):
    """Each refusal: an InputError naming the file from the reader (and build --tasks and read_request, the same
    rule), and on the command line one line, exit 2, before the library is opened."""
    _, changes, fragment = case
    f = _refused_file(tmp_path, robot, changes)
    for read in (MotionRequest.from_moveit, lambda p: load_tasks(p, robot), lambda p: read_request(p, ARM)):
        with pytest.raises(pg.InputError) as info:
            read(f)
        assert fragment in str(info.value) and str(f) in str(info.value) and "\n" not in str(info.value)
    from pathgraph.faces import facade

    def never(*args, **kwargs):
        raise AssertionError("the library was loaded")

    monkeypatch.setattr(facade.Library, "open", never)
    code, out, err = _main(capsys, "plan", "--library", library, "--request", str(f), "--scene", str(SCENE))
    assert code == cli.EXIT_INPUT and out == "" and err.count("\n") == 1 and fragment in err, err


@pytest.mark.slow
def test_frames_and_groups_need_the_robot(tmp_path, robot, lib, example, capsys):
    """What only the robot can say: poses in a frame other than its root, a group_name of another robot."""
    placement = _fk(robot, np.zeros(7), "panda_hand")
    f = _request(tmp_path, goal_constraints=_pose_goal(placement, "panda_hand", frame="panda_link3"))
    assert root_frames(robot) == ("panda_link0", "world")  # the URDF's root, the SRDF virtual joint's parent
    with pytest.raises(pg.InputError, match=r"given in frame 'panda_link3'; .*root frame \(panda_link0, world\)"):
        lib.plan_request(f, SCENE)
    for frame in ("world", ""):  # the planning frame: accepted
        g = _request(
            tmp_path, f"{frame or 'empty'}.yaml", goal_constraints=_pose_goal(placement, "panda_hand", frame=frame)
        )
        assert MotionRequest.from_moveit(g).goal_for(robot).frame == "panda_hand"
    h = _request(tmp_path, "nose.yaml", goal_constraints=_pose_goal(placement, "nose"))
    with pytest.raises(pg.InputError, match="link_name 'nose' is not a frame"):
        MotionRequest.from_moveit(h).goal_for(robot)
    # example-robot-data's Panda calls its group "arm": the dataset's requests are refused, saying so
    code, out, err = _main(capsys, "plan", "--library", example, "--request", str(REQUEST), "--scene", str(SCENE))
    assert code == cli.EXIT_INPUT and err.count("\n") == 1, err
    assert "group_name 'panda_arm' is not a planning group of robot 'panda'" in err and "group 'arm'" in err


def test_joints_the_robot_holds_at_other_values_are_warned_about(tmp_path, panda):
    """The example Panda holds its fingers at 0 (closed); the requests open them to 0.065: a warning per
    finger, and the value the robot is planned at read back from the model's placement of the finger."""
    held = held_joints(panda)
    assert held == pytest.approx({"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}, abs=1e-12)
    # a Panda whose fingers are held at 0.03: the value is recovered from the geometry, not assumed
    full = pin.buildModelFromUrdf(panda.collision_sources.urdf)
    q0 = pin.neutral(full)
    for n in ("panda_finger_joint1", "panda_finger_joint2"):
        q0[full.joints[full.getJointId(n)].idx_q] = 0.03
    held_open = pin.buildReducedModel(full, [full.getJointId(n) for n in held], q0)
    open_panda = pg.Robot(held_open, name="panda", collision_sources=panda.collision_sources)
    assert held_joints(open_panda) == pytest.approx({n: 0.03 for n in held}, abs=1e-9)
    f = _request(tmp_path, group_name="arm")
    lines = MotionRequest.from_moveit(f).warnings(panda)
    assert len(lines) == 2 and all("holds at 0" in ln and "= 0.065" in ln for ln in lines), lines
    assert MotionRequest.from_moveit(f).warnings(panda, ends=("goal",)) == []  # --start replaced the start


def test_named_states_from_the_srdf(robot, panda):
    """Parsed independently here (ElementTree over the SRDF): the states that set every arm joint."""
    expected = {}
    for s in ET.parse(SRDF).getroot().iter("group_state"):
        values = {j.get("name"): float(j.get("value")) for j in s.findall("joint")}
        if all(n in values for n in ARM):
            expected[s.get("name")] = [values[n] for n in ARM]
    assert set(expected) == {"ready", "extended", "transport"}  # "open" and "close" set the hand only
    states = named_states(robot)
    assert {k: v.tolist() for k, v in states.items()} == expected
    assert list(named_states(panda)) == ["default"]  # example-robot-data's (it sets a finger too)


# ----------------------------------------------------------------------------- planning a request
def test_plan_request_in_python(lib, robot):
    data = _yaml(REQUEST)
    plan = lib.plan_request(str(REQUEST), str(SCENE))
    assert plan.ok and plan.certificate.passed, plan.reason
    np.testing.assert_allclose(plan.trajectory.q[0], data["start_state"]["joint_state"]["position"][:7], atol=1e-12)
    goal = {c["joint_name"]: c["position"] for c in data["goal_constraints"][0]["joint_constraints"]}
    np.testing.assert_allclose(plan.trajectory.q[-1], [goal[n] for n in ARM], atol=1e-9)
    info = plan.info["request"]
    assert info["budget"] == 60 and info["file"] == str(REQUEST) and info["warnings"] == []
    assert info["ignored"][-1].startswith("the scene's allowed_collision_matrix")
    # the budget is the request's unless timeout= says otherwise: a 1 ms request is out of time
    tiny = replace(MotionRequest.from_moveit(REQUEST), budget=1e-3)
    out = lib.plan_request(tiny, str(SCENE))
    assert not out.ok and "within the 0.001 s budget" in out.reason
    assert lib.plan_request(tiny, str(SCENE), timeout=30).ok
    # start= replaces the request's start; a named state works there too
    moved = lib.plan_request(tiny, str(SCENE), start="ready", timeout=30)
    assert moved.ok and moved.info["request"]["budget"] == 30
    np.testing.assert_allclose(moved.trajectory.q[0], named_states(robot)["ready"])


def test_a_pose_goal_request_reaches_the_pose(tmp_path, lib, robot):
    """goal_constraints as a position (with a target point offset) and an orientation constraint: the plan
    ends where pinocchio puts the offset point at the region's centre with the orientation asked."""
    q_goal = read_request(REQUEST, ARM)[1]
    placement = _fk(robot, q_goal, "panda_hand")
    offset = np.array([0.0, 0.0, 0.1])
    f = _request(tmp_path, goal_constraints=_pose_goal(placement, "panda_hand", offset=offset))
    req = MotionRequest.from_moveit(f)
    assert req.goal.frame == "panda_hand" and req.goal_frame == "panda_link0"
    plan = lib.plan_request(req, str(SCENE), timeout=30)
    assert plan.ok and plan.certificate.passed, plan.reason
    end = _fk(robot, plan.trajectory.q[-1], "panda_hand")
    want = placement.translation + placement.rotation @ offset
    got = end.translation + end.rotation @ offset
    assert np.linalg.norm(got - want) < 1e-3
    assert np.linalg.norm(pin.log3(end.rotation.T @ placement.rotation)) < 1e-2
    (task,) = load_tasks(f, robot)  # build --tasks takes the same pose goal
    assert isinstance(task.goal, type(req.goal)) and task.goal == req.goal


def test_scaled_limits_slow_the_plan(tmp_path, example):
    """Scaling factors 0.5 / 0.25 on the example Panda (which has acceleration limits): the certified plan's
    joint speeds stay within half and its accelerations within a quarter of the robot's limits, where the
    unscaled plan of the same request goes past them; it takes longer."""
    lib = pg.Library.open(example)
    base = dict(group_name="arm", goal_constraints=None)
    start, goal = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], [0.45, 1.0, 0.19, -0.86, -0.38, 2.0, -0.19]
    joints = [
        {"joint_name": n, "position": v, "tolerance_above": 0.01, "tolerance_below": 0.01} for n, v in zip(ARM, goal)
    ]
    base["goal_constraints"] = [{"joint_constraints": joints}]
    full = lib.plan_request(_request(tmp_path, "full.yaml", **base), start=start, timeout=30)
    f = _request(tmp_path, "slow.yaml", max_velocity_scaling_factor=0.5, max_acceleration_scaling_factor=0.25, **base)
    slow = lib.plan_request(f, start=start, timeout=30)
    assert full.ok and slow.ok and slow.certificate.passed, (full.reason, slow.reason)
    r = lib.robot
    speed = lambda p: np.max(np.abs(p.trajectory.dq) / r.velocity_limit)  # noqa: E731
    accel = lambda p: np.max(np.abs(p.trajectory.ddq) / r.acceleration_limit)  # noqa: E731
    assert speed(full) > 0.5 or accel(full) > 0.25  # the scaling binds
    assert speed(slow) <= 0.5 * (1 + 1e-6) and accel(slow) <= 0.25 * (1 + 2e-2)  # (sampled: a little overshoot)
    assert slow.duration > full.duration
    assert slow.info["request"]["velocity_scaling"] == 0.5 and lib.robot.velocity_limit[0] == r.velocity_limit[0]


# ----------------------------------------------------------------------------- the command line
@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_request_end_to_end(library, tmp_path):
    out = tmp_path / "plan.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    argv = ["plan", "--library", library, "--request", str(REQUEST), "--scene", str(SCENE), "--out", str(out)]
    r = subprocess.run(
        [sys.executable, "-m", "pathgraph", *argv], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env
    )
    assert r.returncode == 0, r.stderr
    assert r.stderr == (
        "pathgraph: request0001.yaml: not used: planner_id BKPIECEGood, num_planning_attempts 2, "
        "workspace_parameters, the scene's allowed_collision_matrix (self-collision pairs come from the robot's "
        "SRDF)\n"
    )
    assert "certificate passed" in r.stdout and f"wrote {out}" in r.stdout
    points = json.loads(out.read_text())["points"]
    data = _yaml(REQUEST)
    np.testing.assert_allclose(points[0]["positions"], data["start_state"]["joint_state"]["position"][:7])
    goal = {c["joint_name"]: c["position"] for c in data["goal_constraints"][0]["joint_constraints"]}
    np.testing.assert_allclose(points[-1]["positions"], [goal[n] for n in ARM], atol=1e-9)


def test_cli_targets_exclude_each_other(library, capsys, tmp_path):
    req = ["plan", "--library", library, "--request", str(REQUEST), "--scene", str(SCENE)]
    cases = [
        (req + ["--goal", "ready"], "--goal and the request's goal_constraints exclude each other"),
        (req + ["--goal-pose", "0.5,0,0.4,1,0,0,0"], "--goal-pose and the request's goal_constraints"),
        (["plan", "--library", library, "--start", "ready", "--goal", "ready", "--goal-pose", "0.5,0,0.4,1,0,0,0"],
         "--goal and --goal-pose exclude each other"),
        (["plan", "--library", library, "--start", "ready", "--goal", "ready", "--frame", "panda_hand"],
         "--frame goes with --goal-pose"),
        (["plan", "--library", library, "--goal", "ready"], "needs --start and --goal (or --goal-pose), or --request"),
        (["plan", "--library", library, "--start", "ready", "--goal-pose", "0.5,0,0.4"], "seven numbers"),
        (req + ["--start", "0,0,0"], "--start needs 7 joint positions (panda_joint1, "),
    ]  # fmt: skip
    for argv, fragment in cases:
        code, out, err = _main(capsys, *argv)
        assert code == cli.EXIT_INPUT and err.count("\n") == 1 and fragment in err, (argv, err)
    no_goal = _request(tmp_path, goal_constraints=[])
    code, _, err = _main(capsys, "plan", "--library", library, "--request", str(no_goal))
    assert code == cli.EXIT_INPUT and "goal_constraints is empty: give --goal or --goal-pose" in err
    code, out, err = _main(capsys, "plan", "--library", library, "--request", str(no_goal), "--goal", "extended")
    assert code == cli.EXIT_OK and "certificate passed" in out, err


@pytest.mark.slow
def test_cli_named_states_and_the_start_override(library, robot, capsys, tmp_path):
    states = named_states(robot)
    out = tmp_path / "p.json"
    code, _, err = _main(
        capsys, "plan", "--library", library, "--start", "ready", "--goal", "extended", "--out", str(out)
    )
    assert code == cli.EXIT_OK, err
    points = json.loads(out.read_text())["points"]
    np.testing.assert_allclose(points[0]["positions"], states["ready"])
    np.testing.assert_allclose(points[-1]["positions"], states["extended"], atol=1e-9)
    code, _, err = _main(capsys, "plan", "--library", library, "--start", "ready", "--goal", "nowhere")
    assert code == cli.EXIT_INPUT and err.count("\n") == 1, err
    assert "goal 'nowhere' is not a named state" in err and "known states ready, extended, transport" in err
    # --start replaces the request's start
    code, _, err = _main(
        capsys, "plan", "--library", library, "--request", str(REQUEST), "--scene", str(SCENE), "--start", "ready",
        "--out", str(out),
    )  # fmt: skip
    assert code == cli.EXIT_OK, err
    np.testing.assert_allclose(json.loads(out.read_text())["points"][0]["positions"], states["ready"])


@pytest.mark.parametrize("form", ["separate", "joined"])
def test_cli_goal_pose_with_a_leading_minus(form, library, robot, capsys, tmp_path):
    """--goal-pose -0.1,... (read as --goal-pose=-0.1,...) and --goal-pose=-0.1,...: the plan ends with the
    frame at the pose, by pinocchio's forward kinematics."""
    pose = [-0.1, 0.5, 0.4, 1.0, 0.0, 0.0, 0.0]  # the hand pointing down, left of the base
    text = ",".join(map(str, pose))
    out = tmp_path / "p.json"
    flag = ["--goal-pose", text] if form == "separate" else [f"--goal-pose={text}"]
    assert cli.number_list_argv(["--goal-pose", text]) == [f"--goal-pose={text}"]
    code, _, err = _main(
        capsys, "plan", "--library", library, "--start", "ready", *flag, "--frame", "panda_hand", "--out", str(out)
    )
    assert code == cli.EXIT_OK, err
    end = _fk(robot, json.loads(out.read_text())["points"][-1]["positions"], "panda_hand")
    assert np.linalg.norm(end.translation - pose[:3]) < 1e-3
    want = pin.Quaternion(pose[6], *pose[3:6]).toRotationMatrix()  # pinocchio's (w, x, y, z) constructor
    assert np.linalg.norm(pin.log3(end.rotation.T @ want)) < 1e-2
    # without --frame: the end-effector frame pathgraph info names (the URDF's last frame)
    code, _, err = _main(capsys, "plan", "--library", library, "--start", "ready", *flag, "--out", str(out))
    assert code == cli.EXIT_OK, err
    last = pin.buildModelFromUrdf(str(URDF)).frames[-1].name
    end = _fk(robot, json.loads(out.read_text())["points"][-1]["positions"], last)
    assert np.linalg.norm(end.translation - pose[:3]) < 1e-3


def test_info_prints_the_end_effector_frame(library, capsys):
    last = pin.buildModelFromUrdf(str(URDF)).frames[-1].name
    code, out, _ = _main(capsys, "info", library)
    assert code == cli.EXIT_OK
    assert f"  ee frame   {last} (what plan --goal-pose places; --frame another)" in out.splitlines()
    code, out, _ = _main(capsys, "info", library, "--json")
    assert json.loads(out)["ee_frame"] == last


# ----------------------------------------------------------------------------- the small ones
def test_an_unreachable_pose_is_no_plan_exit_3(library, capsys):
    code, out, err = _main(capsys, "plan", "--library", library, "--start", "ready", "--goal-pose", "3,0,0,0,0,0,1")
    assert code == cli.EXIT_INFEASIBLE and out == "" and err.count("\n") == 1, err
    assert err.startswith("pathgraph: no plan: ") and "unreachable" in err


def test_unknown_robot_names_the_three_closest(capsys, tmp_path):
    code, _, err = _main(capsys, "build", "--robot", "pandas", "--out", str(tmp_path / "x.db"))
    assert code == cli.EXIT_INPUT and err.count("\n") == 1, err
    assert "the closest names: panda, panda_collision, " in err and len(err) < 250
    assert not (tmp_path / "x.db").exists()


def test_primitives_default_to_2000():
    args = cli.build_parser().parse_args(["build", "--robot", "panda", "--out", "x.db"])
    assert args.primitives == 2000


def test_values_past_a_full_turn_get_a_radians_hint(library, capsys):
    code, _, err = _main(capsys, "plan", "--library", library, "--start", "0,-45,0,-135,0,90,400", "--goal", "ready")
    assert code == cli.EXIT_INPUT and err.count("\n") == 1, err
    assert "radians?" in err and "start[6] = 400 is more than a full turn" in err  # degrees, but not all inside
    code, _, err = _main(
        capsys, "plan", "--library", library, "--start", "[0, -45, 0, -135, 0, 90, 45]", "--goal", "ready"
    )
    assert code == cli.EXIT_INPUT and "radians? read as degrees every value would be within the limits" in err


@pytest.mark.slow
@pytest.mark.service
def test_named_states_and_unreachable_poses_over_http(library):
    import httpx

    from pathgraph.faces.service import create_app
    from test_service import running

    ready = named_states(mbm_robot(DATA))["ready"]
    with running(create_app(library, threads=1, queue=2)) as base, httpx.Client(base_url=base, timeout=60) as c:
        deadline = time.monotonic() + 60
        while c.get("/health").status_code != 200:  # until the planning process has opened the library
            assert time.monotonic() < deadline, "the service did not get ready"
            time.sleep(0.1)
        r = c.post("/plan", json={"start": "ready", "goal": "extended"})
        assert r.status_code == 200, r.text
        np.testing.assert_allclose(r.json()["points"][0]["positions"], ready)
        r = c.post("/plan", json={"start": "ready", "goal": "nowhere"})
        assert r.status_code == 400 and "known states ready, extended, transport" in r.json()["detail"]["reason"]
        r = c.post("/plan", json={"start": "ready", "goal": {"position": [3, 0, 0], "quaternion": [0, 0, 0, 1]}})
        assert r.status_code == 409, r.text
        detail = r.json()["detail"]
        assert "unreachable" in detail["reason"] and detail["plan"]["ok"] is False
