"""Against physics: full rigid-body dynamics (pinocchio aba, RK4) closed around the sets' feedback."""

from __future__ import annotations

import numpy as np
import pytest

import pathgraph as pg
from pathgraph.phase.control import MaxBraking, TrackingLaw
from pathgraph.phase.simulation import simulate
from conftest import random_spline

# Tracking tolerance at the end of the path: ṡ² is tracked with a finite gain and the joint PD closes on the
# path, so the arrival speed lags the profile by a few hundredths of the peak speed.
ARRIVAL_TOL = 0.03
# The Panda with Franka's acceleration limits (its default) peaks lower on this path (0.91 1/s
# against 1.26 with torque and velocity only) while the arrival lag stays ~0.03 1/s: 3.2 % of its peak.
PANDA_ARRIVAL_TOL = 0.035
# The feedback's s̈ lies in [D, A] at the actual state, so its feedforward torque is within the limits up to
# round-off; the joint PD that holds the arm on the path adds up to 1% on top (a real drive saturates there).
FF_TOL = 1e-9
TORQUE_TOL = 1e-2


def _short_spline(robot, seed):
    return random_spline(robot, seed, n_waypoints=4, spread=0.3)


@pytest.fixture(scope="module")
def panda_set(panda):
    return pg.reach_avoid_set(panda, _short_spline(panda, 3), n_grid=400)


@pytest.mark.slow
@pytest.mark.parametrize("index,fraction,lam", [(0, 0.0, 1.0), (100, 0.5, 0.5), (250, 0.9, 1.0), (320, 0.2, 0.3)])
def test_states_inside_reach_target_within_limits(panda, panda_set, index, fraction, lam):
    ras = panda_set
    s0 = float(ras.s[index])
    lo, hi = ras.slice(s0)
    sd0 = lo + fraction * (hi - lo)
    profile = ras.profile(sd0, lam=lam, s_start=s0)
    res = simulate(ras.plane, TrackingLaw(profile), s0, sd0, dt=1e-3, t_max=3 * profile.duration + 1)
    s_end, sd_end = res.final
    assert res.outcome in ("reached_end", "stopped")
    assert s_end == pytest.approx(1.0, abs=1e-3)
    assert sd_end <= PANDA_ARRIVAL_TOL * ras.upper.max()
    assert res.inadmissible == 0
    assert res.torque_ratio(panda.torque_limit, feedforward=True) <= 1 + FF_TOL
    assert res.torque_ratio(panda.torque_limit) <= 1 + TORQUE_TOL
    assert res.t[-1] == pytest.approx(profile.duration, rel=0.02, abs=0.01)


def test_planar_arm_reaches_moving_target_with_margin(arm2):
    """The paper's path A passes a singular point (M_1(s) = 0 near s = 0.88) where the upper boundary is a
    pure speed bound: the reference profile comes from limits shrunk by 3% (the margin option) so that
    tracking errors stay inside the true limits, against which the simulation clips."""
    path = pg.PolynomialPath([[-1.57, 3.32, 0.0], [-0.00505, 8.984, -9.854]])
    robot = arm2.with_limits(velocity_limit=[np.inf, np.inf])
    M1 = pg.phase_plane(robot, path, n_grid=500).dynamics.M[:, 0]
    assert np.any(np.diff(np.sign(M1)) != 0)  # the singular point is on the path
    ras = pg.reach_avoid_set(robot, path, target=(0.5, 1.0), n_grid=500)
    ras_margin = pg.reach_avoid_set(robot, path, target=(0.5, 1.0), n_grid=500, margin=0.03)
    sd0 = 0.5 * sum(ras_margin.slice(0.0))
    assert ras.contains(0.0, sd0)
    profile = ras_margin.profile(sd0, lam=0.6)
    res = simulate(ras.plane, TrackingLaw(profile), 0.0, sd0, dt=5e-4, t_max=10)
    assert res.outcome == "reached_end"
    assert 0.5 - ARRIVAL_TOL <= res.final[1] <= 1.0 + ARRIVAL_TOL
    assert res.inadmissible == 0
    assert res.torque_ratio(robot.torque_limit, feedforward=True) <= 1 + FF_TOL
    assert res.torque_ratio(robot.torque_limit) <= 1 + TORQUE_TOL


@pytest.mark.slow
@pytest.mark.parametrize("name,seed", [("panda", 5), ("ur5", 6), ("planar_2link", 7)])
def test_one_percent_above_the_boundary_cannot_brake_to_the_target(robots, name, seed):
    """Torque-only sets: the upper boundary is the max-braking curve into X_T; above it, braking fails."""
    robot = robots[name]
    ras = pg.reach_avoid_set(robot, _short_spline(robot, seed), n_grid=1000, constraints=("torque",))
    for index in (400, 800):
        s0 = float(ras.s[index])
        above = simulate(ras.plane, MaxBraking(), s0, 1.01 * ras.upper[index], dt=5e-4, t_max=20)
        # either the limits are broken on the way or the robot overruns the target (ṡ > 0 at s = 1)
        overran = above.outcome == "reached_end" and above.final[1] > 1e-3 * ras.upper.max()
        assert overran or above.inadmissible > 0, (above.outcome, above.final)
        below = simulate(ras.plane, MaxBraking(), s0, 0.99 * ras.upper[index], dt=5e-4, t_max=20)
        assert below.outcome == "stopped" and below.final[0] < 1.0  # stops short: the set's inside is safe
        assert below.inadmissible == 0
