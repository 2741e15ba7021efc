"""Jerk-limited motion along a timed route: the time-optimal profile filtered in time, inside the sets.

A time-optimal profile is bang-bang in s̈, so q̈ = q' s̈ + q'' ṡ² jumps at every switch of the profile: at
a robot's 1 kHz command rate each jump is a jerk far past any limit. This module smooths the path
acceleration with a moving average in time, which bounds its rate of change, and keeps everything else.

*One parameter per leg.* A leg is a stretch of the route between rests (the start, a stop switch, the
goal). Along a leg the pieces are joined at speed, ṡ_B = r ṡ_A with q'_A = r q'_B, so the leg is one path
Q(σ) in a parameter σ with dσ = c_k ds on piece k (c_0 = 1, c_k = c_{k-1} / r_k): Q' = q'_k / c_k is
continuous and so is σ̇. The pieces' profiles give σ̈(t), piecewise constant.

*The filter.* σ̈_f is the average of σ̈ over a centred window of width w = 2h. With S the antiderivative
of σ(t), exactly:  σ_f(t) = (S(t+h) − S(t−h)) / 2h,  σ̇_f = (σ(t+h) − σ(t−h)) / 2h,
σ̈_f = (σ̇(t+h) − σ̇(t−h)) / 2h,  σ⃛_f = (σ̈(t+h) − σ̈(t−h)) / 2h,
so |σ⃛_f| <= (range of σ̈) / w and σ̇_f >= 0. A leg that starts and ends at rest is padded with rest: the
filtered leg starts and ends at rest on the same points, and lasts w longer. A leg that starts in motion
(a retargeted plan after its lead-in) is extended before its start with the σ̈ being executed, and the
filter's remaining gap to the actual state is closed by a quintic over a few windows; a leg that ends in
motion (a goal speed above zero) is blended into the original over one window with a C² ramp. Either way
the state there is the original's exactly.

*Inside the sets.* Averaging raises ṡ where the profile has a V (a switch, the maximum-velocity curve):
the planner's exact pass (planners/search.py) therefore times a jerk-limited route inside sets whose upper
bound is eroded by the distance covered in the window, so the averaged ṡ stays under the full sets' bounds.

*What is left.* q̈ = Q' σ̈ + Q'' σ̇² still jumps by (Q''_B − Q''_A) σ̇² at an at-speed switch between
primitives of different curvature, whatever σ̈ is: :func:`switch_speed_cap` gives the largest ṡ at the
switch whose jump fits in ``SWITCH_SHARE`` of one command tick's jerk (the search's exact pass respects
it). The other jerk terms, 3 Q'' σ̇ σ̈ + Q''' σ̇³, come from the path at speed; the planner's margin loop
slows the route where they exceed the limits. The filtered motion deviates from the time-optimal one by
O(max|σ̈| w) in speed; the margin loop absorbs that too, and the verifier checks the motion at 1 kHz.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pathgraph.errors import InputError

#: The robot's command period (s): jerk is judged as the change of q̈ between two ticks 1 ms apart.
COMMAND_DT = 1e-3
#: Share of one tick's jerk budget (jerk limit x COMMAND_DT) an at-speed switch may spend on its q̈ jump.
SWITCH_SHARE = 0.25
#: Share of the jerk limit the filter's own term q' σ⃛ is sized for (the rest is left to the path terms).
FILTER_SHARE = 0.5
#: Bounds of the filter window (s).
MIN_WINDOW, MAX_WINDOW = 2e-3, 0.1

PROFILES = ("time-optimal", "jerk-limited")
_SIDE = 1e-9  # s step to a one-sided limit of q'' at a switch


def resolve_profile(robot, profile: str | None) -> str:
    """``profile`` validated; None is "jerk-limited" where the robot has jerk limits, else "time-optimal"."""
    if profile is None:
        return "jerk-limited" if getattr(robot, "jerk_limit", None) is not None else "time-optimal"
    if profile not in PROFILES:
        raise InputError(f"profile must be one of {', '.join(PROFILES)}, got {profile!r}")
    if profile == "jerk-limited" and getattr(robot, "jerk_limit", None) is None:
        raise InputError(
            f"profile 'jerk-limited' needs jerk limits, and robot {robot.name!r} has none "
            f"(set them with Robot(..., jerk_limit=...) or a joint_limits.yaml)"
        )
    return profile


def switch_speed_cap(
    robot, path_a, s_a: float, path_b, s_b: float, ratio: float, dt: float = COMMAND_DT, share: float = SWITCH_SHARE
) -> float:
    """Largest ṡ_A at an at-speed switch from ``path_a`` at ``s_a`` to ``path_b`` at ``s_b`` (ṡ_B = ratio ṡ_A)
    for which the jump of q̈, (ratio² q''_B − q''_A) ṡ_A², is at most ``share`` x jerk limit x ``dt`` in
    every joint; inf where the robot has no jerk limits or the curvatures agree. q''_A is the left limit
    at ``s_a`` and q''_B the right limit at ``s_b`` (a switch may sit on a joint of a piecewise path)."""
    J = getattr(robot, "jerk_limit", None)
    if J is None:
        return np.inf
    # one-sided: q'' of a piecewise path jumps at its joints; a switch point may lie on one
    left = np.asarray(path_a(max(s_a - _SIDE, 0.0), 2), float).reshape(-1)
    right = np.asarray(path_b(min(s_b + _SIDE, 1.0), 2), float).reshape(-1)
    jump = ratio**2 * right - left
    worst = float(np.max(np.abs(jump) / J))
    return np.inf if worst <= 0 else float(np.sqrt(share * dt / worst))


def command_rate_ratios(robot, motion, dt: float = COMMAND_DT) -> dict:
    """The motion sampled every ``dt`` (the last sample exactly at the end): the largest |q̈| / acceleration
    limit and |Δq̈ / Δt| / jerk limit (finite differences between ticks) over ticks and joints, with the
    time and joint of each; None for a limit the robot lacks."""
    T = float(motion.duration)
    n = max(int(np.floor(T / dt + 1e-9)), 1)
    t = np.arange(n + 1) * dt
    t = t[t < T - 1e-12]
    t = np.append(t, T)
    _, _, ddq = motion.state(t)
    out = {"acceleration": None, "jerk": None, "ticks": int(t.size), "dt": dt}
    for name, limit, value, at in (
        ("acceleration", robot.acceleration_limit, np.abs(ddq), t),
        (
            "jerk",
            getattr(robot, "jerk_limit", None),
            np.abs(np.diff(ddq, axis=0)) / np.diff(t)[:, None] if t.size > 1 else None,
            t[1:],
        ),
    ):
        if limit is None or value is None or value.size == 0:
            continue
        ratio = value / limit
        i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        out[name] = {"value": float(ratio[i, j]), "t": float(at[i]), "joint": robot.joint_names[j]}
    return out


# ----------------------------------------------------------------------------- the leg and its filter
class _Leg:
    """σ(t) of one leg (piecewise quadratic in t), its antiderivative, and the filtered motion."""

    def __init__(self, tb, sig, vel, acc, rest_start: bool, rest_end: bool, h: float, acc_start=None):
        # breakpoints tb (M + 1) and σ, σ̇, σ̈ there (σ̈ on the interval to the right; the last entries are
        # the end state)
        self.tb, self.sig, self.vel, self.acc = tb, sig, vel, acc
        dtau = np.diff(tb)
        self.T = float(tb[-1] - tb[0])
        self.sig_end, self.vel_end = float(sig[-1]), float(vel[-1])  # the values at the last breakpoint
        seg = sig[:-1] * dtau + vel[:-1] * dtau**2 / 2 + acc[:-1] * dtau**3 / 6
        self.S = np.concatenate([[0.0], np.cumsum(seg)])
        self.rest_start, self.rest_end = rest_start, rest_end
        self.acc_start = float(acc[0]) if acc_start is None else float(acc_start)  # σ̈ held at a moving start
        # before a moving start the motion is extended with that σ̈ (the one executed), before a rest at rest
        self.acc_before = 0.0 if rest_start else self.acc_start
        self.h = float(h)
        # output time u = t + lead: a rest start is padded with h of rest (the output starts at t = -h)
        self.lead = self.h if rest_start else 0.0
        self.duration = self.T + self.lead + (self.h if rest_end else 0.0)
        if not rest_start:  # the quintic's span, and the gap it closes (the filter's state at the start)
            self.settle = float(min(max(4 * 2 * self.h, 0.05), 0.5 * self.T))
            self.gap = None
            s_f, v_f, a_f = self.state(np.array([0.0]))
            self.gap = (self.sig[0] - s_f[0], self.vel[0] - v_f[0], self.acc_start - a_f[0])

    def _raw(self, t):
        """σ, σ̇, σ̈ and S at original times ``t`` (extended outside the leg: after it at constant speed,
        before it with σ̈ = ``acc_before``)."""
        tb = self.tb
        i = np.clip(np.searchsorted(tb, t, side="right") - 1, 0, tb.size - 2)
        tau = t - tb[i]
        before, after = t < tb[0], t > tb[-1]
        a = np.where(after, 0.0, np.where(before, self.acc_before, self.acc[i]))
        sig = self.sig[i] + self.vel[i] * tau + 0.5 * a * tau**2
        vel = self.vel[i] + a * tau
        S = self.S[i] + self.sig[i] * tau + self.vel[i] * tau**2 / 2 + a * tau**3 / 6
        if np.any(before):
            tt = t[before] - tb[0]
            ab = self.acc_before
            sig[before] = self.sig[0] + self.vel[0] * tt + 0.5 * ab * tt**2
            vel[before] = self.vel[0] + ab * tt
            S[before] = self.sig[0] * tt + self.vel[0] * tt**2 / 2 + ab * tt**3 / 6
        if np.any(after):
            tt = t[after] - tb[-1]
            sig[after] = self.sig_end + self.vel_end * tt
            vel[after] = self.vel_end
            S[after] = self.S[-1] + self.sig_end * tt + self.vel_end * tt**2 / 2
        return sig, vel, a, S

    def state(self, u):
        """(σ, σ̇, σ̈) of the output motion at output times ``u`` (clipped to [0, duration])."""
        u = np.clip(np.asarray(u, float), 0.0, self.duration)
        t = u - self.lead + self.tb[0]
        h = self.h
        sp, vp, ap, Sp = self._raw(t + h)
        sm, vm, am, Sm = self._raw(t - h)
        sig = (Sp - Sm) / (2 * h)
        vel = (sp - sm) / (2 * h)
        acc = (vp - vm) / (2 * h)
        w = 2 * h
        for moving, x, rate in ((not self.rest_end, (self.tb[-1] - t) / w, -1.0 / w),):
            m = x < 1.0
            if not moving or not np.any(m):
                continue
            s0, v0, a0, _ = self._raw(t[m])
            b, db, ddb = _smoothstep(np.clip(x[m], 0.0, 1.0))
            sig[m], vel[m], acc[m] = _blend(s0, v0, a0, sig[m], vel[m], acc[m], b, db, ddb, rate)
        if not self.rest_start and self.gap is not None:
            # a moving start: the filtered motion plus a quintic e(t) that takes its state at the start to the
            # actual one (σ, σ̇ of the leg and σ̈ = acc_start, the motion already executed) and vanishes with
            # its first two derivatives after ``settle`` (its σ̈ overshoot is about a third of the σ̈ gap)
            tau = t - self.tb[0]
            m = tau < self.settle
            if np.any(m):
                e, de, dde = _quintic(self.gap, tau[m], self.settle)
                sig[m] += e
                vel[m] += de
                acc[m] += dde
        return sig, vel, acc

    def time_of(self, sigma):
        """Output times at which σ reaches ``sigma`` (σ is non-decreasing; bisection to 1e-13 s)."""
        sigma = np.atleast_1d(np.asarray(sigma, float))
        lo = np.zeros(sigma.size)
        hi = np.full(sigma.size, self.duration)
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            below = self.state(mid)[0] < sigma
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
            if np.max(hi - lo) < 1e-13:
                break
        return hi


def _quintic(gap, t, T):
    """e, ė, ë at ``t`` of the quintic with (e, ė, ë) = ``gap`` at 0 and (0, 0, 0) at ``T``."""
    e0, e1, e2 = gap
    x = np.clip(t / T, 0.0, 1.0)
    # e(x) = (1 - x)³ (c0 + c1 x + c2 x²) in x = t / T; c's from the start conditions (scaled by T)
    c0 = e0
    c1 = 3 * e0 + e1 * T
    c2 = 6 * e0 + 3 * e1 * T + 0.5 * e2 * T**2
    p = c0 + c1 * x + c2 * x**2
    dp = c1 + 2 * c2 * x
    ddp = 2 * c2
    u = 1 - x
    e = u**3 * p
    de = (-3 * u**2 * p + u**3 * dp) / T
    dde = (6 * u * p - 6 * u**2 * dp + u**3 * ddp) / T**2
    return e, de, dde


def _smoothstep(x):
    """β = 10x³ − 15x⁴ + 6x⁵ and its first two derivatives (β' = β'' = 0 at both ends)."""
    b = x**3 * (10 - 15 * x + 6 * x**2)
    db = 30 * x**2 * (1 - x) ** 2
    ddb = 60 * x * (1 - x) * (1 - 2 * x)
    return b, db, ddb


def _blend(s0, v0, a0, s1, v1, a1, b, db, ddb, rate):
    """(1 − β) · original + β · filtered, β of time with dβ/dt = rate · β'(x)."""
    d_s, d_v, d_a = s1 - s0, v1 - v0, a1 - a0
    sig = s0 + b * d_s
    vel = v0 + b * d_v + rate * db * d_s
    acc = a0 + b * d_a + 2 * rate * db * d_v + rate**2 * ddb * d_s
    return sig, vel, acc


@dataclass(frozen=True, eq=False)
class FilteredProfile:
    """One piece's share of a filtered leg, with the interface of :class:`pathgraph.phase.profile.Profile`:
    ``s`` (the piece's grid), ``sd`` (ṡ there), ``sdd`` (s̈ at the start of each stage), ``times()``,
    ``duration``, ``sample(t)``; ``ras`` is the reach-avoid set of the profile it was filtered from."""

    ras: object
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    lam: float
    leg: _Leg
    scale: float  # c: dσ = c ds on this piece
    sigma0: float  # σ at the piece's start
    u0: float  # output time of the piece's start within the leg
    u1: float
    window: float

    @property
    def plane(self):
        return self.ras.plane

    @property
    def duration(self) -> float:
        return float(self.u1 - self.u0)

    def times(self) -> np.ndarray:
        return self._times

    def sample(self, t):
        """(s, ṡ, s̈) at times ``t`` after the piece's start (clipped to [0, duration])."""
        t = np.clip(np.asarray(t, float), 0.0, self.duration)
        sig, vel, acc = self.leg.state(self.u0 + t)
        s = np.clip(self.s[0] + (sig - self.sigma0) / self.scale, self.s[0], self.s[-1])
        return s, np.maximum(vel / self.scale, 0.0), acc / self.scale

    def trajectory(self, dt: float | None = None):
        from pathgraph.phase.trajectory import Trajectory

        return Trajectory.from_profile(self, dt)

    def head(self, j: int) -> "FilteredProfile":
        """The same motion up to grid point ``j`` (a retarget's lead-in)."""
        T = self._times
        prof = replace(self, s=self.s[: j + 1], sd=self.sd[: j + 1], sdd=self.sdd[:j], u1=self.u0 + float(T[j]))
        object.__setattr__(prof, "_times", T[: j + 1])
        return prof


def jerk_limited(robot, pieces, *, lead=None, window: float | None = None, dt: float = COMMAND_DT, tries: int = 5):
    """``pieces`` (timed by time-optimal profiles) with the path acceleration filtered in time (module
    docstring): the same route, jerk-limited where the path allows. ``lead``: a piece already being
    executed before ``pieces`` (a retargeted plan's lead-in), kept as it is; the first leg then starts in
    motion, holding the lead's joint acceleration. ``window``: the filter's width in s (default: sized so
    that the filter's term q' σ⃛ stays within FILTER_SHARE of the jerk limits, then widened up to
    ``tries`` times while the motion at the 1 kHz command rate exceeds the jerk limits)."""
    from pathgraph.plans.plan import Motion

    pieces = tuple(pieces)
    if not pieces:
        return pieces
    acc_start = None
    if lead is not None:
        _, _, ddq_lead, _, _ = lead.state(np.array([lead.t0 + lead.duration]))
        p0 = pieces[0]
        d1, d2 = p0.path(p0.s0, 1), p0.path(p0.s0, 2)
        sd0 = float(p0.profile.sd[0])
        acc_start = float(d1 @ (ddq_lead[0] - d2 * sd0**2) / max(float(d1 @ d1), 1e-300))
    legs = _legs(pieces)
    J = getattr(robot, "jerk_limit", None)
    w = window
    if w is None:
        w = MIN_WINDOW if J is None else max(_window(leg, J) for leg in legs)
    w = float(np.clip(w, MIN_WINDOW, MAX_WINDOW))
    best = None
    t_start = pieces[0].t0
    for attempt in range(1 if window is not None or J is None else tries):
        out = _filtered(legs, w, t_start, acc_start)
        if J is None or window is not None:
            return out
        ratio = command_rate_ratios(robot, Motion(out if lead is None else (lead,) + out), dt)["jerk"]["value"]
        if best is not None and ratio > 0.95 * best[0]:
            break  # a wider window does not help: the excess is the path's, not the filter's
        if best is None or ratio < best[0]:
            best = (ratio, out)
        if ratio <= 1.0 or w >= MAX_WINDOW:
            break
        w = min(MAX_WINDOW, w * 1.6)
    return best[1]


def jerk_window(robot, route, planes, profiles) -> float:
    """The filter window :func:`jerk_limited` starts from for a route's time-optimal ``profiles`` (the
    steps' ``ratio``: None for a stop), from the paths of ``planes``; MIN_WINDOW without jerk limits."""
    J = getattr(robot, "jerk_limit", None)
    if J is None:
        return MIN_WINDOW
    steps = [
        _Step(plane.path, prof, "start" if k == 0 else ("stop" if step.ratio is None else "at-speed"), step.ratio)
        for k, (step, plane, prof) in enumerate(zip(route, planes, profiles))
    ]
    legs = _legs(steps)
    return float(np.clip(max(_window(leg, J) for leg in legs), MIN_WINDOW, MAX_WINDOW))


@dataclass(frozen=True)
class _Step:
    path: object
    profile: object
    entry: str
    ratio: float | None


def _legs(pieces) -> list[list]:
    """``pieces`` (or anything with ``entry``) split into legs: a new leg at every stop."""
    legs = [[]]
    for p in pieces:
        if legs[-1] and p.entry == "stop":
            legs.append([])
        legs[-1].append(p)
    return legs


def _scales(leg) -> list[float]:
    """c_k of each piece of a leg (dσ = c_k ds; c_0 = 1, c_k = c_{k-1} / r_k at the switch into piece k)."""
    out = [1.0]
    for p in leg[1:]:
        out.append(out[-1] / (p.ratio if p.ratio else 1.0))
    return out


def _window(leg, J) -> float:
    """w with max_j |Q'_j| · (range of σ̈) / w = FILTER_SHARE · J_j over the leg."""
    amax, amin, need = 0.0, 0.0, 0.0
    for p, c in zip(leg, _scales(leg)):
        sdd = np.asarray(p.profile.sdd, float) * c
        if sdd.size:
            amax, amin = max(amax, float(sdd.max())), min(amin, float(sdd.min()))
        dq = np.abs(np.asarray(p.path(p.profile.s, 1), float)) / c
        need = max(need, float(np.max(dq / J)))
    return need * (amax - amin) / FILTER_SHARE


def _filtered(legs, w: float, t_start: float = 0.0, acc_start=None):
    """The pieces of every leg with FilteredProfiles of window ``w``, the first from ``t_start``."""
    out, t_leg = [], t_start
    for n, leg in enumerate(legs):
        tb, sig, vel, acc, spans = [], [], [], [], []
        sigma, t = 0.0, 0.0
        for p, c in zip(leg, _scales(leg)):
            prof = p.profile
            T = prof.times()
            s = np.asarray(prof.s, float)
            tb.append(t + T[:-1])
            sig.append(sigma + c * (s[:-1] - s[0]))
            vel.append(c * np.asarray(prof.sd[:-1], float))
            acc.append(c * np.asarray(prof.sdd, float))
            spans.append((p, c, sigma, sigma + c * (s - s[0])))
            sigma += c * (s[-1] - s[0])
            t += float(T[-1])
        tb = np.append(np.concatenate(tb), t)
        first, last = leg[0].profile, leg[-1].profile
        L = _Leg(
            tb,
            np.append(np.concatenate(sig), sigma),
            np.append(np.concatenate(vel), last.sd[-1] * c),
            np.append(np.concatenate(acc), 0.0),
            rest_start=float(first.sd[0]) <= 1e-12,
            rest_end=float(last.sd[-1]) <= 1e-12,
            h=w / 2,
            acc_start=acc_start if n == 0 else None,
        )
        grids = np.concatenate([g for *_, g in spans])
        times = L.time_of(grids)
        at = 0
        for k, (p, c, sigma0, g) in enumerate(spans):
            tk = times[at : at + g.size].copy()
            at += g.size
            u0 = 0.0 if k == 0 else tk[0]
            u1 = L.duration if k == len(spans) - 1 else tk[-1]
            tk[0], tk[-1] = u0, u1
            _, vk, ak = L.state(tk)
            prof = FilteredProfile(
                p.profile.ras,
                np.asarray(p.profile.s, float),
                np.maximum(vk / c, 0.0),
                ak[:-1] / c,
                1.0,
                L,
                c,
                sigma0,
                float(u0),
                float(u1),
                w,
            )
            object.__setattr__(prof, "_times", tk - u0)
            out.append(replace(p, profile=prof, t0=t_leg + float(u0)))
        t_leg += L.duration
    return tuple(out)
