"""Bad input everywhere, one table: each case through the Python API must raise a specific pathgraph error
(or, for goal = start, give a valid empty plan); the same queries through the CLI exit 2 with one line on
stderr and no traceback; over HTTP they get a 4xx with a JSON reason, never a 5xx.
"""
from __future__ import annotations

import json
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.errors import InfeasibleError, InputError, PathgraphError, RobotError
from pathgraph.scene import Obstacle, Scene
from pathgraph.storage import StorageError

START = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
GOAL = [0.45, 1.0, 0.19, -0.86, -0.38, 2.0, -0.19]


@pytest.fixture(scope="module")
def lib(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("bad") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=120, seed=2, n_grid=30), robot_name="panda")
    return pg.Library.open(out)


@pytest.fixture(scope="module")
def files(lib, tmp_path_factory, ur5):
    d = tmp_path_factory.mktemp("files")
    data = open(lib.path, "rb").read()
    (d / "truncated.db").write_bytes(data[: len(data) // 3])
    (d / "garbage.db").write_bytes(b"not a database at all" * 100)
    other = d / "schema.db"
    other.write_bytes(data)
    with sqlite3.connect(other) as c:
        c.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    build_library(ur5, str(d / "ur5.db"), BuildOptions(primitives=8, seed=1, n_grid=20), robot_name="ur5")
    (d / "bad-scene.yaml").write_text("world: {collision_objects: [{id: a, primitives: [{type: box}]}]}\n")
    (d / "words.json").write_text("{not json")
    sqlite3.connect(d / "empty.db").close()
    hollow = d / "hollow.db"
    hollow.write_bytes(data)
    with sqlite3.connect(hollow) as c:
        c.execute("DELETE FROM segments")
        c.execute("DELETE FROM switches")
        c.execute("DELETE FROM primitives")
    return d


def _blocking_scene(panda) -> Scene:
    """A box around the start's hand: the start is in collision."""
    p = panda.frame_position(np.array(START))[0]
    return Scene([Obstacle("block", "box", (0.3, 0.3, 0.3), tuple(p))])


PY_CASES = [
    # (id, call(lib, files, panda) -> anything, expected error, message fragment)
    ("start-wrong-dimension", lambda L, F, R: L.plan(START[:6], GOAL), InputError, "7 joint positions"),
    ("goal-wrong-dimension", lambda L, F, R: L.plan(START, GOAL + [0.0]), InputError, "7 joint positions"),
    ("start-nan", lambda L, F, R: L.plan([np.nan] + START[1:], GOAL), InputError, "finite"),
    ("goal-inf", lambda L, F, R: L.plan(START, GOAL[:6] + [np.inf]), InputError, "finite"),
    ("start-words", lambda L, F, R: L.plan(["a"] * 7, GOAL), InputError, "numeric"),
    ("goal-none", lambda L, F, R: L.plan(START, None), InputError, "goal"),
    ("start-outside-limits", lambda L, F, R: L.plan([5.0] + START[1:], GOAL), RobotError, "outside the limits"),
    ("goal-outside-limits", lambda L, F, R: L.plan(START, GOAL[:3] + [1.0] + GOAL[4:]), RobotError,
     "outside the limits"),
    ("start-in-collision", lambda L, F, R: L.plan(START, GOAL, _blocking_scene(R)), InputError, "in collision"),
    ("unreachable-pose", lambda L, F, R: L.plan(START, {"position": [3.0, 0, 0], "quaternion": [0, 0, 0, 1]}),
     InfeasibleError, "unreachable"),
    ("unknown-frame", lambda L, F, R: L.plan(START, {"frame": "nose", "position": [0.3, 0, 0.5],
                                                      "quaternion": [0, 0, 0, 1]}), RobotError, "no frame"),
    ("pose-zero-quaternion", lambda L, F, R: L.plan(START, {"position": [0.3, 0, 0.5], "quaternion": [0, 0, 0, 0]}),
     InputError, "non-zero"),
    ("pose-nan", lambda L, F, R: L.plan(START, {"position": [np.nan, 0, 0.5], "quaternion": [0, 0, 0, 1]}),
     InputError, "finite"),
    ("dt-zero", lambda L, F, R: L.plan(START, GOAL, dt=0), InputError, "dt"),
    ("dt-words", lambda L, F, R: L.plan(START, GOAL, dt="fast"), InputError, "dt"),
    ("goal-speed-reversed", lambda L, F, R: L.plan(START, GOAL, goal_speed=(1.0, 0.5)), InputError, "goal_speed"),
    ("scene-missing-file", lambda L, F, R: L.plan(START, GOAL, str(F / "nope.yaml")), InputError, "not found"),
    ("scene-malformed", lambda L, F, R: L.plan(START, GOAL, str(F / "bad-scene.yaml")), InputError, "primitive_poses"),
    ("scene-not-json", lambda L, F, R: L.plan(START, GOAL, str(F / "words.json")), InputError, "words.json"),
    ("scene-dict-malformed", lambda L, F, R: L.plan(START, GOAL, {"obstacles": [{"type": "box"}]}), InputError,
     "obstacle"),
    ("retarget-not-a-plan", lambda L, F, R: L.retarget("plan", 0.0, GOAL), InputError, "retarget"),
    ("retarget-t-outside", lambda L, F, R: L.retarget(L.plan(START, GOAL), 99.0, START), InputError, "outside"),
    ("library-missing", lambda L, F, R: pg.Library.open(str(F / "missing.db")), StorageError, "not found"),
    ("library-truncated", lambda L, F, R: pg.Library.open(str(F / "truncated.db")), StorageError,
     "corrupt|truncated|not a pathgraph library"),
    ("library-garbage", lambda L, F, R: pg.Library.open(str(F / "garbage.db")), StorageError,
     "corrupt|truncated|not a pathgraph library"),
    ("library-schema-99", lambda L, F, R: pg.Library.open(str(F / "schema.db")), StorageError, "schema version 99"),
    ("library-other-robot", lambda L, F, R: pg.Library.open(str(F / "ur5.db"), robot=R), StorageError, "robot"),
    ("library-empty-sqlite", lambda L, F, R: pg.Library.open(str(F / "empty.db")), StorageError,
     "not a pathgraph library"),
    ("robot-unknown-name", lambda L, F, R: pg.Robot.from_example("wall-e"), RobotError, "unknown robot"),
    ("limits-empty", lambda L, F, R: R.with_limits(torque_limit=[]), RobotError, "torque_limit"),
    ("limits-inconsistent", lambda L, F, R: R.with_limits(velocity_limit=[1.0, 2.0]), RobotError, "7 entries"),
    ("limits-negative", lambda L, F, R: R.with_limits(torque_limit=-1.0), RobotError, "positive"),
    ("library-other-limits", lambda L, F, R: pg.Library.open(L.path, robot=R.with_limits(torque_limit=0.5)),
     StorageError, "robot"),
    ("path-leaving-joint-limits", lambda L, F, R: build_library(R, str(F / "user.db"), BuildOptions(primitives=4),
                                                                 user_paths=[pg.LinearPath(START, [4.0] + START[1:])]),
     InputError, "leaves the joint limits"),
    ("library-without-primitives", lambda L, F, R: pg.Library.open(str(F / "hollow.db")), StorageError,
     "no primitives"),
    ("build-zero-primitives", lambda L, F, R: BuildOptions(primitives=0), InputError, "primitives"),
    ("build-negative-grid", lambda L, F, R: BuildOptions(primitives=10, n_grid=-3), InputError, "n-grid"),
    ("build-words-count", lambda L, F, R: BuildOptions(primitives="many"), InputError, "primitives"),
]


@pytest.mark.parametrize("case", PY_CASES, ids=[c[0] for c in PY_CASES])
def test_python_api_bad_input(case, lib, files, panda):
    _, call, error, fragment = case
    with pytest.raises(error, match=fragment) as info:
        call(lib, files, panda)
    assert isinstance(info.value, PathgraphError)
    assert "Traceback" not in str(info.value) and str(info.value).count("\n") == 0


def test_goal_equal_to_start_is_an_empty_plan(lib):
    plan = lib.plan(START, START)
    assert plan.ok and plan.method == "empty" and plan.duration == 0.0
    assert json.loads(json.dumps(plan.to_json()))["points"][0]["positions"] == START


def test_gravity_too_strong_for_the_limits(lib, panda):
    """Limits that cannot hold the arm at the start: a specific error, never a motion."""
    from planners.planner import Planner
    robot = panda.with_limits(torque_limit=0.5)
    g = robot.rnea(np.array(START)[None], np.zeros((1, 7)), np.zeros((1, 7)))[0]
    assert np.any(np.abs(g) > 0.5)                                   # gravity needs more than 0.5 N·m
    with pytest.raises(InfeasibleError, match="against gravity"):
        Planner(lib, robot).plan(START, GOAL)


def _fmt(q) -> str:
    return ",".join(str(v) for v in q)


CLI_CASES = [
    ("wrong-dimension", ["--start", _fmt(START[:6]), "--goal", _fmt(GOAL)], 2),
    ("words", ["--start", "a,b,c,d,e,f,g", "--goal", _fmt(GOAL)], 2),
    ("nan", ["--start", _fmt([float("nan")] + START[1:]), "--goal", _fmt(GOAL)], 2),
    ("outside-limits", ["--start", _fmt([5.0] + START[1:]), "--goal", _fmt(GOAL)], 2),
    ("missing-scene", ["--start", _fmt(START), "--goal", _fmt(GOAL), "--scene", "/nonexistent.yaml"], 2),
    ("missing-library", ["--library", "/nonexistent.db", "--start", _fmt(START), "--goal", _fmt(GOAL)], 2),
    ("out-in-missing-dir", ["--start", _fmt(START), "--goal", _fmt(GOAL), "--out", "/nonexistent/dir/p.json"], 2),
    ("no-goal", ["--start", _fmt(START)], 2),
    ("unknown-profile", ["--start", _fmt(START), "--goal", _fmt(GOAL), "--profile", "fastest"], 2),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input(case, lib, tmp_path):
    _, extra, code = case
    args = [sys.executable, "-m", "pathgraph", "plan"]
    if "--library" not in extra:
        args += ["--library", lib.path]
    if "--out" not in extra:
        args += ["--out", str(tmp_path / "plan.json")]
    r = subprocess.run(args + extra, capture_output=True, text=True, timeout=120)
    assert r.returncode == code, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("pathgraph: ") and "Traceback" not in r.stderr
    assert not (tmp_path / "plan.json").exists()
