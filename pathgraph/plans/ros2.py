"""A plan as ROS 2 reads it: one ``trajectory_msgs/msg/JointTrajectory``.

:func:`joint_trajectory` gives the message as ``ros2 topic echo`` prints it (header with ``stamp: {sec,
nanosec}`` and ``frame_id``, ``joint_names``, ``points`` with positions, velocities, accelerations, effort and
``time_from_start: {sec, nanosec}``); :func:`write_yaml` writes that YAML document (``ros2 topic pub
/joint_trajectory trajectory_msgs/msg/JointTrajectory "$(cat plan.yaml)"`` sends it), :func:`write_bag` a
rosbag2 (sqlite3 storage) holding it on :data:`TOPIC`, through ``rosbags`` (the ``[ros2]`` extra, imported
when called). The stamp is zero: a controller starts the trajectory when it receives it. The plan's own
JSON keeps its float ``time_from_start`` in seconds.
"""

from __future__ import annotations

import os
import time

import numpy as np
import yaml

from pathgraph._extras import require_extra
from pathgraph._files import atomic_write, new_folder
from pathgraph.plans.plan import read_plan

TOPIC = "/joint_trajectory"
MSGTYPE = "trajectory_msgs/msg/JointTrajectory"
#: The rosbag2 metadata version written (rosbag2's format of ROS 2 Jazzy; rosbags writes 8 or 9).
BAG_VERSION = 8
_FIELDS = ("positions", "velocities", "accelerations", "effort")


def ros_duration(seconds: float) -> dict:
    """``{"sec", "nanosec"}`` of ``seconds`` >= 0, rounded to the nanosecond (builtin_interfaces/Duration)."""
    sec, nanosec = divmod(int(round(float(seconds) * 1e9)), 1_000_000_000)
    return {"sec": int(sec), "nanosec": int(nanosec)}


def base_frame(robot) -> str:
    """The robot's root link (the first BODY frame of its model), the header's ``frame_id`` as MoveIt fills it
    with its model frame; "" for a model without links."""
    import pinocchio as pin

    return next((f.name for f in robot.model.frames if f.type == pin.FrameType.BODY), "")


def joint_trajectory(plan, frame_id: str = "") -> dict:
    """The JointTrajectory message of ``plan`` (a Plan, its JSON document or a plan file, see
    :func:`pathgraph.plans.plan.read_plan`) as a dict in the field order ``ros2 topic echo`` prints."""
    doc = read_plan(plan)
    n = len(doc["joint_names"])
    points = []
    for p in doc["points"]:
        point = {}
        for key in _FIELDS:
            values = [float(v) for v in p.get(key) or ()]
            point[key] = values if len(values) == n else []  # a field the plan does not have stays empty
        point["time_from_start"] = ros_duration(p["time_from_start"])
        points.append(point)
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": str(frame_id)},
        "joint_names": list(doc["joint_names"]),
        "points": points,
    }


def to_yaml(message: dict) -> str:
    """A message dict as one YAML document, in the block style of ``ros2 topic echo`` (without its ``---``)."""
    return yaml.safe_dump(message, sort_keys=False, default_flow_style=False, width=1 << 30)


def write_yaml(plan, path: str | os.PathLike, frame_id: str = "") -> None:
    """Write :func:`joint_trajectory` of ``plan`` to ``path`` as YAML, atomically."""
    atomic_write(path, to_yaml(joint_trajectory(plan, frame_id)))


def _typed(store, typename: str, value: dict):
    """A message dict (as :func:`joint_trajectory` gives it) as the rosbags message ``typename``, field by
    field from the type store's definitions."""
    from rosbags.interfaces import Nodetype

    def one(node, v):
        kind, what = node
        if kind == Nodetype.NAME:
            return _typed(store, what, v)
        if kind == Nodetype.SEQUENCE and what[0][0] == Nodetype.BASE and what[0][1][0] != "string":
            return np.asarray(v, dtype=what[0][1][0])  # numeric sequences are numpy arrays in rosbags
        if kind == Nodetype.SEQUENCE:
            return [one(what[0], x) for x in v]
        return v

    _, fields = store.fielddefs[typename]
    return store.types[typename](**{name: one(node, value[name]) for name, node in fields})


def write_bag(plan, folder: str | os.PathLike, frame_id: str = "") -> None:
    """Write a rosbag2 (sqlite3 storage, metadata version :data:`BAG_VERSION`) into the new folder ``folder``
    (an InputError if it exists) with :func:`joint_trajectory` of ``plan`` on :data:`TOPIC`, serialised as CDR
    with rosbags' ROS 2 Jazzy message types. Written beside ``folder`` and renamed into place."""
    require_extra("ros2", "pathgraph.plans.ros2.write_bag")
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msg = _typed(store, MSGTYPE, joint_trajectory(plan, frame_id))
    data = store.serialize_cdr(msg, MSGTYPE)
    with new_folder(folder) as tmp:
        with Writer(tmp, version=BAG_VERSION, storage_plugin=StoragePlugin.SQLITE3) as writer:
            connection = writer.add_connection(TOPIC, MSGTYPE, typestore=store)
            writer.write(connection, time.time_ns(), data)
