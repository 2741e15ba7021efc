"""MoveIt motion plan requests: :class:`MotionRequest`, read from a ``moveit_msgs/MotionPlanRequest`` YAML file
(MotionBenchMaker's ``requestNNNN.yaml``). The one reader of ``pathgraph plan --request``,
``Library.plan_request``, ``pathgraph build --tasks`` and :func:`pathgraph.geometry.problem.read_request`.

What a request gives, as :meth:`MotionRequest.from_moveit` reads it (no robot needed):

* **start**: ``start_state.joint_state`` (parallel lists ``name`` and ``position``), by name. The virtual
  joint of ``start_state.multi_dof_joint_state`` must be the identity (pathgraph plans in the robot's root
  frame: a scene's ``robot_state`` places the robot among its obstacles); several are refused, as scenes do.
* **goal**: ``goal_constraints``, one set: ``joint_constraints`` (``{joint_name, position}``; tolerances and
  weights accepted, the plan goes to the position), or a ``position_constraints`` and an
  ``orientation_constraints`` entry on one ``link_name`` — a pose goal, its region a point (at most
  :data:`POINT` = 1 mm across, MoveIt's own default tolerance; orientation tolerances accepted).
* **budget**: ``allowed_planning_time`` (s; 0: none given). **Scaling**: ``max_velocity_scaling_factor`` and
  ``max_acceleration_scaling_factor``: 0 means 1 (as in MoveIt), a value in (0, 1] scales the robot's velocity
  and acceleration limits.
* **ignored**, and listed in :attr:`MotionRequest.ignored`: ``planner_id``, ``pipeline_id``,
  ``num_planning_attempts``, ``workspace_parameters``, start velocities (plans start at rest).
* **refused** (an InputError, one line): path, trajectory or visibility constraints, reference trajectories, a
  Cartesian speed limit, attached objects, regions wider than a point, several goal sets, a goal mixing joint
  and pose constraints, scaling outside [0, 1], a budget over MAX_TIMEOUT, keys a MotionPlanRequest has not.

For one robot (:meth:`MotionRequest.start_for`, :meth:`MotionRequest.goal_for`): ``group_name`` must be one of
the robot's planning groups (pathgraph.geometry.srdf); joints the robot does not move (a gripper's) are
ignored, with a warning (:meth:`MotionRequest.warnings`) where the robot holds such a joint at another value
than the request's; joints of the robot the request lacks are an error; poses must be given in a root frame.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import numpy as np

from pathgraph._validate import finite_number
from pathgraph.bounds import MAX_TIMEOUT
from pathgraph.errors import InputError
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.scene import canonical_quaternion, parse_yaml, quaternion_matrix, read_text_file

__all__ = ["MotionRequest", "POINT", "held_joints", "ignored_scene_fields"]

#: The widest constraint region read as a point (m): MoveIt's default position tolerance of a pose goal.
POINT = 1e-3
_KEYS = {
    "workspace_parameters",
    "start_state",
    "goal_constraints",
    "path_constraints",
    "trajectory_constraints",
    "reference_trajectories",
    "pipeline_id",
    "planner_id",
    "group_name",
    "num_planning_attempts",
    "allowed_planning_time",
    "max_velocity_scaling_factor",
    "max_acceleration_scaling_factor",
    "cartesian_speed_limited_link",
    "cartesian_speed_end_effector_link",
    "max_cartesian_speed",
}
_SET_KEYS = {"name", "joint_constraints", "position_constraints", "orientation_constraints", "visibility_constraints"}
_SHAPES = {1: "box", 2: "sphere", 3: "cylinder", "box": "box", "sphere": "sphere", "cylinder": "cylinder"}


@dataclass(frozen=True, eq=False)
class MotionRequest:
    """A MoveIt motion plan request as read (see the module doc); ``start`` and ``goal`` by joint name.

    ``start``: ``{joint: position}`` or None (the request names no start); ``goal``: ``{joint: position}``, a
    :class:`~pathgraph.geometry.ik.Pose` (its ``frame`` the constrained link) or None; ``goal_frame``: the
    frame the pose is given in (None: the planning frame); ``group``: ``group_name`` or None; ``budget``:
    ``allowed_planning_time`` or None; ``velocity_scaling`` / ``acceleration_scaling`` in (0, 1];
    ``ignored``: what the request gives that pathgraph does not use, one entry per field."""

    source: str  # the file
    start: dict | None = None
    goal: object = None
    goal_frame: str | None = None
    group: str | None = None
    budget: float | None = None
    velocity_scaling: float = 1.0
    acceleration_scaling: float = 1.0
    ignored: tuple[str, ...] = ()
    missing: dict = field(default_factory=dict)  # {"start" | "goal": why the request has none}

    @classmethod
    def from_moveit(cls, path: str | os.PathLike) -> "MotionRequest":
        """The request of a MoveIt ``MotionPlanRequest`` YAML file (an InputError naming the file and entry)."""
        text = read_text_file(path, "request")
        if not text.strip():
            raise InputError(f"request file {path} is empty")
        return _parse(parse_yaml(text, f"request file {path}"), f"request file {path}")

    @classmethod
    def of(cls, value) -> "MotionRequest":
        """``value`` if it is a MotionRequest, else the request of the file it names."""
        if isinstance(value, MotionRequest):
            return value
        if isinstance(value, (str, os.PathLike)):
            return cls.from_moveit(value)
        raise InputError(f"request must be a MotionRequest or a MoveIt request file, got {type(value).__name__}")

    @property
    def _src(self) -> str:
        return f"request file {self.source}"

    # ------------------------------------------------------------- for one robot
    def check(self, robot: Robot) -> None:
        """An InputError unless ``group_name`` (if given) is a planning group of ``robot``'s SRDF."""
        from pathgraph.geometry.srdf import planning_groups

        if self.group is None:
            return
        groups = planning_groups(robot)
        if robot.srdf is not None and self.group not in groups:
            mine = f"group {' or '.join(repr(g) for g in groups)}" if groups else "no group"
            raise InputError(
                f"{self._src}: group_name {self.group!r} is not a planning group of robot {robot.name!r} "
                f"(its SRDF {os.path.basename(robot.srdf)} has {mine} of its joints {', '.join(robot.joint_names)}):"
                " is the request for another robot's model?"
            )

    def start_for(self, robot: Robot) -> np.ndarray:
        """The start as ``robot``'s configuration (its joint order)."""
        self.check(robot)
        if self.start is None:
            raise InputError(self.missing["start"])
        return _pick(self.start, robot.joint_names, f"{self._src}: start_state.joint_state")

    def goal_for(self, robot: Robot):
        """The goal as ``robot``'s configuration, or a Pose in its root frame."""
        from pathgraph.geometry.srdf import root_frames

        self.check(robot)
        if self.goal is None:
            raise InputError(self.missing["goal"])
        if isinstance(self.goal, dict):
            return _pick(self.goal, robot.joint_names, f"{self._src}: goal_constraints[0].joint_constraints")
        roots = root_frames(robot)
        if self.goal_frame is not None and self.goal_frame not in roots:
            raise InputError(
                f"{self._src}: the goal pose is given in frame {self.goal_frame!r}; pathgraph takes poses in "
                f"the robot's root frame ({', '.join(roots) or 'its base'})"
            )
        if not robot.model.existFrame(self.goal.frame):
            raise InputError(f"{self._src}: link_name {self.goal.frame!r} is not a frame of robot {robot.name!r}")
        return self.goal

    def joint_ends(self, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """(start, goal) ordered as ``joint_names``, both joint configurations (no robot needed)."""
        for end in ("start", "goal"):
            if getattr(self, end) is None:
                raise InputError(self.missing[end])
        if not isinstance(self.goal, dict):
            raise InputError(f"{self._src}: the goal is a pose; joint_constraints are needed here")
        return (
            _pick(self.start, joint_names, f"{self._src}: start_state.joint_state"),
            _pick(self.goal, joint_names, f"{self._src}: goal_constraints[0].joint_constraints"),
        )

    def warnings(self, robot: Robot, ends: Sequence[str] = ("start", "goal")) -> list[str]:
        """One line per joint of the request's ``ends`` that ``robot`` does not move: held at another value
        than the request's, or unknown to its model (and a group_name no SRDF can check)."""
        out = []
        if self.group is not None and robot.srdf is None:
            out.append(f"{self._src}: group_name {self.group!r} not checked: robot {robot.name!r} has no SRDF")
        held = held_joints(robot)
        for end, where, values in (("start", "start_state", self.start), ("goal", "goal_constraints", self.goal)):
            if end not in ends or not isinstance(values, dict):
                continue
            for name, value in values.items():
                if name in robot.joint_names:
                    continue
                if name in held and abs(held[name] - value) > 1e-6:
                    out.append(
                        f"{self._src}: {where} sets {name} = {value:g}, which robot {robot.name!r} holds at "
                        f"{held[name]:g}: planned at {held[name]:g} (is it the robot the request was made for?)"
                    )
                elif name not in held and not robot.model.existFrame(name):
                    out.append(f"{self._src}: {where} names {name}, a joint robot {robot.name!r} does not have")
        return out

    def scaled(self, robot: Robot) -> Robot:
        """``robot`` with its velocity and acceleration limits scaled by the request's factors (itself at 1)."""
        if self.velocity_scaling == 1.0 and self.acceleration_scaling == 1.0:
            return robot
        if self.acceleration_scaling != 1.0 and robot.acceleration_limit is None:
            raise InputError(
                f"{self._src}: max_acceleration_scaling_factor {self.acceleration_scaling:g}, but robot "
                f"{robot.name!r} has no acceleration limits to scale"
            )
        return robot.with_limits(
            velocity_limit=robot.velocity_limit * self.velocity_scaling,
            acceleration_limit=None
            if robot.acceleration_limit is None
            else robot.acceleration_limit * self.acceleration_scaling,
        )


def ignored_scene_fields(scene) -> list[str]:
    """What a MoveIt scene file (or mapping) gives that pathgraph does not use: its allowed_collision_matrix
    (self-collision pairs come from the robot's SRDF). [] for anything else."""
    data = scene
    if isinstance(scene, (str, os.PathLike)):
        try:
            data = parse_yaml(read_text_file(scene, "scene"), f"scene file {scene}")
        except InputError:
            return []  # the scene reader says what is wrong with it
    if isinstance(data, dict) and data.get("allowed_collision_matrix"):
        return ["the scene's allowed_collision_matrix (self-collision pairs come from the robot's SRDF)"]
    return []


@lru_cache(maxsize=8)
def _full_model(urdf: str):
    import pinocchio as pin

    return pin.buildModelFromUrdf(urdf)


def held_joints(robot: Robot) -> dict[str, float]:
    """``{joint: value}`` of the joints the robot's URDF moves and its model holds fixed (the example Panda's
    fingers: 0), recovered from the held frame's placement; {} where the URDF is not known."""
    import pinocchio as pin

    urdf = getattr(robot.collision_sources, "urdf", None)
    if not urdf:
        return {}
    full = _full_model(str(urdf))
    data = full.createData()
    pin.forwardKinematics(full, data, pin.neutral(full))
    mine = robot.model.createData()
    pin.framesForwardKinematics(robot.model, mine, pin.neutral(robot.model))
    out = {}
    for jid in range(1, full.njoints):
        name = full.names[jid]
        if name in robot.joint_names or not robot.model.existFrame(name) or full.joints[jid].nq != 1:
            continue
        before = data.oMi[full.parents[jid]] * full.jointPlacements[jid]  # the joint's frame at value 0
        motion = pin.log6(before.inverse() * mine.oMf[robot.model.getFrameId(name)]).vector
        axis = np.asarray(data.joints[jid].S).ravel()
        out[name] = float(axis @ motion / (axis @ axis))
    return out


# --------------------------------------------------------------------------- parsing
def _pick(values: dict, joint_names, where: str) -> np.ndarray:
    missing = [n for n in joint_names if n not in values]
    if missing:
        raise InputError(f"{where} lacks joint(s) {missing} (it has {sorted(values)})")
    return np.array([values[n] for n in joint_names], dtype=float)


def _mapping(value, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise InputError(f"{where} must be a mapping, got {type(value).__name__}: {value!r}"[:300])
    return value


def _list(value, where: str, what: str = "a list") -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise InputError(f"{where} must be {what}, got {type(value).__name__}: {value!r}"[:300])
    return value


def _vector(value, keys: str, where: str) -> np.ndarray:
    """A list of len(keys) numbers, or a mapping with those keys (as ROS messages print: {x, y, z[, w]})."""
    if isinstance(value, dict):
        unknown = sorted(set(map(str, value)) - set(keys))
        if unknown:
            raise InputError(f"{where} has unknown key(s) {unknown} (expected {', '.join(keys)})")
        items = [value.get(k, 1.0 if k == "w" else 0.0) for k in keys]
    elif isinstance(value, list) and len(value) == len(keys):
        items = value
    else:
        raise InputError(f"{where} must be [{', '.join(keys)}] or {{{', '.join(keys)}}}, got {value!r}"[:300])
    return np.array([finite_number(v, f"{where}.{k}") for k, v in zip(keys, items)])


def _number(data: dict, key: str, src: str, lo: float, hi: float, hint: str = "") -> float | None:
    if data.get(key) is None:
        return None
    value = finite_number(data[key], f"{src}: {key}")
    if not lo <= value <= hi:
        raise InputError(f"{src}: {key} must be in [{lo:g}, {hi:g}]{hint}, got {value:g}")
    return value


def _nonempty(value) -> bool:
    """A field set to something (an empty list, mapping, string, 0 or None is not)."""
    if isinstance(value, dict):
        return any(_nonempty(v) for v in value.values())
    return bool(value)


def _parse(data, src: str) -> MotionRequest:
    if not isinstance(data, dict):
        raise InputError(
            f"{src}: expected a MoveIt motion plan request (a mapping with 'start_state' and "
            f"'goal_constraints'), got {type(data).__name__}"
        )
    unknown = sorted(set(map(str, data)) - _KEYS)
    if unknown:
        raise InputError(f"{src}: unknown key(s) {unknown}: not fields of a MoveIt MotionPlanRequest")
    for key, what in (
        ("path_constraints", "path constraints"),
        ("trajectory_constraints", "trajectory constraints"),
        ("reference_trajectories", "reference trajectories"),
        ("max_cartesian_speed", "a Cartesian speed limit"),
    ):
        if _nonempty(data.get(key)):
            raise InputError(f"{src}: {key}: pathgraph plans without {what} (a start, a goal and the scene)")
    ignored = []
    for key in ("planner_id", "pipeline_id", "num_planning_attempts"):
        if data.get(key) not in (None, "", 0, 1):
            ignored.append(f"{key} {data[key]}")
    if _nonempty(data.get("workspace_parameters")):
        ignored.append("workspace_parameters")
    start, start_missing, moving = _start(data, src)
    if moving:
        ignored.append("start_state velocities (plans start at rest)")
    goal, frame, goal_missing = _goal(data, src)
    group = data.get("group_name")
    if group is not None and not isinstance(group, str):
        raise InputError(f"{src}: group_name must be a string, got {group!r}")
    budget = _number(data, "allowed_planning_time", src, 0.0, MAX_TIMEOUT, " s (the bound MAX_TIMEOUT)")
    scaling = [
        _number(data, key, src, 0.0, 1.0, " (0 means 1, as in MoveIt)") or 1.0
        for key in ("max_velocity_scaling_factor", "max_acceleration_scaling_factor")
    ]
    return MotionRequest(
        source=src.removeprefix("request file "),  # (the messages say "request file ...")
        start=start,
        goal=goal,
        goal_frame=frame,
        group=group or None,
        budget=budget or None,
        velocity_scaling=scaling[0],
        acceleration_scaling=scaling[1],
        ignored=tuple(ignored),
        missing={"start": start_missing, "goal": goal_missing},
    )


def _start(data: dict, src: str) -> tuple[dict | None, str | None, bool]:
    """({joint: position} or None, why None, whether the start has velocities)."""
    if "start_state" not in data:
        return None, f"{src} has no 'start_state' (keys: {sorted(map(str, data))})", False
    state = data["start_state"]
    if not isinstance(state, dict):
        raise InputError(f"{src}.start_state must be a mapping, got {type(state).__name__}: {state!r}"[:300])
    if _nonempty(state.get("attached_collision_objects")):
        raise InputError(f"{src}: start_state.attached_collision_objects: pathgraph plans without attached objects")
    _virtual_joint(_mapping(state.get("multi_dof_joint_state"), f"{src}: start_state.multi_dof_joint_state"), src)
    if "joint_state" not in state:
        return None, f"{src}: start_state has no 'joint_state' (keys: {sorted(map(str, state))})", False
    js = state["joint_state"]
    where = f"{src}: start_state.joint_state"
    if not isinstance(js, dict):
        raise InputError(f"{src}: start_state.joint_state must be a mapping, got {type(js).__name__}")
    for key, kind in (("name", "a list of joint names"), ("position", "a list of numbers")):
        if key not in js:
            raise InputError(f"{where} has no '{key}' (keys: {sorted(map(str, js))})")
        if not isinstance(js[key], list):
            raise InputError(f"{where}.{key} must be {kind}, got {type(js[key]).__name__}: {js[key]!r}"[:300])
    names, positions = js["name"], js["position"]
    if len(names) != len(positions):
        raise InputError(f"{where} has {len(names)} names but {len(positions)} positions")
    if not names:
        return None, f"{where} names no joints", False
    values: dict[str, float] = {}
    for k, (n, v) in enumerate(zip(names, positions)):
        if not isinstance(n, str):
            raise InputError(f"{where}.name[{k}] must be a joint name, got {n!r}")
        if n in values:
            raise InputError(f"{where} lists joint {n!r} twice")
        values[n] = finite_number(v, f"{where}.position[{k}] ({n})")
    velocity = _list(js.get("velocity"), f"{where}.velocity")
    moving = any(finite_number(v, f"{where}.velocity") != 0.0 for v in velocity)
    return values, None, moving


def _virtual_joint(mdof: dict, src: str) -> None:
    """An InputError unless the virtual joint is absent or the identity."""
    tfs = _list(mdof.get("transforms"), f"{src}: start_state.multi_dof_joint_state.transforms")
    if len(tfs) > 1:
        raise InputError(
            f"{src}: start_state.multi_dof_joint_state has {len(tfs)} transforms; only a single virtual joint "
            "(world -> robot base) is supported"
        )
    for tf in tfs:
        where = f"{src}: start_state.multi_dof_joint_state.transforms[0]"
        tf = _mapping(tf, where)
        t = _vector(tf.get("translation", [0, 0, 0]), "xyz", f"{where}.translation")
        r = canonical_quaternion(tuple(_vector(tf.get("rotation", [0, 0, 0, 1]), "xyzw", f"{where}.rotation")), where)
        if np.max(np.abs(t)) > 1e-9 or np.max(np.abs(np.subtract(r, (0, 0, 0, 1)))) > 1e-9:
            raise InputError(
                f"{where}: the virtual joint is not the identity (translation {t.tolist()}, rotation {list(r)}); "
                "pathgraph plans in the robot's root frame: place the robot in the scene's robot_state, which "
                "re-expresses its obstacles"
            )


def _goal(data: dict, src: str) -> tuple[object, str | None, str | None]:
    """(goal or None, the pose's frame, why None)."""
    if "goal_constraints" not in data:
        return None, None, f"{src} has no 'goal_constraints' (keys: {sorted(map(str, data))})"
    goals = data["goal_constraints"]
    if not isinstance(goals, list):
        raise InputError(f"{src}.goal_constraints must be a list of constraint sets, got {type(goals).__name__}")
    if not goals:
        return None, None, f"{src}: goal_constraints is empty"
    if len(goals) > 1:
        raise InputError(f"{src}: goal_constraints holds {len(goals)} goal sets; pathgraph plans to one goal")
    where = f"{src}: goal_constraints[0]"
    goal = _mapping(goals[0], where)
    jcs = _list(goal.get("joint_constraints"), f"{where}.joint_constraints")
    pcs = _list(goal.get("position_constraints"), f"{where}.position_constraints")
    ocs = _list(goal.get("orientation_constraints"), f"{where}.orientation_constraints")
    unknown = sorted(set(map(str, goal)) - _SET_KEYS)
    if unknown:
        raise InputError(f"{where} has unknown key(s) {unknown} (a MoveIt Constraints has {sorted(_SET_KEYS)})")
    if _nonempty(goal.get("visibility_constraints")):
        raise InputError(f"{where}.visibility_constraints: pathgraph plans without visibility constraints")
    if jcs and (pcs or ocs):
        raise InputError(f"{where} mixes joint and pose constraints; give one kind")
    if pcs or ocs:
        return _pose_goal(pcs, ocs, where)
    if "joint_constraints" not in goal:
        raise InputError(f"{where} has no 'joint_constraints' (keys: {sorted(map(str, goal))})")
    values: dict[str, float] = {}
    where = f"{where}.joint_constraints"
    for k, c in enumerate(jcs):
        n = c.get("joint_name") if isinstance(c, dict) else None
        if not isinstance(n, str):
            raise InputError(f"{where}[{k}] must be a mapping with a 'joint_name', got {c!r}"[:300])
        if "position" not in c:
            raise InputError(f"{where}[{k}] ({n}) has no 'position'")
        if n in values:
            raise InputError(f"{where} constrains joint {n!r} twice")
        values[n] = finite_number(c["position"], f"{where}[{k}].position ({n})")
    if not values:
        return None, None, f"{where} is empty"
    return values, None, None


def _pose_goal(pcs: list, ocs: list, where: str):
    from pathgraph.geometry.ik import Pose

    if len(pcs) != 1 or len(ocs) != 1:
        raise InputError(
            f"{where}: a pose goal is one position and one orientation constraint, got {len(pcs)} and {len(ocs)}"
        )
    pc = _mapping(pcs[0], f"{where}.position_constraints[0]")
    oc = _mapping(ocs[0], f"{where}.orientation_constraints[0]")
    links = {c.get("link_name") for c in (pc, oc)}
    if len(links) != 1 or not isinstance(pc.get("link_name"), str) or not pc["link_name"]:
        raise InputError(f"{where}: the position and orientation constraints must name one link_name, got {links}")
    frames = {_mapping(c.get("header"), f"{where} header").get("frame_id") or None for c in (pc, oc)}
    if len(frames - {None}) > 1:
        raise InputError(f"{where}: the position and orientation constraints are given in two frames {frames}")
    pw = f"{where}.position_constraints[0].constraint_region"
    region = _mapping(pc.get("constraint_region"), pw)
    if _nonempty(region.get("meshes")):
        raise InputError(f"{pw}: meshes are not supported (a pose goal's region is a point)")
    prims, poses = _list(region.get("primitives"), f"{pw}.primitives"), _list(region.get("primitive_poses"), pw)
    if len(prims) != 1 or len(poses) != 1:
        raise InputError(f"{pw} must be one primitive and its pose (a point), got {len(prims)} and {len(poses)}")
    prim = _mapping(prims[0], f"{pw}.primitives[0]")
    shape = _SHAPES.get(prim.get("type").lower() if isinstance(prim.get("type"), str) else prim.get("type"))
    if shape is None:
        raise InputError(f"{pw}.primitives[0]: type {prim.get('type')!r} is not a box, sphere or cylinder")
    dims = [finite_number(d, f"{pw}.primitives[0].dimensions") for d in _list(prim.get("dimensions"), pw)]
    n = {"box": 3, "sphere": 1, "cylinder": 2}[shape]
    if len(dims) != n:
        raise InputError(f"{pw}.primitives[0]: a {shape} takes {n} dimension(s), got {len(dims)}")
    half = max(dims) / 2 if shape == "box" else dims[0] if shape == "sphere" else max(dims[0] / 2, dims[1])
    if half > POINT:
        raise InputError(
            f"{pw} is wider than a point (a {shape} reaching {half:g} m from its centre, more than "
            f"{POINT:g} m): pathgraph plans to one pose"
        )
    centre = _vector(_mapping(poses[0], f"{pw}.primitive_poses[0]").get("position"), "xyz", f"{pw} position")
    quat = _vector(oc.get("orientation"), "xyzw", f"{where}.orientation_constraints[0].orientation")
    quat = np.array(canonical_quaternion(tuple(quat), f"{where}.orientation_constraints[0].orientation"))
    offset = _vector(pc.get("target_point_offset", [0, 0, 0]), "xyz", f"{where} target_point_offset")
    position = centre - quaternion_matrix(quat) @ offset  # the link's origin, its offset point at the centre
    (frame,) = frames - {None} or {None}
    return Pose(pc["link_name"], position, quat), frame, None
