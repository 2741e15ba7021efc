"""The robot's collision geometry as its files say it is: an independent reading of every URDF ``<collision>``.

pinocchio loads collision meshes through coal's assimp loader, and that load can be wrong: the
MotionBenchMaker Panda's ``link6.obj`` (17 ``usemtl`` groups) comes out with 1,308 triangles of which only
224 join the right vertices (``../shared/STACK.md``, "pinocchio's mesh load can be wrong"). This module reads
the files a second way, with no assimp in the loop, and is the one source of truth for what the geometry is:

* :func:`urdf_collisions` parses a URDF's ``<collision>`` elements (link, origin, mesh file and scale, or a
  box / cylinder / sphere / capsule) with the standard library's XML parser;
* :func:`read_mesh` reads a mesh file: OBJ from its ``v`` / ``f`` text (negative and relative indices,
  ``v/vt/vn`` tokens, quads and polygons, groups, materials and ``l`` / ``p`` elements ignored), STL
  (binary or ASCII) with numpy, DAE through pycollada (the ``[dae]`` extra; it honours ``unit`` and
  ``up_axis``) — a file it cannot read consistently is a :class:`~pathgraph.errors.RobotError` naming it;
* :func:`same_triangles` compares two triangle soups as unordered triples of vertex coordinates, to a
  tolerance of 1e-6 of the mesh size (duplicate vertices, winding and order are not differences);
* :func:`verified_collision_model` checks pinocchio's loaded GeometryModel against the files and rebuilds
  every geometry that differs from the independent read (``Robot.collision_report()`` says which);
* :func:`independent_collision_model` builds a GeometryModel from the files alone: what the verifier
  (``pathgraph/plans/verify.py``) checks collisions with, never the planner's load;
* :func:`geometry_digest` hashes the geometry the files give (libraries and swept-volume indexes store it).
"""

from __future__ import annotations

import hashlib
import os
import re
import threading
import xml.etree.ElementTree as ET
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path as _FsPath

import numpy as np
import pinocchio as pin

from pathgraph.errors import RobotError

__all__ = [
    "CollisionElement",
    "CollisionSources",
    "MeshRead",
    "READER",
    "urdf_collisions",
    "urdf_visuals",
    "read_mesh",
    "same_triangles",
    "verified_collision_model",
    "independent_collision_model",
    "geometry_digest",
    "geometry_shape",
]

#: What :func:`read_mesh` is, as certificates and reports name it.
READER = "pathgraph.geometry.meshes (OBJ text, STL numpy, DAE pycollada)"
#: Relative tolerance of :func:`same_triangles`: vertex coordinates agree to this fraction of the mesh size.
TRIANGLE_TOLERANCE = 1e-6
_PRIMITIVES = ("box", "cylinder", "sphere", "capsule")
MESH_FORMATS = (".obj", ".stl", ".dae")


@dataclass(frozen=True)
class CollisionElement:
    """One ``<collision>`` (or ``<visual>``) of a URDF link: ``kind`` "mesh" (``file``, ``scale``) or a primitive
    (``dims``: box (x, y, z), cylinder / capsule (radius, length), sphere (radius,)), at ``origin`` (4x4, link
    frame)."""

    link: str
    index: int  # the element's position among the link's <collision> elements (pinocchio names it link_index)
    kind: str
    origin: np.ndarray
    file: str | None = None  # resolved path of a mesh
    uri: str | None = None  # the filename as the URDF writes it
    scale: tuple = (1.0, 1.0, 1.0)
    dims: tuple = ()

    @property
    def name(self) -> str:
        """pinocchio's name of the geometry (``<link>_<index>``)."""
        return f"{self.link}_{self.index}"


@dataclass(frozen=True)
class CollisionSources:
    """Where a robot's collision geometry comes from: its URDF and package directories, the report of its
    load against the files (:func:`verified_collision_model`) and the digest of the files' geometry."""

    urdf: str
    package_dirs: tuple
    report: tuple
    digest: str
    reader: str = READER

    def rebuilt(self) -> list[str]:
        """Base names of the files whose loaded geometry differed and was rebuilt (in report order)."""
        return [os.path.basename(e["file"]) for e in self.report if e["rebuilt"] and e["file"]]


@dataclass(frozen=True)
class MeshRead:
    """A mesh file as read: vertices (n, 3) in the file's units (DAE: metres, z up) and triangles (m, 3)."""

    vertices: np.ndarray
    triangles: np.ndarray
    reader: str

    def coordinates(self, scale=(1.0, 1.0, 1.0)) -> np.ndarray:
        """Triangles (m, 3, 3) as vertex coordinates, scaled."""
        return (self.vertices * np.asarray(scale, dtype=float))[self.triangles]


# --------------------------------------------------------------------------- URDF
def _floats(text: str | None, n: int, default, where: str) -> tuple:
    if text is None:
        return tuple(default)
    try:
        vals = tuple(float(v) for v in text.split())
    except ValueError:
        raise RobotError(f"{where}: expected {n} numbers, got {text!r}") from None
    if len(vals) == 1 and n == 3 and default == (1.0, 1.0, 1.0):
        vals = vals * 3  # a uniform mesh scale
    if len(vals) != n or not all(np.isfinite(vals)):
        raise RobotError(f"{where}: expected {n} finite numbers, got {text!r}")
    return vals


def resolve_uri(uri: str, urdf: str, package_dirs=()) -> str | None:
    """The file a URDF mesh ``filename`` names: ``package://pkg/rest`` as ``dir/pkg/rest`` (or ``dir/rest`` for
    a package directory named ``pkg``) in ``package_dirs`` and ``ROS_PACKAGE_PATH``; ``file://`` and plain paths
    (relative to the URDF's folder). None if no such file exists."""
    base = _FsPath(urdf).resolve().parent
    if uri.startswith("package://"):
        rest = uri[len("package://") :]
        pkg, _, tail = rest.partition("/")
        dirs = [str(d) for d in package_dirs] + [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(":") if d]
        for d in dirs:
            for cand in (_FsPath(d) / rest, _FsPath(d) / tail if _FsPath(d).name == pkg else None):
                if cand is not None and cand.is_file():
                    return str(cand.resolve())
        return None
    path = uri[len("file://") :] if uri.startswith("file://") else uri
    cand = _FsPath(path) if os.path.isabs(path) else base / path
    return str(cand.resolve()) if cand.is_file() else None


def urdf_collisions(urdf: str | os.PathLike, package_dirs=()) -> list[CollisionElement]:
    """Every ``<collision>`` of the URDF's links, in document order, meshes resolved to files.

    A collision whose geometry is malformed, or whose mesh file cannot be found, is a RobotError naming the
    link and the file."""
    return _urdf_elements(urdf, package_dirs, "collision")


def urdf_visuals(urdf: str | os.PathLike, package_dirs=()) -> list[CollisionElement]:
    """Every ``<visual>`` of the URDF's links, read as :func:`urdf_collisions` reads collisions (what the 3-D
    view of a plan draws the robot with, pathgraph/faces/view.py)."""
    return _urdf_elements(urdf, package_dirs, "visual")


def _urdf_elements(urdf, package_dirs, tag: str) -> list[CollisionElement]:
    where = str(urdf)
    try:
        root = ET.parse(where).getroot()
    except (ET.ParseError, OSError) as exc:
        raise RobotError(f"cannot read URDF {where}: {exc}") from None
    out = []
    for link in root.iter("link"):
        name = link.get("name")
        for k, col in enumerate(link.findall(tag)):
            here = f"{where}: link {name}, {tag} {k}"
            o = col.find("origin")
            xyz = _floats(None if o is None else o.get("xyz"), 3, (0.0, 0.0, 0.0), f"{here} origin xyz")
            rpy = _floats(None if o is None else o.get("rpy"), 3, (0.0, 0.0, 0.0), f"{here} origin rpy")
            origin = np.eye(4)
            origin[:3, :3] = pin.rpy.rpyToMatrix(*rpy)
            origin[:3, 3] = xyz
            geom = col.find("geometry")
            shape = None if geom is None or len(geom) == 0 else geom[0]
            if shape is None:
                raise RobotError(f"{here}: no <geometry>")
            if shape.tag == "mesh":
                uri = shape.get("filename")
                if not uri:
                    raise RobotError(f"{here}: <mesh> has no filename")
                file = resolve_uri(uri, where, package_dirs)
                if file is None:
                    dirs = ", ".join(map(str, package_dirs)) or "none"
                    raise RobotError(f"{here}: mesh file {uri} not found (package dirs: {dirs})")
                scale = _floats(shape.get("scale"), 3, (1.0, 1.0, 1.0), f"{here} mesh scale")
                out.append(CollisionElement(name, k, "mesh", origin, file, uri, scale))
            elif shape.tag in _PRIMITIVES:
                if shape.tag == "box":
                    dims = _floats(shape.get("size"), 3, (), f"{here} box size")
                elif shape.tag == "sphere":
                    dims = _floats(shape.get("radius"), 1, (), f"{here} sphere radius")
                else:
                    dims = _floats(shape.get("radius"), 1, (), f"{here} {shape.tag} radius") + _floats(
                        shape.get("length"), 1, (), f"{here} {shape.tag} length"
                    )
                if any(d <= 0 for d in dims):
                    raise RobotError(f"{here}: {shape.tag} dimensions must be positive, got {dims}")
                out.append(CollisionElement(name, k, shape.tag, origin, dims=dims))
            else:
                raise RobotError(f"{here}: unknown geometry <{shape.tag}>")
    return out


# --------------------------------------------------------------------------- mesh files
#: Mesh files read in this process, by (real path, size, mtime, inode): a robot's files are read once, not
#: once to check pinocchio's load, once for the geometry digest and once for the verifier's own model.
_READS: "OrderedDict[tuple, MeshRead]" = OrderedDict()
_READS_KEPT = 256
_READS_LOCK = threading.Lock()


def read_mesh(file: str | os.PathLike, link: str | None = None) -> MeshRead:
    """Read a mesh file (OBJ, STL or DAE, by its extension) without assimp; a RobotError names the file (and
    ``link``) where it cannot be read consistently. A file read before, unchanged (same size, modification
    time and inode), is not read again (the arrays are read-only)."""
    path = str(file)
    try:
        st = os.stat(path)
        key = (os.path.realpath(path), st.st_size, st.st_mtime_ns, st.st_ino)
    except OSError:
        key = None  # _read_mesh says what is wrong with it
    with _READS_LOCK:
        got = _READS.get(key) if key is not None else None
        if got is not None:
            _READS.move_to_end(key)
            return got
    got = _read_mesh(path, link)
    if key is not None:
        with _READS_LOCK:
            _READS[key] = got
            while len(_READS) > _READS_KEPT:
                _READS.popitem(last=False)
    return got


def _read_mesh(path: str, link: str | None) -> MeshRead:
    ext = os.path.splitext(path)[1].lower()
    whose = f" (link {link})" if link else ""
    try:
        if ext == ".obj":
            V, T = _read_obj(path)
            reader = "obj-text"
        elif ext == ".stl":
            V, T = _read_stl(path)
            reader = "stl-numpy"
        elif ext == ".dae":
            V, T = _read_dae(path)
            reader = "dae-pycollada"
        else:
            raise _MeshError(f"unsupported mesh format {ext or '(none)'} (supported: {', '.join(MESH_FORMATS)})")
    except _MeshError as exc:
        raise RobotError(f"cannot read collision mesh {path}{whose}: {exc}") from None
    except OSError as exc:
        raise RobotError(f"cannot read collision mesh {path}{whose}: {exc.strerror or exc}") from None
    if T.shape[0] == 0:
        raise RobotError(f"cannot read collision mesh {path}{whose}: it has no triangles")
    if not np.all(np.isfinite(V)):
        raise RobotError(f"cannot read collision mesh {path}{whose}: non-finite vertex coordinates")
    V.setflags(write=False)
    T.setflags(write=False)
    return MeshRead(V, T, reader)


class _MeshError(Exception):
    pass


def _read_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    """OBJ ``v`` and ``f`` lines: 1-based indices, negative ones relative to the vertices read so far,
    ``v/vt/vn`` tokens; polygons triangulated (a quad from its concave corner, as assimp does; larger ones as a
    fan). Groups, objects, materials, smoothing groups and line / point elements carry no surface."""
    verts: list[tuple[float, float, float]] = []
    faces: list[list[int]] = []
    with open(path, encoding="utf-8", errors="strict") as fh:
        try:
            text = fh.read()
        except UnicodeDecodeError as exc:
            raise _MeshError(f"not a text OBJ file ({exc.reason})") from None
    fast = _read_obj_triangles(text)
    if fast is not None:
        return fast
    lines = text.splitlines()
    k = 0
    while k < len(lines):
        raw, lineno = lines[k], k + 1
        line = raw.split("#", 1)[0].strip()
        k += 1
        while line.endswith("\\") and k < len(lines):  # a continued line: the next one joins it
            line = line[:-1] + " " + lines[k].split("#", 1)[0].strip()
            k += 1
        line = line.rstrip("\\").strip()
        if not line:
            continue
        tok = line.split()
        if tok[0] == "v":
            try:
                xyz = tuple(float(t) for t in tok[1:4])
            except ValueError:
                raise _MeshError(f"line {lineno}: malformed vertex {raw.strip()!r}") from None
            if len(xyz) != 3:
                raise _MeshError(f"line {lineno}: a vertex needs 3 coordinates, got {raw.strip()!r}")
            verts.append(xyz)
        elif tok[0] == "f":
            idx = []
            for t in tok[1:]:
                head = t.split("/", 1)[0]
                try:
                    i = int(head)
                except ValueError:
                    raise _MeshError(f"line {lineno}: malformed face index {t!r}") from None
                if i == 0:
                    raise _MeshError(f"line {lineno}: face index 0 (OBJ indices start at 1)")
                idx.append(i - 1 if i > 0 else len(verts) + i)
                if idx[-1] < 0:
                    raise _MeshError(f"line {lineno}: relative index {i} before the first vertex")
            if len(idx) < 3:
                raise _MeshError(f"line {lineno}: a face needs at least 3 vertices, got {len(idx)}")
            faces.append(idx)
    V = np.array(verts, dtype=float).reshape(-1, 3)
    tris = []
    for f in faces:
        bad = [i for i in f if i >= len(V)]
        if bad:
            raise _MeshError(f"face index {bad[0] + 1} beyond the {len(V)} vertices")
        tris.extend(_triangulate(V, f))
    return V, np.array(tris, dtype=np.int64).reshape(-1, 3)


_OBJ_DATA = re.compile(r"^[ \t]*[vf][ \t]", re.M)  # every v and f line
_OBJ_V = re.compile(r"^v[ \t]+(\S+[ \t]+\S+[ \t]+\S+)[ \t]*$", re.M)  # v x y z
_OBJ_F = re.compile(r"^f[ \t]+([1-9]\d*)(?:/\S*)?[ \t]+([1-9]\d*)(?:/\S*)?[ \t]+([1-9]\d*)(?:/\S*)?[ \t]*$", re.M)


def _read_obj_triangles(text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The common OBJ — ``v x y z`` lines and triangles of positive indices, no continued lines, comments
    or other tokens on them — read by regular expressions over the whole text: the same arrays as the
    line-by-line reader gives; None for anything else (which that reader then reads, or says where it is
    malformed)."""
    if "\\" in text:
        return None
    coords = _OBJ_V.findall(text)
    faces = _OBJ_F.findall(text)
    if len(_OBJ_DATA.findall(text)) != len(coords) + len(faces) or any("#" in c for c in coords):
        return None
    try:
        V = np.array([float(x) for c in coords for x in c.split()], dtype=float).reshape(-1, 3)
    except ValueError:
        return None
    T = np.array(faces, dtype=np.int64).reshape(-1, 3) - 1
    if T.size and T.max() >= len(V):
        return None
    return V, T


def _triangulate(V: np.ndarray, f: list[int]) -> list[tuple[int, int, int]]:
    if len(f) == 3:
        return [tuple(f)]
    start = 0
    if len(f) == 4:  # start at a concave corner, if any (a fan from it stays inside the quad)
        P = V[f]
        normal = sum(np.cross(P[k], P[(k + 1) % 4]) for k in range(4))  # Newell
        for k in range(4):
            turn = np.cross(P[k] - P[k - 1], P[(k + 1) % 4] - P[k])
            if np.dot(turn, normal) < 0:
                start = k
                break
    g = f[start:] + f[:start]
    return [(g[0], g[k], g[k + 1]) for k in range(1, len(g) - 1)]


_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _read_stl(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Binary STL (80-byte header, a count, 50-byte records) or ASCII (``vertex x y z`` within facets)."""
    data = _FsPath(path).read_bytes()
    if len(data) >= 84:
        n = int(np.frombuffer(data[80:84], "<u4")[0])
        if len(data) == 84 + 50 * n:
            rec = np.frombuffer(data[84:], _STL_RECORD, count=n)
            V = rec["v"].reshape(-1, 3).astype(float)
            return V, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
    head = data[:512].lstrip().lower()
    if not head.startswith(b"solid"):
        raise _MeshError(f"neither a binary STL (size {len(data)} bytes) nor an ASCII one")
    text = data.decode("ascii", errors="replace")
    facets = re.findall(r"facet(.*?)endfacet", text, flags=re.S | re.I)
    rows = []
    for k, body in enumerate(facets):
        vs = re.findall(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", body, flags=re.I)
        if len(vs) != 3:
            raise _MeshError(f"ASCII facet {k} has {len(vs)} vertices, not 3")
        try:
            rows.extend([tuple(float(c) for c in v) for v in vs])
        except ValueError:
            raise _MeshError(f"ASCII facet {k}: malformed vertex") from None
    V = np.array(rows, dtype=float).reshape(-1, 3)
    return V, np.arange(V.shape[0], dtype=np.int64).reshape(-1, 3)


def _read_dae(path: str) -> tuple[np.ndarray, np.ndarray]:
    """COLLADA through pycollada: every triangle of the scene's geometry instances with their node
    transforms, in metres (``unit meter``) with z up (``up_axis`` Y_UP / X_UP rotated to Z_UP)."""
    try:
        import collada
    except ImportError:
        raise _MeshError("reading DAE meshes needs the dae extra: pip install 'pathgraph[dae]'") from None
    try:
        doc = collada.Collada(path, ignore=[collada.common.DaeUnsupportedError, collada.common.DaeBrokenRefError])
    except Exception as exc:  # pycollada raises its own and XML errors
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _MeshError(f"malformed COLLADA ({why})") from None
    unit = float(getattr(doc.assetInfo, "unitmeter", None) or 1.0)
    up = str(getattr(doc.assetInfo, "upaxis", None) or "Z_UP").upper()
    if "Y_UP" in up:  # rotations taking the file's up axis to z
        to_z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    elif "X_UP" in up:
        to_z = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    else:
        to_z = np.eye(3)
    tris = []
    scenes = [doc.scene] if doc.scene is not None else list(doc.scenes)
    for scene in scenes:
        for bound in scene.objects("geometry"):
            for prim in bound.primitives():
                if isinstance(prim, collada.triangleset.BoundTriangleSet):
                    ts = prim
                elif hasattr(prim, "triangleset"):  # polylists and polygons
                    ts = prim.triangleset()
                else:
                    continue  # lines and points carry no surface
                if ts.vertex is None or ts.vertex_index is None:
                    continue
                tris.append(np.asarray(ts.vertex, dtype=float)[np.asarray(ts.vertex_index, dtype=np.int64)])
    if not tris:
        raise _MeshError("no triangles in its scene")
    C = np.concatenate(tris).reshape(-1, 3) * unit @ to_z.T
    return C, np.arange(C.shape[0], dtype=np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- comparison
def _canonical(C: np.ndarray, tol: float) -> np.ndarray:
    """(m, 9): each triangle's three vertices in lexicographic order of their coordinates rounded to ``tol``."""
    key = np.round(C.reshape(-1, 3) / tol).astype(np.int64)
    _, rank = np.unique(key, axis=0, return_inverse=True)  # lexicographic rank of every corner
    order = np.argsort(rank.reshape(-1, 3), axis=1, kind="stable")
    return np.take_along_axis(C, order[:, :, None], axis=1).reshape(-1, 9)


def _nondegenerate(C: np.ndarray, tol: float) -> np.ndarray:
    """Triangles whose three vertices are distinct to ``tol`` (a triangle with coinciding corners has no area
    and no effect on a collision query; loaders may drop it)."""
    d = np.stack([np.max(np.abs(C[:, a] - C[:, b]), axis=1) for a, b in ((0, 1), (1, 2), (0, 2))], axis=1)
    return np.all(d > tol, axis=1)


class _Near:
    """Rows (n, d) asked whether one lies within ``r`` of a point in every coordinate (strictly): the points
    bucketed by cells of side ``r`` over their first three coordinates, the candidates of each query the
    points of its cell and the 26 around it. In same_triangles a row's first three coordinates are a
    triangle's lexicographically first corner, so a cell holds only triangles sharing that corner (a
    vertex's valence), however many triangles share a plane."""

    _AROUND = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=np.int64)

    def __init__(self, Y: np.ndarray, r: float):
        self.Y, self.r = np.asarray(Y, dtype=float), float(r)

    def has(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        out = np.zeros(X.shape[0], dtype=bool)
        if X.shape[0] == 0 or self.Y.shape[0] == 0:
            return out
        origin = np.minimum(self.Y[:, :3].min(axis=0), X[:, :3].min(axis=0))
        fy, fx = (np.floor((P[:, :3] - origin) / self.r) for P in (self.Y, X))
        if not (np.all(np.abs(fy) < 2.0**52) and np.all(np.abs(fx) < 2.0**52)):  # cells past exact integers
            from scipy.spatial import cKDTree

            d, _ = cKDTree(self.Y).query(X, p=np.inf, distance_upper_bound=self.r)
            return np.isfinite(d)
        cy = fy.astype(np.int64) + 1  # >= 1: a query's cells around it are >= 0
        cq = (fx.astype(np.int64)[:, None, :] + 1 + self._AROUND[None]).reshape(-1, 3)  # 27 per query
        ext = np.maximum(cy.max(axis=0), cq.max(axis=0)) + 1
        if float(np.prod(ext.astype(float))) < 2.0**62:  # each cell one integer
            yid = (cy[:, 0] * ext[1] + cy[:, 1]) * ext[2] + cy[:, 2]
            qid = (cq[:, 0] * ext[1] + cq[:, 1]) * ext[2] + cq[:, 2]
        else:  # cells too many to number so: numbered by their rank
            _, ids = np.unique(np.concatenate([cy, cq]), axis=0, return_inverse=True)
            yid, qid = ids.reshape(-1)[: cy.shape[0]], ids.reshape(-1)[cy.shape[0] :]
        order = np.argsort(yid, kind="stable")
        lo = np.searchsorted(yid[order], qid, side="left")
        n = np.searchsorted(yid[order], qid, side="right") - lo
        if not n.any():
            return out
        q = np.repeat(np.arange(qid.size) // len(self._AROUND), n)  # every (query, candidate) pair
        c = order[np.repeat(lo - np.cumsum(n) + n, n) + np.arange(int(n.sum()))]
        hit = np.all(np.abs(self.Y[c] - X[q]) < self.r, axis=1)
        out[q[hit]] = True
        return out


def same_triangles(A: np.ndarray, B: np.ndarray, size: float | None = None) -> tuple[int, int]:
    """How many triangles of A (m, 3, 3) have a counterpart in B, and of B in A: triangles as unordered
    triples of vertex coordinates, equal to ``TRIANGLE_TOLERANCE`` x ``size`` (default: the diagonal of A's
    bounding box) in every coordinate. Duplicate vertices, winding and order are no differences; degenerate
    triangles (coinciding corners) are counted as matched. Two meshes are the same geometry when both counts
    equal their sizes."""
    A = np.asarray(A, dtype=float).reshape(-1, 3, 3)
    B = np.asarray(B, dtype=float).reshape(-1, 3, 3)
    if size is None:
        pts = A.reshape(-1, 3)
        size = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if pts.size else 1.0
    tol = TRIANGLE_TOLERANCE * max(size, 1e-12)

    def matched(X, Y):
        real = _nondegenerate(X, tol)
        if not real.any():
            return int(X.shape[0])
        Yr = Y[_nondegenerate(Y, tol)]
        if Yr.shape[0] == 0:
            return int((~real).sum())
        near = _Near(_canonical(Yr, tol), 2 * tol)
        Xr = X[real]
        miss = np.flatnonzero(~near.has(_canonical(Xr, tol)))
        for perm in ((0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0), (0, 1, 2)):
            if miss.size == 0:
                break  # a rounding tie can order near-equal corners differently: try every order
            miss = miss[~near.has(Xr[miss][:, perm].reshape(-1, 9))]
        return int(X.shape[0] - miss.size)

    return matched(A, B), matched(B, A)


# --------------------------------------------------------------------------- coal geometry
def coal_mesh(coords: np.ndarray):
    """A coal BVH (OBBRSS) of triangles (m, 3, 3), vertices shared where equal."""
    import coal

    pts = coords.reshape(-1, 3)
    V, inverse = np.unique(pts, axis=0, return_inverse=True)
    T = inverse.reshape(-1, 3)
    m = coal.BVHModelOBBRSS()
    m.beginModel(int(T.shape[0]), int(V.shape[0]))
    m.addVertices(np.ascontiguousarray(V, dtype=float))
    m.addTriangles(np.ascontiguousarray(T, dtype=np.int64))
    m.endModel()
    return m


def _coal_primitive(e: CollisionElement):
    import coal

    if e.kind == "box":
        return coal.Box(*e.dims)
    if e.kind == "sphere":
        return coal.Sphere(e.dims[0])
    if e.kind == "cylinder":
        return coal.Cylinder(e.dims[0], e.dims[1])
    return coal.Capsule(e.dims[0], e.dims[1])


def geometry_triangles(geom) -> np.ndarray | None:
    """Triangles (m, 3, 3) of a coal BVH geometry as loaded, or None for a primitive."""
    import coal

    if not isinstance(geom, coal.BVHModelBase):
        return None
    V = np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
    T = np.array([[geom.tri_indices(k)[c] for c in range(3)] for k in range(geom.num_tris)], dtype=np.int64)
    return V[T.reshape(-1, 3)] if T.size else np.zeros((0, 3, 3))


def _primitive_dims(geom) -> tuple | None:
    import coal

    if isinstance(geom, coal.Box):
        return tuple(2.0 * np.asarray(geom.halfSide, dtype=float))
    if isinstance(geom, coal.Sphere):
        return (float(geom.radius),)
    if isinstance(geom, (coal.Cylinder, coal.Capsule)):
        return (float(geom.radius), 2.0 * float(geom.halfLength))
    return None


def geometry_shape(geom) -> tuple[str, object] | None:
    """A coal geometry as a URDF writes it: ``("mesh", triangles (m, 3, 3))`` or ``(kind, dims)`` of a box
    (x, y, z), sphere (radius,), cylinder or capsule (radius, length); None for another kind."""
    tris = geometry_triangles(geom)
    if tris is not None:
        return "mesh", tris
    dims = _primitive_dims(geom)
    return None if dims is None else (type(geom).__name__.lower(), dims)


def _link_frame(model: pin.Model, link: str) -> int | None:
    if model.existFrame(link, pin.FrameType.BODY):
        return int(model.getFrameId(link, pin.FrameType.BODY))
    return None


def _element_placement(model: pin.Model, frame: int, e: CollisionElement) -> pin.SE3:
    return model.frames[frame].placement * pin.SE3(e.origin[:3, :3].copy(), e.origin[:3, 3].copy())


def _mesh_size(coords: np.ndarray) -> float:
    pts = coords.reshape(-1, 3)
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if pts.size else 0.0


def verified_collision_model(
    model: pin.Model, gmodel: pin.GeometryModel, urdf: str | os.PathLike, package_dirs=()
) -> tuple[pin.GeometryModel, tuple]:
    """pinocchio's collision model checked against the files: (model, report).

    Every geometry of ``gmodel`` named after a URDF ``<collision>`` (pinocchio's ``<link>_<k>``) is compared
    with the independent read of that element: a mesh's loaded triangles with the file's (after scale), a
    primitive's kind and dimensions, and the placement in its link's frame. Where they differ, the geometry
    (and placement) is rebuilt from the file. The report has one entry per geometry: ``{link, geometry,
    file, triangles_file, triangles_loaded, triangles_agree, rebuilt}``. Geometries the URDF does not name
    are kept and reported with ``file`` None. A RobotError names the file and link the read fails on."""
    elements = {e.name: e for e in urdf_collisions(urdf, package_dirs)}
    out = gmodel.copy()
    report = []
    for g, go in enumerate(out.geometryObjects):
        link = model.frames[link_frame_of(model, go)].name if go.parentFrame < len(model.frames) else None
        e = elements.get(go.name)
        entry = {
            "link": e.link if e else link,
            "geometry": go.name,
            "kind": e.kind if e else type(go.geometry).__name__,
            "file": None,
            "triangles_file": None,
            "triangles_loaded": None,
            "triangles_agree": None,
            "rebuilt": False,
        }
        if e is None:
            report.append(entry)
            continue
        frame = _link_frame(model, e.link)
        placement = _element_placement(model, frame, e) if frame is not None else go.placement
        placed_right = frame is None or np.allclose(placement.homogeneous, go.placement.homogeneous, atol=1e-9)
        loaded = geometry_triangles(go.geometry)
        if e.kind == "mesh":
            mesh = read_mesh(e.file, e.link)
            coords = mesh.coordinates(e.scale)
            entry["file"] = e.file
            entry["triangles_file"] = int(coords.shape[0])
            entry["triangles_loaded"] = None if loaded is None else int(loaded.shape[0])
            a, b = (0, 0) if loaded is None else same_triangles(coords, loaded, _mesh_size(coords))
            entry["triangles_agree"] = int(a)
            entry["digest"] = _coords_digest(coords)
            same = loaded is not None and a == coords.shape[0] and b == loaded.shape[0]
            if not same:
                go.geometry = coal_mesh(coords)
                go.meshScale = np.ones(3)
        else:
            dims = _primitive_dims(go.geometry)
            same = dims is not None and len(dims) == len(e.dims) and np.allclose(dims, e.dims, rtol=1e-9, atol=1e-12)
            if not same:
                go.geometry = _coal_primitive(e)
        if not placed_right:
            go.placement = placement
        entry["rebuilt"] = bool(not same or not placed_right)
        report.append(entry)
    return out, tuple(report)


def _coords_digest(coords: np.ndarray) -> str:
    """16 hex digits of sha256 over triangles (m, 3, 3) rounded to 1e-9 m (a file's entry in the report)."""
    return hashlib.sha256(np.round(coords, 9).tobytes()).hexdigest()[:16]


def link_frame_of(model: pin.Model, go) -> int:
    """The BODY frame a geometry hangs from (its parent frame, or the nearest BODY frame above it)."""
    f = int(go.parentFrame)
    seen = set()
    while f not in seen and 0 <= f < len(model.frames) and model.frames[f].type != pin.FrameType.BODY:
        seen.add(f)
        f = int(model.frames[f].parentFrame)
    return f if 0 <= f < len(model.frames) else int(go.parentFrame)


def independent_collision_model(model: pin.Model, urdf: str | os.PathLike, package_dirs=()) -> pin.GeometryModel:
    """A GeometryModel built from the URDF's ``<collision>`` elements and :func:`read_mesh` alone — no
    pinocchio URDF geometry parser, no assimp. Geometries keep pinocchio's names (``<link>_<k>``), so an
    SRDF's disabled pairs apply to it as to the loaded model. Links the model does not have (none, for a
    model built from the same URDF) are a RobotError."""
    gm = pin.GeometryModel()
    for e in urdf_collisions(urdf, package_dirs):
        frame = _link_frame(model, e.link)
        if frame is None:
            raise RobotError(f"{urdf}: link {e.link} has collision geometry but is not a link of the robot's model")
        geom = coal_mesh(read_mesh(e.file, e.link).coordinates(e.scale)) if e.kind == "mesh" else _coal_primitive(e)
        placement = _element_placement(model, frame, e)
        go = pin.GeometryObject(e.name, int(model.frames[frame].parentJoint), frame, placement, geom)
        if e.file is not None:
            go.meshPath = e.file
        gm.addGeometryObject(go)
    return gm


def geometry_digest(model: pin.Model, urdf: str | os.PathLike | None, package_dirs=(), gmodel=None) -> str:
    """16 hex digits of sha256 over the collision geometry the files give: per URDF ``<collision>``, its
    link, kind, placement in the link frame, and the file's triangles after scale (rounded to 1e-9 m) or the
    primitive's dimensions. Without a URDF, over ``gmodel``'s geometries as loaded."""
    h = hashlib.sha256(b"pathgraph.collision-geometry/1")
    if urdf is not None:
        for e in urdf_collisions(urdf, package_dirs):
            frame = _link_frame(model, e.link)
            h.update(f"|{e.link}|{e.index}|{e.kind}|".encode())
            h.update(np.round(e.origin, 12).tobytes())
            if frame is not None:
                h.update(np.round(np.asarray(model.frames[frame].placement.homogeneous), 12).tobytes())
            if e.kind == "mesh":
                h.update(_coords_digest(read_mesh(e.file, e.link).coordinates(e.scale)).encode())
            else:
                h.update(np.asarray(e.dims, dtype=float).tobytes())
        return h.hexdigest()[:16]
    if gmodel is not None:
        for go in gmodel.geometryObjects:
            h.update(f"|{go.name}|".encode())
            h.update(np.round(np.asarray(go.placement.homogeneous), 12).tobytes())
            tris = geometry_triangles(go.geometry)
            h.update(np.round(tris, 9).tobytes() if tris is not None else repr(_primitive_dims(go.geometry)).encode())
    return h.hexdigest()[:16]
