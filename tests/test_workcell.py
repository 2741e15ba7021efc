"""Libraries built for a workcell: several instances of a cell (MotionBenchMaker box_panda
scenes) and example tasks (its requests). Real parts throughout: pinocchio, coal (FCL for the independent
re-check), OMPL, SQLite, local worker processes and a Dask LocalCluster; the CLI in subprocesses (builds killed
by SIGKILL, refused resumes, two bad files) or through pathgraph.faces.cli.main in this process (the other bad files,
info), to keep the module within about a minute on two shared cores.

The cell: scenes and requests 1-4 of box_panda. The unseen instances: problems 5-24 of the same family.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

import pathgraph as pg
from conftest import MBM  # may be absent: the robot fixture below asks for `mbm`, which skips then
from library_builders.build import BuildOptions, build_library
from pathgraph.geometry.collision import make_checker
from pathgraph.errors import InputError
from pathgraph.library.data import library_info
from pathgraph.library.graph import QueryPrimitive
from pathgraph.geometry.problem import mbm_robot, read_request
from pathgraph.geometry.scene import Scene
from pathgraph.library.storage import StorageError, unblob
from pathgraph.geometry.tasks import Task, load_tasks, tasks_digest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = MBM.parent  # the motionbenchmaker folder
FAMILY = MBM / "box_panda"
URDF = str(DATA / "robots" / "panda" / "panda.urdf")
SRDF = str(DATA / "robots" / "panda" / "panda.srdf")
TRAIN = (1, 2, 3, 4)  # the instances and tasks the library is built on
UNSEEN = range(5, 25)  # instances of the same family it has not seen
SIZE = {"primitives": 200, "seed": 0, "n_grid": 30, "resolution": 0.05}
SIZE_ARGS = ["--primitives", "200", "--seed", "0", "--n-grid", "30", "--resolution", "0.05"]
CHEAP = {**SIZE, "n_grid": 10, "n_starts": 4}  # where only the roadmap and the digest matter
START = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]  # the start of every box_panda request


def scene_file(k: int) -> str:
    return str(FAMILY / f"scene{k:04d}.yaml")


def request_file(k: int) -> str:
    return str(FAMILY / f"request{k:04d}.yaml")


def build_args(out, scenes=TRAIN, requests=TRAIN) -> list[str]:
    args = ["build", "--robot", URDF, "--srdf", SRDF]
    for k in scenes:
        args += ["--scene", scene_file(k)]
    for k in requests:
        args += ["--tasks", request_file(k)]
    return args + SIZE_ARGS + ["--out", str(out)]


def _popen(args) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "pathgraph", *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _cli_many(arg_lists: dict, timeout: float = 300) -> dict:
    """Run several CLI commands at once (they spend most of their time importing): {key: CompletedProcess}."""
    procs = {key: _popen(args) for key, args in arg_lists.items()}
    out = {}
    for key, p in procs.items():
        stdout, stderr = p.communicate(timeout=timeout)
        out[key] = subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)
    return out


def _cli(*args, timeout: float = 300) -> subprocess.CompletedProcess:
    return _cli_many({0: list(args)}, timeout)[0]


def _vertices(path) -> np.ndarray:
    with sqlite3.connect(path) as c:
        return np.array([unblob(q) for (q,) in c.execute("SELECT q FROM vertices ORDER BY id")])


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def robot(mbm) -> pg.Robot:
    return mbm_robot(mbm.parent)


@pytest.fixture(scope="module")
def cell(robot):
    """(scenes, tasks) of the training instances."""
    scenes = [Scene.from_file(scene_file(k)) for k in TRAIN]
    tasks = [t for k in TRAIN for t in load_tasks(request_file(k), robot)]
    return scenes, tasks


def _options(cell, scenes=None, tasks=None) -> BuildOptions:
    return BuildOptions(**SIZE, scenes=cell[0] if scenes is None else scenes, tasks=cell[1] if tasks is None else tasks)


@pytest.fixture(scope="module")
def built(robot, cell, tmp_path_factory):
    """The workcell library, built in this process under the name the CLI gives it (the URDF path)."""
    out = tmp_path_factory.mktemp("workcell") / "cell.db"
    summary = build_library(robot, str(out), _options(cell), robot_name=URDF)
    return out, summary


# ----------------------------------------------------------------------------- 1. an unseen instance
@pytest.mark.slow
def test_unseen_instance_is_answered_from_the_library(robot, cell, built):
    """The first of box_panda's unseen problems (5, 6, ...) that the library answers without the fallback
    (7, then 5 while the builder and planner changed), checked in full."""
    out, _ = built
    lib = pg.Library.open(str(out), robot=robot)
    seen = library_info(str(out))["workcell"]["scene_digests"]
    tried = []
    for k in UNSEEN:
        scene = Scene.from_file(scene_file(k))
        start, goal = read_request(request_file(k), robot.joint_names)
        assert scene.digest() not in seen  # really unseen
        plan = lib.plan(start, goal, scene, fallback=False, timeout=10.0)
        tried.append((k, plan.reason))
        if plan.ok:
            break
    else:
        pytest.fail(f"no unseen box_panda problem is answered from the library: {tried}")
    assert plan.method in ("library", "direct") and plan.certificate.passed
    route = plan.info.get("smoothed_from") or [{"primitive": p.primitive} for p in plan.pieces]
    assert any(isinstance(r["primitive"], (int, np.integer)) for r in route)  # library primitives used
    assert all(np.max(np.abs(goal - t.goal)) > 0.1 for t in cell[1])  # not a training goal
    np.testing.assert_allclose(plan.trajectory.q[0], start, atol=1e-9)
    np.testing.assert_allclose(plan.trajectory.q[-1], goal, atol=1e-6)
    fcl = make_checker(robot, scene, "fcl")  # the other checker
    assert fcl.valid_many(plan.trajectory.q).all()


def test_a_start_inside_the_box_departs_along_its_retreats(robot, built):
    """A start at rest inside the box (unseen instance 7's goal): its departures (planners/attach.py) leave
    it the way a goal is approached — the way out a line from the start, collision-free; the ways on from its
    end collision-free too, entered at speed, ending on library configurations where segments begin and
    switching onto them — and the plan from there back home is certified; a start at rest in the open gets
    no departures needed (its own candidates are free) but may have them."""
    from planners.attach import START as START_NODE, departures
    from planners.search import QueryGraph

    out, _ = built
    lib = pg.Library.open(str(out), robot=robot)
    planner = lib.planner
    scene = Scene.from_file(scene_file(7))
    _, inside = read_request(request_file(7), robot.joint_names)
    checker = make_checker(robot, scene)
    qg = QueryGraph(planner.library)
    ways = departures(qg, planner.library, robot, planner.index, inside, checker, planner.attach_k, planner.resolution)
    kinds = list(ways.values())
    assert "depart-out" in kinds and "depart" in kinds, ways
    outs = {end for end, _ in qg.extra[START_NODE]}
    for name, kind in ways.items():
        path = qg.paths[name][0]
        assert checker.path_valid(path, planner.resolution), name
        if kind == "depart-out":
            np.testing.assert_allclose(path(0.0), inside, atol=1e-12)
            assert (name, 1.0) in outs
        else:
            d = np.linalg.norm(planner.index.dep_q - path(1.0), axis=1)
            assert d.min() <= 1e-9  # a library configuration where segments begin
            out_end = (QueryPrimitive("depart-out", retreat=name.retreat), 1.0)
            way_in = [e for v, e in qg.extra[out_end] if v == (name, 0.0)]
            assert len(way_in) == 1 and way_in[0].ratio is not None  # entered at speed from the way out
            assert qg.leaves((name, 1.0))  # and on to the library (its switches there: qg.switches)
    plan = lib.plan(inside, np.array(START), scene)
    assert plan.ok and plan.certificate.passed, plan.reason
    assert make_checker(robot, scene, "fcl").valid_many(plan.trajectory.q).all()


def test_stop_then_go_brakes_as_early_as_it_can(robot, built):
    """With no route at speed (library off), a retarget brakes to rest on the current piece at the first grid
    point it can — not at the piece's end (for a drawn-tight plan, its one spline: the old goal, inside the
    box) — and plans on from there; the whole motion is certified, at rest where it stops. (The dataset's
    limits, time-optimal; a jerk-limited profile still brakes at the piece's end.)"""
    out, _ = built
    lib = pg.Library.open(str(out), robot=robot)
    scene = Scene.from_file(scene_file(7))
    start, goal = read_request(request_file(7), robot.joint_names)
    plan = lib.plan(start, goal, scene)
    assert plan.ok, plan.reason
    t = 0.3 * plan.duration
    k = int(plan.motion.piece_index(np.array([t]))[0])
    home = np.array(START) + 0.05  # a new goal near the start
    new = lib.retarget(plan, t, home, scene, use_library=False)
    assert new.ok and new.method.startswith("stop, then "), new.reason
    assert new.certificate.passed
    brake = new.pieces[1]  # after the lead-in to the grid point: the rest of the current piece, braking
    assert brake.entry == "continue" and brake.profile.s[-1] < 1.0 - 1e-9  # stopped before its end
    assert brake.profile.sd[-1] == pytest.approx(0.0, abs=1e-9)
    stop_q = brake.path(float(brake.profile.s[-1]))
    assert np.max(np.abs(stop_q - plan.pieces[k].path(plan.pieces[k].s1))) > 1e-3  # not the old piece's end
    q, dq, *_ = new.state(brake.t0 + brake.duration)
    np.testing.assert_allclose(q, stop_q, atol=1e-6)
    np.testing.assert_allclose(dq, 0.0, atol=1e-6)
    np.testing.assert_allclose(new.trajectory.q[-1], home, atol=1e-9)
    assert make_checker(robot, scene, "fcl").valid_many(new.trajectory.q).all()


# ----------------------------------------------------------------------------- 2. reproducible anywhere
@pytest.mark.slow
def test_same_digest_on_two_workers_and_on_dask(robot, cell, built, tmp_path):
    from distributed import LocalCluster

    _, summary = built
    two = build_library(robot, str(tmp_path / "two.db"), _options(cell), workers=2, robot_name=URDF)
    assert two.digest == summary.digest
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = build_library(
            robot, str(tmp_path / "dask.db"), _options(cell), scheduler=cluster.scheduler_address, robot_name=URDF
        )
    assert remote.digest == summary.digest


@pytest.mark.slow
def test_other_tasks_or_other_scenes_give_another_library(robot, cell, tmp_path):
    scenes, tasks = cell
    other = scenes[:3] + [Scene.from_file(scene_file(5))]
    runs = {"same": {}, "fewer": {"tasks": tasks[:3]}, "moved": {"scenes": other}}
    digests = {}
    for name, kw in runs.items():
        options = BuildOptions(**CHEAP, scenes=kw.get("scenes", scenes), tasks=kw.get("tasks", tasks))
        digests[name] = build_library(robot, str(tmp_path / f"{name}.db"), options, robot_name=URDF).digest
    assert len(set(digests.values())) == len(digests), digests
    V = _vertices(tmp_path / "same.db")
    assert not np.array_equal(_vertices(tmp_path / "fewer.db"), V)  # the content differs, not only params
    assert library_info(str(tmp_path / "moved.db"))["workcell"]["scene_digests"] == [s.digest() for s in other]


# ----------------------------------------------------------------------------- 3. resume after SIGKILL
@pytest.mark.subprocess
@pytest.mark.slow
def test_cli_build_killed_by_sigkill_resumes_to_the_same_digest(built, tmp_path):
    _, summary = built  # the uninterrupted build (same name, same options)
    target = tmp_path / "killed.db"
    args = build_args(target)
    interrupted = 0
    for delay in (0.3, 1.0, 1.8):  # seconds after the file appears
        proc = subprocess.Popen(
            [sys.executable, "-m", "pathgraph", *args], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        t0 = time.time()
        while not target.exists() and proc.poll() is None and time.time() - t0 < 120:
            time.sleep(0.01)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert target.exists()
        interrupted += not library_info(str(target))["complete"]
    assert interrupted >= 2  # the kills really landed mid-build
    done = _cli(*args)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("resumed") and f"digest {summary.digest}" in done.stdout
    info = library_info(str(target))
    assert info["complete"] and info["digest"] == summary.digest


# ----------------------------------------------------------------------------- 4. resume with another cell
@pytest.mark.slow
@pytest.mark.subprocess
def test_resuming_with_other_scenes_or_tasks_is_refused_and_the_file_is_untouched(robot, cell, built, tmp_path):
    out, _ = built
    copy = tmp_path / "copy.db"
    copy.write_bytes(out.read_bytes())
    os.utime(copy, ns=(1_700_000_000_000_000_000,) * 2)  # a distinct, known mtime
    before = copy.read_bytes(), copy.stat().st_mtime_ns, sorted(os.listdir(tmp_path))
    scenes, tasks = cell
    with pytest.raises(StorageError, match=r"other parameters \(scenes differ\)"):
        build_library(
            robot, str(copy), _options(cell, scenes=scenes[:3] + [Scene.from_file(scene_file(5))]), robot_name=URDF
        )
    with pytest.raises(StorageError, match=r"other parameters \(tasks differ\)"):
        build_library(robot, str(copy), _options(cell, tasks=tasks[::-1]), robot_name=URDF)  # order matters
    res = _cli_many({"scenes": build_args(copy, scenes=(1, 2, 3, 5)), "tasks": build_args(copy, requests=(1, 2, 3))})
    for key, r in res.items():
        assert r.returncode == 2, (key, r.stderr)
        assert re.fullmatch(rf"pathgraph: .*other parameters \({key} differ\).*\n", r.stderr), r.stderr
        assert r.stdout == ""
    assert (copy.read_bytes(), copy.stat().st_mtime_ns, sorted(os.listdir(tmp_path))) == before


# ----------------------------------------------------------------------------- 5. bad --scene / --tasks files
def _colliding_configuration(robot, scenes) -> list[float]:
    """A configuration free of self-collision that collides in every one of ``scenes`` (a seeded search)."""
    rng = np.random.default_rng(10)
    lo, hi = robot.position_lower, robot.position_upper
    Q = rng.uniform(lo, hi, (3000, robot.dof))
    ok = make_checker(robot).valid_many(Q)
    for s in scenes:
        ok &= ~make_checker(robot, s).valid_many(Q)
    assert ok.any(), "no configuration collides in every instance"
    return Q[np.flatnonzero(ok)[0]].tolist()


def _request(drop=(), rename=None) -> dict:
    """request0001 of box_panda with joints dropped or renamed (another robot's request)."""
    data = yaml.safe_load(open(request_file(1)))
    js = data["start_state"]["joint_state"]
    keep = [i for i, n in enumerate(js["name"]) if n not in drop]
    js["name"] = [(rename or {}).get(js["name"][i], js["name"][i]) for i in keep]
    js["position"] = [js["position"][i] for i in keep]
    jcs = data["goal_constraints"][0]["joint_constraints"]
    data["goal_constraints"][0]["joint_constraints"] = [
        {**c, "joint_name": (rename or {}).get(c["joint_name"], c["joint_name"])}
        for c in jcs
        if c["joint_name"] not in drop
    ]
    return data


UR5_NAMES = dict(
    zip(
        [f"panda_joint{i}" for i in range(1, 7)],
        ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"],
    )
)

# (id, the file's name, its text: None (no file) or a function of (robot, scenes) - of (robot, a configuration
# colliding in every training instance) for the "collides" cases -, the flag it goes with, message fragment)
BAD_FILES = [
    ("missing-scene", "none.yaml", None, "--scene", "scene file not found"),
    ("missing-tasks", "none.json", None, "--tasks", "tasks file not found"),
    (
        "malformed-scene-yaml",
        "bad-scene.yaml",
        lambda R, S: "world: {collision_objects: [\n",
        "--scene",
        "malformed YAML",
    ),
    ("malformed-tasks-yaml", "bad-tasks.yaml", lambda R, S: "- start: [0, 1\n  goal: {\n", "--tasks", "malformed YAML"),
    ("malformed-tasks-json", "bad-tasks.json", lambda R, S: '[{"start": [0, 1,], ', "--tasks", "not valid JSON"),
    (
        "ur5-request",
        "ur5-request.yaml",  # six joints with UR5 names (and the two fingers)
        lambda R, S: yaml.safe_dump(_request(drop=("panda_joint7",), rename=UR5_NAMES)),
        "--tasks",
        "lacks joint(s) ['panda_joint1'",
    ),
    (
        "request-without-joint7",
        "no-joint7.yaml",
        lambda R, S: yaml.safe_dump(_request(drop=("panda_joint7",))),
        "--tasks",
        "lacks joint(s) ['panda_joint7']",
    ),
    (
        "goal-collides-everywhere",
        "collides.json",
        lambda R, q: json.dumps([{"start": START, "goal": q}]),
        "--tasks",
        "goal configuration collides in every one of the 4 scenes",
    ),
    (
        "start-collides-everywhere",
        "collides-start.json",
        lambda R, q: json.dumps([{"start": q, "goal": START}]),
        "--tasks",
        "start configuration collides in every one of the 4 scenes",
    ),
    (
        "wrong-joint-count",
        "six.json",
        lambda R, S: json.dumps([{"start": START[:6], "goal": START}]),
        "--tasks",
        "has 6 joint positions",
    ),
    ("empty-task-list", "empty.json", lambda R, S: "[]", "--tasks", "non-empty list"),
]


@pytest.fixture(scope="module")
def colliding(robot, cell) -> list[float]:
    return _colliding_configuration(robot, cell[0])


def _bad_file_args(case, robot, cell, colliding, folder) -> tuple[list[str], object]:
    """The build command of a BAD_FILES case (its file written into ``folder``) and its --out path."""
    case_id, name, text, flag, _ = case
    f = folder / name
    if text is not None:
        f.write_text(text(robot, cell[0]) if "collides" not in case_id else text(robot, colliding))
    out = folder / f"{case_id}.db"
    args = ["build", "--robot", URDF, "--srdf", SRDF]
    for s in [scene_file(k) for k in TRAIN] + ([str(f)] if flag == "--scene" else []):
        args += ["--scene", s]
    args += ["--tasks", request_file(1)] + (["--tasks", str(f)] if flag == "--tasks" else [])
    return args + SIZE_ARGS + ["--out", str(out)], out


def _main(args, capfd) -> tuple[int, str, str]:
    """``pathgraph ARGS`` in this process (pathgraph.faces.cli.main, what the console script runs)."""
    from pathgraph.faces.cli import main

    capfd.readouterr()
    try:
        code = main(args)
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capfd.readouterr()
    return code, out, err


def _assert_refused(case, code, stderr, out):
    case_id, name, _, _, fragment = case
    assert code == 2, stderr
    assert stderr.startswith("pathgraph: ") and stderr.count("\n") == 1, stderr
    assert fragment in stderr and name in stderr, stderr  # what is wrong, and with which file
    assert "Traceback" not in stderr and "internal error" not in stderr
    assert not out.exists()
    assert not [p for p in os.listdir(out.parent) if p.startswith(out.name)]  # no temporary file either


@pytest.mark.parametrize("case", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_cli_bad_scene_or_tasks_file_is_one_line_exit_2_and_leaves_no_file(
    case, robot, cell, colliding, tmp_path, capfd
):
    args, out = _bad_file_args(case, robot, cell, colliding, tmp_path)
    code, stdout, stderr = _main(args, capfd)
    _assert_refused(case, code, stderr, out)
    assert stdout == ""


@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_bad_tasks_files_in_real_processes(robot, cell, colliding, tmp_path):
    """Two of the cases through ``python -m pathgraph``: nothing else reaches stderr (warnings, logs)."""
    cases = [c for c in BAD_FILES if c[0] in ("ur5-request", "goal-collides-everywhere")]
    runs = {c[0]: _bad_file_args(c, robot, cell, colliding, tmp_path) for c in cases}
    results = _cli_many({k: a for k, (a, _) in runs.items()})
    for c in cases:
        r = results[c[0]]
        _assert_refused(c, r.returncode, r.stderr, runs[c[0]][1])
        assert r.stdout == ""


def test_python_bad_scenes_or_tasks_options(robot, cell, tmp_path):
    scenes, tasks = cell
    for kw, fragment in (
        ({"scenes": "x"}, "scenes must be a list"),
        ({"tasks": [1, 2]}, "tasks must hold Task"),
        ({"scenes": scenes[0]}, "scenes must be a list"),
        ({"tasks": tasks[0]}, "tasks must be a list"),
        ({"scenes": [scenes[0], "x"]}, "scenes must hold Scene"),
        ({"tasks": None}, "tasks"),
    ):
        with pytest.raises(InputError, match=fragment):
            BuildOptions(primitives=10, **kw)
    out = tmp_path / "never.db"
    bad = Task(np.array(START), np.array(_colliding_configuration(robot, scenes)))
    with pytest.raises(InputError, match="collides in every one of the 4 scenes"):
        build_library(robot, str(out), _options(cell, tasks=[*tasks, bad]))
    with pytest.raises(InputError, match="the same scene is given twice"):
        build_library(robot, str(out), _options(cell, scenes=[scenes[0], Scene.from_file(scene_file(1))]))
    assert not out.exists() and os.listdir(tmp_path) == []


# ----------------------------------------------------------------------------- 6. load_tasks
def test_load_tasks_reads_a_motionbenchmaker_request(robot):
    (task,) = load_tasks(request_file(1), robot)
    start, goal = read_request(request_file(1), robot.joint_names)
    assert task.start.shape == task.goal.shape == (7,)  # the request's two finger joints ignored
    assert len(yaml.safe_load(open(request_file(1)))["start_state"]["joint_state"]["name"]) == 9
    np.testing.assert_array_equal(task.start, start)
    np.testing.assert_array_equal(task.goal, goal)
    np.testing.assert_array_equal(task.start, START)
    assert not task.start.flags.writeable and not task.goal.flags.writeable


def test_load_tasks_reads_own_lists_with_joints_mappings_and_poses(robot, tmp_path):
    from pathgraph.geometry.ik import Pose, frame_pose

    goal = read_request(request_file(1), robot.joint_names)[1]
    pose = frame_pose(robot, goal)
    mapping = {
        **{n: float(v) for n, v in reversed(list(zip(robot.joint_names, START)))},
        "panda_finger_joint1": 0.04,
    }  # any order; extra joints ignored
    own = [
        {"start": START, "goal": goal.tolist()},
        {"start": mapping, "goal": {"position": pose.position.tolist(), "quaternion": pose.quaternion.tolist()}},
    ]
    f = tmp_path / "tasks.json"
    f.write_text(json.dumps(own))
    a, b = load_tasks(f, robot)
    np.testing.assert_array_equal(a.start, START)
    np.testing.assert_array_equal(a.goal, goal)
    np.testing.assert_array_equal(b.start, START)
    assert isinstance(b.goal, Pose) and np.allclose(b.goal.position, pose.position)
    g = tmp_path / "tasks.yaml"  # the same in YAML, under "tasks"
    g.write_text(yaml.safe_dump({"tasks": own}))
    assert tasks_digest(load_tasks(g, robot)) == tasks_digest([a, b])
    assert tasks_digest([a]) != tasks_digest([a, b]) != tasks_digest([b, a])
    # the pose is solved by IK at build time: the task's goal vertex puts the hand at the pose
    out = tmp_path / "pose.db"
    scene = Scene.from_file(scene_file(1))
    build_library(
        robot, str(out), BuildOptions(primitives=20, seed=0, n_grid=20, resolution=0.05, scenes=[scene], tasks=[b])
    )
    V = _vertices(out)
    ik_goal = V[1]  # vertices: the tasks' ends first
    np.testing.assert_array_equal(V[0], START)
    assert np.linalg.norm(frame_pose(robot, ik_goal).position - pose.position) < 1e-3
    assert make_checker(robot, scene).is_valid(ik_goal)
    assert library_info(str(out))["workcell"]["tasks"] == 1


def test_load_tasks_mapping_without_a_joint_names_it(robot, tmp_path):
    f = tmp_path / "missing.json"
    start = dict(zip(robot.joint_names, START))
    del start["panda_joint4"]
    f.write_text(json.dumps([{"start": START, "goal": START}, {"start": start, "goal": START}]))
    with pytest.raises(InputError, match=r"task 1\.start lacks joint\(s\) \['panda_joint4'\]") as info:
        load_tasks(f, robot)
    assert str(f) in str(info.value)


# ----------------------------------------------------------------------------- 7. pathgraph info
def test_info_shows_the_workcell(built, capfd):
    out, summary = built
    code, stdout, stderr = _main(["info", str(out), "--json"], capfd)
    assert code == 0, stderr
    info = json.loads(stdout)
    assert info["workcell"]["scenes"] == len(TRAIN) and info["workcell"]["tasks"] == len(TRAIN)
    assert info["workcell"]["scene_digests"] == [Scene.from_file(scene_file(k)).digest() for k in TRAIN]
    assert info["digest"] == summary.digest and info["complete"] is True
    code, text, stderr = _main(["info", str(out)], capfd)
    assert code == 0, stderr
    assert re.search(rf"^\s*workcell:\s+{len(TRAIN)} scenes, {len(TRAIN)} tasks$", text, re.M), text


# ----------------------------------------------------------------------------- a single scene given as scene=
@pytest.mark.slow
def test_single_scene_argument_with_tasks_is_a_one_instance_workcell(robot, tmp_path):
    """build_library(scene=S) with tasks: every roadmap vertex is free in S, and the roadmap is the one
    of scenes=[S] (the docstring: one scene, "``scene``, or one in ``options.scenes``")."""
    scene = Scene.from_file(scene_file(1))
    tasks = load_tasks(request_file(1), robot)
    build_library(robot, str(tmp_path / "arg.db"), BuildOptions(**CHEAP, tasks=tasks), scene=scene)
    build_library(robot, str(tmp_path / "list.db"), BuildOptions(**CHEAP, tasks=tasks, scenes=[scene]))
    V = _vertices(tmp_path / "arg.db")
    assert make_checker(robot, scene).valid_many(V).all()
    np.testing.assert_array_equal(V, _vertices(tmp_path / "list.db"))
