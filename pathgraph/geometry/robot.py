"""The robot: an immutable pinocchio model with its limits (pinocchio's Model, not its Data)."""

from __future__ import annotations

import difflib
import hashlib
import os
import threading
from pathlib import Path as _FsPath

import numpy as np
import pinocchio as pin

from pathgraph._threads import threads
from pathgraph._validate import finite_array
from pathgraph.errors import RobotError
from pathgraph.geometry.joint_limits import read_joint_limits
from pathgraph.geometry.meshes import CollisionSources, geometry_digest, urdf_collisions, verified_collision_model

#: Torque limits of the paper's planar arm (N·m). The paper gives none; with these, the slice of path A's
#: reach-avoid set (arriving at rest) at its switch point s = 0.5 is [0, 5.78] 1/s against the paper's
#: printed I_A = [0, 5.75]. Gravity alone needs at most 1.47 and 0.49 N·m.
PLANAR_2LINK_TORQUE_LIMIT = (6.5, 3.5)

#: Franka Emika Panda: the published joint limits (libfranka ``rate_limiting.h``; Franka's "Robot and interface
#: specifications"), the defaults of ``Robot.from_example("panda")``.
PANDA_LIMITS = {
    "position_lower": (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
    "position_upper": (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
    "velocity_limit": (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    "acceleration_limit": (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
    "jerk_limit": (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0),
    "torque_limit": (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0),
}
#: Universal Robots UR5: torque (ur_description joint_limits.yaml) and speed (180 °/s, the UR5 technical
#: specifications) limits, the defaults of ``Robot.from_example("ur5")``; UR publishes no acceleration limit.
UR5_LIMITS = {
    "velocity_limit": (np.pi,) * 6,
    "torque_limit": (150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
}
#: Franka's limits as a MoveIt joint_limits.yaml (for a Panda URDF such as MotionBenchMaker's).
FRANKA_JOINT_LIMITS = str(_FsPath(__file__).resolve().parents[1] / "data" / "franka_joint_limits.yaml")

_PARALLEL_MIN_BATCH = 8  # rneaInParallel beats a Python loop from ~8 rows (measured)

#: A Robot's internal caches: the only attributes set after construction (by _init_scratch, on unpickling).
_SCRATCH_KEYS = ("_free", "_scratch", "_derived")


class _Scratch(threading.local):
    """One thread's pinocchio Data of a robot's two models and its ModelPools (keyed (gravity, threads)).

    A ``threading.local``: ``__init__`` runs again, with the same models, in each thread on its first access,
    so every thread gets Data of its own, lazily."""

    def __init__(self, model: pin.Model, free: pin.Model):
        self.data = model.createData()
        self.free_data = free.createData()
        self.pools: dict = {}


class Robot:
    """A serial manipulator: pinocchio model, joint limits and safety limits.

    Attributes
    ----------
    model : pinocchio.Model
        The kinematic and inertial model (revolute/prismatic joints only; nq == nv).
    dof : int
        Number of joints.
    torque_bounds : (ndarray (dof,), ndarray (dof,))
        ``(lower, upper)``: lower[j] <= tau_j <= upper[j] (the paper's U(s, ṡ)); lower < upper, either sign.
        These are the truth every torque check reads. ``torque_limit=`` is the short form (-limit, limit).
    torque_limit : ndarray (dof,)
        max(-lower, upper) per joint: the symmetric bound when the bounds are symmetric, for display otherwise.
    torque_symmetric : bool
        True when lower == -upper.
    velocity_limit : ndarray (dof,)
        Symmetric bound |qdot_j| <= velocity_limit[j]; ``inf`` means none.
    acceleration_limit, jerk_limit : ndarray (dof,) or None
        Symmetric bounds on |qddot_j| and |qdddot_j|, or None when the robot has none.
    energy_limit : float or None
        Cap on the kinetic energy 1/2 qdot^T M(q) qdot in joules (collaborative-robot safety limit).
    ee_speed_limit : float or None
        Cap on the linear speed of ``ee_frame`` in m/s.
    position_lower, position_upper : ndarray (dof,)
        Joint position limits.

    A Robot is immutable: its attributes cannot be reassigned after construction (an AttributeError; the
    arrays are read-only), :meth:`with_limits` gives a copy with other limits. Calls from several threads at
    once are safe: each thread computes in pinocchio Data of its own, made on its first call (no lock).
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        name: str = "robot",
        torque_limit=None,
        velocity_limit=None,
        acceleration_limit=None,
        jerk_limit=None,
        torque_bounds=None,
        energy_limit: float | None = None,
        ee_speed_limit: float | None = None,
        ee_frame: str | None = None,
        position_lower=None,
        position_upper=None,
        collision_model: pin.GeometryModel | None = None,
        srdf: str | None = None,
        collision_sources=None,
    ):
        if not isinstance(model, pin.Model):
            raise RobotError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        if model.nq != model.nv or model.nv == 0:
            raise RobotError(
                f"robot {name!r}: only revolute/prismatic joints are supported (nq = {model.nq}, nv = {model.nv})"
            )
        self.model = model
        self.name = str(name)
        self.dof = int(model.nv)
        self.joint_names = [model.names[i] for i in range(1, model.njoints)]
        dof = self.dof
        if torque_bounds is not None and torque_limit is not None:
            raise RobotError(f"robot {name!r}: give torque_limit or torque_bounds, not both")
        if torque_bounds is None:
            limit = self._limit(torque_limit, model.effortLimit, "torque_limit")
            self.torque_bounds = (-limit, limit.copy())
        else:
            self.torque_bounds = self._bounds(torque_bounds)
        lower, upper = self.torque_bounds
        self.torque_symmetric = bool(np.array_equal(-lower, upper))
        self.torque_limit = np.maximum(-lower, upper)
        self.velocity_limit = self._limit(velocity_limit, model.velocityLimit, "velocity_limit", allow_inf=True)
        self.acceleration_limit = (
            None if acceleration_limit is None else self._limit(acceleration_limit, None, "acceleration_limit")
        )
        self.jerk_limit = None if jerk_limit is None else self._limit(jerk_limit, None, "jerk_limit")
        self.energy_limit = self._scalar_limit(energy_limit, "energy_limit")
        self.ee_speed_limit = self._scalar_limit(ee_speed_limit, "ee_speed_limit")
        if ee_frame is None:
            ee_frame = model.frames[len(model.frames) - 1].name
        if not isinstance(ee_frame, str) or not model.existFrame(ee_frame):
            raise RobotError(f"robot {name!r} has no frame {ee_frame!r}")
        self.ee_frame = ee_frame
        self.ee_frame_id = int(model.getFrameId(ee_frame))
        lo = model.lowerPositionLimit if position_lower is None else position_lower
        hi = model.upperPositionLimit if position_upper is None else position_upper
        try:
            self.position_lower = np.array(lo, dtype=float).reshape(-1)
            self.position_upper = np.array(hi, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise RobotError(f"robot {name!r}: position limits must be numeric, got {lo!r}, {hi!r}") from None
        if self.position_lower.shape != (dof,) or self.position_upper.shape != (dof,):
            raise RobotError(f"position limits must have {dof} entries")
        if np.any(np.isnan(self.position_lower)) or np.any(self.position_lower > self.position_upper):
            raise RobotError(f"inconsistent position limits: lower {self.position_lower} > upper {self.position_upper}")
        self.collision_model = collision_model
        self.srdf = srdf
        # the files the collision geometry was read from and checked against (pathgraph/geometry/meshes.py)
        self.collision_sources = collision_sources
        for arr in (
            self.torque_limit,
            *self.torque_bounds,
            self.velocity_limit,
            self.position_lower,
            self.position_upper,
            self.acceleration_limit,
            self.jerk_limit,
        ):
            if arr is not None:
                arr.setflags(write=False)
        self._init_scratch()
        self._frozen = True  # from here on, __setattr__ refuses every public attribute

    def _init_scratch(self) -> None:
        """The model without gravity (it gives M and C exactly) and the per-thread scratch: each thread that
        calls the robot gets its own pinocchio Data (and ModelPools) on first use, so no two callers share a
        Data and none waits on a lock (pinocchio's Model/Data split)."""
        free = self.model.copy()
        free.gravity.linear = np.zeros(3)
        self._free = free
        self._scratch = _Scratch(self.model, free)
        self._derived = {}  # values computed once from the immutable robot (the geometry digest)

    def __setattr__(self, name: str, value) -> None:
        if self.__dict__.get("_frozen") and name not in _SCRATCH_KEYS:
            raise AttributeError(
                f"Robot is immutable: cannot set {name!r} (Robot.with_limits gives a copy with other limits)"
            )
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        if self.__dict__.get("_frozen") and name not in _SCRATCH_KEYS:
            raise AttributeError(f"Robot is immutable: cannot delete {name!r}")
        object.__delattr__(self, name)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_urdf(
        cls,
        urdf: str | os.PathLike,
        srdf: str | os.PathLike | None = None,
        package_dirs=None,
        joint_limits: str | os.PathLike | None = None,
        **limits,
    ) -> "Robot":
        """Load a URDF file: limits from its ``<limit>`` tags, overridden per joint by ``joint_limits`` (a
        MoveIt ``joint_limits.yaml``, see :func:`read_joint_limits`), overridden by keywords in ``limits``."""
        if not isinstance(urdf, (str, os.PathLike)):
            raise RobotError(f"urdf must be a file path, got {urdf!r}")
        path = _FsPath(urdf)
        if not path.is_file():
            raise RobotError(f"URDF file not found: {urdf}")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pinocchio raises bare ValueError/RuntimeError
            raise RobotError(f"cannot read URDF {urdf}: {str(exc).splitlines()[0] if str(exc) else exc}") from None
        collision, sources = None, {}
        if package_dirs is not None or srdf is not None:
            dirs = [str(d) for d in (package_dirs or [path.parent])]
            urdf_collisions(path, dirs)  # a missing or malformed <collision> named by its link, before pinocchio
            try:
                collision = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.COLLISION, None, dirs)
            except Exception as exc:
                raise RobotError(f"cannot load collision meshes of {urdf}: {exc}") from None
            collision, sources = _verified(model, collision, str(path.resolve()), dirs)
        if srdf is not None and not _FsPath(srdf).is_file():
            raise RobotError(f"SRDF file not found: {srdf}")
        limits.setdefault("name", path.stem)
        srdf = None if srdf is None else str(srdf)
        if joint_limits is not None:
            base = cls(model, collision_model=collision, srdf=srdf, **sources, **limits)
            limits = _merge(read_joint_limits(joint_limits, base, _urdf_joint_names(path)), limits)
        return cls(model, collision_model=collision, srdf=srdf, **sources, **limits)

    @classmethod
    def from_example(cls, name: str, joint_limits: str | os.PathLike | None = None, **limits) -> "Robot":
        """A robot of example-robot-data: ``"panda"`` (7 arm joints, fingers locked) or ``"ur5"`` (and others),
        with its manufacturer's published limits (below), overridden per joint by ``joint_limits`` (a MoveIt
        ``joint_limits.yaml``, :func:`read_joint_limits`), overridden by keywords in ``limits``.

        ``"panda"``: Franka Emika's published joint limits (libfranka ``include/franka/rate_limiting.h``,
        ``kMaxJointVelocity`` / ``kMaxJointAcceleration`` / ``kMaxJointJerk`` / ``kMaxTorque``, and Franka's
        "Robot and interface specifications" page, which gives the same figures), ``PANDA_LIMITS``:
        position [-2.8973, 2.8973], [-1.7628, 1.7628], [-2.8973, 2.8973], [-3.0718, -0.0698],
        [-2.8973, 2.8973], [-0.0175, 3.7525], [-2.8973, 2.8973] rad (the same as example-robot-data's URDF);
        velocity 2.175 (joints 1-4), 2.61 (5-7) rad/s; acceleration 15, 7.5, 10, 12.5, 15, 20, 20 rad/s²;
        jerk 7500, 3750, 5000, 6250, 7500, 10000, 10000 rad/s³; torque ±87 (1-4), ±12 (5-7) N·m.
        The same figures ship as a MoveIt file, ``FRANKA_JOINT_LIMITS`` (pathgraph/data/franka_joint_limits.yaml).

        ``"ur5"``: Universal Robots' UR5 (CB3; the e-Series UR5e has the same figures), ``UR5_LIMITS``:
        velocity π rad/s (180 °/s) for every joint (the UR5 technical specifications, and ur_description's
        ``config/ur5/joint_limits.yaml``); torque ±150 (base, shoulder, elbow), ±28 (wrists) N·m
        (ur_description's ``joint_limits.yaml`` ``max_effort``; the e-Series spec sheets give 150 / 150 / 150 /
        28 / 28 / 28); position ±2π (±360°, the spec) except the elbow ±π (ur_description limits it so the
        arm cannot fold through itself: example-robot-data's URDF). No acceleration or jerk limit: UR
        publishes none per joint (the controller's joint acceleration is a parameter of each move command,
        not a robot limit), so ``acceleration_limit`` and ``jerk_limit`` are None. Other example robots keep
        their URDF's limits.
        """
        try:
            import example_robot_data as erd
        except ImportError:  # pragma: no cover - a dependency
            raise RobotError("example-robot-data-loaders is not installed") from None
        key = str(name).lower()
        if key not in erd.ROBOTS:
            closest = difflib.get_close_matches(key, sorted(erd.ROBOTS), n=3, cutoff=0.0)
            raise RobotError(
                f"unknown robot {name!r}: neither a URDF file's path (ending .urdf) nor an example-robot-data "
                f"name; the closest names: {', '.join(closest)} (panda and ur5 have published limits)"
            )
        try:
            model, collision, srdf, urdf, model_path = _example_models(erd.ROBOTS[key])
        except Exception as exc:
            raise RobotError(f"cannot load example robot {name!r}: {exc}") from None
        srdf, urdf = (str(p) if p and _FsPath(p).is_file() else None for p in (srdf, urdf))
        full = model
        if key == "panda":
            fingers = [model.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
            q0 = pin.neutral(model)
            model, (collision,) = pin.buildReducedModel(model, [collision], fingers, q0)
            limits.setdefault("ee_frame", "panda_hand_tcp" if model.existFrame("panda_hand_tcp") else "panda_hand")
        elif key.startswith("ur"):
            limits.setdefault("ee_frame", "tool0")
        sources = {}
        if urdf is not None and urdf.endswith(".urdf"):  # (an SDF robot's geometry is kept as loaded)
            dirs = [os.path.join(str(model_path), "..", "..")]  # example-robot-data's package dir
            collision, sources = _verified(model, collision, str(_FsPath(urdf).resolve()), dirs)
        limits.setdefault("name", key)
        published = {"panda": PANDA_LIMITS, "ur5": UR5_LIMITS}.get(key, {})
        if joint_limits is not None:
            base = cls(model, collision_model=collision, srdf=srdf, **sources, **_merge(published, limits))
            known = _urdf_joint_names(urdf) if urdf else [full.names[i] for i in range(1, full.njoints)]
            published = read_joint_limits(joint_limits, base, known, defaults=published)
        return cls(model, collision_model=collision, srdf=srdf, **sources, **_merge(published, limits))

    @classmethod
    def planar_2link(cls, **limits) -> "Robot":
        """The paper's §4 arm: two 0.2 m links, 0.25 kg point masses at the elbow and the end effector.

        Joints rotate about z; gravity is -9.81 m/s² along y, in the plane of motion (q = 0 points the arm
        along +x). Torque limits default to ``PLANAR_2LINK_TORQUE_LIMIT`` = (6.5, 3.5) N·m (the paper gives
        none; these reproduce its I_A); no velocity limit; joint positions in [-pi, pi].
        """
        model = pin.Model()
        model.name = "planar_2link"
        model.gravity.linear = np.array([0.0, -9.81, 0.0])
        zero = np.zeros((3, 3))
        j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
        model.appendBodyToJoint(j1, pin.Inertia(0.25, np.array([0.2, 0.0, 0.0]), zero), pin.SE3.Identity())
        j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0])), "joint2")
        model.appendBodyToJoint(j2, pin.Inertia(0.25, np.array([0.2, 0.0, 0.0]), zero), pin.SE3.Identity())
        model.addFrame(pin.Frame("elbow", j2, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
        model.addFrame(pin.Frame("ee", j2, 0, pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0])), pin.FrameType.OP_FRAME))
        model.lowerPositionLimit = np.full(2, -np.pi)
        model.upperPositionLimit = np.full(2, np.pi)
        model.effortLimit = np.array(PLANAR_2LINK_TORQUE_LIMIT)
        model.velocityLimit = np.full(2, np.inf)
        limits.setdefault("name", "planar_2link")
        limits.setdefault("ee_frame", "ee")
        return cls(model, **limits)

    # ----------------------------------------------------------------- limits
    def _limit(self, given, default, name: str, allow_inf: bool = False) -> np.ndarray:
        value = default if given is None else given
        if value is None:
            raise RobotError(f"robot {self.name!r}: {name} is required")
        try:
            arr = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise RobotError(f"robot {self.name!r}: {name} must be numeric, got {value!r}") from None
        if arr.size == 1:
            arr = np.full(self.dof, arr[0])
        if arr.shape != (self.dof,):
            raise RobotError(f"robot {self.name!r}: {name} must have {self.dof} entries, got {arr.size}")
        if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
            raise RobotError(f"robot {self.name!r}: {name} must be finite, got {arr.tolist()}")
        if np.any(arr <= 0):
            raise RobotError(f"robot {self.name!r}: {name} must be positive for every joint, got {arr.tolist()}")
        return arr

    def _bounds(self, bounds) -> tuple[np.ndarray, np.ndarray]:
        """Validated ``(lower, upper)`` torque bounds: finite, (dof,) each (or scalars), lower < upper."""
        try:
            lower, upper = bounds
            lower = np.array(lower, dtype=float).reshape(-1)
            upper = np.array(upper, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise RobotError(
                f"robot {self.name!r}: torque_bounds must be a pair (lower, upper) of numbers or "
                f"arrays of {self.dof}, got {bounds!r}"
            ) from None
        out = []
        for side, arr in (("lower", lower), ("upper", upper)):
            if arr.size == 1:
                arr = np.full(self.dof, arr[0])
            if arr.shape != (self.dof,):
                raise RobotError(
                    f"robot {self.name!r}: torque_bounds {side} must have {self.dof} entries, got {arr.size}"
                )
            if not np.all(np.isfinite(arr)):
                raise RobotError(f"robot {self.name!r}: torque_bounds {side} must be finite, got {arr.tolist()}")
            out.append(arr)
        bad = np.flatnonzero(out[0] >= out[1])
        if bad.size:
            j = int(bad[0])
            raise RobotError(
                f"robot {self.name!r}: torque_bounds need lower < upper for every joint; "
                f"{self.joint_names[j]} has [{out[0][j]:.6g}, {out[1][j]:.6g}]"
            )
        return out[0], out[1]

    def scaled_torque_bounds(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The torque bounds shrunk by ``margin`` toward the middle of each joint's interval.

        [lower, upper] -> [mid - (1 - margin) h, mid + (1 - margin) h] with mid = (lower + upper)/2 and
        h = (upper - lower)/2: symmetric bounds become ±(1 - margin) τmax (as every other limit is scaled);
        a bound that excludes zero (say [2, 10] N·m) shrinks inside itself ([2.4, 9.6] at margin 0.1) —
        scaling both ends by (1 - margin) would loosen its lower end. margin = 0 gives the bounds exactly.
        """
        lower, upper = self.torque_bounds
        if margin == 0.0:
            return lower, upper
        if self.torque_symmetric:  # the same arithmetic as always: ±(1 - margin) τmax
            tau = (1.0 - margin) * upper
            return -tau, tau
        half = 0.5 * (upper - lower)
        return lower + margin * half, upper - margin * half

    def torque_ratio(self, tau) -> np.ndarray:
        """|τ - mid| / h per sample and joint (mid, h: middle and half-width of [lower, upper]): <= 1 exactly
        when lower <= τ <= upper, 1 at a bound, 1 - margin at the bounds ``scaled_torque_bounds(margin)``.
        For symmetric bounds |τ| / τmax."""
        tau = np.asarray(tau, dtype=float)
        lower, upper = self.torque_bounds
        if self.torque_symmetric:
            return np.abs(tau) / upper
        return np.abs(tau - 0.5 * (lower + upper)) / (0.5 * (upper - lower))

    def torque_violation(self, tau) -> tuple[np.ndarray, np.ndarray]:
        """(below, above): lower - τ and τ - upper where positive (N·m), else 0, per sample and joint."""
        tau = np.asarray(tau, dtype=float)
        lower, upper = self.torque_bounds
        return np.maximum(lower - tau, 0.0), np.maximum(tau - upper, 0.0)

    def _scalar_limit(self, value, name: str) -> float | None:
        if value is None:
            return None
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise RobotError(f"robot {self.name!r}: {name} must be a number, got {value!r}") from None
        if not np.isfinite(v) or v <= 0:
            raise RobotError(f"robot {self.name!r}: {name} must be positive and finite, got {v}")
        return v

    def with_limits(self, **limits) -> "Robot":
        """A copy of this robot with some limits replaced (the model is shared, it is never mutated)."""
        kwargs = dict(
            name=self.name,
            torque_bounds=self.torque_bounds,
            velocity_limit=self.velocity_limit,
            acceleration_limit=self.acceleration_limit,
            jerk_limit=self.jerk_limit,
            energy_limit=self.energy_limit,
            ee_speed_limit=self.ee_speed_limit,
            ee_frame=self.ee_frame,
            position_lower=self.position_lower,
            position_upper=self.position_upper,
            collision_model=self.collision_model,
            srdf=self.srdf,
            collision_sources=self.collision_sources,
        )
        if "torque_limit" in limits and "torque_bounds" not in limits:
            kwargs.pop("torque_bounds")  # the short form replaces the bounds
        if "collision_model" in limits and "collision_sources" not in limits:
            kwargs["collision_sources"] = None  # another geometry: the files no longer describe it
        kwargs.update(limits)
        if kwargs.get("torque_limit") is not None and kwargs.get("torque_bounds") is not None:
            raise RobotError(f"robot {self.name!r}: give torque_limit or torque_bounds, not both")
        return Robot(self.model, **kwargs)

    def limit_params(self) -> dict:
        """Every limit as JSON-able lists (what a library stores; :func:`limits_from_params` reads it back)."""
        arr = lambda a: None if a is None else [float(v) for v in a]  # noqa: E731
        return {
            "torque_limit": arr(self.torque_limit),
            "torque_bounds": [arr(self.torque_bounds[0]), arr(self.torque_bounds[1])],
            "velocity_limit": arr(self.velocity_limit),
            "acceleration_limit": arr(self.acceleration_limit),
            "jerk_limit": arr(self.jerk_limit),
            "position_lower": arr(self.position_lower),
            "position_upper": arr(self.position_upper),
            "energy_limit": self.energy_limit,
            "ee_speed_limit": self.ee_speed_limit,
            "ee_frame": self.ee_frame,
        }

    @property
    def available_constraints(self) -> tuple[str, ...]:
        """Names of the constraints this robot has limits for (the default constraint selection)."""
        names = ["torque"]
        if np.any(np.isfinite(self.velocity_limit)):
            names.append("velocity")
        if self.acceleration_limit is not None:
            names.append("acceleration")
        if self.energy_limit is not None:
            names.append("energy")
        if self.ee_speed_limit is not None:
            names.append("ee_speed")
        return tuple(names)

    def identity(self) -> str:
        """A hash of the model's inertias and kinematics and of all limits (libraries are tied to it)."""
        h = hashlib.sha256()
        m = self.model
        for i in range(1, m.njoints):
            h.update(m.names[i].encode())
            h.update(np.asarray(m.jointPlacements[i].homogeneous).tobytes())
            h.update(np.asarray(m.inertias[i].toDynamicParameters()).tobytes())
        h.update(np.asarray(m.gravity.linear).tobytes())
        for arr in (
            self.torque_limit,
            self.velocity_limit,
            self.position_lower,
            self.position_upper,
            self.acceleration_limit if self.acceleration_limit is not None else np.zeros(0),
        ):
            h.update(np.ascontiguousarray(arr).tobytes())
        if not self.torque_symmetric:  # (symmetric robots keep the identities they always had)
            h.update(b"torque_bounds" + np.ascontiguousarray(self.torque_bounds[0]).tobytes())
        if self.jerk_limit is not None:
            h.update(b"jerk_limit" + np.ascontiguousarray(self.jerk_limit).tobytes())
        h.update(repr((self.energy_limit, self.ee_speed_limit, self.ee_frame)).encode())
        return h.hexdigest()[:16]

    # ----------------------------------------------------------------- collision geometry
    def collision_report(self) -> list[dict]:
        """Per collision geometry, how its load compares with its file (pathgraph/geometry/meshes.py):
        ``{link, geometry, kind, file, triangles_file, triangles_loaded, triangles_agree, rebuilt}`` (and the
        file's ``digest``, for meshes; ``triangles_agree``: the file's triangles the load has). ``rebuilt``: the
        loaded geometry differed from the file's and was built again from the independent read. A robot
        made from a GeometryModel without files reports each geometry with ``file`` None; [] without one."""
        if self.collision_sources is not None:
            return [dict(e) for e in self.collision_sources.report]
        if self.collision_model is None:
            return []
        return [
            {
                "link": self.model.frames[go.parentFrame].name,
                "geometry": go.name,
                "kind": type(go.geometry).__name__,
                "file": None,
                "triangles_file": None,
                "triangles_loaded": None,
                "triangles_agree": None,
                "rebuilt": False,
            }
            for go in self.collision_model.geometryObjects
        ]

    def collision_geometry(self) -> dict | None:
        """``{"digest", "reader", "rebuilt"}``: the digest of the collision geometry its files give (what
        libraries and swept-volume indexes store), the reader that read them, and the files whose pinocchio
        load differed and were rebuilt. None without a collision model."""
        src = self.collision_sources
        if src is not None:
            return {"digest": src.digest, "reader": src.reader, "rebuilt": src.rebuilt()}
        if self.collision_model is None:
            return None
        digest = self.__dict__["_derived"].get("geometry_digest")
        if digest is None:
            digest = self._derived["geometry_digest"] = geometry_digest(self.model, None, gmodel=self.collision_model)
        return {"digest": digest, "reader": "the GeometryModel given (no files)", "rebuilt": []}

    @property
    def spheres(self) -> "SphereModel":  # noqa: F821  (pathgraph.geometry.spheres, imported on first use)
        """The conservative sphere model of the collision geometry (:class:`pathgraph.geometry.spheres.SphereModel`,
        no padding): built from ``collision_model`` — the verified geometry — on first use, then kept."""
        got = self.__dict__["_derived"].get("spheres")
        if got is None:
            from pathgraph.geometry.spheres import SphereModel

            got = self._derived["spheres"] = SphereModel.of(self)
        return got

    def use_spheres(self, model) -> None:
        """Keep ``model`` — this robot's sphere model, made by :meth:`SphereModel.of` and stored (a library's
        sidecar, pathgraph/library/sidecar.py) — as :attr:`spheres`, unless one was made here already."""
        self.__dict__["_derived"].setdefault("spheres", model)

    # ----------------------------------------------------------------- batched dynamics
    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, gravity: bool = True) -> np.ndarray:
        """Inverse dynamics M(q) a + C(q, v) v (+ g(q) if ``gravity``) for rows of (n, dof) arrays, batched."""
        scratch = self._scratch  # this thread's
        model, data = (self.model, scratch.data) if gravity else (self._free, scratch.free_data)
        q = np.atleast_2d(q)
        n = q.shape[0]
        nthreads = threads()
        if n >= _PARALLEL_MIN_BATCH and nthreads > 1:
            pool = scratch.pools.get((gravity, nthreads))
            if pool is None:
                pool = scratch.pools[(gravity, nthreads)] = pin.ModelPool(model, nthreads)
            out = pin.rneaInParallel(
                nthreads,
                pool,
                np.asfortranarray(q.T),
                np.asfortranarray(np.atleast_2d(v).T),
                np.asfortranarray(np.atleast_2d(a).T),
            )
            return np.asarray(out).T
        out = np.empty((n, self.dof))
        v = np.atleast_2d(v)
        a = np.atleast_2d(a)
        for k in range(n):
            out[k] = pin.rnea(model, data, q[k], v[k], a[k])
        return out

    def frame_velocity(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Linear velocity (n, 3) of ``ee_frame`` in the world frame for rows of q and v."""
        q = np.atleast_2d(q)
        v = np.atleast_2d(v)
        out = np.empty((q.shape[0], 3))
        ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        data = self._scratch.data  # this thread's
        for k in range(q.shape[0]):
            pin.forwardKinematics(self.model, data, q[k], v[k])
            out[k] = pin.getFrameVelocity(self.model, data, self.ee_frame_id, ref).linear
        return out

    def frame_position(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Position (n, 3) of ``frame`` (default ``ee_frame``) for rows of q."""
        q = np.atleast_2d(q)
        if frame is not None and not (isinstance(frame, str) and self.model.existFrame(frame)):
            raise RobotError(f"robot {self.name!r} has no frame {frame!r}")
        fid = self.ee_frame_id if frame is None else int(self.model.getFrameId(frame))
        out = np.empty((q.shape[0], 3))
        data = self._scratch.data  # this thread's
        for k in range(q.shape[0]):
            pin.framesForwardKinematics(self.model, data, q[k])
            out[k] = data.oMf[fid].translation
        return out

    def check_configuration(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a (dof,) array, or a RobotError if it is malformed or outside the joint limits."""
        size = np.size(q) if isinstance(q, (list, tuple, np.ndarray)) else None
        if size is not None and size != self.dof:
            raise RobotError(f"{name} must have {self.dof} joint positions ({', '.join(self.joint_names)}), got {size}")
        q = finite_array(q, name, shape=(self.dof,), error=RobotError)
        bad = np.flatnonzero((q < self.position_lower - 1e-9) | (q > self.position_upper + 1e-9))
        if bad.size:
            j = bad[0]
            rad = np.radians(q)
            turn = int(np.argmax(np.abs(q)))
            hint = ""
            if abs(q[turn]) > 2 * np.pi:  # a turn or more: degrees, by the look of it
                inside = np.all((rad >= self.position_lower - 1e-9) & (rad <= self.position_upper + 1e-9))
                hint = (
                    "; radians? read as degrees every value would be within the limits: joint positions are radians"
                    if inside
                    else f"; radians? {name}[{turn}] = {q[turn]:.4g} is more than a full turn (2π): joint positions "
                    "are radians"
                )
            raise RobotError(
                f"{name}[{j}] = {q[j]:.4g} is outside the limits of {self.joint_names[j]} "
                f"[{self.position_lower[j]:.4g}, {self.position_upper[j]:.4g}]" + hint
            )
        return q

    # ----------------------------------------------------------------- pickling (Dask workers, child processes)
    def __getstate__(self):
        state = self.__dict__.copy()
        for key in _SCRATCH_KEYS:  # rebuilt by __setstate__ (a threading.local does not pickle)
            state.pop(key, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)  # (bypasses __setattr__: the state holds _frozen)
        self._init_scratch()

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, dof={self.dof}, constraints={self.available_constraints})"


def is_urdf_path(name) -> bool:
    """Whether a robot name is a URDF file's path (a path object, or a string ending in ``.urdf`` or holding a
    path separator) rather than an example-robot-data name: the one rule of :func:`robot_by_name`."""
    if isinstance(name, os.PathLike):
        return True
    return isinstance(name, str) and (name.endswith(".urdf") or os.path.sep in name)


def robot_by_name(
    name, *, srdf: str | os.PathLike | None = None, joint_limits: str | os.PathLike | None = None
) -> Robot:
    """The robot ``name`` names: a URDF file (:func:`is_urdf_path`; meshes looked up beside it, ``srdf`` its
    disabled collision pairs) or an example-robot-data robot (:meth:`Robot.from_example`, which brings its
    own SRDF). The one lookup of the CLI's ``--robot`` and of ``Library.open`` (a library stores the name).
    A RobotError (an InputError) names an unknown robot and lists the known ones."""
    if is_urdf_path(name):
        path = os.fspath(name)
        return Robot.from_urdf(
            path, srdf=srdf, package_dirs=[os.path.dirname(os.path.abspath(path))], joint_limits=joint_limits
        )
    if srdf is not None:
        raise RobotError(
            f"an SRDF (srdf, --srdf) goes with a URDF path as the robot; example robot {name!r} brings its own"
        )
    return Robot.from_example(name, joint_limits=joint_limits)


def limits_from_params(params: dict) -> dict:
    """Robot keywords of the limits stored in a library's parameters (Robot.limit_params).

    Libraries stored before the limits were (a ``torque_limit`` and a ``velocity_limit`` only) were built
    for robots without acceleration or jerk limits, with the loader's position limits: an absent
    acceleration/jerk key gives None (no such limit), absent positions keep the loader's."""
    out = {
        "velocity_limit": params["velocity_limit"],
        "acceleration_limit": params.get("acceleration_limit"),
        "jerk_limit": params.get("jerk_limit"),
    }
    if params.get("torque_bounds") is not None:
        out["torque_bounds"] = tuple(params["torque_bounds"])
    else:
        out["torque_limit"] = params["torque_limit"]
    for key in ("position_lower", "position_upper", "energy_limit", "ee_speed_limit", "ee_frame"):
        if params.get(key) is not None:
            out[key] = params[key]
    return out


def _example_models(loader_class) -> tuple:
    """(model, collision model, SRDF path, URDF path, model path) of an example-robot-data loader: what
    ``loader_class()`` builds, without its visual meshes (pinocchio reads them through assimp: 0.6 s of the
    Panda's 0.62 s, and nothing here draws them). A URDF robot without a free flyer or rotor parameters is
    built here exactly as ``RobotLoader.__init__`` builds it (the model, the collision geometry, every pair
    but the SRDF's disabled ones: tests/test_robot.py compares the two); any other runs the loader."""
    from os.path import join

    from example_robot_data.robots_loader import RobotLoader, getModelPath

    c = loader_class
    own = c.__init__ is not RobotLoader.__init__  # a loader that builds its robot its own way
    if own or not c.urdf_filename or c.sdf_filename or c.free_flyer or c.has_rotor_parameters:
        loader = c()
        w = loader.robot
        return w.model, w.collision_model, getattr(loader, "srdf_path", None), loader.df_path, loader.model_path
    relative = join(c.path, c.urdf_subpath, c.urdf_filename)
    model_path = c.model_path if c.model_path is not None else getModelPath(relative)
    urdf = join(model_path, relative)
    model = pin.buildModelFromUrdf(urdf)
    collision = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION, None, [join(model_path, "../..")])
    srdf = None
    if c.srdf_filename:
        srdf = join(model_path, c.path, c.srdf_subpath, c.srdf_filename)
        if pin.WITH_COLLISION:
            collision.addAllCollisionPairs()
            pin.removeCollisionPairs(model, collision, srdf, False)
    return model, collision, srdf, urdf, model_path


def _verified(model: pin.Model, collision: pin.GeometryModel, urdf: str, dirs) -> tuple[pin.GeometryModel, dict]:
    """pinocchio's collision model checked against the files (pathgraph/geometry/meshes.py): the model with
    every geometry that differs rebuilt from the independent read, and the Robot keywords of its sources."""
    collision, report = verified_collision_model(model, collision, urdf, dirs)
    sources = CollisionSources(urdf, tuple(str(d) for d in dirs), report, geometry_digest(model, urdf, dirs))
    return collision, {"collision_sources": sources}


def _merge(defaults: dict, given: dict) -> dict:
    """Robot keywords ``given`` over ``defaults``; either torque form given replaces both default forms."""
    out = dict(defaults)
    if "torque_limit" in given or "torque_bounds" in given:
        out.pop("torque_limit", None)
        out.pop("torque_bounds", None)
    out.update(given)
    return out


def _urdf_joint_names(urdf) -> list[str]:
    """Names of every ``<joint>`` of a URDF file (fixed ones included); [] if it cannot be parsed."""
    return list(urdf_joint_types(urdf))


def urdf_joint_types(urdf) -> dict[str, str]:
    """``{name: type}`` of every ``<joint>`` of a URDF file ("revolute", "fixed", ...); {} if it cannot be parsed."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(str(urdf)).getroot()
    except (ET.ParseError, OSError):
        return {}
    return {j.get("name"): j.get("type", "") for j in root.iter("joint") if j.get("name")}
