"""Figures: the phase plane with its sets and profiles, and a trajectory against its limits."""

from __future__ import annotations

from pathgraph._extras import require_extra

require_extra("plot", "pathgraph.faces.plotting")  # matplotlib: else one clear error naming the extra

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import os  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pathgraph._files import atomic_path  # noqa: E402
from pathgraph._text import plural  # noqa: E402


def save_figure(fig, out: str, dpi: int = 110) -> str:
    """Write ``fig`` to ``out`` atomically (a temporary file in the same folder, then a rename)."""
    try:
        with atomic_path(out, suffix=os.path.splitext(out)[1] or ".png") as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return out


def plot_phase_plane(ras, profiles=(), ax=None, title: str | None = None):
    """The admissible region's speed bound, the reach-avoid band R(X_T) and profiles in the (s, ṡ) plane."""
    ax = ax or plt.gca()
    adm = ras.plane.admissible()
    n = ras.s.size
    bound = np.where(adm.mask[:n], adm.upper[:n], np.nan)
    # Dashed and on top: where R(X_T) reaches the admissible bound the two coincide, and a solid line
    # under the band's edge would never be seen.
    ax.plot(adm.s[:n], bound, color="0.25", lw=1, ls="--", zorder=3, label="admissible bound (eq. 4)")
    ax.fill_between(
        ras.s, ras.lower, ras.upper, where=ras.mask, color="tab:blue", alpha=0.25, label="reach-avoid set R(X_T)"
    )
    ax.plot(ras.s, np.where(ras.mask, ras.upper, np.nan), color="tab:blue", lw=1.2)
    for prof in profiles:
        label = "time-optimal" if prof.lam == 1.0 else f"λ = {prof.lam:g} (eq. 6)"
        ax.plot(prof.s, prof.sd, lw=1.8, label=f"{label}: {prof.duration:.3f} s")
    lo, hi = ras.target
    # A marker at each end: a target at rest ([0, 0]) is a segment of length zero, and it sits on the
    # axes' edge (s = s_target), so it is drawn unclipped.
    ax.plot(
        [ras.s_target] * 2,
        [lo, hi],
        color="tab:red",
        lw=4,
        marker="o",
        ms=7,
        clip_on=False,
        zorder=4,
        label="target X_T",
    )
    ax.set_xlabel("s (path position)")
    ax.set_ylabel("ṡ (path speed, 1/s)")
    ax.set_xlim(0, ras.s_target)
    top = max(
        [float(ras.upper[ras.mask].max()) if not ras.empty else 1.0, hi if np.isfinite(hi) else 0.0]
        + [float(p.sd.max()) for p in profiles]
    )
    # The admissible bound in view too, but not its spikes (it can spike where a joint's M_j(s) = 0):
    # up to a quarter above the top of the set and the profiles.
    if np.any(np.isfinite(bound)):
        top = max(top, min(float(np.nanmax(bound)), 1.25 * top))
    ax.set_ylim(0, 1.12 * top)
    if title:
        ax.set_title(title)
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    return ax


def _torque_fraction(robot, tau):
    """τ as a signed fraction of its bounds: (τ - mid) / half-width of [lower, upper], ±1 at the bounds
    (τ / τmax for symmetric bounds)."""
    lower, upper = robot.torque_bounds
    if robot.torque_symmetric:
        return tau / upper
    return (tau - 0.5 * (lower + upper)) / (0.5 * (upper - lower))


def plot_limits(traj, robot, axes=None):
    """Joint velocities and torques over time as fractions of their limits."""
    if axes is None:
        _, axes = plt.subplots(2, 1, sharex=True)
    for j, name in enumerate(traj.joint_names):
        axes[0].plot(traj.t, traj.dq[:, j] / robot.velocity_limit[j], lw=1, label=name)
        axes[1].plot(traj.t, _torque_fraction(robot, traj.tau)[:, j], lw=1, label=name)
    for ax, what in zip(axes, ("q̇ / q̇max", "τ / τmax")):
        ax.axhline(1, color="k", ls="--", lw=0.8)
        ax.axhline(-1, color="k", ls="--", lw=0.8)
        ax.set_ylabel(what)
    axes[1].set_xlabel("t (s)")
    # Outside the axes, to their right: inside, seven joints' entries cover the curves.
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return axes


def plot_plan(plan, robot, out: str) -> str:
    """A plan's figure: the phase plane along the route (each piece's reach-avoid band and the chosen
    profile, against time-scaled route position) and q, q̇, τ against time with their limits."""
    if plan.trajectory is None or not plan.pieces:
        raise ValueError(f"the plan has no motion to plot: {plan.reason or 'goal equals start'}")
    fig, axes = plt.subplots(4, 1, figsize=(9, 11))
    # fixed margins: a layout engine draws the figure once more to measure it (a third of the CLI's plot time)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.045, top=0.975, hspace=0.32)
    ax = axes[0]
    offset = 0.0
    for k, p in enumerate(plan.pieces):
        ras = p.profile.ras
        m = (ras.s >= p.s0 - 1e-12) & ras.mask
        x = offset + (ras.s[m] - p.s0)
        ax.fill_between(
            x, ras.lower[m], ras.upper[m], color="tab:blue", alpha=0.25, label="reach-avoid set R" if k == 0 else None
        )
        ax.plot(
            offset + p.profile.s - p.s0,
            p.profile.sd,
            color="tab:red",
            lw=1.5,
            label="chosen profile" if k == 0 else None,
        )
        offset += p.s1 - p.s0
        if k + 1 < len(plan.pieces):
            ax.axvline(offset, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("route position (sum of s along the pieces; dotted: switches)")
    ax.set_ylabel("ṡ")
    ax.set_title(f"{plan.method}: {plural(len(plan.pieces), 'piece')}, {plan.duration:.3f} s")
    ax.legend(loc="upper right")
    tr = plan.trajectory
    for ax, values, limit, label in (
        (axes[1], tr.q, None, "q [rad]"),
        (axes[2], tr.dq / robot.velocity_limit, 1.0, "q̇ / limit"),
        (axes[3], _torque_fraction(robot, tr.tau), 1.0, "τ / limit"),
    ):
        for j in range(values.shape[1]):
            ax.plot(tr.t, values[:, j], lw=1, label=robot.joint_names[j])
        if limit is not None:
            for y in (-limit, limit):
                ax.axhline(y, color="k", lw=0.8, ls="--")
        for p in plan.pieces[1:]:
            ax.axvline(p.t0, color="0.6", lw=0.6, ls=":")
        ax.set_ylabel(label)
        ax.set_xlabel("t [s]")
    axes[1].legend(fontsize=7, ncol=4, loc="best")
    return save_figure(fig, out)
