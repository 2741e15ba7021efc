"""One wall-clock budget per query (PlanOptions.timeout) and the query pipeline's stage timings.

The HTTP cases reuse test_service's real-uvicorn server (its fixtures are imported below); the tiny-budget
cases run in a cluttered MotionBenchMaker scene where the query needs the RRTConnect fallback.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.faces import service
from pathgraph.faces.cli import main
from pathgraph.geometry.collision import make_checker
from pathgraph.geometry.problem import load_problems, mbm_robot
from planners.options import MAX_TIMEOUT, PlanOptions
from planners.planner import PlanOptions as ReExported
from planners.rrt import plan_rrt_connect
from planners.search import QueryGraph, SearchError, SearchStatus

from conftest import needs_mbm  # noqa: E402  (shared/ beside the checkout)
from test_service import client, configs, library, server  # noqa: F401  (the real-uvicorn fixtures)

BAD_TIMEOUTS = [0, -1, float("nan"), float("inf"), "abc", True, MAX_TIMEOUT * 2]
STAGES = {"warm", "resolve", "attach", "search", "time", "certify", "fallback", "other"}  # warm: waited for warm-up
SLACK = 0.3  # s a query may overrun its budget by (one stage)


@pytest.fixture(scope="module")
def mbm_case(mbm, tmp_path_factory):
    """(library, problem) for the MotionBenchMaker Panda: a small robot-only library and a box problem
    whose straight line collides (it needs the library or the fallback)."""
    robot = mbm_robot(mbm.parent)
    out = str(tmp_path_factory.mktemp("budget") / "mbm.db")
    build_library(robot, out, BuildOptions(primitives=100, seed=3, n_grid=30, resolution=0.05))
    lib = pg.Library.open(out, robot=robot)
    problem = load_problems(mbm / "box_panda", robot.joint_names, limit=1)[0]
    lib.planner.checker(problem.scene)  # this thread's checker for the scene, built once
    return lib, problem


def _certified_or_rejected(plan) -> bool:
    """A plan timed and put to the verifier: it passed, or was rejected by it (RRTConnect's random path may
    graze an obstacle between the smoother's samples; that is no budget matter)."""
    return plan.ok or (plan.certificate is not None and plan.reason.startswith("the verifier rejected"))


def _adds_up(plan, stall: float = 5e-3) -> None:
    """The timings add up and the named stages account for the time (all but 10 % and ``stall`` s)."""
    t = plan.timings
    assert set(t) - {"total"} <= STAGES, t
    parts = sum(v for k, v in t.items() if k != "total")
    assert abs(parts - t["total"]) <= max(0.01 * t["total"], 1e-3), t
    assert t["other"] <= 0.1 * t["total"] + stall, t
    assert all(v >= 0 for v in t.values()), t


# ----------------------------------------------------------------------------- options
def test_plan_options_are_validated():
    o = PlanOptions()
    assert (o.dt, o.goal_speed, o.timeout, o.fallback, o.max_expansions, o.learn) == (
        0.01,
        (0.0, 0.0),
        5.0,
        True,
        1000,
        False,
    )
    assert ReExported is PlanOptions and service.MAX_TIMEOUT == MAX_TIMEOUT
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.timeout = 1.0
    for bad in BAD_TIMEOUTS:
        with pytest.raises(pg.InputError, match="timeout"):
            PlanOptions(timeout=bad)
    assert PlanOptions(timeout=MAX_TIMEOUT).timeout == MAX_TIMEOUT
    for field, bad in (
        ("dt", 0),
        ("max_expansions", 0),
        ("max_expansions", 2.5),
        ("fallback", "yes"),
        ("learn", 1),
        ("goal_speed", (0.5, 0.1)),
    ):
        with pytest.raises(pg.InputError, match=field):
            PlanOptions(**{field: bad})
    with pytest.raises(pg.InputError, match="fallback_time"):
        PlanOptions.of(fallback_time=1.0)
    assert PlanOptions.of(PlanOptions(timeout=2.0), direct=False) == PlanOptions(timeout=2.0, direct=False)


@pytest.mark.slow
def test_bad_timeouts_in_python(library, configs):  # noqa: F811
    a, b = configs[0], configs[1]
    for bad in BAD_TIMEOUTS:
        with pytest.raises(pg.InputError, match="timeout"):
            library.plan(a, b, timeout=bad)
    with pytest.raises(pg.InputError, match="fallback_time"):
        library.plan(a, b, fallback_time=1.0)
    with pytest.raises(pg.InputError, match="options"):
        library.plan(a, b, options={"timeout": 1.0})
    plan = library.plan(a, b, options=PlanOptions(timeout=10.0, direct=False), fallback=False)
    assert plan.ok or plan.reason
    plan = library.plan(a, b)
    assert plan.ok, plan.reason
    for bad in BAD_TIMEOUTS:
        with pytest.raises(pg.InputError, match="timeout"):
            library.retarget(plan, 0.3 * plan.duration, configs[2], timeout=bad)


def _cli(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code


@pytest.mark.subprocess
@pytest.mark.slow
def test_bad_timeouts_on_the_cli(library, configs, tmp_path, capsys):  # noqa: F811
    fmt = lambda q: ",".join(f"{v:.12g}" for v in q)  # noqa: E731
    args = [
        "plan",
        "--library",
        library.path,
        f"--start={fmt(configs[0])}",
        f"--goal={fmt(configs[1])}",
        "--out",
        str(tmp_path / "plan.json"),
    ]
    for bad in ("0", "-1", "nan", "inf", "abc", "True", "1e9"):
        assert _cli(args + ["--timeout", bad]) == 2, bad
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "timeout" in err and "Traceback" not in err, err
    assert _cli(args + ["--timeout", "20"]) == 0
    assert json.loads((tmp_path / "plan.json").read_text())["certificate"]["passed"]
    r = subprocess.run([sys.executable, "-m", "pathgraph", *args, "--timeout", "nan"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "timeout" in r.stderr, r.stderr


@pytest.mark.slow
@pytest.mark.service
def test_bad_timeouts_over_http(client, configs):  # noqa: F811
    a, b = configs[0].tolist(), configs[1].tolist()
    for bad in (0, -1, "abc", True, MAX_TIMEOUT + 1, None):
        r = client.post("/plan", json={"start": a, "goal": b, "timeout": bad})
        assert r.status_code == 422, (bad, r.text)
        assert "timeout" in r.json()["detail"]["reason"]
    for token in ("NaN", "Infinity", "1e999"):
        raw = f'{{"start": {json.dumps(a)}, "goal": {json.dumps(b)}, "timeout": {token}}}'
        r = client.post("/plan", content=raw, headers={"content-type": "application/json"})
        assert r.status_code == 422 and "timeout" in r.json()["detail"]["reason"], r.text
    r = client.post("/plan", json={"start": a, "goal": b, "timeout": 20})
    assert r.status_code == 200, r.text
    body = r.json()
    plan_id, duration = body["plan_id"], body["duration"]
    for bad in (0, "abc", float(MAX_TIMEOUT) * 2):
        r = client.post(
            "/retarget", json={"plan_id": plan_id, "t": 0.3 * duration, "goal": configs[2].tolist(), "timeout": bad}
        )
        assert r.status_code == 422 and "timeout" in r.json()["detail"]["reason"], r.text
    r = client.post(
        "/retarget", json={"plan_id": plan_id, "t": 0.3 * duration, "goal": configs[2].tolist(), "timeout": 20.0}
    )
    assert r.status_code == 200, r.text


# ----------------------------------------------------------------------------- the budget
@pytest.mark.slow
@needs_mbm
def test_tiny_budget_is_answered_within_the_budget(mbm_case):
    """A 20 or 50 ms budget: a no-plan answer saying so, or a certified plan, within the budget either way."""
    lib, p = mbm_case
    full = lib.plan(p.start, p.goal, p.scene, direct=False, use_library=False)  # the query needs the fallback
    assert full.method == "fallback (RRTConnect)" and _certified_or_rejected(full), full.reason
    for options in ({}, {"use_library": False}, {"direct": False}):
        for timeout in (0.02, 0.05):
            t = time.perf_counter()
            plan = lib.plan(p.start, p.goal, p.scene, timeout=timeout, **options)
            elapsed = time.perf_counter() - t
            assert elapsed <= timeout + SLACK and plan.timings["total"] <= timeout + SLACK, (elapsed, plan.timings)
            # a 20-50 ms plan in a loaded run: the process descheduled once between two stages (8 and 14 ms
            # seen, the stages' own gaps are ~0.1 ms) is no stage missing
            _adds_up(plan, stall=0.02)
            if plan.ok:  # the compiled fallback can answer in tens of milliseconds: certified, in the budget
                assert plan.certificate.passed, (options, timeout)
                continue
            assert f"within the {timeout:g} s budget" in plan.reason, plan.reason
            assert plan.info.get("out_of_time") is True


@needs_mbm
def test_the_fallback_gets_what_is_left_of_the_budget(mbm_case):
    """RRTConnect's time limit is the budget left (less a reserve), not a fixed second: a failure says
    after how long it gave up; a budget that suffices gives a certified fallback plan."""
    lib, p = mbm_case
    plan = lib.plan(p.start, p.goal, p.scene, use_library=False, timeout=0.01)
    if plan.ok:  # RRTConnect on the sphere kernels (and warm pair tables) can solve it that fast: in budget
        assert plan.timings["total"] <= 0.01 + SLACK and _certified_or_rejected(plan), plan.reason
    else:
        assert "within the 0.01 s budget" in plan.reason, plan.reason
        if "RRTConnect found no path within" in plan.reason:
            limit = float(plan.reason.split("found no path within ")[1].split(" s")[0])
            assert 0.001 <= limit < 0.01
    plan = lib.plan(p.start, p.goal, p.scene, use_library=False, timeout=30.0)
    assert plan.method == "fallback (RRTConnect)" and _certified_or_rejected(plan), plan.reason
    assert plan.timings["total"] <= 30.0 + SLACK


@pytest.mark.slow
@needs_mbm
def test_a_fallback_curve_grazing_between_samples_is_smoothed_finer(mbm, tmp_path_factory):
    """bookshelf_small 0073 by the fallback alone: the compiled RRTConnect's path (seed 1), smoothed against
    samples 0.02 rad apart, grazes the shelf between them — dense coal finds it, and so does the certificate;
    its own segments graze at FALLBACK_REFINE x closer samples too, so RRTConnect searches again at that
    resolution, and the path it finds, smoothed there, is certified."""
    from planners.planner import FALLBACK_REFINE
    from planners.rrt import rrt_connect, smooth_path

    robot = mbm_robot(mbm.parent)
    out = str(tmp_path_factory.mktemp("graze") / "lib.db")
    build_library(robot, out, BuildOptions(primitives=30, seed=3, n_grid=30))
    lib = pg.Library.open(out, robot=robot)
    res = lib.planner.resolution
    p = load_problems(mbm / "bookshelf_small_panda", robot.joint_names)[72]
    assert p.name.endswith("0073")
    w = rrt_connect(robot, make_checker(robot, p.scene, backend="spheres"), p.start, p.goal, resolution=res)
    curve, _ = smooth_path(w, make_checker(robot, p.scene, backend="spheres"), res)
    coal = make_checker(robot, p.scene)
    assert coal.path_valid(curve, res) and not coal.valid_many(curve(np.linspace(0, 1, 20001))).all()
    fine = res / FALLBACK_REFINE
    assert (
        not make_checker(robot, p.scene, backend="spheres")
        .paths_valid([pg.LinearPath(a, b) for a, b in zip(w[:-1], w[1:])], fine)
        .all()
    )  # the waypoints themselves graze at the finer samples: smoothing them again cannot help
    plan = lib.plan(p.start, p.goal, p.scene, use_library=False, direct=False, timeout=10)
    assert plan.ok and plan.certificate.passed, plan.reason
    assert plan.info["fallback_resolution"] == fine
    assert coal.valid_many(plan.trajectory.q).all()


@pytest.mark.slow
@needs_mbm
def test_a_fallback_path_that_cannot_be_certified_is_searched_again_with_the_next_seed(mbm, tmp_path_factory):
    """bookshelf_small 0072 by the fallback alone: RRTConnect's path (seed 1) has a segment that passes
    within 0.1 mm of a can (the verifier's own distance: below the certificate's floor, so no smoothing of
    it can be certified, at any resolution); the fallback searches again with seed 2 and that plan is
    certified and free on coal's dense samples."""
    from planners.rrt import DEFAULT_SEED, rrt_connect
    from pathgraph.plans.verify import verifier_checker

    robot = mbm_robot(mbm.parent)
    out = str(tmp_path_factory.mktemp("seed") / "lib.db")
    build_library(robot, out, BuildOptions(primitives=30, seed=3, n_grid=30))
    lib = pg.Library.open(out, robot=robot)
    p = load_problems(mbm / "bookshelf_small_panda", robot.joint_names)[71]
    assert p.name.endswith("0072")
    spheres = make_checker(robot, p.scene, backend="spheres")
    w = rrt_connect(robot, spheres, p.start, p.goal, resolution=lib.planner.resolution, seed=DEFAULT_SEED)
    near = verifier_checker(robot, p.scene)
    closest = min(
        near.clearance_many(a + np.linspace(0, 1, 2001)[:, None] * (b - a))[0].min() for a, b in zip(w[:-1], w[1:])
    )
    assert 0 < closest < 1e-4
    plan = lib.plan(p.start, p.goal, p.scene, use_library=False, direct=False, timeout=10)
    assert plan.ok and plan.certificate.passed, plan.reason
    assert plan.info["fallback_seed"] == DEFAULT_SEED + 1
    assert make_checker(robot, p.scene).valid_many(plan.motion.state(np.linspace(0, plan.duration, 4001))[0]).all()


@needs_mbm
def test_rrt_connect_keeps_to_its_deadline(mbm_case):
    lib, p = mbm_case
    checker = make_checker(lib.robot, p.scene)
    with pytest.raises(pg.InfeasibleError, match=r"RRTConnect found no path within 0\.0001 s"):
        plan_rrt_connect(lib.robot, checker, p.start, p.goal, time_limit=1e-4)
    try:  # the deadline has passed: no simplification, no repairs
        res = plan_rrt_connect(
            lib.robot, checker, p.start, p.goal, time_limit=5.0, seed=1, deadline=time.perf_counter()
        )
    except pg.InfeasibleError as exc:
        assert "no time is left" in str(exc)
    else:
        assert res.simplify_time < 0.01 and res.repaired == 0


# ----------------------------------------------------------------------------- timings
@pytest.mark.slow
def test_timings_add_up_for_direct_library_and_retarget_plans(library, configs):  # noqa: F811
    direct = library.plan(configs[0], configs[1])
    assert direct.ok and direct.method == "direct", direct.reason
    _adds_up(direct)
    assert {"resolve", "attach", "time", "certify"} <= set(direct.timings)
    routed = None
    for a, b in zip(configs[2:12], configs[12:22]):
        plan = library.plan(a, b, direct=False, fallback=False)
        _adds_up(plan)
        if plan.ok and plan.method == "library":
            routed = plan
            break
    assert routed is not None, "no library route in ten queries"
    assert {"resolve", "attach", "search", "time", "certify"} <= set(routed.timings)
    new = library.retarget(direct, 0.4 * direct.duration, configs[2])
    assert new.ok, new.reason
    _adds_up(new)
    empty = library.plan(configs[0], configs[0])
    assert empty.method == "empty"
    _adds_up(empty)


def test_retarget_keeps_to_the_budget(library, configs):  # noqa: F811
    plan = library.plan(configs[0], configs[1])
    t = 0.4 * plan.duration
    stop = library.retarget(plan, t, configs[2], use_library=False)  # no route at speed: stop, then go
    assert stop.ok and stop.method.startswith("stop, then "), stop.reason
    np.testing.assert_allclose(stop.trajectory.q[0], plan.state(t)[0], atol=1e-9)
    _adds_up(stop)
    tiny = library.retarget(plan, t, configs[2], timeout=0.005)
    assert not tiny.ok and "within the 0.005 s budget" in tiny.reason, tiny.reason
    assert tiny.timings["total"] <= 0.005 + SLACK
    _adds_up(tiny)


@needs_mbm
def test_timings_add_up_for_a_fallback_plan(mbm_case):
    lib, p = mbm_case
    plan = lib.plan(p.start, p.goal, p.scene, use_library=False)
    assert plan.method == "fallback (RRTConnect)" and _certified_or_rejected(plan), plan.reason
    assert plan.timings["fallback"] > 0 and plan.timings["certify"] > 0
    _adds_up(plan)
    plan = lib.plan(p.start, p.goal, p.scene, timeout=0.5)  # library first, then the fallback
    _adds_up(plan)


# ----------------------------------------------------------------------------- the search's status
def test_search_says_why_it_found_no_route(library):  # noqa: F811
    search = library.planner.search
    starts = sorted(n for n in search.graph if n[1] == 0.0)
    goals = sorted(n for n in search.graph if n[1] == 1.0)
    found = None
    for s, g in zip(starts, reversed(goals)):
        try:
            found = (s, g, search.search(s, g))
            break
        except SearchError as exc:
            assert isinstance(exc, pg.InfeasibleError) and exc.status is not SearchStatus.FOUND
    assert found is not None
    s, g, plan = found
    assert plan.status is SearchStatus.FOUND
    with pytest.raises(SearchError) as info:
        search.search(s, g, max_expansions=1)
    assert info.value.status is SearchStatus.EXPANSION_LIMIT and info.value.expanded == 1
    with pytest.raises(SearchError) as info:
        search.search(s, g, deadline=time.perf_counter() - 1.0)
    assert info.value.status is SearchStatus.TIMEOUT
    qg = QueryGraph(search.graph, blocked=set(range(len(library.primitives))))
    with pytest.raises(SearchError, match="no route") as info:
        search.search(s, g, qg=qg)
    assert info.value.status is SearchStatus.EXHAUSTED
    assert math.isfinite(plan.duration) and plan.duration > 0
