"""``pathgraph.Library``: a library file opened for planning — the user's face of the whole pipeline.

The core keeps the library's data (:class:`pathgraph.library.LibraryData`); this adds the robot it was
built for and a planning workspace (planners.planner.Planner), so that ``Library.open(path).plan(start,
goal)`` answers a query. It is the one module of the package that reaches into ``planners``; the core
never imports it (DESIGN: core <- planners <- builders <- faces).
"""
from __future__ import annotations

import os

from planners.planner import Planner

from .library import LibraryData
from .plan import Plan
from .robot import Robot
from .storage import StorageError


def library_robot(params: dict) -> Robot:
    """The robot a library was built for, rebuilt from its stored name (example-robot-data name or URDF
    path, with SRDF) and limits; a StorageError if it cannot be, or is not the same robot."""
    name = params["robot"]
    try:
        if name.endswith(".urdf"):
            robot = Robot.from_urdf(name, srdf=params.get("srdf"), package_dirs=[os.path.dirname(name)])
        else:
            robot = Robot.from_example(name)
        robot = robot.with_limits(torque_limit=params["torque_limit"], velocity_limit=params["velocity_limit"])
    except Exception as exc:
        raise StorageError(f"cannot rebuild the library's robot {name!r} ({exc}); pass robot= to Library.open") from None
    if robot.identity() != params["robot_identity"]:
        raise StorageError(f"the library's robot {name!r} rebuilt here is not the one it was built for "
                           f"(identity {robot.identity()} != {params['robot_identity']}); pass robot= to Library.open")
    return robot


class Library(LibraryData):
    """A primitive library opened for planning: ``plan``, ``retarget``, ``prepare``."""

    robot: Robot
    planner: Planner

    @classmethod
    def open(cls, path, robot: Robot | None = None, **planner_options) -> "Library":
        """Open a complete library file; ``robot`` defaults to the one it was built for."""
        lib = super().open(path, robot)
        if not lib.primitives:
            raise StorageError(f"{path} holds no primitives: nothing to plan with")
        lib.robot = library_robot(lib.params) if robot is None else robot
        lib.planner = Planner(lib, lib.robot, **planner_options)
        return lib

    def plan(self, start, goal, scene=None, **options) -> Plan:
        """A certified plan from ``start`` to ``goal`` (joint configurations, or end-effector poses
        ``{"frame", "position", "quaternion"}``) in ``scene`` (a Scene, a dict, or a file path)."""
        return self.planner.plan(start, goal, scene, **options)

    def retarget(self, plan: Plan, t: float, goal, scene=None, **options) -> Plan:
        """Continue the executing ``plan`` from its state at time ``t`` to a new ``goal``."""
        return self.planner.retarget(plan, t, goal, scene, **options)

    def prepare(self, scene) -> int:
        """Validate all primitives against a scene known in advance; returns how many it blocks."""
        return self.planner.prepare(scene)
