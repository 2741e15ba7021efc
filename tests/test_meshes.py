"""Collision geometry read from its files (pathgraph/geometry/meshes.py), not through pinocchio's assimp load.

* link6.obj of the MotionBenchMaker Panda: pinocchio garbles it, the robot's model and trimesh agree with
  the file; the report says link 6 (only) was rebuilt;
* the text OBJ and numpy STL readers against trimesh on every mesh of the MBM Panda and of
  example-robot-data's panda and ur5 (whose pinocchio loads are right: nothing rebuilt);
* crafted files: OBJ groups, materials, lines, relative indices, quads (one concave); malformed OBJs; URDF
  scale, origin and two collisions on a link; binary, ASCII and broken STL; COLLADA units and up axis;
* the difference matters: an obstacle (and a self-collision) only the true link 6 touches is free for a
  checker on pinocchio's load and a collision for the robot's checker and for verify;
* the robot's checker and the verifier's (coal and fcl) agree on MotionBenchMaker scenes;
* the certificate names the geometry it checked.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
import trimesh

import pathgraph as pg
from pathgraph.errors import InputError, RobotError
from pathgraph.geometry.collision import make_checker
from pathgraph.geometry.meshes import (
    READER,
    coal_mesh,
    geometry_digest,
    independent_collision_model,
    read_mesh,
    same_triangles,
    urdf_collisions,
)
from pathgraph.geometry.problem import load_problems, mbm_robot
from pathgraph.geometry.scene import Obstacle, Scene
from pathgraph.plans.plan import Motion, Piece
from pathgraph.plans.verify import verifier_checker, verifier_robot, verify

from conftest import shared_path  # noqa: E402  (shared/ beside the checkout)

MBM_PANDA = shared_path("data", "motionbenchmaker", "robots", "panda")
LINK6 = MBM_PANDA / "meshes" / "collision" / "link6.obj"
FAMILIES = ("box_panda", "table_pick_panda", "bookshelf_small_panda")


# --------------------------------------------------------------------------- helpers
def bvh_triangles(geom) -> np.ndarray:
    """Triangles (m, 3, 3) of a coal BVH as it holds them (its vertices indexed by its triangles)."""
    V = np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
    T = np.array([[geom.tri_indices(k)[c] for c in range(3)] for k in range(geom.num_tris)], dtype=np.int64)
    return V[T]


def trimesh_triangles(path) -> np.ndarray:
    """Triangles (m, 3, 3) as trimesh reads the file: the third reader, neither assimp nor meshes.py."""
    m = trimesh.load(str(path), force="mesh", process=False)
    return np.asarray(m.vertices, dtype=float)[np.asarray(m.faces)]


def agreement(A, B) -> tuple[int, int, int, int]:
    """(matched of A, size of A, matched of B, size of B)."""
    a, b = same_triangles(A, B)
    return a, len(A), b, len(B)


def assert_same(A, B, what: str) -> None:
    a, na, b, nb = agreement(A, B)
    assert (a, b) == (na, nb), f"{what}: {a} of {na} triangles matched one way, {b} of {nb} the other"


def world_triangles(robot_model: pin.Model, gmodel: pin.GeometryModel, q, name: str) -> np.ndarray:
    """The triangles of geometry ``name`` of ``gmodel`` in the world frame at configuration q."""
    data, gd = robot_model.createData(), pin.GeometryData(gmodel)
    pin.updateGeometryPlacements(robot_model, data, gmodel, gd, np.asarray(q, dtype=float))
    g = gmodel.getGeometryId(name)
    M = gd.oMg[g]
    return bvh_triangles(gmodel.geometryObjects[g].geometry) @ M.rotation.T + M.translation


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def point_distance(p, geom, placement: pin.SE3 | None = None) -> float:
    """coal's distance from point p to a geometry (a 1 µm sphere at p; a BVH is its surface)."""
    tf = coal.Transform3s() if placement is None else coal.Transform3s(placement.rotation, placement.translation)
    return coal.distance(
        coal.Sphere(1e-6),
        coal.Transform3s(np.eye(3), np.asarray(p, dtype=float)),
        geom,
        tf,
        coal.DistanceRequest(),
        coal.DistanceResult(),
    )


class Still:
    """A motion that rests at q for ``duration`` seconds (what verify reads: duration, state, joins)."""

    def __init__(self, q, duration: float = 0.2):
        self.q = np.asarray(q, dtype=float)
        self.duration = float(duration)

    def state(self, t):
        n = np.atleast_1d(np.asarray(t, dtype=float)).size
        z = np.zeros((n, self.q.size))
        return np.tile(self.q, (n, 1)), z, z.copy()

    def joins(self):
        return []


def short_motion(robot, q, dq) -> Motion:
    """A time-optimal motion (torque margin 5 %) along the straight line q - dq -> q + dq, through q."""
    path = pg.LinearPath(q - dq, q + dq)
    profile = pg.reach_avoid_set(robot, path, n_grid=40, margin=0.05).time_optimal(0.0)
    return Motion((Piece("through", path, profile, 0.0, "start", None),))


# --------------------------------------------------------------------------- robots
@pytest.fixture(scope="module")
def mbm_panda(mbm) -> pg.Robot:
    return mbm_robot(mbm.parent)


@pytest.fixture(scope="module")
def raw_gmodel(mbm_panda) -> pin.GeometryModel:
    """pinocchio's own load of the MBM Panda's collision geometry (assimp), as Robot.from_urdf got it."""
    src = mbm_panda.collision_sources
    return pin.buildGeomFromUrdf(mbm_panda.model, src.urdf, pin.GeometryType.COLLISION, None, list(src.package_dirs))


@pytest.fixture(scope="module")
def raw_panda(mbm_panda, raw_gmodel) -> pg.Robot:
    """The MBM Panda on pinocchio's raw load, as a plain Robot: no collision sources (so verify checks it as
    given), the same SRDF and limits."""
    r = mbm_panda
    return pg.Robot(
        r.model,
        name="mbm-panda-raw-load",
        collision_model=raw_gmodel,
        srdf=r.srdf,
        position_lower=r.position_lower,
        position_upper=r.position_upper,
        velocity_limit=r.velocity_limit,
        torque_limit=r.torque_limit,
    )


# --------------------------------------------------------------------------- 1. link6.obj
def test_link6_file_counts():
    """The file itself, counted from its text: 966 vertices, 1,308 triangular faces, 19 line elements."""
    if not LINK6.is_file():
        pytest.skip(f"{LINK6} not present")
    lines = LINK6.read_text().splitlines()
    heads = [ln.split()[0] for ln in lines if ln.strip()]
    assert (heads.count("v"), heads.count("f"), heads.count("l")) == (966, 1308, 19)
    assert all(len(ln.split()) == 4 for ln in lines if ln.startswith("f "))  # triangles only
    m = read_mesh(LINK6)
    assert m.reader == "obj-text" and m.vertices.shape == (966, 3) and m.triangles.shape == (1308, 3)


def test_link6_loaded_model_equals_the_file(mbm_panda):
    """The robot's collision model for panda_link6 holds the file's 1,308 triangles, by meshes.py's reader
    and by trimesh's."""
    g = mbm_panda.collision_model.getGeometryId("panda_link6_0")
    loaded = bvh_triangles(mbm_panda.collision_model.geometryObjects[g].geometry)
    ours, theirs = read_mesh(LINK6).coordinates(), trimesh_triangles(LINK6)
    assert len(loaded) == len(ours) == len(theirs) == 1308
    assert_same(ours, theirs, "meshes.py's read of link6.obj against trimesh's")
    assert_same(loaded, theirs, "the robot's link 6 against trimesh's read of link6.obj")
    assert_same(loaded, ours, "the robot's link 6 against meshes.py's read of link6.obj")
    # and the verifier's model, built from the files alone
    vgm = verifier_robot(mbm_panda).collision_model
    v = bvh_triangles(vgm.geometryObjects[vgm.getGeometryId("panda_link6_0")].geometry)
    assert_same(v, theirs, "the verifier's link 6 against trimesh's read of link6.obj")


def test_link6_raw_pinocchio_load_is_garbled(raw_gmodel):
    """pinocchio's buildGeomFromUrdf (assimp) reads link6.obj as 1,308 triangles of which most join the
    wrong vertices: the bug the rebuild works around."""
    g = raw_gmodel.getGeometryId("panda_link6_0")
    raw = bvh_triangles(raw_gmodel.geometryObjects[g].geometry)
    a, na, b, nb = agreement(trimesh_triangles(LINK6), raw)
    assert na == nb == 1308
    assert a < na and b < nb, (
        "pinocchio's own load of link6.obj now agrees with the file (trimesh's read): the assimp bug this "
        "module works around is gone in this pinocchio/coal version — update STACK.md and this test"
    )
    assert a < 0.5 * na and b < 0.5 * nb, (a, b)  # not a near miss: most triangles are wrong (~182 of 1,308)


def test_mbm_report_rebuilds_link6_only(mbm_panda, raw_gmodel):
    report = mbm_panda.collision_report()
    by_geom = {e["geometry"]: e for e in report}
    assert len(by_geom) == len(report) == len(mbm_panda.collision_model.geometryObjects) == 11
    assert [e["geometry"] for e in report if e["rebuilt"]] == ["panda_link6_0"]
    e = by_geom["panda_link6_0"]
    assert e["link"] == "panda_link6" and Path(e["file"]).resolve() == LINK6.resolve()
    assert (e["triangles_file"], e["triangles_loaded"]) == (1308, 1308)
    raw = bvh_triangles(raw_gmodel.geometryObjects[raw_gmodel.getGeometryId("panda_link6_0")].geometry)
    assert e["triangles_agree"] == same_triangles(read_mesh(LINK6).coordinates(), raw)[0] < 1308
    for e in report:
        if e["geometry"] != "panda_link6_0":
            assert e["triangles_agree"] == e["triangles_file"] == e["triangles_loaded"], e
    info = mbm_panda.collision_geometry()
    assert info["rebuilt"] == ["link6.obj"] and info["reader"] == READER
    src = mbm_panda.collision_sources
    assert info["digest"] == geometry_digest(mbm_panda.model, src.urdf, src.package_dirs)


def test_pickled_robot_keeps_the_rebuilt_geometry(mbm_panda):
    back = pickle.loads(pickle.dumps(mbm_panda))
    gm = back.collision_model
    loaded = bvh_triangles(gm.geometryObjects[gm.getGeometryId("panda_link6_0")].geometry)
    assert_same(loaded, trimesh_triangles(LINK6), "link 6 of the unpickled robot")
    assert back.collision_geometry() == mbm_panda.collision_geometry()
    assert back.collision_report() == mbm_panda.collision_report()


# --------------------------------------------------------------------------- 2. readers against trimesh
@pytest.mark.slow
def test_obj_reader_agrees_with_trimesh_on_every_mbm_mesh(mbm):
    files = sorted((mbm.parent / "robots" / "panda" / "meshes").glob("*/*.obj"))
    assert len(files) >= 18, files  # collision (10) and visual (8) meshes
    for f in files:
        m = read_mesh(f)
        assert m.reader == "obj-text"
        theirs = trimesh_triangles(f)
        assert len(m.triangles) == len(theirs), f
        assert_same(m.coordinates(), theirs, f"{f.parent.name}/{f.name}")


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_stl_reader_agrees_with_trimesh_and_examples_load_right(name, request):
    robot = request.getfixturevalue(name)
    report = robot.collision_report()
    assert report and len(report) == len(robot.collision_model.geometryObjects)
    assert [e["geometry"] for e in report if e["rebuilt"]] == [], "pinocchio's load of an example robot differs"
    assert robot.collision_geometry()["rebuilt"] == []
    src = robot.collision_sources
    elements = {e.name: e for e in urdf_collisions(src.urdf, src.package_dirs)}
    files = [e for e in report if e["file"]]
    assert len(files) >= 7 and all(e["file"].lower().endswith(".stl") for e in files)
    for e in files:
        m = read_mesh(e["file"])
        assert m.reader == "stl-numpy"
        theirs = trimesh_triangles(e["file"])
        assert len(m.triangles) == len(theirs) == e["triangles_file"], e
        assert_same(m.coordinates(), theirs, e["file"])
        # rebuilt False: what pinocchio loaded is the file's geometry (after the URDF's scale)
        go = robot.collision_model.geometryObjects[robot.collision_model.getGeometryId(e["geometry"])]
        assert_same(bvh_triangles(go.geometry), m.coordinates(elements[e["geometry"]].scale), e["geometry"])


# --------------------------------------------------------------------------- 3. crafted OBJ, URDF
CRAFTED_OBJ = """\
# crafted: groups, materials, smoothing, lines, points, relative indices, v/vt/vn tokens, quads
mtllib crafted.mtl
o crafted
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vn 0 0 1
g first
usemtl red
s off
f 1/1/1 2/2/1 3/1/1
f -4//1 -2//1 -1//1
l 1 2 3
p 4
g second
usemtl blue
s 1
v -1 0 1
v 0 0.5 1
v 1 0 1
v 0 2 1
f -4/1 -3/2 -2/1 -1/2
l 5 7
v 2 0 0
v 3 0 0
v 3 1 0
v 2 1 0
g third
usemtl red
f 9/1/1 10/2/1 11/1/1 12/2/1
v 0 0 -1
v 2 0 -1
v 3 1 -1
v 1 2 -1
v -1 1 -1
f 13 14 15 16 17
"""


def _obj_vertices() -> np.ndarray:
    return np.array(
        [
            [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],  # 1-4
            [-1, 0, 1], [0, 0.5, 1], [1, 0, 1], [0, 2, 1],  # 5-8: a dart; 6 is its concave corner
            [2, 0, 0], [3, 0, 0], [3, 1, 0], [2, 1, 0],  # 9-12: a convex quad
            [0, 0, -1], [2, 0, -1], [3, 1, -1], [1, 2, -1], [-1, 1, -1],  # 13-17: a convex pentagon
        ],
        dtype=float,
    )  # fmt: skip


def test_crafted_obj_reads_as_its_text(tmp_path):
    f = tmp_path / "crafted.obj"
    f.write_text(CRAFTED_OBJ)
    m = read_mesh(f)
    V = _obj_vertices()
    assert m.reader == "obj-text"
    np.testing.assert_array_equal(m.vertices, V)
    assert m.triangles.shape == (2 + 2 + 2 + 3, 3)  # each quad is 2 triangles, the pentagon 3
    C = m.coordinates()
    tri = lambda *ix: V[[i - 1 for i in ix]]  # noqa: E731  (1-based, as the file writes them)
    fixed = [
        tri(1, 2, 3),
        tri(1, 3, 4),  # f -4 -2 -1 after 4 vertices
        tri(6, 7, 8),  # the dart splits at its concave corner 6: (6 7 8) + (6 8 5) stay inside it;
        tri(6, 8, 5),  # a fan from 5 would give (5 6 7), outside the dart
    ]
    first = np.array(fixed[:2])
    assert_same(C[:2], first, "the first group")
    dart = C[2:4]
    assert_same(dart, np.array(fixed[2:]), "the concave quad")
    quad = C[4:6]  # a convex quad may be split along either diagonal
    splits = [np.array([tri(9, 10, 11), tri(9, 11, 12)]), np.array([tri(10, 11, 12), tri(10, 12, 9)])]
    assert any(same_triangles(quad, s) == (2, 2) for s in splits), quad
    # the pentagon: 3 triangles over exactly its area, each inside it (a valid triangulation of a convex polygon)
    pent = C[6:]
    P = V[12:17, :2]
    area = 0.5 * abs(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
    tri_area = 0.5 * np.linalg.norm(np.cross(pent[:, 1] - pent[:, 0], pent[:, 2] - pent[:, 0]), axis=1)
    assert np.all(tri_area > 0) and np.isclose(tri_area.sum(), area)
    corners = {tuple(v) for v in V[12:17]}
    assert all(tuple(v) in corners for v in pent.reshape(-1, 3))
    # nothing else: every triangle is one of these
    assert same_triangles(C, np.concatenate([first, np.array(fixed[2:]), quad, pent]))[0] == len(C)


MALFORMED_OBJ = [
    ("out-of-range", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "beyond the 3 vertices"),
    ("index-zero", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "index 0"),
    ("non-numeric-vertex", "v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n", "malformed vertex"),
    ("two-vertex-face", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "at least 3 vertices"),
    ("no-faces", "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\n", "no triangles"),
    ("relative-before-first", "v 0 0 0\nv 1 0 0\nf -1 -2 -3\n", "before the first vertex"),
    ("two-coordinates", "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "3 coordinates"),
    ("non-numeric-index", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 two 3\n", "malformed face index"),
]


@pytest.mark.parametrize("case, text, match", MALFORMED_OBJ, ids=[c[0] for c in MALFORMED_OBJ])
def test_malformed_obj_is_a_robot_error_naming_the_file(tmp_path, case, text, match):
    f = tmp_path / f"{case}.obj"
    f.write_text(text)
    with pytest.raises(RobotError, match=match) as err:
        read_mesh(f, link="forearm_link")
    assert str(f) in str(err.value) and "forearm_link" in str(err.value)


@pytest.mark.slow
def test_obj_line_continuations_terminate(tmp_path):
    f = tmp_path / "continued.obj"
    f.write_text("v 0 \\\n0 \\\n0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    code = f"from pathgraph.geometry.meshes import read_mesh; print(read_mesh({str(f)!r}).triangles.shape[0])"
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=5)
    except subprocess.TimeoutExpired:
        pytest.fail("read_mesh did not return within 5 s on an OBJ with two continued lines")
    assert out.returncode == 0 and out.stdout.strip() == "1", out.stderr


# a URDF with one revolute joint; the link "forearm_link" carries the collisions given
def write_urdf(path: Path, collisions: list[str], link: str = "forearm_link") -> Path:
    inertial = (
        '<inertial><mass value="1"/><origin xyz="0 0 0"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'
    )
    path.write_text(
        textwrap.dedent(
            f"""\
            <?xml version="1.0"?>
            <robot name="crafted">
              <link name="base_link">{inertial}</link>
              <link name="{link}">
                {inertial}
                {"".join(collisions)}
              </link>
              <joint name="j1" type="revolute">
                <parent link="base_link"/>
                <child link="{link}"/>
                <origin xyz="0 0 0.2" rpy="0 0 0"/>
                <axis xyz="0 0 1"/>
                <limit effort="10" velocity="2" lower="-2" upper="2"/>
              </joint>
            </robot>
            """
        )
    )
    return path


def mesh_collision(uri: str, xyz=(0, 0, 0), rpy=(0, 0, 0), scale: str | None = None) -> str:
    s = "" if scale is None else f' scale="{scale}"'
    return (
        f'<collision><origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>'
        f'<geometry><mesh filename="{uri}"{s}/></geometry></collision>'
    )


def test_missing_mesh_names_the_link(tmp_path):
    urdf = write_urdf(tmp_path / "r.urdf", [mesh_collision("package://meshes/missing.obj")])
    with pytest.raises(RobotError, match="forearm_link") as err:
        urdf_collisions(urdf, [tmp_path])
    assert "missing.obj" in str(err.value)


def test_missing_mesh_from_urdf_names_the_link(tmp_path):
    urdf = write_urdf(tmp_path / "r.urdf", [mesh_collision("package://meshes/missing.obj")])
    with pytest.raises(RobotError, match="missing.obj") as err:
        pg.Robot.from_urdf(urdf, package_dirs=[tmp_path])
    assert "forearm_link" in str(err.value)


def _irregular_obj(groups: bool) -> tuple[str, np.ndarray, np.ndarray]:
    """An OBJ of 6 triangles over 12 vertices (v/vt/vn tokens), in two ``usemtl`` groups if ``groups`` (the
    layout pinocchio's assimp load garbles) or in one; its text, vertices and triangles (0-based)."""
    V = np.round(np.random.default_rng(3).uniform(-0.05, 0.05, size=(12, 3)), 6)
    T = np.array([(1, 2, 3), (4, 5, 6), (7, 8, 9), (10, 11, 12), (1, 5, 9), (2, 6, 10)]) - 1
    out = ["o thing"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in V] + ["vt 0 0", "vn 0 0 1"]
    for k, t in enumerate(T):
        if groups and k in (0, 3):
            out.append(f"usemtl m{k}")
        out.append(" ".join(["f"] + [f"{i + 1}/1/1" for i in t]))
    out += ["l 1 2", "l 11 12"]
    return "\n".join(out) + "\n", V, T


@pytest.mark.parametrize("groups", [False, True], ids=["one-group", "two-materials"])
def test_urdf_scale_origin_and_two_collisions(tmp_path, groups):
    """Link geometry equals the file's triangles scaled, placed at their <origin>s and moved by the joint
    (computed by hand) — whether pinocchio's load was right (one group) or garbled and rebuilt (two)."""
    pkg = tmp_path / "pkg"
    (pkg / "meshes").mkdir(parents=True)
    text, V, T = _irregular_obj(groups)
    (pkg / "meshes" / "parts.obj").write_text(text)
    tetra = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]])
    (pkg / "meshes" / "tetra.obj").write_text(
        "".join(f"v {x} {y} {z}\n" for x, y, z in tetra) + "f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n"
    )
    xyz0, rpy0 = (0.1, -0.2, 0.3), (0.3, -0.2, 0.5)
    xyz1, rpy1 = (0.0, 0.05, 0.5), (0.0, 0.0, 1.0)
    urdf = write_urdf(
        tmp_path / "r.urdf",
        [
            mesh_collision("package://meshes/parts.obj", xyz0, rpy0, scale="0.5 0.5 0.5"),
            mesh_collision("package://meshes/tetra.obj", xyz1, rpy1),
        ],
    )
    robot = pg.Robot.from_urdf(urdf, package_dirs=[pkg])
    q = np.array([0.7])

    def expected(P, scale, xyz, rpy):  # world = joint (Rz(q), z 0.2) o origin (Rz Ry Rx, xyz) o scale
        R = rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0])
        link = (np.asarray(P) * scale) @ R.T + np.asarray(xyz)
        return link @ rot_z(q[0]).T + np.array([0.0, 0.0, 0.2])

    want = {
        "forearm_link_0": expected(V[T], 0.5, xyz0, rpy0),
        "forearm_link_1": expected(tetra[[[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]], 1.0, xyz1, rpy1),
    }
    vrobot = verifier_robot(robot)
    independent = independent_collision_model(robot.model, urdf, [pkg])
    for name, W in want.items():
        for what, gm in (
            ("robot", robot.collision_model),
            ("verifier", vrobot.collision_model),
            ("files", independent),
        ):
            got = world_triangles(robot.model, gm, q, name)
            assert len(got) == len(W) and np.allclose(np.sort(got.reshape(-1)), np.sort(W.reshape(-1)), atol=1e-9)
            assert_same(got, W, f"{what} model, {name}")
    # the report: rebuilt exactly where pinocchio's own load differs from the file
    raw = pin.buildGeomFromUrdf(robot.model, str(urdf), pin.GeometryType.COLLISION, None, [str(pkg)])
    report = {e["geometry"]: e for e in robot.collision_report()}
    assert set(report) == set(want)
    for name, W in want.items():
        raw_world = world_triangles(robot.model, raw, q, name)
        pin_right = same_triangles(raw_world, W) == (len(W), len(W))
        assert report[name]["rebuilt"] is (not pin_right), (name, report[name])
    assert report["forearm_link_1"]["rebuilt"] is False and report["forearm_link_0"]["triangles_file"] == 6
    assert report["forearm_link_0"]["rebuilt"] is groups, "pinocchio's load of a two-material OBJ is " + (
        "now right: the assimp bug is gone" if groups else "wrong even for one group"
    )
    assert robot.collision_geometry()["rebuilt"] == (["parts.obj"] if groups else [])


# --------------------------------------------------------------------------- 4. STL and DAE
def write_binary_stl(path: Path, C: np.ndarray, header: bytes = b"binary STL written by test_meshes") -> None:
    rec = np.zeros(len(C), dtype=[("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    n = np.cross(C[:, 1] - C[:, 0], C[:, 2] - C[:, 0])
    rec["normal"] = n / np.linalg.norm(n, axis=1, keepdims=True)
    rec["v"] = C
    assert rec.dtype.itemsize == 50
    path.write_bytes(header[:80].ljust(80, b" ") + np.uint32(len(C)).tobytes() + rec.tobytes())


def write_ascii_stl(path: Path, C: np.ndarray) -> None:
    out = ["solid crafted"]
    for t in C:
        out += ["  facet normal 0 0 0", "    outer loop"]
        out += [f"      vertex {x:.17g} {y:.17g} {z:.17g}" for x, y, z in t]
        out += ["    endloop", "  endfacet"]
    path.write_text("\n".join(out + ["endsolid crafted"]) + "\n")


@pytest.fixture
def stl_triangles() -> np.ndarray:
    """40 random triangles, in float32 (what a binary STL holds exactly)."""
    return np.random.default_rng(5).uniform(-0.2, 0.2, size=(40, 3, 3)).astype(np.float32).astype(float)


@pytest.mark.parametrize("kind", ["binary", "binary-solid-header", "ascii"])
def test_stl_written_reads_back(tmp_path, stl_triangles, kind):
    f = tmp_path / f"{kind}.stl"
    if kind == "ascii":
        write_ascii_stl(f, stl_triangles)
    else:  # some exporters start a binary file's header with "solid" too
        write_binary_stl(f, stl_triangles, b"solid exported" if kind == "binary-solid-header" else b"binary STL")
    m = read_mesh(f)
    assert m.reader == "stl-numpy" and m.triangles.shape == (40, 3)
    np.testing.assert_array_equal(m.coordinates(), stl_triangles)  # in order, exactly
    assert_same(m.coordinates(), trimesh_triangles(f), f"{kind} against trimesh")


BROKEN_STL = ["truncated", "truncated-solid-header", "garbage", "ascii-two-vertex-facet", "ascii-bad-number", "empty"]


@pytest.mark.parametrize("kind", BROKEN_STL)
def test_broken_stl_is_a_robot_error(tmp_path, stl_triangles, kind):
    f = tmp_path / f"{kind}.stl"
    if kind.startswith("truncated"):
        write_binary_stl(f, stl_triangles, b"solid x" if kind.endswith("header") else b"binary")
        f.write_bytes(f.read_bytes()[:-7])
    elif kind == "garbage":
        f.write_bytes(np.random.default_rng(1).integers(0, 256, size=1000, dtype=np.uint8).tobytes())
    elif kind == "empty":
        f.write_bytes(b"")
    else:
        write_ascii_stl(f, stl_triangles[:3])
        text = f.read_text()
        if kind == "ascii-two-vertex-facet":
            lines = text.splitlines()
            lines.remove(next(ln for ln in lines if ln.strip().startswith("vertex")))
            text = "\n".join(lines)
        else:
            text = text.replace("vertex ", "vertex x", 1)
        f.write_text(text)
    with pytest.raises(RobotError) as err:
        read_mesh(f, link="wrist_link")
    assert str(f) in str(err.value) and "wrist_link" in str(err.value)


def write_dae(path: Path, primitive: str = "polylist", unit: float | None = 0.01, up: str | None = "Y_UP") -> None:
    """A COLLADA file of two triangles over (0,0,0), (10,0,0), (0,20,0), (0,0,30) in file units."""
    asset = ""
    if unit is not None:
        asset += f'<unit name="u" meter="{unit}"/>'
    if up is not None:
        asset += f"<up_axis>{up}</up_axis>"
    if primitive == "triangles":
        prim = (
            '<triangles count="2"><input semantic="VERTEX" source="#m-vtx" offset="0"/><p>0 1 2 0 2 3</p></triangles>'
        )
    else:
        prim = (
            '<polylist count="2"><input semantic="VERTEX" source="#m-vtx" offset="0"/>'
            "<vcount>3 3</vcount><p>0 1 2 0 2 3</p></polylist>"
        )
    path.write_text(
        f"""<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset>{asset}</asset>
  <library_geometries>
    <geometry id="m" name="m"><mesh>
      <source id="m-pos">
        <float_array id="m-pos-array" count="12">0 0 0 10 0 0 0 20 0 0 0 30</float_array>
        <technique_common><accessor source="#m-pos-array" count="4" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
        </accessor></technique_common>
      </source>
      <vertices id="m-vtx"><input semantic="POSITION" source="#m-pos"/></vertices>
      {prim}
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes>
    <visual_scene id="s"><node id="n"><instance_geometry url="#m"/></node></visual_scene>
  </library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""
    )


def _dae_expected(unit: float, y_up: bool) -> np.ndarray:
    P = np.array([[0, 0, 0], [10, 0, 0], [0, 20, 0], [0, 0, 30]], dtype=float) * unit
    if y_up:  # the file's +y is up (+z); its +z comes towards the viewer, i.e. -y (a +90 degree turn about x)
        P = P @ rot_x(np.pi / 2).T
    return P[[[0, 1, 2], [0, 2, 3]]]


def test_dae_units_and_up_axis(tmp_path):
    pytest.importorskip("collada")
    f = tmp_path / "cm_y_up.dae"
    write_dae(f)
    m = read_mesh(f)
    assert m.reader == "dae-pycollada"
    C = m.coordinates()
    assert_same(C, _dae_expected(0.01, True), "centimetres, Y_UP")
    # by coordinates: the file's (0, 20, 0) cm is 0.2 m up, its (0, 0, 30) cm is 0.3 m along -y
    corners = {tuple(np.round(v, 12)) for v in C.reshape(-1, 3)}
    assert corners == {(0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.2), (0.0, -0.3, 0.0)}
    # trimesh reads the raw file coordinates (no unit, no up axis): the same triangles once converted
    assert_same(C, trimesh_triangles(f) * 0.01 @ rot_x(np.pi / 2).T, "against trimesh, converted")
    # no <unit>: metres; no <up_axis>: Y_UP, COLLADA's default
    g = tmp_path / "plain.dae"
    write_dae(g, unit=None, up=None)
    assert_same(read_mesh(g).coordinates(), _dae_expected(1.0, True), "no unit, no up axis")
    h = tmp_path / "m_z_up.dae"
    write_dae(h, unit=1.0, up="Z_UP")
    assert_same(read_mesh(h).coordinates(), _dae_expected(1.0, False), "metres, Z_UP")


def test_dae_of_triangles(tmp_path):
    pytest.importorskip("collada")
    f = tmp_path / "tri.dae"
    write_dae(f, primitive="triangles")
    assert_same(read_mesh(f).coordinates(), _dae_expected(0.01, True), "<triangles>, centimetres, Y_UP")


def test_broken_dae_is_a_robot_error(tmp_path):
    pytest.importorskip("collada")
    f = tmp_path / "broken.dae"
    f.write_text("<COLLADA><asset>")
    with pytest.raises(RobotError) as err:
        read_mesh(f, link="hand_link")
    assert str(f) in str(err.value) and "hand_link" in str(err.value)


# --------------------------------------------------------------------------- 5. the difference matters
@pytest.fixture(scope="module")
def nub(mbm_panda, raw_panda, raw_gmodel):
    """(q, point, scene): a configuration, free for both geometries without obstacles, and a 1 cm box around
    a vertex of the true link 6 that lies > 2 cm from every geometry of pinocchio's raw load at q (its link 6
    misses that part)."""
    model = mbm_panda.model
    g = raw_gmodel.getGeometryId("panda_link6_0")
    true_v = read_mesh(LINK6).vertices
    garbled = coal_mesh(bvh_triangles(raw_gmodel.geometryObjects[g].geometry))
    off = np.array([point_distance(p, garbled) for p in true_v])  # link frame: true vertex to garbled surface
    far = np.flatnonzero(off > 0.02)
    assert far.size > 100, f"only {far.size} vertices of link6.obj lie > 2 cm from pinocchio's load"
    rng = np.random.default_rng(11)
    free_true, free_raw = make_checker(mbm_panda), make_checker(raw_panda)
    data, gd = model.createData(), pin.GeometryData(raw_gmodel)
    for _ in range(100):
        q = rng.uniform(mbm_panda.position_lower, mbm_panda.position_upper)
        if not (free_true.is_valid(q) and free_raw.is_valid(q)):
            continue
        pin.updateGeometryPlacements(model, data, raw_gmodel, gd, q)
        M6 = gd.oMg[g]
        for k in rng.choice(far, size=60, replace=False):
            w = M6.act(true_v[k])
            clear = min(point_distance(w, go.geometry, gd.oMg[i]) for i, go in enumerate(raw_gmodel.geometryObjects))
            if clear > 0.02:
                return q, w, Scene([Obstacle("nub", "box", (0.01, 0.01, 0.01), tuple(w))])
    pytest.fail("no configuration in 100 where a true link-6 vertex is 2 cm from the whole raw load")


def test_obstacle_only_the_true_link6_touches(mbm_panda, raw_panda, nub):
    q, w, scene = nub
    raw = make_checker(raw_panda, scene)
    assert raw.is_valid(q) and raw.colliding_pairs(q) == []  # pinocchio's load misses it
    robot = make_checker(mbm_panda, scene)
    assert not robot.is_valid(q)
    assert robot.colliding_pairs(q) == [("panda_link6_0", "obstacle:nub")]
    assert not pickle.loads(pickle.dumps(robot)).is_valid(q)  # a pickled checker (planner pools) too
    vc = verifier_checker(mbm_panda, scene)
    assert not vc.is_valid(q) and vc.colliding_pairs(q) == [("panda_link6_0", "obstacle:nub")]
    assert not verifier_checker(mbm_panda, scene, "fcl").is_valid(q)
    # verify: resting at q is a collision, on either backend; without the nub it passes
    for backend in ("coal", "fcl"):
        cert = verify(mbm_panda, Still(q), scene=scene, collision_backend=backend)
        assert not cert.passed and cert.checks["collision"]["passed"] is False, cert.reason
        assert cert.collision_guarantee == "sampled" and "in collision" in cert.reason
    assert verify(mbm_panda, Still(q), scene=Scene.empty()).passed
    # a robot made from pinocchio's load alone (no files) is verified on that geometry: it passes, and its
    # certificate says which geometry it checked
    cert_raw = verify(raw_panda, Still(q), scene=scene)
    assert cert_raw.passed, cert_raw.reason
    assert cert_raw.collision_geometry["digest"] != mbm_panda.collision_geometry()["digest"]
    assert cert_raw.collision_geometry["reader"] == raw_panda.collision_geometry()["reader"] != READER


def test_verify_reads_the_files_not_the_planners_model(mbm_panda, raw_gmodel, nub):
    """A robot that names the MBM files as its sources but holds pinocchio's raw load: its own checker misses
    the nub, verify — on the files' geometry — does not. (``with_limits(collision_model=...)`` alone drops the
    sources: the files no longer describe the geometry it holds.)"""
    q, w, scene = nub
    assert mbm_panda.with_limits(collision_model=raw_gmodel).collision_sources is None
    planner = mbm_panda.with_limits(collision_model=raw_gmodel, collision_sources=mbm_panda.collision_sources)
    assert planner.collision_sources is mbm_panda.collision_sources
    assert make_checker(planner, scene).is_valid(q)
    vgm = verifier_robot(planner).collision_model
    assert id(vgm) != id(raw_gmodel), "the verifier checks the planner's GeometryModel"
    assert_same(
        bvh_triangles(vgm.geometryObjects[vgm.getGeometryId("panda_link6_0")].geometry),
        trimesh_triangles(LINK6),
        "the verifier's link 6 of a robot holding the raw load",
    )
    cert = verify(planner, Still(q), scene=scene)
    assert not cert.passed and cert.checks["collision"]["passed"] is False
    assert cert.collision_geometry == {"digest": mbm_panda.collision_geometry()["digest"], "reader": READER}


def test_continuous_certificate_of_a_motion_clipping_the_missed_part(mbm_panda, raw_panda, nub):
    q, w, scene = nub
    dq = np.full(mbm_panda.dof, 0.002)  # every joint +-2 mrad: the link moves a few mm at most
    motion = short_motion(mbm_panda, q, dq)
    path = motion.pieces[0].path
    raw = make_checker(raw_panda, scene).path_clearance(path)
    assert raw.certified and raw.min_clearance > 0.005, raw  # on pinocchio's load: proven free
    mine = make_checker(mbm_panda, scene).path_clearance(path)
    assert not mine.certified and not mine.inconclusive, mine
    cert = verify(mbm_panda, motion, scene=scene, collision="continuous")
    assert not cert.passed and cert.collision_guarantee == "continuous"
    assert cert.checks["collision"]["passed"] is False and "collision not certified" in cert.reason
    assert not verify(mbm_panda, motion, scene=scene, collision="sampled").passed
    assert not verify(mbm_panda, motion, scene=scene).passed  # the default
    free = verify(mbm_panda, motion, scene=Scene.empty(), collision="continuous")
    assert free.passed and free.collision_guarantee == "continuous", free.reason
    assert verify(raw_panda, motion, scene=scene, collision="continuous").passed


def test_self_collision_only_the_true_link6_makes(mbm_panda, raw_panda):
    true_c, raw_c = make_checker(mbm_panda), make_checker(raw_panda)
    names = [go.name for go in mbm_panda.collision_model.geometryObjects]
    link6 = names.index("panda_link6_0")
    partners = sorted(names[j if i == link6 else i] for i, j in true_c.self_pairs if link6 in (i, j))
    assert partners, "the SRDF leaves no self-collision pair with link 6"
    rng = np.random.default_rng(1)
    found = None
    for _ in range(10):  # up to 50,000 configurations
        Q = rng.uniform(mbm_panda.position_lower, mbm_panda.position_upper, size=(5000, mbm_panda.dof))
        only_true = np.flatnonzero(~true_c.valid_many(Q) & raw_c.valid_many(Q))
        for k in only_true:
            pairs = true_c.colliding_pairs(Q[k])
            if pairs and all("panda_link6_0" in p for p in pairs):
                found = Q[k], pairs
                break
        if found:
            break
    if found is None:
        pytest.skip("no configuration in 50,000 where only the true link 6 collides with the robot")
    q, pairs = found
    assert all(p[0] in partners or p[1] in partners for p in pairs)
    assert raw_c.colliding_pairs(q) == [] and raw_c.is_valid(q)
    assert not verifier_checker(mbm_panda).is_valid(q)
    cert = verify(mbm_panda, Still(q), scene=Scene.empty())
    assert not cert.passed and cert.checks["collision"]["passed"] is False
    assert verify(raw_panda, Still(q), scene=Scene.empty()).passed
    path = pg.LinearPath(q - 0.002, q + 0.002)
    assert not true_c.path_clearance(path).certified


def test_zero_duration_motion_in_collision_fails(mbm_panda, nub):
    q, w, scene = nub
    cert = verify(mbm_panda, Still(q, duration=0.0), scene=scene)
    assert not cert.passed and cert.collision_guarantee is not None


# --------------------------------------------------------------------------- 6. robot checker = verifier's
@pytest.mark.parametrize("family", FAMILIES)
def test_robot_and_verifier_checkers_agree_on_mbm_scenes(mbm, mbm_panda, family):
    problem = load_problems(mbm / family, mbm_panda.joint_names, limit=1)[0]
    assert len(problem.scene) > 0
    assert verifier_robot(mbm_panda) is not mbm_panda
    rng = np.random.default_rng(2024)
    Q = rng.uniform(mbm_panda.position_lower, mbm_panda.position_upper, size=(3000, mbm_panda.dof))
    mine = make_checker(mbm_panda, problem.scene).valid_many(Q)
    ref = verifier_checker(mbm_panda, problem.scene).valid_many(Q)
    assert 0.05 < mine.mean() < 0.98  # both verdicts present
    assert np.array_equal(mine, ref), np.flatnonzero(mine != ref)[:10]
    fcl = verifier_checker(mbm_panda, problem.scene, "fcl")
    assert fcl.backend == "fcl"
    assert np.array_equal(fcl.valid_many(Q[:500]), mine[:500]), np.flatnonzero(fcl.valid_many(Q[:500]) != mine[:500])


def test_verifier_geometry_equals_the_robots(mbm_panda):
    """The verifier's model (files only) and the robot's (pinocchio's, link 6 rebuilt): the same geometry
    objects, names, frames, placements and triangles."""
    vgm, gm = verifier_robot(mbm_panda).collision_model, mbm_panda.collision_model
    assert id(vgm) != id(gm), "the verifier checks the robot's own GeometryModel"
    assert [g.name for g in vgm.geometryObjects] == [g.name for g in gm.geometryObjects]
    for a, b in zip(vgm.geometryObjects, gm.geometryObjects):
        assert (a.parentJoint, a.parentFrame) == (b.parentJoint, b.parentFrame), a.name
        assert np.allclose(a.placement.homogeneous, b.placement.homogeneous, atol=1e-12), a.name
        assert_same(bvh_triangles(a.geometry), bvh_triangles(b.geometry), a.name)


# --------------------------------------------------------------------------- 7. the certificate
def test_certificate_names_the_geometry(mbm_panda):
    q = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])
    far = Scene([Obstacle("far", "box", (0.2, 0.2, 0.2), (3.0, 0.0, 0.5))])
    motion = short_motion(mbm_panda, q, np.full(mbm_panda.dof, 0.01))
    want = {"digest": mbm_panda.collision_geometry()["digest"], "reader": READER}
    cert = verify(mbm_panda, motion, scene=far)
    assert cert.passed, cert.reason
    assert cert.to_dict()["collision_geometry"] == want and cert.collision_geometry == want
    fcl = verify(mbm_panda, motion, scene=far, collision_backend="fcl")
    assert fcl.passed and fcl.collision_guarantee == "sampled" and fcl.to_dict()["collision_geometry"] == want
    for checker in (make_checker(mbm_panda, far), verifier_checker(mbm_panda, far), object()):
        with pytest.raises(InputError, match="scene="):
            verify(mbm_panda, motion, scene=far, checker=checker)
    with pytest.raises(InputError, match="collision_backend"):
        verify(mbm_panda, motion, scene=far, collision_backend="bullet")
    none = verify(mbm_panda, motion)
    assert none.passed and none.collision_guarantee is None and none.collision_checks == 0
    assert none.to_dict()["collision_geometry"] is None and none.to_dict()["collision_guarantee"] is None
