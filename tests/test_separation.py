"""The continuous certificate's separation bounds (pathgraph/geometry/separation.py): a configuration they
prove apart at a margin is that far apart on coal's exact hull distances, and one they find certainly nearer is
nearer for coal, for every primitive type and for self pairs; a deliberately shrunk model is caught;
certificates are the same with and without them."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from pathgraph.geometry.collision import CoalChecker
from pathgraph.geometry.problem import load_problems, mbm_robot
from pathgraph.geometry.scene import Obstacle, Scene
from pathgraph.geometry.separation import APART, MAX_BOUNDED_OBSTACLES, NEAR, SeparationBounds
from pathgraph.plans.verify import verifier_robot
from test_coal_scene import _scattered, reference_model

MARGINS = (0.1, 0.025, 0.00625, 0.0)


def _configurations(robot, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(robot.position_lower), np.asarray(robot.position_upper)
    Q = rng.uniform(lo, hi, size=(n, robot.dof))
    Q[::2] = np.clip(0.5 * (lo + hi) + 0.5 * rng.normal(size=(n - n // 2, robot.dof)), lo, hi)  # near the middle
    return Q


def _bounds(c: CoalChecker) -> SeparationBounds:
    c._clearance_setup()
    c._margin_hits(np.zeros((0, c.dof)), 0.1, False)  # builds the checker's bounds
    assert c._separation is not None
    return c._separation


def _violations(c: CoalChecker, sep: SeparationBounds, Q: np.ndarray) -> tuple[int, int, int]:
    """(configurations proven apart at some margin whose exact hull distances say otherwise, or certainly near
    where coal finds them free; configurations proven; configurations coal finds free at the margin), over
    MARGINS."""
    gm = reference_model(c, hulls=True)  # the checker's hulls, every pair, as pinocchio holds them
    gd, data = pin.GeometryData(gm), c.robot.model.createData()
    n_robot = len(c._robot_names)
    weight = dict(zip(c.self_pairs, c._self_weight))
    w = np.array(
        [c._robot_weight[p.first] if p.second >= n_robot else weight[(p.first, p.second)] for p in gm.collisionPairs]
    )
    D = []
    for q in Q:
        pin.computeDistances(c.robot.model, data, gm, gd, q)
        D.append([r.min_distance for r in gd.distanceResults])
    D = np.array(D)
    bad = proven = free = 0
    for M in MARGINS:
        verdict = sep.verdicts(Q, M)
        coal = c._margin_collides_many(Q, M)
        ok, near = verdict == APART, verdict == NEAR
        assert np.array_equal(ok, sep.apart(Q, M))
        bad += int(np.sum(ok & np.any(D <= M * w, axis=1)))  # proven apart, but closer than a margin
        bad += int(np.sum(near & ~(coal & np.any(D < M * w, axis=1))))  # certainly near, but coal finds it free
        proven += int(ok.sum())
        free += int(np.sum(~coal))
    return bad, proven, free


@pytest.mark.parametrize("kind", ["box", "cylinder", "sphere"])
def test_bounds_never_exceed_exact_distances(panda, kind):
    """Obstacles of one primitive type at random poses about the example Panda (meshes, and boxes on its
    fingers: hull points grown by a radius): no configuration proven apart is closer on the exact hulls, and the
    bounds prove most of what coal finds free."""
    scene = Scene([o for o in _scattered(60, 11) if o.kind == kind])
    c = CoalChecker(panda, scene, threads=1)
    bad, proven, free = _violations(c, _bounds(c), _configurations(panda, 300, 3))
    assert bad == 0
    assert proven >= 0.9 * free  # they settle nearly every query coal would pass, not a handful


def test_bounds_of_self_pairs_and_another_robot(ur5):
    """Self pairs alone (an empty scene) and the UR5 among obstacles: sound, and doing work."""
    for scene in (Scene.empty(), _scattered(30, 5)):
        c = CoalChecker(ur5, scene, threads=1)
        bad, proven, free = _violations(c, _bounds(c), _configurations(ur5, 300, 4))
        assert bad == 0 and proven >= 0.9 * free


def test_a_shrunk_model_is_caught(panda):
    """The check above can fail: hull vertices pulled 15 % towards their centres make it fail."""
    c = CoalChecker(panda, _scattered(60, 11), threads=1)
    sep = _bounds(c)
    joint, V, start, grow, centre, radius, half, nptr, nbr = sep._hulls
    g = np.repeat(np.arange(start.size - 1), np.diff(start))
    shrunk = SeparationBounds.__new__(SeparationBounds)
    shrunk.__dict__.update(sep.__dict__)
    shrunk._hulls = (
        joint,
        centre[g] + 0.85 * (V - centre[g]),
        start,
        grow,
        centre,
        0.85 * radius,
        0.85 * half,
        nptr,
        nbr,
    )
    bad, _, _ = _violations(c, shrunk, _configurations(panda, 300, 3))
    assert bad > 0


def test_bounds_on_a_motionbenchmaker_shelf(mbm):
    """The verifier's geometry (its own read of the files) in a shelf: sound against exact hull distances."""
    robot = verifier_robot(mbm_robot(mbm.parent))
    scene = load_problems(mbm / "bookshelf_small_panda", robot.joint_names, limit=1)[0].scene
    c = CoalChecker(robot, scene, threads=1)
    bad, proven, free = _violations(c, _bounds(c), _configurations(robot, 200, 6))
    assert bad == 0 and proven >= 0.9 * free


def test_certificates_are_the_same_with_and_without_the_bounds(panda):
    """The bounds only skip coal queries that would pass: path_clearance gives the same certificate, proven
    margin and query count, with a tenth of the coal queries or fewer."""
    scene = _scattered(40, 8)
    rng = np.random.default_rng(2)
    lo, hi = np.asarray(panda.position_lower), np.asarray(panda.position_upper)
    with_bounds, without = CoalChecker(panda, scene, threads=1), CoalChecker(panda, scene, threads=1)
    without._clearance_setup()
    without._separation = None
    outcomes = set()
    coal_rows = {"with": 0, "without": 0}
    for c, key in ((with_bounds, "with"), (without, "without")):
        original = c._margin_collides_many

        def counted(Q, margin, exact=False, _o=original, _k=key):
            coal_rows[_k] += Q.shape[0]
            return _o(Q, margin, exact)

        c._margin_collides_many = counted
    for _ in range(12):
        qa, qb = rng.uniform(lo, hi), rng.uniform(lo, hi)
        path = pg.LinearPath(qa, qa + 0.3 * (qb - qa))
        a, b = with_bounds.path_clearance(path), without.path_clearance(path)
        assert a == b
        outcomes.add(a.certified)
    assert outcomes == {True, False}  # both kinds of answer compared
    assert coal_rows["with"] <= 0.1 * coal_rows["without"]


def test_bounds_decline_what_they_do_not_cover(panda):
    """More obstacles than MAX_BOUNDED_OBSTACLES: no bounds (coal alone decides, through its broad phase)."""
    spheres = range(MAX_BOUNDED_OBSTACLES + 1)
    many = Scene([Obstacle(f"s{k}", "sphere", (0.01,), (1.0 + 0.03 * k, 2.0, 0.5)) for k in spheres])
    c = CoalChecker(panda, many, threads=1)
    c._clearance_setup()
    assert SeparationBounds.of(panda, many, c._robot_weight, c.self_pairs, c._self_weight) is None
    few = _scattered(5, 1)
    assert SeparationBounds.of(panda, few, c._robot_weight, c.self_pairs, c._self_weight) is not None
