"""Joint-space trajectories from velocity profiles: times, q, q̇, q̈ and τ."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathgraph.bounds import check_samples
from pathgraph.errors import InfeasibleError, InputError


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Samples of a time-parameterised path: q(t) = path(s(t)), q̇ = q' ṡ, q̈ = q' s̈ + q'' ṡ², τ by rnea."""

    t: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray
    joint_names: tuple[str, ...]

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @classmethod
    def from_profile(cls, profile, dt: float | None = None) -> "Trajectory":
        """At the grid points (``dt=None``) or every ``dt`` seconds, ending exactly at the profile's end."""
        T = profile.times()
        if not np.isfinite(T[-1]):
            raise InfeasibleError("the profile stays at rest (ṡ = 0 at both ends of a stage): infinite duration")
        if dt is None:
            t = T
            s = profile.s
            sd = profile.sd
            sdd = np.append(profile.sdd, profile.sdd[-1])
        else:
            try:
                dt = float(dt)
            except (TypeError, ValueError):
                raise InputError(f"dt must be a number of seconds, got {dt!r}") from None
            if not np.isfinite(dt) or dt <= 0:
                raise InputError(f"dt must be positive and finite, got {dt}")
            check_samples(float(T[-1]), dt)
            t = np.arange(0.0, T[-1], dt)
            if T[-1] - t[-1] < 1e-9:
                t = t[:-1]
            t = np.append(t, T[-1])
            s, sd, sdd = profile.sample(t)
            s[-1], sd[-1] = profile.s[-1], profile.sd[-1]
        return cls.from_path(profile.plane.robot, profile.plane.path, t, s, sd, sdd)

    @classmethod
    def from_path(cls, robot, path, t, s, sd, sdd) -> "Trajectory":
        """Joint quantities of ``path`` along (t, s, ṡ, s̈) samples; τ from pinocchio's rnea."""
        qs = path(s, 1)
        q = path(s, 0)
        dq = qs * sd[:, None]
        ddq = qs * sdd[:, None] + path(s, 2) * (sd**2)[:, None]
        tau = robot.rnea(q, dq, ddq)
        return cls(t, s, sd, sdd, q, dq, ddq, tau, tuple(robot.joint_names))

    def limit_ratio(self, robot) -> dict[str, float]:
        """Largest |value| / limit over samples and joints, for torque, velocity and acceleration (torque:
        Robot.torque_ratio, |τ - mid| / half-width of [lower, upper]; 1 at a bound)."""
        out = {"torque": float(np.max(robot.torque_ratio(self.tau)))}
        out["velocity"] = float(np.max(np.abs(self.dq) / robot.velocity_limit))
        if robot.acceleration_limit is not None:
            out["acceleration"] = float(np.max(np.abs(self.ddq) / robot.acceleration_limit))
        return out
