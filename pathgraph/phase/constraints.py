"""Constraints along a path as stage rows ``p·u + r·x <= w`` in (u, x) = (s̈, ṡ²) (eqs. 3-4).

For fixed x the admissible u is the interval [D(x), A(x)] of eq. 3: rows with p > 0 bound u above, rows
with p < 0 below; rows that do not involve u (velocity, energy, end-effector speed) are caps on x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathgraph.phase.dynamics import PathDynamics
from pathgraph.errors import InputError
from pathgraph.phase.recursion import torque_rows
from pathgraph.geometry.robot import Robot

#: The constraint names, in the order rows are stacked.
CONSTRAINTS = ("torque", "velocity", "acceleration", "energy", "ee_speed")


@dataclass(frozen=True, eq=False)
class StageRows:
    """Rows p u + r x <= w, arrays (..., N+1, m), and the pure caps x <= xcap, arrays (..., N+1)."""

    P: np.ndarray
    R: np.ndarray
    W: np.ndarray
    xcap: np.ndarray


def select(robot: Robot, constraints) -> tuple[str, ...]:
    """Validated constraint names; ``None`` means every limit the robot has."""
    if constraints is None:
        return robot.available_constraints
    if isinstance(constraints, str):
        constraints = (constraints,)
    try:
        names = tuple(dict.fromkeys(constraints))
    except TypeError:
        raise InputError(f"constraints must be a sequence of names from {CONSTRAINTS}, got {constraints!r}") from None
    unknown = [c for c in names if c not in CONSTRAINTS]
    if unknown:
        raise InputError(f"unknown constraint {unknown[0]!r}; choose from {', '.join(CONSTRAINTS)}")
    if "torque" not in names and "acceleration" not in names:
        raise InputError("select 'torque' or 'acceleration': without one the path acceleration is unbounded")
    missing = [c for c in names if c not in robot.available_constraints and c != "torque"]
    if missing:
        raise InputError(
            f"constraint {missing[0]!r} selected but robot {robot.name!r} has no such limit "
            f"(set it with Robot(..., {_LIMIT_OF[missing[0]]}=...))"
        )
    return names


_LIMIT_OF = {
    "velocity": "velocity_limit",
    "acceleration": "acceleration_limit",
    "energy": "energy_limit",
    "ee_speed": "ee_speed_limit",
}


def stage_rows(robot: Robot, dyn: PathDynamics, names: tuple[str, ...], margin: float = 0.0) -> StageRows:
    """Rows of the selected constraints at every grid point; limits are scaled by (1 - margin), the torque
    bounds shrunk by ``margin`` toward the middle of [lower, upper] (Robot.scaled_torque_bounds: the same
    for symmetric bounds, and inside the bounds when one of them excludes zero torque)."""
    scale = 1.0 - margin
    if robot.torque_symmetric and "torque" in names and set(names) <= {"torque", "velocity"}:
        return _torque_rows(robot, dyn, "velocity" in names, scale)
    M, C, g, dq, ddq = dyn.M, dyn.C, dyn.g, dyn.dq, dyn.ddq
    P, R, W = [], [], []
    if "torque" in names:  # lower <= M u + C x + g <= upper  (eq. 2, 3)
        lower, upper = robot.scaled_torque_bounds(margin)
        P += [M, -M]
        R += [C, -C]
        W += [upper - g, g - lower]
    if "acceleration" in names:  # -amax <= q' u + q'' x <= amax
        acc = scale * robot.acceleration_limit
        P += [dq, -dq]
        R += [ddq, -ddq]
        W += [np.broadcast_to(acc, dq.shape), np.broadcast_to(acc, dq.shape)]
    xcap = np.full(dq.shape[:-1], np.inf)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # tiny q' -> no cap (inf)
        if "velocity" in names:  # q'_j² x <= vmax_j²
            vmax = scale * robot.velocity_limit
            cap = np.where(dq != 0.0, (vmax / np.abs(dq)) ** 2, np.inf)
            xcap = np.minimum(xcap, cap.min(axis=-1))
        if "energy" in names:  # ½ x q'ᵀ M_L q' <= E   (q'ᵀ M_L q' = q'·M)
            quad = np.einsum("...j,...j->...", dq, M)
            xcap = np.minimum(xcap, np.where(quad > 0, 2.0 * scale * robot.energy_limit / quad, np.inf))
        if "ee_speed" in names:  # |J q'|² x <= v²
            flat_q = dyn.q.reshape(-1, dyn.q.shape[-1])
            flat_dq = dq.reshape(-1, dq.shape[-1])
            lin = robot.frame_velocity(flat_q, flat_dq).reshape(dq.shape[:-1] + (3,))
            sq = np.einsum("...k,...k->...", lin, lin)
            xcap = np.minimum(xcap, np.where(sq > 0, (scale * robot.ee_speed_limit) ** 2 / sq, np.inf))
    if not P:
        raise InputError("no constraint bounds the path acceleration")
    return StageRows(np.concatenate(P, axis=-1), np.concatenate(R, axis=-1), np.concatenate(W, axis=-1), xcap)


def _torque_rows(robot: Robot, dyn: PathDynamics, velocity: bool, scale: float) -> StageRows:
    """``stage_rows`` for symmetric torque limits and optionally velocity limits, in one compiled pass
    (recursion.torque_rows; the same arithmetic as the general form above)."""
    M = np.ascontiguousarray(dyn.M, dtype=float)
    dof = M.shape[-1]
    lead = M.shape[:-1]
    flat = (-1, dof)
    P = np.empty(lead + (2 * dof,))
    R = np.empty_like(P)
    W = np.empty_like(P)
    xcap = np.empty(lead)
    vmax = scale * robot.velocity_limit if velocity else np.zeros(dof)
    torque_rows(
        M.reshape(flat),
        np.ascontiguousarray(dyn.C, dtype=float).reshape(flat),
        np.ascontiguousarray(dyn.g, dtype=float).reshape(flat),
        np.ascontiguousarray(dyn.dq, dtype=float).reshape(flat),
        scale * robot.torque_limit,
        vmax,
        velocity,
        P.reshape(-1, 2 * dof),
        R.reshape(-1, 2 * dof),
        W.reshape(-1, 2 * dof),
        xcap.reshape(-1),
    )
    return StageRows(P, R, W, xcap)


DISCRETIZATIONS = ("collocation", "interpolation")


def interpolate_rows(rows: StageRows, ds: np.ndarray, far: StageRows | None = None) -> StageRows:
    """First-order interpolation: stage i also enforces stage i+1's rows at x_{i+1} = x + 2Δ_i u.

    A row p' u + r' x <= w' of stage i+1 becomes (p' + 2Δ_i r') u + r' x <= w' in stage i's (u, x), so
    each stage's constant u satisfies the limits at both of its ends (toppra's "interpolation" scheme).
    ``far``: the rows to use at each stage's far end, where they differ from the point's own (the left
    limit at a joint of a piecewise path, whose q'' jumps there); default ``rows``.
    """
    far = rows if far is None else far
    d2 = 2.0 * ds[:, None]
    P_next = far.P[..., 1:, :] + d2 * far.R[..., 1:, :]
    pad = [(0, 0)] * (rows.P.ndim - 2) + [(0, 1), (0, 0)]

    def _stack(own, nxt):  # the last grid point has no stage: its extra rows are vacuous (0 <= 1)
        return np.concatenate([own, np.pad(nxt, pad)], axis=-1)

    W_next = np.pad(far.W[..., 1:, :], pad, constant_values=1.0)
    return StageRows(
        _stack(rows.P, P_next), _stack(rows.R, far.R[..., 1:, :]), np.concatenate([rows.W, W_next], axis=-1), rows.xcap
    )


def u_bounds(rows_p: np.ndarray, rows_r: np.ndarray, rows_w: np.ndarray, x: float) -> tuple[float, float]:
    """[D(x), A(x)] of eq. 3 for one stage's rows at x = ṡ² (D > A where x is inadmissible)."""
    num = rows_w - rows_r * x
    up = rows_p > 0
    lo = rows_p < 0
    A = float(np.min(num[up] / rows_p[up])) if up.any() else np.inf
    D = float(np.max(num[lo] / rows_p[lo])) if lo.any() else -np.inf
    zero = ~(up | lo)
    if zero.any() and np.any(num[zero] < 0):
        return np.inf, -np.inf
    return D, A
