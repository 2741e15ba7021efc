"""The paper's §4 example end to end: the planar arm, paths A and B, their switch, I_A, I_B, I*, the
switched closed loop under full dynamics, and Figs. 1-4."""

from __future__ import annotations

import os
from dataclasses import dataclass

import networkx as nx
import numpy as np

from pathgraph.phase.control import ActuationLaw, BlendedActuation, SwitchActuation, switch_actuation
from pathgraph.geometry.path import LinearPath, PolynomialPath
from pathgraph.geometry.robot import Robot
from pathgraph.phase.sets import ReachAvoidSet, make_grid, phase_plane
from pathgraph.phase.simulation import SimulationResult, simulate_switched
from pathgraph.library.switching import Switch, SwitchingSlices, find_switches, switching_slices

#: q_A and q_B exactly as printed in §4.
PATH_A_COEFFS = [[-1.57, 3.32, 0.0], [-0.00505, 8.984, -9.854]]
PATH_B_ENDS = ([-2.0, 2.5711], [2.18, 1.4764])
#: The printed coefficients are rounded: A and B pass 2.9e-4 rad apart at s = 0.5, so the joint-space
#: tolerance of condition (i) must exceed that.
SWITCH_TOL = 1e-3
#: Targets (the paper does not print them): A arrives at rest, B arrives with ṡ in [4, 6].
TARGET_A = (0.0, 0.0)
TARGET_B = (4.0, 6.0)
#: The paper's printed values, for comparison.
PAPER = {
    "s_a": 0.5,
    "s_b": 0.5,
    "ratio": 0.7943,
    "I_A": (0.0, 5.75),
    "I_B": (0.95, 6.6),
    "I_B_in_A_as_printed": (0.7546, 5.29),
}


@dataclass(frozen=True)
class PaperExample:
    robot: Robot
    path_a: PolynomialPath
    path_b: LinearPath
    switch: Switch
    ras_a: ReachAvoidSet  # R_A for X_T^A
    ras_b: ReachAvoidSet  # R_B for X_T^B
    ras_a_star: ReachAvoidSet  # R_A(X*): states of A that reach I* at the switch
    slices: SwitchingSlices
    actuation: SwitchActuation  # eqs. 23-24 at the switch
    on_a: SimulationResult
    on_b: SimulationResult
    graph: nx.DiGraph


def switch_graph(switch: Switch, i_star) -> nx.DiGraph:
    """Fig. 4: the directed graph of A's and B's endpoints and their switch point C."""
    g = nx.DiGraph()
    g.add_node("A1", path="A", s=0.0)
    g.add_node("A2", path="A", s=1.0)
    g.add_node("B1", path="B", s=0.0)
    g.add_node("B2", path="B", s=1.0)
    g.add_node(
        "C", path="A,B", s_a=switch.s_a, s_b=switch.s_b, ratio=switch.ratio, at_speed=switch.at_speed, I_star=i_star
    )
    g.add_edge("A1", "C", path="A", s=(0.0, switch.s_a))
    g.add_edge("C", "A2", path="A", s=(switch.s_a, 1.0))
    g.add_edge("B1", "C", path="B", s=(0.0, switch.s_b))
    g.add_edge("C", "B2", path="B", s=(switch.s_b, 1.0))
    return g


def run(n_grid: int = 1000, dt: float = 5e-4) -> PaperExample:
    """Reproduce §4: switch points, intervals and a full-dynamics closed loop of the switched path A -> B."""
    robot = Robot.planar_2link()
    path_a = PolynomialPath(PATH_A_COEFFS)
    path_b = LinearPath(*PATH_B_ENDS)
    switches = find_switches(path_a, path_b, tol=SWITCH_TOL)
    if len(switches) != 1:
        raise RuntimeError(f"expected the paper's single switch, found {len(switches)}")
    sw = switches[0]
    plane_a = phase_plane(robot, path_a, grid=make_grid(n_grid, sw.s_a))
    plane_b = phase_plane(robot, path_b, grid=make_grid(n_grid, sw.s_b))
    ras_a = plane_a.reach_avoid_set(TARGET_A)
    ras_b = plane_b.reach_avoid_set(TARGET_B)
    slices = switching_slices(ras_a, ras_b, sw)
    if slices.I_star is None:
        raise RuntimeError("I* is empty under these limits")
    ras_a_star = plane_a.reach_avoid_set(slices.I_star, s_target=sw.s_a)
    law_a = ActuationLaw(ras_a_star)
    # the actuation A's feedback has at the switch decides B's (eq. 23); the closed loop is run once on A
    # to learn the state it arrives in, then the switched loop is run with λ_B blended from λ_B*
    probe, _ = simulate_switched(plane_a, law_a, sw, plane_b, ActuationLaw(ras_b), 0.0, 0.0, dt=dt)
    sd_at_switch = float(probe.sd[-1])
    act = switch_actuation(plane_a, plane_b, sw, sd_at_switch, law_a.lam(sw.s_a, sd_at_switch))
    law_b = BlendedActuation(ActuationLaw(ras_b), act.lam_b, sw.s_b)
    on_a, on_b = simulate_switched(plane_a, law_a, sw, plane_b, law_b, 0.0, 0.0, dt=dt)
    return PaperExample(
        robot, path_a, path_b, sw, ras_a, ras_b, ras_a_star, slices, act, on_a, on_b, switch_graph(sw, slices.I_star)
    )


def _torque_text(robot) -> str:
    """``(6.5, 3.5)`` for symmetric limits ±τmax, else the bounds ``[lower, upper]`` per joint."""
    if robot.torque_symmetric:
        return str(tuple(float(t) for t in robot.torque_limit))
    return ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in zip(*robot.torque_bounds))


def report(ex: PaperExample) -> str:
    """The §4 numbers beside the paper's."""
    f = lambda w: "empty" if w is None else f"[{w[0]:.4f}, {w[1]:.4f}]"  # noqa: E731
    sl, sw, act = ex.slices, ex.switch, ex.actuation
    lines = [
        f"torque limits {_torque_text(ex.robot)} N·m; targets X_T^A ṡ in {TARGET_A}, X_T^B ṡ in {TARGET_B}",
        f"switch      s_a = {sw.s_a:.5f}, s_b = {sw.s_b:.5f} (paper 0.5, 0.5); gap {sw.distance:.2e} rad",
        f"ratio       {sw.ratio:.5f} (paper {PAPER['ratio']}); at speed: {sw.at_speed}",
        f"I_A         {f(sl.I_A)}  (paper {f(PAPER['I_A'])})",
        f"I_B         {f(sl.I_B)}  (paper {f(PAPER['I_B'])})",
        f"I_B in A    {f(sl.I_B_in_A)} = I_B / ratio  (paper prints {f(PAPER['I_B_in_A_as_printed'])}, "
        f"from I_B x ratio)",
        f"reachable   {f(sl.reachable)} from rest at s = 0 (condition iv)",
        f"I*          {f(sl.I_star)}",
        f"at switch   ṡ_A = {np.sqrt(act.x_a):.4f}, λ_A = {act.lam_a:.3f}, u_A* = {act.u_a:.3f}, "
        f"u_B* = {act.u_b:.3f} in [D_B, A_B] = [{act.D_b:.3f}, {act.A_b:.3f}] (eq. 24: {act.feasible}), "
        f"λ_B* = {act.lam_b:.3f}, torque step {act.torque_jump:.3f} N·m",
        f"closed loop A: {ex.on_a.outcome}, B: {ex.on_b.outcome} at ṡ = {ex.on_b.final[1]:.4f}; "
        f"max |τ|/τmax {max(ex.on_a.torque_ratio(ex.robot), ex.on_b.torque_ratio(ex.robot)):.4f}",
    ]
    return "\n".join(lines)


def figures(ex: PaperExample, out_dir: str) -> list[str]:
    """Figs. 1-4 of the paper as PNG files in ``out_dir``."""
    from pathgraph.faces.plotting import plot_phase_plane, save_figure  # first: it checks the plot extra
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    sw = ex.switch
    sa = np.linspace(0, 1, 400)
    qa, qb = ex.path_a(sa), ex.path_b(sa)
    switched = np.concatenate([ex.path_a(np.linspace(0, sw.s_a, 200)), ex.path_b(np.linspace(sw.s_b, 1, 200))])
    paths = []

    fig, ax = plt.subplots(figsize=(6, 5))  # Fig. 1
    ax.plot(qa[:, 0], qa[:, 1], label="path A")
    ax.plot(qb[:, 0], qb[:, 1], label="path B")
    ax.plot(switched[:, 0], switched[:, 1], color="purple", lw=3, alpha=0.5, label="switched path A → B")
    for name, q in (("A1", qa[0]), ("A2", qa[-1]), ("B1", qb[0]), ("B2", qb[-1]), ("C", ex.path_a(sw.s_a))):
        ax.plot(*q, "ko", ms=4)
        ax.annotate(name, q, textcoords="offset points", xytext=(5, 5))
    ax.set_xlabel("q1 (rad)")
    ax.set_ylabel("q2 (rad)")
    ax.set_title("Fig. 1: paths in joint space")
    ax.legend()
    paths.append(save_figure(fig, os.path.join(out_dir, "fig1_joint_space.png")))

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5), sharex=True, sharey=True)  # Fig. 2
    for ax, (title, q, color) in zip(
        axes,
        (("(a) path A", qa, "tab:blue"), ("(b) path B", qb, "tab:orange"), ("(c) switched path", switched, "purple")),
    ):
        elbow = ex.robot.frame_position(q, "elbow")
        tip = ex.robot.frame_position(q, "ee")
        if title.startswith("(c)"):
            for other, c in ((qa, "tab:blue"), (qb, "tab:orange")):
                ax.plot(*ex.robot.frame_position(other, "ee")[:, :2].T, color=c, lw=1, alpha=0.5)
        ax.plot(tip[:, 0], tip[:, 1], color=color, lw=2)
        for k in np.linspace(0, len(q) - 1, 9).astype(int):
            ax.plot(
                [0, elbow[k, 0], tip[k, 0]],
                [0, elbow[k, 1], tip[k, 1]],
                "-o",
                color="0.3",
                ms=3,
                lw=1,
                alpha=0.3 + 0.7 * k / (len(q) - 1),
            )
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m), gravity -y")
    fig.suptitle("Fig. 2: the arm in its workspace")
    fig.tight_layout()
    paths.append(save_figure(fig, os.path.join(out_dir, "fig2_workspace.png")))

    fig, (axa, axb) = plt.subplots(1, 2, figsize=(13, 5))  # Fig. 3
    plot_phase_plane(ex.ras_a, ax=axa, title="(a) path A: R_A, R_A(I*) and the trajectory to I*")
    star = ex.ras_a_star
    axa.fill_between(star.s, star.lower, star.upper, where=star.mask, color="0.5", alpha=0.4, label="R_A(I*)")
    axa.plot(star.s, star.upper, color="tab:orange", lw=1.2)
    axa.plot(star.s, star.lower, color="tab:orange", lw=1.2)
    lo, hi = ex.slices.I_star
    axa.plot([sw.s_a, sw.s_a], [lo, hi], color="purple", lw=5, label="I*")
    axa.plot(ex.on_a.s, ex.on_a.sd, "k", lw=1.5, label="closed loop (aba)")
    axa.set_xlim(0, 1)
    axa.legend(loc="upper right", fontsize=8)
    plot_phase_plane(ex.ras_b, ax=axb, title="(b) path B: R_B, I_B and the trajectory from C")
    ib = ex.slices.I_B
    axb.plot([sw.s_b, sw.s_b], ib, color="tab:green", lw=5, label="I_B")
    axb.plot(ex.on_b.s, ex.on_b.sd, "k", lw=1.5, label="closed loop (aba)")
    axb.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    paths.append(save_figure(fig, os.path.join(out_dir, "fig3_phase_planes.png")))

    fig, ax = plt.subplots(figsize=(6, 4))  # Fig. 4
    pos = {"A1": (0, 1), "B1": (0, -1), "C": (1, 0), "A2": (2, 1), "B2": (2, -1)}
    colors = {"A": "tab:blue", "B": "tab:orange"}
    nx.draw_networkx_nodes(ex.graph, pos, ax=ax, node_color="white", edgecolors="k", node_size=900)
    nx.draw_networkx_labels(ex.graph, pos, ax=ax)
    nx.draw_networkx_edges(
        ex.graph,
        pos,
        ax=ax,
        node_size=900,
        arrowsize=20,
        width=2,
        edge_color=[colors[d["path"]] for _, _, d in ex.graph.edges(data=True)],
    )
    ax.set_title(f"Fig. 4: switch graph (C: ṡ_B = {sw.ratio:.4f} ṡ_A)")
    ax.axis("off")
    paths.append(save_figure(fig, os.path.join(out_dir, "fig4_graph.png")))
    return paths
