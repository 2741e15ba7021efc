"""Collision checkers: coal and python-fcl agree; hand-made collisions; dense path checking."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from pathgraph.geometry.collision import (
    BACKENDS,
    CoalChecker,
    CollisionChecker,
    FclChecker,
    make_checker,
    self_collision_pairs,
)
from pathgraph.errors import InputError, PathError, RobotError
from pathgraph.geometry.scene import Obstacle, Scene

from conftest import require_mbm  # noqa: E402  (shared/ beside the checkout)

FAMILIES = ("table_pick_panda", "box_panda", "bookshelf_small_panda")
Q_READY = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])  # the SRDF's "default" state
Q_FOLDED = np.array([0.0, -1.7, 0.0, -3.0, 0.0, 0.0, 0.0])  # hand folded onto link 1
N_RANDOM = 3000


@pytest.fixture(scope="module")
def random_q(panda) -> np.ndarray:
    rng = np.random.default_rng(20240617)
    return rng.uniform(panda.position_lower, panda.position_upper, size=(N_RANDOM, panda.dof))


def mbm_scene(family: str, k: int) -> Scene:
    """A MotionBenchMaker scene; the calling test skips when the shared data is absent."""
    return Scene.from_file(require_mbm() / family / f"scene{k:04d}.yaml")


def geometry_position(robot: pg.Robot, q, name: str) -> np.ndarray:
    gm = robot.collision_model
    gd = pin.GeometryData(gm)
    pin.updateGeometryPlacements(robot.model, robot.model.createData(), gm, gd, np.asarray(q, float))
    return gd.oMg[gm.getGeometryId(name)].translation.copy()


# --------------------------------------------------------------------------- pairs
def test_self_collision_pairs_follow_srdf_and_adjacency(panda):
    pairs = self_collision_pairs(panda)
    gm = panda.collision_model
    names = {(gm.geometryObjects[i].name, gm.geometryObjects[j].name) for i, j in pairs}
    assert len(pairs) == 44
    link = lambda g: g.rsplit("_", 1)[0]  # noqa: E731
    links = {frozenset((link(a), link(b))) for a, b in names}
    # SRDF-disabled and adjacent pairs are absent; a pair that can really collide is present
    for a, b in [
        ("panda_link0", "panda_link1"),
        ("panda_link6", "panda_link7"),
        ("panda_hand", "panda_link7"),
        ("panda_link3", "panda_link5"),
        ("panda_hand", "panda_leftfinger"),
    ]:
        assert frozenset((a, b)) not in links
    assert frozenset(("panda_link1", "panda_hand")) in links
    assert frozenset(("panda_link0", "panda_link5")) in links
    # the robot's own geometry model is untouched by the checkers
    n = len(gm.collisionPairs)
    CoalChecker(panda, mbm_scene("box_panda", 1))
    assert gm.ngeoms == 17 and len(gm.collisionPairs) == n


def test_adjacent_links_dropped_without_srdf(panda):
    bare = panda.with_limits(srdf=None)
    gm = panda.collision_model
    pairs = {(gm.geometryObjects[i].name, gm.geometryObjects[j].name) for i, j in self_collision_pairs(bare)}
    assert len(pairs) == 91 - 7  # all pairs on different joints, minus 7 adjacent links
    for k in range(7):
        assert (f"panda_link{k}_0", f"panda_link{k + 1}_0") not in pairs
    assert ("panda_link3_0", "panda_link5_0") in pairs  # only the SRDF disables this one
    assert make_checker(bare).is_valid(Q_READY)


def test_pairs_listing(panda):
    scene = mbm_scene("table_pick_panda", 1)
    c = make_checker(panda, scene)
    assert len(c.pairs) == 44 + 17 * 12
    assert ("panda_hand_0", "obstacle:table_top") in c.pairs


# --------------------------------------------------------------------------- agreement
@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_coal_and_fcl_agree_on_random_configurations(panda, random_q, family):
    n_invalid = 0
    for k in (1, 37, 74):
        scene = mbm_scene(family, k)
        coal_v = CoalChecker(panda, scene).valid_many(random_q)
        fcl_v = FclChecker(panda, scene).valid_many(random_q)
        mismatch = np.flatnonzero(coal_v != fcl_v)
        assert mismatch.size == 0, (
            f"{family} scene {k}: {mismatch.size} verdicts differ, e.g. q = {random_q[mismatch[0]].tolist()}"
        )
        frac = 1.0 - coal_v.mean()
        assert 0.03 < frac < 0.9, f"{family} scene {k}: {frac:.1%} in collision"
        n_invalid += int((~coal_v).sum())
    assert n_invalid > 300


def test_serial_pooled_and_pairwise_coal_agree(panda, random_q):
    scene = mbm_scene("box_panda", 5)
    pooled = CoalChecker(panda, scene).valid_many(random_q)
    serial = CoalChecker(panda, scene, threads=1).valid_many(random_q)
    pairwise = CoalChecker(panda, scene, broadphase=False, threads=1).valid_many(random_q[:1000])
    singles = np.array([CoalChecker(panda, scene).is_valid(q) for q in random_q[:50]])
    assert np.array_equal(pooled, serial)
    assert np.array_equal(pairwise, serial[:1000])
    assert np.array_equal(singles, serial[:50])
    assert 0 < serial.mean() < 1


def test_colliding_pairs_agree(panda, random_q):
    scene = mbm_scene("table_pick_panda", 2)
    coal_c, fcl_c = CoalChecker(panda, scene), FclChecker(panda, scene)
    bad = random_q[~coal_c.valid_many(random_q)][:60]
    assert len(bad) == 60
    kinds = set()
    for q in bad:
        a, b = sorted(coal_c.colliding_pairs(q)), sorted(fcl_c.colliding_pairs(q))
        assert a == b and a, q
        kinds |= {"scene" if p[1].startswith("obstacle:") else "self" for p in a}
    assert kinds == {"scene", "self"}


def test_no_scene_self_collisions_agree(panda, random_q):
    coal_v = make_checker(panda).valid_many(random_q)
    fcl_v = make_checker(panda, backend="fcl").valid_many(random_q)
    assert np.array_equal(coal_v, fcl_v)
    assert 0.01 < 1 - coal_v.mean() < 0.2  # self-collisions alone: a few %


# --------------------------------------------------------------------------- hand-made cases
@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_hand_made_cases(panda, backend):
    free = make_checker(panda, backend=backend)
    assert free.is_valid(Q_READY)
    # a box around the hand collides with the hand; the same box far away does not
    hand = panda.frame_position(Q_READY, "panda_hand")[0]
    box = Obstacle("box", "box", [0.1, 0.1, 0.1], hand)
    near = make_checker(panda, Scene([box]), backend=backend)
    assert not near.is_valid(Q_READY)
    assert ("panda_hand_0", "obstacle:box") in near.colliding_pairs(Q_READY)
    far = make_checker(panda, Scene([box.moved(position=hand + [1.5, 1.5, 1.5])]), backend=backend)
    assert far.is_valid(Q_READY) and far.colliding_pairs(Q_READY) == []
    # folding the arm brings the hand onto link 1: a self-collision
    assert np.all(Q_FOLDED >= panda.position_lower) and np.all(Q_FOLDED <= panda.position_upper)
    assert not free.is_valid(Q_FOLDED)
    assert ("panda_link1_0", "panda_hand_0") in free.colliding_pairs(Q_FOLDED)
    # outside the joint limits is invalid even when collision-free
    q = Q_READY.copy()
    q[3] = 0.0  # joint 4 upper limit is -0.0698
    assert not free.is_valid(q) and not free.within_limits(q) and free.within_limits(Q_READY)
    assert free.valid_many(np.stack([Q_READY, q, Q_FOLDED])).tolist() == [True, False, False]


@pytest.mark.parametrize("kind, dims", [("sphere", [0.04]), ("cylinder", [0.3, 0.02]), ("box", [0.02, 0.02, 0.3])])
def test_primitive_conventions(panda, kind, dims):
    """cylinder [height, radius]: a long thin rod next to the hand hits it, the same rod lying flat misses."""
    hand = panda.frame_position(Q_READY, "panda_hand")[0]
    # 0.12 m to the side of the hand along y, in the hand's plane: a tall object reaches it only if its
    # length runs along y; rotate 90 deg about x so the local z axis lies along y.
    ob = Obstacle("o", kind, dims, hand + [0.0, 0.2, 0.0], [math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)])
    upright = ob.moved(orientation=[0, 0, 0, 1])
    verdicts = {}
    for backend in BACKENDS:
        verdicts[backend] = (
            make_checker(panda, Scene([ob]), backend=backend).is_valid(Q_READY),
            make_checker(panda, Scene([upright]), backend=backend).is_valid(Q_READY),
        )
    assert verdicts["coal"] == verdicts["fcl"]
    if kind != "sphere":
        assert verdicts["coal"] == (False, True), verdicts  # lying along y: reaches the hand
    else:
        assert verdicts["coal"] == (True, True)


# --------------------------------------------------------------------------- paths
@pytest.fixture(scope="module")
def pin_scene(panda):
    """A 5 mm sphere just below the right fingertip of the ready pose: only the fingers sweep through it."""
    c = geometry_position(panda, Q_READY, "panda_leftfinger_3") - [0.0, 0.0, 0.01]
    return Scene([Obstacle("pin", "sphere", [0.005], c)])


@pytest.fixture(scope="module")
def sweep() -> pg.LinearPath:
    qa, qb = Q_READY.copy(), Q_READY.copy()
    qa[0], qb[0] = -1.0, 1.3  # joint 1 sweeps 2.3 rad
    return pg.LinearPath(qa, qb)


@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_path_through_thin_obstacle(panda, pin_scene, sweep, backend):
    c = make_checker(panda, pin_scene, backend=backend)
    assert c.is_valid(sweep(0.0)) and c.is_valid(sweep(1.0)) and c.is_valid(sweep(0.5))  # naive checks pass
    assert not c.path_valid(sweep, resolution=0.01)
    s_hit = c.first_collision(sweep, resolution=0.01)
    # ground truth: the crossing [s_in, s_out] on a 1e-4 rad grid (coal, serial)
    s = np.linspace(0.0, 1.0, 23001)
    bad = s[~CoalChecker(panda, pin_scene, threads=1).valid_many(sweep(s))]
    s_in, s_out = bad.min(), bad.max()
    assert s_out - s_in < 0.1  # a thin crossing: < 0.23 rad
    step_s = 0.01 / 2.3  # one 0.01 rad step of joint 1
    assert s_in - 1e-4 <= s_hit <= min(s_out, s_in + step_s), (s_in, s_hit, s_out)
    assert not c.is_valid(sweep(s_hit))
    # the obstacle moved out of the way: the same path is valid, first_collision None
    away = Scene([pin_scene["pin"].moved(position=[2.0, 2.0, 2.0])])
    c2 = make_checker(panda, away, backend=backend)
    assert c2.path_valid(sweep) and c2.first_collision(sweep) is None


def test_backends_agree_on_paths(panda, random_q):
    scene = mbm_scene("bookshelf_small_panda", 9)
    coal_c, fcl_c = CoalChecker(panda, scene), FclChecker(panda, scene)
    free = random_q[coal_c.valid_many(random_q)]
    results = []
    for k in range(12):
        path = pg.LinearPath(free[2 * k], free[2 * k + 1])
        a, b = coal_c.first_collision(path, 0.02), fcl_c.first_collision(path, 0.02)
        assert a == b
        assert coal_c.path_valid(path, 0.02) == fcl_c.path_valid(path, 0.02) == (a is None)
        results.append(a is None)
    assert 0 < sum(results) < len(results)


@pytest.mark.parametrize("resolution", [0.05, 0.01, 0.003])
def test_sample_spacing_guarantee(panda, sweep, resolution):
    c = make_checker(panda)
    paths = [
        sweep,
        pg.LinearPath(Q_READY, Q_READY + 1e-4),
        pg.SplinePath(
            np.random.default_rng(5).uniform(
                panda.position_lower * 0.6, panda.position_upper * 0.6, size=(6, panda.dof)
            )
        ),
    ]
    for path in paths:
        s = c.path_samples(path, resolution)
        q = path(s)
        assert s[0] == 0.0 and s[-1] == 1.0 and np.all(np.diff(s) > 0)
        assert np.max(np.abs(np.diff(q, axis=0))) <= resolution
        if isinstance(path, pg.LinearPath):  # close to the minimum count
            need = math.ceil(np.max(np.abs(path.q1 - path.q0)) / resolution)
            assert need <= len(s) - 1 <= need + 32
        else:
            assert np.all(np.isin(path.knots, s))


def test_a_lines_samples_are_the_refinements(panda):
    """A straight line's samples are computed in closed form: the same as the general refinement of the
    same line written as a one-piece PiecewisePath."""
    c = make_checker(panda)
    rng = np.random.default_rng(3)
    for _ in range(300):
        a = rng.uniform(panda.position_lower, panda.position_upper)
        b = a + rng.normal(0, rng.choice([1e-4, 0.05, 0.5, 2.0]), a.size)
        res = float(rng.choice([0.002, 0.01, 0.02, 0.05]))
        s, q = c._samples(pg.LinearPath(a, b), res)
        s2, q2 = c._samples(pg.PiecewisePath([pg.LinearPath(a, b)], [0.0, 1.0]), res)
        assert s.shape == s2.shape and np.allclose(s, s2, rtol=0, atol=1e-12) and np.allclose(q, q2, atol=1e-12)
        assert np.max(np.abs(np.diff(q, axis=0))) <= res


class _Generic(pg.Path):
    """A polynomial path seen as any path: the checker refines its samples with the general (numpy) loop."""

    def __init__(self, path):
        self.path, self.dof = path, path.dof

    def _eval(self, s, order):
        return self.path._eval(s, order)


def test_polynomial_samples_are_the_refinements_to_the_bit(panda):
    """Hermite and polynomial paths are sampled by a compiled copy of the refinement: the same samples and the
    same configurations, bit for bit, as the general loop gives the same path; and its too-many error."""
    c = make_checker(panda)
    rng = np.random.default_rng(4)
    for _ in range(200):
        a = rng.uniform(panda.position_lower, panda.position_upper)
        b = a + rng.normal(0, rng.choice([1e-4, 0.05, 0.5, 2.0]), a.size)
        paths = [
            pg.HermitePath(a, b, (b - a) * rng.uniform(0, 3), (b - a) * rng.uniform(-1, 3)),
            pg.PolynomialPath(rng.normal(0, rng.choice([0.01, 0.5, 3.0]), (a.size, int(rng.integers(1, 7))))),
        ]
        res = float(rng.choice([0.002, 0.01, 0.02, 0.05]))
        for path in paths:
            s, q = c._samples(path, res)
            s2, q2 = c._samples(_Generic(path), res)
            assert np.array_equal(s, s2) and np.array_equal(q, q2)
    with pytest.raises(InputError, match="more than"):
        c.path_samples(pg.HermitePath(Q_READY, Q_READY + 1e4, np.zeros(7), np.zeros(7)), 1e-3)


def test_path_valid_checks_exactly_the_samples(panda, sweep):
    c = CoalChecker(panda, threads=1)
    seen = []
    original = c._collides
    c._collides = lambda q: seen.append(q.copy()) or original(q)
    assert c.path_valid(sweep, 0.01)
    s = c.path_samples(sweep, 0.01)
    assert len(seen) == len(s)
    checked = np.array(sorted(seen, key=lambda q: q[0]))
    assert np.array_equal(checked, sweep(s))
    assert np.array_equal(seen[0], sweep(0.0)) and np.array_equal(seen[1], sweep(1.0))  # endpoints first
    seen.clear()
    assert c.first_collision(sweep, 0.01) is None and len(seen) == len(s)


def test_path_checks_include_endpoints_and_limits(panda):
    c = make_checker(panda)
    bad_end = pg.LinearPath(Q_READY, Q_FOLDED)  # ends in self-collision
    assert not c.path_valid(bad_end)
    s_hit = c.first_collision(bad_end)
    assert s_hit is not None and 0.0 < s_hit <= 1.0
    assert c.first_collision(pg.LinearPath(Q_FOLDED, Q_READY)) == 0.0  # starts in collision
    q_out = Q_READY.copy()
    q_out[3] = 0.2  # beyond joint 4's upper limit
    out = pg.LinearPath(Q_READY, q_out)
    assert not c.path_valid(out)
    s_lim = c.first_collision(out)
    assert s_lim is not None and out(s_lim)[3] > panda.position_upper[3]
    assert out(s_lim - 0.02)[3] <= panda.position_upper[3] + 0.01


# --------------------------------------------------------------------------- errors, copies, pickling
class _JumpPath(pg.Path):
    dof = 7

    def _eval(self, s, order):
        return Q_READY + np.where(s[:, None] < 0.4, 0.0, 0.3) * np.eye(7)[0]


@pytest.mark.parametrize(
    "call, exc, fragment",
    [
        (lambda c: c.is_valid([0.0] * 6), InputError, "q must have shape (7,)"),
        (lambda c: c.is_valid([np.nan] * 7), InputError, "q must be finite"),
        (lambda c: c.valid_many(np.zeros((3, 6))), InputError, "7 columns"),
        (lambda c: c.valid_many(np.zeros(7)), InputError, "2 dimension"),
        (lambda c: c.path_valid(pg.LinearPath([0, 0], [1, 1])), InputError, "path has 2 joints"),
        (lambda c: c.path_valid(lambda s: s), InputError, "must be a pathgraph path"),
        (lambda c: c.path_valid(pg.LinearPath(Q_READY, Q_READY), resolution=0), InputError, "positive"),
        (lambda c: c.first_collision(pg.LinearPath(Q_READY, Q_READY), resolution="x"), InputError, "resolution"),
        (lambda c: c.path_samples(_JumpPath()), PathError, "not continuous"),
    ],
)
def test_checker_input_errors(panda, call, exc, fragment):
    with pytest.raises(exc) as info:
        call(make_checker(panda))
    assert fragment in str(info.value)


def test_argument_checks_are_the_shared_ones(panda):
    """collision.py, ik.py and sets.py check their arguments with pathgraph._validate: one rule, one message."""
    from pathgraph import _validate
    from pathgraph.geometry.ik import frame_pose, solve_ik

    line = pg.LinearPath(Q_READY, Q_READY + 0.1)
    pose = frame_pose(panda, Q_READY)

    def message(call):
        with pytest.raises(InputError) as info:
            call()
        return str(info.value)

    assert {
        message(lambda: make_checker("panda")),
        message(lambda: solve_ik("panda", pose)),
        message(lambda: pg.phase_plane("panda", line)),
    } == {"robot must be a pathgraph.Robot, got str"}
    checker = make_checker(panda)
    for bad in (0, -0.1, float("nan"), True, "x", None):
        assert message(lambda: checker.path_valid(line, resolution=bad)) == message(
            lambda: _validate.positive_number(bad, "resolution")
        )
        assert message(lambda: solve_ik(panda, pose, tol_position=bad)) == message(
            lambda: _validate.positive_number(bad, "tol_position")
        )
    for bad in (0, -1, 2.5, True, "2", np.int64(0)):
        assert message(lambda: make_checker(panda, threads=bad)) == message(
            lambda: _validate.optional_positive_int(bad, "threads")
        )
        assert "must be a positive integer or None" in message(lambda: _validate.optional_positive_int(bad, "x"))
    assert _validate.optional_positive_int(None, "x") is None and _validate.optional_positive_int(np.int64(3), "x") == 3
    assert make_checker(panda, threads=np.int64(1)).threads == 1


def test_one_owner_of_the_thread_count(panda):
    """pathgraph._threads owns the count: set_threads sets it, the coal checker, the batched rnea and numba's
    kernels (in the calling thread) follow it (no module keeps a _THREADS or a set_threads of its own)."""
    import os

    import numba

    from pathgraph import _threads
    from pathgraph.geometry import collision
    from pathgraph.phase import dynamics
    from pathgraph.geometry import robot as robot_module

    assert os.environ.get("OMP_WAIT_POLICY")  # set (passive unless the user chose)
    assert not any(hasattr(m, "_THREADS") or hasattr(m, "set_threads") for m in (robot_module, collision, dynamics))
    q = np.random.default_rng(0).uniform(-1, 1, size=(16, 7))
    before, numba_before = _threads.threads(), numba.get_num_threads()
    try:
        _threads.set_threads(1)
        assert _threads.threads() == robot_module.threads() == 1 and make_checker(panda).threads == 1
        assert numba.get_num_threads() == 1
        serial = panda.rnea(q, q, q)
        _threads.set_threads(2)
        assert make_checker(panda).threads == 2 and make_checker(panda, threads=1).threads == 1
        assert numba.get_num_threads() == min(2, numba.config.NUMBA_NUM_THREADS)
        np.testing.assert_allclose(panda.rnea(q, q, q), serial, rtol=1e-12, atol=1e-9)
        _threads.set_threads(0)
        assert _threads.threads() == 1
    finally:
        _threads.set_threads(before)
        numba.set_num_threads(numba_before)


def test_factory_and_robot_errors(panda):
    with pytest.raises(InputError, match="unknown collision backend 'bullet'"):
        make_checker(panda, backend="bullet")
    with pytest.raises(InputError, match=r"unknown option\(s\) \['broadphase'\] for the fcl checker"):
        make_checker(panda, backend="fcl", broadphase=False)
    with pytest.raises(InputError, match="threads must be a positive integer"):
        make_checker(panda, threads=0)
    with pytest.raises(InputError, match="must be a pathgraph Scene"):
        make_checker(panda, {"obstacles": []})
    with pytest.raises(RobotError, match="has no collision model"):
        make_checker(pg.Robot.planar_2link())
    with pytest.raises(InputError, match="must be a pathgraph.Robot"):
        make_checker("panda")
    assert isinstance(make_checker(panda), CoalChecker) and isinstance(make_checker(panda), CollisionChecker)


@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_pickle_and_copy_rebuild(panda, random_q, backend):
    scene = mbm_scene("box_panda", 2)
    c = make_checker(panda, scene, backend=backend)
    expected = c.valid_many(random_q[:300])
    for other in (pickle.loads(pickle.dumps(c)), c.copy()):
        assert type(other) is type(c) and other is not c
        assert other.scene == scene and other.backend == backend
        assert np.array_equal(other.valid_many(random_q[:300]), expected)
    if backend == "coal":
        serial = make_checker(panda, scene, threads=1)
        assert pickle.loads(pickle.dumps(serial)).threads == 1
