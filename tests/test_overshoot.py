"""Between grid points: limits sampled 10x finer than the grid, the stated tolerance, and the margin."""

from __future__ import annotations

import numpy as np
import pytest

import pathgraph as pg
from pathgraph.phase.overshoot import dense_trajectory, limit_ratio, safe_margin
from conftest import random_spline

# Stated tolerance (README): with discretization="interpolation" and N = 200, torques and joint speeds
# sampled 10x finer than the grid exceed their limits by at most 2%; margin=safe_margin(...) makes it 0.
INTERPOLATION_TOL = 0.02


@pytest.mark.parametrize("seed", [51, 52, 53, 54])
def test_interpolation_overshoot_within_stated_tolerance(panda, seed):
    path = random_spline(panda, seed)
    profile = pg.reach_avoid_set(panda, path, n_grid=200, discretization="interpolation").time_optimal()
    ratio = limit_ratio(profile, oversample=10)
    assert 1.0 - 1e-3 < ratio <= 1.0 + INTERPOLATION_TOL  # time-optimal: some limit is active


def test_grid_points_respect_limits_exactly(panda):
    """Collocation enforces the limits where it checks them: at the grid points themselves."""
    profile = pg.reach_avoid_set(panda, random_spline(panda, 55), n_grid=200).time_optimal()
    traj = profile.trajectory()  # at the grid; s̈ of the stage that starts there
    # the last grid point has no stage of its own: it is reached with the previous stage's s̈
    assert np.max(np.abs(traj.tau[:-1]) / panda.torque_limit) <= 1 + 1e-9
    assert np.max(np.abs(traj.dq) / panda.velocity_limit) <= 1 + 1e-9


@pytest.mark.parametrize("discretization", ["collocation", "interpolation"])
def test_margin_removes_overshoot(panda, discretization):
    path = random_spline(panda, 56)

    def build(margin):
        return pg.reach_avoid_set(panda, path, n_grid=200, margin=margin, discretization=discretization)

    plain = build(0.0).time_optimal()
    assert limit_ratio(plain, 10) > 1.0  # the overshoot is real without a margin
    margin, profile, ratio = safe_margin(build, oversample=10)
    assert 0.0 < margin < 0.3
    dense = dense_trajectory(profile, oversample=10)
    assert np.max(np.abs(dense.tau) / panda.torque_limit) <= 1.0
    assert np.max(np.abs(dense.dq) / panda.velocity_limit) <= 1.0
    assert profile.duration < plain.duration * (1 + 2 * margin + 0.05)  # the price of the margin is small


def test_trajectory_resampled_at_dt_ends_exactly_at_goal(panda):
    profile = pg.reach_avoid_set(panda, random_spline(panda, 57), n_grid=200).time_optimal()
    traj = profile.trajectory(dt=0.01)
    assert traj.t[0] == 0.0 and traj.t[-1] == pytest.approx(profile.duration, abs=1e-12)
    assert np.allclose(np.diff(traj.t[:-1]), 0.01)
    np.testing.assert_allclose(traj.q[-1], profile.plane.path(1.0), atol=1e-12)
    np.testing.assert_allclose(traj.dq[-1], 0.0, atol=1e-9)
    # q̇ is the time derivative of q: central differences agree with the analytic q' ṡ
    fd = (traj.q[2:-1] - traj.q[:-3]) / 0.02
    assert np.max(np.abs(fd - traj.dq[1:-2])) < 0.05 * np.abs(traj.dq).max()
