"""The robot: an immutable pinocchio model with its limits (pinocchio's Model, not its Data)."""
from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path as _FsPath

import numpy as np
import pinocchio as pin

from ._validate import finite_array
from .errors import RobotError

#: Torque limits of the paper's planar arm (N·m). The paper gives none; with these, the slice of path A's
#: reach-avoid set (arriving at rest) at its switch point s = 0.5 is [0, 5.78] 1/s against the paper's
#: printed I_A = [0, 5.75]. Gravity alone needs at most 1.47 and 0.49 N·m.
PLANAR_2LINK_TORQUE_LIMIT = (6.5, 3.5)

_THREADS = max(1, min(os.cpu_count() or 1, 8))


def set_threads(n: int) -> None:
    """Threads of the batched rnea (pinocchio's rneaInParallel); 1 in worker processes that share cores."""
    global _THREADS
    _THREADS = max(1, int(n))
_PARALLEL_MIN_BATCH = 8     # rneaInParallel beats a Python loop from ~8 rows (measured)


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
    """

    def __init__(self, model: pin.Model, *, name: str = "robot",
                 torque_limit=None, velocity_limit=None, acceleration_limit=None,
                 jerk_limit=None, torque_bounds=None,
                 energy_limit: float | None = None, ee_speed_limit: float | None = None,
                 ee_frame: str | None = None, position_lower=None, position_upper=None,
                 collision_model: pin.GeometryModel | None = None, srdf: str | None = None):
        if not isinstance(model, pin.Model):
            raise RobotError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        if model.nq != model.nv or model.nv == 0:
            raise RobotError(f"robot {name!r}: only revolute/prismatic joints are supported "
                             f"(nq = {model.nq}, nv = {model.nv})")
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
        self.velocity_limit = self._limit(velocity_limit, model.velocityLimit, "velocity_limit",
                                          allow_inf=True)
        self.acceleration_limit = (None if acceleration_limit is None
                                   else self._limit(acceleration_limit, None, "acceleration_limit"))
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
            raise RobotError(f"inconsistent position limits: lower {self.position_lower} > upper "
                             f"{self.position_upper}")
        self.collision_model = collision_model
        self.srdf = srdf
        for arr in (self.torque_limit, *self.torque_bounds, self.velocity_limit, self.position_lower,
                    self.position_upper, self.acceleration_limit, self.jerk_limit):
            if arr is not None:
                arr.setflags(write=False)
        self._init_scratch()

    def _init_scratch(self) -> None:
        """Per-robot scratch (pinocchio Data, pools); the model without gravity gives M and C exactly."""
        self._lock = threading.Lock()
        self._data = self.model.createData()
        self._free = self.model.copy()
        self._free.gravity.linear = np.zeros(3)
        self._free_data = self._free.createData()
        self._pools = {}

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_urdf(cls, urdf: str | os.PathLike, srdf: str | os.PathLike | None = None,
                  package_dirs=None, **limits) -> "Robot":
        """Load a URDF file (limits from its ``<limit>`` tags unless given in ``limits``)."""
        if not isinstance(urdf, (str, os.PathLike)):
            raise RobotError(f"urdf must be a file path, got {urdf!r}")
        path = _FsPath(urdf)
        if not path.is_file():
            raise RobotError(f"URDF file not found: {urdf}")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pinocchio raises bare ValueError/RuntimeError
            raise RobotError(f"cannot read URDF {urdf}: {str(exc).splitlines()[0] if str(exc) else exc}") from None
        collision = None
        if package_dirs is not None or srdf is not None:
            dirs = [str(d) for d in (package_dirs or [path.parent])]
            try:
                collision = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.COLLISION, None, dirs)
            except Exception as exc:
                raise RobotError(f"cannot load collision meshes of {urdf}: {exc}") from None
        if srdf is not None and not _FsPath(srdf).is_file():
            raise RobotError(f"SRDF file not found: {srdf}")
        limits.setdefault("name", path.stem)
        return cls(model, collision_model=collision, srdf=None if srdf is None else str(srdf), **limits)

    @classmethod
    def from_example(cls, name: str, **limits) -> "Robot":
        """A robot of example-robot-data: ``"panda"`` (7 arm joints, fingers locked) or ``"ur5"`` (and others)."""
        try:
            import example_robot_data as erd
        except ImportError:  # pragma: no cover - a dependency
            raise RobotError("example-robot-data-loaders is not installed") from None
        key = str(name).lower()
        try:
            wrapper = erd.load(key)
        except Exception:
            raise RobotError(f"unknown robot {name!r}: not an example-robot-data name (try 'panda', 'ur5')") from None
        model, collision = wrapper.model, wrapper.collision_model
        if key == "panda":
            fingers = [model.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
            q0 = pin.neutral(model)
            model, (collision,) = pin.buildReducedModel(model, [collision], fingers, q0)
            limits.setdefault("ee_frame", "panda_hand_tcp" if model.existFrame("panda_hand_tcp") else "panda_hand")
        elif key.startswith("ur"):
            limits.setdefault("ee_frame", "tool0")
        srdf = _example_srdf(key)
        limits.setdefault("name", key)
        return cls(model, collision_model=collision, srdf=srdf, **limits)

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
        model.addFrame(pin.Frame("ee", j2, 0, pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0])),
                                 pin.FrameType.OP_FRAME))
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
            raise RobotError(f"robot {self.name!r}: torque_bounds must be a pair (lower, upper) of numbers or "
                             f"arrays of {self.dof}, got {bounds!r}") from None
        out = []
        for side, arr in (("lower", lower), ("upper", upper)):
            if arr.size == 1:
                arr = np.full(self.dof, arr[0])
            if arr.shape != (self.dof,):
                raise RobotError(f"robot {self.name!r}: torque_bounds {side} must have {self.dof} entries, "
                                 f"got {arr.size}")
            if not np.all(np.isfinite(arr)):
                raise RobotError(f"robot {self.name!r}: torque_bounds {side} must be finite, got {arr.tolist()}")
            out.append(arr)
        bad = np.flatnonzero(out[0] >= out[1])
        if bad.size:
            j = int(bad[0])
            raise RobotError(f"robot {self.name!r}: torque_bounds need lower < upper for every joint; "
                             f"{self.joint_names[j]} has [{out[0][j]:.6g}, {out[1][j]:.6g}]")
        return out[0], out[1]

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
        kwargs = dict(name=self.name, torque_bounds=self.torque_bounds, velocity_limit=self.velocity_limit,
                      acceleration_limit=self.acceleration_limit, jerk_limit=self.jerk_limit,
                      energy_limit=self.energy_limit,
                      ee_speed_limit=self.ee_speed_limit, ee_frame=self.ee_frame,
                      position_lower=self.position_lower, position_upper=self.position_upper,
                      collision_model=self.collision_model, srdf=self.srdf)
        if "torque_limit" in limits and "torque_bounds" not in limits:
            kwargs.pop("torque_bounds")       # the short form replaces the bounds
        kwargs.update(limits)
        if kwargs.get("torque_limit") is not None and kwargs.get("torque_bounds") is not None:
            raise RobotError(f"robot {self.name!r}: give torque_limit or torque_bounds, not both")
        return Robot(self.model, **kwargs)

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
        for arr in (self.torque_limit, self.velocity_limit, self.position_lower, self.position_upper,
                    self.acceleration_limit if self.acceleration_limit is not None else np.zeros(0)):
            h.update(np.ascontiguousarray(arr).tobytes())
        if not self.torque_symmetric:         # (symmetric robots keep the identities they always had)
            h.update(b"torque_bounds" + np.ascontiguousarray(self.torque_bounds[0]).tobytes())
        if self.jerk_limit is not None:
            h.update(b"jerk_limit" + np.ascontiguousarray(self.jerk_limit).tobytes())
        h.update(repr((self.energy_limit, self.ee_speed_limit, self.ee_frame)).encode())
        return h.hexdigest()[:16]

    # ----------------------------------------------------------------- batched dynamics
    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, gravity: bool = True) -> np.ndarray:
        """Inverse dynamics M(q) a + C(q, v) v (+ g(q) if ``gravity``) for rows of (n, dof) arrays, batched."""
        model, data = (self.model, self._data) if gravity else (self._free, self._free_data)
        q = np.atleast_2d(q)
        n = q.shape[0]
        if n >= _PARALLEL_MIN_BATCH and _THREADS > 1:
            with self._lock:
                pool = self._pools.get((gravity, _THREADS))
                if pool is None:
                    pool = self._pools[(gravity, _THREADS)] = pin.ModelPool(model, _THREADS)
                out = pin.rneaInParallel(_THREADS, pool, np.asfortranarray(q.T),
                                         np.asfortranarray(np.atleast_2d(v).T),
                                         np.asfortranarray(np.atleast_2d(a).T))
            return np.asarray(out).T
        out = np.empty((n, self.dof))
        v = np.atleast_2d(v)
        a = np.atleast_2d(a)
        with self._lock:
            for k in range(n):
                out[k] = pin.rnea(model, data, q[k], v[k], a[k])
        return out

    def frame_velocity(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Linear velocity (n, 3) of ``ee_frame`` in the world frame for rows of q and v."""
        q = np.atleast_2d(q)
        v = np.atleast_2d(v)
        out = np.empty((q.shape[0], 3))
        ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        with self._lock:
            for k in range(q.shape[0]):
                pin.forwardKinematics(self.model, self._data, q[k], v[k])
                out[k] = pin.getFrameVelocity(self.model, self._data, self.ee_frame_id, ref).linear
        return out

    def frame_position(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Position (n, 3) of ``frame`` (default ``ee_frame``) for rows of q."""
        q = np.atleast_2d(q)
        if frame is not None and not (isinstance(frame, str) and self.model.existFrame(frame)):
            raise RobotError(f"robot {self.name!r} has no frame {frame!r}")
        fid = self.ee_frame_id if frame is None else int(self.model.getFrameId(frame))
        out = np.empty((q.shape[0], 3))
        with self._lock:
            for k in range(q.shape[0]):
                pin.framesForwardKinematics(self.model, self._data, q[k])
                out[k] = self._data.oMf[fid].translation
        return out

    def check_configuration(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a (dof,) array, or a RobotError if it is malformed or outside the joint limits."""
        size = np.size(q) if isinstance(q, (list, tuple, np.ndarray)) else None
        if size is not None and size != self.dof:
            raise RobotError(f"{name} must have {self.dof} joint positions ({', '.join(self.joint_names)}), "
                             f"got {size}")
        q = finite_array(q, name, shape=(self.dof,), error=RobotError)
        bad = np.flatnonzero((q < self.position_lower - 1e-9) | (q > self.position_upper + 1e-9))
        if bad.size:
            j = bad[0]
            raise RobotError(f"{name}[{j}] = {q[j]:.4g} is outside the limits of {self.joint_names[j]} "
                             f"[{self.position_lower[j]:.4g}, {self.position_upper[j]:.4g}]")
        return q

    # ----------------------------------------------------------------- pickling (Dask workers)
    def __getstate__(self):
        state = self.__dict__.copy()
        for key in ("_lock", "_pools", "_data", "_free", "_free_data"):
            state.pop(key)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._init_scratch()

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, dof={self.dof}, constraints={self.available_constraints})"


def _example_srdf(key: str) -> str | None:
    """Path of the SRDF that example-robot-data ships for ``key``, if any."""
    import example_robot_data as erd
    try:
        loader = erd.ROBOTS[key]()
        path = getattr(loader, "srdf_path", None)
    except Exception:
        return None
    return str(path) if path and _FsPath(path).is_file() else None
