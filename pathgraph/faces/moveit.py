"""MoveIt in: ``Library.plan_request`` and the targets of ``pathgraph plan`` — ``--request`` (a MoveIt motion
plan request, read by :class:`pathgraph.geometry.request.MotionRequest`), ``--goal-pose`` and named states.

A request gives the start, the goal, the budget (``allowed_planning_time``, unless a timeout is given) and
scaling factors (below 1: the velocity and acceleration limits scaled for this query: the plan is timed and
certified against them). ``start=`` / ``--start`` replace the request's start; a goal comes from one place
only: ``--goal``, ``--goal-pose`` or the request's ``goal_constraints``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, replace

from pathgraph.errors import InputError
from pathgraph.geometry.request import MotionRequest, ignored_scene_fields
from pathgraph.plans.plan import Plan

__all__ = ["plan_request", "PlanTargets", "target_arg", "pose_arg"]

_NAME = re.compile(r"^[A-Za-z_][\w.\-]*$")


def plan_request(lib, request, scene=None, *, start=None, goal=None, learn: bool = False, **options) -> Plan:
    """A certified plan on ``lib`` (a :class:`pathgraph.Library`) for ``request`` (a MotionRequest or its file)
    in ``scene``. ``start`` / ``goal`` (configurations, poses or named states) replace the request's; the
    budget is the request's ``allowed_planning_time`` unless ``timeout=`` (or ``options=``) is given; scaling
    factors below 1 plan on the robot with its velocity / acceleration limits scaled. ``plan.info["request"]``
    says what was used: the file, the budget, the scaling, what the request (and a MoveIt scene file) give that
    pathgraph does not use (``ignored``) and ``warnings`` (joints the robot holds at other values)."""
    from pathgraph.faces.facade import Library

    req = MotionRequest.of(request)
    robot = lib.robot
    req.check(robot)
    ends = [end for end, given in (("start", start), ("goal", goal)) if given is None]
    start = req.start_for(robot) if start is None else start
    goal = req.goal_for(robot) if goal is None else goal
    if "timeout" not in options and options.get("options") is None and req.budget is not None:
        options["timeout"] = req.budget
    learn = bool(learn) or bool(getattr(options.get("options"), "learn", False))
    scaled = req.scaled(robot)
    if scaled is robot:
        plan = lib.plan(start, goal, scene, learn=learn, **options)
    else:
        if lib.planner.backend == "spheres":
            scaled.use_spheres(robot.spheres)  # the same geometry: its sphere model too
        if options.get("options") is not None:
            options["options"] = replace(options["options"], learn=False)
        plan = Library(lib.data, scaled, **lib._planner_options).plan(start, goal, scene, **options)
        if learn:  # into this library, whose robot has the limits its sets were made for
            lib.learn(plan, scene, **options)
    plan.info["request"] = {
        "file": req.source,
        "budget": options.get("timeout", getattr(options.get("options"), "timeout", None)),
        "velocity_scaling": req.velocity_scaling,
        "acceleration_scaling": req.acceleration_scaling,
        "ignored": [*req.ignored, *ignored_scene_fields(scene)],
        "warnings": req.warnings(robot, ends),
    }
    return plan


def target_arg(text: str, flag: str):
    """A ``--start`` / ``--goal`` value: comma-separated joint positions (rad; in brackets as Python and JSON
    print them), or the name of a state of the robot's SRDF (``ready``)."""
    body = text.strip()
    if _NAME.match(body):
        return body
    if body.startswith("[") and body.endswith("]"):
        body = body[1:-1]
    try:
        return [float(v) for v in body.split(",")]
    except ValueError:
        raise InputError(f"{flag} must be comma-separated joint positions or a named state, got {text!r}") from None


def pose_arg(text: str, frame: str | None):
    """A ``--goal-pose x,y,z,qx,qy,qz,qw`` value (m; the quaternion [x, y, z, w]) placing ``frame``."""
    from pathgraph.geometry.ik import Pose

    body = text.strip()
    if body.startswith("[") and body.endswith("]"):
        body = body[1:-1]
    try:
        values = [float(v) for v in body.split(",")]
    except ValueError:
        values = []
    if len(values) != 7:
        raise InputError(f"--goal-pose must be x,y,z,qx,qy,qz,qw (seven numbers: metres, a quaternion), got {text!r}")
    return Pose(frame, values[:3], values[3:])


@dataclass(frozen=True)
class PlanTargets:
    """What ``pathgraph plan`` plans between: ``start`` and ``goal`` (joint lists, named states, a pose or
    None: the request's), and the ``request`` (a MotionRequest) or None."""

    start: object
    goal: object
    request: MotionRequest | None = None

    @classmethod
    def of(cls, args) -> "PlanTargets":
        """The targets of the flags ``--start``, ``--goal``, ``--goal-pose``, ``--frame`` and ``--request``,
        checked against each other (before the library is loaded)."""
        goals = [flag for flag, value in (("--goal", args.goal), ("--goal-pose", args.goal_pose)) if value is not None]
        if len(goals) > 1:
            raise InputError("--goal and --goal-pose exclude each other: give one")
        if args.frame is not None and args.goal_pose is None:
            raise InputError("--frame goes with --goal-pose (the frame of the robot the pose places)")
        start = None if args.start is None else target_arg(args.start, "--start")
        goal = (
            pose_arg(args.goal_pose, args.frame)
            if args.goal_pose is not None
            else None
            if args.goal is None
            else target_arg(args.goal, "--goal")
        )
        if args.request is None:
            if start is None or goal is None:
                raise InputError("pathgraph plan needs --start and --goal (or --goal-pose), or --request FILE")
            return cls(start, goal)
        request = MotionRequest.from_moveit(args.request)
        if request.goal is not None and goals:
            raise InputError(
                f"{goals[0]} and the request's goal_constraints exclude each other: give one (the request's goal "
                "is used without it)"
            )
        for end, flag, given in (("start", "--start", start), ("goal", "--goal or --goal-pose", goal)):
            if getattr(request, end) is None and given is None:
                raise InputError(f"{request.missing[end]}: give {flag}")
        return cls(start, goal, request)

    def check_counts(self, params: dict) -> None:
        """An InputError where a joint list has not the library's joint count (from its stored parameters)."""
        for flag, value in (("--start", self.start), ("--goal", self.goal)):
            if isinstance(value, list) and len(value) != params["dof"]:
                names = params.get("joint_names")
                which = f" ({', '.join(names)})" if names else ""
                raise InputError(f"{flag} needs {params['dof']} joint positions{which}, got {len(value)}")

    def plan(self, lib, scene, *, scene_file=None, learn: bool = False, **fields) -> Plan:
        """The plan on ``lib``: ``plan_request`` with a request, else ``Library.plan``."""
        if self.request is None:
            return lib.plan(self.start, self.goal, scene, learn=learn, **fields)
        return lib.plan_request(
            self.request,
            scene_file if scene_file is not None else scene,
            start=self.start,
            goal=self.goal,
            learn=learn,
            **fields,
        )

    @staticmethod
    def notes(plan: Plan) -> list[str]:
        """The lines ``pathgraph plan --request`` writes on stderr: what was not used, and warnings."""
        info = plan.info.get("request") if isinstance(plan.info, dict) else None
        if not info:
            return []
        lines = [f"warning: {w}" for w in info["warnings"]]
        if info["ignored"]:
            lines.insert(0, f"{os.path.basename(info['file'])}: not used: {', '.join(info['ignored'])}")
        return lines
