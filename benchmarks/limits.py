"""Benchmarks of robot limits (issue 12): one function per section, ``main()`` runs them in order.

Sections:
- ``asymmetric_vs_toppra``: reach-avoid sets with asymmetric lower/upper torque bounds against toppra's
  controllable sets with the same bounds (``JointTorqueConstraint`` takes them as a (dof, 2) array),
  on random Panda splines: the largest relative difference in ṡ (goal <= 1e-6).

Add a section: write ``def section(args) -> None`` that prints its figures, and list it in ``SECTIONS``.

Usage: ``PYTHONPATH=. python benchmarks/limits.py [--paths 20] [--n-grid 200] [--only asymmetric_vs_toppra]``
"""
from __future__ import annotations

import argparse
import logging
import time

import numpy as np
import pinocchio as pin

import pathgraph as pg

#: Asymmetric Panda bounds (N·m): each interval holds the gravity load of the random paths below.
PANDA_LOWER = (-60.0, -80.0, -40.0, -70.0, -9.0, -12.0, -5.0)
PANDA_UPPER = (87.0, 50.0, 87.0, 30.0, 12.0, 7.0, 12.0)


def _random_spline(robot, rng, n_waypoints=4, spread=0.4):
    lo, hi = np.maximum(robot.position_lower, -3.0), np.minimum(robot.position_upper, 3.0)
    mid, half = 0.5 * (lo + hi), 0.5 * spread * (hi - lo)
    return pg.SplinePath(mid + half * rng.uniform(-1, 1, size=(n_waypoints, robot.dof)))


def _toppra_sets(robot, path, grid):
    import toppra as ta
    import toppra.constraint as tc
    data = robot.model.createData()
    cons = [tc.JointVelocityConstraint(np.stack([-robot.velocity_limit, robot.velocity_limit], 1)),
            tc.JointTorqueConstraint(lambda q, v, a: pin.rnea(robot.model, data, q, v, a),
                                     np.stack(robot.torque_bounds, 1), np.zeros(robot.dof))]
    inst = ta.algorithm.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel",
                               parametrizer="ParametrizeConstAccel")
    return inst.compute_controllable_sets(0.0, 0.0)


def _rel_diff(ours_x, ref_x, scale):
    """Largest relative difference in ṡ of two ṡ² bounds, floored at 1e-3 ``scale`` near ṡ = 0 (as the tests)."""
    sq = lambda x: np.sqrt(np.where(np.asarray(x) < 1e-12 * scale ** 2, 0.0, x))    # noqa: E731
    ours, ref = sq(ours_x), sq(ref_x)
    return float(np.max(np.abs(ours - ref) / np.maximum(ref, 1e-3 * scale)))


def asymmetric_vs_toppra(args) -> None:
    """Sets with asymmetric bounds vs toppra's with the same lower/upper bounds: max relative difference."""
    logging.getLogger("toppra").setLevel(logging.ERROR)
    robot = pg.Robot.from_example("panda").with_limits(torque_bounds=(PANDA_LOWER, PANDA_UPPER))
    rng = np.random.default_rng(args.seed)
    grid = np.linspace(0.0, 1.0, args.n_grid + 1)
    worst, skipped, t_ours, t_ref = 0.0, 0, 0.0, 0.0
    for _ in range(args.paths):
        path = _random_spline(robot, rng)
        t = time.perf_counter()
        K = _toppra_sets(robot, path, grid)
        t_ref += time.perf_counter() - t
        t = time.perf_counter()
        ras = pg.reach_avoid_set(robot, path, n_grid=args.n_grid, constraints=("torque", "velocity"))
        t_ours += time.perf_counter() - t
        if np.isnan(K).any() or ras.empty:
            skipped += 1                      # infeasible for both (gravity outside the bounds somewhere)
            continue
        scale = float(np.sqrt(K[:, 1]).max())
        worst = max(worst, _rel_diff(ras.x_upper, K[:, 1], scale), _rel_diff(ras.x_lower, K[:, 0], scale))
    n = args.paths - skipped
    print(f"## sets with asymmetric bounds vs toppra's with the same lower/upper bounds "
          f"({n} random Panda paths, N = {args.n_grid}, torque + velocity; {skipped} infeasible skipped)")
    print(f"max relative difference in ṡ: {worst:.2e} (goal <= 1e-6): {'ok' if worst <= 1e-6 else 'FAILED'}")
    print(f"time per path: pathgraph {t_ours / args.paths * 1e3:.1f} ms, toppra {t_ref / args.paths * 1e3:.1f} ms")


SECTIONS = {"asymmetric_vs_toppra": asymmetric_vs_toppra}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=20)
    ap.add_argument("--n-grid", type=int, default=200)
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these sections")
    args = ap.parse_args(argv)
    for name, section in SECTIONS.items():
        if args.only is None or name in args.only:
            section(args)


if __name__ == "__main__":
    main()
