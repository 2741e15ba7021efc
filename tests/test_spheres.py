"""The conservative sphere model (pathgraph/geometry/spheres.py) and the "spheres" collision backend
(pathgraph/geometry/sphere_checker.py).

* containment, per link, of every vertex and of thousands of area samples of the verified collision meshes
  (and points of the primitives) — and a model shrunk by 1 % fails the same test, so the test can fail;
* ``at(q)`` against pinocchio's frame placements;
* conservative distances: a ball's signed distance to a box (numpy, here) never exceeds coal's distance of
  the geometry it covers;
* the backend's verdicts equal coal's on thousands of configurations in MotionBenchMaker scenes and in
  random scenes of boxes, cylinders and spheres (all three of its verdicts exercised), and so do
  ``path_valid`` and ``first_collision``;
* an obstacle inside a ball but off the surface is free (the exact tier decides it);
* the triangle-triangle test against coal's on random, touching and coplanar pairs;
* bad input.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pathgraph as pg
from pathgraph.errors import InputError
from pathgraph.geometry.collision import make_checker
from pathgraph.geometry.path import LinearPath
from pathgraph.geometry.problem import load_problems, mbm_robot
from pathgraph.geometry.scene import Obstacle, Scene
from pathgraph.geometry.spheres import SphereModel

FAMILIES = ("box_panda", "table_pick_panda", "bookshelf_small_panda")


@pytest.fixture(scope="module")
def mbm_panda(mbm) -> pg.Robot:
    return mbm_robot(mbm.parent)


def _link_frame(model: pin.Model, go) -> int:
    f = int(go.parentFrame)
    while model.frames[f].type != pin.FrameType.BODY:
        f = int(model.frames[f].parentFrame)
    return f


def link_points(robot: pg.Robot, samples: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Per link, points of its collision geometry in the link's frame: every mesh vertex, every edge's
    midpoint and ``samples`` area-weighted random points of its triangles; for a primitive, its corners (box)
    or extreme points and random points of its solid."""
    rng = np.random.default_rng(seed)
    model, out = robot.model, {}
    for go in robot.collision_model.geometryObjects:
        f = _link_frame(model, go)
        g = go.geometry
        if hasattr(g, "num_tris"):
            V = np.asarray(g.vertices(), dtype=float).reshape(-1, 3)
            T = np.array([[g.tri_indices(k)[c] for c in range(3)] for k in range(g.num_tris)], dtype=np.int64)
            C = V[T]  # (t, 3, 3)
            area = 0.5 * np.linalg.norm(np.cross(C[:, 1] - C[:, 0], C[:, 2] - C[:, 0]), axis=1)
            pick = rng.choice(len(C), size=samples, p=area / area.sum())
            u, v = rng.random(samples), rng.random(samples)
            flip = u + v > 1
            u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
            inside = C[pick, 0] + u[:, None] * (C[pick, 1] - C[pick, 0]) + v[:, None] * (C[pick, 2] - C[pick, 0])
            mids = 0.5 * (C + C[:, [1, 2, 0]])
            P = np.concatenate([V, mids.reshape(-1, 3), inside])
        elif type(g).__name__ == "Box":
            h = np.asarray(g.halfSide, dtype=float)
            corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * h
            P = np.concatenate([corners, rng.uniform(-h, h, size=(samples, 3))])
        else:  # pragma: no cover - the robots tested have meshes and boxes only
            pytest.fail(f"no sampler for {type(g).__name__}")
        world = P @ go.placement.rotation.T + go.placement.translation  # in the joint's frame
        link = model.frames[f]
        P = (world - link.placement.translation) @ link.placement.rotation  # in the link's frame
        out[link.name] = np.concatenate([out[link.name], P]) if link.name in out else P
    return out


# --------------------------------------------------------------------------- 1. the model holds the geometry
@pytest.mark.slow
@pytest.mark.parametrize("name", ["mbm", "panda", "ur5"])
def test_every_point_of_every_link_is_inside_a_ball(name, request):
    robot = request.getfixturevalue("mbm_panda" if name == "mbm" else name)
    sm = robot.spheres
    assert sm is robot.spheres  # built once
    assert sm.uncovered == ()
    points = link_points(robot, 3000)
    assert set(points) == set(sm.links)
    for link, P in points.items():
        inside = sm.contains(link, P)
        assert inside.all(), f"{link}: {np.sum(~inside)} of {len(P)} points outside every ball"
    assert sm.centers.shape == (sm.count, 3) and sm.radii.shape == (sm.count,) and sm.link_of.shape == (sm.count,)
    assert set(np.unique(sm.link_of)) == set(range(len(sm.links)))
    assert np.all(sm.radii > 0) and np.all(sm.radii <= 0.0101)  # leaves at most LEAF_RADIUS (+ round-off)
    with pytest.raises(ValueError):
        sm.radii[0] = 1.0  # read-only


@pytest.mark.slow
def test_a_shrunk_model_fails_the_containment_test(mbm_panda):
    """The containment test can fail: balls 1 % smaller leave points of the meshes out."""
    sm = mbm_panda.spheres
    small = SphereModel(
        sm.links, sm.centers, sm.radii * 0.99, sm.link_of, sm.uncovered, 0.0, sm.tree, sm.joint_of, sm._link_frames
    )
    points = link_points(mbm_panda, 3000)
    outside = {link: int(np.sum(~small.contains(link, P))) for link, P in points.items()}
    assert sum(outside.values()) > 0 and sum(v > 0 for v in outside.values()) >= 5, outside


def test_padding_inflates_every_ball(panda):
    sm, padded = panda.spheres, SphereModel.of(panda, padding=0.01)
    assert padded.padding == 0.01 and padded.count == sm.count
    assert np.allclose(padded.radii, sm.radii + 0.01) and np.allclose(padded.centers, sm.centers)
    for bad in (-0.01, float("nan"), "1cm", True):
        with pytest.raises(InputError, match="padding"):
            SphereModel.of(panda, padding=bad)


# --------------------------------------------------------------------------- 2. at(q)
def test_at_places_the_balls_with_pinocchio(mbm_panda):
    sm, model = mbm_panda.spheres, mbm_panda.model
    data = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(mbm_panda.position_lower, mbm_panda.position_upper)
        X = sm.at(q)
        pin.framesForwardKinematics(model, data, q)
        for li, name in enumerate(sm.links):
            M = data.oMf[model.getFrameId(name)]
            rows = sm.link_of == li
            assert np.allclose(X[rows], sm.centers[rows] @ M.rotation.T + M.translation, atol=1e-12), name
    with pytest.raises(InputError):
        sm.at(np.zeros(3))
    with pytest.raises(InputError, match="no link"):
        sm.contains("no_such_link", np.zeros((1, 3)))


# --------------------------------------------------------------------------- 3. conservative distances
def _box_signed_distance(X: np.ndarray, o: Obstacle) -> np.ndarray:
    """Signed distance of points X (n, 3) to obstacle ``o`` (box, cylinder or sphere), by numpy."""
    M = pin.XYZQUATToSE3(np.r_[o.position, o.orientation])
    P = (X - M.translation) @ M.rotation  # in the obstacle's frame
    if o.kind == "sphere":
        return np.linalg.norm(P, axis=1) - o.dims[0]
    if o.kind == "cylinder":
        height, radius = o.dims
        d = np.stack([np.hypot(P[:, 0], P[:, 1]) - radius, np.abs(P[:, 2]) - 0.5 * height], axis=1)
    else:
        d = np.abs(P) - 0.5 * np.asarray(o.dims)
    return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)


@pytest.mark.slow
@pytest.mark.parametrize("family", [*FAMILIES, "random"])
def test_ball_distances_never_exceed_coals(mbm, mbm_panda, family):
    """min over a link's balls of (distance of the centre to an obstacle - radius) <= coal's distance of the
    link's geometry to it; in contact (coal's distance <= 0) some ball overlaps it. The MotionBenchMaker scenes'
    boxes, and random poses of boxes, cylinders and spheres."""
    import coal

    from pathgraph.geometry.coal_checker import _coal_shape

    if family == "random":
        scene = random_scene(np.random.default_rng(4), 24)
    else:
        scene = load_problems(mbm / family, mbm_panda.joint_names, limit=1)[0].scene
    boxes = list(scene)  # every kind
    assert boxes
    sm, model, gm = mbm_panda.spheres, mbm_panda.model, mbm_panda.collision_model
    data, gdata = model.createData(), gm.createData()
    geom_link = [sm.links.index(model.frames[_link_frame(model, go)].name) for go in gm.geometryObjects]
    rng = np.random.default_rng(11)
    checked = contacts = 0
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for _ in range(40):
        q = rng.uniform(mbm_panda.position_lower, mbm_panda.position_upper)
        pin.updateGeometryPlacements(model, data, gm, gdata, q)
        X = sm.at(q)
        for o in boxes:
            ball = _box_signed_distance(X, o) - sm.radii
            shape = _coal_shape(o)
            tf = pin.XYZQUATToSE3(np.r_[o.position, o.orientation])
            for g, go in enumerate(gm.geometryObjects):
                res.clear()
                d = coal.distance(go.geometry, coal.Transform3s(gdata.oMg[g]), shape, coal.Transform3s(tf), req, res)
                lower = ball[sm.link_of == geom_link[g]].min()
                checked += 1
                if d <= 0:
                    contacts += 1
                    assert lower <= 1e-9, (go.name, o.name, lower)
                else:
                    assert lower <= d + 1e-7, (go.name, o.name, lower, d)
    assert checked > 1000 and contacts > 0


# --------------------------------------------------------------------------- 4. the backend = coal
def _compare(robot, scene, Q) -> dict:
    ref = make_checker(robot, scene).valid_many(Q)
    sph = make_checker(robot, scene, backend="spheres")
    got = sph.valid_many(Q)
    assert np.array_equal(got, ref), np.flatnonzero(got != ref)[:10]
    single = [sph.is_valid(q) for q in Q[:50]]
    assert single == list(ref[:50])
    return sph.stats


@pytest.mark.parametrize("family", FAMILIES)
def test_verdicts_equal_coals_on_mbm_scenes(mbm, mbm_panda, family):
    scene = load_problems(mbm / family, mbm_panda.joint_names, limit=1)[0].scene
    rng = np.random.default_rng(2025)
    Q = rng.uniform(mbm_panda.position_lower, mbm_panda.position_upper, size=(3000, mbm_panda.dof))
    stats = _compare(mbm_panda, scene, Q)
    assert min(stats.values()) > 0, stats  # free, in collision and uncertain verdicts all met


def _away_from_the_base(rng) -> np.ndarray:
    while True:  # an obstacle on the base (which never moves) would make every configuration collide
        p = rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 1.0])
        if np.hypot(p[0], p[1]) > 0.35:
            return p


def random_scene(rng, n: int) -> Scene:
    obs = []
    for k in range(n):
        kind = ("box", "cylinder", "sphere")[k % 3]
        size = 0.2 * (12 / n) ** (1 / 3)  # the same fraction of the workspace filled, whatever n
        dims = {"box": tuple(rng.uniform(0.1, 1, 3) * size), "cylinder": tuple(rng.uniform(0.1, 1, 2) * size)}
        q = rng.normal(size=4)
        obs.append(
            Obstacle(
                f"o{k}",
                kind,
                dims.get(kind, (float(rng.uniform(0.05, 0.5) * size),)),
                tuple(_away_from_the_base(rng)),
                tuple(q / np.linalg.norm(q)),
            )
        )
    return Scene(obs)


@pytest.mark.parametrize("name, n", [("panda", 12), ("ur5", 12), ("panda", 60)])
def test_verdicts_equal_coals_among_boxes_cylinders_and_spheres(name, n, request):
    """Random scenes of every kind (60 obstacles: the grid broadphase), the example Panda (finger boxes) and
    the UR5: the same verdicts as coal."""
    robot = request.getfixturevalue(name)
    rng = np.random.default_rng(n)
    Q = rng.uniform(robot.position_lower, robot.position_upper, size=(2000, robot.dof))
    stats = _compare(robot, random_scene(rng, n), Q)
    assert stats["free"] > 0 and stats["collision"] > 0, stats


def test_scene_arrays_agree_with_pinocchio_and_coal():
    """obstacle_arrays (one vectorised pass over the scene): rotations equal pinocchio's quaternion matrices,
    each bounding box holds coal's own AABB of the posed shape (and equals it for spheres and unrotated boxes)."""
    import coal

    from pathgraph.geometry.coal_checker import _coal_shape
    from pathgraph.geometry.scene import quaternion_matrices
    from pathgraph.geometry.sphere_checker import obstacle_arrays

    rng = np.random.default_rng(11)
    scene = random_scene(rng, 90)
    kind, R, P, H, lo, hi = obstacle_arrays(scene)
    Q = np.array([o.orientation for o in scene])
    assert np.allclose(quaternion_matrices(Q), R, atol=1e-12)
    for k, o in enumerate(scene):
        x, y, z, w = o.orientation
        assert np.allclose(R[k], pin.Quaternion(w, x, y, z).toRotationMatrix(), atol=1e-12)
        assert np.allclose(P[k], o.position)
        local, posed = (
            coal.CollisionObject(_coal_shape(o), coal.Transform3s(r, p))
            for r, p in ((np.eye(3), np.zeros(3)), (R[k], P[k]))
        )
        for box in (local, posed):
            box.computeAABB()
        assert np.allclose(H[k], local.getAABB().max_, atol=1e-12), o  # half dimensions: coal's local box
        if o.kind == "sphere":  # exact (coal bounds a posed sphere by its rotated local box: looser)
            assert np.allclose([lo[k], hi[k]], [P[k] - H[k], P[k] + H[k]], atol=1e-12)
        else:
            assert np.allclose([lo[k], hi[k]], [posed.getAABB().min_, posed.getAABB().max_], atol=1e-9), o
    unrotated = Scene([Obstacle("b", "box", (0.2, 0.4, 0.6), (1.0, 2.0, 3.0))])
    _, _, _, H1, lo1, hi1 = obstacle_arrays(unrotated)
    assert (
        np.allclose(H1, [[0.1, 0.2, 0.3]])
        and np.allclose(lo1, [[0.9, 1.8, 2.7]])
        and np.allclose(hi1, [[1.1, 2.2, 3.3]])
    )
    assert [a.shape for a in obstacle_arrays(Scene())] == [(0,), (0, 3, 3), (0, 3), (0, 3), (0, 3), (0, 3)]


def test_a_scene_of_ten_thousand_obstacles(panda):
    """10,000 small obstacles about the arm (MAX_OBSTACLES): the spheres checker builds in time linear in
    them (coal shapes made only for flagged pairs) and gives python-fcl's verdicts on the same scene."""
    rng = np.random.default_rng(3)
    where = [_away_from_the_base(rng) * [1.2, 1.2, 1.2] for _ in range(10_000)]
    scene = Scene(
        Obstacle(f"o{k}", ("box", "cylinder", "sphere")[k % 3], ((0.012,) * 3, (0.02, 0.01), (0.008,))[k % 3], tuple(p))
        for k, p in enumerate(where)
    )
    sph = make_checker(panda, scene, backend="spheres")
    assert len(sph._shapes) == 0  # nothing of coal's built up front
    Q = rng.uniform(panda.position_lower, panda.position_upper, size=(400, panda.dof))
    ref = make_checker(panda, scene, backend="fcl").valid_many(Q)
    got = sph.valid_many(Q)
    assert np.array_equal(got, ref), np.flatnonzero(got != ref)[:10]
    assert 0 < ref.mean() < 1, ref.mean()  # both verdicts met
    assert 0 < len(sph._shapes) < len(scene)  # the exact tier made the shapes it needed, only those


def test_paths_equal_coals(mbm, mbm_panda):
    scene = load_problems(mbm / "bookshelf_small_panda", mbm_panda.joint_names, limit=1)[0].scene
    coal_c, sph = make_checker(mbm_panda, scene), make_checker(mbm_panda, scene, backend="spheres")
    rng = np.random.default_rng(5)
    lo, hi = mbm_panda.position_lower, mbm_panda.position_upper
    results = []
    for _ in range(40):
        path = LinearPath(rng.uniform(lo, hi), rng.uniform(lo, hi))
        assert sph.path_valid(path, 0.02) == coal_c.path_valid(path, 0.02)
        first = coal_c.first_collision(path, 0.02)
        assert sph.first_collision(path, 0.02) == first
        results.append(first is None)
    assert 0 < sum(results) < len(results)  # free and colliding paths both met


def test_the_serial_path_pass_equals_coals_and_stops_at_the_first_collision(mbm, mbm_panda):
    """Paths of up to _SERIAL_SAMPLES samples are checked in one compiled pass, coarse to fine: the same
    verdicts as coal's on short lines near the shelf (uncertain samples among them, left to coal) and on
    splines; the pass visits rows in the order given and marks the rows after the first collision free."""
    from pathgraph.geometry import sphere_checker as sc
    from pathgraph.geometry.collision import coarse_to_fine
    from pathgraph.geometry.path import SplinePath

    scene = load_problems(mbm / "bookshelf_small_panda", mbm_panda.joint_names, limit=1)[0].scene
    coal_c, sph = make_checker(mbm_panda, scene), make_checker(mbm_panda, scene, backend="spheres")
    rng = np.random.default_rng(11)
    lo, hi = mbm_panda.position_lower, mbm_panda.position_upper
    free = [q for q in rng.uniform(lo, hi, (400, mbm_panda.dof)) if coal_c.is_valid(q)][:60]
    paths = [LinearPath(a, a + rng.normal(0, 0.15, a.size)) for a in free[:40]]
    bends = [np.stack([a, a + rng.normal(0, 0.05, a.size), a + rng.normal(0, 0.08, a.size)]) for a in free[40:]]
    paths += [SplinePath(w) for w in bends]
    n = [len(sph.path_samples(p, 0.02)) for p in paths]
    assert max(n) <= sc._SERIAL_SAMPLES  # every one in the serial pass
    before = dict(sph.stats)
    got = [sph.path_valid(p, 0.02) for p in paths]
    assert got == [coal_c.path_valid(p, 0.02) for p in paths]
    assert 0 < sum(got) < len(got)
    assert sph.stats["uncertain"] > before["uncertain"]  # the exact tier decided some samples
    # the pass itself: rows visited in order, to the first collision
    R = rng.uniform(lo, hi, (600, mbm_panda.dof))
    v, _, _ = sph.verdicts(R)
    Q = R[v == sc.FREE][:200].copy()  # free rows, and where the pass visits its 50th and 120th: collisions
    order = np.ascontiguousarray(coarse_to_fine(len(Q)))
    Q[order[[50, 120]]] = R[v == sc.COLLISION][:2]
    Q = np.ascontiguousarray(Q)
    ref, _, _ = sph.verdicts(Q)
    verdict, nflags, flags = (np.full(len(Q), -1), np.empty(len(Q), np.int64), np.empty((len(Q), 16, 3), np.int64))
    sc._check_serial(
        Q, order, sph._kin, sph._tree, sph._obs, sph._grid, sph._pairs, sc._INSIDE_EPS,
        verdict, nflags, flags, True, *sph._scratch,
    )  # fmt: skip
    hit = int(np.argmax(ref[order] == sc.COLLISION))
    assert hit == 50
    assert np.array_equal(verdict[order[: hit + 1]], ref[order[: hit + 1]])
    assert np.all(verdict[order[hit + 1 :]] == sc.FREE)


@pytest.mark.parametrize("backend", ["spheres", "coal", "fcl"])
def test_paths_valid_is_path_valid_per_path(mbm, mbm_panda, backend):
    """The batch (one check of every path's samples) gives each path's own verdict, free and colliding
    paths mixed, short paths among long ones; a path outside the joint limits is invalid."""
    scene = load_problems(mbm / "bookshelf_small_panda", mbm_panda.joint_names, limit=1)[0].scene
    checker = make_checker(mbm_panda, scene, backend=backend)
    rng = np.random.default_rng(8)
    lo, hi = mbm_panda.position_lower, mbm_panda.position_upper
    paths = []
    for k in range(30):
        a = rng.uniform(lo, hi)
        paths.append(LinearPath(a, a + rng.normal(0, 0.05 if k % 2 else 0.6, a.size)))
    paths.append(LinearPath(lo, lo - 0.1))  # outside the limits
    got = checker.paths_valid(paths, 0.02)
    want = np.array([checker.path_valid(p, 0.02) for p in paths])
    assert np.array_equal(got, want), np.flatnonzero(got != want)
    assert 0 < want.sum() < len(want) - 1 and not got[-1]
    assert checker.paths_valid([], 0.02).shape == (0,)


def test_an_obstacle_in_a_ball_but_off_the_surface_is_free(panda):
    """A 1 mm cube 4.5 mm off the link's surface, inside one of its balls: the balls do not clear it, the
    triangles the ball holds (or coal) do — free, as coal says; centred on the vertex it is a collision.
    The padding of a padded model costs no plan either."""
    q = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])
    model, gm = panda.model, panda.collision_model
    data, gdata = model.createData(), gm.createData()
    pin.updateGeometryPlacements(model, data, gm, gdata, q)
    g = next(k for k, go in enumerate(gm.geometryObjects) if go.name.startswith("panda_link4"))
    geom = gm.geometryObjects[g].geometry
    V = np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
    M = gdata.oMg[g]
    W = V @ M.rotation.T + M.translation
    centre = W.mean(axis=0)
    v = W[np.argmax(np.linalg.norm(W - centre, axis=1))]  # an outermost vertex
    out = (v - centre) / np.linalg.norm(v - centre)
    X, R = panda.spheres.at(q), panda.spheres.radii
    for offset, free in ((0.0045, True), (0.0, False)):  # 0: the cube holds the vertex
        p = v + out * offset
        assert np.any(np.linalg.norm(X - p, axis=1) < R - 0.001), "the cube is not inside a ball"
        scene = Scene([Obstacle("nub", "box", (0.001, 0.001, 0.001), tuple(p))])
        assert make_checker(panda, scene).is_valid(q) is free
        for padding in (0.0, 0.02):
            assert make_checker(panda, scene, backend="spheres", padding=padding).is_valid(q) is free, padding


def test_options_and_bad_input(panda):
    sph = make_checker(panda, None, backend="spheres", padding=0.005, threads=1)
    assert sph.backend == "spheres" and sph.model.padding == 0.005
    assert sph.is_valid(np.zeros(panda.dof)) == make_checker(panda).is_valid(np.zeros(panda.dof))
    with pytest.raises(InputError, match="unknown option"):
        make_checker(panda, None, backend="spheres", broadphase="grid")
    with pytest.raises(InputError, match="padding"):
        make_checker(panda, None, backend="spheres", padding=-1)
    with pytest.raises(InputError):
        sph.valid_many(np.zeros((3, 2)))


# --------------------------------------------------------------------------- 5. clearance_many, every backend
@pytest.mark.slow
def test_clearance_many_on_every_backend(mbm, mbm_panda):
    """The sign is the verdict; coal's and python-fcl's distances agree where free, on the same pair; the
    balls' distance bounds the clearance from below; bad input is refused."""
    scene = load_problems(mbm / "box_panda", mbm_panda.joint_names, limit=1)[0].scene
    rng = np.random.default_rng(8)
    Q = rng.uniform(mbm_panda.position_lower, mbm_panda.position_upper, size=(80, mbm_panda.dof))
    got = {}
    for backend in ("coal", "fcl", "spheres"):
        checker = make_checker(mbm_panda, scene, backend=backend)
        d, pair = checker.clearance_many(Q)
        assert d.shape == pair.shape == (len(Q),) and pair.dtype == np.int64
        assert np.array_equal(d >= 0, checker.valid_many(Q)), backend
        assert np.all((pair >= 0) & (pair < len(checker.pairs)))
        got[backend] = d, pair
        with pytest.raises(InputError):
            checker.clearance_many(np.zeros((2, 3)))
    (dc, pc), (df, pf) = got["coal"], got["fcl"]
    free = (dc > 0) & (df > 0)
    assert 0 < free.sum() < len(Q)
    assert np.allclose(dc[free], df[free], atol=1e-6) and np.array_equal(pc[free], pf[free])
    assert np.array_equal(got["spheres"][0], dc)
    sm, boxes = mbm_panda.spheres, list(scene)
    names = make_checker(mbm_panda, scene).pairs
    obstacle_nearest = [k for k in np.flatnonzero(free) if names[pc[k]][1].startswith("obstacle:")]
    assert obstacle_nearest
    for k in obstacle_nearest:  # the nearest pair is an obstacle's: the balls' distance is at most it
        X = sm.at(Q[k])
        ball = min((_box_signed_distance(X, o) - sm.radii).min() for o in boxes)
        assert ball <= dc[k] + 1e-7, (k, ball, dc[k])
    coal_free = make_checker(mbm_panda)
    d, pair = coal_free.clearance_many(Q[:5])
    assert np.all(pair >= 0) and np.all(np.isfinite(d))


# --------------------------------------------------------------------------- 6. the planner on it
@pytest.mark.slow
def test_library_plans_on_spheres_equal_coals(panda, tmp_path):
    """A library opened with backend="spheres" answers as with coal: the same routes and durations, every
    plan certified (the verifier reads its own geometry either way). Without RRTConnect bridges
    (``bridge_time=0``): those are OMPL's on coal and compiled on the spheres, and differ."""
    from library_builders.build import BuildOptions, build_library

    out = str(tmp_path / "lib.db")
    build_library(panda, out, BuildOptions(primitives=150, seed=4, n_grid=40), robot_name="panda")
    libs = {b: pg.Library.open(out, backend=b, bridge_time=0.0) for b in ("coal", "spheres")}
    scene = Scene(
        [
            Obstacle("post", "cylinder", (0.8, 0.05), (0.45, 0.25, 0.4)),
            Obstacle("b", "box", (0.1, 0.1, 0.1), (-0.4, 0.4, 0.3)),
        ]
    )
    checker = make_checker(panda, scene)
    rng = np.random.default_rng(9)
    configs = []
    while len(configs) < 8:
        q = rng.uniform(panda.position_lower, panda.position_upper)
        if checker.is_valid(q):
            configs.append(q)
    ok = 0
    for a, b in zip(configs[:4], configs[4:]):
        plans = {k: lib.plan(a, b, scene, direct=False, fallback=False, timeout=30) for k, lib in libs.items()}
        p, s = plans["coal"], plans["spheres"]
        assert p.ok == s.ok, (p.reason, s.reason)
        if p.ok:
            ok += 1
            assert s.certificate.passed and s.method == p.method
            assert s.route == p.route
            assert s.duration == pytest.approx(p.duration, rel=1e-9)
    assert ok >= 2, ok


def test_a_shape_without_a_cover_is_left_to_coal(panda):
    """A geometry of no closed-form cover (an ellipsoid here) leaves its link in ``uncovered``; its pairs always
    go to coal, and the verdicts stay coal's."""
    import coal

    gm = panda.collision_model.copy()
    k = next(i for i, go in enumerate(gm.geometryObjects) if go.name.startswith("panda_leftfinger"))
    gm.geometryObjects[k].geometry = coal.Ellipsoid(0.02, 0.015, 0.03)
    robot = panda.with_limits(collision_model=gm)
    sm = SphereModel.of(robot)
    assert sm.uncovered == ("panda_leftfinger",)
    rng = np.random.default_rng(21)
    Q = rng.uniform(robot.position_lower, robot.position_upper, size=(1500, robot.dof))
    stats = _compare(robot, random_scene(rng, 12), Q)
    assert stats["collision"] > 0 and stats["free"] > 0


@pytest.mark.parametrize("family", FAMILIES + ("random-60",))
def test_free_or_not_stops_early_and_agrees(mbm, mbm_panda, family):
    """``check_one`` with a flags row of no rows (planners/connect.py: only *free* counts) stops at the first
    pair the spheres cannot clear: FREE exactly where the full verdict is FREE, on the same workspace one
    configuration after another (60 obstacles: the grid's stamps survive the early returns)."""
    from pathgraph.geometry.sphere_checker import FREE, check_one, scratch

    rng = np.random.default_rng(7)
    if family == "random-60":
        scene = random_scene(rng, 60)
    else:
        scene = load_problems(mbm / family, mbm_panda.joint_names, limit=1)[0].scene
    sph = make_checker(mbm_panda, scene, backend="spheres")
    lo, hi = mbm_panda.position_lower, mbm_panda.position_upper
    walks = rng.uniform(lo, hi, size=(30, 1, 7)) + np.cumsum(rng.normal(scale=0.01, size=(30, 50, 7)), axis=1)
    Q = np.clip(walks.reshape(-1, 7), lo, hi)  # as the trees' motions: each configuration near the last
    full, _, _ = sph.verdicts(Q)
    ck = (*sph.kernel(), np.empty((0, 3), dtype=np.int64), scratch())
    quick = np.array([check_one(q, *ck)[0] for q in Q])
    assert np.array_equal(quick == FREE, full == FREE)
    assert 0 < np.sum(full == FREE) < len(Q) and np.any(full == 2)  # both kinds met, uncertain ones too


def test_triangle_pairs_agree_with_coal():
    """``tri_tri`` (17 separating axes, made one at a time) against coal's GJK on two TriangleP shapes: apart
    where coal finds no contact, intersecting where coal finds one — on random pairs near each other, pairs
    pushed into touching (one vertex moved onto the other triangle's plane, just in front of or behind it) and
    coplanar pairs; "too close to tell" only for coplanar ones (touching within eps: in one plane)."""
    import coal

    from pathgraph.geometry.narrowphase import tri_tri

    rng = np.random.default_rng(3)
    req, eps = coal.CollisionRequest(), 1e-6
    counts = np.zeros(3, dtype=int)
    for k in range(3000):
        T = rng.normal(size=(3, 3)) * 0.02
        U = rng.normal(size=(3, 3)) * 0.02 + rng.normal(size=3) * 0.015
        if k % 3 == 1:  # a vertex of U put 1e-4 in front of or behind T's plane, over T's centroid
            n = np.cross(T[1] - T[0], T[2] - T[0])
            n /= np.linalg.norm(n)
            U[0] = T.mean(axis=0) + rng.choice([-1e-4, 1e-4]) * n
        elif k % 3 == 2:  # coplanar
            T[:, 2] = U[:, 2] = 0.0
        v = tri_tri(T, U, eps)
        counts[v] += 1
        tris = [coal.TriangleP(*map(np.ascontiguousarray, X)) for X in (T, U)]
        hit = coal.collide(tris[0], coal.Transform3s(), tris[1], coal.Transform3s(), req, coal.CollisionResult())
        if v != 2:
            assert bool(hit) == (v == 1), (k, v, T, U)
        else:  # too close to tell: only a coplanar pair (in contact within eps: in one plane)
            assert k % 3 == 2, (k, T, U)
    assert counts[0] > 300 and counts[1] > 300, counts
