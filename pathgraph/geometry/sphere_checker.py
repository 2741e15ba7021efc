"""The ``"spheres"`` collision backend: batched compiled checks on the conservative sphere model, coal where
they cannot decide.

For a batch of configurations (one compiled kernel, chunks on threads without the GIL:
pathgraph/geometry/sphere_kernels.py): forward kinematics of the joints, then per link its sphere tree
(pathgraph/geometry/spheres.py) against the scene's boxes, cylinders and spheres — coarse to fine, a cleared
node skipping its subtree — and against the trees of the links it may touch (``self_collision_pairs``); the
exact tests are pathgraph/geometry/narrowphase.py's.
Each configuration gets one of three verdicts, and none is a guess:

* **free** — every ball clears every obstacle and every checked link, or where a leaf ball overlaps, the
  mesh triangles it holds pieces of are separated from the obstacle (box, sphere) or from the other leaf's
  triangles by more than 1e-6 m on a separating axis (13 axes triangle-box, 17 triangle-triangle);
* **in collision** — a true point of a link (a mesh vertex, a point of a primitive) lies strictly inside an
  obstacle, or two triangles overlap by more than 1e-6 m on every separating axis: coal's verdict too;
* **uncertain** — neither: contact within 1e-6 m, a cylinder obstacle near a leaf, a robot primitive (its
  cells carry no triangles), or two links near each other over so large an area that following the trees
  costs more than ``sphere_kernels._NODE_PAIRS`` node pairs (a leaf pair too close to tell does not end the descent: a
  contact found elsewhere still decides). Only these configurations go to coal (``coal.collide`` on the
  geometry and the obstacle shapes), and only on the flagged pairs.

So the verdicts are coal's on the exact geometry (``tests/test_spheres.py`` compares them on thousands of
configurations; ``stats`` counts each verdict). The continuous certificate, margin queries, distances and
named pairs are those of a :class:`~pathgraph.geometry.collision.CoalChecker` built on first use (plain
verdicts never build it: the checker's build is linear in the obstacles).

Obstacles are bucketed on a uniform grid (built in time linear in their number) once a scene has more
than ``_GRID_FROM`` of them; smaller scenes are scanned.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from pathgraph import _threads
from pathgraph.geometry.meshes import link_frame_of
from pathgraph.geometry.coal_checker import CoalChecker, _coal_shape
from pathgraph.geometry.collision import (
    _OPTIONS,
    _PARALLEL_MIN_BATCH,
    BACKENDS,
    CollisionChecker,
)
from pathgraph.geometry.sphere_kernels import (
    _GRID_FROM,
    _IN_ORDER,
    _INSIDE_EPS,
    _MAX_FLAGS,
    COLLISION,
    FREE,
    UNCERTAIN,
    _check_serial,
    _grid,
    _tree_arrays,
    check_one,
    kinematic_arrays,
    obstacle_arrays,
    scratch,
)

# the kernel's names here too (pathgraph/geometry/sphere_kernels.py defines them)
__all__ = [
    "SphereChecker", "kinematic_arrays", "obstacle_arrays", "check_one", "scratch", "FREE", "COLLISION", "UNCERTAIN",
]  # fmt: skip

#: path_valid checks paths of up to this many samples in one serial compiled pass (coarse to fine, to the first
#: collision); longer ones the coarsest alone first, then the rest in a batch over threads (a free path's samples
#: are all checked: on two threads in half the time, from about as many as a batch is spread from)
_SERIAL_SAMPLES = _PARALLEL_MIN_BATCH


_WARM = False


def warm(robot, prefill: bool = True) -> None:
    """Build ``robot``'s sphere model (kept on the robot), start proving its pair tables' blocks in the
    background (``prefill``), and, once per process, compile the kernels (or load them from numba's on-disk cache: the
    first compile in a fresh checkout takes tens of seconds) now, so that no query's budget pays for them: a
    batch, a single check and a path, in a scene large enough for the obstacle grid."""
    global _WARM
    robot.spheres
    if not _WARM:
        from pathgraph.geometry.path import LinearPath
        from pathgraph.geometry.scene import Obstacle, Scene

        far = [Obstacle(f"warm-{k}", "sphere", (0.01,), (5.0 + 0.05 * k, 5.0, 5.0)) for k in range(_GRID_FROM)]
        far += [Obstacle("warm-box", "box", (0.01, 0.01, 0.01), (-5.0, 5.0, 5.0))]
        far += [Obstacle("warm-cylinder", "cylinder", (0.01, 0.02), (-5.0, -5.0, 5.0))]
        checker = SphereChecker(robot, Scene(far))
        lo, hi = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
        q = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        checker.valid_many(np.stack([q, q]))
        checker.is_valid(q)
        checker.path_valid(LinearPath(q, q + 1e-3 * np.sign(hi - q)), 0.01)
        _WARM = True
    if prefill:
        from pathgraph.geometry.pair_table import prefill_soon

        prefill_soon(robot, SphereChecker(robot))


# --------------------------------------------------------------------------- the backend
class SphereChecker(CollisionChecker):
    """Collision checker on the conservative sphere model with coal as the exact tier (module docstring).

    ``padding`` (m) inflates the balls (more uncertain verdicts, same answers). Its verdicts are coal's; so
    are its continuous certificates and named pairs, which it asks the coal checker it holds. Not
    thread-safe (like every checker; the compiled batch uses ``threads`` threads, default pathgraph's).
    """

    backend = "spheres"
    continuous = True  # the coal checker's certificates

    def __init__(self, robot, scene=None, *, padding: float = 0.0, threads: int | None = None):
        self.padding = padding
        self._threads_option = threads
        super().__init__(robot, scene)

    def _options(self) -> dict:
        return {"padding": self.padding, "threads": self._threads_option}

    def _build(self) -> None:
        from pathgraph.geometry.spheres import SphereModel

        robot = self.robot
        model = robot.spheres if self.padding == 0 else SphereModel.of(robot, padding=self.padding)
        self.model = model
        self._exact = None  # the full coal checker: built when first needed (certificates, distances, names)
        # the exact tier of flagged pairs: coal on the robot's geometry and the obstacles' shapes, directly
        gm = robot.collision_model
        self._gdata = pin.GeometryData(gm)
        self._pdata = robot.model.createData()
        self._obstacles = tuple(self.scene)
        self._shapes: dict[int, tuple] = {}  # obstacle -> (coal shape, pose), made when first flagged
        self._request = coal.CollisionRequest()
        self._result = coal.CollisionResult()  # cleared before each call
        self._geoms = [go.geometry for go in gm.geometryObjects]  # (each access makes a new wrapper)
        self._tree = _tree_arrays(model.tree)
        self._kin = kinematic_arrays(robot.model)
        self._obs = obstacle_arrays(self.scene)
        kind, R, P, H, lo, hi = self._obs
        use = len(self.scene) >= _GRID_FROM
        origin, cell, shape, offsets, ids = _grid(lo, hi) if use else _grid(lo[:0], hi[:0])
        self._grid = (origin, float(cell), shape, offsets, ids, bool(use))
        # geometries per link of the model, and the link pairs of the self-collision pairs
        gm = robot.collision_model
        link_index = {name: k for k, name in enumerate(model.links)}
        frame_link = []
        for go in gm.geometryObjects:  # the link each geometry hangs from, as the model's links are found
            frame_link.append(link_index.get(robot.model.frames[link_frame_of(robot.model, go)].name, -1))
        self._geom_link = np.array(frame_link, dtype=np.int64)
        self._link_geoms = [np.flatnonzero(self._geom_link == k) for k in range(len(model.links))]
        uncovered = [k for k, li in enumerate(frame_link) if li < 0]
        pairs: dict[tuple[int, int], list[int]] = {}
        self._always = []  # pair indices (coal checker's) with an uncovered geometry: always exact
        for k, (i, j) in enumerate(self.self_pairs):
            a, b = frame_link[i], frame_link[j]
            if a < 0 or b < 0:
                self._always.append(k)
                continue
            pairs.setdefault((min(a, b), max(a, b)), []).append(k)
        self._link_pairs = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
        self._link_pair_rows = [pairs[tuple(p)] for p in self._link_pairs]
        from pathgraph.geometry.pair_table import tables_of

        self.pair_table = tables_of(robot, self._link_pairs, self._kin)
        self._pairs = (self._link_pairs, *self.pair_table.arrays())
        n_self, n_robot = len(self.self_pairs), len(self._robot_names)
        for o in range(len(self.scene)):
            self._always += [n_self + o * n_robot + g for g in uncovered]
        self._n_self, self._n_robot = n_self, n_robot
        self.threads = _threads.threads() if self._threads_option is None else int(self._threads_option)
        self.stats = {"free": 0, "collision": 0, "uncertain": 0}
        self._scratch = self._workspace()  # kept: a single check allocates nothing
        self._scratches = [self._scratch]  # one per thread of a batch
        self._one = (np.empty(1, dtype=np.int64), np.empty(1, dtype=np.int64), np.empty((1, _MAX_FLAGS, 3), np.int64))

    def _workspace(self) -> tuple:
        nj, m = self._kin[0].shape[0], len(self.scene)
        return (
            np.empty((nj, 3, 3)),
            np.empty((nj, 3)),
            # centres in columns 0-2; a (nodes, 3) array crashed the tests (some access past the last node,
            # not found yet), so the old (nodes + 1, 4) shape stays
            np.zeros((self.model.tree.node_radius.size + 1, 4)),
            np.zeros(m + 1, dtype=np.int64),
            np.empty(max(m, 1), dtype=np.int64),
        )

    def kernel(self, own: bool = False) -> tuple:
        """The arguments of :func:`check_one` after the configuration and before the flags row (this
        checker's arrays and its single-check workspace), for compiled loops of other modules that check
        configurations one at a time (planners/connect.py). Not thread-safe, as the checker — except with
        ``own``: a workspace of its own, for a loop on another thread beside the checker's (the arrays are
        read only, but for the pair tables' cell states: a race on a cell costs work, never a verdict)."""
        work = self._workspace() if own else self._scratch
        return (self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS, *work)

    # ------------------------------------------------------------- verdicts
    def verdicts(self, Q: np.ndarray, first: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(verdict (n,) 0 free / 1 collision / 2 uncertain, flagged-pair counts (n,) or -1 for "every pair",
        flags (n, 16, 3)) of the rows of Q (validated, within limits) from the sphere model alone."""
        Q = np.require(Q, np.float64, ["C", "W"])  # (a read-only array would be a second compiled signature)
        n = Q.shape[0]
        verdict = np.empty(n, dtype=np.int64)
        nflags = np.empty(n, dtype=np.int64)
        flags = np.empty((n, _MAX_FLAGS, 3), dtype=np.int64)
        if n < _PARALLEL_MIN_BATCH or self.threads < 2:
            _check_serial(
                Q, _IN_ORDER, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
                verdict, nflags, flags, bool(first), *self._scratch,
            )  # fmt: skip
            return verdict, nflags, flags
        chunks = np.array_split(np.arange(n), min(self.threads, n // (_PARALLEL_MIN_BATCH // 2)))
        while len(self._scratches) < len(chunks):
            self._scratches.append(self._workspace())

        def run(k):
            rows = chunks[k]
            a, b = int(rows[0]), int(rows[-1]) + 1
            _check_serial(
                Q[a:b], _IN_ORDER, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
                verdict[a:b], nflags[a:b], flags[a:b], bool(first), *self._scratches[k],
            )  # fmt: skip

        list(_threads.batch_pool().map(run, range(len(chunks))))
        return verdict, nflags, flags

    @property
    def exact(self) -> CoalChecker:
        """The coal checker of the same robot and scene (continuous certificates, margins, named pairs,
        distances), built on first use: plain verdicts never need it."""
        if self._exact is None:
            self._exact = CoalChecker(self.robot, self.scene, threads=self._threads_option)
        return self._exact

    def _exact_pairs(self, q: np.ndarray, nflag: int, flags: np.ndarray) -> bool:
        """coal on the flagged pairs of an uncertain configuration (every pair if ``nflag`` < 0), called on
        the geometry and the obstacles' shapes directly (pair index = n_self + obstacle * n_robot + geometry,
        as in :attr:`pairs`)."""
        if nflag < 0:
            rows = range(len(self.self_pairs) + len(self.scene) * self._n_robot)
        else:
            rows = list(self._always)
            for kind, a, b in flags[:nflag]:
                if kind == 0:
                    base = self._n_self + int(b) * self._n_robot
                    rows += [base + int(g) for g in self._link_geoms[a]]
                else:
                    rows += self._link_pair_rows[a]
        gm, gd = self.robot.collision_model, self._gdata
        pin.updateGeometryPlacements(self.robot.model, self._pdata, gm, gd, q)
        geoms, request, result = self._geoms, self._request, self._result
        placed: dict = {}  # geometry -> its coal pose at q, made once per call

        def pose(g: int):
            tf = placed.get(g)
            if tf is None:
                tf = placed[g] = coal.Transform3s(gd.oMg[g])
            return tf

        for k in rows:
            if k < self._n_self:
                i, j = self.self_pairs[k]
                other, tf = geoms[j], pose(j)
            else:
                o, i = divmod(k - self._n_self, self._n_robot)
                other, tf = self._obstacle_shape(o)
            result.clear()
            if coal.collide(geoms[i], pose(i), other, tf, request, result):
                return True
        return False

    def _obstacle_shape(self, k: int) -> tuple:
        """(coal shape, coal pose) of obstacle ``k``: built on first use, so a scene of thousands of obstacles
        costs only its arrays (obstacle_arrays) until the exact tier needs one."""
        got = self._shapes.get(k)
        if got is None:
            o = self._obstacles[k]
            got = self._shapes[k] = (_coal_shape(o), coal.Transform3s(o.rotation, np.asarray(o.position, float)))
        return got

    def _counted(self, verdict: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(collision flags, uncertain rows) of a batch's verdicts, counted in ``stats``."""
        out = verdict == COLLISION
        unsure = np.flatnonzero(verdict == UNCERTAIN)
        self.stats["free"] += int(np.sum(verdict == FREE))
        self.stats["collision"] += int(out.sum())
        self.stats["uncertain"] += int(unsure.size)
        return out, unsure

    def _collides_groups(self, Q: np.ndarray, owner: np.ndarray) -> np.ndarray:
        verdict, nflags, flags = self.verdicts(Q)
        out, unsure = self._counted(verdict)
        done = np.zeros(int(owner.max()) + 1, dtype=bool)
        done[owner[out]] = True
        for k in unsure:  # coal only where the group is not decided yet
            if not done[owner[k]] and self._exact_pairs(np.ascontiguousarray(Q[k]), int(nflags[k]), flags[k]):
                out[k] = done[owner[k]] = True
        return out

    def _collides_many(self, Q: np.ndarray, mode: str = "all") -> np.ndarray:
        verdict, nflags, flags = self.verdicts(Q, first=mode == "any")  # ("first": every row up to it exact)
        out, unsure = self._counted(verdict)
        if mode == "any" and out.any():
            return out
        if mode == "first":  # exact up to the first collision: the uncertain rows before it, in order
            hit = np.flatnonzero(out)
            unsure = unsure[unsure < (hit[0] if hit.size else Q.shape[0])]
        for k in unsure:
            if self._exact_pairs(np.ascontiguousarray(Q[k]), int(nflags[k]), flags[k]):
                out[k] = True
                if mode != "all":
                    break
        return out

    def _path_collides(self, Q: np.ndarray, order: np.ndarray) -> bool:
        """A path's samples (:meth:`CollisionChecker._path_collides`): up to ``_SERIAL_SAMPLES`` of them in one
        compiled pass, in ``order``, stopping at the first collision; coal then decides the uncertain ones (in
        the same order) until one collides. Longer paths: batches over threads."""
        n = Q.shape[0]
        if n > _SERIAL_SAMPLES:
            return super()._path_collides(Q, order)
        Q = np.require(Q, np.float64, ["C", "W"])
        verdict, nflags, flags = self._path_buffers(n)
        _check_serial(
            Q, order, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
            verdict, nflags, flags, True, *self._scratch,
        )  # fmt: skip
        out, unsure = self._counted(verdict)
        if out.any():
            return True
        unsure = order[np.isin(order, unsure)] if unsure.size > 1 else unsure  # in the order given
        return any(self._exact_pairs(np.ascontiguousarray(Q[k]), int(nflags[k]), flags[k]) for k in unsure)

    def _path_buffers(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kept verdict, flag-count and flag buffers for a path's n samples (views of ``_SERIAL_SAMPLES`` rows)."""
        buf = self.__dict__.get("_path_buf")
        if buf is None:
            m = _SERIAL_SAMPLES
            buf = self._path_buf = (
                np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64), np.empty((m, _MAX_FLAGS, 3), np.int64)
            )  # fmt: skip
        return buf[0][:n], buf[1][:n], buf[2][:n]

    def _collides(self, q: np.ndarray) -> bool:
        verdict, nflags, flags = self._one  # one configuration: the kept buffers, the serial kernel
        row = np.require(q[None, :], np.float64, ["C", "W"])  # (read-only: a second compiled signature)
        _check_serial(
            row, _IN_ORDER, self._kin, self._tree, self._obs, self._grid, self._pairs, _INSIDE_EPS,
            verdict, nflags, flags, False, *self._scratch,
        )  # fmt: skip
        v = int(verdict[0])
        if v == FREE:
            self.stats["free"] += 1
            return False
        if v == COLLISION:
            self.stats["collision"] += 1
            return True
        self.stats["uncertain"] += 1
        return self._exact_pairs(q, int(nflags[0]), flags[0])

    def _colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        return self.exact._colliding_pairs(q)

    def _pair_distances(self, q: np.ndarray) -> np.ndarray:
        return self.exact._pair_distances(q)  # coal's, on the exact geometry (a compiled bound: not yet)

    def _nearest(self, q: np.ndarray) -> tuple[float, int]:
        return self.exact._nearest(q)  # coal's, which skips pairs farther apart than the nearest found

    def _margin_collides_many(self, Q: np.ndarray, margin: float, exact: bool = False) -> np.ndarray:
        return self.exact._margin_collides_many(Q, margin, exact)

    def _clearance_setup(self):
        return self.exact._clearance_setup()

    def path_clearance(self, path, s0: float = 0.0, s1: float = 1.0, floor=None, max_queries=None):
        """The coal checker's continuous certificate (:meth:`CollisionChecker.path_clearance`)."""
        kw = {} if floor is None else {"floor": floor}
        return self.exact.path_clearance(path, s0, s1, max_queries=max_queries, **kw)


BACKENDS["spheres"] = SphereChecker
_OPTIONS["spheres"] = {"padding", "threads"}
