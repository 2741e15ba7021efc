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
from pathgraph.faces.drawing import plan_figure, torque_fraction  # noqa: E402


def save_figure(fig, out, dpi: int = 110):
    """Write ``fig`` to the file ``out`` atomically (a temporary file in the same folder, then a rename), or
    as PNG into ``out`` if it is a binary file object; the figure is closed. Returns ``out``."""
    try:
        if not isinstance(out, (str, os.PathLike)):
            fig.savefig(out, dpi=dpi, format="png")
            return out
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


def plot_limits(traj, robot, axes=None):
    """Joint velocities and torques over time as fractions of their limits."""
    if axes is None:
        _, axes = plt.subplots(2, 1, sharex=True)
    for j, name in enumerate(traj.joint_names):
        axes[0].plot(traj.t, traj.dq[:, j] / robot.velocity_limit[j], lw=1, label=name)
        axes[1].plot(traj.t, torque_fraction(robot, traj.tau)[:, j], lw=1, label=name)
    for ax, what in zip(axes, ("q̇ / q̇max", "τ / τmax")):
        ax.axhline(1, color="k", ls="--", lw=0.8)
        ax.axhline(-1, color="k", ls="--", lw=0.8)
        ax.set_ylabel(what)
    axes[1].set_xlabel("t (s)")
    # Outside the axes, to their right: inside, seven joints' entries cover the curves.
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return axes


def plot_plan(plan, robot, out: str) -> str:
    """A plan's figure (:func:`draw_plan` of pathgraph.faces.drawing.plan_figure) written to ``out``."""
    return draw_plan(plan_figure(plan, robot), out)


def warm_drawing() -> None:
    """Draw a small figure of every kind of artist :func:`draw_plan` uses into memory: what matplotlib loads
    on its first drawing (its fonts, the modules of its artists) paid before the data arrives
    (pathgraph/faces/drawing.py's child does this while the command plans)."""
    import io

    x = np.linspace(0.0, 1.0, 3)
    figure = {"method": "warm", "duration": 1.0, "t": x, "q": x[:, None], "dq": x[:, None], "tau": x[:, None]}
    figure["joint_names"] = ["j"]
    figure["pieces"] = [{"s": x, "lower": x, "upper": x, "profile_s": x, "profile_sd": x, "length": 1.0, "t0": 0.0}] * 2
    draw_plan(figure, io.BytesIO(), dpi=20)


def draw_plan(figure: dict, out, dpi: int = 110):
    """A plan's figure from its data (pathgraph.faces.drawing.plan_figure): the phase plane along the route
    (each piece's reach-avoid band and the chosen profile, against time-scaled route position) and q, q̇, τ
    against time with their limits."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 11))
    # fixed margins: a layout engine draws the figure once more to measure it (a third of the CLI's plot time)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.045, top=0.975, hspace=0.32)
    ax = axes[0]
    offset = 0.0
    pieces = figure["pieces"]
    for k, p in enumerate(pieces):
        x = offset + p["s"]
        label = "reach-avoid set R" if k == 0 else None
        ax.fill_between(x, p["lower"], p["upper"], color="tab:blue", alpha=0.25, label=label)
        label = "chosen profile" if k == 0 else None
        ax.plot(offset + p["profile_s"], p["profile_sd"], color="tab:red", lw=1.5, label=label)
        offset += p["length"]
        if k + 1 < len(pieces):
            ax.axvline(offset, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("route position (sum of s along the pieces; dotted: switches)")
    ax.set_ylabel("ṡ")
    ax.set_title(f"{figure['method']}: {plural(len(pieces), 'piece')}, {figure['duration']:.3f} s")
    ax.legend(loc="upper right")
    t = figure["t"]
    for ax, values, limit, label in (
        (axes[1], figure["q"], None, "q [rad]"),
        (axes[2], figure["dq"], 1.0, "q̇ / limit"),
        (axes[3], figure["tau"], 1.0, "τ / limit"),
    ):
        for j in range(values.shape[1]):
            ax.plot(t, values[:, j], lw=1, label=figure["joint_names"][j])
        if limit is not None:
            for y in (-limit, limit):
                ax.axhline(y, color="k", lw=0.8, ls="--")
        for p in pieces[1:]:
            ax.axvline(p["t0"], color="0.6", lw=0.6, ls=":")
        ax.set_ylabel(label)
        ax.set_xlabel("t [s]")
    axes[1].legend(fontsize=7, ncol=4, loc="best")
    return save_figure(fig, out, dpi=dpi)
