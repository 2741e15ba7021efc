"""MotionBenchMaker problems: request parsing, family loading, the dataset's Panda."""

from __future__ import annotations

import numpy as np
import pytest

from pathgraph import InputError, Scene
from pathgraph.geometry.problem import Problem, load_problems, mbm_robot, read_request

from conftest import MBM, needs_mbm, shared_path  # noqa: E402  (shared/ beside the checkout)

pytestmark = needs_mbm

FAMILIES = ("table_pick_panda", "box_panda", "bookshelf_small_panda")
ARM = [f"panda_joint{k}" for k in range(1, 8)]

GOOD_REQUEST = """\
goal_constraints:
  - joint_constraints:
      - {joint_name: panda_joint2, position: 0.2}
      - {joint_name: panda_joint1, position: 0.1}
      - {joint_name: panda_joint3, position: 0.3}
      - {joint_name: panda_joint4, position: -1.4}
      - {joint_name: panda_joint5, position: 0.5}
      - {joint_name: panda_joint6, position: 1.6}
      - {joint_name: panda_joint7, position: 0.7}
start_state:
  joint_state:
    name: [panda_finger_joint1, panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
           panda_joint6, panda_joint7]
    position: [0.04, 0, -0.785, 0, -2.356, 0, 1.571, 0.785]
"""


@pytest.fixture(scope="module")
def robot():
    return mbm_robot(shared_path("data", "motionbenchmaker"))


def test_mbm_robot(robot):
    assert robot.dof == 7
    assert list(robot.joint_names) == ARM
    assert robot.collision_model is not None and robot.srdf is not None
    assert mbm_robot(shared_path("data", "motionbenchmaker", "robots", "panda")).dof == 7


def test_mbm_robot_missing(tmp_path):
    with pytest.raises(InputError, match="panda.urdf"):
        mbm_robot(tmp_path)


@pytest.mark.parametrize("family", FAMILIES)
def test_families_load_inside_limits(robot, family):
    problems = load_problems(MBM / family, robot.joint_names)
    assert len(problems) == 100
    assert [p.name for p in problems] == [f"{family}/{k:04d}" for k in range(1, 101)]
    lo, hi = robot.position_lower, robot.position_upper
    for p in problems:
        assert isinstance(p.scene, Scene) and len(p.scene) > 0
        for q in (p.start, p.goal):
            assert q.shape == (7,) and q.dtype == float
            assert np.all(q >= lo) and np.all(q <= hi), p.name
    assert not np.allclose(problems[0].start, problems[0].goal)


def test_limit_and_values(robot):
    problems = load_problems(MBM / "box_panda", robot.joint_names, limit=3)
    assert [p.name for p in problems] == ["box_panda/0001", "box_panda/0002", "box_panda/0003"]
    p = problems[0]
    # request0001.yaml: fingers (0.065) dropped; goal entries come in mixed key order
    np.testing.assert_array_equal(p.start, [0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    assert p.goal[0] == 0.4534448383669427 and p.goal[3] == -0.8667848896139277
    assert p == Problem.from_files(
        MBM / "box_panda" / "scene0001.yaml", MBM / "box_panda" / "request0001.yaml", robot.joint_names
    )
    assert len({p, problems[0]}) == 1 and p != problems[1]
    with pytest.raises(ValueError):
        p.start[0] = 1.0  # read-only


def test_joint_order_follows_joint_names(tmp_path):
    f = tmp_path / "request0007.yaml"
    f.write_text(GOOD_REQUEST)
    start, goal = read_request(f, ARM)
    np.testing.assert_array_equal(start, [0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    np.testing.assert_array_equal(goal, [0.1, 0.2, 0.3, -1.4, 0.5, 1.6, 0.7])
    start, goal = read_request(f, ARM[::-1])
    np.testing.assert_array_equal(goal, [0.7, 1.6, 0.5, -1.4, 0.3, 0.2, 0.1])
    p = Problem.from_files(MBM / "box_panda" / "scene0001.yaml", f, ARM)
    assert p.name == f"{tmp_path.name}/0007"


BAD_REQUESTS = {
    "empty": ("", "is empty"),
    "yaml": ("start_state: [1, 2\n", "malformed YAML at line"),
    "list": ("- 1\n- 2\n", "expected a MoveIt motion plan request"),
    "no_start": (GOOD_REQUEST.split("start_state:")[0], "has no 'start_state'"),
    "no_names": (GOOD_REQUEST.replace("    name:", "    names:"), "start_state.joint_state has no 'name'"),
    "lengths": (GOOD_REQUEST.replace("0.04, ", ""), "8 names but 7 positions"),
    "start_joint": (
        GOOD_REQUEST.replace("panda_joint6, panda_joint7", "panda_joint6, panda_joint9"),
        r"start_state.joint_state lacks joint\(s\) \['panda_joint7'\]",
    ),
    "start_value": (GOOD_REQUEST.replace("-2.356", "abc"), r"position\[4\] \(panda_joint4\) must be a number"),
    "start_twice": (GOOD_REQUEST.replace("panda_finger_joint1", "panda_joint3"), "lists joint 'panda_joint3' twice"),
    "no_goal": ("start_state:" + GOOD_REQUEST.split("start_state:")[1], "has no 'goal_constraints'"),
    "unknown_key": (GOOD_REQUEST.replace("goal_constraints:", "goals:"), r"unknown key\(s\) \['goals'\]"),
    "goal_empty": (
        "goal_constraints: []\nstart_state:" + GOOD_REQUEST.split("start_state:")[1],
        "goal_constraints is empty",
    ),
    "goal_joint": (
        GOOD_REQUEST.replace("{joint_name: panda_joint5, position: 0.5}", "{joint_name: panda_joint8, position: 0.5}"),
        r"goal_constraints\[0\].joint_constraints lacks joint\(s\) \['panda_joint5'\]",
    ),
    "goal_position": (
        GOOD_REQUEST.replace("{joint_name: panda_joint5, position: 0.5}", "{joint_name: panda_joint5}"),
        r"joint_constraints\[4\] \(panda_joint5\) has no 'position'",
    ),
    "goal_nan": (GOOD_REQUEST.replace("position: 0.5}", "position: .nan}"), "must be finite"),
    "goal_twice": (
        GOOD_REQUEST.replace("panda_joint5, position: 0.5", "panda_joint4, position: 0.5"),
        "constrains joint 'panda_joint4' twice",
    ),
    "goal_type": (
        GOOD_REQUEST.replace("  - joint_constraints:", "  - joint_constraints: 3\n    x:"),
        r"goal_constraints\[0\].joint_constraints must be a list",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_REQUESTS))
def test_malformed_request(tmp_path, case):
    text, message = BAD_REQUESTS[case]
    f = tmp_path / f"request_{case}.yaml"
    f.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        Problem.from_files(MBM / "box_panda" / "scene0001.yaml", f, ARM)
    assert str(f) in str(info.value)


def test_missing_files(tmp_path):
    with pytest.raises(InputError, match="request file not found: .*nope.yaml"):
        read_request(tmp_path / "nope.yaml", ARM)
    with pytest.raises(InputError, match="joint_names"):
        read_request(MBM / "box_panda" / "request0001.yaml", "panda_joint1")
    with pytest.raises(InputError, match="problem folder not found"):
        load_problems(tmp_path / "missing", ARM)
    with pytest.raises(InputError, match="no requestNNNN.yaml"):
        load_problems(tmp_path, ARM)
    (tmp_path / "request0003.yaml").write_text(GOOD_REQUEST)
    with pytest.raises(InputError, match="no scene file scene0003.yaml"):
        load_problems(tmp_path, ARM)
    with pytest.raises(InputError, match="limit"):
        load_problems(MBM / "box_panda", ARM, limit=0)
    bad_scene = tmp_path / "scene0003.yaml"
    bad_scene.write_text(
        "world: {collision_objects: [{id: a, primitives: [{type: cone, dimensions: [1, 1]}], "
        "primitive_poses: [{position: [0, 0, 0], orientation: [0, 0, 0, 1]}]}]}\n"
    )
    with pytest.raises(InputError, match="scene0003.yaml"):
        load_problems(tmp_path, ARM)


def test_problem_validation():
    scene = Scene.empty()
    with pytest.raises(InputError, match="goal"):
        Problem("p", scene, np.zeros(7), np.zeros(6))
    with pytest.raises(InputError, match="scene"):
        Problem("p", None, np.zeros(7), np.zeros(7))
    with pytest.raises(InputError, match="start"):
        Problem("p", scene, [np.nan] * 7, np.zeros(7))
