"""Velocity profiles inside a reach-avoid set: time-optimal (λ = 1) and with a margin (λ in (0, 1), eq. 6)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from pathgraph.phase import recursion
from pathgraph.errors import InfeasibleError, InputError
from pathgraph.phase.sets import ReachAvoidSet


@dataclass(frozen=True, eq=False)
class Profile:
    """ṡ at the grid points ``s`` with s̈ = ``sdd[i]`` constant on [s_i, s_{i+1}] (x_{i+1} = x_i + 2Δ_i u_i)."""

    ras: ReachAvoidSet
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    lam: float

    @property
    def plane(self):
        return self.ras.plane

    def times(self) -> np.ndarray:
        """Time at each grid point: Δt_i = 2 Δ_i / (ṡ_i + ṡ_{i+1}) (exact for constant s̈ on a stage)."""
        return self._times.copy()

    @functools.cached_property
    def _times(self) -> np.ndarray:
        """:meth:`times`, computed once (a profile's arrays are not changed after it is made)."""
        denom = self.sd[:-1] + self.sd[1:]
        with np.errstate(divide="ignore"):
            dt = np.where(denom > 0, 2.0 * np.diff(self.s) / np.where(denom > 0, denom, 1.0), np.inf)
        return np.concatenate([[0.0], np.cumsum(dt)])

    @property
    def duration(self) -> float:
        return float(self._times[-1])

    def sample(self, t: np.ndarray):
        """(s, ṡ, s̈) at times ``t`` (clipped to [0, duration])."""
        T = self._times
        t = np.clip(np.asarray(t, dtype=float), 0.0, T[-1])
        i = np.clip(np.searchsorted(T, t, side="right") - 1, 0, self.sdd.size - 1)
        tau = t - T[i]
        u = self.sdd[i]
        sd = self.sd[i] + u * tau
        s = self.s[i] + self.sd[i] * tau + 0.5 * u * tau**2
        s = np.minimum(s, self.s[i + 1])
        return s, np.maximum(sd, 0.0), u

    def head(self, j: int) -> "Profile":
        """The same profile up to grid point ``j``."""
        return Profile(self.ras, self.s[: j + 1], self.sd[: j + 1], self.sdd[:j], self.lam)

    def trajectory(self, dt: float | None = None):
        """Joint trajectory (t, q, q̇, q̈, τ) at the grid points, or resampled every ``dt`` seconds."""
        from pathgraph.phase.trajectory import Trajectory

        return Trajectory.from_profile(self, dt)


def velocity_profile(ras: ReachAvoidSet, sd_start: float = 0.0, lam: float = 1.0, s_start: float = 0.0) -> Profile:
    """Profile from ṡ = ``sd_start`` at ``s_start`` with actuation level ``lam`` (eq. 6) inside ``ras``."""
    try:
        lam = float(lam)
        sd_start = float(sd_start)
    except (TypeError, ValueError):
        raise InputError("sd_start and lam must be numbers") from None
    if not (0.0 <= lam <= 1.0) or not np.isfinite(sd_start) or sd_start < 0:
        raise InputError(f"need lam in [0, 1] and a finite sd_start >= 0, got lam = {lam}, sd_start = {sd_start}")
    if ras.empty:
        raise InfeasibleError(f"the reach-avoid set is empty: {ras.reason}")
    i0 = ras.plane.index(s_start, "s_start")
    if i0 >= ras.s.size - 1:
        raise InputError(f"s_start = {s_start} must lie before the target s = {ras.s_target}")
    if not ras.contains(ras.s[i0], sd_start, tol=1e-9):
        w = ras.slice(ras.s[i0])
        where = "it is empty there" if w is None else f"W(R, s) = [{w[0]:.6g}, {w[1]:.6g}]"
        raise InfeasibleError(f"start ṡ = {sd_start:.6g} at s = {ras.s[i0]:g} is outside the reach-avoid set ({where})")
    n = ras.s.size
    xs = np.zeros(n)
    us = np.zeros(n - 1)
    x0 = min(max(sd_start**2, ras.x_lower[i0]), ras.x_upper[i0])
    P, R, W = ras.plane.rows.P, ras.plane.rows.R, ras.plane.rows.W
    recursion.profile_one(P, R, W, ras.x_lower, ras.x_upper, ras.plane.ds, i0, n - 1, x0, lam, xs, us)
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
        raise InfeasibleError("the profile is unbounded: no limit bounds ṡ or s̈ on this path")
    return Profile(ras, ras.s[i0:], np.sqrt(xs[i0:]), us[i0:], lam)


def time_optimal_profile(ras: ReachAvoidSet, sd_start: float = 0.0, s_start: float = 0.0) -> Profile:
    """The time-optimal profile inside ``ras`` (λ = 1: the largest admissible s̈ at every stage)."""
    return velocity_profile(ras, sd_start, 1.0, s_start)
