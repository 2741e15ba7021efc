"""Swept-volume scene index: which primitives a new scene certainly leaves free, certainly
blocks, or leaves uncertain — from voxels stored at build time, without a collision check.

Per primitive, at build time (robot-level and workcell libraries alike; it needs only the paths):

* **outer occupancy** — voxels (``voxel`` m, robot base frame) that may meet the robot anywhere along the
  continuous path. Each link geometry is covered by a few balls (each ball covers whole triangles of the
  mesh, so the union covers the surface coal checks; boxes, spheres, ... by one ball). The path is sampled
  at every ``stride``-th configuration of the dense check (plus the breaks of its cubic pieces); the ball at
  sample k is inflated by a motion bound over [s_k, s_k+1]: a point on joint j moves by at most
  Σ_{i<=j} r_i |Δq_i| (r_i: the chain's lengths from joint i's origin to the point, triangle inequality), and
  |q_i(s) - q_i(s_k)| <= |q_i(s_k+1) - q_i(s_k)| + h²/8 max|q_i''| (q'' is linear on a cubic piece).
  Balls are rasterised by an exact ball-box test. Paths that are not piecewise cubic are never "free".
* **inner occupancy** — voxels (``inner_voxel`` m) that hold a point of the robot's surface (mesh vertices,
  box corners) at a configuration the dense check itself checks (every ``stride``-th of
  ``CollisionChecker.path_samples``).
* **base validity** — the dense check in the empty scene (joint limits, self-collision).

For a scene, obstacles are voxelised outward (a voxel whose centre lies within half a diagonal plus a
margin of the obstacle) and inward (a voxel whose 8 corners lie inside the obstacle shrunk by a margin:
convex, so the whole voxel does). Then a primitive is

* ``FREE`` if no outer voxel of it is an outer voxel of the scene and it is valid in the empty scene: the
  dense check passes it;
* ``BLOCKED`` if an inner voxel of it lies inside an obstacle (a surface point strictly inside an obstacle
  at a checked configuration), or it is invalid in the empty scene: the dense check rejects it;
* ``UNCERTAIN`` otherwise (and every primitive the index does not cover, e.g. learned ones).

A lookup is a gather over voxel-major CSR arrays: O(obstacle voxels + their entries).
"""

from __future__ import annotations

import json
import math
import zlib
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from pathgraph.errors import InputError
from pathgraph.geometry.sphere_kernels import fk_many, kinematic_arrays
from pathgraph.geometry.path import HermitePath, LinearPath, PiecewisePath, PolynomialPath, SplinePath, SubPath

__all__ = [
    "FREE",
    "BLOCKED",
    "UNCERTAIN",
    "SweepParams",
    "SweepIndex",
    "RobotCover",
    "sweep_rows",
    "build_index",
    "SWEEP_VERSION",
]

FREE, BLOCKED, UNCERTAIN = 1, 0, -1
#: Stored with the index: an index of another version is not used (rebuilt).
SWEEP_VERSION = 2
_COVERED, _BASE_VALID = 1, 2  # row flags
_EPS_S = 1e-7  # q'' read this far (relative) inside an interval's ends


@dataclass(frozen=True)
class SweepParams:
    """How the index is built (stored with it)."""

    voxel: float = 0.05  # outer voxel edge (m)
    inner_voxel: float = 0.02  # inner voxel edge (m)
    stride: int = 1  # every stride-th dense-check sample (plus cubic breaks)
    spheres: int = 3  # balls per mesh geometry
    points: int = 8  # surface points per geometry (inner occupancy)
    margin: float = 1e-3  # m: outer inflation, inner shrink (rounding, touching contacts)
    version: int = SWEEP_VERSION

    def __post_init__(self):
        for name in ("voxel", "inner_voxel", "margin"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"sweep {name} must be a positive number of metres, got {v!r}")
        for name in ("stride", "spheres", "points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"sweep {name} must be a positive integer, got {v!r}")


# ----------------------------------------------------------------------------------------- robot cover
def _geometry_cover(geo, n_spheres: int, n_points: int):
    """(ball centres (k, 3), radii (k,), surface points (m, 3)) of one coal geometry in its own frame; the
    balls cover the geometry (every triangle of a mesh lies in one ball), the points lie on its surface."""
    import coal

    if hasattr(geo, "num_tris") and hasattr(geo, "vertices"):
        V = np.asarray(geo.vertices(), dtype=float).reshape(-1, 3)
        T = np.array([[geo.tri_indices(i)[k] for k in range(3)] for i in range(geo.num_tris)], dtype=np.int64)
        if T.size == 0:
            T = np.arange(V.shape[0])[:, None]
        cent = V[T].mean(axis=1)
        axis = np.linalg.svd(cent - cent.mean(0), full_matrices=False)[2][0] if len(cent) > 2 else np.ones(3)
        t = cent @ axis
        edges = np.quantile(t, np.linspace(0, 1, n_spheres + 1)[1:-1]) if n_spheres > 1 else np.zeros(0)
        group = np.searchsorted(edges, t)
        C, R = [], []
        for g in range(n_spheres):
            idx = np.unique(T[group == g])
            if idx.size == 0:
                continue
            U = V[idx]
            c = 0.5 * (U.min(0) + U.max(0))
            C.append(c)
            R.append(np.sqrt(((U - c) ** 2).sum(1)).max())
        step = max(1, V.shape[0] // n_points)
        return np.array(C), np.array(R), V[::step][:n_points]
    if isinstance(geo, coal.Box):
        h = np.asarray(geo.halfSide, dtype=float)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        return np.zeros((1, 3)), np.array([np.linalg.norm(h)]), corners
    if isinstance(geo, coal.Sphere):
        r = float(geo.radius)
        return np.zeros((1, 3)), np.array([r]), np.vstack([np.eye(3), -np.eye(3)]) * r
    if isinstance(geo, coal.Capsule):
        r, hl = float(geo.radius), float(geo.halfLength)
        return np.zeros((1, 3)), np.array([r + hl]), np.array([[0, 0, hl + r], [0, 0, -hl - r]])
    if isinstance(geo, coal.Cylinder):
        r, hl = float(geo.radius), float(geo.halfLength)
        return np.zeros((1, 3)), np.array([math.hypot(r, hl)]), np.array([[r, 0, hl], [-r, 0, -hl]])
    geo.computeLocalAABB()  # anything else: a ball around its local AABB, no inner points
    lo, hi = np.asarray(geo.aabb_local.min_), np.asarray(geo.aabb_local.max_)
    return (0.5 * (lo + hi))[None], np.array([0.5 * np.linalg.norm(hi - lo)]), np.zeros((0, 3))


class RobotCover:
    """Balls and surface points of a robot's collision geometries in their joints' frames, with each ball
    centre's motion coefficients r[ball, joint] (|Δp| <= Σ_i r_i |Δq_i|)."""

    def __init__(self, robot, params: SweepParams):
        from pathgraph.errors import RobotError

        model, gm = robot.model, robot.collision_model
        self.model = model
        self.data = model.createData()
        try:
            self._kin = kinematic_arrays(model)
        except RobotError:  # a joint with no closed form there: pinocchio's kinematics
            self._kin = None
        nq = model.nq
        prismatic = [i for i in range(1, model.njoints) if "JointModelP" in model.joints[i].shortname()]
        reach = sum(
            max(abs(robot.position_lower[model.joints[i].idx_q]), abs(robot.position_upper[model.joints[i].idx_q]))
            for i in prismatic
        )
        centres, radii, joints, coeff, pts, pt_joints, far = [], [], [], [], [], [], []
        for g in gm.geometryObjects:
            c, r, p = _geometry_cover(g.geometry, params.spheres, params.points)
            M = g.placement
            c = c @ M.rotation.T + M.translation
            p = p @ M.rotation.T + M.translation
            j = int(g.parentJoint)
            for ck, rk in zip(c, r):
                row = np.zeros(nq)
                length, m = float(np.linalg.norm(ck)), j
                while m > 0:  # joint m moves the point by at most its distance to m's origin
                    iq = model.joints[m].idx_q
                    row[iq] = 1.0 if m in prismatic else length + reach
                    length += float(np.linalg.norm(model.jointPlacements[m].translation))
                    m = model.parents[m]
                far.append(length + rk)  # the chain's length from the base origin, plus the radius
                centres.append(ck)
                radii.append(rk)
                joints.append(j)
                coeff.append(row)
            pts.extend(p)
            pt_joints.extend([j] * len(p))
        self.centres = np.array(centres).reshape(-1, 3)
        self.radii = np.array(radii, dtype=float)
        self.joints = np.array(joints, dtype=np.int64)
        self.coeff = np.array(coeff).reshape(-1, nq)
        self.points = np.array(pts, dtype=float).reshape(-1, 3)
        self.point_joints = np.array(pt_joints, dtype=np.int64)
        # a bound on how far any covered point gets from the base origin
        self.reach = float(max(far)) if far else 1.0

    def placements(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint rotations (n, njoints, 3, 3) and origins (n, njoints, 3) at the rows of Q: compiled over the
        batch (sphere_kernels.fk_many), or pinocchio's forward kinematics for joints it has no closed form of."""
        if self._kin is not None:
            return fk_many(np.ascontiguousarray(Q, dtype=float), *self._kin)
        model, data = self.model, self.data
        n, nj = Q.shape[0], model.njoints
        R = np.empty((n, nj, 3, 3))
        P = np.empty((n, nj, 3))
        for k in range(n):
            pin.forwardKinematics(model, data, Q[k])
            for j in range(nj):
                M = data.oMi[j]
                R[k, j] = M.rotation
                P[k, j] = M.translation
        return R, P


def cubic_breaks(path) -> np.ndarray | None:
    """Interior s where a piecewise-cubic path changes piece (q'' linear between them), or None if the path
    is not piecewise cubic (then the index never calls it free)."""
    if isinstance(path, (LinearPath, HermitePath)):
        return np.zeros(0)
    if isinstance(path, PolynomialPath):
        c = np.asarray(path.coeffs)
        return np.zeros(0) if c.shape[-1] <= 4 else None
    if isinstance(path, SplinePath):
        return np.asarray(path.knots, dtype=float)[1:-1]
    if isinstance(path, PiecewisePath):
        out = [path.breaks[1:-1]]
        for k, piece in enumerate(path.pieces):
            b = cubic_breaks(piece)
            if b is None:
                return None
            out.append(path.breaks[k] + (path.breaks[k + 1] - path.breaks[k]) * b)
        return np.unique(np.concatenate(out))
    if isinstance(path, SubPath):
        b = cubic_breaks(path.base)
        if b is None:
            return None
        b = (b - path.a) / (path.b - path.a)
        return b[(b > 0) & (b < 1)]
    return None


# ----------------------------------------------------------------------------------------- rasterising
_WARM = False  # SweepIndex.warm ran in this process (the kernels are compiled)


@njit(cache=True)
def _raster(centres, radii, origin, h, nx, ny, nz, mark, out):
    """Flat ids of the voxels a ball meets (exact ball-box test), each once; -1 if a ball leaves the grid."""
    n = 0
    for a in range(centres.shape[0]):
        c0, c1, c2, r = centres[a, 0], centres[a, 1], centres[a, 2], radii[a]
        i0 = int(np.floor((c0 - r - origin[0]) / h))
        i1 = int(np.floor((c0 + r - origin[0]) / h))
        j0 = int(np.floor((c1 - r - origin[1]) / h))
        j1 = int(np.floor((c1 + r - origin[1]) / h))
        k0 = int(np.floor((c2 - r - origin[2]) / h))
        k1 = int(np.floor((c2 + r - origin[2]) / h))
        if i0 < 0 or j0 < 0 or k0 < 0 or i1 >= nx or j1 >= ny or k1 >= nz:
            for t in range(n):
                mark[out[t]] = 0
            return -1
        r2 = r * r
        for i in range(i0, i1 + 1):
            lo = origin[0] + i * h
            dx = lo - c0 if c0 < lo else (c0 - lo - h if c0 > lo + h else 0.0)
            for j in range(j0, j1 + 1):
                lo1 = origin[1] + j * h
                dy = lo1 - c1 if c1 < lo1 else (c1 - lo1 - h if c1 > lo1 + h else 0.0)
                d2 = dx * dx + dy * dy
                if d2 > r2:
                    continue
                for k in range(k0, k1 + 1):
                    lo2 = origin[2] + k * h
                    dz = lo2 - c2 if c2 < lo2 else (c2 - lo2 - h if c2 > lo2 + h else 0.0)
                    if d2 + dz * dz <= r2:
                        f = (i * ny + j) * nz + k
                        if mark[f] == 0:
                            mark[f] = 1
                            out[n] = f
                            n += 1
    for t in range(n):
        mark[out[t]] = 0
    return n


@dataclass(frozen=True)
class Grid:
    origin: tuple
    voxel: float
    shape: tuple

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def flat(self, ijk: np.ndarray) -> np.ndarray:
        return (ijk[..., 0] * self.shape[1] + ijk[..., 1]) * self.shape[2] + ijk[..., 2]

    def lower(self, flat: np.ndarray) -> np.ndarray:
        """Lower corners (n, 3) of voxels by flat id."""
        f = np.asarray(flat, dtype=np.int64)
        k = f % self.shape[2]
        j = (f // self.shape[2]) % self.shape[1]
        i = f // (self.shape[1] * self.shape[2])
        return np.asarray(self.origin) + self.voxel * np.stack([i, j, k], axis=-1)


def _grids(cover: RobotCover, params: SweepParams) -> tuple[Grid, Grid]:
    half = cover.reach + 0.25  # room for the motion bounds of coarse steps
    out = []
    for h in (params.voxel, params.inner_voxel):
        n = int(math.ceil(2 * half / h))
        out.append(Grid((-half,) * 3, float(h), (n, n, n)))
    return out[0], out[1]


class _Sweeper:
    """Per-primitive index rows for one robot (holds pinocchio Data and scratch: one per thread)."""

    def __init__(self, robot, params: SweepParams, resolution: float, backend: str = "coal"):
        from pathgraph.geometry.collision import make_checker

        self.params = params
        self.resolution = float(resolution)
        self.cover = RobotCover(robot, params)
        self.outer, self.inner = _grids(self.cover, params)
        self.checker = make_checker(robot, None, backend)
        self._mark = np.zeros(self.outer.size, dtype=np.uint8)
        self._out = np.empty(self.outer.size, dtype=np.int64)

    def row(self, path) -> tuple[np.ndarray, np.ndarray, int]:
        """(outer voxel ids, inner voxel ids, flags) of one primitive."""
        cov, p = self.cover, self.params
        s_dense = self.checker.path_samples(path, self.resolution)
        flags = _BASE_VALID if self.checker.path_valid(path, self.resolution) else 0
        s_in = s_dense[:: p.stride]
        breaks = cubic_breaks(path)
        s_out = np.union1d(np.union1d(s_in, s_dense[-1:]), breaks if breaks is not None else np.zeros(0))
        Q = np.asarray(path(s_out), dtype=float)
        R, P = cov.placements(Q)
        outer = np.zeros(0, dtype=np.int32)
        if breaks is not None:
            # ball centres at samples 0..M-2, each inflated to cover its interval [s_k, s_k+1]
            C = np.einsum("kbij,bj->kbi", R[:, cov.joints], cov.centres) + P[:, cov.joints]
            if Q.shape[0] > 1:
                h = np.diff(s_out)
                a = s_out[:-1] + _EPS_S * h
                b = s_out[1:] - _EPS_S * h
                m2 = np.maximum(np.abs(path(a, 2)), np.abs(path(b, 2))) * (1 + 1e-6)
                D = np.abs(np.diff(Q, axis=0)) + (h * h / 8.0)[:, None] * m2 + 1e-12
                rad = cov.radii[None, :] + D @ cov.coeff.T + p.margin
                C = C[:-1]
            else:
                rad = np.broadcast_to(cov.radii + p.margin, C.shape[:2])
            g = self.outer
            n = _raster(
                np.ascontiguousarray(C.reshape(-1, 3)),
                np.ascontiguousarray(rad.reshape(-1)),
                np.asarray(g.origin, dtype=float),
                g.voxel,
                *g.shape,
                self._mark,
                self._out,
            )
            if n >= 0:
                outer = np.sort(self._out[:n]).astype(np.int32)
                flags |= _COVERED
        # inner: surface points at configurations the dense check checks
        keep = np.isin(s_out, s_in)
        Ri, Pi = R[keep][:, cov.point_joints], P[keep][:, cov.point_joints]
        X = (np.einsum("kbij,bj->kbi", Ri, cov.points) + Pi).reshape(-1, 3)
        g = self.inner
        ijk = np.floor((X - np.asarray(g.origin)) / g.voxel).astype(np.int64)
        ok = np.all((ijk >= 0) & (ijk < np.asarray(g.shape)), axis=1)
        inner = np.unique(g.flat(ijk[ok])).astype(np.int32)
        return outer, inner, flags


def sweep_rows(robot, paths, resolution: float, params: SweepParams | None = None, backend: str = "coal"):
    """[(outer voxel ids, inner voxel ids, flags)] of ``paths`` (see the module docstring)."""
    sw = _Sweeper(robot, params or SweepParams(), resolution, backend)
    return [sw.row(p) for p in paths]


def index_meta(robot, params: SweepParams, resolution: float) -> dict:
    """What the file stores beside the rows: parameters, grids, robot identity, collision geometry digest
    (``Robot.collision_geometry``: the cover is built from that geometry), resolution."""
    cover = RobotCover(robot, params)
    outer, inner = _grids(cover, params)
    geometry = robot.collision_geometry()
    meta = {
        "params": asdict(params),
        "resolution": float(resolution),
        "robot_identity": robot.identity(),
        "collision_geometry": None if geometry is None else geometry["digest"],
        "outer": asdict(outer),
        "inner": asdict(inner),
    }
    return json.loads(json.dumps(meta, sort_keys=True))  # as stored (lists, not tuples)


# ----------------------------------------------------------------------------------------- obstacles
def _world_half_extent(o) -> np.ndarray:
    if o.kind == "box":
        half = 0.5 * np.asarray(o.dims)
    elif o.kind == "cylinder":
        half = np.array([o.dims[1], o.dims[1], 0.5 * o.dims[0]])
    else:
        half = np.full(3, o.dims[0])
    return np.abs(o.rotation) @ half


_KINDS = {"box": 0, "cylinder": 1, "sphere": 2}


@njit(cache=True)
def _obstacle_kernel(kind, pos, rot, half, rho, margin, inner, origin, h, lo, hi, ny, nz, out):
    """Flat ids of the voxels in the index box [lo, hi] that pass the test (c: the voxel's centre). Outer
    (both necessary for the voxel to come within ``margin`` of the obstacle): c within ``rho`` (half a
    diagonal + margin) of it, and, for a box, the voxel's and the box's projections on the box's axes
    overlap. Inner (sufficient for the voxel to lie inside the obstacle shrunk by ``margin``): a box holds
    the voxel's projections on its axes; a cylinder or sphere holds the ball of radius ``rho`` around c.
    ``half``: box half-sides; cylinder (radius, radius, half-height); sphere (radius, ., .)."""
    e0 = 0.5 * h * (abs(rot[0, 0]) + abs(rot[1, 0]) + abs(rot[2, 0]))  # the voxel's half-extents on the
    e1 = 0.5 * h * (abs(rot[0, 1]) + abs(rot[1, 1]) + abs(rot[2, 1]))  # obstacle's axes
    e2 = 0.5 * h * (abs(rot[0, 2]) + abs(rot[1, 2]) + abs(rot[2, 2]))
    n = 0
    for i in range(lo[0], hi[0] + 1):
        x = origin[0] + (i + 0.5) * h - pos[0]
        for j in range(lo[1], hi[1] + 1):
            y = origin[1] + (j + 0.5) * h - pos[1]
            for k in range(lo[2], hi[2] + 1):
                z = origin[2] + (k + 0.5) * h - pos[2]
                # local coordinates: rot^T (c - pos)
                u = rot[0, 0] * x + rot[1, 0] * y + rot[2, 0] * z
                v = rot[0, 1] * x + rot[1, 1] * y + rot[2, 1] * z
                w = rot[0, 2] * x + rot[1, 2] * y + rot[2, 2] * z
                if kind == 0:
                    if inner:
                        ok = (
                            abs(u) + e0 <= half[0] - margin
                            and abs(v) + e1 <= half[1] - margin
                            and abs(w) + e2 <= half[2] - margin
                        )
                    else:
                        du = max(abs(u) - half[0], 0.0)
                        dv = max(abs(v) - half[1], 0.0)
                        dw = max(abs(w) - half[2], 0.0)
                        ok = (
                            du * du + dv * dv + dw * dw <= rho * rho
                            and abs(u) <= half[0] + e0 + margin
                            and abs(v) <= half[1] + e1 + margin
                            and abs(w) <= half[2] + e2 + margin
                        )
                elif kind == 1:
                    r = math.sqrt(u * u + v * v)
                    if inner:
                        ok = r <= half[0] - rho and abs(w) <= half[2] - rho
                    else:
                        dr = max(r - half[0], 0.0)
                        dw = max(abs(w) - half[2], 0.0)
                        ok = dr * dr + dw * dw <= rho * rho
                else:
                    r = math.sqrt(u * u + v * v + w * w)
                    ok = r <= half[0] - rho if inner else r <= half[0] + rho
                if ok:
                    out[n] = (i * ny + j) * nz + k
                    n += 1
    return n


def _half(o) -> np.ndarray:
    if o.kind == "box":
        return 0.5 * np.asarray(o.dims, dtype=float)
    if o.kind == "cylinder":
        return np.array([o.dims[1], o.dims[1], 0.5 * o.dims[0]])
    return np.array([o.dims[0], o.dims[0], o.dims[0]], dtype=float)


def obstacle_voxels(o, grid: Grid, inner: bool, margin: float) -> np.ndarray:
    """Flat ids of the voxels of ``grid`` an obstacle may come within ``margin`` of (``inner=False``) or
    certainly holds inside it shrunk by ``margin`` (``inner=True``); tests in :func:`_obstacle_kernel`."""
    pos, rot = np.asarray(o.position, dtype=float), np.ascontiguousarray(o.rotation, dtype=float)
    rho = 0.5 * math.sqrt(3) * grid.voxel + margin
    ext = _world_half_extent(o) + (0.0 if inner else rho)
    org, h, shape = np.asarray(grid.origin, dtype=float), grid.voxel, np.asarray(grid.shape)
    lo = np.floor((pos - ext - org) / h).astype(np.int64)
    hi = np.floor((pos + ext - org) / h).astype(np.int64)
    if np.any(hi < 0) or np.any(lo >= shape):
        return np.zeros(0, dtype=np.int64)
    lo, hi = np.clip(lo, 0, shape - 1), np.clip(hi, 0, shape - 1)
    out = np.empty(int(np.prod(hi - lo + 1)), dtype=np.int64)
    n = _obstacle_kernel(
        _KINDS[o.kind], pos, rot, _half(o), rho, margin, inner, org, h, lo, hi, int(shape[1]), int(shape[2]), out
    )
    return out[:n]


# ----------------------------------------------------------------------------------------- the index
def _csr(rows: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel-major arrays of primitive-major rows: (occupied voxel ids, indptr, primitive ids), each voxel's
    primitive ids ascending. A counting sort over the voxel ids (:func:`_counting_csr`): linear in the
    entries, and no sort's int64 copies (100,000 Panda primitives have 390 million entries)."""
    lens = np.array([r.size for r in rows], dtype=np.int64)
    vox = np.concatenate(rows) if rows else np.zeros(0, np.int32)
    if vox.size and int(vox.min()) < 0:
        raise ValueError("voxel ids are non-negative")
    pids = np.empty(vox.size, dtype=np.uint16 if len(rows) <= 65536 else np.int32)
    occupied, indptr = _counting_csr(vox, lens, int(vox.max()) + 1 if vox.size else 0, pids)
    return occupied, indptr, pids


@njit(cache=True)
def _counting_csr(vox, lens, nvox, pids):
    """:func:`_csr`'s counting sort: ``pids`` filled voxel-major (stable: rows in order); (occupied, indptr)."""
    cursor = np.zeros(nvox, np.int64)
    for v in vox:
        cursor[v] += 1
    m = 0
    for k in range(nvox):
        if cursor[k] > 0:
            m += 1
    occupied = np.empty(m, np.int64)
    indptr = np.empty(m + 1, np.int64)
    j, total = 0, 0
    for k in range(nvox):
        c = cursor[k]
        if c > 0:
            occupied[j] = k
            indptr[j] = total
            j += 1
        cursor[k] = total
        total += c
    indptr[m] = total
    p = 0
    for r in range(lens.size):
        for _ in range(lens[r]):
            v = vox[p]
            pids[cursor[v]] = r
            cursor[v] += 1
            p += 1
    return occupied, indptr


class SweepIndex:
    """The swept-volume index of a library's primitives (immutable); :meth:`classify` a scene."""

    def __init__(self, meta: dict, rows: list[tuple[np.ndarray, np.ndarray, int]]):
        flags = np.array([f for *_, f in rows], dtype=np.int8).reshape(-1)
        self._setup(meta, flags, _csr([r[0] for r in rows]), _csr([r[1] for r in rows]))

    def _setup(self, meta: dict, flags: np.ndarray, outer: tuple, inner: tuple) -> None:
        self.meta = meta
        p = dict(meta["params"])
        self.params = SweepParams(**p)
        self.outer = Grid(tuple(meta["outer"]["origin"]), float(meta["outer"]["voxel"]), tuple(meta["outer"]["shape"]))
        self.inner = Grid(tuple(meta["inner"]["origin"]), float(meta["inner"]["voxel"]), tuple(meta["inner"]["shape"]))
        self.n = int(flags.size)
        self.flags = flags
        self._out, self._in = tuple(outer), tuple(inner)
        self.covered = (self.flags & _COVERED) != 0
        self.base_valid = (self.flags & _BASE_VALID) != 0
        self.entries = (int(self._out[2].size), int(self._in[2].size))  # one primitive id per row voxel

    #: The names of :meth:`to_arrays`, in the order of the CSR tuples (occupied voxels, indptr, primitive ids).
    ARRAYS = ("flags", "outer_voxels", "outer_indptr", "outer_pids", "inner_voxels", "inner_indptr", "inner_pids")

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The index as named arrays (the library's sidecar stores them: pathgraph/library/sidecar.py)."""
        return dict(zip(self.ARRAYS, (self.flags, *self._out, *self._in)))

    @classmethod
    def from_arrays(cls, meta: dict, arrays: dict) -> "SweepIndex":
        """The index of :meth:`to_arrays`' arrays (read-only, memory-mapped or not) and its ``meta``."""
        a = [arrays[k] for k in cls.ARRAYS]
        out = cls.__new__(cls)
        out._setup(meta, a[0], tuple(a[1:4]), tuple(a[4:7]))
        return out

    @property
    def nbytes(self) -> int:
        """Bytes of the rows uncompressed (int32 voxel ids + a flag byte per primitive); the file stores them
        compressed (pathgraph info reports that size)."""
        return 4 * (self.entries[0] + self.entries[1]) + self.n

    @property
    def bytes_per_primitive(self) -> float:
        return self.nbytes / max(self.n, 1)

    @property
    def memory(self) -> int:
        """Bytes of the in-memory lookup arrays."""
        return sum(a.nbytes for a in (*self._out, *self._in, self.flags))

    def _hits(self, csr, ids: np.ndarray, n: int) -> np.ndarray:
        occupied, indptr, pids = csr
        hit = np.zeros(n, dtype=bool)
        if ids.size == 0 or occupied.size == 0:
            return hit
        pos = np.searchsorted(occupied, ids)
        valid = pos < occupied.size
        pos = pos[valid]
        pos = pos[occupied[pos] == ids[valid]]
        if pos.size == 0:
            return hit
        starts, ends = indptr[pos], indptr[pos + 1]
        lens = ends - starts
        total = int(lens.sum())
        if total:
            offs = np.repeat(starts - (np.cumsum(lens) - lens), lens) + np.arange(total)
            hit[pids[offs]] = True
        return hit

    def classify(self, scene, n: int | None = None) -> np.ndarray:
        """Verdicts (int8: FREE 1, BLOCKED 0, UNCERTAIN -1) of primitives 0..n-1 (default: the indexed ones;
        primitives beyond them are UNCERTAIN) in ``scene`` (a pathgraph Scene), from the index alone."""
        from pathgraph.geometry.scene import Scene

        if not isinstance(scene, Scene):
            raise InputError(f"scene must be a pathgraph Scene, got {type(scene).__name__}")
        n = self.n if n is None else int(n)
        m = self.params.margin
        out_ids = [obstacle_voxels(o, self.outer, False, m) for o in scene]
        in_ids = [obstacle_voxels(o, self.inner, True, m) for o in scene]
        out_ids = np.unique(np.concatenate(out_ids)) if out_ids else np.zeros(0, np.int64)
        in_ids = np.unique(np.concatenate(in_ids)) if in_ids else np.zeros(0, np.int64)
        touched = self._hits(self._out, out_ids, self.n) | ~self.covered
        inside = self._hits(self._in, in_ids, self.n) | ~self.base_valid
        v = np.where(inside, BLOCKED, np.where(touched, UNCERTAIN, FREE)).astype(np.int8)
        if n <= self.n:
            return v[:n]
        return np.concatenate([v, np.full(n - self.n, UNCERTAIN, dtype=np.int8)])

    def warm(self) -> None:
        """Compile the numba kernels of :meth:`classify` now (the first call in a process compiles them,
        ~1 s without numba's on-disk cache), so that no query's budget pays for it. Once per process."""
        global _WARM
        if not _WARM:
            from pathgraph.geometry.scene import Obstacle, Scene

            self.classify(Scene([Obstacle("warm-up", "sphere", (0.01,), (0.3, 0.0, 0.3))]), 1)
            _WARM = True

    def __repr__(self) -> str:
        return (
            f"SweepIndex({self.n} primitives, voxel {self.params.voxel} m / inner {self.params.inner_voxel} m, "
            f"{self.bytes_per_primitive:.0f} B per primitive)"
        )


def build_index(
    robot, paths, resolution: float, params: SweepParams | None = None, backend: str = "coal"
) -> SweepIndex:
    """An in-memory index of ``paths`` (a library's primitives, by id)."""
    params = params or SweepParams()
    return SweepIndex(index_meta(robot, params, resolution), sweep_rows(robot, paths, resolution, params, backend))


# ----------------------------------------------------------------------------------------- rows <-> blobs
def _pack(ids: np.ndarray) -> bytes:
    """Sorted voxel ids as zlib-compressed int32 differences (runs along z make them mostly 1)."""
    d = np.diff(np.asarray(ids, dtype=np.int64), prepend=0).astype("<i4")
    return zlib.compress(d.tobytes(), 6)


def _unpack(b: bytes) -> np.ndarray:
    return np.cumsum(np.frombuffer(zlib.decompress(b), dtype="<i4"), dtype=np.int64).astype(np.int32)


def row_blobs(row) -> tuple[bytes, bytes, int]:
    """The stored form of one row (outer, inner, flags)."""
    outer, inner, flags = row
    return _pack(outer), _pack(inner), int(flags)


def row_from_blobs(outer: bytes, inner: bytes, flags: int) -> tuple[np.ndarray, np.ndarray, int]:
    return _unpack(outer), _unpack(inner), int(flags)


def meta_json(meta: dict) -> str:
    return json.dumps(meta, sort_keys=True)


class Prepared(int):
    """What ``prepare(scene)`` returns: an int — the number of primitives found blocked (certainly blocked,
    by the index alone, for ``exact=False``) — with the counts ``free``, ``blocked``, ``uncertain`` (0 when
    exact), ``exact``, and ``index``: the index's own (free, blocked, uncertain) counts (all uncertain
    without an index)."""

    free: int
    blocked: int
    uncertain: int
    exact: bool
    index: tuple

    def __new__(cls, value: int, *, free: int, blocked: int, uncertain: int, exact: bool, index: tuple):
        self = super().__new__(cls, int(value))
        self.free, self.blocked, self.uncertain, self.exact, self.index = free, blocked, uncertain, exact, tuple(index)
        return self

    def __reduce__(self):
        return (_prepared, (int(self), self.free, self.blocked, self.uncertain, self.exact, self.index))

    def __repr__(self) -> str:
        return (
            f"Prepared({int(self)}: free {self.free}, blocked {self.blocked}, uncertain {self.uncertain}, "
            f"exact={self.exact})"
        )


def _prepared(value, free, blocked, uncertain, exact, index) -> Prepared:
    return Prepared(value, free=free, blocked=blocked, uncertain=uncertain, exact=exact, index=index)


# ----------------------------------------------------------------------------------------- the library file
SWEEP_CHUNK = 200  # primitives per transaction of the index stage


def sweep_chunk(sweeper: "_Sweeper", chunk) -> list[tuple]:
    """The stored rows (primitive, outer blob, inner blob, flags) of a chunk of (primitive, kind, params)."""
    from pathgraph.library.storage import stored_path

    return [(pid, *row_blobs(sweeper.row(stored_path(kind, p)))) for pid, kind, p in chunk]


def sweeper(robot, params: SweepParams, resolution: float, backend: str) -> "_Sweeper":
    """The per-process row maker of an index (pinocchio Data and scratch: one per thread or process)."""
    return _Sweeper(robot, params, resolution, backend)


def index_library(
    lib, robot, params: SweepParams | None = None, backend: str | None = None, progress=None, rows=None
) -> dict:
    """Add (or complete) the swept-volume index of the library file ``lib`` (an open, writable
    :class:`~pathgraph.library.storage.LibraryFile`) for ``robot``: rows for every primitive that has none, a chunk
    per transaction (an interrupted run resumes); an index of other parameters is replaced. Returns the
    index meta. The library's digest does not cover the index (it is derived data). ``rows(params,
    resolution, backend, chunks)``: the stored rows of each chunk, in order (the build maps them over its
    worker processes or Dask: library_builders/build.py); default: made here, one chunk after another."""
    lp = lib.meta("params")
    params = params or SweepParams()
    resolution = float(lp["resolution"])
    meta = index_meta(robot, params, resolution)
    old = lib.sweep_meta()
    with lib.transaction() as c:
        stale = old is None or {k: v for k, v in old.items() if k != "complete"} != meta
        lib.create_sweep(clear=stale)
        if stale:
            lib.set_meta(c, "sweep", {**meta, "complete": False})
    have = lib.read_sweep_ids()
    todo = [(r.id, r.kind, r.params) for r in lib.read_primitives() if r.id not in have]
    if todo:
        backend = backend or lp.get("backend", "coal")
        chunks = [todo[k : k + SWEEP_CHUNK] for k in range(0, len(todo), SWEEP_CHUNK)]
        if rows is None:
            sw = sweeper(robot, params, resolution, backend)
            results = (sweep_chunk(sw, chunk) for chunk in chunks)
        else:
            results = rows(params, resolution, backend, chunks)
        done = len(have)
        for result in results:
            with lib.transaction():
                lib.write_sweep(result)
            done += len(result)
            if progress is not None:
                progress("sweep", done, len(have) + len(todo))
    with lib.transaction() as c:
        lib.set_meta(c, "sweep", {**meta, "complete": True})
    return meta


def load_index(
    lib,
    robot_identity: str | None = None,
    resolution: float | None = None,
    geometry: str | None = None,
    sidecar=None,
    digest: str | None = None,
) -> SweepIndex | None:
    """The stored index of an open library file (inside the caller's snapshot), or None if it has none, an
    unfinished one, one of another version, robot, collision geometry (``geometry``: the library's stored
    collision-geometry digest, None for a library built before it was stored) or resolution, or one with a gap
    in its rows. With a ``sidecar`` (pathgraph/library/sidecar.py) and the library's ``digest``, its arrays
    are read from there (made from the rows once)."""
    meta = lib.sweep_meta()
    if not meta or not meta.get("complete") or meta.get("params", {}).get("version") != SWEEP_VERSION:
        return None
    if robot_identity is not None and meta.get("robot_identity") != robot_identity:
        return None
    if meta.get("collision_geometry") != geometry:
        return None
    if resolution is not None and float(meta.get("resolution", -1)) != float(resolution):
        return None
    meta = {k: v for k, v in meta.items() if k != "complete"}
    if sidecar is None or digest is None:
        rows = lib.read_sweep()
        if any(r.primitive != k for k, r in enumerate(rows)):
            return None
        return SweepIndex(meta, [row_from_blobs(r.outer, r.inner, r.flags) for r in rows])
    n, lo, hi = lib.sweep_span()
    if n and (lo != 0 or hi != n - 1):
        return None  # a gap in its rows

    def make():
        rows = lib.read_sweep()
        return SweepIndex(meta, [row_from_blobs(r.outer, r.inner, r.flags) for r in rows]).to_arrays(), {}

    return SweepIndex.from_arrays(meta, sidecar.group("sweep", sweep_key(digest, meta, n), make)[0])


def sweep_key(digest: str, meta: dict, n: int) -> str:
    """The sidecar key of a library's index arrays: its digest, the index's meta and rows, the deriving code."""
    from pathgraph.library.sidecar import code_key, group_key

    return group_key(digest, meta, n, code_key("pathgraph.library.sweep", "pathgraph.library.sidecar"))
