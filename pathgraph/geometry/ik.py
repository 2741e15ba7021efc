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

The iteration is one compiled kernel (numba) over the seeds: the kinematics of
:func:`pathgraph.geometry.sphere_kernels.kinematic_arrays` (pinocchio's to round-off), log6 and Jlog6 in closed
form (pinocchio's ``log6`` / ``Jlog6``), the damped system solved by Cholesky; tens of microseconds a solve
where pinocchio's calls and numpy's small arrays took a millisecond. A seed stops when its frame is within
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
from numba import njit

from pathgraph import _validate
from pathgraph._validate import finite_number, positive_int, positive_number
from pathgraph.errors import InfeasibleError, InputError, RobotError
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.sphere_kernels import _fk, kinematic_arrays
from pathgraph.geometry.scene import canonical_sign, check_quaternion_norm, quaternion_matrix

__all__ = ["Pose", "solve_ik", "solve_ik_all", "frame_pose", "pose_error", "warm"]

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


_KINEMATICS_CACHE: "weakref.WeakKeyDictionary[Robot, tuple]" = weakref.WeakKeyDictionary()


def _kinematics(robot: Robot, fid: int) -> tuple[tuple, tuple]:
    """(the robot's ``kinematic_arrays``, the frame ``fid`` as (its joint, placement rotation, placement translation,
    the joints moving it)), cached per robot; a RobotError for a joint without a closed form."""
    with _LIMITS_LOCK:
        cached = _KINEMATICS_CACHE.get(robot)
    if cached is None or cached[0] is not robot.model:
        try:
            kin = kinematic_arrays(robot.model)
        except RobotError as exc:
            raise RobotError(f"inverse kinematics of robot {robot.name!r}: {exc}") from None
        cached = (robot.model, kin, {})
        with _LIMITS_LOCK:
            _KINEMATICS_CACHE[robot] = cached
    frames = cached[2]
    if fid not in frames:
        f = robot.model.frames[fid]
        joint = int(f.parentJoint)
        support = np.array([j for j in robot.model.supports[joint] if j > 0], dtype=np.int64)
        frames[fid] = (joint, np.array(f.placement.rotation), np.array(f.placement.translation), support)
    return cached[1], frames[fid]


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


def warm(robot: Robot) -> None:
    """Load (on a first run, compile) the iteration's kernel: one solve at the middle of the joint ranges."""
    q = 0.5 * (np.asarray(robot.position_lower, float) + np.asarray(robot.position_upper, float))
    solve_ik(robot, frame_pose(robot, q), seeds=q, n_seeds=1, max_iter=2)


def _solve_batch(
    kin: tuple,
    frame: tuple,
    target: pin.SE3,
    Q0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol_p: float,
    tol_r: float,
    max_iter: int,
) -> _Result:
    """Damped least squares from every row of Q0 (in the limits); see the module doc."""
    fj, fR, fp, support = frame
    Q, converged, E, P = _dls(
        np.ascontiguousarray(Q0, dtype=float), kin, fj, fR, fp, support,
        np.ascontiguousarray(target.rotation), np.ascontiguousarray(target.translation),
        lo, hi, tol_p, tol_r, max_iter,
    )  # fmt: skip
    rerr = np.sqrt(np.einsum("ij,ij->i", E[:, 3:], E[:, 3:]))
    return _Result(Q, converged, np.sqrt(np.einsum("ij,ij->i", P, P)), rerr)


# --------------------------------------------------------------------------- the compiled kernels


@njit(cache=True, inline="always")
def _log3(R, w):
    """w = log3(R) (axis times angle, rad) into w; returns the angle theta (pinocchio's log3)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    c = min(1.0, max(-1.0, 0.5 * (tr - 1.0)))
    ax, ay, az = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    th = math.atan2(0.5 * math.sqrt(ax * ax + ay * ay + az * az), c)  # |a| = 2 sin(theta); exact near 0
    if th < 1e-4:
        f = 0.5 * (1.0 + th * th / 6.0)
        w[0], w[1], w[2] = f * ax, f * ay, f * az
    elif th > math.pi - 1e-4:  # the antisymmetric part vanishes: the axis from the symmetric part
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        d = max(1e-300, 1.0 - c)
        wi = math.sqrt(max(0.0, (R[i, i] - c) / d))
        a = (ax, ay, az)
        if a[i] < 0.0:
            wi = -wi
        for j in range(3):
            if j == i:
                w[j] = th * wi
            else:
                w[j] = th * 0.5 * (R[i, j] + R[j, i]) / (d * wi)
    else:
        f = th / (2.0 * math.sin(th))
        w[0], w[1], w[2] = f * ax, f * ay, f * az
    return th


@njit(cache=True, inline="always")
def _alpha_beta(th):
    """(alpha, beta, beta'(theta) / theta) of SE(3)'s log at angle theta (Taylor series below 1e-4 rad)."""
    t2 = th * th
    if th < 1e-4:
        return 1.0 - t2 / 12.0 - t2 * t2 / 720.0, 1.0 / 12.0 + t2 / 720.0, 1.0 / 360.0
    st, ct = math.sin(th), math.cos(th)
    inv = 1.0 / (2.0 * (1.0 - ct))
    return th * st * inv, 1.0 / t2 - st / th * inv, -2.0 / (t2 * t2) + (1.0 + st / th) / t2 * inv


@njit(cache=True)
def _log6(R, p, e):
    """e (6,) = pinocchio's log6 of (R, p): (V(w)^-1 p, w) with w = log3(R)."""
    w = e[3:]
    th = _log3(R, w)
    alpha, beta, _ = _alpha_beta(th)
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    cx = w[1] * p[2] - w[2] * p[1]
    cy = w[2] * p[0] - w[0] * p[2]
    cz = w[0] * p[1] - w[1] * p[0]
    e[0] = alpha * p[0] - 0.5 * cx + beta * wp * w[0]
    e[1] = alpha * p[1] - 0.5 * cy + beta * wp * w[1]
    e[2] = alpha * p[2] - 0.5 * cz + beta * wp * w[2]


@njit(cache=True, inline="always")
def _add_skew(M, v, f):
    """M += f [v]x (the cross-product matrix of v)."""
    M[0, 1] -= f * v[2]
    M[0, 2] += f * v[1]
    M[1, 0] += f * v[2]
    M[1, 2] -= f * v[0]
    M[2, 0] -= f * v[1]
    M[2, 1] += f * v[0]


@njit(cache=True)
def _jlog6(R, p, J):
    """J (6, 6) = pinocchio's Jlog6 of (R, p): [[Jlog3, C Jlog3], [0, Jlog3]], Jlog3 = alpha I + beta ww^T + [w]x/2."""
    w = np.empty(3)
    th = _log3(R, w)
    alpha, beta, bdot = _alpha_beta(th)
    J3, C = np.empty((3, 3)), np.empty((3, 3))
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    for a in range(3):
        v = bdot * wp * w[a] - (th * th * bdot + 2.0 * beta) * p[a]
        for b in range(3):
            J3[a, b] = beta * w[a] * w[b] + (alpha if a == b else 0.0)
            C[a, b] = v * w[b] + beta * w[a] * p[b] + (wp * beta if a == b else 0.0)
    _add_skew(J3, w, 0.5)
    _add_skew(C, p, 0.5)
    J[:] = 0.0
    for a in range(3):
        for b in range(3):
            J[a, b] = J[3 + a, 3 + b] = J3[a, b]
            J[a, 3 + b] = C[a, 0] * J3[0, b] + C[a, 1] * J3[1, b] + C[a, 2] * J3[2, b]


@njit(cache=True, inline="always")
def _spd_solve(A, b, x):
    """x = A^-1 b for a symmetric positive definite A (n, n), by Cholesky in place of A."""
    n = b.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= A[i, k] * A[j, k]
            A[i, j] = v / d
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= A[i, k] * x[k]
        x[i] = v / A[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for k in range(i + 1, n):
            v -= A[k, i] * x[k]
        x[i] = v / A[i, i]


@njit(cache=True, inline="always")
def _damped_step(Ja, e, lam, free, A, b, dq):
    """dq = (Ja^T Ja + lam I)^-1 Ja^T e over the joints ``free`` (the others 0): the step of the module doc."""
    n = dq.shape[0]
    for i in range(n):
        for j in range(i + 1):
            v = 0.0
            if free[i] and free[j]:
                for r in range(6):
                    v += Ja[r, i] * Ja[r, j]
            A[i, j] = v
            A[j, i] = v
        A[i, i] += lam
        v = 0.0
        if free[i]:
            for r in range(6):
                v += Ja[r, i] * e[r]
        b[i] = v
    _spd_solve(A, b, dq)
    for i in range(n):
        if not free[i]:
            dq[i] = 0.0


@njit(cache=True)
def _dls(Q0, kin, fj, fR, fp, support, tR, tp, lo, hi, tol_p, tol_r, max_iter):  # pragma: no cover - compiled
    """The module doc's iteration from every row of Q0: (Q, converged, log6 error (k, 6), position error vector
    (k, 3)), the errors at each seed's last evaluated configuration. The kinematics are those of
    ``kinematic_arrays`` (the frame on joint fj at (fR, fp); ``support`` the joints moving it)."""
    parent, JR, Jp, jkind, axis, iq = kin
    k, n = Q0.shape
    nj = parent.shape[0]
    Q = Q0.copy()
    E = np.zeros((k, 6))
    P = np.zeros((k, 3))
    converged = np.zeros(k, dtype=np.bool_)
    WR, Wp = np.empty((nj, 3, 3)), np.empty((nj, 3))
    Rf, pf = np.empty((3, 3)), np.empty(3)
    R, p, Ri, pi = np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    JL, JF, Ja = np.empty((6, 6)), np.zeros((6, n)), np.empty((6, n))
    A, b, dq, qn, e = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n), np.empty(6)
    free = np.ones(n, dtype=np.bool_)
    ratio2 = _STALL_RATIO * _STALL_RATIO
    for s in range(k):
        q = Q[s]
        best, best_it = np.inf, 0
        for it in range(max_iter + 1):
            _fk(q, parent, JR, Jp, jkind, axis, iq, WR, Wp)
            for a in range(3):  # the frame's placement, then iMd = oMf^-1 target
                for c in range(3):
                    Rf[a, c] = WR[fj, a, 0] * fR[0, c] + WR[fj, a, 1] * fR[1, c] + WR[fj, a, 2] * fR[2, c]
                pf[a] = WR[fj, a, 0] * fp[0] + WR[fj, a, 1] * fp[1] + WR[fj, a, 2] * fp[2] + Wp[fj, a]
            for a in range(3):
                for c in range(3):
                    R[a, c] = Rf[0, a] * tR[0, c] + Rf[1, a] * tR[1, c] + Rf[2, a] * tR[2, c]
                p[a] = Rf[0, a] * (tp[0] - pf[0]) + Rf[1, a] * (tp[1] - pf[1]) + Rf[2, a] * (tp[2] - pf[2])
            _log6(R, p, e)
            E[s] = e
            P[s] = p
            sq = 0.0
            for a in range(6):
                sq += e[a] * e[a]
            pp = p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
            rr = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
            if sq < ratio2 * best:
                best, best_it = sq, it
            if pp <= tol_p * tol_p and rr <= tol_r * tol_r:
                converged[s] = True
                break
            if it - best_it >= _STALL_WINDOW or it == max_iter:
                break
            for a in range(3):  # Jlog6 of iMd^-1 = (R^T, -R^T p)
                for c in range(3):
                    Ri[a, c] = R[c, a]
                pi[a] = -(R[0, a] * p[0] + R[1, a] * p[1] + R[2, a] * p[2])
            _jlog6(Ri, pi, JL)
            for j in support:  # the frame Jacobian in the frame's own (LOCAL) coordinates
                col = iq[j]
                ux = WR[j, 0, 0] * axis[j, 0] + WR[j, 0, 1] * axis[j, 1] + WR[j, 0, 2] * axis[j, 2]
                uy = WR[j, 1, 0] * axis[j, 0] + WR[j, 1, 1] * axis[j, 1] + WR[j, 1, 2] * axis[j, 2]
                uz = WR[j, 2, 0] * axis[j, 0] + WR[j, 2, 1] * axis[j, 1] + WR[j, 2, 2] * axis[j, 2]
                if jkind[j] == 0:
                    dx, dy, dz = pf[0] - Wp[j, 0], pf[1] - Wp[j, 1], pf[2] - Wp[j, 2]
                    lx, ly, lz = uy * dz - uz * dy, uz * dx - ux * dz, ux * dy - uy * dx
                    wx, wy, wz = ux, uy, uz
                else:
                    lx, ly, lz, wx, wy, wz = ux, uy, uz, 0.0, 0.0, 0.0
                for a in range(3):
                    JF[a, col] = Rf[0, a] * lx + Rf[1, a] * ly + Rf[2, a] * lz
                    JF[3 + a, col] = Rf[0, a] * wx + Rf[1, a] * wy + Rf[2, a] * wz
            for r in range(6):  # -de/dq
                for c in range(n):
                    v = 0.0
                    for m in range(6):
                        v += JL[r, m] * JF[m, c]
                    Ja[r, c] = v
            lam = _DAMPING_GAIN * sq + _DAMPING_BIAS
            free[:] = True
            _damped_step(Ja, e, lam, free, A, b, dq)
            outside, blocked = False, False
            for c in range(n):
                qn[c] = q[c] + dq[c]
                if qn[c] < lo[c] or qn[c] > hi[c]:
                    outside = True
            if outside:  # joints at a limit that the step pushes outwards are frozen for this step
                for c in range(n):
                    if (q[c] <= lo[c] + _LIMIT_EPS and dq[c] < 0) or (q[c] >= hi[c] - _LIMIT_EPS and dq[c] > 0):
                        free[c] = False
                        blocked = True
                if blocked:
                    _damped_step(Ja, e, lam, free, A, b, dq)
                for c in range(n):
                    qn[c] = min(max(q[c] + dq[c], lo[c]), hi[c])
            for c in range(n):
                q[c] = qn[c]
    return Q, converged, E, P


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
        self.kin, self.frame_arrays = _kinematics(robot, self.fid)  # read-only: thread-safe on a shared Robot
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
            self.kin, self.frame_arrays, self.target, Q0, self.lo, self.hi, self.tol_p, self.tol_r, self.max_iter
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
