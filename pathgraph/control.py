"""Feedback along a path: a law chooses s̈ = u(s, ṡ), clipped to [D, A] of eq. 3 at the actual state,
and a computed-torque joint controller realises it on the robot."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constraints import stage_rows, u_bounds
from .dynamics import PathDynamics, projected_coefficients


def stage_at(plane, s: float, q=None, dq=None, ddq=None):
    """Constraint rows of ``plane``'s path and limits at the exact, possibly off-grid, point ``s``."""
    path, robot = plane.path, plane.robot
    q = path(s, 0) if q is None else q
    dq = path(s, 1) if dq is None else dq
    ddq = path(s, 2) if ddq is None else ddq
    M, C, g = projected_coefficients(robot, q[None], dq[None], ddq[None])
    return stage_rows(robot, PathDynamics(np.array([s]), q[None], dq[None], ddq[None], M, C, g),
                      plane.constraints, plane.margin)


def admissible_u(plane, s: float, sd: float) -> tuple[float, float]:
    """[D(x), A(x)] (eq. 3) at the exact state (s, ṡ); D > A where the state is inadmissible."""
    rows = stage_at(plane, s)
    if sd * sd > rows.xcap[0]:
        return np.inf, -np.inf
    return u_bounds(rows.P[0], rows.R[0], rows.W[0], sd * sd)


@dataclass(frozen=True)
class TrackingLaw:
    """u = u_ref(s) + k (x_ref(s) - ṡ²): follow a profile's ṡ² (piecewise linear in s) with gain ``k``."""

    profile: object
    gain: float = 20.0

    def __call__(self, s: float, sd: float) -> float:
        p = self.profile
        i = int(np.clip(np.searchsorted(p.s, s, side="right") - 1, 0, p.sdd.size - 1))
        x_ref = p.sd[i] ** 2 + 2.0 * p.sdd[i] * (s - p.s[i])
        return float(p.sdd[i] + self.gain * (x_ref - sd * sd))


@dataclass(frozen=True)
class MaxBraking:
    """u = D(x): the largest deceleration the limits allow (λ = 0 in eq. 6)."""

    def __call__(self, s: float, sd: float) -> float:
        return -np.inf
