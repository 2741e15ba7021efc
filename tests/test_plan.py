"""Planning queries end to end: attachment, scenes at query time, certificates, retargeting, fallback, CLI.

Independent checks: the plan's trajectory re-checked for collision with the other collision library
(python-fcl), torques recomputed here with pinocchio's rnea, the verifier shown to reject tampered motions,
and the aba closed loop driven by the plan's feedforward torques.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.geometry.collision import make_checker
from pathgraph.library.graph import QueryPrimitive, primitive_name
from pathgraph.plans.plan import Motion, Piece
from pathgraph.geometry.scene import Obstacle, Scene
from pathgraph.plans.verify import verify
from planners.planner import FIRST_MARGIN


@pytest.fixture(scope="module")
def lib(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("plan") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=300, seed=4, n_grid=40), robot_name="panda")
    return pg.Library.open(out)


@pytest.fixture(scope="module")
def configs(panda):
    rng = np.random.default_rng(7)
    chk = make_checker(panda)
    out = []
    while len(out) < 12:
        q = rng.uniform(panda.position_lower, panda.position_upper)
        if chk.is_valid(q):
            out.append(q)
    return out


def _check_plan(plan, robot, start, goal, scene=None):
    assert plan.ok, plan.reason
    assert plan.certificate.passed
    tr = plan.trajectory
    assert tr.t[0] == 0.0 and tr.t[-1] == pytest.approx(plan.duration, abs=1e-12)
    assert np.all(np.diff(tr.t) <= plan.dt + 1e-12)
    np.testing.assert_allclose(tr.q[0], start, atol=1e-9)
    np.testing.assert_allclose(tr.q[-1], goal, atol=1e-9)  # ends exactly at the goal
    np.testing.assert_allclose(tr.dq[-1], 0.0, atol=1e-6)
    # torques recomputed here, with pinocchio directly, between the samples too
    t = np.linspace(0, plan.duration, 2000)
    q, dq, ddq = plan.motion.state(t)
    data = robot.model.createData()
    tau = np.array([pin.rnea(robot.model, data, q[k], dq[k], ddq[k]) for k in range(t.size)])
    assert np.max(np.abs(tau) / robot.torque_limit) <= 1.0 + 1e-6
    assert np.max(np.abs(dq) / robot.velocity_limit) <= 1.0 + 1e-6
    # collision re-checked with the other library (FCL) along the executed motion
    fcl = make_checker(robot, scene, backend="fcl")
    assert fcl.valid_many(q[::4]).all()


@pytest.mark.slow
def test_plans_are_certified_and_end_at_the_goal(lib, panda, configs):
    for a, b in zip(configs[:4], configs[4:8]):
        plan = lib.plan(a, b)
        _check_plan(plan, panda, a, b)
        assert plan.method in ("direct", "library")


@pytest.mark.slow
def test_library_route_switches_at_speed(lib, panda, configs):
    """Without the direct primitive the plan goes through the library; at-speed switches make it faster
    than stopping at every switch of the same route (the switched route itself: smooth=False)."""
    found = 0
    for a, b in zip(configs[:6], configs[6:12]):
        plan = lib.plan(a, b, direct=False, fallback=False, smooth=False)
        if not plan.ok:
            continue
        _check_plan(plan, panda, a, b)
        assert plan.method == "library" and len(plan.pieces) >= 2
        for p, nxt in zip(plan.pieces[:-1], plan.pieces[1:]):  # continuity of ṡ mapping at switches
            expected = 0.0 if nxt.entry == "stop" else nxt.ratio * p.profile.sd[-1]
            assert nxt.profile.sd[0] == pytest.approx(expected, rel=1e-6, abs=1e-9)
        found += 1
    assert found >= 3


class _Faster:
    """The same motion run ``k`` times faster (q̇ x k, q̈ x k²): what a tampered timing looks like."""

    def __init__(self, motion, k):
        self.m, self.k, self.duration = motion, k, motion.duration / k

    def state(self, t):
        q, dq, ddq = self.m.state(np.asarray(t, float) * self.k)
        return q, dq * self.k, ddq * self.k**2

    def joins(self):
        return [(t / self.k, qa, va * self.k, qb, vb * self.k) for t, qa, va, qb, vb in self.m.joins()]


def test_verifier_rejects_tampered_motions(lib, panda, configs):
    plan = lib.plan(configs[0], configs[1])
    assert plan.certificate.passed
    cert = verify(panda, _Faster(plan.motion, 1.5), start=configs[0], goal=configs[1])
    assert not cert.passed and ("torque" in cert.reason or "velocity" in cert.reason)
    # an obstacle on the motion: the collision check fails
    mid = plan.state(plan.duration / 2)[0]
    p = panda.frame_position(mid)[0]
    scene = Scene([Obstacle("blocker", "box", (0.2, 0.2, 0.2), tuple(p))])
    cert = verify(panda, plan.motion, scene=scene)
    assert not cert.passed and "collision" in cert.reason
    # a jump between pieces
    if len(plan.pieces) == 1:
        first = plan.pieces[0]
        jumped = (first, Piece("x", pg.LinearPath(configs[2], configs[3]), first.profile, first.duration, "stop", None))
        cert = verify(panda, Motion(jumped))
        assert not cert.passed and not cert.checks["continuity_q"]["passed"]


def test_scene_at_query_time(lib, panda, configs):
    """An obstacle on the direct motion: the plan for the new scene avoids it; the robot-only library
    serves it through lazy validation, cached per scene."""
    a, b = configs[0], configs[1]
    free = lib.plan(a, b)
    mid = free.state(free.duration / 2)[0]
    p = panda.frame_position(mid)[0]
    scene = Scene([Obstacle("ball", "sphere", (0.08,), tuple(p))])
    plan = lib.plan(a, b, scene)
    if plan.ok:
        _check_plan(plan, panda, a, b, scene)
        assert plan.route != free.route
    else:
        assert plan.reason
    assert lib.planner.validity(scene)  # validated lazily and cached for the scene


def test_retarget_continues_without_stopping(lib, panda, configs):
    a, b, c = configs[0], configs[1], configs[2]
    plan = lib.plan(a, b)
    t = plan.duration * 0.4
    q, dq, *_ = plan.state(t)
    new = lib.retarget(plan, t, c)
    assert new.ok, new.reason
    np.testing.assert_allclose(new.trajectory.q[0], q, atol=1e-9)
    np.testing.assert_allclose(new.trajectory.dq[0], dq, atol=1e-6)  # moving: no stop at t
    assert np.linalg.norm(new.trajectory.dq[0]) > 1e-3
    np.testing.assert_allclose(new.trajectory.q[-1], c, atol=1e-9)
    assert new.certificate.passed


def test_attach_at_speed_leaves_out_what_the_speed_cannot_enter(lib, panda, configs):
    """A moving start (retarget) attaches only the primitives the robot can switch onto at its speed: each
    one left out cannot be timed from that speed (the exact pass, time-optimal to its end at any speed), and
    each one kept can — at a tenth of the plan's speed there, at its speed and at three times it."""
    from planners.attach import START, attach
    from planners.search import QueryGraph, RouteStep
    from pathgraph.library.switching import tangent_ratio

    planner = lib.planner
    plan = lib.plan(configs[0], configs[1])
    _, _, _, k, s, sd = plan.state(0.4 * plan.duration)
    path = plan.pieces[k].path
    q0, dq0 = path(s), path(s, 1)
    dropped = kept_any = 0
    for speed in (0.1 * sd, sd, 3.0 * sd):
        graphs = []
        for at_speed in (0.0, speed):
            qg = QueryGraph(planner.library)
            attach(qg, planner.library, panda, planner.index, q0, configs[2], planner.attach_k, start_dq=dq0,
                   goal_side=False, at_speed=at_speed)  # fmt: skip
            graphs.append(qg)
        every, kept = graphs
        assert set(kept.paths) <= set(every.paths)
        for name, (curve, _) in every.paths.items():
            ratio = tangent_ratio(dq0, curve(0.0, 1))
            route = (RouteStep(name, 0.0, 1.0, ratio),)
            timed = planner.search.exact(route, speed, every, 0.0, (0.0, np.inf))
            assert (timed is not None) == (name in kept.paths), (name, speed)
            dropped += name not in kept.paths
        assert all(v[0] in kept.paths for v, _ in kept.extra.get(START, ()))
        kept_any += len(kept.paths)
    assert dropped > 0 and kept_any > 0


def test_fallback_rrtconnect(lib, panda, configs):
    """The RRTConnect fallback (forced: library off) still gives a certified plan, saying how it was found;
    without the fallback the same query has no plan."""
    a, b = configs[3], configs[4]
    mid = 0.5 * (a + b)
    scene = Scene([Obstacle("ball", "sphere", (0.05,), tuple(panda.frame_position(mid)[0]))])
    plan = lib.plan(a, b, scene, use_library=False)
    _check_plan(plan, panda, a, b, scene)
    assert plan.method == "fallback (RRTConnect)"
    plan = lib.plan(a, b, scene, use_library=False, fallback=False)
    assert not plan.ok and plan.reason


def test_empty_plan_and_bad_input(lib, configs, panda):
    plan = lib.plan(configs[0], configs[0])
    assert plan.ok and plan.method == "empty" and plan.duration == 0.0 and len(plan.trajectory.t) == 1
    with pytest.raises(pg.InputError, match="7"):
        lib.plan(configs[0][:3], configs[1])
    with pytest.raises(pg.InputError, match="dt"):
        lib.plan(configs[0], configs[1], dt=0)
    bad = configs[0].copy()
    bad[0] = panda.position_upper[0] + 1
    with pytest.raises(pg.InputError, match="outside the limits"):
        lib.plan(bad, configs[1])
    with pytest.raises(pg.InputError, match="retarget"):
        lib.retarget(None, 0.0, configs[1])


def test_json_csv_and_pose_goal(lib, panda, configs, tmp_path):
    a, b = configs[0], configs[1]
    plan = lib.plan(a, b)
    d = plan.to_json()
    json.dumps(d)
    assert d["joint_names"] == list(panda.joint_names)
    pt = d["points"][-1]
    assert set(pt) == {"time_from_start", "positions", "velocities", "accelerations", "effort"}
    np.testing.assert_allclose(pt["positions"], b, atol=1e-9)
    assert d["certificate"]["passed"] and d["route"]
    text = plan.to_csv(tmp_path / "p.csv")
    rows = list(csv.reader(text.splitlines()))
    assert len(rows) == len(plan.trajectory.t) + 1 and len(rows[0]) == 1 + 4 * panda.dof
    # goal as an end-effector pose (IK)
    data = panda.model.createData()
    pin.framesForwardKinematics(panda.model, data, b)
    M = data.oMf[panda.model.getFrameId(panda.ee_frame)]
    quat = pin.Quaternion(M.rotation).coeffs()  # x, y, z, w
    plan = lib.plan(a, {"frame": panda.ee_frame, "position": M.translation.tolist(), "quaternion": quat.tolist()})
    assert plan.ok, plan.reason
    pin.framesForwardKinematics(panda.model, data, plan.trajectory.q[-1])
    assert np.linalg.norm(data.oMf[panda.model.getFrameId(panda.ee_frame)].translation - M.translation) < 1e-3


@pytest.mark.subprocess
@pytest.mark.slow
def test_cli_plan(lib, configs, tmp_path):
    a, b = configs[0], configs[1]
    fmt = lambda q: ",".join(f"{v:.12g}" for v in q)  # noqa: E731
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pathgraph",
            "plan",
            "--library",
            lib.path,
            "--start",
            fmt(a),
            "--goal",
            fmt(b),
            "--out",
            str(out),
            "--plot",
            str(png),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["certificate"]["passed"] and png.stat().st_size > 10000
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pathgraph",
            "plan",
            "--library",
            lib.path,
            "--start",
            "1,2,x",
            "--goal",
            fmt(b),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pathgraph",
            "plan",
            "--library",
            str(tmp_path / "none.db"),
            "--start",
            fmt(a),
            "--goal",
            fmt(b),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1


def test_goal_within_a_speed_interval(lib, panda, configs):
    """A goal interval of path speed: the plan arrives at the goal moving, with ṡ inside the interval."""
    a, b = configs[0], configs[1]
    plan = lib.plan(a, b, goal_speed=(0.2, 0.3), fallback=False)
    assert plan.ok, plan.reason
    last = plan.pieces[-1]
    assert 0.2 - 1e-9 <= last.profile.sd[-1] <= 0.3 + 1e-9
    np.testing.assert_allclose(plan.trajectory.q[-1], b, atol=1e-9)
    np.testing.assert_allclose(plan.trajectory.dq[-1], last.path(1.0, 1) * last.profile.sd[-1], rtol=1e-9)
    with pytest.raises(pg.InputError, match="goal_speed"):
        lib.plan(a, b, goal_speed=(0.5, 0.1))


@pytest.mark.slow
def test_smoothed_library_route_is_no_slower_and_certified(lib, panda, configs):
    """smooth=True (the default) draws the library's route tight in the scene and keeps the faster of the
    two certified plans: never slower than the switched route itself."""
    tightened = 0
    for a, b in zip(configs[:6], configs[6:12]):
        route = lib.plan(a, b, direct=False, fallback=False, smooth=False)
        plan = lib.plan(a, b, direct=False, fallback=False)
        if not route.ok:
            continue
        assert plan.ok and plan.method == "library" and plan.certificate.passed
        _check_plan(plan, panda, a, b)
        assert plan.duration <= route.duration * (1 + 1e-9)
        if "smoothed_from" in plan.info:
            tightened += 1
            # the route's time-optimal duration at the first margin (its certified plan may need a larger one)
            first = lib.planner.route_duration(route, margin=FIRST_MARGIN)
            assert plan.info["route_duration"] == pytest.approx(first, rel=1e-9)
            assert plan.duration < plan.info["route_duration"] <= route.duration * (1 + 1e-9)
            assert [s["primitive"] for s in plan.info["smoothed_from"]] == [p.primitive for p in route.pieces]
    assert tightened >= 1


def test_scene_files_are_parsed_once(lib, panda, configs, tmp_path):
    """A scene given as a file is recognised by path, size, mtime and inode before any parse: the same
    Scene (and checker) serves later queries; a changed file is parsed again."""
    import os

    f = tmp_path / "scene.json"
    Scene([Obstacle("far", "box", (0.1, 0.1, 0.1), (1.5, 1.5, 1.5))]).to_file(f)
    first = lib.planner.scene(str(f))
    assert lib.planner.scene(str(f)) is first
    assert lib.planner.checker(first) is lib.planner.checker(lib.planner.scene(str(f)))
    plan = lib.plan(configs[0], configs[1], str(f))
    assert plan.ok and plan.timings["resolve"] >= 0
    Scene([Obstacle("far", "box", (0.1, 0.1, 0.2), (1.5, 1.5, 1.5))]).to_file(f)
    st = os.stat(f)
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # a new mtime even on coarse clocks
    second = lib.planner.scene(str(f))
    assert second is not first and second.digest() != first.digest()
    with pytest.raises(pg.InputError):
        lib.planner.scene(str(tmp_path / "missing.json"))


@pytest.mark.parametrize(
    "primitive, name",
    [
        (QueryPrimitive("current"), "current"),
        (QueryPrimitive("direct-curve", tag="now-"), "now-direct-curve"),
        (QueryPrimitive("start-line", 3, tag="now-"), "now-start-line-3"),
        (QueryPrimitive("goal", 7), "goal-7"),
        (QueryPrimitive("approach", 4, retreat=1), "approach1-4"),
        (QueryPrimitive("approach-in", retreat=1), "approach1-in"),
        (QueryPrimitive("goal-on-library"), "goal-on-library"),
        (QueryPrimitive("start-bridge", 5), "start-bridge-5"),
        (QueryPrimitive("fallback", 2), "fallback-2"),
    ],
)
def test_query_primitives_are_written_by_name(primitive, name):
    """A primitive made for the query is a QueryPrimitive in memory and its name in a plan's JSON; a
    library primitive stays its id."""
    assert str(primitive) == name and primitive_name(primitive) == name and primitive_name(12) == 12
    assert primitive == QueryPrimitive(primitive.role, primitive.index, primitive.retreat, primitive.tag)
    assert len({primitive, QueryPrimitive(primitive.role, primitive.index, primitive.retreat, primitive.tag)}) == 1


def test_a_bridge_that_failed_is_not_tried_again(small_library, panda, monkeypatch):
    """planners/attach.py bridge: an attempt that finds no bridge is added to the query's ``failed`` set, and
    a second call (the planner's goal bridge after the search, on the same k nearest) does not run it again —
    RRTConnect is seeded, so it would fail the same way (bookshelf_small 0054 spent 0.3 s repeating three)."""
    import planners.rrt as rrt
    from planners.attach import bridge
    from planners.search import QueryGraph

    lib = pg.Library.open(small_library)
    planner = lib.planner
    tried = []
    real = rrt.rrt_connect

    def spy(robot, checker, a, b, **kw):
        tried.append(tuple(np.round(a, 9)))
        return real(robot, checker, a, b, **kw)

    monkeypatch.setattr(rrt, "rrt_connect", spy)
    checker = make_checker(panda, Scene.empty(), backend="spheres")
    q = np.array(panda.position_upper, dtype=float)  # at every upper limit: RRTConnect refuses it at once
    q[3] = panda.position_lower[3]
    assert not checker.is_valid(q)
    failed: set = set()
    args = (QueryGraph(lib.planner.library), planner.library, panda, planner.index, checker, q, "goal")
    assert bridge(*args, k=3, time_limit=0.05, failed=failed) == {}
    assert len(tried) == 3 and len(failed) == 3 and all(side == "goal" for side, _ in failed)
    assert bridge(*args, k=3, time_limit=0.05, failed=failed) == {}
    assert len(tried) == 3  # the same three: none run again
    assert bridge(*args, k=4, time_limit=0.05, failed=failed) == {}
    assert len(tried) == 4 and len(failed) == 4  # the fourth nearest is new
