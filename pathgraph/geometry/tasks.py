"""Example tasks of a workcell: the queries that show a library builder where the work is.

A task is a start and a goal, each a joint configuration or an end-effector pose. Files:

* a MoveIt motion plan request (MotionBenchMaker's ``requestNNNN.yaml``): one task; its start is
  ``start_state.joint_state``, its goal ``goal_constraints`` — joints or a pose (read by
  :class:`pathgraph.geometry.request.MotionRequest`, as ``pathgraph plan --request`` reads it): joints the
  robot does not have (a gripper's) are ignored, joints it has but the request lacks are an error;
* pathgraph's own JSON or YAML: a list ``[{"start": ..., "goal": ...}, ...]`` (or ``{"tasks": [...]}``),
  where each end is a list of joint positions in the robot's joint order, a mapping ``{joint name:
  position}`` (extra joints ignored, missing ones an error) or a pose ``{"position": [x, y, z],
  "quaternion": [x, y, z, w], "frame": optional}`` solved by IK at build time.

Every problem with a file raises :class:`~pathgraph.errors.InputError` naming the file and the entry.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

from pathgraph._validate import finite_array, finite_number
from pathgraph.errors import InfeasibleError, InputError
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.scene import parse_yaml, read_text_file

__all__ = ["Task", "load_tasks", "resolve_tasks", "tasks_digest"]

End = Union[np.ndarray, "Pose"]  # noqa: F821 - pathgraph.geometry.ik.Pose, imported lazily


@dataclass(frozen=True, eq=False)
class Task:
    """An example query: ``start`` and ``goal``, each a joint vector (read-only) or a
    :class:`~pathgraph.geometry.ik.Pose`."""

    start: object
    goal: object
    source: str = ""

    def __post_init__(self):
        from pathgraph.geometry.ik import Pose

        for name in ("start", "goal"):
            end = getattr(self, name)
            where = f"task {self.source or ''}".strip() + f" {name}"
            if isinstance(end, dict):
                end = Pose.from_dict(end)
            elif not isinstance(end, Pose):
                end = finite_array(end, where, ndim=1).copy()
                end.flags.writeable = False
            object.__setattr__(self, name, end)

    def to_dict(self) -> dict:
        return {"start": _end_dict(self.start), "goal": _end_dict(self.goal)}


def _end_dict(end):
    return end.to_dict() if hasattr(end, "to_dict") else [float(v) for v in end]


def tasks_digest(tasks: Sequence[Task]) -> str:
    """SHA-256 of the tasks' content (order matters: it is the order of the files given)."""
    blob = json.dumps([t.to_dict() for t in tasks], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _end(value, robot: Robot, where: str):
    from pathgraph.geometry.ik import Pose

    if isinstance(value, dict) and ("position" in value or "quaternion" in value or "frame" in value):
        try:
            return Pose.from_dict(value)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    if isinstance(value, dict):
        missing = [n for n in robot.joint_names if n not in value]
        if missing:
            raise InputError(f"{where} lacks joint(s) {missing} (it has {sorted(map(str, value))})")
        q = np.array([finite_number(value[n], f"{where}.{n}") for n in robot.joint_names])
    else:
        q = finite_array(value, where, ndim=1)
        if q.size != robot.dof:
            raise InputError(
                f"{where} has {q.size} joint positions; the robot {robot.name!r} has {robot.dof} "
                f"({', '.join(robot.joint_names)})"
            )
    q = q.copy()
    q.flags.writeable = False
    return q


def load_tasks(path: str | os.PathLike, robot: Robot) -> list[Task]:
    """The tasks of one file (a MoveIt request, or pathgraph's own list; see the module doc)."""
    from pathgraph.geometry.request import MotionRequest

    text = read_text_file(path, "tasks")
    if not text.strip():
        raise InputError(f"tasks file {path} is empty")
    src = f"tasks file {path}"
    if str(path).lower().endswith(".json"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{src} is not valid JSON: {exc.msg} at line {exc.lineno}") from None
    else:
        data = parse_yaml(text, src)
    if isinstance(data, dict) and "start_state" in data:
        request = MotionRequest.from_moveit(path)  # the rules of ``pathgraph plan --request``
        return [Task(request.start_for(robot), request.goal_for(robot), str(path))]
    items = data.get("tasks") if isinstance(data, dict) else data
    if not isinstance(items, list) or not items:
        raise InputError(
            f"{src}: expected a MoveIt motion plan request or a non-empty list of "
            f"{{start, goal}} (or {{'tasks': [...]}}), got {type(data).__name__}"
        )
    out = []
    for k, item in enumerate(items):
        if not isinstance(item, dict) or "start" not in item or "goal" not in item:
            raise InputError(f"{src}: task {k} must be a mapping with 'start' and 'goal', got {item!r}"[:300])
        out.append(
            Task(
                _end(item["start"], robot, f"{src}: task {k}.start"),
                _end(item["goal"], robot, f"{src}: task {k}.goal"),
                f"{path}#{k}",
            )
        )
    return out


def resolve_tasks(robot: Robot, tasks: Sequence[Task], checkers: Sequence) -> np.ndarray:
    """The tasks' ends as joint configurations (n, 2, dof): poses by IK (seeded by the task's other end
    when that is a configuration; the solution free in the first scene where IK finds one). An
    InputError names a task whose start or goal has the wrong number of joints, lies outside the joint
    limits or collides in every scene (``checkers``: one per scene)."""
    from pathgraph.geometry.ik import solve_ik

    out = np.empty((len(tasks), 2, robot.dof))
    for k, t in enumerate(tasks):
        for side, end in enumerate((t.start, t.goal)):
            name = ("start", "goal")[side]
            if hasattr(end, "quaternion"):
                other = (t.goal, t.start)[side]
                seeds = [np.asarray(other)] if not hasattr(other, "quaternion") else None
                q = None
                for c in checkers:
                    try:
                        q = solve_ik(robot, end, seeds=seeds, checker=c)
                        break
                    except InfeasibleError:
                        continue
                if q is None:
                    raise InputError(
                        f"task {t.source or k}: no IK solution of the {name} pose is free of collision in any scene"
                    )
            else:
                q = np.asarray(end, dtype=float)
                if q.shape != (robot.dof,):
                    raise InputError(
                        f"task {t.source or k}: the {name} has {q.size} joint positions; the robot "
                        f"{robot.name!r} has {robot.dof}"
                    )
                if not checkers[0].within_limits(q):
                    raise InputError(f"task {t.source or k}: the {name} lies outside the joint limits")
                if not any(c.is_valid(q) for c in checkers):
                    where = "the scene" if len(checkers) == 1 else f"every one of the {len(checkers)} scenes"
                    pairs = checkers[0].colliding_pairs(q)
                    raise InputError(
                        f"task {t.source or k}: the {name} configuration collides in {where} "
                        f"({', '.join(f'{a}-{b}' for a, b in pairs[:2]) or 'self-collision'})"
                    )
            out[k, side] = q
    return out
