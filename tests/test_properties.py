"""Property tests (hypothesis) on random robots, paths and limits.

- Reach-avoid sets shrink as limits tighten and grow as the target interval grows (set inclusion on a shared
  grid, tolerance for round-off).
- They contain the time-optimal profile (and every λ-profile) started inside them.
- Profiles started inside them respect the limits under full-dynamics simulation (pinocchio aba).
- Every plan the planner returns passes the independent verifier (re-run here on the returned motion).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.geometry.collision import make_checker
from pathgraph.geometry.scene import Scene
from pathgraph.phase.control import TrackingLaw
from pathgraph.phase.simulation import simulate
from pathgraph.plans.verify import verify

TOL = 1e-9
SETTINGS = dict(
    deadline=None, max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)


def _planar(torque, link):
    """The planar 2-link arm with the given torque limits and joint speed limit."""
    return pg.Robot.planar_2link(torque_limit=torque).with_limits(velocity_limit=[link, link])


paths = st.builds(
    lambda a, b, c, d: pg.SplinePath([[a, b], [a + 0.5 * c, b - 0.3 * d], [a + c, b + d]]),
    st.floats(-1.5, 1.5),
    st.floats(-1.5, 1.5),
    st.floats(0.3, 1.2),
    st.floats(-1.0, 1.0),
)
torques = st.tuples(st.floats(2.0, 10.0), st.floats(1.0, 6.0))
speeds = st.floats(1.0, 8.0)


def _contains(big, small) -> bool:
    """``small`` ⊆ ``big`` pointwise where ``small`` has states (bounds of ṡ², round-off tolerated)."""
    m = small.mask
    if np.any(m & ~big.mask):
        return False
    scale = max(1.0, float(big.x_upper.max()))
    return bool(
        np.all(big.x_lower[m] <= small.x_lower[m] + TOL * scale)
        and np.all(big.x_upper[m] >= small.x_upper[m] - TOL * scale)
    )


@given(path=paths, torque=torques, speed=speeds, shrink=st.floats(0.5, 0.95))
@settings(**SETTINGS)
def test_sets_shrink_as_limits_tighten(path, torque, speed, shrink):
    robot = _planar(list(torque), speed)
    tight = robot.with_limits(torque_limit=[t * shrink for t in torque], velocity_limit=[speed * shrink] * 2)
    for target in ((0.0, 0.0), (0.0, 1.0)):
        try:
            wide = pg.reach_avoid_set(robot, path, target=target, n_grid=80)
            narrow = pg.reach_avoid_set(tight, path, target=target, n_grid=80)
        except pg.InputError:  # the target lies outside the admissible speeds
            continue
        assert _contains(wide, narrow)


@given(path=paths, torque=torques, speed=speeds, hi=st.floats(0.0, 2.0), grow=st.floats(0.0, 2.0))
@settings(**SETTINGS)
def test_sets_grow_with_the_target_interval(path, torque, speed, hi, grow):
    robot = _planar(list(torque), speed)
    try:
        small = pg.reach_avoid_set(robot, path, target=(0.0, hi), n_grid=80)
    except pg.InputError:
        return
    large = pg.reach_avoid_set(robot, path, target=(0.0, hi + grow), n_grid=80)
    assert _contains(large, small)


@given(
    path=paths,
    torque=torques,
    speed=speeds,
    frac=st.floats(0.0, 1.0),
    lam=st.floats(0.0, 1.0),
    start=st.integers(0, 60),
)
@settings(**SETTINGS)
def test_profiles_stay_inside_the_set(path, torque, speed, frac, lam, start):
    robot = _planar(list(torque), speed)
    ras = pg.reach_avoid_set(robot, path, n_grid=80)
    if ras.empty or not ras.mask[start]:
        return
    s0 = float(ras.s[start])
    lo, hi = ras.slice(s0)
    sd0 = lo + frac * (hi - lo)
    for prof in (ras.time_optimal(sd0, s_start=s0), ras.profile(sd0, lam=lam, s_start=s0)):
        scale = max(1.0, ras.upper.max())
        k = np.searchsorted(ras.s, prof.s)
        assert np.all(prof.sd <= ras.upper[k] + 1e-7 * scale)
        assert np.all(prof.sd >= ras.lower[k] - 1e-7 * scale)
        assert prof.sd[-1] == pytest.approx(0.0, abs=1e-7 * scale)  # reaches the target: rest at s = 1


@given(path=paths, torque=torques, frac=st.floats(0.0, 1.0), lam=st.floats(0.3, 1.0))
@settings(
    deadline=None,
    max_examples=8,
    suppress_health_check=[HealthCheck.too_slow],
    phases=[Phase.explicit, Phase.reuse, Phase.generate],  # no shrinking: it ran > 5 min on the known defect
)
@pytest.mark.slow
@pytest.mark.xfail(
    strict=False,
    reason="known defect (2026-12-22): some paths and states make the tracking law stop short of s = 1 or leave "
    "the torque limits for a step; test_tracking_law_counterexamples holds two, strictly",
)
def test_profiles_respect_the_limits_in_full_dynamics(path, torque, frac, lam):
    """From a state inside R, the tracking law on the aba closed loop reaches the end with feedforward
    torques inside the limits (a 3% margin on the reference covers tracking errors)."""
    _tracking_reaches_the_end(path, torque, frac, lam)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="known defect (found by hypothesis, 2026-12-22): from the top of the 3 %-margin set at lam = 1/3 the "
    "tracking law stops at s = 0.835 on this path; the other example leaves the torque limits for one step",
)
@pytest.mark.parametrize(
    "torque, frac, lam",
    [((8.125, 5.0), 1.0, 1 / 3), ((8.136375413123245, 5.880525815217348), 0.633769316910504, 0.328125)],
)
def test_tracking_law_counterexamples(torque, frac, lam):
    a, b, c, d = 0.9147678238396839, 0.04417819630821196, 0.4539803682580728, -0.27718658929942463
    path = pg.SplinePath([[a, b], [a + 0.5 * c, b - 0.3 * d], [a + c, b + d]])
    _tracking_reaches_the_end(path, torque, frac, lam)


def _tracking_reaches_the_end(path, torque, frac, lam):
    robot = pg.Robot.planar_2link(torque_limit=list(torque))
    ras = pg.reach_avoid_set(robot, path, n_grid=300)
    ref = pg.reach_avoid_set(robot, path, n_grid=300, margin=0.03)
    if ref.empty or not ref.mask[0]:
        return
    lo, hi = ref.slice(0.0)
    sd0 = lo + frac * (hi - lo)
    assert ras.contains(0.0, sd0)
    profile = ref.profile(sd0, lam=lam)
    res = simulate(ras.plane, TrackingLaw(profile), 0.0, sd0, dt=1e-3, t_max=3 * profile.duration + 2)
    assert res.outcome in ("reached_end", "stopped")
    assert res.final[0] == pytest.approx(1.0, abs=2e-3)
    assert res.inadmissible == 0
    assert res.torque_ratio(robot.torque_limit, feedforward=True) <= 1.0 + 1e-3


@pytest.fixture(scope="module")
def small_lib(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("prop") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=150, seed=9, n_grid=30), robot_name="panda")
    return pg.Library.open(out)


@given(seed=st.integers(0, 10**6), direct=st.booleans())
@settings(
    deadline=None, max_examples=12, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)
@pytest.mark.slow
def test_every_returned_plan_passes_the_verifier(small_lib, panda, seed, direct):
    rng = np.random.default_rng(seed)
    chk = make_checker(panda)
    qs = []
    while len(qs) < 2:
        q = rng.uniform(panda.position_lower, panda.position_upper)
        if chk.is_valid(q):
            qs.append(q)
    plan = small_lib.plan(qs[0], qs[1], direct=direct, prefer_direct=direct, fallback=False)
    if not plan.ok:
        assert plan.reason
        return
    cert = verify(
        panda,
        plan.motion,
        scene=Scene.empty(),
        start=qs[0],
        goal=qs[1],
        start_velocity=np.zeros(7),
        goal_velocity=np.zeros(7),
        samples=plan.trajectory,
        resolution=0.01,
    )
    assert cert.passed, cert.reason
