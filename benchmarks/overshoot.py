"""Limits between grid points: the largest torque and joint-speed ratio (value / limit) of time-optimal
Panda trajectories sampled 10x finer than the grid, for collocation and interpolation, N = 50 ... 1000.

    python benchmarks/overshoot.py [--paths 5] [--oversample 10]

The README's statement of the tolerance (and the test's 2% at N = 200 with interpolation) comes from here.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import pathgraph as pg  # noqa: E402
from pathgraph.phase.overshoot import dense_trajectory  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=5)
    ap.add_argument("--oversample", type=int, default=10)
    args = ap.parse_args()
    robot = pg.Robot.from_example("panda")
    rng = np.random.default_rng(5)
    lo, hi = robot.position_lower, robot.position_upper
    paths = [pg.SplinePath(lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(5, 7))) for _ in range(args.paths)]
    print(
        f"{args.paths} random Panda splines, torque + velocity limits, {args.oversample}x the grid; "
        "worst ratio over paths (1.0 = at the limit)"
    )
    print(f"{'N':>6} {'collocation torque':>19} {'velocity':>9} {'interpolation torque':>21} {'velocity':>9}")
    for n in (50, 100, 200, 1000):
        row = []
        for disc in ("collocation", "interpolation"):
            worst_t = worst_v = 0.0
            for p in paths:
                prof = pg.reach_avoid_set(
                    robot, p, n_grid=n, discretization=disc, constraints=("torque", "velocity")
                ).time_optimal()
                tr = dense_trajectory(prof, args.oversample)
                worst_t = max(worst_t, float(np.max(robot.torque_ratio(tr.tau))))
                worst_v = max(worst_v, float(np.max(np.abs(tr.dq) / robot.velocity_limit)))
            row += [worst_t, worst_v]
        print(f"{n:>6} {row[0]:>19.4f} {row[1]:>9.4f} {row[2]:>21.4f} {row[3]:>9.4f}", flush=True)


if __name__ == "__main__":
    main()
