"""Learning from answers (planners/experience.py through pathgraph.Library): a certified fallback answer
becomes library primitives — in the file when it was opened for writing, in memory otherwise.

Real parts only: a small Panda library (pinocchio dynamics, coal collision), an open box the arm reaches
into and balls on the library primitives it leaves free, so that the library alone has no route and OMPL's
RRTConnect answers; SQLite in WAL mode.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import threading
import time

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.faces.cli import main
from pathgraph.geometry.collision import make_checker
from pathgraph.library.data import LibraryData, library_info
from pathgraph.geometry.scene import Scene
from pathgraph.library.storage import LibraryFile
from planners.attach import NodeIndex
from planners.experience import MAX_LENGTH, learned_primitives


@pytest.fixture(scope="module")
def base(panda, tmp_path_factory):
    """A library of 60 primitives (sparse: some queries in a scene have no route in it)."""
    out = str(tmp_path_factory.mktemp("learn") / "base.db")
    build_library(panda, out, BuildOptions(primitives=60, seed=4, n_grid=40), robot_name="panda")
    return out


def _box(name, size, position, orientation=(0.0, 0.0, 0.07406844364750123, 0.9972531602635496)) -> dict:
    return {
        "name": name,
        "type": "box",
        "size": list(size),
        "position": list(position),
        "orientation": list(orientation),
    }


#: An open box in front of the robot that the arm reaches into (the layout of MotionBenchMaker's box_panda
#: request 1): its walls block the library's primitives and the straight line; RRTConnect finds the way in.
BOX = {
    "obstacles": [
        _box("base", (0.7, 0.7, 0.04), (0.5699634262116842, 0.1630262043531711, -0.4862264457751538)),
        _box("side_back", (0.04, 0.7, 0.7), (0.9161231321706298, 0.2147316970054624, -0.1262264457751537)),
        _box(
            "side_cap",
            (0.7, 0.7, 0.04),
            (0.6688661993428116, 0.1777992022538258, 0.4237735542248464),
            (-0.0283616206065852, 0.3818591884381666, 0.068423335353746, 0.9212477548743235),
        ),
        _box("side_front", (0.04, 0.7, 0.6), (0.2238037202527383, 0.1113207117008799, -0.2262264457751538)),
        _box("side_left", (0.7, 0.04, 0.7), (0.6216689188639755, -0.1831335016057747, -0.1262264457751537)),
        _box("side_right", (0.7, 0.04, 0.7), (0.5182579335593929, 0.509185910312117, -0.1262264457751537)),
    ]
}
START = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
GOAL = np.array(
    [
        0.4534448383669427,
        1.7628,
        0.1941262264518609,
        -0.8667848896139277,
        -0.3798524112731043,
        2.606927984171601,
        -0.1898611792470702,
    ]
)


def _blocking_scene(lib, robot) -> Scene:
    """The box, and a small ball on each library primitive the box leaves free (where the tool passes,
    clear of the start and the goal): the library alone has no route to the goal, whatever the attachment."""
    obstacles = list(BOX["obstacles"])
    checker = make_checker(robot, Scene.from_dict(BOX))
    for pid, path in enumerate(lib.primitives):
        if not checker.path_valid(path, 0.02):
            continue
        for s in (0.5, 0.3, 0.7, 0.15, 0.85):
            ball = {
                "name": f"ball-{pid}",
                "type": "sphere",
                "size": [0.05],
                "orientation": [0.0, 0.0, 0.0, 1.0],
                "position": robot.frame_position(path(s))[0].tolist(),
            }
            trial = make_checker(robot, Scene.from_dict({"obstacles": [*obstacles, ball]}))
            if trial.is_valid(START) and trial.is_valid(GOAL) and not trial.path_valid(path, 0.02):
                obstacles.append(ball)
                break
    return Scene.from_dict({"obstacles": obstacles})


@pytest.fixture(scope="module")
def query(base, panda):
    """(start, goal, scene, plan): into the box, with every library primitive blocked, and the certified
    fallback answer to it."""
    lib = pg.Library.open(base, robot=panda)
    scene = _blocking_scene(lib, panda)
    assert lib.prepare(scene) == len(lib.primitives)  # every primitive blocked
    assert not lib.plan(START, GOAL, scene, fallback=False).ok  # no route in the library
    for _ in range(3):  # RRTConnect within its time budget
        plan = lib.plan(START, GOAL, scene)
        if plan.ok:
            assert plan.method.startswith("fallback") and plan.certificate.passed
            return START, GOAL, scene, plan
    pytest.fail(f"the fallback found no plan: {plan.reason}")


def _copy(base, folder) -> str:
    os.makedirs(folder, exist_ok=True)
    out = os.path.join(folder, "lib.db")
    shutil.copyfile(base, out)
    return out


def _file_digest(path) -> str:
    f = LibraryFile.open(path)
    try:
        return f.digest()
    finally:
        f.close()


def _state(lib) -> tuple:
    """What a reader must see whole: counts, digest, and every primitive with its segments."""
    n = len(lib.primitives)
    return (
        n,
        sum(len(v) for v in lib.segments.values()),
        len(lib.switches),
        lib.learned,
        lib.digest,
        set(lib.segments) == set(range(n)),
    )


@pytest.fixture(scope="module")
def learned(base, query, panda, tmp_path_factory):
    """A writable copy of the library after ``plan(..., learn=True)`` of the falling-back query."""
    path = _copy(base, str(tmp_path_factory.mktemp("learned")))
    lib = pg.Library.open(path, robot=panda, writable=True)
    n0 = len(lib.primitives)
    a, b, scene, _ = query
    plan = lib.plan(a, b, scene, learn=True)
    return path, lib, plan, n0


@pytest.mark.slow
def test_learned_primitives_round_trip_through_the_file(learned, capsys):
    path, lib, plan, n0 = learned
    assert plan.ok and plan.method.startswith("fallback") and plan.certificate.passed
    k = plan.info["learned"]
    assert k >= 1 and plan.info["learn"] == "learned"
    assert lib.learned == k and len(lib.primitives) == n0 + k and lib.kinds[n0:] == ["learned"] * k
    assert all(p.length() <= MAX_LENGTH * 1.01 for p in lib.primitives[n0:])  # modest pieces
    switches = {tuple(r[:4]): r[4] for r in lib.switches}
    for i in range(n0, n0 + k - 1):  # consecutive pieces switch; inside a spline at speed
        assert (i, i + 1, 1.0, 0.0) in switches
        if len(plan.pieces) == 1:
            assert switches[(i, i + 1, 1.0, 0.0)] is not None
    np.testing.assert_array_equal(lib.primitives[n0](0.0), plan.start)
    np.testing.assert_allclose(lib.primitives[-1](1.0), plan.goal, atol=1e-12)
    # the learned endpoints are where later queries attach
    index = NodeIndex.of(lib.data)  # (configurations rounded to 1e-12 there)
    assert np.min(np.abs(index.dep_q - plan.start).max(axis=1)) <= 1e-9
    assert np.min(np.abs(index.arr_q - plan.goal).max(axis=1)) <= 1e-9

    assert _file_digest(path) == lib.digest
    again = LibraryData.open(path)
    # the learn extended the sidecar (pathgraph/library/sidecar.py): read, and equal to what the file gives
    assert "endpoints" in again.sidecar.read and "endpoints" not in again.sidecar.made
    from pathgraph.library.storage import LibraryFile

    made = LibraryData._load(LibraryFile.open(path), path, None)
    for name, values in made.endpoints.items():
        np.testing.assert_array_equal(values, again.endpoints[name], err_msg=name)
    assert len(again.primitives) == len(lib.primitives) and again.learned == k and again.digest == lib.digest
    assert again.kinds == lib.kinds
    assert set(map(tuple, again.switches)) == set(map(tuple, lib.switches))
    s = np.linspace(0, 1, 33)
    for pid in range(n0, n0 + k):
        np.testing.assert_array_equal(again.primitives[pid](s), lib.primitives[pid](s))
    assert set(again.segments) == set(lib.segments)
    for pid, segs in lib.segments.items():  # the stored sets equal the ones learned
        assert len(again.segments[pid]) == len(segs)
        for x, y in zip(again.segments[pid], segs):
            for field in ("s", "x_rest_lo", "x_rest_hi", "x_any_lo", "x_any_hi", "x0", "L", "U"):
                np.testing.assert_array_equal(getattr(x, field), getattr(y, field))
            assert x.empty == y.empty
    info = library_info(path)
    assert info["learned"] == k and info["primitives"] == n0 + k and info["digest"] == lib.digest
    assert main(["info", path]) == 0
    assert f"learned {k})" in capsys.readouterr().out


def _route(plan) -> list:
    """The library route a plan took: its pieces' primitives, or, drawn tight (smooth=True), the route's."""
    return (
        [r["primitive"] for r in plan.info["smoothed_from"]]
        if "smoothed_from" in plan.info
        else [p.primitive for p in plan.pieces]
    )


def test_the_same_and_nearby_queries_are_answered_from_the_library(learned, query, base, panda):
    path, lib, _, n0 = learned
    a, b, scene, _ = query
    for library in (lib, pg.Library.open(path, robot=panda)):  # as learned, and as a later process reads it
        plan = library.plan(a, b, scene)
        assert plan.ok and plan.method in ("library", "direct"), plan.method
        assert plan.certificate.passed
        assert any(isinstance(r, (int, np.integer)) and r >= n0 for r in _route(plan))
    d = np.random.default_rng(3).uniform(-1.0, 1.0, a.size) * 0.03
    lo, hi = lib.robot.position_lower + 0.01, lib.robot.position_upper - 0.01
    near = (np.clip(a + d, lo, hi), np.clip(b - d, lo, hi))
    assert not pg.Library.open(base, robot=panda).plan(*near, scene, fallback=False).ok  # before: no route
    plan = lib.plan(*near, scene, fallback=False)
    assert plan.ok and plan.method == "library" and plan.certificate.passed
    assert any(isinstance(r, (int, np.integer)) and r >= n0 for r in _route(plan))


def test_a_concurrent_reader_never_sees_half_a_learn(base, query, panda, tmp_path):
    a, b, scene, plan = query
    path = _copy(base, str(tmp_path))
    lib = pg.Library.open(path, robot=panda, writable=True)
    old = _state(LibraryData.open(path))
    seen, failures = [], []
    stop = threading.Event()

    def reader():
        while not stop.is_set():
            try:
                seen.append(_state(LibraryData.open(path)))
            except Exception as exc:  # noqa: BLE001 - a reader must never fail either
                failures.append(repr(exc))

    threads = [threading.Thread(target=reader, daemon=True) for _ in range(2)]
    for thread in threads:
        thread.start()
        time.sleep(0.005)
    snapshot = LibraryFile.open(path)  # and one reader holding its read transaction across the learn
    try:
        with snapshot.snapshot():
            before = snapshot.counts(), snapshot.digest()
            deadline = time.monotonic() + 30
            while not seen and time.monotonic() < deadline:
                time.sleep(0.01)
            added = lib.learn(plan, scene)
            assert (snapshot.counts(), snapshot.digest()) == before
        assert snapshot.counts()["primitives"] == before[0]["primitives"] + added
        assert snapshot.digest() == lib.digest
    finally:
        snapshot.close()
    n = len(seen)
    deadline = time.monotonic() + 30
    while len(seen) < n + 2 and time.monotonic() < deadline:  # at least one read begun after the commit
        time.sleep(0.01)
    stop.set()
    for thread in threads:
        thread.join(30)
    assert added >= 1 and not failures
    new = _state(lib)
    assert new != old and new[-1] and old[-1]
    assert all(s in (old, new) for s in seen), {s[4][:8] for s in seen}
    assert seen[0] == old and seen[-1] == new and len(seen) >= 4


def test_learning_on_a_read_only_library_touches_no_file(base, query, panda, tmp_path):
    a, b, scene, plan = query
    folder = str(tmp_path / "ro")
    path = _copy(base, folder)
    os.utime(path, ns=(1_000_000_000, 1_000_000_000))

    def files():
        out = {}
        for f in sorted(os.listdir(folder)):
            full = os.path.join(folder, f)
            with open(full, "rb") as fh:
                out[f] = (os.stat(full).st_mtime_ns, hashlib.sha256(fh.read()).hexdigest())
        return out

    before = files()
    lib = pg.Library.open(path, robot=panda)
    old_data, old_planner, old_digest = lib.data, lib.planner, lib.digest
    n0 = len(lib.primitives)
    added = lib.learn(plan, scene)
    assert added >= 1 and lib.learned == added and len(lib.primitives) == n0 + added
    assert lib.digest != old_digest
    # a query in flight keeps the pair it started with; the new one is swapped in whole
    assert lib.planner is not old_planner and lib.data is not old_data
    assert old_planner.library is old_data and len(old_data.primitives) == n0
    assert lib.planner.library is lib.data
    answer = lib.plan(a, b, scene)
    assert answer.ok and answer.method in ("library", "direct") and answer.certificate.passed
    del lib, old_planner, old_data
    assert files() == before  # bytes and mtime, and no WAL or other file left
    assert _file_digest(path) == old_digest and library_info(path)["learned"] == 0


def test_covered_and_uncertified_plans_are_not_learned(base, query, panda, tmp_path):
    a, b, scene, plan = query
    path = _copy(base, str(tmp_path))
    lib = pg.Library.open(path, robot=panda, writable=True)
    other = pg.Library.open(path, robot=panda, writable=True)  # another writer, loaded before the learn
    assert lib.learn(plan, scene) >= 1
    digest, count = lib.digest, len(lib.primitives)
    # the same answer again: the library alone now answers within 5 % of it
    assert lib.learn(plan, scene) == 0 and "covers" in plan.info["learn"]
    # the other writer finds the file changed, reloads it, and then finds the path covered too
    assert len(other.primitives) < count and other.learn(plan, scene) == 0 and "covers" in plan.info["learn"]
    assert len(other.primitives) == count and other.digest == digest
    answer = lib.plan(a, b, scene, learn=True)  # from the library: nothing to learn
    assert answer.method in ("library", "direct") and answer.info["learned"] == 0
    unchecked = lib.plan(a, b, scene, use_library=False, verify_plan=False, learn=True)
    assert unchecked.method.startswith("fallback") and unchecked.certificate is None
    assert unchecked.info["learned"] == 0 and "not certified" in unchecked.info["learn"]
    failed = lib.plan(a, b, scene, use_library=False, fallback=False, learn=True)
    assert not failed.ok and failed.info["learned"] == 0
    assert learned_primitives(plan)  # (it would have had primitives)
    assert lib.digest == digest and len(lib.primitives) == count and _file_digest(path) == digest


@pytest.mark.service
@pytest.mark.slow
def test_cli_plan_learn_and_service_learn(base, query, panda, tmp_path, capsys):
    from fastapi.testclient import TestClient

    from pathgraph.faces.service import create_app

    a, b, scene, _ = query
    path = _copy(base, str(tmp_path / "cli"))
    scene_file = str(tmp_path / "scene.json")
    with open(scene_file, "w") as f:
        json.dump(scene.to_dict(), f)
    joints = [",".join(repr(float(v)) for v in q) for q in (a, b)]
    out = str(tmp_path / "plan.json")
    assert (
        main(
            [
                "plan",
                "--library",
                path,
                "--start",
                joints[0],
                "--goal",
                joints[1],
                "--scene",
                scene_file,
                "--out",
                out,
                "--learn",
                "--timeout",  # the fallback has time on a loaded machine too
                "60",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    k = library_info(path)["learned"]
    assert text.startswith("fallback") and k >= 1 and f"learned {k} primitives" in text
    assert main(["info", path]) == 0 and f"learned {k})" in capsys.readouterr().out

    path = _copy(base, str(tmp_path / "service"))
    with TestClient(create_app(pg.Library.open(path, robot=panda, writable=True), learn=True)) as client:
        h0 = client.get("/health").json()
        body = {"start": a.tolist(), "goal": b.tolist(), "scene": scene.to_dict(), "timeout": 60.0}
        r = client.post("/plan", json=body)
        assert r.status_code == 200, r.text
        first = r.json()
        assert first["method"].startswith("fallback") and first["info"]["learned"] >= 1
        h1 = client.get("/health").json()
        assert h1["primitives"] == h0["primitives"] + first["info"]["learned"] and h1["library"] != h0["library"]
        info = client.get("/library").json()
        assert info["learned"] == first["info"]["learned"] and info["digest"] == h1["library"]
        assert info["primitives"] == h1["primitives"] and library_info(path)["digest"] == h1["library"]
        r = client.post("/plan", json=body)
        assert r.status_code == 200 and r.json()["method"] in ("library", "direct")
