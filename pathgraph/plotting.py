"""Figures: the phase plane with its sets and profiles, and a trajectory against its limits."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import os  # noqa: E402
import tempfile  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save_figure(fig, out: str, dpi: int = 110) -> str:
    """Write ``fig`` to ``out`` atomically (a temporary file in the same folder, then a rename)."""
    directory = os.path.dirname(os.path.abspath(out))
    fd, tmp = tempfile.mkstemp(suffix=os.path.splitext(out)[1] or ".png", dir=directory)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, out)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def plot_phase_plane(ras, profiles=(), ax=None, title: str | None = None):
    """The admissible region's speed bound, the reach-avoid band R(X_T) and profiles in the (s, ṡ) plane."""
    ax = ax or plt.gca()
    adm = ras.plane.admissible()
    n = ras.s.size
    ax.plot(adm.s[:n], np.where(adm.mask[:n], adm.upper[:n], np.nan), color="0.4", lw=1,
            label="admissible bound (eq. 4)")
    ax.fill_between(ras.s, ras.lower, ras.upper, where=ras.mask, color="tab:blue", alpha=0.25,
                    label="reach-avoid set R(X_T)")
    ax.plot(ras.s, np.where(ras.mask, ras.upper, np.nan), color="tab:blue", lw=1.2)
    for prof in profiles:
        label = "time-optimal" if prof.lam == 1.0 else f"λ = {prof.lam:g} (eq. 6)"
        ax.plot(prof.s, prof.sd, lw=1.8, label=f"{label}: {prof.duration:.3f} s")
    lo, hi = ras.target
    ax.plot([ras.s_target] * 2, [lo, hi], color="tab:red", lw=4, label="target X_T")
    ax.set_xlabel("s (path position)")
    ax.set_ylabel("ṡ (path speed, 1/s)")
    ax.set_xlim(0, ras.s_target)
    top = max([float(ras.upper[ras.mask].max()) if not ras.empty else 1.0, hi if np.isfinite(hi) else 0.0]
              + [float(p.sd.max()) for p in profiles])
    ax.set_ylim(0, 1.3 * top)          # the admissible bound can spike where a joint's M_j(s) = 0
    if title:
        ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    return ax


def plot_limits(traj, robot, axes=None):
    """Joint velocities and torques over time as fractions of their limits."""
    if axes is None:
        _, axes = plt.subplots(2, 1, sharex=True)
    for j, name in enumerate(traj.joint_names):
        axes[0].plot(traj.t, traj.dq[:, j] / robot.velocity_limit[j], lw=1, label=name)
        axes[1].plot(traj.t, traj.tau[:, j] / robot.torque_limit[j], lw=1, label=name)
    for ax, what in zip(axes, ("q̇ / q̇max", "τ / τmax")):
        ax.axhline(1, color="k", ls="--", lw=0.8)
        ax.axhline(-1, color="k", ls="--", lw=0.8)
        ax.set_ylabel(what)
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=6, ncol=4, loc="lower right")
    return axes
