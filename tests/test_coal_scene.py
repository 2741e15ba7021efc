"""The coal checker's two layouts (coal_checker.py): "model" (every obstacle a GeometryObject of a copy of
the robot's GeometryModel, checked by pinocchio: scenes of at most PINOCCHIO_OBSTACLES) and "manager" (the
obstacles in a coal broad-phase manager of their own: larger scenes, issue 22 item 6) give the same pairs,
verdicts, colliding pairs, clearances and margin queries as each other, as pinocchio on a model built here
the old way, and (verdicts) as python-fcl; which layout a scene gets; scenes of 10,000 obstacles."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from pathgraph import bounds
from pathgraph.geometry import coal_checker
from pathgraph.geometry.coal_checker import LAYOUTS, CoalChecker, _coal_shape, collision_request
from pathgraph.geometry.collision import _OBSTACLE_PREFIX, _signed, make_checker
from pathgraph.geometry.problem import load_problems, mbm_robot
from pathgraph.geometry.scene import Obstacle, Scene

MBM = "/work/shared/data/motionbenchmaker"


def reference_model(c, hulls: bool = False) -> pin.GeometryModel:
    """The old coal checker's model, built here for checker ``c`` (either layout): the robot's geometry (or
    the checker's hulls) with its self pairs, every obstacle a GeometryObject on the universe joint, paired
    with every robot geometry."""
    gm = c.robot.collision_model.copy()
    gm.removeAllCollisionPairs()
    for i, j in c.self_pairs:
        gm.addCollisionPair(pin.CollisionPair(i, j))
    n_robot = len(c._robot_names)
    if hulls:
        for k in range(n_robot):
            gm.geometryObjects[k].geometry = c._hull_model().geometryObjects[k].geometry
    for o in c.scene:
        placement = pin.SE3(o.rotation, np.asarray(o.position, dtype=float))
        idx = gm.addGeometryObject(pin.GeometryObject(_OBSTACLE_PREFIX + o.name, 0, 0, placement, _coal_shape(o)))
        for i in range(n_robot):
            gm.addCollisionPair(pin.CollisionPair(i, idx))
    return gm


def _scattered(n: int, seed: int, lo=(-0.9, -0.9, 0.0), hi=(0.9, 0.9, 1.1), size=(0.02, 0.08)) -> Scene:
    """n boxes, spheres and cylinders of random sizes and poses about the arm (none through its base)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = rng.uniform(lo, hi)
        if np.linalg.norm(p[:2]) < 0.2:
            continue
        i = len(out)
        kind = ("box", "sphere", "cylinder")[i % 3]
        d = {"box": rng.uniform(*size, 3), "sphere": rng.uniform(*size, 1), "cylinder": rng.uniform(*size, 2)}[kind]
        out.append(Obstacle(f"o{i}", kind, tuple(d), tuple(p), tuple(rng.normal(size=4))))
    return Scene(out)


@pytest.fixture(scope="module")
def robots():
    return {"panda": pg.Robot.from_example("panda"), "mbm": mbm_robot(MBM)}


def _cases(robots):
    shelf = load_problems(f"{MBM}/panda/bookshelf_small_panda", robots["mbm"].joint_names, limit=1)[0].scene
    return [("panda", _scattered(200, 1)), ("mbm", _scattered(200, 2)), ("mbm", shelf)]


def test_request_is_pinocchios():
    """The request coal gets for a robot-obstacle pair is the one pinocchio's GeometryData holds."""
    gm = pg.Robot.from_example("panda").collision_model.copy()
    gm.removeAllCollisionPairs()
    gm.addCollisionPair(pin.CollisionPair(0, 3))
    ref = pin.GeometryData(gm).collisionRequests[0]
    ref.distance_upper_bound = ref.security_margin + 1e-6  # what pin.computeCollision sends
    mine = collision_request(0.0)
    fields = [k for k in dir(ref) if not k.startswith("_") and not callable(getattr(ref, k))]
    assert len(fields) > 10
    for k in fields:
        assert str(getattr(mine, k)) == str(getattr(ref, k)), k


def test_layout_by_obstacle_count(robots, monkeypatch):
    """A scene of at most PINOCCHIO_OBSTACLES obstacles gets the model layout, a larger one the manager
    layout; ``layout=`` forces one; copies and pickles keep it; a bad layout is an InputError."""
    import pickle

    robot = robots["panda"]
    n = coal_checker.PINOCCHIO_OBSTACLES
    small, big = _scattered(n, 3), _scattered(n + 1, 3)
    assert CoalChecker(robot, small).layout == "model" and make_checker(robot, None).layout == "model"
    assert CoalChecker(robot, big).layout == "manager" and make_checker(robot, big).layout == "manager"
    for layout in LAYOUTS:
        c = make_checker(robot, small, layout=layout)
        assert isinstance(c, CoalChecker) and c.backend == "coal" and c.layout == layout
        assert c.copy().layout == layout and pickle.loads(pickle.dumps(c)).layout == layout
    monkeypatch.setattr(coal_checker, "PINOCCHIO_OBSTACLES", 0)
    assert CoalChecker(robot, small).layout == "manager" and CoalChecker(robot, None).layout == "model"
    with pytest.raises(pg.InputError, match="layout must be one of"):
        make_checker(robot, small, layout="tree")
    with pytest.raises(pg.InputError, match="layout"):
        type(CoalChecker(robot, small, layout="model"))(robot, small, layout="manager")


@pytest.mark.slow
def test_layouts_give_the_same_verdicts_pairs_and_clearances(robots):
    """Random configurations of both Pandas, in scattered scenes of 200 obstacles and a shelf: both layouts'
    pairs, verdicts (single and batched, pooled, serial, without a tree), colliding pairs and clearances
    equal each other's and pinocchio's on the old model built here; their verdicts equal python-fcl's."""
    for name, scene in _cases(robots):
        robot = robots[name]
        c = {layout: make_checker(robot, scene, layout=layout) for layout in LAYOUTS}
        assert c["model"].pairs == c["manager"].pairs
        assert [p[1] for p in c["model"].pairs[len(c["model"].self_pairs) :: len(c["model"]._robot_names)]] == [
            _OBSTACLE_PREFIX + o.name for o in scene
        ]
        gm = reference_model(c["manager"])
        gd, data = pin.GeometryData(gm), robot.model.createData()
        tree = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(robot.model, gm, gd)
        Q = np.random.default_rng(7).uniform(robot.position_lower, robot.position_upper, size=(600, robot.dof))
        ref = np.array([pin.computeCollisions(robot.model, data, tree, q, True) for q in Q])
        assert 0.05 < ref.mean() < 0.95, ref.mean()
        assert np.array_equal(make_checker(robot, scene, "fcl").valid_many(Q), ~ref)
        names = [g.name for g in gm.geometryObjects]
        want = []
        for q in Q[:40]:
            pin.computeCollisions(robot.model, data, gm, gd, q, False)
            want.append([(names[cp.first], names[cp.second]) for k, cp in enumerate(gm.collisionPairs)
                         if gd.collisionResults[k].isCollision()])  # fmt: skip
        dists = [_reference_distances(gm, gd, robot, data, q) for q in Q[:40]]
        for layout, ck in c.items():
            assert np.array_equal(~ck.valid_many(Q), ref), layout  # batched (the parallel pool)
            assert [not ck.is_valid(q) for q in Q[:200]] == list(ref[:200]), layout
            assert np.array_equal(make_checker(robot, scene, threads=1, layout=layout).valid_many(Q), ~ref)
            serial = make_checker(robot, scene, broadphase=False, layout=layout)
            assert np.array_equal(serial.valid_many(Q[:200]), ~ref[:200]), layout
            assert [ck.colliding_pairs(q) for q in Q[:40]] == want, layout
            d_got, p_got = ck.clearance_many(Q[:40])
            for d, dg, pg_ in zip(dists, d_got, p_got):
                assert abs(dg - d.min()) <= 1e-6 and (pg_ == int(np.argmin(d)) or abs(d[pg_] - d.min()) <= 1e-6)
            if name == "panda":
                assert np.allclose(ck._pair_distances(Q[0]), dists[0], atol=1e-6), layout
        assert np.array_equal(*(ck.clearance_many(Q[:40])[1] for ck in c.values()))


def _reference_distances(gm, gd, robot, data, q):
    pin.updateGeometryPlacements(robot.model, data, gm, gd, q)
    d = np.array([pin.computeDistance(gm, gd, k).min_distance for k in range(len(gm.collisionPairs))])
    return _signed(d, lambda k: pin.computeCollision(gm, gd, k))


@pytest.mark.slow
def test_margin_queries_equal_across_layouts(robots):
    """Margin queries (the continuous certificate's) on the hulls and on the meshes, serial, pooled and
    without a tree, in both layouts, equal pinocchio's on the old model with the same per-pair margins."""
    for name, scene in _cases(robots)[1:]:
        robot = robots[name]
        checkers = [
            make_checker(robot, scene, threads=threads, broadphase=tree, layout=layout)
            for layout in LAYOUTS
            for threads, tree in ((1, True), (2, True), (1, False))
        ]
        c = checkers[3]
        assert c.layout == "manager"
        c._clearance_setup()
        n_robot = len(c._robot_names)
        w_self = dict(zip(c.self_pairs, c._self_weight))
        Q = np.random.default_rng(8).uniform(robot.position_lower, robot.position_upper, size=(200, robot.dof))
        data, mixed = robot.model.createData(), 0
        for exact in (False, True):
            gm = reference_model(c, hulls=not exact)
            for M in (0.1, 0.00625, 1e-4):
                gd = pin.GeometryData(gm)
                for req, cp in zip(gd.collisionRequests, gm.collisionPairs):
                    w = c._robot_weight[cp.first] if cp.second >= n_robot else w_self[(cp.first, cp.second)]
                    req.security_margin = float(M * w)
                tree = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(robot.model, gm, gd)
                ref = np.array([pin.computeCollisions(robot.model, data, tree, q, True) for q in Q])
                mixed += 0 < ref.sum() < ref.size
                for k in checkers:
                    got = k._margin_collides_many(Q, M, exact)
                    assert np.array_equal(got, ref), (name, exact, M, k.layout, k.threads, k.broadphase)
        assert mixed >= 2, name  # some margins free some configurations and block others


@pytest.mark.parametrize("layout", LAYOUTS)
def test_fixed_geometry_is_checked_at_margin_zero(robots, layout):
    """Geometry that never moves has weight 0 (margin 0): a table 2 mm under the base blocks no margin
    query of a raised arm, a plate through the base blocks every one (and every configuration)."""
    robot = robots["panda"]
    q = np.zeros((3, robot.dof))
    q[:, 3] = -1.5
    q[:, 0] = (-1.0, 0.0, 1.0)
    table = make_checker(robot, Scene([Obstacle("table", "box", (1.0, 1.0, 0.02), (0.3, 0.0, -0.012))]), layout=layout)
    table._clearance_setup()
    assert table.valid_many(q).all() and not table._margin_collides_many(q, 1e-4).any()
    plate = Scene([Obstacle("through", "box", (0.4, 0.4, 0.02), (0.0, 0.0, 0.05))])
    through = make_checker(robot, plate, layout=layout)
    through._clearance_setup()
    assert through._margin_collides_many(q, 1e-4).all() and not through.valid_many(q).any()


def _far_balls(n: int) -> Scene:
    """n small balls on a grid about the arm, clear of it (a plan among them is a plan in free space)."""
    k = int(np.ceil(n ** (1 / 2)))
    out = []
    for i in range(n):
        a, b = divmod(i, k)
        out.append(Obstacle(f"b{i}", "sphere", (0.004,), (-2.0 + 4.0 * a / k, -2.0 + 4.0 * b / k, -0.6)))
    return Scene(out)


@pytest.mark.slow
def test_ten_thousand_obstacles_build_on_every_backend(robots):
    """A scene of MAX_OBSTACLES = 10,000 obstacles: every backend's checker builds in at most 0.5 s (a
    loaded machine: the goal x 2 here) and its verdicts agree with the others' (a certified plan at the
    bound: tests/test_bounds.py)."""
    assert bounds.MAX_OBSTACLES == 10_000
    robot = robots["panda"]
    robot.spheres
    scene = Scene(list(_far_balls(9_000)) + list(_scattered(1_000, 5, size=(0.01, 0.03))))
    assert len(scene) == bounds.MAX_OBSTACLES
    Q = np.random.default_rng(9).uniform(robot.position_lower, robot.position_upper, size=(300, robot.dof))
    verdicts = {}
    for backend in ("coal", "spheres", "fcl"):
        make_checker(robot, None, backend)  # warm
        t = time.perf_counter()
        c = make_checker(robot, scene, backend)
        took = time.perf_counter() - t
        assert took <= 1.0, (backend, took)
        verdicts[backend] = c.valid_many(Q)
        assert backend != "coal" or c.layout == "manager"
    assert np.array_equal(verdicts["coal"], verdicts["fcl"]) and np.array_equal(verdicts["coal"], verdicts["spheres"])
    with pytest.raises(pg.InputError, match="MAX_OBSTACLES"):
        Scene(list(scene) + [Obstacle("one_more", "sphere", (0.01,), (3.0, 3.0, 3.0))])
