"""Closed-loop simulation of the full rigid-body dynamics (pinocchio ``aba``, RK4) along a path.

Independent of the set arithmetic: the robot's joint state is integrated from the torques a feedback law
commands, and the path state (s, ṡ) is re-estimated from (q, q̇) by projection onto the path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pathgraph.phase.constraints import u_bounds
from pathgraph.phase.control import stage_at


@dataclass(frozen=True)
class SimulationResult:
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray  # commanded torques: feedforward + joint PD correction
    tau_ff: np.ndarray  # M(s) u + C(s) ṡ² + g(s) at the estimated path state: what the feedback asks for
    s: np.ndarray
    sd: np.ndarray
    x_cap_ratio: np.ndarray  # ṡ² / (cap on ṡ² from velocity, energy, speed limits) at each sample
    inadmissible: int  # samples where no u satisfied the stage rows (D > A): limits were broken
    outcome: str  # "reached_end", "stopped" (ṡ <= 0 before s_end), "timeout"

    @property
    def final(self) -> tuple[float, float]:
        return float(self.s[-1]), float(self.sd[-1])

    def torque_ratio(self, limit, feedforward: bool = False) -> float:
        """Largest |τ_j| / τmax_j over the run (of the commanded or of the feedforward torque). ``limit``: the
        symmetric τmax, or a Robot (its bounds: Robot.torque_ratio, 1 at a bound of [lower, upper])."""
        tau = self.tau_ff if feedforward else self.tau
        if hasattr(limit, "torque_ratio"):
            return float(np.max(limit.torque_ratio(tau)))
        return float(np.max(np.abs(tau) / limit))


def _project(path, q: np.ndarray, s: float, iterations: int = 3) -> float:
    """s minimising |path(s) - q| near ``s`` (Newton on q'·(q(s) - q) = 0)."""
    for _ in range(iterations):
        e = path(s, 0) - q
        d1 = path(s, 1)
        fp = path(s, 2) @ e + d1 @ d1
        if fp <= 0:
            break
        s_new = float(np.clip(s - (d1 @ e) / fp, 0.0, 1.0))
        if abs(s_new - s) < 1e-13:
            return s_new
        s = s_new
    return s


def simulate(
    plane,
    law,
    s0: float,
    sd0: float,
    *,
    s_end: float | None = None,
    dt: float = 5e-4,
    t_max: float = 30.0,
    kp: float = 400.0,
    kd: float = 40.0,
    q0=None,
    v0=None,
) -> SimulationResult:
    """Integrate the robot from q = path(s0), q̇ = path'(s0) ṡ0 (or from ``q0``, ``v0``) under ``law``
    until s reaches ``s_end``.

    At every RK4 stage: estimate (s, ṡ), take u = clip(law(s, ṡ, D, A), D, A) at that state, command
    τ = rnea(q, q̇, q' u + q'' ṡ² + kp (q(s) - q) + kd (q' ṡ - q̇)), integrate q̈ = aba(q, q̇, τ).
    Where no u satisfies the limits (D > A) the law's u is clipped to [A, D] and the sample is counted
    in ``inadmissible``. The run stops when s reaches ``s_end``, when the robot stops (ṡ <= 0), or at ``t_max``.
    """
    robot, path = plane.robot, plane.path
    model = robot.model
    data = model.createData()
    s_end = float(plane.s[-1] if s_end is None else s_end)
    state = {"s": float(s0)}

    def control(q, v):
        s = _project(path, q, state["s"])
        q0, d1, d2 = path(s, 0), path(s, 1), path(s, 2)
        sd = float(d1 @ v / (d1 @ d1))
        x = max(sd, 0.0) ** 2
        rows = stage_at(plane, s, q0, d1, d2)
        D, A = u_bounds(rows.P[0], rows.R[0], rows.W[0], x)
        bad = D > A
        lo, hi = (A, D) if bad else (D, A)  # inadmissible: stay between the crossed bounds
        u = float(np.clip(law(s, sd, D, A), lo, hi)) if np.isfinite(lo) or np.isfinite(hi) else 0.0
        ff = d1 * u + d2 * sd * sd
        acc = ff + kp * (q0 - q) + kd * (d1 * sd - v)
        return pin.rnea(model, data, q, v, acc), s, sd, x / rows.xcap[0], bad, (q0, d1 * sd, ff)

    def f(q, v):
        tau = control(q, v)[0]
        return v, pin.aba(model, data, q, v, tau)

    q = path(s0, 0).copy() if q0 is None else np.array(q0, dtype=float)
    v = path(s0, 1) * sd0 if v0 is None else np.array(v0, dtype=float)
    ts, qs, vs, taus, ss, sds, caps, ffs = [], [], [], [], [], [], [], []
    t = 0.0
    bad_count = 0
    outcome = "timeout"
    while t <= t_max:
        state["s"] = ss[-1] if ss else float(s0)
        tau, s, sd, cap, bad, ff = control(q, v)
        ffs.append(pin.rnea(model, data, *ff))
        bad_count += int(bad)
        ts.append(t)
        qs.append(q.copy())
        vs.append(v.copy())
        taus.append(tau)
        ss.append(s)
        sds.append(sd)
        caps.append(cap)
        if s >= s_end - 1e-9:
            outcome = "reached_end"
            break
        if sd <= 0.0 and t > 0:
            outcome = "stopped"
            break
        k1q, k1v = f(q, v)
        k2q, k2v = f(q + 0.5 * dt * k1q, v + 0.5 * dt * k1v)
        k3q, k3v = f(q + 0.5 * dt * k2q, v + 0.5 * dt * k2v)
        k4q, k4v = f(q + dt * k3q, v + dt * k3v)
        q = q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        t += dt
    return SimulationResult(
        np.array(ts),
        np.array(qs),
        np.array(vs),
        np.array(taus),
        np.array(ffs),
        np.array(ss),
        np.array(sds),
        np.array(caps),
        bad_count,
        outcome,
    )


def simulate_switched(plane_a, law_a, switch, plane_b, law_b, s0: float, sd0: float, **options):
    """Follow path A under ``law_a`` up to the switch, then path B under ``law_b`` from the robot's actual
    state there (the joint state is integrated without a break). Returns (result on A, result on B)."""
    on_a = simulate(plane_a, law_a, s0, sd0, s_end=switch.s_a, **options)
    on_b = simulate(plane_b, law_b, switch.s_b, 0.0, q0=on_a.q[-1], v0=on_a.dq[-1], **options)
    return on_a, on_b
