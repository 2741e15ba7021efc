"""Continuous collision certificates (CollisionChecker.path_clearance): the motion bound, thin obstacles
between samples, query counts far from obstacles, margin-query soundness, verifier fields, bad input."""

from __future__ import annotations

import json
import sys

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from pathgraph.geometry.clearance import MotionModel, motion_bound_matrix, pair_bound_matrix, polynomial_segments
from pathgraph.geometry.collision import CoalChecker, SceneSetChecker, make_checker
from pathgraph.errors import InputError, PathError
from pathgraph.geometry.path import SubPath
from pathgraph.geometry.problem import mbm_robot
from pathgraph.plans.plan import Motion, Piece
from test_coal_scene import reference_model  # the old coal checker's model
from pathgraph.geometry.scene import Obstacle, Scene
from pathgraph.plans.verify import verify


Q_READY = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])


@pytest.fixture(scope="module")
def sweep() -> pg.LinearPath:
    qa, qb = Q_READY.copy(), Q_READY.copy()
    qa[0], qb[0] = -1.0, 1.3  # joint 1 sweeps 2.3 rad
    return pg.LinearPath(qa, qb)


def world_points(robot, Q, per_geometry: int | None = None, seed: int = 0):
    """World positions (n, points, 3) of the robot's collision-mesh vertices at the rows of Q, and the
    geometry index of each point."""
    gm = robot.collision_model
    rng = np.random.default_rng(seed)
    local, owner = [], []
    for g, go in enumerate(gm.geometryObjects):
        geom = go.geometry
        if hasattr(geom, "vertices"):
            v = np.asarray(geom.vertices(), float)
        else:  # the fingertip boxes: corners
            v = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * np.asarray(geom.halfSide)
        if per_geometry is not None and len(v) > per_geometry:
            v = v[rng.choice(len(v), per_geometry, replace=False)]
        local.append(v)
        owner.append(np.full(len(v), g))
    owner = np.concatenate(owner)
    gd = pin.GeometryData(gm)
    data = robot.model.createData()
    out = np.empty((Q.shape[0], owner.size, 3))
    for n, q in enumerate(Q):
        pin.updateGeometryPlacements(robot.model, data, gm, gd, q)
        out[n] = np.concatenate([v @ gd.oMg[g].rotation.T + gd.oMg[g].translation for g, v in enumerate(local)])
    return out, owner


def random_steps(robot, n: int, seed: int):
    """n pairs (q, q') within the limits: steps from 1e-3 rad to the whole range, some in one joint only."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.position_lower, robot.position_upper
    q = rng.uniform(lo, hi, size=(n, robot.dof))
    size = 10.0 ** rng.uniform(-3, 0.5, size=(n, 1))
    d = rng.normal(size=(n, robot.dof)) * size
    one = rng.random(n) < 0.2
    d[one] *= np.eye(robot.dof)[rng.integers(0, robot.dof, one.sum())]
    return q, np.clip(q + d, lo, hi)


# --------------------------------------------------------------------------- the motion bound
def test_motion_bound_never_exceeded_by_mesh_vertices(panda):
    """|p(q') - p(q)| <= R[g] @ |q' - q| for every vertex of every collision mesh, 3000 random steps."""
    R = motion_bound_matrix(panda)
    assert R.shape == (len(panda.collision_model.geometryObjects), panda.dof) and np.all(R >= 0)
    q, q2 = random_steps(panda, 3000, seed=1)
    P, owner = world_points(panda, q)
    P2, _ = world_points(panda, q2)
    moved = np.linalg.norm(P2 - P, axis=2)  # (steps, points)
    bound = np.abs(q2 - q) @ R.T  # (steps, geometries)
    ratio = moved / np.maximum(bound[:, owner], 1e-300)
    assert np.all(moved <= bound[:, owner] + 1e-12), f"bound exceeded: worst ratio {ratio.max():.4f}"
    assert ratio.max() > 0.3  # and not absurdly loose


@pytest.mark.slow
def test_local_motion_bound_and_self_pairs_never_exceeded(panda):
    """The configuration-dependent rows (boxes |q - q0| <= D) and the self-pair bound hold on random
    configurations inside random boxes; point-to-point distances of a self pair change by at most B_p."""
    rng = np.random.default_rng(2)
    mm = MotionModel(panda)
    n = 1500
    lo, hi = panda.position_lower, panda.position_upper
    q0 = rng.uniform(lo, hi, size=(n, panda.dof))
    D = 10.0 ** rng.uniform(-3, -0.5, size=(n, 1)) * rng.random((n, panda.dof))
    qa = np.clip(q0 + D * rng.uniform(-1, 1, size=D.shape), lo, hi)
    qb = np.clip(q0 + D * rng.uniform(-1, 1, size=D.shape), lo, hi)
    rows = mm.rows(q0, D)
    assert np.all(rows <= mm.R[None] + 1e-15)
    Pa, owner = world_points(panda, qa, per_geometry=40)
    Pb, _ = world_points(panda, qb, per_geometry=40)
    bound = np.einsum("ngd,nd->ng", rows, np.abs(qb - qa))
    assert np.all(np.linalg.norm(Pb - Pa, axis=2) <= bound[:, owner] + 1e-12)
    # self pairs: every point-to-point distance between the two geometries changes by at most B_p |Δq|
    pairs = pg.geometry.collision.self_collision_pairs(panda)
    B, common = pair_bound_matrix(panda, pairs, mm.R)
    assert np.all(B[common] == 0)
    dq = np.abs(qb - qa)
    for p, (i, j) in enumerate(pairs):
        a, b = owner == i, owner == j
        da = np.linalg.norm(Pa[:, a, None] - Pa[:, None, b], axis=3)
        db = np.linalg.norm(Pb[:, a, None] - Pb[:, None, b], axis=3)
        assert np.all(np.abs(db - da).max(axis=(1, 2)) <= dq @ B[p] + 1e-12), (i, j)


def test_polynomial_segments_are_exact(panda):
    rng = np.random.default_rng(3)
    w = rng.uniform(-1, 1, size=(6, panda.dof))
    spline = pg.SplinePath(w)
    herm = pg.HermitePath(w[0], w[1], w[2], w[3])
    paths = [
        pg.LinearPath(w[0], w[1]),
        herm,
        spline,
        pg.PolynomialPath(rng.normal(size=(panda.dof, 6))),
        pg.PiecewisePath(
            [pg.LinearPath(w[0], w[1]), pg.LinearPath(w[1], w[2]), herm.__class__(w[2], w[3], w[4], w[5])],
            [0.0, 0.2, 0.7, 1.0],
        ),
        SubPath(spline, 0.13, 0.81),
    ]
    s = np.linspace(0.0, 1.0, 401)
    for path in paths:
        breaks, C = polynomial_segments(path)
        i = np.clip(np.searchsorted(breaks, s, side="right") - 1, 0, breaks.size - 2)
        t = (s - breaks[i])[:, None]
        q = sum(C[i, k] * t**k for k in range(C.shape[1]))
        assert np.allclose(q, path(s), atol=1e-9), type(path).__name__


# --------------------------------------------------------------------------- thin obstacles, free paths
def test_thin_obstacle_between_two_samples(panda):
    """A 1 mm sphere on the way of the hand's outermost corner, midway between two consecutive 0.02 rad
    samples: the sampled check misses it, the continuous check reports it."""
    qa, qb = Q_READY.copy(), Q_READY.copy()
    qa[0], qb[0] = -1.0, 1.3
    qa[6] = qb[6] = 0.3  # hand turned so that a corner leads the sweep
    sweep = pg.LinearPath(qa, qb)
    free = make_checker(panda)
    s = free.path_samples(sweep, 0.02)
    k = s.size // 2
    s_mid = 0.5 * (s[k] + s[k + 1])
    # the vertex farthest from joint 1's axis at the midpoint, and a sphere just outside it
    P, owner = world_points(panda, sweep(np.array([s_mid])))
    radial = np.linalg.norm(P[0, :, :2], axis=1)
    v = int(np.argmax(radial))
    out = np.append(P[0, v, :2] / radial[v], 0.0)
    scene = Scene([Obstacle("thin", "sphere", [0.001], P[0, v] + 0.0005 * out)])
    c = make_checker(panda, scene)
    truth = ~CoalChecker(panda, scene, threads=1).valid_many(sweep(np.linspace(s[k], s[k + 1], 2001)))
    assert truth.any() and not truth[0] and not truth[-1]  # in collision between them only
    assert c.path_valid(sweep, 0.02)  # sampled: missed
    assert c.path_valid(sweep, 0.02, guarantee="sampled")
    res = c.path_clearance(sweep)  # continuous: caught
    assert not res.certified and not c.path_valid(sweep, 0.02, guarantee="continuous")
    assert s[k] < res.s < s[k + 1], (res, s[k], s[k + 1])
    assert "collision" in res.reason or "not certified" in res.reason
    # without the obstacle the continuous check certifies the same path
    assert make_checker(panda, Scene([scene["thin"].moved(position=[3.0, 3.0, 3.0])])).path_clearance(sweep).certified


def test_a_motion_through_an_obstacle_ends_early_at_a_colliding_centre(panda, sweep):
    """A stretch that runs through an obstacle is found in collision above the floor (path_clearance checks a
    spread of the centres failing their margin exactly, then all of them where one collides): few queries,
    and ``s`` a configuration in collision."""
    q = sweep(np.array([0.5]))[0]
    P, _ = world_points(panda, q[None])
    box = Obstacle("wall", "box", [0.3, 0.3, 0.3], P[0].mean(axis=0))  # about the arm's middle
    c = make_checker(panda, Scene([box]))
    res = c.path_clearance(sweep)
    assert not res.certified and res.reason.startswith("in collision at s = "), res
    assert not c.is_valid(sweep(np.array([res.s]))[0])
    assert not CoalChecker(panda, Scene([box]), threads=1).is_valid(sweep(np.array([res.s]))[0])
    assert res.queries < 300, res.queries


def test_free_path_needs_far_fewer_queries(panda, sweep):
    c = make_checker(panda, Scene([Obstacle("far", "box", [0.2, 0.2, 0.2], [3.0, 0.0, 0.5])]))
    res = c.path_clearance(sweep)
    n_sampled = c.path_samples(sweep, 0.02).size
    assert res.certified and res.reason is None and res.s is None
    assert res.queries * 5 <= n_sampled, (res.queries, n_sampled)
    assert res.min_clearance is not None and res.min_clearance > 0.01


@pytest.mark.slow
def test_margin_queries_are_sound_against_exact_distances(panda, mbm):
    """A passing margin query proves every pair at least its margin apart (exact mesh distances)."""
    scene = Scene.from_file(mbm / "box_panda" / "scene0001.yaml")
    c = CoalChecker(mbm_robot(mbm.parent), scene, threads=1)
    c._clearance_setup()
    rng = np.random.default_rng(4)
    robot = c.robot
    Q = rng.uniform(robot.position_lower, robot.position_upper, size=(120, robot.dof))
    pooled = CoalChecker(robot, scene, threads=2)  # >= 64 rows: the parallel pool
    gm = reference_model(c)  # the robot's geometry with every obstacle paired with it, as pinocchio holds it
    gd, data = pin.GeometryData(gm), robot.model.createData()
    n_robot = len(c._robot_names)
    weight = dict(zip(c.self_pairs, c._self_weight))
    w = np.array(
        [
            c._robot_weight[cp.first] if cp.second >= n_robot else weight[(cp.first, cp.second)]
            for cp in gm.collisionPairs
        ]
    )
    checked = 0
    for M in (0.1, 0.025, 0.00625):
        flags = c._margin_collides_many(Q, M)  # on the convex hulls
        assert np.array_equal(flags, pooled._margin_collides_many(Q, M))
        exact = c._margin_collides_many(Q, M, exact=True)  # on the meshes
        assert not np.any(exact & ~flags)  # hulls: never less strict
        for q, flag, flag_mesh in zip(Q, flags, exact):
            pin.computeDistances(robot.model, data, gm, gd, q)
            d = np.array([r.min_distance for r in gd.distanceResults])
            if not flag_mesh:
                checked += 1
                assert np.all(d >= M * w - 1e-6), (M, float(np.min(d - M * w)))
    assert checked > 0


@pytest.mark.parametrize("layout", ["model", "manager"])
def test_margins_set_in_place_equal_fresh_checkers(mbm, layout):
    """A checker's margin queries reuse one pool per model, its workers' margins set in place when the margin
    changes: margins going down and back up give the flags of a checker made fresh for each margin, serially
    and on the pool, on the hulls and on the meshes, in both layouts."""
    scene = Scene.from_file(mbm / "bookshelf_small_panda" / "scene0001.yaml")
    robot = mbm_robot(mbm.parent)
    rng = np.random.default_rng(9)
    Q = rng.uniform(robot.position_lower, robot.position_upper, size=(80, robot.dof))
    Q[::2] = 0.5 * (robot.position_lower + robot.position_upper) + 0.4 * rng.normal(size=(40, robot.dof))
    Q = np.clip(Q, robot.position_lower, robot.position_upper)
    reused = {threads: CoalChecker(robot, scene, threads=threads, layout=layout) for threads in (1, 2)}
    seen = set()
    for M, exact in ((0.1, False), (0.00625, False), (0.1, False), (0.025, True), (0.1, True), (0.025, False)):
        for threads, c in reused.items():
            got = c._margin_collides_many(Q, M, exact)
            fresh = CoalChecker(robot, scene, threads=threads, layout=layout)._margin_collides_many(Q, M, exact)
            assert np.array_equal(got, fresh), (M, exact, threads)
            seen.add(tuple(got))
    assert len(seen) >= 2  # the margins change the answers


def test_hull_model_never_misses_a_mesh_collision(mbm):
    """The margin queries run on convex hulls: every pair the meshes find in collision, the hulls do too
    (a hull contains its mesh; link 6's mesh is not convex)."""
    robot = mbm_robot(mbm.parent)
    rng = np.random.default_rng(5)
    Q = rng.uniform(robot.position_lower, robot.position_upper, size=(800, robot.dof))
    c = CoalChecker(robot, Scene.from_file(mbm / "box_panda" / "scene0001.yaml"), threads=1)
    hulls, gm, data = reference_model(c, hulls=True), reference_model(c), robot.model.createData()
    kinds = [type(go.geometry).__name__ for go in hulls.geometryObjects[: len(c._robot_names)]]
    assert kinds == ["Convex"] * len(kinds)  # really on hulls
    own = c._hull_model()
    assert c._hull_model() is own and CoalChecker(robot, c.scene, threads=1)._hull_model() is not own
    gd_mesh, gd_hull = pin.GeometryData(gm), pin.GeometryData(hulls)
    both = 0
    for q in Q:
        pin.computeCollisions(robot.model, data, gm, gd_mesh, q, False)
        pin.computeCollisions(robot.model, data, hulls, gd_hull, q, False)
        mesh = np.array([r.isCollision() for r in gd_mesh.collisionResults])
        hull = np.array([r.isCollision() for r in gd_hull.collisionResults])
        assert not np.any(mesh & ~hull)
        both += int(mesh.sum())
    assert both > 50  # collisions were there to miss


def test_scene_set_and_backends(panda, sweep):
    hand = panda.frame_position(sweep(0.5), "panda_hand")[0]
    blocking = Scene([Obstacle("b", "box", [0.3, 0.3, 0.3], hand)])
    empty = Scene([Obstacle("far", "sphere", [0.1], [3.0, 3.0, 3.0])])
    assert not make_checker(panda, blocking).path_clearance(sweep).certified
    s = SceneSetChecker(panda, [blocking, empty])
    assert s.continuous and s.path_clearance(sweep).certified and s.path_valid(sweep, guarantee="continuous")
    assert not SceneSetChecker(panda, [blocking]).path_clearance(sweep).certified
    fcl = make_checker(panda, backend="fcl")
    with pytest.raises(InputError, match="no continuous check"):
        fcl.path_clearance(sweep)


@pytest.mark.slow
def test_a_workcell_of_50_instances_is_checked_through_its_union(panda, sweep):
    """50 instances of 21 obstacles (1,050 in all, refused when MAX_OBSTACLES was 1,000) make a scene set
    whose union is built (bounded by MAX_OBSTACLES x instances), and every verdict is "free in some
    instance", as brute force says."""
    from pathgraph import bounds

    rng = np.random.default_rng(3)
    base = rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 1.0], size=(60, 3))
    base = base[np.linalg.norm(base[:, :2], axis=1) > 0.25][:21]  # none through the base
    shift = rng.uniform(-0.15, 0.15, size=(50, 3))
    scenes = [
        Scene(
            [
                Obstacle(
                    f"o{i}",
                    ("box", "sphere", "cylinder")[i % 3],
                    ((0.2, 0.1, 0.15), (0.08,), (0.2, 0.06))[i % 3],
                    p + d,
                )
                for i, p in enumerate(base)
            ]
        )
        for d in shift
    ]
    cell = SceneSetChecker(panda, scenes)
    assert cell.union is not None and len(cell.union.scene) == 1_050
    Q = np.random.default_rng(4).uniform(panda.position_lower, panda.position_upper, size=(300, 7))
    each = np.array([make_checker(panda, s).valid_many(Q) for s in scenes])
    assert np.array_equal(cell.valid_many(Q), each.any(axis=0))
    assert 0 < each.any(axis=0).sum() < Q.shape[0] and (each.any(axis=0) != each.all(axis=0)).any()
    assert [cell.is_valid(q) for q in Q[:40]] == list(each.any(axis=0)[:40])
    assert np.array_equal(cell.free_count(Q), each.sum(axis=0))
    free_in = [make_checker(panda, s).path_valid(sweep) for s in scenes]
    assert cell.path_valid(sweep) == any(free_in)
    small = SceneSetChecker(panda, scenes[:2])
    assert small.union is not None and np.array_equal(small.valid_many(Q), each[:2].any(axis=0))
    # the union's bound is MAX_OBSTACLES x instances: instances at the bound make a union past it
    one = Scene([Obstacle(f"b{i}", "sphere", (0.01,), (3.0 + 0.05 * (i % 100), 3.0 + 0.05 * (i // 100), 3.0))
                 for i in range(bounds.MAX_OBSTACLES)])  # fmt: skip
    big = SceneSetChecker(panda, [one, one])
    assert len(big.union.scene) == 2 * bounds.MAX_OBSTACLES and big.is_valid(Q_READY)


def test_joint_limits_between_samples(panda):
    """A cubic overshooting a joint limit between its ends is not certified."""
    q0 = Q_READY.copy()
    q1 = Q_READY.copy()
    q0[3] = q1[3] = -0.2  # joint 4 upper limit -0.0698
    dq = np.zeros(panda.dof)
    dq[3] = 1.0
    path = pg.HermitePath(q0, q1, dq, -dq)  # bulges up to -0.2 + 0.25
    c = make_checker(panda)
    res = c.path_clearance(path)
    assert not res.certified and "limits" in res.reason and "panda_joint4" in res.reason


# --------------------------------------------------------------------------- the verifier
def _motion(panda, path):
    """A jerk-limited motion along ``path`` (the Panda has Franka's jerk limits; the verifier checks them)."""
    from pathgraph.plans.jerk import jerk_limited

    ras = pg.reach_avoid_set(panda, path, n_grid=60, margin=0.05)
    return Motion(jerk_limited(panda, (Piece("p", path, ras.time_optimal(0.0), 0.0, "start", None),)))


def test_certificate_fields(panda, sweep):
    path = pg.LinearPath(sweep(0.4), sweep(0.6))
    motion = _motion(panda, path)
    cont = verify(panda, motion, scene=Scene.empty())
    assert cont.passed, cont.reason
    d = json.loads(json.dumps(cont.to_dict()))
    assert d["collision_guarantee"] == "continuous" and d["min_clearance"] > 0
    assert d["checks"]["collision"]["guarantee"] == "continuous" and d["collision_checks"] > 0
    samp = verify(panda, motion, scene=Scene.empty(), collision="sampled", resolution=0.02)
    d = samp.to_dict()
    assert samp.passed and d["collision_guarantee"] == "sampled" and d["min_clearance"] is None
    assert "collision_resolution" in d["checks"]
    assert verify(panda, motion).to_dict()["collision_guarantee"] is None  # no scene: not checked
    assert verify(panda, motion, scene=Scene.empty(), collision_backend="fcl").collision_guarantee == "sampled"
    # a thin obstacle between samples: the continuous certificate fails with a reason, the sampled passes
    t = 0.5 * motion.duration
    q = motion.state(np.array([t]))[0][0]
    P, _ = world_points(panda, q[None])
    radial = np.linalg.norm(P[0, :, :2], axis=1)
    v = int(np.argmax(radial))
    thin = Scene([Obstacle("thin", "sphere", [0.001], P[0, v] + 0.0005 * np.append(P[0, v, :2] / radial[v], 0))])
    bad = verify(panda, motion, scene=thin)
    assert not bad.passed and "collision not certified" in bad.reason and bad.checks["collision"]["t"] > 0
    with pytest.raises(InputError, match="collision must be"):
        verify(panda, motion, scene=Scene.empty(), collision="dense")
    # fail_fast: a limit already failed (velocity limits halved), the collision check is not made; by default
    # it is, and finds the thin obstacle as well
    slow = panda.with_limits(velocity_limit=0.5 * panda.velocity_limit)
    full, fast = verify(slow, motion, scene=thin), verify(slow, motion, scene=thin, fail_fast=True)
    assert not full.passed and not fast.passed and full.reason == fast.reason and "velocity" in fast.reason
    assert not full.checks["collision"]["passed"] and "collision" not in fast.checks
    assert fast.collision_guarantee is None and fast.collision_checks == 0
    assert verify(panda, motion, scene=thin, fail_fast=True).checks["collision"]["passed"] is False


# --------------------------------------------------------------------------- bad input
class _Opaque:
    dof = 7

    def __call__(self, s, order=0):
        return np.zeros((np.size(s), 7))


@pytest.mark.parametrize(
    "call, exc, fragment",
    [
        (lambda c, p: c.path_clearance("not a path"), InputError, "pathgraph path"),
        (lambda c, p: c.path_clearance(pg.LinearPath([0.0, 0.0], [1.0, 1.0])), InputError, "joints"),
        (lambda c, p: c.path_clearance(p, floor=0.0), InputError, "floor"),
        (lambda c, p: c.path_clearance(p, floor=float("nan")), InputError, "floor"),
        (lambda c, p: c.path_clearance(p, floor=True), InputError, "floor"),
        (lambda c, p: c.path_clearance(p, floor=1e-7), InputError, "at least"),
        (lambda c, p: c.path_clearance(p, floor="x"), InputError, "floor must be a number"),
        (lambda c, p: c.path_clearance(p, "x", 0.4), InputError, "s0 and s1 must be numbers"),
        (lambda c, p: c.path_clearance(p, 0.6, 0.4), InputError, "s0 <= s1"),
        (lambda c, p: c.path_clearance(p, -0.1, 0.4), InputError, "s0 <= s1"),
        (lambda c, p: c.path_clearance(_Opaque()), PathError, "cannot bound"),
        (lambda c, p: c.path_valid(p, 0.02, guarantee="exact"), InputError, "guarantee"),
    ],
)
def test_bad_input(panda, sweep, call, exc, fragment):
    c = make_checker(panda)
    with pytest.raises(exc, match=fragment):
        call(c, sweep)


def test_point_stretch_and_substretch(panda, sweep):
    c = make_checker(panda)
    assert c.path_clearance(sweep, 0.3, 0.3).certified
    sub = c.path_clearance(sweep, 0.2, 0.4)
    assert sub.certified and sub.queries <= c.path_clearance(sweep).queries


def test_query_budget_and_the_verifiers_fallback(panda, sweep, monkeypatch):
    """A continuous proof that needs more queries than its budget is inconclusive (not certified, with the
    reason); the verifier's default mode then checks the motion by sampling and says so."""
    near = Scene([Obstacle("near", "box", [0.2, 0.2, 0.2], [0.75, 0.0, 0.4])])
    c = make_checker(panda, near)
    full = c.path_clearance(sweep)
    tight = c.path_clearance(sweep, max_queries=3)
    assert full.queries > 3 and not tight.certified and tight.inconclusive and "queries" in tight.reason
    assert not full.inconclusive
    for bad in (0, -1, 2.5, True, "10"):
        with pytest.raises(InputError, match="max_queries"):
            c.path_clearance(sweep, max_queries=bad)
    path = pg.LinearPath(sweep(0.4), sweep(0.6))
    motion = _motion(panda, path)
    free = Scene.empty()
    vmod = sys.modules["pathgraph.plans.verify"]
    assert verify(panda, motion, scene=free).collision_guarantee == "continuous"
    monkeypatch.setattr(vmod, "CONTINUOUS_MIN_QUERIES", 1)
    monkeypatch.setattr(vmod, "CONTINUOUS_BUDGET", 1e-9)
    cert = verify(panda, motion, scene=free)
    assert cert.passed and cert.collision_guarantee == "sampled" and cert.min_clearance is None
    assert "queries" in cert.checks["collision"]["continuous_reason"]
    strict = verify(panda, motion, scene=free, collision="continuous")  # explicit: no budget
    assert strict.passed and strict.collision_guarantee == "continuous"
