"""The main demo: a Panda reach-avoid set with its time-optimal and λ = 0.5 profiles."""

from __future__ import annotations

import numpy as np

from pathgraph.phase.overshoot import limit_ratio
from pathgraph.geometry.path import SplinePath
from pathgraph.geometry.robot import Robot
from pathgraph.phase.sets import reach_avoid_set

DEMO_WAYPOINTS = np.array(
    [
        [0.0, -0.6, 0.0, -2.2, 0.0, 1.6, 0.8],
        [0.8, -0.2, 0.4, -1.8, 0.3, 1.9, 0.2],
        [1.4, 0.3, 0.2, -1.2, -0.4, 2.2, -0.5],
        [1.9, 0.1, -0.3, -1.6, 0.2, 2.6, 0.4],
    ]
)


def run_demo(out: str = "pathgraph-demo.png", n_grid: int = 400) -> dict:
    """Compute the set, two profiles and their trajectories; write the figure to ``out`` (atomically)."""
    from pathgraph.faces.plotting import plot_limits, plot_phase_plane, save_figure  # first: it checks the plot extra
    import matplotlib.pyplot as plt

    robot = Robot.from_example("panda")
    path = SplinePath(DEMO_WAYPOINTS)
    ras = reach_avoid_set(robot, path, target=(0.0, 0.0), n_grid=n_grid)
    fastest = ras.time_optimal(0.0)
    calm = ras.profile(0.0, lam=0.5)
    traj = fastest.trajectory(dt=0.005)
    fig = plt.figure(figsize=(10, 7.5))
    grid = fig.add_gridspec(3, 1, height_ratios=[2.2, 1, 1])
    plot_phase_plane(
        ras,
        [fastest, calm],
        ax=fig.add_subplot(grid[0]),
        title=f"Panda, spline through {len(DEMO_WAYPOINTS)} waypoints, "
        f"{' + '.join(ras.plane.constraints)} limits, N = {n_grid}",
    )
    ax1 = fig.add_subplot(grid[1])
    plot_limits(traj, robot, axes=[ax1, fig.add_subplot(grid[2], sharex=ax1)])
    fig.tight_layout()
    save_figure(fig, out)
    return {
        "out": out,
        "time_optimal_s": fastest.duration,
        "lambda_0.5_s": calm.duration,
        "slice_at_0.5": ras.slice(0.5),
        "dense_limit_ratio": limit_ratio(fastest, 10),
    }
