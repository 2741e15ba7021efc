"""Jerk-limited profiles (pathgraph.plans.jerk): within the jerk limits at the 1 kHz command rate, across switches,
inside the reach-avoid sets; the verifier rejects a jerky motion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.geometry.collision import make_checker
from pathgraph.plans.jerk import COMMAND_DT, SWITCH_SHARE, jerk_limited, switch_speed_cap
from pathgraph.plans.plan import Motion, Piece
from pathgraph.plans.verify import verify
from planners.options import PlanOptions

#: Franka's published limits (libfranka rate_limiting.h), written out here independently of Robot.from_example.
FRANKA_ACC = np.array([15, 7.5, 10, 12.5, 15, 20, 20.0])
FRANKA_JERK = np.array([7500, 3750, 5000, 6250, 7500, 10000, 10000.0])


@pytest.fixture(scope="module")
def franka(panda):
    return panda.with_limits(acceleration_limit=FRANKA_ACC, jerk_limit=FRANKA_JERK)


@pytest.fixture(scope="module")
def lib(franka, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("jerk") / "lib.db")
    build_library(franka, out, BuildOptions(primitives=200, seed=4, n_grid=40))
    return pg.Library.open(out, robot=franka)


@pytest.fixture(scope="module")
def plans(lib, franka):
    """Jerk-limited library plans on random free queries, with their time-optimal twins (a robot without
    jerk limits plans the same route time-optimally)."""
    rng = np.random.default_rng(11)
    chk = make_checker(franka)
    out = []
    for _ in range(200):
        q0, q1 = (rng.uniform(franka.position_lower, franka.position_upper) * 0.8 for _ in range(2))
        if not chk.valid_many(np.array([q0, q1])).all():
            continue
        plan = lib.plan(q0, q1, direct=False, smooth=False)
        if plan.ok and plan.method == "library":
            out.append(plan)
        if len(out) >= 6 and any(p.info["switches_at_speed"] for p in out):
            break
    assert len(out) >= 4, "too few library plans to test"
    return out


def _ticks(plan, dt=COMMAND_DT):
    """q̈ at 1 ms ticks (the last at the end), from Plan.state — written apart from pathgraph.plans.jerk."""
    T = plan.duration
    t = np.append(np.arange(0.0, T - 1e-12, dt), T)
    ddq = np.array([plan.state(x)[2] for x in t])
    return t, ddq


def test_default_profile_follows_the_robot(franka, panda):
    from pathgraph.plans.jerk import resolve_profile

    assert resolve_profile(franka, None) == "jerk-limited"
    assert resolve_profile(franka.with_limits(jerk_limit=None), None) == "time-optimal"
    with pytest.raises(pg.InputError, match="needs jerk limits"):
        resolve_profile(franka.with_limits(jerk_limit=None), "jerk-limited")
    with pytest.raises(pg.InputError, match="profile must be one of"):
        PlanOptions(profile="smooth")


@pytest.mark.slow
def test_jerk_limited_plans_stay_within_jerk_and_acceleration_limits_at_1khz(plans, franka):
    assert any(p.info["switches_at_speed"] for p in plans), "no plan crosses an at-speed switch"
    for plan in plans:
        assert plan.ok, plan.reason
        check = plan.certificate.checks["jerk_limits"]
        assert check["passed"] and check["command_dt"] == COMMAND_DT
        t, ddq = _ticks(plan)
        jerk = np.abs(np.diff(ddq, axis=0)) / np.diff(t)[:, None]
        tol = 1 + plan.certificate.tolerance
        assert np.max(jerk / FRANKA_JERK) <= tol, np.max(jerk / FRANKA_JERK)
        assert np.max(np.abs(ddq) / FRANKA_ACC) <= tol
        # the time-optimal profile of the same robot jumps far past the jerk limit
        assert max(isinstance(p.profile, pg.Profile) for p in plan.pieces) is False


@pytest.mark.slow
def test_time_optimal_profiles_are_rejected_by_the_jerk_check(lib, franka, plans):
    """The verifier is the judge: the same route timed time-optimally fails on jerk at 1 kHz."""
    plan = plans[0]
    raw = []
    for p in plan.pieces:  # re-time every piece with its own time-optimal profile
        ras = p.profile.ras
        raw.append(ras.time_optimal(float(p.profile.sd[0]), s_start=p.s0))
    t, pieces = 0.0, []
    for p, prof in zip(plan.pieces, raw):
        pieces.append(replace(p, profile=prof, t0=t))
        t += prof.duration
    cert = verify(franka, Motion(tuple(pieces)))
    assert not cert.passed and not cert.checks["jerk_limits"]["passed"]
    assert "jerk" in cert.reason and "1 ms" in cert.reason


def test_a_tampered_jerky_trajectory_is_rejected(plans, franka):
    plan = plans[0]
    good = verify(franka, plan.motion)
    assert good.passed, good.reason

    class Kicked:  # the same motion with a 1 ms acceleration kick in the middle: twice the jerk limit (a kick
        # of half the acceleration limit over one 1 ms tick is exactly the Franka's jerk limit, so whether it
        # passed depended on the plan's own jerk there)
        def __init__(self, motion):
            self.m, self.duration, self.pieces = motion, motion.duration, motion.pieces

        def state(self, t):
            q, dq, ddq = self.m.state(t)
            t = np.atleast_1d(t)
            mid = self.duration / 2
            ddq = ddq + np.where(np.abs(t - mid) < 0.6e-3, 1.0, 0.0)[:, None] * FRANKA_ACC
            return q, dq, ddq

        def joins(self):
            return self.m.joins()

    bad = verify(franka, Kicked(plan.motion))
    assert not bad.checks["jerk_limits"]["passed"]


def test_jerk_limited_profiles_stay_inside_the_reach_avoid_sets(plans, franka):
    """At every grid point of every piece, ṡ of the filtered profile lies in the piece's reach-avoid set
    computed afresh with the full limits (margin 0) and the same target."""
    for plan in plans:
        for p in plan.pieces:
            ras = p.profile.ras
            fresh = pg.phase_plane(
                franka,
                p.path,
                grid=ras.plane.s,
                margin=0.0,
                constraints=ras.plane.constraints,
                discretization=getattr(ras.plane, "discretization", "collocation"),
            ).reach_avoid_set(ras.target, s_target=ras.s_target)
            s, sd = p.profile.s, p.profile.sd
            lo = np.interp(s, fresh.s, fresh.lower)
            hi = np.interp(s, fresh.s, fresh.upper)
            tol = 1e-6 * max(1.0, float(hi.max()))
            assert np.all(sd <= hi + tol), (p.primitive, float(np.max(sd - hi)))
            assert np.all(sd >= lo - tol)


def test_filtered_rest_to_rest_piece_keeps_its_ends_and_adds_one_window(franka):
    path = pg.SplinePath(np.array([np.zeros(7), np.full(7, 0.3), np.full(7, 0.5)]))
    ras = pg.reach_avoid_set(franka, path, n_grid=100)
    prof = ras.time_optimal(0.0)
    piece = Piece(0, path, prof, 0.0, "start", 1.0)
    (out,) = jerk_limited(franka, [piece], window=0.02)
    assert out.duration == pytest.approx(prof.duration + 0.02, abs=1e-9)
    t = np.linspace(0.0, out.duration, 4001)
    s, sd, sdd = out.profile.sample(t)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-12)
    assert sd[0] == pytest.approx(0.0, abs=1e-12) and sd[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(s) >= -1e-12) and np.all(sd >= 0)
    # the filter is an exact moving average: σ̈ of the output is continuous, its rate bounded by range / w
    rng_u = float(prof.sdd.max() - prof.sdd.min())
    rate = np.abs(np.diff(sdd)) / np.diff(t)
    assert rate.max() <= rng_u / 0.02 * (1 + 1e-6)
    # ṡ is the derivative of s (central differences)
    h = 1e-6
    tm = t[100:-100]
    ds = (out.profile.sample(tm + h)[0] - out.profile.sample(tm - h)[0]) / (2 * h)
    assert np.max(np.abs(ds - out.profile.sample(tm)[1])) < 1e-5


def test_switch_speed_cap_bounds_the_acceleration_jump(franka):
    a = pg.HermitePath(np.zeros(7), np.full(7, 0.4), np.full(7, 0.4), np.array([0.4, 0.6, 0.4, 0.2, 0.4, 0.4, 0.4]))
    b = pg.HermitePath(np.full(7, 0.4), np.full(7, 0.9), np.full(7, 0.8), np.full(7, 0.3))
    ratio = 0.5  # q'_A(1) = 0.4 = ratio x q'_B(0) = 0.5 x 0.8
    cap = switch_speed_cap(franka, a, 1.0, b, 0.0, ratio)
    jump = (ratio**2 * b(0.0, 2) - a(1.0, 2)) * cap**2
    assert np.max(np.abs(jump) / (FRANKA_JERK * COMMAND_DT)) == pytest.approx(SWITCH_SHARE, rel=1e-6)
    assert switch_speed_cap(franka.with_limits(jerk_limit=None), a, 1.0, b, 0.0, ratio) == np.inf


def test_jerk_limited_costs_little_time(lib, plans):
    """Median over the plans of the jerk-limited duration / the route's own time-optimal duration (margin 0,
    no switch caps; benchmarks/limits.py measures this on MotionBenchMaker problems)."""
    ratios = [plan.duration / lib.planner.route_duration(plan, profile="time-optimal") for plan in plans]
    assert min(ratios) >= 1.0 - 1e-9 and np.median(ratios) <= 1.3, ratios
