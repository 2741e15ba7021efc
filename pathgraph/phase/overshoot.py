"""Limits between grid points: dense sampling of a profile's trajectory and a margin that removes overshoot.

The sets check limits at the grid points only (collocation) or at both ends of each stage (interpolation);
in between, q(s), M(s), C(s), g(s) curve while s̈ is held, so torques and joint speeds can overshoot.
"""

from __future__ import annotations

import numpy as np

from pathgraph.errors import InfeasibleError
from pathgraph.phase.trajectory import Trajectory


def dense_trajectory(profile, oversample: int = 10) -> Trajectory:
    """The profile's trajectory at ``oversample`` equal time steps inside every stage (exact kinematics)."""
    T = profile.times()
    if not np.isfinite(T[-1]):
        raise InfeasibleError("the profile stays at rest: infinite duration")
    frac = np.arange(oversample) / oversample
    t = np.append((T[:-1, None] + frac[None, :] * np.diff(T)[:, None]).reshape(-1), T[-1])
    s, sd, sdd = profile.sample(t)
    s[-1], sd[-1] = profile.s[-1], profile.sd[-1]
    return Trajectory.from_path(profile.plane.robot, profile.plane.path, t, s, sd, sdd)


def limit_ratio(profile, oversample: int = 10) -> float:
    """Largest value/limit over the dense samples, over the profile's plane's constraints (1 = at the limit)."""
    plane = profile.plane
    robot = plane.robot
    tr = dense_trajectory(profile, oversample)
    ratios = [np.max(robot.torque_ratio(tr.tau))] if "torque" in plane.constraints else []
    if "velocity" in plane.constraints:
        ratios.append(np.max(np.abs(tr.dq) / robot.velocity_limit))
    if "acceleration" in plane.constraints:
        ratios.append(np.max(np.abs(tr.ddq) / robot.acceleration_limit))
    if "energy" in plane.constraints:
        dq_s = plane.path(tr.s, 1)
        from pathgraph.phase.dynamics import projected_coefficients

        M, _, _ = projected_coefficients(robot, tr.q, dq_s, np.zeros_like(dq_s))
        ratios.append(np.max(0.5 * tr.sd**2 * np.einsum("ij,ij->i", dq_s, M)) / robot.energy_limit)
    if "ee_speed" in plane.constraints:
        ratios.append(np.max(np.linalg.norm(robot.frame_velocity(tr.q, tr.dq), axis=1)) / robot.ee_speed_limit)
    return float(max(ratios))


def safe_margin(build, sd_start: float = 0.0, oversample: int = 10, max_iter: int = 8):
    """Smallest margin (found by fixed-point iteration) whose time-optimal profile has no overshoot.

    ``build(margin)`` returns a ReachAvoidSet computed with that margin. Returns (margin, profile, ratio)
    with ``ratio <= 1`` on ``oversample`` samples per stage; an InfeasibleError if none is found.
    """
    margin = 0.0
    for _ in range(max_iter):
        ras = build(margin)
        profile = ras.time_optimal(sd_start)
        ratio = limit_ratio(profile, oversample)
        if ratio <= 1.0:
            return margin, profile, ratio
        margin = 1.0 - (1.0 - margin) / ratio + 1e-6
        if margin >= 1.0:
            break
    raise InfeasibleError(f"no margin below 1 removes the overshoot between grid points (last ratio {ratio:.4g})")
