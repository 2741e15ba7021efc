"""The ``"fcl"`` collision backend: python-fcl, the design's reference checker (docs/DESIGN.md), beside coal.

The robot's geometry is the coal geometry of its collision model converted shape for shape
(:func:`_fcl_from_coal`); robot-vs-scene pairs go through an FCL DynamicAABBTree broad-phase, self pairs
through a Python loop over ``self_collision_pairs``. Sampled checks only: it has no margin queries, so no
continuous certificate (``path_clearance`` raises InputError). Registered in ``collision.BACKENDS``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pathgraph.errors import RobotError
from pathgraph.geometry.collision import _OBSTACLE_PREFIX, _OPTIONS, BACKENDS, CollisionChecker, _signed
from pathgraph.geometry.scene import Obstacle

__all__ = ["FclChecker"]


def _fcl_from_coal(geom, name: str):
    """An fcl geometry equal to a coal geometry of the robot's collision model."""
    import coal
    import fcl

    if isinstance(geom, coal.BVHModelBase):
        verts = np.asarray(geom.vertices(), dtype=float)
        tris = np.array([[geom.tri_indices(k)[c] for c in range(3)] for k in range(geom.num_tris)], dtype=np.int64)
        if verts.size == 0 or tris.size == 0:
            raise RobotError(f"collision mesh of {name!r} is empty")
        m = fcl.BVHModel()
        m.beginModel(len(tris), len(verts))
        m.addSubModel(verts, tris)
        m.endModel()
        return m
    if isinstance(geom, coal.Box):
        return fcl.Box(*(2.0 * np.asarray(geom.halfSide, dtype=float)))
    if isinstance(geom, coal.Sphere):
        return fcl.Sphere(float(geom.radius))
    if isinstance(geom, coal.Cylinder):
        return fcl.Cylinder(float(geom.radius), 2.0 * float(geom.halfLength))
    if isinstance(geom, coal.Capsule):
        return fcl.Capsule(float(geom.radius), 2.0 * float(geom.halfLength))
    raise RobotError(
        f"collision geometry {name!r} of type {type(geom).__name__} is not supported by the "
        f"FCL checker (meshes, boxes, spheres, cylinders and capsules are)"
    )


def _fcl_shape(o: Obstacle):
    import fcl

    if o.kind == "box":
        return fcl.Box(*o.dims)
    if o.kind == "cylinder":
        height, radius = o.dims
        return fcl.Cylinder(radius, height)  # fcl takes (radius, full length) too
    return fcl.Sphere(o.dims[0])


class FclChecker(CollisionChecker):
    """Collision checker on python-fcl (the reference backend; same verdicts as coal, slower).

    Robot meshes become ``fcl.BVHModel`` (OBBRSS) with the vertices and triangles of the robot's
    collision meshes; robot poses come from pinocchio's forward kinematics. Not thread-safe.
    """

    backend = "fcl"

    def _build(self) -> None:
        import fcl

        self._fcl = fcl
        robot = self.robot
        gm = robot.collision_model
        self._model = robot.model
        self._data = robot.model.createData()
        self._gmodel = gm
        self._gdata = pin.GeometryData(gm)
        self._geoms = [_fcl_from_coal(g.geometry, g.name) for g in gm.geometryObjects]
        self._objs = [fcl.CollisionObject(g, fcl.Transform()) for g in self._geoms]
        R, P = self.scene.poses()
        shapes: dict = {}  # equal primitives share one fcl shape
        self._obs_geoms = [shapes.setdefault((o.kind, o.dims), _fcl_shape(o)) for o in self.scene]
        self._obs_objs = [fcl.CollisionObject(g, fcl.Transform(R[k], P[k])) for k, g in enumerate(self._obs_geoms)]
        self._robot_manager = self._obs_manager = None
        if self._obs_objs:
            self._robot_manager = fcl.DynamicAABBTreeCollisionManager()
            self._robot_manager.registerObjects(self._objs)
            self._robot_manager.setup()
            self._obs_manager = fcl.DynamicAABBTreeCollisionManager()
            self._obs_manager.registerObjects(self._obs_objs)
            self._obs_manager.setup()
        self._request = fcl.CollisionRequest()
        self._pair_objs = [(self._objs[i], self._objs[j]) for i, j in self.self_pairs]

    def _place(self, q: np.ndarray) -> None:
        pin.updateGeometryPlacements(self._model, self._data, self._gmodel, self._gdata, q)
        Transform = self._fcl.Transform
        for obj, M in zip(self._objs, self._gdata.oMg):
            obj.setTransform(Transform(M.rotation, M.translation))

    def _collides(self, q: np.ndarray) -> bool:
        fcl = self._fcl
        self._place(q)
        request = self._request
        if self._robot_manager is not None:
            self._robot_manager.update()
            cdata = fcl.CollisionData(request=request)
            self._robot_manager.collide(self._obs_manager, cdata, _fcl_stop_at_first)
            if cdata.result.is_collision:
                return True
        collide = fcl.collide
        result = fcl.CollisionResult()
        for a, b in self._pair_objs:
            if collide(a, b, request, result):
                return True
        return False

    def _pair_distances(self, q: np.ndarray) -> np.ndarray:
        fcl = self._fcl
        self._place(q)
        objs = self._pair_objs + [(a, ob) for ob in self._obs_objs for a in self._objs]
        request = fcl.DistanceRequest(enable_signed_distance=True)
        d = np.array([fcl.distance(a, b, request, fcl.DistanceResult()) for a, b in objs])
        return _signed(d, lambda k: fcl.collide(*objs[k], self._request, fcl.CollisionResult()))

    def _colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        fcl = self._fcl
        self._place(q)
        names = self._robot_names
        out = []
        for (i, j), (a, b) in zip(self.self_pairs, self._pair_objs):
            if fcl.collide(a, b, self._request, fcl.CollisionResult()):
                out.append((names[i], names[j]))
        for o, ob in zip(self.scene, self._obs_objs):
            for name, a in zip(names, self._objs):
                if fcl.collide(a, ob, self._request, fcl.CollisionResult()):
                    out.append((name, _OBSTACLE_PREFIX + o.name))
        return out


def _fcl_stop_at_first(o1, o2, cdata):
    """Broad-phase callback: narrow-phase test of one candidate pair, stop at the first collision."""
    if cdata.done:
        return True
    if _fcl_collide(o1, o2, cdata.request, cdata.result):
        cdata.done = True
    return cdata.done


def _fcl_collide(*args):
    global _fcl_collide
    import fcl

    _fcl_collide = fcl.collide  # bound on first use: python-fcl is imported lazily
    return fcl.collide(*args)


# --------------------------------------------------------------------------- factory


BACKENDS["fcl"] = FclChecker
_OPTIONS["fcl"] = set()
