"""What a robot's SRDF names for planning requests: its planning groups, named states and root frames.

* **Named states** (``<group_state>``): a state names the robot's configuration when it gives a value to every
  joint the robot moves (its other joints, a gripper's, are ignored): ``"ready"`` of the MotionBenchMaker
  Panda, ``"default"`` of example-robot-data's. :func:`target` turns a name into that configuration for
  ``Library.plan(start, "ready")``, the command line's ``--goal ready`` and the service's ``"goal": "ready"``.
* **Planning groups** (``<group>``: joints, links, chains, subgroups): the groups whose movable joints (those
  the URDF moves: a joint the robot holds fixed, like the example Panda's fingers, still counts) are exactly
  the robot's joints — the ``group_name`` a MoveIt request for this robot may give.
* **Root frames**: the URDF's root link and, where the SRDF's ``<virtual_joint>`` attaches the robot to a
  parent frame (``world``), that frame — the frames a request's poses may be given in.

Every problem (no SRDF, an unknown name) raises :class:`~pathgraph.errors.InputError` naming what is known.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin

from pathgraph.errors import InputError
from pathgraph.geometry.robot import Robot, urdf_joint_types

__all__ = ["Semantics", "semantics", "named_states", "target", "planning_groups", "root_frames"]

_MOVING = ("revolute", "continuous", "prismatic", "planar", "floating")


@dataclass(frozen=True)
class Semantics:
    """An SRDF as read: groups ``{name: (joints, links, chains, subgroups)}``, states ``[(name, group,
    {joint: value})]`` in file order, and the virtual joint's ``(parent frame, child link)`` or None."""

    groups: dict
    states: tuple
    virtual_joint: tuple | None


@lru_cache(maxsize=16)
def _read(path: str) -> Semantics:
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"cannot read SRDF {path}: {exc}") from None
    groups = {}
    for g in root.iter("group"):
        if g.get("name") is None or g.get("name") in groups:
            continue  # a <group name=.../> inside another group is a reference, read below
        groups[g.get("name")] = (
            tuple(j.get("name") for j in g.findall("joint") + g.findall("passive_joint") if j.get("name")),
            tuple(k.get("name") for k in g.findall("link") if k.get("name")),
            tuple((c.get("base_link"), c.get("tip_link")) for c in g.findall("chain")),
            tuple(s.get("name") for s in g.findall("group") if s.get("name")),
        )
    states = []
    for s in root.iter("group_state"):
        values = {}
        for j in s.findall("joint"):
            try:
                values[j.get("name")] = float(j.get("value", "").split()[0])
            except (ValueError, IndexError):
                raise InputError(f"SRDF {path}: group_state {s.get('name')!r} gives {j.get('name')!r} no number")
        states.append((s.get("name"), s.get("group"), values))
    vj = root.find("virtual_joint")
    virtual = None if vj is None else (vj.get("parent_frame"), vj.get("child_link"))
    return Semantics(groups, tuple(states), virtual)


def semantics(robot: Robot) -> Semantics | None:
    """The robot's SRDF as read (cached per file), or None when the robot has none."""
    return None if robot.srdf is None else _read(str(robot.srdf))


def named_states(robot: Robot) -> dict[str, np.ndarray]:
    """``{name: configuration}`` of the SRDF's states that set every joint of the robot (file order)."""
    sem = semantics(robot)
    out: dict[str, np.ndarray] = {}
    for name, _, values in sem.states if sem is not None else ():
        if name and name not in out and all(n in values for n in robot.joint_names):
            q = np.array([values[n] for n in robot.joint_names])
            q.setflags(write=False)
            out[name] = q
    return out


def target(robot: Robot, value, what: str = "goal"):
    """``value`` with a named state (a string) replaced by its configuration; anything else as given.
    An unknown name is an InputError listing the known ones."""
    if not isinstance(value, str):
        return value
    states = named_states(robot)
    if value in states:
        return states[value].copy()
    where = f"{robot.name!r}'s SRDF" if robot.srdf is not None else f"{robot.name!r} (it has no SRDF)"
    known = ", ".join(states) if states else "none"
    raise InputError(f"{what} {value!r} is not a named state of {where}: known states {known}")


def _frame(model: pin.Model, name: str):
    return model.frames[model.getFrameId(name)] if model.existFrame(name) else None


def _chain(model: pin.Model, base: str, tip: str) -> set[str]:
    """The joint frames from link ``tip`` up to link ``base`` (parent frames followed)."""
    out: set[str] = set()
    f = _frame(model, tip)
    seen = 0
    while f is not None and f.name != base and seen < len(model.frames):
        if f.type in (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT):
            out.add(f.name)
        parent = model.frames[f.parentFrame]
        f = None if parent.name == f.name else parent  # (a joint the model holds is its own parent frame)
        seen += 1
    return out


def _group_joints(robot: Robot, groups: dict, name: str, depth: int = 0) -> set[str]:
    joints, links, chains, subgroups = groups.get(name, ((), (), (), ()))
    out = set(joints)
    for link in links:
        f = _frame(robot.model, link)
        if f is not None:
            out.add(robot.model.frames[f.parentFrame].name)  # the link's parent joint
    for base, tip in chains:
        out |= _chain(robot.model, base, tip)
    for sub in subgroups:
        if depth < 16:
            out |= _group_joints(robot, groups, sub, depth + 1)
    return out


def _moving(robot: Robot) -> set[str]:
    """The joints the robot's URDF moves (its own joints, and those it holds fixed), as far as known."""
    urdf = getattr(robot.collision_sources, "urdf", None)
    types = urdf_joint_types(urdf) if urdf else {}
    return set(robot.joint_names) | {n for n, t in types.items() if t in _MOVING}


def planning_groups(robot: Robot) -> tuple[str, ...]:
    """The SRDF groups whose movable joints are exactly the robot's joints (() without an SRDF)."""
    sem = semantics(robot)
    if sem is None:
        return ()
    moving, mine = _moving(robot), set(robot.joint_names)
    return tuple(g for g in sem.groups if _group_joints(robot, sem.groups, g) & moving == mine)


def root_frames(robot: Robot) -> tuple[str, ...]:
    """The frames a pose may be given in: the URDF's root link, and the SRDF virtual joint's parent frame
    when it attaches that link."""
    model = robot.model
    roots = [f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentFrame == 0]
    sem = semantics(robot)
    if sem is not None and sem.virtual_joint is not None and sem.virtual_joint[1] in roots:
        roots.append(sem.virtual_joint[0])
    return tuple(r for r in roots if r)
