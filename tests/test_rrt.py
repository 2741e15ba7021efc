"""RRTConnect on MotionBenchMaker box problems (real OMPL, coal), smoothing, and the peer pipeline."""

from __future__ import annotations

import time

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pathgraph import InfeasibleError, InputError, LinearPath, PiecewisePath, SplinePath
from pathgraph.geometry.collision import make_checker
from pathgraph.geometry.problem import load_problems, mbm_robot
from planners.rrt import OutOfTime, plan_rrt_connect, polyline, rrt_connect, smooth_path

from conftest import MBM, needs_mbm, shared_path  # noqa: E402  (shared/ beside the checkout)

pytestmark = needs_mbm

RES = 0.01


def _load_pipeline():
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "pipeline.py"
    spec = importlib.util.spec_from_file_location("benchmarks_pipeline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def robot():
    return mbm_robot(shared_path("data", "motionbenchmaker"))


@pytest.fixture(scope="module")
def box(robot):
    """(problem, checker) of box_panda 0001-0002."""
    return [(p, make_checker(robot, p.scene)) for p in load_problems(MBM / "box_panda", robot.joint_names, limit=2)]


@pytest.fixture(scope="module")
def solved(robot, box):
    """RRTConnect results (seed 1) on the box problems."""
    return [plan_rrt_connect(robot, c, p.start, p.goal, time_limit=5.0, seed=1) for p, c in box]


def _dense_segments_valid(checker, w, step):
    """Every segment sampled every ``step`` rad (max over joints), independently of path_valid."""
    for a, b in zip(w[:-1], w[1:]):
        n = max(2, int(np.ceil(np.abs(b - a).max() / step)) + 1)
        if not checker.valid_many(a + np.linspace(0, 1, n)[:, None] * (b - a)).all():
            return False
    return True


@pytest.mark.parametrize("k", [0, 1])
def test_rrt_connect_solves_box(box, solved, k):
    (p, checker), res = box[k], solved[k]
    w = res.waypoints
    assert w.ndim == 2 and w.shape[1] == 7 and len(w) >= 2
    np.testing.assert_array_equal(w[0], p.start)
    np.testing.assert_array_equal(w[-1], p.goal)
    assert checker.valid_many(w).all()
    for a, b in zip(w[:-1], w[1:]):
        assert checker.path_valid(LinearPath(a, b), RES)
    assert _dense_segments_valid(checker, w, RES / 2)
    assert not checker.path_valid(LinearPath(p.start, p.goal), RES)  # the problem is not trivial
    assert res.solve_time > 0 and res.simplify_time > 0
    assert len(w) <= len(res.raw) + 40  # simplification ran
    assert polyline(w).length() <= polyline(res.raw).length() + 1e-9


def test_compiled_rrt_connect_on_the_spheres_backend(robot):
    """On the spheres backend RRTConnect runs compiled (planners/connect.py): its tree path and the shortened
    one start and end exactly, and every segment is free on coal's exact geometry sampled every RES / 2
    (independently of path_valid and of the sphere model); the same seed gives the same path."""
    from planners import connect

    probs = load_problems(MBM / "box_panda", robot.joint_names, limit=3)
    hard = 0
    for p in probs:
        spheres, coal = make_checker(robot, p.scene, backend="spheres"), make_checker(robot, p.scene)
        r = plan_rrt_connect(robot, spheres, p.start, p.goal, time_limit=5.0, seed=3)
        for w in (r.raw, r.waypoints):
            np.testing.assert_array_equal(w[0], p.start)
            np.testing.assert_array_equal(w[-1], p.goal)
            assert _dense_segments_valid(coal, w, RES / 2), p.name
        assert polyline(r.waypoints).length() <= polyline(r.raw).length() + 1e-9
        hard += not coal.path_valid(LinearPath(p.start, p.goal), RES)
        raw, nodes = connect.connect(spheres, p.start, p.goal, 5.0, connect.EXPLORE * RES, seed=3)
        keep = np.r_[True, np.abs(np.diff(raw, axis=0)).max(axis=1) > 1e-12]  # the trees meet at one node
        np.testing.assert_array_equal(raw[keep], r.raw)  # the planner's search, seeded: the same tree path
        assert nodes >= len(raw)
    assert hard >= 1  # not only straight lines


def test_searches_side_by_side_are_deterministic_and_free(robot):
    """connect(searches=2): two searches in lockstep rounds on two threads, the first path of a round taken in
    the searches' order. The same seed gives the same path; every segment is free on coal's geometry sampled
    every RES / 2; a query the first search solves alone (its solo rounds) gets the single search's path, and on
    a shelf instance where RRTConnect takes hundreds of iterations the second search wins for some seeds (its
    path is not the single search's) — so both run — and their threads end with the call. Paths are checked
    as the planner checks them (segments failing at RES cut from the trees)."""
    import threading

    from planners import connect, rrt

    p = load_problems(MBM / "bookshelf_small_panda", robot.joint_names)[53]
    spheres, coal = make_checker(robot, p.scene, backend="spheres"), make_checker(robot, p.scene)
    res, other = connect.EXPLORE * RES, 0
    searching = lambda: [t for t in threading.enumerate() if t.name.startswith("pathgraph-search")]  # noqa: E731
    check = lambda w: rrt._bad_segments(spheres, w, RES)  # noqa: E731  (the planner's: cut, and go on)
    for seed in range(1, 7):
        single, n1 = connect.connect(spheres, p.start, p.goal, 10.0, res, seed, check, searches=1)
        pair, n2 = connect.connect(spheres, p.start, p.goal, 10.0, res, seed, check, searches=2)
        again, _ = connect.connect(spheres, p.start, p.goal, 10.0, res, seed, check, searches=2)
        np.testing.assert_array_equal(pair, again)
        assert _dense_segments_valid(coal, pair, RES / 2)
        other += pair.shape != single.shape or not np.array_equal(pair, single)
    assert other >= 1
    assert not searching()  # the searches' threads end with the call
    easy = load_problems(MBM / "box_panda", robot.joint_names, limit=1)[0]
    spheres = make_checker(robot, easy.scene, backend="spheres")
    single, n1 = connect.connect(spheres, easy.start, easy.goal, 5.0, res, seed=1, searches=1)
    pair, n2 = connect.connect(spheres, easy.start, easy.goal, 5.0, res, seed=1, searches=2)
    if n1 <= 16 + 32 + 64:  # found within the solo rounds' iterations: nothing else ran
        np.testing.assert_array_equal(pair, single)


def test_a_coarse_path_through_a_gap_has_its_edge_cut_and_the_search_goes_on(robot):
    """The compiled trees grow at EXPLORE times the resolution; where their path has a segment that collides
    between those samples (bookshelf_small 0054, seed 1: its last segment, into the shelf, fails at 0.02 rad),
    that edge is cut from its tree and the search goes on: every segment of what it returns is free at the
    resolution."""
    from planners import connect, rrt

    p = load_problems(MBM / "bookshelf_small_panda", robot.joint_names)[53]
    checker, res = make_checker(robot, p.scene, backend="spheres"), 0.02
    coarse, _ = connect.connect(checker, p.start, p.goal, 5.0, connect.EXPLORE * res, seed=1)
    segments = [LinearPath(a, b) for a, b in zip(coarse[:-1], coarse[1:])]
    assert not checker.paths_valid(segments, res).all()  # the coarse search's path collides between samples
    raw, _, _, _ = rrt._solve(robot, checker, p.start, p.goal, 10.0, res, False, 1.0, seed=1)
    assert raw is not None
    assert all(checker.path_valid(LinearPath(a, b), res) for a, b in zip(raw[:-1], raw[1:]))


def test_compiled_lines_and_shortcuts_agree_with_path_valid(robot):
    """The compiled shortcut's line check (planners/connect.py ``_line_free``) visits path_valid's own
    samples: on random lines near the start of a shelf instance it is never free where path_valid is not,
    and it agrees wherever no sample is one only coal decides. The compiled shortcut (greedy alone) keeps
    the waypoints the path_valid loop keeps on densified RRTConnect paths, and every line it takes passes
    path_valid; with random rounds too, every line still does."""
    from planners import connect
    from planners.rrt import shortcut

    class _PathValidOnly:  # the checker seen without its kernel: shortcut's path_valid loop
        def __init__(self, checker):
            self.path_valid = checker.path_valid

    p = load_problems(MBM / "bookshelf_small_panda", robot.joint_names)[51]
    checker = make_checker(robot, p.scene, backend="spheres")
    rng = np.random.default_rng(1)
    ck, q = connect._kernel(checker), np.empty(robot.dof)
    agree = free = 0
    for _ in range(200):
        a = np.clip(p.start + rng.normal(0, 0.3, robot.dof), robot.position_lower, robot.position_upper)
        b = np.clip(a + rng.normal(0, 0.5, robot.dof), robot.position_lower, robot.position_upper)
        x = connect._line_free(a, b, 0.02, checker._lower, checker._upper, ck, q)
        y = checker.path_valid(LinearPath(a, b), 0.02)
        assert y or not x
        unsure = (checker.verdicts(checker._samples(LinearPath(a, b), 0.02)[1])[0] == 2).any()
        agree += x == y or unsure
        free += x
    assert agree == 200 and 20 < free < 180
    for p in load_problems(MBM / "box_panda", robot.joint_names, limit=3):
        checker = make_checker(robot, p.scene, backend="spheres")
        raw = plan_rrt_connect(robot, checker, p.start, p.goal, time_limit=5.0, seed=2, simplify=False).raw
        W = np.concatenate([np.linspace(a, b, 8, endpoint=False) for a, b in zip(raw[:-1], raw[1:])] + [raw[-1:]])
        mine = shortcut(W, checker, RES)
        np.testing.assert_array_equal(mine, shortcut(W, _PathValidOnly(checker), RES))
        for w in (mine, shortcut(W, checker, RES, np.random.default_rng(0), 40)):
            assert len(w) < len(W)
            np.testing.assert_array_equal(w[[0, -1]], W[[0, -1]])
            assert all(checker.path_valid(LinearPath(a, b), RES) for a, b in zip(w[:-1], w[1:]))


def test_cutting_an_edge_removes_the_subtree_below_it():
    """planners/connect.py _cut: node k and every node whose chain of parents passes k become +inf (never
    nearest again); the others keep their rows."""
    from planners.connect import _cut

    P = np.array([-1, 0, 0, 1, 2, 3, 1, 5, -1])  # 0 -> 1 -> 3 -> 5 -> 7, 1 -> 6, 0 -> 2 -> 4 (8 unused)
    T = np.arange(9 * 2, dtype=float).reshape(9, 2)
    kept = T.copy()
    _cut(T, P, 8, 3)
    gone = np.isinf(T).all(axis=1)
    assert gone.tolist() == [False, False, False, True, False, True, False, True, False]
    np.testing.assert_array_equal(T[~gone], kept[~gone])


def test_compiled_rrt_connect_gives_up_in_time(robot):
    """A problem it solves only after ~1 s (bookshelf_small 0054, seed 1; the search is the same whatever the
    limit, in rounds) is no path within 0.1 s, and it stops within a round of that."""
    p = load_problems(MBM / "bookshelf_small_panda", robot.joint_names)[53]
    assert p.name.endswith("0054")
    checker = make_checker(robot, p.scene, backend="spheres")
    t = time.perf_counter()
    with pytest.raises(InfeasibleError, match="no path within 0.1 s"):
        plan_rrt_connect(robot, checker, p.start, p.goal, time_limit=0.1, seed=1)
    assert time.perf_counter() - t < 2.0


def test_seed_reproducible(robot, box):
    p, checker = box[1]
    a = rrt_connect(robot, checker, p.start, p.goal, time_limit=5.0, simplify=False, seed=7)
    b = rrt_connect(robot, checker, p.start, p.goal, time_limit=5.0, simplify=False, seed=7)
    np.testing.assert_array_equal(a, b)


class _Picky:
    """A checker that rejects the first ``n`` segment checks of path_valid once armed (as a grazing contact
    missed by the motion checks would be)."""

    def __init__(self, checker, n):
        self._checker, self._n, self.armed = checker, n, False
        self.motions = 0  # path_valid calls before arming: RRTConnect's motion checks

    def __getattr__(self, name):
        return getattr(self._checker, name)

    def path_valid(self, path, resolution):
        if not self.armed:
            self.motions += 1
        elif self._n > 0 and isinstance(path, LinearPath):
            self._n -= 1
            return False
        return self._checker.path_valid(path, resolution)

    def paths_valid(self, paths, resolution):  # the batch, through the same rejections
        return np.array([self.path_valid(path, resolution) for path in paths], dtype=bool)


def _armed_after_planning(monkeypatch, picky: _Picky) -> None:
    import planners.rrt as rrt

    solve = rrt._solve

    def solve_then_arm(*args, **kwargs):
        out = solve(*args, **kwargs)
        picky.armed = True
        return out

    monkeypatch.setattr(rrt, "_solve", solve_then_arm)


@pytest.mark.slow
def test_rejected_segments_are_replanned(robot, box, monkeypatch):
    p, checker = box[1]
    picky = _Picky(checker, 2)
    _armed_after_planning(monkeypatch, picky)
    res = plan_rrt_connect(robot, picky, p.start, p.goal, time_limit=5.0, simplify=False, seed=3)
    assert picky.motions > 0  # RRTConnect's motions went through checker.path_valid (batched)
    assert res.repaired >= 2
    w = res.waypoints
    np.testing.assert_array_equal(w[0], p.start)
    np.testing.assert_array_equal(w[-1], p.goal)
    assert all(checker.path_valid(LinearPath(a, b), RES) for a, b in zip(w[:-1], w[1:]))
    picky = _Picky(checker, 10**6)
    _armed_after_planning(monkeypatch, picky)
    with pytest.raises(InfeasibleError, match="fail the collision check"):
        plan_rrt_connect(robot, picky, p.start, p.goal, time_limit=5.0, simplify=False, seed=3)


def test_smooth_path(box, solved):
    (_, checker), res = box[0], solved[0]
    assert len(res.waypoints) > 2
    with pytest.raises(OutOfTime, match="deadline"):  # a budget's deadline, passed: not one round more
        smooth_path(res.waypoints, checker, RES, deadline=time.perf_counter())
    for (p, checker), res in zip(box, solved):
        path, smooth = smooth_path(res.waypoints, checker, RES)
        assert smooth and isinstance(path, SplinePath)
        assert checker.path_valid(path, RES)
        np.testing.assert_allclose(path(0.0), p.start, atol=1e-12)
        np.testing.assert_allclose(path(1.0), p.goal, atol=1e-12)
        for q in res.waypoints:  # passes through every waypoint
            assert np.min(np.abs(path.waypoints - q).max(axis=1)) < 1e-12


def test_smooth_path_densifies_and_falls_back(box, solved):
    (_, checker), w = box[0], solved[0].waypoints
    # box 0001 (seed 1): the plain spline through the waypoints cuts into an obstacle
    assert not checker.path_valid(SplinePath(w), RES)
    path, smooth = smooth_path(w, checker, RES)
    assert smooth and len(path.waypoints) > len(w) and checker.path_valid(path, RES)
    path, smooth = smooth_path(w, checker, RES, max_rounds=0)  # no densification allowed
    assert not smooth and isinstance(path, PiecewisePath)
    assert checker.path_valid(path, RES)
    two, smooth = smooth_path(w[:2], checker, RES)
    assert smooth and isinstance(two, LinearPath)


def test_smooth_path_rejects_colliding_waypoints(box):
    p, checker = box[0]
    with pytest.raises(InputError, match="segment 0 .* not collision-free"):
        smooth_path([p.start, p.goal], checker, RES)
    with pytest.raises(InputError, match="columns"):
        smooth_path(np.zeros((3, 6)), checker, RES)


def _colliding_within_limits(robot, checker, p):
    Q = p.start + np.linspace(0, 1, 41)[:, None] * (p.goal - p.start)
    bad = Q[~checker.valid_many(Q)]
    assert len(bad)
    assert checker.within_limits(bad[0])
    return bad[0]


def test_invalid_endpoints(robot, box):
    p, checker = box[0]
    q = _colliding_within_limits(robot, checker, p)
    with pytest.raises(InputError, match="start configuration is in collision: .*obstacle:"):
        rrt_connect(robot, checker, q, p.goal)
    with pytest.raises(InputError, match="goal configuration is in collision"):
        rrt_connect(robot, checker, p.start, q)
    out = p.start.copy()
    out[3] = 0.5  # panda_joint4 upper limit 0.0873
    with pytest.raises(InputError, match=r"start configuration is outside the joint limits: panda_joint4 = 0\.5"):
        rrt_connect(robot, checker, out, p.goal)
    with pytest.raises(InputError, match="start"):
        rrt_connect(robot, checker, p.start[:6], p.goal)
    with pytest.raises(InputError, match="time_limit"):
        rrt_connect(robot, checker, p.start, p.goal, time_limit=0)
    with pytest.raises(InputError, match="resolution"):
        rrt_connect(robot, checker, p.start, p.goal, resolution=-1)
    with pytest.raises(InputError, match="seed"):
        rrt_connect(robot, checker, p.start, p.goal, seed=-3)


def test_no_path_in_time(robot, box):
    p, checker = box[0]
    with pytest.raises(InfeasibleError, match=r"RRTConnect found no path within 1e-06 s"):
        rrt_connect(robot, checker, p.start, p.goal, time_limit=1e-6)


def test_pipeline(robot, box):
    pipeline = _load_pipeline()
    p, checker = box[1]
    out = pipeline.pipeline_plan(robot, checker, p.start, p.goal, time_limit=5.0, n_grid=100, seed=1)
    assert out["ok"], out["reason"]
    assert out["duration"] > 0
    t = out["timings"]
    assert set(t) >= {"rrt", "simplify", "toppra", "total"}
    assert all(t[k] > 0 for k in ("rrt", "simplify", "toppra", "total"))
    assert t["total"] >= t["rrt"] + t["simplify"] + t["toppra"]
    assert isinstance(out["collision_free"], bool)
    grid_t = out["grid_times"]
    assert len(grid_t) == 101 and abs(grid_t[-1] - out["duration"]) < 1e-9
    q, qd, qdd = out["sample"](grid_t[:-1])  # at each gridpoint with the acceleration toppra chose there
    tau = robot.rnea(q, qd, qdd)
    assert np.all(np.abs(tau) <= 1.05 * robot.torque_limit)
    assert np.all(np.abs(qd) <= 1.05 * robot.velocity_limit)
    q, qd, _ = out["sample"](np.array([0.0, out["duration"]]))
    np.testing.assert_allclose(q[0], p.start, atol=1e-9)
    np.testing.assert_allclose(q[1], p.goal, atol=1e-9)
    np.testing.assert_allclose(qd, 0.0, atol=1e-6)

    fail = pipeline.pipeline_plan(robot, checker, p.start, p.goal, time_limit=1e-6)
    assert not fail["ok"] and "no path" in fail["reason"] and fail["sample"] is None
