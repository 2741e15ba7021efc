"""The ``"coal"`` collision backend (the default of ``make_checker``, and the verifier's). Registered in
``collision.BACKENDS``.

The robot's geometry and its self pairs live in a copy of its pinocchio GeometryModel; where the obstacles
live depends on how many there are (``PINOCCHIO_OBSTACLES``), one backend with two layouts of the same
pairs (``checker.pairs``, verdicts, colliding pairs, clearances and margin queries equal: tested):

* ``layout="model"`` (at most ``PINOCCHIO_OBSTACLES`` obstacles): every obstacle a GeometryObject of that
  model on the universe joint, paired with every robot geometry; one ``pin.computeCollisions`` on a
  pinocchio broad-phase manager (DynamicAABBTree) per configuration, batches in
  ``pin.computeCollisionsInParallel``. Fastest per check, but pinocchio's ``addGeometryObject`` and
  GeometryData grow superlinearly (4,000 obstacles took 52 s to build).
* ``layout="manager"`` (more): the obstacles are coal objects in a coal broad-phase manager of their own,
  built in time linear in their number; the robot's pinocchio manager (its coal tree, placed by the self
  check) is collided against it with coal's default callback — each candidate pair of a robot geometry
  and an obstacle decided by ``coal.collide`` on the same shapes, transforms and request as pinocchio's
  pair of the two (the request of a fresh ``pin.GeometryData``; the shapes in the order robot, obstacle).

Margin queries (continuous certificates) run on the convex hulls of the robot meshes with the same
per-pair margins in both layouts (the manager layout: moving robot geometry against an obstacle manager
whose boxes are grown by the margin, geometry that never moves once at margin 0).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pathgraph import _threads
from pathgraph._validate import optional_positive_int
from pathgraph.errors import InputError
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

__all__ = ["CoalChecker", "PINOCCHIO_OBSTACLES", "LAYOUTS"]

# Scenes of at most this many obstacles get the "model" layout, larger ones the "manager" layout. The
# model layout's pinocchio manager refits every geometry's box on each check, the static obstacles' too, so
# its per-check cost grows with the obstacles; the manager layout pays ~10 us of Python per configuration
# instead, outside the parallel pool. Measured (MotionBenchMaker Panda, 1,000 random configurations,
# boxes / spheres / cylinders of 4 - 12 cm about the arm, pinocchio 4.1 / coal 3.0.3, 2 shared cores;
# model vs manager, us per configuration): 8 obstacles: pooled checks 21 vs 24, pooled margin queries
# 10 vs 22; 16: 19-35 vs 27-44, 7-18 vs 15-26; 32: 27-40 vs 26-31, 13-17 vs 14-17; 64: 48 vs 37, 28 vs
# 19; 256: 146 vs 67, 104 vs 33 (serial checks cross over at 16 - 32 too). The model layout's build is
# 2.5 - 12 ms up to 32 obstacles (then superlinear: 1,000 take 0.2 s, 4,000 52 s).
PINOCCHIO_OBSTACLES = 32
LAYOUTS = ("model", "manager")
# The model layout's margin queries (the continuous certificate's) go to the parallel pool from this many
# configurations: measured on a MotionBenchMaker shelf (the verifier's hulls, 2 threads), pool / serial ms
# at 8 configurations 0.07 / 0.07, at 16 0.09-0.11 / 0.13-0.14, at 32 0.15 / 0.27-0.28 (serial pays ~3 us of
# Python per configuration; the pool's fixed cost is ~50 us).
_MARGIN_POOL_MIN = 16
_SLACK = 1e-5  # m: an AABB gap this much above the nearest distance found cannot hold a nearer pair (GJK tol)


def _coal_shape(o: Obstacle):
    import coal

    if o.kind == "box":
        return coal.Box(*o.dims)
    if o.kind == "cylinder":
        height, radius = o.dims
        return coal.Cylinder(radius, height)  # coal takes (radius, full length)
    return coal.Sphere(o.dims[0])


def collision_request(margin: float = 0.0):
    """The request pinocchio gives a pair (``pin.GeometryData``'s: one contact, cached GJK guess) with
    ``margin`` as its security margin, as ``pin.computeCollision`` sends it (distance upper bound margin +
    1e-6)."""
    import coal

    req = coal.CollisionRequest(coal.CollisionRequestFlag.NO_REQUEST, 1)
    req.enable_cached_gjk_guess = True
    req.security_margin = float(margin)
    req.distance_upper_bound = float(margin) + 1e-6
    return req


def _distance_request():
    """pinocchio's distance request of a pair (``pin.GeometryData``'s), fresh."""
    import coal

    req = coal.DistanceRequest(True)
    req.enable_cached_gjk_guess = True
    return req


def layout_of(scene: Scene | None, layout: str | None = None) -> str:
    """The layout a coal checker of ``scene`` gets: ``layout`` if given ("model" or "manager"), else
    "model" for at most ``PINOCCHIO_OBSTACLES`` obstacles and "manager" above."""
    if layout is None:
        n = len(scene) if isinstance(scene, Scene) else 0  # not a Scene: CollisionChecker raises
        return "model" if n <= PINOCCHIO_OBSTACLES else "manager"
    if layout not in LAYOUTS:
        raise InputError(f"layout must be one of {LAYOUTS} or None (by the obstacle count), got {layout!r}")
    return layout


class CoalChecker(CollisionChecker):
    """Collision checker on pinocchio + coal (the default backend).

    ``CoalChecker(robot, scene)`` is a checker of the layout :func:`layout_of` picks (``layout=`` forces
    one; module doc): obstacles in the robot's pinocchio GeometryModel up to ``PINOCCHIO_OBSTACLES``, in
    a coal broad-phase manager of their own above (build time linear in them). ``broadphase=True``
    (default) finds candidate pairs with DynamicAABBTree managers; ``False`` without a tree (the pair
    list, or naive managers: slower, same verdicts). Batches of at least 64 configurations
    (:meth:`valid_many`, path checks, margin queries) go to ``pin.computeCollisionsInParallel`` on a
    broad-phase manager pool of ``threads`` OpenMP workers (default None: pathgraph's thread count; 1 =
    strictly serial) — in the manager layout the self pairs only, then the rows free of them against the
    obstacles, one by one. The checker itself is not thread-safe.
    """

    backend = "coal"
    layout: str | None = None  # "model" or "manager": the class CoalChecker(...) returns

    def __new__(cls, robot: Robot, scene: Scene | None = None, **options):
        if cls is CoalChecker:  # the layout's class; copies and subclasses keep theirs
            cls = _LAYOUT_CLASSES[layout_of(scene, options.get("layout"))]
        return super().__new__(cls)

    def __init__(
        self,
        robot: Robot,
        scene: Scene | None = None,
        *,
        broadphase: bool = True,
        threads: int | None = None,
        layout: str | None = None,
    ):
        if layout is not None and layout_of(scene, layout) != self.layout:
            raise InputError(f"a {type(self).__name__} has layout {self.layout!r}, not {layout!r}")
        self._layout_option = layout
        self.broadphase = bool(broadphase)
        self._threads_option = threads = optional_positive_int(threads, "threads")
        self.threads = _threads.threads() if threads is None else threads  # None: follow set_threads
        super().__init__(robot, scene)

    def _options(self) -> dict:
        return {"broadphase": self.broadphase, "threads": self._threads_option, "layout": self._layout_option}

    # ------------------------------------------------------------- shared by both layouts
    def _robot_model(self) -> pin.GeometryModel:
        """A copy of the robot's GeometryModel with exactly the checked self pairs; sets the model and data."""
        gm = self.robot.collision_model.copy()
        gm.removeAllCollisionPairs()
        for i, j in self.self_pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        self._model = self.robot.model
        self._data = self._model.createData()
        return gm

    def _obstacle_shapes(self) -> list:
        """The obstacles' coal shapes, equal primitives sharing one (same dimensions, same geometry)."""
        shapes: dict = {}
        return [shapes.setdefault((o.kind, o.dims), _coal_shape(o)) for o in self.scene]

    def _new_pool(self, gmodel: pin.GeometryModel):
        """A pinocchio pool of ``threads`` DynamicAABBTree managers on ``gmodel`` (its pairs' margins 0: a margin
        query's are set by :meth:`_margin_pool`)."""
        return pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(self._model, gmodel, self.threads)

    def _pooled(self, n: int, least: int = _PARALLEL_MIN_BATCH) -> bool:
        return self.threads >= 2 and n >= least

    def _parallel(self, pool, Q: np.ndarray, stop: bool) -> np.ndarray:
        """Flags of the rows of Q on ``pool`` (``stop``: the batch ends at a collision, flags after it
        undefined: only for mode "any")."""
        res = pin.computeCollisionsInParallel(self.threads, pool, np.asfortranarray(Q.T), True, stop)
        return np.asarray(res).astype(bool).reshape(-1)

    def _model_distances(self, q: np.ndarray) -> np.ndarray:
        """Signed distances of every pair of ``self._gmodel`` at q, in its pair order (pinocchio's)."""
        gm, gd = self._gmodel, self._gdata
        pin.updateGeometryPlacements(self._model, self._data, gm, gd, q)
        d = np.array([pin.computeDistance(gm, gd, k).min_distance for k in range(len(gm.collisionPairs))])
        return _signed(d, lambda k: pin.computeCollision(gm, gd, k))

    def _model_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        """The pairs of ``self._gmodel`` in collision at q, named, in its pair order."""
        gm, gd, names = self._gmodel, self._gdata, self._names
        pin.computeCollisions(self._model, self._data, gm, gd, q, False)
        return [
            (names[cp.first], names[cp.second])
            for k, cp in enumerate(gm.collisionPairs)
            if gd.collisionResults[k].isCollision()
        ]

    def _margin_gdata(self, gmodel: pin.GeometryModel, margin: float) -> pin.GeometryData:
        """A GeometryData of ``gmodel`` (robot geometry first, then any obstacles) whose pair requests carry
        ``margin`` x the pair's weight (:meth:`_pair_weights`; ``gmodel`` is the checked model or its hulls:
        the same pairs)."""
        gdata = pin.GeometryData(gmodel)
        self._set_margin(list(gdata.collisionRequests), margin)
        return gdata

    def _set_margin(self, requests: list, margin: float) -> None:
        """The pair requests ``requests`` (a GeometryData's, listed once: the list's items are its requests,
        not copies) set to ``margin`` x their weights (:meth:`_pair_weights`)."""
        for req, w in zip(requests, self._pair_weights()):
            req.security_margin = margin * w

    def _pair_weights(self) -> list:
        """The margin weight of each pair of the checked model, in its pair order: a self pair's, or the
        robot geometry's against an obstacle (:meth:`_margin_gdata`)."""
        got = self.__dict__.get("_weights_of_pairs")
        if got is None:
            self._clearance_setup()
            n_robot = len(self._robot_names)
            self_weight = dict(zip(self.self_pairs, self._self_weight))
            got = []
            for cp in self._gmodel.collisionPairs:
                i, j = min(cp.first, cp.second), max(cp.first, cp.second)
                got.append(float(self._robot_weight[i] if j >= n_robot else self_weight[(i, j)]))
            self._weights_of_pairs = got
        return got

    def _margin_pool(self, margin: float, exact: bool):
        """The pool of margin queries on the checked model's hulls (or its meshes if ``exact``; in the manager
        layout the robot's geometry and self pairs): one per model (a new pool
        costs ~1.5 ms, several a scene's first certificate), its workers' pair requests set to ``margin`` x
        their weight when the margin changes (~25 µs a worker; pinocchio's broad phase inflates each object's
        box by its pairs' margins at every update, so a margin set in place holds)."""
        pools = self.__dict__.setdefault("_margin_pools", {})
        got = pools.get(exact)
        if got is None:
            pool = self._new_pool(self._gmodel if exact else self._hull_model())
            got = pools[exact] = [pool, None, [list(gd.collisionRequests) for gd in pool.getGeometryDatas()]]
        if got[1] != margin:
            for requests in got[2]:
                self._set_margin(requests, margin)
            got[1] = margin
        return got[0]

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

    continuous = True


class _ModelChecker(CoalChecker):
    """The "model" layout: the obstacles in the robot's pinocchio GeometryModel (small scenes)."""

    layout = "model"

    def _build(self) -> None:
        gm = self._robot_model()
        n_robot = len(self._robot_names)
        for o, shape in zip(self.scene, self._obstacle_shapes()):
            placement = pin.SE3(o.rotation, np.asarray(o.position, dtype=float))
            idx = gm.addGeometryObject(pin.GeometryObject(_OBSTACLE_PREFIX + o.name, 0, 0, placement, shape))
            for i in range(n_robot):
                gm.addCollisionPair(pin.CollisionPair(i, idx))
        self._gmodel = gm
        self._gdata = pin.GeometryData(gm)
        self._names = [g.name for g in gm.geometryObjects]
        self._manager = None
        self._batch_pool = None  # built on first use
        if self.broadphase:
            self._manager = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(self._model, gm, self._gdata)

    def _collides(self, q: np.ndarray) -> bool:
        if self._manager is not None:
            return bool(pin.computeCollisions(self._model, self._data, self._manager, q, True))
        return bool(pin.computeCollisions(self._model, self._data, self._gmodel, self._gdata, q, True))

    def _collides_many(self, Q: np.ndarray, mode: str = "all") -> np.ndarray:
        if self._manager is None or not self._pooled(Q.shape[0]):
            return super()._collides_many(Q, mode)
        if self._batch_pool is None:
            self._batch_pool = self._new_pool(self._gmodel)
        return self._parallel(self._batch_pool, Q, mode == "any")

    _pair_distances = CoalChecker._model_distances  # every pair: the model's pair order is checker.pairs'
    _colliding_pairs = CoalChecker._model_pairs

    def _margin_data(self, margin: float, exact: bool) -> tuple:
        """(serial manager or None, GeometryData, model) of a margin-``margin`` query on the hull model (or
        the meshes if ``exact``), one per margin (made at a scene's first query at that margin, ~0.3 ms)."""
        cache = self.__dict__.setdefault("_margin_cache", {})
        got = cache.get((margin, exact))
        if got is None:
            gmodel = self._gmodel if exact else self._hull_model()
            gdata = self._margin_gdata(gmodel, margin)
            serial = None
            if self.broadphase:
                serial = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(self._model, gmodel, gdata)
            got = cache[(margin, exact)] = (serial, gdata, gmodel)
        return got

    def _margin_collides_many(self, Q: np.ndarray, margin: float, exact: bool = False) -> np.ndarray:
        if self.broadphase and self._pooled(Q.shape[0], _MARGIN_POOL_MIN):
            return self._parallel(self._margin_pool(margin, exact), Q, False)
        serial, gdata, gmodel = self._margin_data(margin, exact)
        out = np.empty(Q.shape[0], dtype=bool)
        model, data = self._model, self._data
        for k in range(Q.shape[0]):
            q = np.ascontiguousarray(Q[k])
            if serial is not None:
                out[k] = pin.computeCollisions(model, data, serial, q, True)
            else:
                out[k] = pin.computeCollisions(model, data, gmodel, gdata, q, True)
        return out


class _ManagerChecker(CoalChecker):
    """The "manager" layout: the obstacles in a coal broad-phase manager of their own (large scenes)."""

    layout = "manager"

    def _managers(self):
        """(pinocchio manager class, coal manager class) for ``broadphase``."""
        import coal

        if self.broadphase:
            return pin.BroadPhaseManager_DynamicAABBTreeCollisionManager, coal.DynamicAABBTreeCollisionManager
        return pin.BroadPhaseManager_NaiveCollisionManager, coal.NaiveCollisionManager

    def _build(self) -> None:
        import coal

        gm = self._robot_model()
        self._gmodel = gm  # the robot's geometry and self pairs only
        self._gdata = pin.GeometryData(gm)
        self._names = self._robot_names
        # self pairs: pinocchio's naive manager (AABBs first; on a robot's ~20 objects faster than a tree)
        self._manager = pin.BroadPhaseManager_NaiveCollisionManager(self._model, gm, self._gdata)
        self._tree = self._managers()[0](self._model, gm, self._gdata)  # the robot's coal objects, placed
        self._robot_tree = self._tree.getManager()
        n = self._n_obs = len(self.scene)
        R, P = self.scene.poses()
        self._obs_shapes = self._obstacle_shapes()
        Transform = coal.Transform3s
        self._obs_tf = [Transform(R[k], P[k]) for k in range(n)]  # = the universe joint's placement x pose
        self._obs_objects = {0.0: self._obstacle_manager(0.0)}
        self._request = collision_request(0.0)
        self._obs_boxes = None  # (lo, hi) of every obstacle, made for distance and pair queries

    def _obstacle_manager(self, grow: float):
        """A coal manager of the obstacles whose bounding boxes are grown by ``grow`` (m)."""
        import coal

        Object = coal.CollisionObject
        objects = [Object(g, tf) for g, tf in zip(self._obs_shapes, self._obs_tf)]
        if grow > 0:
            for o in objects:
                o.getAABB().expand(grow)
        manager = self._managers()[1]()
        if objects:
            manager.registerObjects(objects)
        manager.setup()
        return manager, objects  # the manager holds pointers: the objects live beside it

    # ------------------------------------------------------------- single and batched checks
    def _hits(self, robot_tree, obstacles, request) -> bool:
        """True if a robot object of ``robot_tree`` (placed) collides with an obstacle under ``request``."""
        import coal

        cb = coal.CollisionCallBackDefault()
        cb.data.request = request  # a copy: every configuration starts from the same GJK guess
        robot_tree.collide(obstacles, cb)  # pairs come as (robot, obstacle), pinocchio's pair order
        return cb.data.result.isCollision()

    def _collides(self, q: np.ndarray) -> bool:
        if pin.computeCollisions(self._model, self._data, self._manager, q, True):
            return True
        if self._n_obs == 0:
            return False
        self._tree.update(False)  # placed by the self check
        return self._hits(self._robot_tree, self._obs_objects[0.0][0], self._request)

    def _batched(self, Q: np.ndarray, mode: str, pool, gmodel, gdata, tree, obstacles, request) -> np.ndarray:
        """Flags of the rows of Q: the self pairs of the whole batch on pinocchio's parallel pool, then, row
        by row in order (stopping at a collision unless ``mode`` is "all"), the rows free of them placed
        (``gmodel``/``gdata``: the geometry ``tree`` holds) and collided with ``obstacles``."""
        out = self._parallel(pool, Q, mode == "any")
        if (mode == "any" and out.any()) or self._n_obs == 0 or gmodel.ngeoms == 0:
            return out
        model, data, manager, hits = self._model, self._data, tree[0], self._hits
        stop = mode != "all"
        for k in range(Q.shape[0]):
            if out[k]:
                if stop:
                    break
                continue
            pin.updateGeometryPlacements(model, data, gmodel, gdata, np.ascontiguousarray(Q[k]))
            manager.update(False)
            out[k] = hits(tree[1], obstacles, request)
            if stop and out[k]:
                break
        return out

    def _collides_many(self, Q: np.ndarray, mode: str = "all") -> np.ndarray:
        if not self._pooled(Q.shape[0]):
            return super()._collides_many(Q, mode)
        if self.__dict__.get("_self_pool") is None:
            self._self_pool = self._new_pool(self._gmodel)
        return self._batched(
            Q, mode, self._self_pool, self._gmodel, self._gdata, (self._tree, self._robot_tree),
            self._obs_objects[0.0][0], self._request,
        )  # fmt: skip

    # ------------------------------------------------------------- pairs and distances
    def _robot_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding boxes (lo, hi) (G, 3) of the robot geometries as last placed (pinocchio's objects)."""
        self._tree.update(False)
        boxes = [o.getAABB() for o in self._tree.getCollisionObjects()]
        return np.array([b.min_ for b in boxes]), np.array([b.max_ for b in boxes])

    def _boxes(self) -> tuple[np.ndarray, np.ndarray]:
        if self._obs_boxes is None:
            from pathgraph.geometry.sphere_kernels import obstacle_arrays

            self._obs_boxes = obstacle_arrays(self.scene)[4:]
        return self._obs_boxes

    def _gaps(self) -> np.ndarray:
        """(G, m) distances between the robot's bounding boxes (as placed) and the obstacles': lower bounds
        of the pairs' distances."""
        rlo, rhi = self._robot_boxes()
        olo, ohi = self._boxes()
        sep = np.maximum(0.0, np.maximum(olo[None] - rhi[:, None], rlo[:, None] - ohi[None]))
        return np.sqrt((sep * sep).sum(axis=2))

    def _obstacle_pair(self, g: int, o: int):
        """(robot geometry, its transform, obstacle shape, its transform) of the pair (g, o), as placed."""
        M = self._gdata.oMg[g]
        import coal

        return (
            self._gmodel.geometryObjects[g].geometry,
            coal.Transform3s(M.rotation, M.translation),
            self._obs_shapes[o],
            self._obs_tf[o],
        )

    def _pair_collides(self, g: int, o: int) -> bool:
        import coal

        return bool(coal.collide(*self._obstacle_pair(g, o), collision_request(0.0), coal.CollisionResult()))

    def _pair_distance(self, g: int, o: int) -> float:
        """Signed distance of robot geometry g and obstacle o (placed), with _signed's rule near contact."""
        import coal

        d = np.array([coal.distance(*self._obstacle_pair(g, o), _distance_request(), coal.DistanceResult())])
        return float(_signed(d, lambda _k: self._pair_collides(g, o))[0])

    def _pair_distances(self, q: np.ndarray) -> np.ndarray:
        d = self._model_distances(q)  # the self pairs
        G = len(self._robot_names)
        rest = [self._pair_distance(g, o) for o in range(self._n_obs) for g in range(G)]
        return np.concatenate([d, np.array(rest, dtype=float)])

    def _nearest(self, q: np.ndarray) -> tuple[float, int]:
        """The pair of :meth:`_pair_distances`' argmin (the first of equals) and its distance, without
        measuring the obstacle pairs whose bounding boxes are farther apart than the nearest pair found."""
        d = self._model_distances(q)  # the self pairs
        best, index = (float(d.min()), int(np.argmin(d))) if d.size else (np.inf, -1)
        if self._n_obs == 0:
            return best, index
        gaps = self._gaps()  # robot geometries placed by _model_distances
        G, base = gaps.shape[0], d.size
        g, o = np.nonzero(gaps <= max(best, 0.0) + _SLACK)
        order = np.argsort(gaps[g, o], kind="stable")
        for g, o in zip(g[order], o[order]):
            if gaps[g, o] > max(best, 0.0) + _SLACK:
                break  # sorted: no pair left can be nearer
            dist, k = self._pair_distance(int(g), int(o)), base + int(o) * G + int(g)
            if dist < best or (dist == best and k < index):
                best, index = dist, k
        return best, index

    def _colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        out = self._model_pairs(q)  # the self pairs; places the robot geometry
        if self._n_obs:
            g, o = np.nonzero(self._gaps() <= 0.0)
            order = np.lexsort((g, o))  # in the order of checker.pairs: obstacle-major
            names, obstacles = self._robot_names, self.scene.obstacles
            for g, o in zip(g[order], o[order]):
                if self._pair_collides(int(g), int(o)):
                    out.append((names[g], _OBSTACLE_PREFIX + obstacles[o].name))
        return out

    # ------------------------------------------------------------- margin queries (continuous certificates)
    def _margin_data(self, margin: float, exact: bool = False) -> tuple:
        """(self-pair manager, moving-geometry model / data / manager, obstacle manager grown by ``margin``,
        request, fixed geometry in contact) of a margin-``margin`` query on the hull model (or the meshes
        if ``exact``): self pairs carry ``margin`` x their weight, moving geometry ``margin`` against
        every obstacle, geometry that never moves 0 (decided once: it never moves)."""
        cache = self.__dict__.setdefault("_margin_cache", {})
        got = cache.get((margin, exact))
        if got is not None:
            return got
        import coal

        gmodel = self._gmodel if exact else self._hull_model()
        gdata = self._margin_gdata(gmodel, margin)
        serial = pin.BroadPhaseManager_NaiveCollisionManager(self._model, gmodel, gdata)  # as _manager
        moving = self._moving_model(exact)
        if margin not in self._obs_objects:
            self._obs_objects[margin] = self._obstacle_manager(margin)
        fixed = self.__dict__.setdefault("_fixed_contact", {})
        if exact not in fixed:  # geometry that never moves, against the obstacles at margin 0
            gm0, gd0 = self._geometry_subset(gmodel, self._robot_weight == 0)
            pin.updateGeometryPlacements(self._model, self._model.createData(), gm0, gd0, pin.neutral(self._model))
            objects = [coal.CollisionObject(g.geometry, coal.Transform3s(M.rotation, M.translation))
                       for g, M in zip(gm0.geometryObjects, gd0.oMg)]  # fmt: skip
            tree = self._managers()[1]()
            if objects:
                tree.registerObjects(objects)
            tree.setup()
            fixed[exact] = (
                bool(objects)
                and self._n_obs > 0
                and self._hits(tree, self._obs_objects[0.0][0], collision_request(0.0))
            )
        got = cache[(margin, exact)] = (serial, gdata, moving, self._obs_objects[margin][0],
                                        collision_request(margin), fixed[exact])  # fmt: skip
        return got

    def _geometry_subset(self, gmodel: pin.GeometryModel, keep: np.ndarray):
        """A GeometryModel of the robot geometries ``keep`` (a mask) of ``gmodel``, no pairs, and its data."""
        sub = pin.GeometryModel()
        for k in np.flatnonzero(keep):
            sub.addGeometryObject(gmodel.geometryObjects[int(k)])
        return sub, pin.GeometryData(sub)

    def _moving_model(self, exact: bool) -> tuple:
        """(model, data, pinocchio manager) of the robot geometries that move (weight 1), on the hulls or
        the meshes: what a margin query collides with the grown obstacles."""
        cache = self.__dict__.setdefault("_moving_models", {})
        if exact not in cache:
            gm, gd = self._geometry_subset(self._gmodel if exact else self._hull_model(), self._robot_weight > 0)
            manager = self._managers()[0](self._model, gm, gd)
            cache[exact] = (gm, gd, manager, manager.getManager())
        return cache[exact]

    def _margin_collides_many(self, Q: np.ndarray, margin: float, exact: bool = False) -> np.ndarray:
        serial, gdata, (mgm, mgd, mmanager, mtree), obstacles, request, fixed = self._margin_data(margin, exact)
        if fixed or Q.shape[0] == 0:
            return np.full(Q.shape[0], bool(fixed))
        if self._pooled(Q.shape[0]):
            pool = self._margin_pool(margin, exact)
            return self._batched(Q, "all", pool, mgm, mgd, (mmanager, mtree), obstacles, request)
        out = np.empty(Q.shape[0], dtype=bool)
        model, data, hits = self._model, self._data, self._hits
        check = self._n_obs > 0 and mgm.ngeoms > 0
        for k in range(Q.shape[0]):
            if pin.computeCollisions(model, data, serial, np.ascontiguousarray(Q[k]), True):
                out[k] = True
                continue
            if check:
                pin.updateGeometryPlacements(model, data, mgm, mgd)  # kinematics from the self check
                mmanager.update(False)
                out[k] = hits(mtree, obstacles, request)
            else:
                out[k] = False
        return out


_LAYOUT_CLASSES = {"model": _ModelChecker, "manager": _ManagerChecker}
BACKENDS["coal"] = CoalChecker
_OPTIONS["coal"] = {"broadphase", "threads", "layout"}
