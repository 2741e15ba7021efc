"""Inverse kinematics: joint configurations that put a frame of the robot at a given pose.

:func:`solve_ik` runs a damped least-squares (Levenberg-Marquardt) iteration on the SE(3) error of the
frame, as in pinocchio's inverse-kinematics example: with ``oMf(q)`` the frame's placement and ``oMd``
the target, the error is ``e(q) = log6(oMf(q)^-1 oMd)`` (6-vector, linear part in metres, angular part
in radians, in the frame's LOCAL coordinates), its Jacobian is ``-Jlog6(oMd^-1 oMf) J_LOCAL(q)``, and
each step solves ``(J^T J + lambda I) dq = J^T e`` with the error-dependent damping
``lambda = 0.05 |e|^2 + 1e-4`` (after Sugihara 2011: Gauss-Newton near the solution, more damped far
from it; no line search). Every step is clamped into the joint limits; a joint at a limit that the step
pushes outwards is frozen for that step (its column of J removed) so the other joints still make
progress.

Seeds run as one batch: pinocchio evaluates the kinematics seed by seed (a few microseconds each) and
numpy solves the damping systems of all active seeds at once. A seed stops when its frame is within
``tol_position`` (m, Euclidean) and ``tol_rotation`` (rad, angle of the relative rotation) of the pose,
when it stalls (no 1 % improvement in 12 iterations, a local minimum or a joint-limit corner), or after
``max_iter`` iterations.

Seeds and the choice of solution
--------------------------------
The seeds are the given ones (e.g. the current configuration; clamped into the limits), or, if none
are given, the middle of the joint ranges; then random configurations, uniform in the joint limits
(a joint whose range is wider than 2 pi is sampled within pi of the middle of its range), from a local
``numpy.random.default_rng(rng_seed)`` - reproducible and thread-safe. :func:`solve_ik` tries the given
seeds first and returns the collision-free solution closest (Euclidean, in joint space) to the first
seed if they give one; only otherwise does it run the random seeds (up to ``n_seeds`` seeds in all)
and return, of all solutions found, the collision-free one closest to the first seed. Revolute joints
whose range exceeds 2 pi are shifted by multiples of 2 pi towards the first seed, within the limits.

Threads: every call creates its own pinocchio Data, so calls may run in parallel on one Robot. A
collision checker is *not* thread-safe: pass one per thread (``checker.copy()``).
"""

from __future__ import annotations

import math
import numbers
import threading
import weakref
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import pinocchio as pin

from pathgraph import _validate
from pathgraph._validate import finite_number, positive_int, positive_number
from pathgraph.errors import InfeasibleError, InputError, RobotError
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.scene import canonical_sign, check_quaternion_norm, quaternion_matrix

__all__ = ["Pose", "solve_ik", "solve_ik_all", "frame_pose", "pose_error"]

_POSE_KEYS = ("frame", "position", "quaternion", "orientation")
_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_TWO_PI = 2.0 * math.pi
_DAMPING_GAIN = 0.05  # lambda = gain |e|^2 + bias (Sugihara's E = |e|^2 / 2 weighted by 0.1)
_DAMPING_BIAS = 1e-4  # Sugihara's w-bar: keeps J^T J + lambda I regular at singularities
_STALL_WINDOW = 12  # iterations without a 1 % drop of |e| that stop a seed
_STALL_RATIO = 0.99
_DISTINCT_TOL = 1e-2  # rad (or m): solutions closer than this in every joint are one solution
_LIMIT_EPS = 1e-12


# --------------------------------------------------------------------------- poses
def _pose_vector(value, n: int, what: str, doc: str) -> np.ndarray:
    """``value`` as a finite float array of ``n`` entries, or an InputError naming ``what``."""
    if isinstance(value, np.ndarray):
        if value.ndim != 1 or value.size != n:
            raise InputError(f"{what} must have {n} entries {doc}, got an array of shape {value.shape}")
        if value.dtype.kind not in "biuf":
            raise InputError(f"{what} must be {n} numbers {doc}, got {value.tolist()!r}")
        items = value.tolist()
    else:
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
            raise InputError(f"{what} must be a list of {n} numbers {doc}, got {value!r}")
        items = list(value)
        if len(items) != n:
            raise InputError(f"{what} must have {n} entries {doc}, got {len(items)}: {items!r}")
    out = np.empty(n)
    for i, v in enumerate(items):
        if isinstance(v, bool) or not isinstance(v, (numbers.Real, str)):
            raise InputError(f"{what}[{i}] must be a number, got {v!r}")
        out[i] = finite_number(v, f"{what}[{i}]")
    return out


@dataclass(frozen=True, eq=False)
class Pose:
    """A target pose of one frame of the robot, in the robot base (world) frame.

    Attributes
    ----------
    frame : str or None
        Name of the robot frame to place (None: the robot's ``ee_frame``).
    position : ndarray (3,)
        Position [x, y, z] in metres (read-only).
    quaternion : ndarray (4,)
        Unit quaternion [x, y, z, w] (read-only; normalised on construction, any non-zero one is
        accepted; q and -q are the same orientation and compare equal).
    """

    frame: str | None
    position: np.ndarray
    quaternion: np.ndarray

    def __post_init__(self):
        if self.frame is not None and not isinstance(self.frame, str):
            raise InputError(f"pose frame must be a frame name (string), got {self.frame!r}")
        position = _pose_vector(self.position, 3, "pose position", "[x, y, z]")
        quat = _pose_vector(self.quaternion, 4, "pose quaternion", "[x, y, z, w]")
        quat = quat / check_quaternion_norm(float(np.linalg.norm(quat)), quat.tolist(), "pose quaternion")
        position.setflags(write=False)
        quat.setflags(write=False)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "quaternion", quat)

    # ------------------------------------------------------------- conversions
    @classmethod
    def from_dict(cls, data, *, frame: str | None = None) -> "Pose":
        """A pose from ``{"frame"?: str, "position": [x, y, z], "quaternion" | "orientation": [x, y, z, w]}``.

        ``frame`` is the default when the mapping has no ``"frame"`` (None: the robot's ee_frame).
        Unknown keys, a missing position or orientation, or both "quaternion" and "orientation" are
        InputErrors, as are non-numeric, non-finite or wrongly sized vectors and a zero quaternion.
        """
        if isinstance(data, Pose):
            return data
        if not isinstance(data, Mapping):
            raise InputError(
                f"pose must be a mapping with 'position' [x, y, z] and 'quaternion' "
                f"[x, y, z, w], got {type(data).__name__}: {data!r}"
            )
        unknown = [k for k in data if k not in _POSE_KEYS]
        if unknown:
            raise InputError(
                f"pose has unknown key(s) {', '.join(repr(k) for k in unknown)} "
                f"(expected 'frame', 'position', 'quaternion' or 'orientation')"
            )
        if "position" not in data:
            raise InputError("pose needs a 'position' [x, y, z]")
        if "quaternion" in data and "orientation" in data:
            raise InputError("pose gives both 'quaternion' and 'orientation': give one")
        key = "quaternion" if "quaternion" in data else "orientation"
        if key not in data:
            raise InputError("pose needs a 'quaternion' [x, y, z, w] (or 'orientation')")
        return cls(data.get("frame", frame), data["position"], data[key])

    @classmethod
    def from_se3(cls, placement: pin.SE3, frame: str | None = None) -> "Pose":
        """The pose of a pinocchio SE3 placement (e.g. ``data.oMf[i]``)."""
        if not isinstance(placement, pin.SE3):
            raise InputError(f"placement must be a pinocchio SE3, got {type(placement).__name__}")
        xyzquat = np.asarray(pin.SE3ToXYZQUAT(placement), dtype=float)
        return cls(frame, xyzquat[:3], xyzquat[3:])

    def to_se3(self) -> pin.SE3:
        """The pose as a pinocchio SE3 (rotation from the quaternion, translation = position)."""
        return pin.SE3(quaternion_matrix(self.quaternion), np.array(self.position))

    def to_dict(self) -> dict:
        out = {"position": self.position.tolist(), "quaternion": self.quaternion.tolist()}
        if self.frame is not None:
            out = {"frame": self.frame, **out}
        return out

    def with_frame(self, frame: str | None) -> "Pose":
        return Pose(frame, self.position, self.quaternion)

    # ------------------------------------------------------------- equality
    def __eq__(self, other) -> bool:
        if not isinstance(other, Pose):
            return NotImplemented
        return (
            self.frame == other.frame
            and np.array_equal(self.position, other.position)
            and canonical_sign(self.quaternion) == canonical_sign(other.quaternion)
        )

    def __hash__(self) -> int:
        return hash((self.frame, tuple(self.position.tolist()), canonical_sign(self.quaternion)))

    def __repr__(self) -> str:
        p = ", ".join(f"{v:.6g}" for v in self.position)
        q = ", ".join(f"{v:.6g}" for v in self.quaternion)
        return f"Pose(frame={self.frame!r}, position=[{p}], quaternion=[{q}])"


# --------------------------------------------------------------------------- helpers
def _frame_id(robot: Robot, frame: str | None) -> tuple[str, int]:
    if frame is None:
        return robot.ee_frame, robot.ee_frame_id
    if not isinstance(frame, str) or not robot.model.existFrame(frame):
        raise RobotError(f"robot {robot.name!r} has no frame {frame!r}")
    return frame, int(robot.model.getFrameId(frame))


def _as_pose(pose) -> Pose:
    if isinstance(pose, Pose):
        return pose
    if isinstance(pose, Mapping):
        return Pose.from_dict(pose)
    raise InputError(
        "pose must be a pathgraph.geometry.ik.Pose or a mapping with 'position' and 'quaternion', "
        f"got {type(pose).__name__}"
    )


def frame_pose(robot: Robot, q, frame: str | None = None) -> Pose:
    """The pose of ``frame`` (default the robot's ee_frame) at configuration ``q`` (forward kinematics)."""
    _validate.robot(robot)
    name, fid = _frame_id(robot, frame)
    q = robot.check_configuration(q)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return Pose.from_se3(data.oMf[fid], name)


def pose_error(robot: Robot, q, pose) -> tuple[float, float]:
    """(position error in m, rotation error in rad) of ``pose.frame`` at ``q`` with respect to ``pose``."""
    _validate.robot(robot)
    pose = _as_pose(pose)
    _, fid = _frame_id(robot, pose.frame)
    q = robot.check_configuration(q)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    iMd = data.oMf[fid].actInv(pose.to_se3())
    return float(np.linalg.norm(iMd.translation)), float(np.linalg.norm(pin.log3(iMd.rotation)))


def _seed_box(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Sampling box of random seeds: the joint limits, at most 2 pi wide, centred in the range."""
    lo, hi = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
    finite_lo, finite_hi = np.isfinite(lo), np.isfinite(hi)
    mid = np.where(
        finite_lo & finite_hi,
        0.5 * (lo + hi),
        np.where(finite_lo, lo + math.pi, np.where(finite_hi, hi - math.pi, 0.0)),
    )
    return np.maximum(lo, mid - math.pi), np.minimum(hi, mid + math.pi)


_LIMITS_CACHE: "weakref.WeakKeyDictionary[Robot, tuple]" = weakref.WeakKeyDictionary()
_LIMITS_LOCK = threading.Lock()


def _limits(robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, seed box lower, seed box upper, wrapping joints) of a robot, cached per robot."""
    with _LIMITS_LOCK:
        cached = _LIMITS_CACHE.get(robot)
    if cached is not None and cached[0] is robot.position_lower and cached[1] is robot.position_upper:
        return cached[2]
    lo = np.asarray(robot.position_lower, dtype=float)
    hi = np.asarray(robot.position_upper, dtype=float)
    box_lo, box_hi = _seed_box(robot)
    wrap = _revolute_mask(robot) & ((hi - lo) > _TWO_PI)
    value = (lo, hi, box_lo, box_hi, wrap)
    for arr in value:
        arr.setflags(write=False)
    with _LIMITS_LOCK:
        _LIMITS_CACHE[robot] = (robot.position_lower, robot.position_upper, value)
    return value


def _revolute_mask(robot: Robot) -> np.ndarray:
    model = robot.model
    mask = np.zeros(robot.dof, dtype=bool)
    for j in range(1, model.njoints):
        if model.joints[j].shortname() in _REVOLUTE and model.joints[j].nq == 1:
            mask[model.joints[j].idx_q] = True
    return mask


def _wrap_towards(Q: np.ndarray, ref: np.ndarray, lo: np.ndarray, hi: np.ndarray, wrap: np.ndarray) -> np.ndarray:
    """Rows of Q with each wrapping (revolute, range > 2 pi) joint shifted by 2 pi k towards ref, in limits."""
    if not wrap.any():
        return Q
    Q = Q.copy()
    cols = np.flatnonzero(wrap)
    q = Q[:, cols]
    shifted = q + _TWO_PI * np.round((ref[cols] - q) / _TWO_PI)
    ok = (shifted >= lo[cols]) & (shifted <= hi[cols])
    Q[:, cols] = np.where(ok, shifted, q)
    return Q


# --------------------------------------------------------------------------- the solver
class _Result:
    """Output of one batch: final configurations, convergence flags and errors per seed."""

    def __init__(self, Q, converged, position_error, rotation_error):
        self.Q = Q
        self.converged = converged
        self.position_error = position_error
        self.rotation_error = rotation_error


def _solve_batch(
    model: pin.Model,
    data: pin.Data,
    fid: int,
    target: pin.SE3,
    Q0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol_p: float,
    tol_r: float,
    max_iter: int,
) -> _Result:
    """Damped least squares from every row of Q0 (in the limits) at once; see the module doc."""
    k, n = Q0.shape
    Q = Q0.copy()
    E = np.empty((k, 6))  # log6 error per seed
    P = np.empty((k, 3))  # position error vector (target in the frame's coordinates)
    JL = np.empty((k, 6, 6))  # Jlog6 per seed
    JF = np.empty((k, 6, n))  # frame Jacobian (LOCAL) per seed
    converged = np.zeros(k, dtype=bool)
    best = np.full(k, np.inf)  # best |e| so far and the iteration it was reached
    best_it = np.zeros(k, dtype=int)
    active = np.arange(k)
    eye = np.eye(n)
    lo_eps, hi_eps = lo + _LIMIT_EPS, hi - _LIMIT_EPS
    local = pin.ReferenceFrame.LOCAL
    computeJointJacobians, updateFramePlacement = pin.computeJointJacobians, pin.updateFramePlacement
    getFrameJacobian, log6, Jlog6 = pin.getFrameJacobian, pin.log6, pin.Jlog6
    oMf = data.oMf
    for it in range(max_iter + 1):
        for i in active.tolist():
            computeJointJacobians(model, data, Q[i])
            updateFramePlacement(model, data, fid)
            iMd = oMf[fid].actInv(target)
            E[i] = log6(iMd).vector
            P[i] = iMd.translation
            JL[i] = Jlog6(iMd.inverse())
            JF[i] = getFrameJacobian(model, data, fid, local)
        e = E[active]
        p = P[active]
        sq_rot = np.einsum("ij,ij->i", e[:, 3:], e[:, 3:])
        done = (np.einsum("ij,ij->i", p, p) <= tol_p * tol_p) & (sq_rot <= tol_r * tol_r)
        sq = np.einsum("ij,ij->i", e, e)
        improved = sq < (_STALL_RATIO * _STALL_RATIO) * best[active]
        best_it[active[improved]] = it
        best[active[improved]] = sq[improved]
        keep = ~(done | ((it - best_it[active]) >= _STALL_WINDOW))
        if done.any():
            converged[active[done]] = True
        if not keep.all():
            active, e, sq = active[keep], e[keep], sq[keep]
        if active.size == 0 or it == max_iter:
            break
        Ja = JL[active] @ JF[active]  # -de/dq
        q = Q[active]
        lam = (_DAMPING_GAIN * sq + _DAMPING_BIAS)[:, None, None] * eye
        JT = Ja.transpose(0, 2, 1)
        dq = np.linalg.solve(JT @ Ja + lam, JT @ e[..., None])[..., 0]
        qn = q + dq
        if ((qn < lo) | (qn > hi)).any():
            # joints at a limit that the step pushes outwards are frozen for this step
            blocked = ((q <= lo_eps) & (dq < 0)) | ((q >= hi_eps) & (dq > 0))
            if blocked.any():
                rows = np.flatnonzero(blocked.any(axis=1))
                free = ~blocked[rows]
                Jb = Ja[rows] * free[:, None, :]
                JbT = Jb.transpose(0, 2, 1)
                dq[rows] = np.linalg.solve(JbT @ Jb + lam[rows], JbT @ e[rows, :, None])[..., 0] * free
                qn = q + dq
            qn = np.minimum(np.maximum(qn, lo), hi)
        Q[active] = qn
    # errors of every seed at its last evaluated configuration (for the report of the closest one)
    rerr = np.sqrt(np.einsum("ij,ij->i", E[:, 3:], E[:, 3:]))
    return _Result(Q, converged, np.sqrt(np.einsum("ij,ij->i", P, P)), rerr)


class _Problem:
    """Validated arguments shared by :func:`solve_ik` and :func:`solve_ik_all`."""

    def __init__(self, robot, pose, seeds, n_seeds, checker, tol_position, tol_rotation, max_iter, rng_seed):
        _validate.robot(robot)
        self.robot = robot
        self.pose = _as_pose(pose)
        self.frame, self.fid = _frame_id(robot, self.pose.frame)
        self.n_seeds = positive_int(n_seeds, "n_seeds")
        self.tol_p = positive_number(tol_position, "tol_position")
        self.tol_r = positive_number(tol_rotation, "tol_rotation")
        self.max_iter = positive_int(max_iter, "max_iter")
        if checker is not None:
            if not callable(getattr(checker, "is_valid", None)):
                raise InputError(
                    f"checker must have an is_valid(q) method (see pathgraph.make_checker), "
                    f"got {type(checker).__name__}"
                )
            dof = getattr(checker, "dof", robot.dof)
            if dof != robot.dof:
                raise InputError(f"checker is for a robot with {dof} joints, the robot has {robot.dof}")
        self.checker = checker
        if isinstance(rng_seed, bool) or not (
            rng_seed is None or isinstance(rng_seed, (numbers.Integral, np.random.Generator))
        ):
            raise InputError(f"rng_seed must be an integer, a numpy Generator or None, got {rng_seed!r}")
        self.rng_seed = rng_seed
        self.lo, self.hi, self.box_lo, self.box_hi, self.wrap = _limits(robot)
        self.given = self._seeds(seeds)
        self.ref = self.given[0]
        self.target = self.pose.to_se3()
        self.model = robot.model
        self.data = robot.model.createData()  # per call: thread-safe on a shared Robot
        self.tried = 0
        self.results: list[_Result] = []

    def _seeds(self, seeds) -> np.ndarray:
        dof = self.robot.dof
        if seeds is None:
            return (0.5 * (self.box_lo + self.box_hi))[None, :]
        try:
            S = np.asarray(seeds, dtype=float)
        except (TypeError, ValueError):
            raise InputError(
                f"seeds must be a configuration ({dof} numbers) or a list of them, got {seeds!r}"
            ) from None
        if S.ndim == 1:
            S = S[None, :]
        if S.ndim != 2 or S.shape[1] != dof or S.shape[0] == 0:
            raise InputError(
                f"seeds must be a configuration ({dof} numbers) or an array (k, {dof}), got shape {S.shape}"
            )
        if not np.all(np.isfinite(S)):
            raise InputError("seeds must be finite")
        return np.clip(S, self.lo, self.hi)

    def run(self, Q0: np.ndarray) -> _Result:
        res = _solve_batch(
            self.model, self.data, self.fid, self.target, Q0, self.lo, self.hi, self.tol_p, self.tol_r, self.max_iter
        )
        res.Q = _wrap_towards(res.Q, self.ref, self.lo, self.hi, self.wrap)
        self.tried += Q0.shape[0]
        self.results.append(res)
        return res

    def random_seeds(self, count: int) -> np.ndarray:
        rng = self.rng_seed if isinstance(self.rng_seed, np.random.Generator) else np.random.default_rng(self.rng_seed)
        return rng.uniform(self.box_lo, self.box_hi, size=(count, self.robot.dof))

    def solutions(self, start: int = 0) -> np.ndarray:
        """Converged configurations of the batches from ``start`` on, closest to the first seed first."""
        Q = [r.Q[r.converged] for r in self.results[start:]]
        Q = np.concatenate(Q) if Q else np.zeros((0, self.robot.dof))
        order = np.argsort(np.linalg.norm(Q - self.ref, axis=1), kind="stable")
        return Q[order]

    def valid(self, q: np.ndarray) -> bool:
        return self.checker is None or bool(self.checker.is_valid(np.ascontiguousarray(q)))

    def infeasible(self, n_invalid: int) -> InfeasibleError:
        perr = np.concatenate([r.position_error for r in self.results])
        rerr = np.concatenate([r.rotation_error for r in self.results])
        Q = np.concatenate([r.Q for r in self.results])
        j = int(np.argmin(perr / self.tol_p + rerr / self.tol_r))
        pos = ", ".join(f"{v:.4g}" for v in self.pose.position)
        quat = ", ".join(f"{v:.4g}" for v in self.pose.quaternion)
        msg = (
            f"end-effector pose of {self.frame!r} (position [{pos}], quaternion [{quat}]) unreachable: "
            f"no collision-free IK solution from {self.tried} seeds (closest: position error "
            f"{perr[j]:.3g} m, rotation error {rerr[j]:.3g} rad"
        )
        if n_invalid:
            msg += f"; {n_invalid} solution(s) found were in collision or invalid"
        err = InfeasibleError(msg + ")")
        err.closest = Q[j].copy()
        err.position_error, err.rotation_error = float(perr[j]), float(rerr[j])
        return err


def solve_ik(
    robot: Robot,
    pose,
    seeds=None,
    n_seeds: int = 16,
    checker=None,
    tol_position: float = 1e-4,
    tol_rotation: float = 1e-3,
    max_iter: int = 200,
    rng_seed=0,
) -> np.ndarray:
    """A joint configuration (dof,) that places ``pose.frame`` at ``pose``, within the joint limits.

    Parameters
    ----------
    robot : Robot
    pose : Pose or mapping
        The target (a mapping goes through :meth:`Pose.from_dict`); ``pose.frame`` None means the
        robot's ``ee_frame``.
    seeds : array (dof,) or (k, dof), optional
        Initial guesses, tried first (e.g. the current configuration); clamped into the limits.
        Default: the middle of the joint ranges.
    n_seeds : int
        Seeds in all: the given ones, then random ones up to this count (at least the given ones).
    checker : CollisionChecker, optional
        Solutions must satisfy ``checker.is_valid(q)`` (not thread-safe: one per thread).
    tol_position, tol_rotation : float
        Convergence: position error <= tol_position (m) and rotation angle <= tol_rotation (rad).
    max_iter : int
        Iterations per seed.
    rng_seed : int, numpy Generator or None
        Seed of the local random generator of the random seeds.

    Returns
    -------
    ndarray (dof,)
        The valid solution closest to the first seed: from the given seeds if any of them converges to
        one, otherwise from all seeds (see the module doc).

    Raises
    ------
    RobotError
        The pose's frame is not a frame of the robot.
    InputError
        Malformed pose or arguments.
    InfeasibleError
        No seed converged to a valid (collision-free) solution; the error has attributes ``closest``
        (the configuration nearest the pose), ``position_error`` and ``rotation_error``.
    """
    p = _Problem(robot, pose, seeds, n_seeds, checker, tol_position, tol_rotation, max_iter, rng_seed)
    invalid = 0
    for batch in range(2):  # the given seeds, then the random ones
        if batch == 0:
            Q0 = p.given
        else:
            count = p.n_seeds - p.tried
            if count <= 0:
                break
            Q0 = p.random_seeds(count)
        p.run(Q0)
        for q in p.solutions(start=batch):  # solutions of the given seeds were all invalid
            if p.valid(q):
                return q.copy()
            invalid += 1
    raise p.infeasible(invalid)


def solve_ik_all(
    robot: Robot,
    pose,
    seeds=None,
    n_seeds: int = 16,
    checker=None,
    tol_position: float = 1e-4,
    tol_rotation: float = 1e-3,
    max_iter: int = 200,
    rng_seed=0,
    distinct_tol: float = _DISTINCT_TOL,
) -> np.ndarray:
    """Every distinct valid solution (k, dof) from all ``n_seeds`` seeds, closest to the first seed first.

    Same arguments as :func:`solve_ik`; every seed runs. Two solutions are the same when they differ by
    less than ``distinct_tol`` in every joint. Returns an empty (0, dof) array when no seed converges to
    a valid configuration (no InfeasibleError).
    """
    p = _Problem(robot, pose, seeds, n_seeds, checker, tol_position, tol_rotation, max_iter, rng_seed)
    tol = positive_number(distinct_tol, "distinct_tol")
    count = max(0, p.n_seeds - p.given.shape[0])
    Q0 = p.given if count == 0 else np.concatenate([p.given, p.random_seeds(count)])
    p.run(Q0)
    kept: list[np.ndarray] = []
    for q in p.solutions():
        if any(np.max(np.abs(q - k)) < tol for k in kept):
            continue
        if p.valid(q):
            kept.append(q)
    return np.array(kept).reshape(-1, robot.dof)
