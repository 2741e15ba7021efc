"""MoveIt ``joint_limits.yaml`` files as Robot keywords (:func:`read_joint_limits`)."""

from __future__ import annotations

import os
from pathlib import Path as _FsPath

import numpy as np

from pathgraph.errors import RobotError

_LIMIT_KEYS = {  # yaml key -> (has_* flag, Robot keyword)
    "max_velocity": ("has_velocity_limits", "velocity_limit"),
    "max_acceleration": ("has_acceleration_limits", "acceleration_limit"),
    "max_jerk": ("has_jerk_limits", "jerk_limit"),
    "max_effort": ("has_effort_limits", "torque_limit"),
}
#: Per-joint keys of ros2_control / MoveIt 2 files that pathgraph accepts and does not use.
_UNUSED_JOINT_KEYS = {
    "has_deceleration_limits",
    "max_deceleration",
    "angle_wraparound",
    "has_soft_limits",
    "k_position",
    "k_velocity",
    "soft_lower_limit",
    "soft_upper_limit",
    "min_velocity",
}
#: Top-level keys besides ``joint_limits``: MoveIt's request scaling defaults (ignored, see read_joint_limits)
#: and pilz's Cartesian limits (not joint limits).
_UNUSED_TOP_KEYS = {"default_velocity_scaling_factor", "default_acceleration_scaling_factor", "cartesian_limits"}


def read_joint_limits(file, robot, known_joints=(), defaults: dict | None = None) -> dict:
    """The limits of a MoveIt ``joint_limits.yaml`` as Robot keywords (full per-joint arrays), on top of
    ``robot``'s own limits.

    The file has a top-level ``joint_limits:`` mapping joint name -> ``{has_velocity_limits, max_velocity,
    has_acceleration_limits, max_acceleration, has_jerk_limits, max_jerk}`` (MoveIt), optionally
    ``has_effort_limits`` / ``max_effort`` and ``has_position_limits`` / ``min_position`` / ``max_position``
    (MoveIt 2, ros2_control). Per joint, a ``has_*: true`` limit replaces the robot's; ``has_*: false``
    means none: no velocity limit (inf) for that joint, no acceleration (jerk) limit — which must then hold
    for every joint, as the robot's ``acceleration_limit`` is one array or None; a torque and a position
    range the robot always has, so ``has_effort_limits`` / ``has_position_limits: false`` keep the URDF's.
    A ``max_*`` without its ``has_*`` flag applies. Joints the model does not move (fixed joints, locked
    fingers: any joint of ``known_joints``, the URDF's) are ignored; any other name is an error.

    ``default_velocity_scaling_factor`` / ``default_acceleration_scaling_factor``: MoveIt scales each planning
    request by them (a request default, not a robot limit); pathgraph plans at the limits themselves, so
    they are ignored (scale the limits with ``Robot.with_limits`` to plan slower).
    Any fault — missing file, malformed YAML, unknown joint or key, a limit that is not a positive finite
    number — is one RobotError line naming the file.
    """
    import yaml

    where = str(file)
    if not isinstance(file, (str, os.PathLike)):
        raise RobotError(f"joint_limits must be a file path, got {file!r}")
    if not _FsPath(file).is_file():
        raise RobotError(f"joint limits file not found: {where}")
    try:
        with open(file, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1})" if mark is not None else ""
        raise RobotError(f"{where}: malformed YAML{at}: {getattr(exc, 'problem', None) or exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotError(f"cannot read joint limits file {where}: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("joint_limits"), dict):
        raise RobotError(
            f"{where}: a MoveIt joint_limits.yaml needs a top-level 'joint_limits:' mapping of joint names to limits"
        )
    extra = [k for k in doc if k != "joint_limits" and k not in _UNUSED_TOP_KEYS]
    if extra:
        raise RobotError(
            f"{where}: unknown top-level key {extra[0]!r} (expected joint_limits, "
            f"{', '.join(sorted(_UNUSED_TOP_KEYS))})"
        )
    dof, names = robot.dof, robot.joint_names
    lower, upper = (np.array(b, dtype=float) for b in robot.torque_bounds)
    arrays = {
        "velocity_limit": np.array(robot.velocity_limit, dtype=float),
        "position_lower": np.array(robot.position_lower, dtype=float),
        "position_upper": np.array(robot.position_upper, dtype=float),
    }
    for key in ("acceleration_limit", "jerk_limit"):
        given = getattr(robot, key)
        arrays[key] = np.full(dof, np.nan) if given is None else np.array(given, dtype=float)
    torque = np.full(dof, np.nan)  # NaN: keep the robot's bounds for that joint
    known = set(known_joints)

    def number(joint, key, value, positive=True):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RobotError(f"{where}: {joint}.{key} must be a number, got {value!r}")
        v = float(value)
        if not np.isfinite(v) or (positive and v <= 0):
            raise RobotError(
                f"{where}: {joint}.{key} must be {'positive and ' if positive else ''}finite, got {value!r}"
            )
        return v

    for joint, entry in doc["joint_limits"].items():
        joint = str(joint)
        if joint not in names:
            if joint in known:
                continue  # fixed or locked in this model: not moved, nothing to limit
            raise RobotError(
                f"{where}: joint {joint!r} is not a joint of robot {robot.name!r} (its joints: {', '.join(names)})"
            )
        if entry is None:
            continue
        if not isinstance(entry, dict):
            raise RobotError(f"{where}: the limits of {joint} must be a mapping, got {entry!r}")
        allowed = (
            {k for pair in _LIMIT_KEYS.items() for k in (pair[0], pair[1][0])}
            | _UNUSED_JOINT_KEYS
            | {"has_position_limits", "min_position", "max_position"}
        )
        bad = [k for k in entry if k not in allowed]
        if bad:
            raise RobotError(
                f"{where}: unknown key {joint}.{bad[0]} (MoveIt keys: has_velocity_limits, "
                "max_velocity, has_acceleration_limits, max_acceleration, has_jerk_limits, max_jerk, "
                "has_effort_limits, max_effort, has_position_limits, min_position, max_position)"
            )
        for flag in [k for k in entry if k.startswith("has_")]:
            if not isinstance(entry[flag], bool):
                raise RobotError(f"{where}: {joint}.{flag} must be true or false, got {entry[flag]!r}")
        j = names.index(joint)
        for key, (flag, kw) in _LIMIT_KEYS.items():
            has = entry.get(flag, key in entry)
            if not has:
                if flag in entry and kw == "velocity_limit":
                    arrays[kw][j] = np.inf
                elif flag in entry and kw in ("acceleration_limit", "jerk_limit"):
                    arrays[kw][j] = np.nan
                continue
            if key not in entry:
                raise RobotError(f"{where}: {joint}.{flag} is true but {key} is missing")
            v = number(joint, key, entry[key])
            if kw == "torque_limit":
                torque[j] = v
            else:
                arrays[kw][j] = v
        if entry.get("has_position_limits", "min_position" in entry or "max_position" in entry):
            for key in ("min_position", "max_position"):
                if key not in entry:
                    raise RobotError(f"{where}: {joint} has position limits but no {key}")
            lo = number(joint, "min_position", entry.get("min_position"), positive=False)
            hi = number(joint, "max_position", entry.get("max_position"), positive=False)
            if lo >= hi:
                raise RobotError(f"{where}: {joint}: min_position {lo:g} must be below max_position {hi:g}")
            arrays["position_lower"][j], arrays["position_upper"][j] = lo, hi
    out = dict(defaults or {})
    out["velocity_limit"] = arrays["velocity_limit"]
    out["position_lower"], out["position_upper"] = arrays["position_lower"], arrays["position_upper"]
    for kw, what in (("acceleration_limit", "max_acceleration"), ("jerk_limit", "max_jerk")):
        arr = arrays[kw]
        missing = np.isnan(arr)
        if missing.all():
            out[kw] = None
        elif missing.any():
            raise RobotError(
                f"{where}: {what} is given for some joints but not for "
                f"{names[int(np.flatnonzero(missing)[0])]}: give it for every moved joint or for none"
            )
        else:
            out[kw] = arr
    if np.any(np.isfinite(torque)):
        if robot.torque_symmetric:
            out.pop("torque_bounds", None)
            out["torque_limit"] = np.where(np.isnan(torque), upper, torque)
        else:
            out.pop("torque_limit", None)
            out["torque_bounds"] = (
                np.where(np.isnan(torque), lower, -torque),
                np.where(np.isnan(torque), upper, torque),
            )
    return out
