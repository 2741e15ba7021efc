"""A conservative sphere model of a robot: per link, balls whose union contains its collision geometry.

Every triangle of a link's collision meshes lies inside one ball (a ball is convex, so holding a triangle's
three corners holds the triangle), and every primitive (box, cylinder, capsule, sphere) is held by balls
around the pieces it is cut into. So a ball set that clears an obstacle proves the geometry clears it; this is
what makes a sphere check *conservative*, unlike sphere models fitted inside the meshes (VAMP's leaves the
Panda's link 6 by up to 19 mm).

The balls come from a bounding-volume tree per link: the link's triangles (long ones subdivided first) are
split in two along the widest spread of their centroids until a node's ball is small enough; each node's ball
holds every corner of its triangles. The leaves are the model (:class:`SphereModel` ``centers``, ``radii``);
the inner nodes give a coarse-to-fine order to checks (``tree``): a link whose root ball clears an obstacle
needs no finer test. Each leaf also keeps the true surface points it covers (its triangles' corners), which
prove contact where one lies strictly inside an obstacle.

Built from ``robot.collision_model`` — the verified geometry (pathgraph/geometry/meshes.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin
from numba import njit

from pathgraph.errors import InputError, RobotError
from pathgraph.geometry.meshes import geometry_triangles, link_frame_of

__all__ = ["SphereModel", "SphereTree", "LEAF_RADIUS"]

#: Largest leaf radius (m) the tree splits down to (a leaf of a single small triangle may be smaller).
LEAF_RADIUS = 0.01
#: Triangles with an edge longer than this (m) are subdivided before clustering (a long thin triangle would
#: otherwise need a ball of half its length).
MAX_EDGE = 0.01


@dataclass(frozen=True)
class SphereTree:
    """The coarse-to-fine order of one model, as arrays (one array form for the compiled kernels).

    Nodes are numbered per link in depth-first order; ``node_center`` (N, 3) in the parent joint's frame,
    ``node_radius`` (N,), ``node_joint`` (N,) pinocchio joint index, ``node_skip`` (N,): the index of the next
    node after this node's subtree (so a cleared node jumps there), ``node_leaf`` (N,): the leaf index into
    the model's spheres, or -1 for an inner node. ``link_root`` (L,) and ``link_end`` (L,) bound each link's
    nodes. ``points`` (P, 3) surface points in the joint frame, ``leaf_points`` (n + 1,) CSR offsets of each
    leaf's points; ``triangles`` (T, 3, 3) the meshes' triangles in the joint frame, ``leaf_triangles``
    (n + 1,) CSR offsets into ``triangle_ids``, the triangles each leaf holds pieces of, ``leaf_exact`` (n,)
    whether a leaf holds mesh triangles only (its contacts can be decided on them; a primitive's cells
    cannot)."""

    node_center: np.ndarray
    node_radius: np.ndarray
    node_joint: np.ndarray
    node_skip: np.ndarray
    node_leaf: np.ndarray
    link_root: np.ndarray
    link_end: np.ndarray
    points: np.ndarray
    leaf_points: np.ndarray
    triangles: np.ndarray
    leaf_triangles: np.ndarray
    triangle_ids: np.ndarray
    leaf_exact: np.ndarray


class SphereModel:
    """Balls per link, in the link's frame, whose union contains every triangle and primitive of the link's
    collision geometry (inflated by ``padding`` m).

    Attributes: ``links`` (URDF link names), ``centers`` (n, 3) each in its link's frame, ``radii`` (n,),
    ``link_of`` (n,) index into ``links``, ``uncovered`` (links left to coal: a geometry with no closed-form
    cover), ``padding``; ``tree`` (:class:`SphereTree`) the coarse-to-fine order of the checks.
    Read-only arrays; build with :meth:`of` (``Robot.spheres`` is the unpadded model, built once).
    """

    _robot = None

    def __init__(self, links, centers, radii, link_of, uncovered, padding, tree, joint_of, link_frames):
        self.links = tuple(links)
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 3)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        self.link_of = np.asarray(link_of, dtype=np.int64).reshape(-1)
        self.uncovered = tuple(uncovered)
        self.padding = float(padding)
        self.tree = tree
        self.joint_of = np.asarray(joint_of, dtype=np.int64)  # per link: its pinocchio joint
        self._link_frames = tuple(link_frames)  # per link: its frame's placement in its joint (SE3)
        for a in (self.centers, self.radii, self.link_of, self.joint_of):
            a.setflags(write=False)
        for f in fields(SphereTree):  # read-only however made (stored models are mapped read-only): the kernels
            getattr(tree, f.name).setflags(write=False)  # see one array type, so one compiled signature

    # ------------------------------------------------------------- construction
    @classmethod
    def of(cls, robot, padding: float = 0.0, leaf_radius: float = LEAF_RADIUS) -> "SphereModel":
        """The model of ``robot``'s collision geometry (``robot.collision_model``), balls inflated by
        ``padding`` m (>= 0). A RobotError if the robot has no collision model."""
        if isinstance(padding, bool) or not isinstance(padding, (int, float)) or not math.isfinite(padding):
            raise InputError(f"padding must be a finite number of metres >= 0, got {padding!r}")
        if padding < 0:
            raise InputError(f"padding must be >= 0 m, got {padding!r}")
        if not (isinstance(leaf_radius, (int, float)) and math.isfinite(leaf_radius) and leaf_radius > 0):
            raise InputError(f"leaf_radius must be a positive number of metres, got {leaf_radius!r}")
        gm = getattr(robot, "collision_model", None)
        if gm is None:
            raise RobotError(f"robot {robot.name!r} has no collision model: no sphere model")
        model = robot.model
        per_link: dict[int, list] = {}  # BODY frame -> [(units (m, 8, 3), points (p, 3)) in the joint's frame]
        uncovered = []
        for go in gm.geometryObjects:
            frame = link_frame_of(model, go)
            got = _units(go.geometry)
            if got is None:
                uncovered.append(model.frames[frame].name)
                continue
            M = go.placement  # the geometry in its parent joint's frame
            units, true, origin, originals = got
            per_link.setdefault(frame, []).append(
                tuple(a @ M.rotation.T + M.translation for a in (units, true))
                + (origin, originals @ M.rotation.T + M.translation)
            )
        links, joint_of, frames, link_parts = [], [], [], []
        tris, base = [], 0
        for frame in sorted(per_link):
            f = model.frames[frame]
            links.append(f.name)
            joint_of.append(int(f.parentJoint))
            frames.append(f.placement)
            parts = per_link[frame]
            origin = []
            for _, _, o, originals in parts:  # this link's triangles follow the earlier links'
                origin.append(np.where(o >= 0, o + base, -1))
                base += originals.shape[0]
                tris.append(originals)
            link_parts.append(
                (
                    np.ascontiguousarray(np.concatenate([u for u, _, _, _ in parts])),
                    np.ascontiguousarray(np.concatenate([p for _, p, _, _ in parts])),
                    np.concatenate(origin).astype(np.int64),
                )
            )
        tree, centers, radii, link_of = _assemble(link_parts, joint_of, leaf_radius, padding, tris)
        # the public centres are in each link's own frame (the tree's are in the joint's)
        link_centers = np.empty_like(centers)
        for li, M in enumerate(frames):
            rows = link_of == li
            link_centers[rows] = (centers[rows] - M.translation) @ M.rotation
        out = cls(links, link_centers, radii, link_of, sorted(set(uncovered)), padding, tree, joint_of, frames)
        out._robot = robot  # the kinematics of at()
        return out

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays, meta) of the model: what a library's sidecar stores (pathgraph/library/sidecar.py)."""
        frames = np.array([M.homogeneous for M in self._link_frames]).reshape(-1, 4, 4)
        arrays = {"centers": self.centers, "radii": self.radii, "link_of": self.link_of, "joint_of": self.joint_of}
        arrays["link_frames"] = frames
        arrays.update({f"tree_{f.name}": getattr(self.tree, f.name) for f in fields(SphereTree)})
        return arrays, {"links": list(self.links), "uncovered": list(self.uncovered), "padding": self.padding}

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict, robot=None) -> "SphereModel":
        """The model of :meth:`to_arrays`' (arrays, meta); ``robot`` places it in :meth:`at`."""
        tree = SphereTree(**{f.name: arrays[f"tree_{f.name}"] for f in fields(SphereTree)})
        frames = [pin.SE3(np.array(M)) for M in arrays["link_frames"]]
        out = cls(
            meta["links"],
            arrays["centers"],
            arrays["radii"],
            arrays["link_of"],
            meta["uncovered"],
            meta["padding"],
            tree,
            arrays["joint_of"],
            frames,
        )
        out._robot = robot
        return out

    # ------------------------------------------------------------- use
    def at(self, q, robot=None) -> np.ndarray:
        """Ball centres (n, 3) in the URDF root frame at configuration ``q``, rows aligned with ``radii``.
        ``robot``: the robot whose kinematics place the links (default: the one the model was made of)."""
        robot = robot or getattr(self, "_robot", None)
        if robot is None:
            raise InputError("SphereModel.at needs the robot (SphereModel.of(robot) or robot.spheres keeps it)")
        q = robot.check_configuration(q)
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, q)
        out = np.empty_like(self.centers)
        for li in range(len(self.links)):
            rows = self.link_of == li
            M = data.oMi[int(self.joint_of[li])] * self._link_frames[li]
            out[rows] = self.centers[rows] @ M.rotation.T + M.translation
        return out

    def contains(self, link: str, points) -> np.ndarray:
        """(m,) bool: which of ``points`` (m, 3), in ``link``'s frame, lie in a ball of that link."""
        if link not in self.links:
            raise InputError(f"no link {link!r} in the sphere model (its links: {', '.join(self.links)})")
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        rows = self.link_of == self.links.index(link)
        C, R = self.centers[rows], self.radii[rows]
        d2 = ((P[:, None, :] - C[None, :, :]) ** 2).sum(axis=2)
        return np.any(d2 <= (R * R)[None, :] * (1 + 1e-12) + 1e-18, axis=1)

    @property
    def count(self) -> int:
        return int(self.radii.size)

    def __repr__(self) -> str:
        return (
            f"SphereModel({len(self.links)} links, {self.count} spheres, padding {self.padding:g} m"
            + (f", uncovered {list(self.uncovered)}" if self.uncovered else "")
            + ")"
        )


# ----------------------------------------------------------------------------- geometry
def _cells(h: np.ndarray, inside) -> tuple:
    """A solid primitive within the box of half extents ``h`` as units: the corners (m, 8, 3) of cells at most
    MAX_EDGE wide that tile the box (a ball holding a cell's corners holds the cell, so balls holding every
    cell hold the solid), and the corners that lie in the solid (``inside(points) -> bool``): true points."""
    n = np.maximum(1, np.ceil(2 * h / MAX_EDGE)).astype(int)
    g = [np.linspace(-h[k], h[k], n[k] + 1) for k in range(3)]
    i, j, k = np.meshgrid(np.arange(n[0]), np.arange(n[1]), np.arange(n[2]), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    units = np.empty((i.size, 8, 3))
    for c, (a, b, d) in enumerate((a, b, d) for a in (0, 1) for b in (0, 1) for d in (0, 1)):
        units[:, c] = np.stack([g[0][i + a], g[1][j + b], g[2][k + d]], axis=1)
    pts = units.reshape(-1, 3)
    return units, np.unique(pts[inside(pts)], axis=0), np.full(units.shape[0], -1), np.zeros((0, 3, 3))


def _units(geom) -> tuple | None:
    """(units (m, 8, 3), true points (p, 3), origin (m,), triangles (t, 3, 3)) of a geometry in its own frame
    (origin: the mesh triangle a unit is a piece of, -1 for a primitive's cell): units
    whose corners' convex hulls together hold the geometry — a mesh's triangles (corners repeated), a
    primitive's cells — and points of the geometry itself (mesh vertices; cell corners inside a primitive).
    None for an unknown kind."""
    import coal

    originals = geometry_triangles(geom)
    if originals is not None:
        if originals.shape[0] == 0:
            return None
        V = np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
        pieces, parent = _subdivide(originals, MAX_EDGE)
        return pieces[:, [0, 1, 2, 0, 1, 2, 0, 1]], V, parent, originals
    tol = 1e-9
    if isinstance(geom, coal.Box):
        h = np.asarray(geom.halfSide, dtype=float)
        return _cells(h, lambda p: np.all(np.abs(p) <= h + tol, axis=1))
    if isinstance(geom, coal.Sphere):
        r = float(geom.radius)
        return _cells(np.full(3, r), lambda p: np.linalg.norm(p, axis=1) <= r + tol)
    if isinstance(geom, coal.Cylinder):
        r, hl = float(geom.radius), float(geom.halfLength)
        return _cells(
            np.array([r, r, hl]), lambda p: (np.hypot(p[:, 0], p[:, 1]) <= r + tol) & (np.abs(p[:, 2]) <= hl + tol)
        )
    if isinstance(geom, coal.Capsule):
        r, hl = float(geom.radius), float(geom.halfLength)
        return _cells(
            np.array([r, r, hl + r]),
            lambda p: np.hypot(np.hypot(p[:, 0], p[:, 1]), np.maximum(np.abs(p[:, 2]) - hl, 0)) <= r + tol,
        )
    return None


def _subdivide(tris: np.ndarray, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
    """(pieces, parent): triangles split at their edges' midpoints (4 each) until no edge is longer than
    ``max_edge``, and the index of the triangle each piece is part of. The pieces cover the same surface, so
    balls holding every piece hold the triangle."""
    out, parents = [], []
    todo, parent = tris, np.arange(tris.shape[0])
    for _ in range(12):
        e = np.stack([np.linalg.norm(todo[:, a] - todo[:, b], axis=1) for a, b in ((0, 1), (1, 2), (2, 0))], 1)
        long = e.max(axis=1) > max_edge
        out.append(todo[~long])
        parents.append(parent[~long])
        t, parent = todo[long], parent[long]
        if t.shape[0] == 0:
            break
        m01, m12, m20 = 0.5 * (t[:, 0] + t[:, 1]), 0.5 * (t[:, 1] + t[:, 2]), 0.5 * (t[:, 2] + t[:, 0])
        todo = np.concatenate(
            [
                np.stack([t[:, 0], m01, m20], 1),
                np.stack([m01, t[:, 1], m12], 1),
                np.stack([m20, m12, t[:, 2]], 1),
                np.stack([m01, m12, m20], 1),
            ]
        )
        parent = np.tile(parent, 4)
    else:
        out.append(todo)
        parents.append(parent)
    return np.concatenate(out), np.concatenate(parents)


def _assemble(link_parts, joint_of, leaf_radius, padding, tris) -> tuple:
    """The :class:`SphereTree` of every link's (units, true points, origin) and the leaves' (centres in the
    joint frames, radii, link index): one compiled tree build per link (:func:`_tree_kernel`)."""
    nc, nr, nj, nskip, nleaf, roots, ends = [], [], [], [], [], [], []
    pts, leaf_pts, tri_ids, leaf_tris, exact, centers, radii, link_of = [], [], [], [], [], [], [], []
    n_nodes = n_leaves = n_pts = n_ids = 0
    for li, (units, true, origin) in enumerate(link_parts):
        corners = np.where(origin >= 0, 3, 8).astype(np.int64)  # a mesh piece's corners repeat after 3
        c, r, skip, leaf, perm, lo, hi = _tree_kernel(units, corners, float(leaf_radius))
        k = leaf >= 0
        roots.append(n_nodes)
        nc.append(c)
        nr.append(r)
        nj.append(np.full(r.size, joint_of[li], dtype=np.int64))
        nskip.append(skip + n_nodes)
        nleaf.append(np.where(k, leaf + n_leaves, -1))
        n_nodes += r.size
        ends.append(n_nodes)
        lc, lr = c[k], r[k]
        p_off, p_idx = _members(true, lc, lr)
        t_off, t_ids, t_exact = _origins(origin, perm, lo, hi)
        pts.append(true[p_idx])
        leaf_pts.append(p_off[1:] + n_pts)
        tri_ids.append(t_ids)
        leaf_tris.append(t_off[1:] + n_ids)
        exact.append(t_exact)
        centers.append(lc)
        radii.append(lr + padding)
        link_of.append(np.full(lr.size, li, dtype=np.int64))
        n_leaves += lr.size
        n_pts += p_idx.size
        n_ids += t_ids.size

    def cat(parts, shape, dtype=float):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(shape, dtype=dtype)

    tree = SphereTree(
        cat(nc, (0, 3)),
        cat(nr, 0) + padding,
        cat(nj, 0, np.int64),
        cat(nskip, 0, np.int64),
        cat(nleaf, 0, np.int64),
        np.asarray(roots, dtype=np.int64),
        np.asarray(ends, dtype=np.int64),
        cat(pts, (0, 3)),
        np.concatenate([[0], *leaf_pts]).astype(np.int64),
        cat(tris, (0, 3, 3)),
        np.concatenate([[0], *leaf_tris]).astype(np.int64),
        cat(tri_ids, 0, np.int64),
        cat(exact, 0, np.bool_),
    )
    return tree, cat(centers, (0, 3)), cat(radii, 0), cat(link_of, 0, np.int64)


@njit(cache=True)
def _ball_kernel(P, out, steps=17):
    """The best of the bounding box's centre and ``steps`` - 1 Bădoiu-Clarkson steps (the centre moved toward
    the farthest point); radius: the farthest point's distance, enlarged for round-off (every point inside)."""
    n = P.shape[0]
    c = np.empty(3)
    for k in range(3):
        lo, hi = P[0, k], P[0, k]
        for i in range(n):
            lo = min(lo, P[i, k])
            hi = max(hi, P[i, k])
        c[k] = 0.5 * (lo + hi)
    best = np.empty(3)
    best_r2 = np.inf
    for step in range(steps):
        far, far_d2 = 0, -1.0
        for i in range(n):
            d2 = (P[i, 0] - c[0]) ** 2 + (P[i, 1] - c[1]) ** 2 + (P[i, 2] - c[2]) ** 2
            if d2 > far_d2:
                far, far_d2 = i, d2
        if far_d2 < best_r2:
            best_r2 = far_d2
            best[:] = c
        for k in range(3):
            c[k] += (P[far, k] - c[k]) / (step + 2)
    out[:3] = best
    out[3] = np.sqrt(best_r2) * (1 + 1e-9) + 1e-12


@njit(cache=True)
def _tree_kernel(units, corners, leaf_radius):
    """The depth-first ball tree over ``units`` (m, 8, 3), of which the first ``corners[i]`` rows of unit i are
    its distinct corners (3 for a triangle, 8 for a cell): each node's ball holds every corner of its units;
    a node whose ball is at most ``leaf_radius`` (or that holds one unit) is a leaf, else its units are split
    in two halves along the widest spread of their centroids. Returns per node (centre, radius, skip: the
    node after its subtree, leaf: leaf index or -1), and the unit order ``perm`` with each leaf's range
    ``perm[lo[i]:hi[i]]``. Large nodes (inner ones: only the checks' pruning depends on them) take fewer
    refinement steps."""
    m = units.shape[0]
    cap = 2 * m
    C = np.empty((cap, 3))
    R = np.empty(cap)
    parent = np.empty(cap, dtype=np.int64)
    leaf = np.full(cap, -1, dtype=np.int64)
    lo = np.empty(m, dtype=np.int64)
    hi = np.empty(m, dtype=np.int64)
    perm = np.arange(m)
    cent = np.empty((m, 3))
    for i in range(m):
        for k in range(3):
            cent[i, k] = units[i, :, k].mean()
    buf = np.empty((8 * m, 3))
    ball = np.empty(4)
    stack = np.empty((cap, 3), dtype=np.int64)  # (start, end, parent node)
    stack[0, 0], stack[0, 1], stack[0, 2] = 0, m, -1
    top, n, n_leaf = 1, 0, 0
    while top > 0:
        top -= 1
        a, b, par = stack[top, 0], stack[top, 1], stack[top, 2]
        g = 0
        for i in range(a, b):
            u = perm[i]
            buf[g : g + corners[u]] = units[u, : corners[u]]
            g += corners[u]
        _ball_kernel(buf[:g], ball, 17 if g <= 4096 else 4)
        C[n] = ball[:3]
        R[n] = ball[3]
        parent[n] = par
        if ball[3] <= leaf_radius or b - a == 1:
            leaf[n] = n_leaf
            lo[n_leaf], hi[n_leaf] = a, b
            n_leaf += 1
        else:
            axis, spread = 0, -1.0
            for k in range(3):
                lo_k, hi_k = np.inf, -np.inf
                for i in range(a, b):
                    lo_k = min(lo_k, cent[perm[i], k])
                    hi_k = max(hi_k, cent[perm[i], k])
                if hi_k - lo_k > spread:
                    axis, spread = k, hi_k - lo_k
            h = a + (b - a) // 2
            _select(perm, cent[:, axis], a, b, h)  # the lower half of the centroids along the axis first
            stack[top, 0], stack[top, 1], stack[top, 2] = h, b, n  # right after left: pushed first
            stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2] = a, h, n
            top += 2
        n += 1
    size = np.ones(n, dtype=np.int64)
    for k in range(n - 1, 0, -1):  # pre-order: children after parents
        size[parent[k]] += size[k]
    skip = np.arange(n) + size
    return C[:n].copy(), R[:n].copy(), skip, leaf[:n].copy(), perm, lo[:n_leaf].copy(), hi[:n_leaf].copy()


@njit(cache=True)
def _select(perm, key, a, b, h):
    """Reorder ``perm[a:b]`` so that ``perm[a:h]`` hold the h - a smallest keys (quickselect, linear time)."""
    lo, hi = a, b - 1
    while lo < hi:
        pivot = key[perm[(lo + hi) // 2]]
        i, j = lo, hi
        while i <= j:
            while key[perm[i]] < pivot:
                i += 1
            while key[perm[j]] > pivot:
                j -= 1
            if i <= j:
                perm[i], perm[j] = perm[j], perm[i]
                i += 1
                j -= 1
        if h <= j:
            hi = j
        elif h >= i:
            lo = i
        else:
            return


@njit(cache=True)
def _members(P, C, R):
    """CSR (offsets (k + 1,), indices) of the points of ``P`` each ball (C, R) holds (two passes: count, fill)."""
    k, p = R.shape[0], P.shape[0]
    off = np.zeros(k + 1, dtype=np.int64)
    for rep in range(2):
        out = np.empty(off[k] if rep else 0, dtype=np.int64)
        for i in range(k):
            r2 = R[i] * R[i]
            g = off[i]
            for j in range(p):
                d2 = (P[j, 0] - C[i, 0]) ** 2 + (P[j, 1] - C[i, 1]) ** 2 + (P[j, 2] - C[i, 2]) ** 2
                if d2 <= r2:
                    if rep:
                        out[g] = j
                    g += 1
            if not rep:
                off[i + 1] = g - off[i]
        if not rep:
            off = np.cumsum(off)
    return off, out


@njit(cache=True)
def _origins(origin, perm, lo, hi):
    """Per leaf: the sorted distinct mesh triangles (``origin`` >= 0) its units are pieces of, as CSR, and
    whether every unit is a mesh piece (no primitive cell)."""
    k = lo.shape[0]
    off = np.zeros(k + 1, dtype=np.int64)
    exact = np.ones(k, dtype=np.bool_)
    ids = np.empty(perm.shape[0], dtype=np.int64)
    g = 0
    for i in range(k):
        start = g
        for u in range(lo[i], hi[i]):  # insertion into the sorted distinct ids of this leaf (a few dozen)
            v = origin[perm[u]]
            if v < 0:
                exact[i] = False
                continue
            p = g
            while p > start and ids[p - 1] > v:
                p -= 1
            if p > start and ids[p - 1] == v:
                continue
            ids[p + 1 : g + 1] = ids[p:g].copy()
            ids[p] = v
            g += 1
        off[i + 1] = g
    return off, ids[:g].copy(), exact
