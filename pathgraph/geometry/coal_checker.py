"""The ``"coal"`` collision backend (the default of ``make_checker``, and the verifier's): the obstacles become
coal geometries in a copy of the robot's pinocchio GeometryModel, attached to the universe joint;
``pin.computeCollisions`` runs on a broad-phase manager (DynamicAABBTree), about 4x faster than looping
over the pair list; batches go to ``pin.computeCollisionsInParallel``; margin queries (continuous
certificates) run on the convex hulls of the robot meshes. Registered in ``collision.BACKENDS``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pathgraph import _threads
from pathgraph._validate import optional_positive_int
from pathgraph.geometry.collision import (
    _OBSTACLE_PREFIX,
    _OPTIONS,
    _PARALLEL_MIN_BATCH,
    BACKENDS,
    CollisionChecker,
    _robot_cache,
    _signed,
)
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.scene import Obstacle, Scene

__all__ = ["CoalChecker"]


def _coal_shape(o: Obstacle):
    import coal

    if o.kind == "box":
        return coal.Box(*o.dims)
    if o.kind == "cylinder":
        height, radius = o.dims
        return coal.Cylinder(radius, height)  # coal takes (radius, full length)
    return coal.Sphere(o.dims[0])


class CoalChecker(CollisionChecker):
    """Collision checker on pinocchio + coal (the default backend).

    ``broadphase=True`` (default) runs ``pin.computeCollisions`` on a DynamicAABBTree broad-phase
    manager; ``False`` loops over the pair list (slower, same verdicts). Batches of at least 64
    configurations (:meth:`valid_many`, path checks) go to ``pin.computeCollisionsInParallel`` on a
    broad-phase manager pool of ``threads`` OpenMP threads (default None: pathgraph's thread count,
    i.e. the CPU count up to 8 unless ``pathgraph._threads.set_threads`` changed it; 1 = strictly
    serial): ~2.6x faster per configuration on 2 idle cores, less on a loaded machine, and the OpenMP
    workers spin briefly after each batch. The checker itself is not thread-safe.
    """

    backend = "coal"

    def __init__(
        self, robot: Robot, scene: Scene | None = None, *, broadphase: bool = True, threads: int | None = None
    ):
        self.broadphase = bool(broadphase)
        self._threads_option = threads = optional_positive_int(threads, "threads")
        self.threads = _threads.threads() if threads is None else threads  # None: follow set_threads
        super().__init__(robot, scene)

    def _options(self) -> dict:
        return {"broadphase": self.broadphase, "threads": self._threads_option}

    def _build(self) -> None:
        model = self.robot.model
        gm = self.robot.collision_model.copy()
        gm.removeAllCollisionPairs()
        for i, j in self.self_pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        n_robot = len(self._robot_names)
        for o in self.scene:
            placement = pin.SE3(o.rotation, np.asarray(o.position, dtype=float))
            idx = gm.addGeometryObject(pin.GeometryObject(_OBSTACLE_PREFIX + o.name, 0, 0, placement, _coal_shape(o)))
            for i in range(n_robot):
                gm.addCollisionPair(pin.CollisionPair(i, idx))
        self._model = model
        self._data = model.createData()
        self._gmodel = gm
        self._gdata = pin.GeometryData(gm)
        self._manager = None
        self._pool = None  # BroadPhaseManagerPool for batches, built on first use
        if self.broadphase:
            self._manager = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(model, gm, self._gdata)

    def _collides_many(self, Q: np.ndarray, mode: str = "all") -> np.ndarray:
        if self.threads < 2 or self._manager is None or Q.shape[0] < _PARALLEL_MIN_BATCH:
            return super()._collides_many(Q, mode)
        if self._pool is None:
            self._pool = pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(
                self._model, self._gmodel, self.threads
            )
        # stopping the whole batch at a collision leaves earlier rows of other threads unchecked: only
        # for "any"
        res = pin.computeCollisionsInParallel(self.threads, self._pool, np.asfortranarray(Q.T), True, mode == "any")
        return np.asarray(res).astype(bool).reshape(-1)

    def _pair_distances(self, q: np.ndarray) -> np.ndarray:
        gm, gd = self._gmodel, self._gdata
        pin.updateGeometryPlacements(self._model, self._data, gm, gd, q)
        d = np.array([pin.computeDistance(gm, gd, k).min_distance for k in range(len(gm.collisionPairs))])
        return _signed(d, lambda k: pin.computeCollision(gm, gd, k))

    continuous = True

    def _margin_data(self, margin: float, pooled: bool = False, exact: bool = False) -> list:
        """[serial manager (or GeometryData without broadphase), GeometryData, pool or None] whose pair
        requests carry ``margin`` x weight, on the hull model (or the meshes if ``exact``); the pool of
        ``threads`` workers is built on first ``pooled`` use."""
        cache = self.__dict__.setdefault("_margin_cache", {})
        got = cache.get((margin, exact))
        gmodel = self._gmodel if exact else self._hull_model()
        if got is None:
            self._clearance_setup()
            n_robot = len(self._robot_names)
            self_weight = dict(zip(self.self_pairs, self._self_weight))
            weights = np.array(
                [
                    self._robot_weight[cp.first]
                    if cp.second >= n_robot
                    else self_weight[(min(cp.first, cp.second), max(cp.first, cp.second))]
                    for cp in self._gmodel.collisionPairs
                ]
            )
            gdata = pin.GeometryData(gmodel)
            for req, m in zip(gdata.collisionRequests, margin * weights):
                req.security_margin = float(m)
            serial = (
                pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(self._model, gmodel, gdata)
                if self.broadphase
                else gdata
            )
            got = cache[(margin, exact)] = [serial, gdata, None]
        if pooled and got[2] is None:
            pool = pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(self._model, gmodel, self.threads)
            for gd in pool.getGeometryDatas():  # every worker's pair requests carry the margins
                for req, ref in zip(gd.collisionRequests, got[1].collisionRequests):
                    req.security_margin = ref.security_margin
            got[2] = pool
        return got

    def _hull_model(self) -> pin.GeometryModel:
        """The checked GeometryModel with every robot mesh replaced by its convex hull (same pairs): a hull
        contains its mesh, so a hull farther than a margin proves the mesh is; GJK on hulls makes margin
        queries ~10 µs at any margin (BVH meshes with a 0.2 m margin take ~250 µs). The hull's points are
        mesh vertices, so the motion bound of the mesh covers it."""
        hulls = self.__dict__.get("_hulls")
        if hulls is None:
            import coal

            cache = _robot_cache(self.robot)
            if "hulls" not in cache:  # per robot (qhull takes ~5 ms for the Panda)
                convex = {}
                for k, go in enumerate(self.robot.collision_model.geometryObjects):
                    if isinstance(go.geometry, coal.BVHModelBase):
                        g = go.geometry.clone()
                        g.buildConvexHull(True, "Qt")  # qhull: the true hull (buildConvexRepresentation
                        convex[k] = g.convex  # keeps a non-convex mesh as it is: unsound for GJK)
                cache["hulls"] = convex
            hulls = self._gmodel.copy()
            for k, g in cache["hulls"].items():  # robot geometries come first in the checked model
                hulls.geometryObjects[k].geometry = g
            self._hulls = hulls
        return hulls

    def _margin_collides_many(self, Q: np.ndarray, margin: float, exact: bool = False) -> np.ndarray:
        pooled = self.broadphase and self.threads >= 2 and Q.shape[0] >= _PARALLEL_MIN_BATCH
        serial, gdata, pool = self._margin_data(margin, pooled, exact)
        if pooled:
            res = pin.computeCollisionsInParallel(self.threads, pool, np.asfortranarray(Q.T), True, False)
            return np.asarray(res).astype(bool).reshape(-1)
        out = np.empty(Q.shape[0], dtype=bool)
        model, data = self._model, self._data
        if self.broadphase:
            for k in range(Q.shape[0]):
                out[k] = pin.computeCollisions(model, data, serial, np.ascontiguousarray(Q[k]), True)
        else:
            for k in range(Q.shape[0]):
                out[k] = pin.computeCollisions(
                    model, data, self._gmodel if exact else self._hull_model(), gdata, np.ascontiguousarray(Q[k]), True
                )
        return out

    def _collides(self, q: np.ndarray) -> bool:
        if self._manager is not None:
            return bool(pin.computeCollisions(self._model, self._data, self._manager, q, True))
        return bool(pin.computeCollisions(self._model, self._data, self._gmodel, self._gdata, q, True))

    def _colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        pin.computeCollisions(self._model, self._data, self._gmodel, self._gdata, q, False)
        names = [g.name for g in self._gmodel.geometryObjects]
        out = []
        for k, cp in enumerate(self._gmodel.collisionPairs):
            if self._gdata.collisionResults[k].isCollision():
                out.append((names[cp.first], names[cp.second]))
        return out


BACKENDS["coal"] = CoalChecker
_OPTIONS["coal"] = {"broadphase", "threads"}
