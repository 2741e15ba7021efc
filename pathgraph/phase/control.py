"""Feedback along a path: a law chooses s̈ = u(s, ṡ), clipped to [D, A] of eq. 3 at the actual state,
and a computed-torque joint controller realises it on the robot."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathgraph.phase.constraints import stage_rows, u_bounds
from pathgraph.phase.dynamics import PathDynamics, projected_coefficients
from pathgraph.errors import InputError


def stage_at(plane, s: float, q=None, dq=None, ddq=None):
    """Constraint rows of ``plane``'s path and limits at the exact, possibly off-grid, point ``s``."""
    path, robot = plane.path, plane.robot
    q = path(s, 0) if q is None else q
    dq = path(s, 1) if dq is None else dq
    ddq = path(s, 2) if ddq is None else ddq
    M, C, g = projected_coefficients(robot, q[None], dq[None], ddq[None])
    return stage_rows(
        robot, PathDynamics(np.array([s]), q[None], dq[None], ddq[None], M, C, g), plane.constraints, plane.margin
    )


@dataclass(frozen=True)
class TrackingLaw:
    """u = u_ref(s) + k (x_ref(s) - ṡ²): follow a profile's ṡ² (piecewise linear in s) with gain ``k``."""

    profile: object
    gain: float = 20.0

    def __call__(self, s: float, sd: float, D: float = -np.inf, A: float = np.inf) -> float:
        p = self.profile
        i = int(np.clip(np.searchsorted(p.s, s, side="right") - 1, 0, p.sdd.size - 1))
        x_ref = p.sd[i] ** 2 + 2.0 * p.sdd[i] * (s - p.s[i])
        return float(p.sdd[i] + self.gain * (x_ref - sd * sd))


@dataclass(frozen=True)
class MaxBraking:
    """u = D(x): the largest deceleration the limits allow (λ = 0 in eq. 6)."""

    def __call__(self, s: float, sd: float, D: float = -np.inf, A: float = np.inf) -> float:
        return D


@dataclass(frozen=True)
class ActuationLaw:
    """λ(s, ṡ) in [0, 1] inside a reach-avoid set, applied as u = D + λ (A - D) (eq. 6).

    With η the state's height in the slice W(R, s) (in ṡ², bounds interpolated linearly in s), λ = 1 for
    η <= ``band``, 0 for η >= 1 - ``band``, linear in between: Lipschitz in (s, ṡ²) where the slice has
    width; at R's upper boundary it brakes as hard as the limits allow and at the lower boundary it
    accelerates, so the state stays in R and reaches its target.
    """

    ras: object
    band: float = 0.15

    def lam(self, s: float, sd: float) -> float:
        r = self.ras
        lo = float(np.interp(s, r.s, r.x_lower))
        hi = float(np.interp(s, r.s, r.x_upper))
        width = hi - lo
        if width <= 1e-12 * max(1.0, hi):
            return 0.5
        eta = (sd * sd - lo) / width
        return float(np.clip((1.0 - self.band - eta) / (1.0 - 2.0 * self.band), 0.0, 1.0))

    def __call__(self, s: float, sd: float, D: float = -np.inf, A: float = np.inf) -> float:
        return D + self.lam(s, sd) * (A - D)


@dataclass(frozen=True)
class BlendedActuation:
    """λ that starts at ``lam0`` at ``s0`` and blends linearly into ``law`` over ``length`` of s (§3.2,
    step 5: a Lipschitz λ_B on the rest of path B that starts from the λ_B* the switch requires)."""

    law: ActuationLaw
    lam0: float
    s0: float
    length: float = 0.05

    def lam(self, s: float, sd: float) -> float:
        w = max(0.0, 1.0 - (s - self.s0) / self.length)
        return w * self.lam0 + (1.0 - w) * self.law.lam(s, sd)

    def __call__(self, s: float, sd: float, D: float = -np.inf, A: float = np.inf) -> float:
        return D + self.lam(s, sd) * (A - D)


@dataclass(frozen=True)
class SwitchActuation:
    """The actuation on both sides of a switch (eqs. 21-26).

    ``u_b`` solves eq. 23 in least squares over the joints (the joints agree exactly when the paths'
    curvatures match; ``per_joint`` holds eq. 23 for each i with M_i^B != 0 and ``torque_jump`` the torque
    step the least-squares choice leaves); ``feasible`` is eq. 24, D_B <= u_B* <= A_B.
    """

    x_a: float
    x_b: float
    u_a: float
    u_b: float
    lam_a: float
    lam_b: float
    D_b: float
    A_b: float
    feasible: bool
    per_joint: np.ndarray
    torque_jump: float


def switch_actuation(plane_a, plane_b, switch, sd_a: float, lam_a: float) -> SwitchActuation:
    """Steps 1-4 of §3.2: u_A* from λ_A (eq. 25), u_B* (eq. 23), the check of eq. 24, and λ_B* (eq. 26)."""
    if not switch.at_speed and sd_a > 0:
        raise InputError("a stop-only switch is made at rest: sd_a must be 0")
    ratio = switch.ratio if switch.at_speed else 0.0
    x_a, x_b = sd_a * sd_a, (ratio * sd_a) ** 2
    coef = []
    for plane, s in ((plane_a, switch.s_a), (plane_b, switch.s_b)):
        p = plane.path
        q, dq, ddq = p(np.array([s]), 0), p(np.array([s]), 1), p(np.array([s]), 2)
        coef.append(projected_coefficients(plane.robot, q, dq, ddq))
    (Ma, Ca, ga), (Mb, Cb, gb) = ((c[0][0], c[1][0], c[2][0]) for c in coef)
    rows_a, rows_b = stage_at(plane_a, switch.s_a), stage_at(plane_b, switch.s_b)
    D_a, A_a = u_bounds(rows_a.P[0], rows_a.R[0], rows_a.W[0], x_a)
    u_a = D_a + lam_a * (A_a - D_a)  # eq. 25 (with A's own bounds)
    rhs = Ma * u_a + Ca * x_a - Cb * x_b  # M^B u_B = M^A u_A + C^A x_A - C^B x_B
    nz = np.abs(Mb) > 1e-9 * max(1.0, float(np.abs(Mb).max()))
    u_b = float(Mb @ rhs / (Mb @ Mb))  # eq. 23, least squares over i
    D_b, A_b = u_bounds(rows_b.P[0], rows_b.R[0], rows_b.W[0], x_b)
    feasible = bool(D_b - 1e-9 * max(1.0, abs(D_b)) <= u_b <= A_b + 1e-9 * max(1.0, abs(A_b)))
    lam_b = float(np.clip((u_b - D_b) / (A_b - D_b), 0.0, 1.0)) if A_b > D_b else 0.5
    jump = float(np.linalg.norm(Mb * u_b - rhs))
    return SwitchActuation(
        x_a, x_b, float(u_a), u_b, float(lam_a), lam_b, float(D_b), float(A_b), feasible, rhs[nz] / Mb[nz], jump
    )
