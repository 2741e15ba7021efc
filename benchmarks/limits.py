"""Benchmarks of robot limits: one function per section, ``main()`` runs them in order.

Sections:
- ``asymmetric_vs_toppra``: reach-avoid sets with asymmetric lower/upper torque bounds against toppra's
  controllable sets with the same bounds (``JointTorqueConstraint`` takes them as a (dof, 2) array),
  on random Panda splines: the largest relative difference in ṡ (goal <= 1e-6).

- ``mbm_plans``: Panda plans with Franka's limits (acceleration and jerk included, so the default profile
  is jerk-limited) on MotionBenchMaker test problems (instances 51+ of each family; the robot-level
  library never saw any instance), against the same problems planned without them (the MotionBenchMaker
  Panda without acceleration or jerk limits, time-optimal, on the cached robot-level library): the largest
  joint acceleration and jerk over Franka's limits at the 1 kHz command rate (goal <= 1.0), and the
  duration of each jerk-limited plan against the time-optimal duration of its own route (margin 0, no
  switch caps: ``Planner.route_duration(plan, profile="time-optimal")``), median and p95 (goal <= 1.15x).

Add a section: write ``def section(args) -> None`` that prints its figures, and list it in ``SECTIONS``.

Usage: ``PYTHONPATH=. python benchmarks/limits.py [--paths 20] [--n-grid 200] [--problems 10] [--only SECTION]``
(about 10 minutes on 2 cores, the first run builds a 3,000-primitive library with Franka's limits, ~2 min).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time

import numpy as np
import pinocchio as pin

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pathgraph as pg  # noqa: E402
from library_builders.build import BuildOptions  # noqa: E402
from pathgraph.plans.jerk import command_rate_ratios  # noqa: E402
from pathgraph.geometry.problem import load_problems, mbm_robot  # noqa: E402
from pipeline import shared  # noqa: E402
from workcell import CACHE, FAMILIES, build, in_range, pct  # noqa: E402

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
    cons = [
        tc.JointVelocityConstraint(np.stack([-robot.velocity_limit, robot.velocity_limit], 1)),
        tc.JointTorqueConstraint(
            lambda q, v, a: pin.rnea(robot.model, data, q, v, a), np.stack(robot.torque_bounds, 1), np.zeros(robot.dof)
        ),
    ]
    inst = ta.algorithm.TOPPRA(
        cons, path, gridpoints=grid, solver_wrapper="seidel", parametrizer="ParametrizeConstAccel"
    )
    return inst.compute_controllable_sets(0.0, 0.0)


def _rel_diff(ours_x, ref_x, scale):
    """Largest relative difference in ṡ of two ṡ² bounds, floored at 1e-3 ``scale`` near ṡ = 0 (as the tests)."""
    sq = lambda x: np.sqrt(np.where(np.asarray(x) < 1e-12 * scale**2, 0.0, x))  # noqa: E731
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
            skipped += 1  # infeasible for both (gravity outside the bounds somewhere)
            continue
        scale = float(np.sqrt(K[:, 1]).max())
        worst = max(worst, _rel_diff(ras.x_upper, K[:, 1], scale), _rel_diff(ras.x_lower, K[:, 0], scale))
    n = args.paths - skipped
    print(
        f"## sets with asymmetric bounds vs toppra's with the same lower/upper bounds "
        f"({n} random Panda paths, N = {args.n_grid}, torque + velocity; {skipped} infeasible skipped)"
    )
    print(f"max relative difference in ṡ: {worst:.2e} (goal <= 1e-6): {'ok' if worst <= 1e-6 else 'FAILED'}")
    print(f"time per path: pathgraph {t_ours / args.paths * 1e3:.1f} ms, toppra {t_ref / args.paths * 1e3:.1f} ms")


def _robot_library(robot, name: str, primitives: int):
    """The robot-level library ``benchmarks/.cache/NAME`` for ``robot`` (built here when missing)."""
    urdf = os.path.join(shared("data", "motionbenchmaker"), "robots", "panda", "panda.urdf")
    path = os.path.join(CACHE, name)
    os.makedirs(CACHE, exist_ok=True)
    b = build(robot, path, BuildOptions(primitives=primitives, seed=1), urdf, 1)
    took = "" if b["seconds"] is None else f", built in {b['seconds']:.0f} s"
    print(f"library {path}: {b['primitives']} primitives ({b['status']}{took})", flush=True)
    return pg.Library.open(path, robot=robot)


def mbm_plans(args) -> None:
    """Franka-limited plans on MotionBenchMaker test problems: acceleration and jerk at 1 kHz, durations."""
    root = shared("data", "motionbenchmaker")
    old = mbm_robot(root)  # as it was before limits were kept: no acceleration or jerk limits
    franka = old.with_limits(
        acceleration_limit=pg.geometry.robot.PANDA_LIMITS["acceleration_limit"],
        jerk_limit=pg.geometry.robot.PANDA_LIMITS["jerk_limit"],
    )
    lib = _robot_library(franka, f"limits-robot-only-franka-{args.primitives}.db", args.primitives)
    before = _robot_library(old, f"workcell-robot-only-panda-{args.primitives}.db", args.primitives)
    rows = {"jerk-limited": [], "before": []}
    durations = []
    t0 = time.perf_counter()
    for fam in FAMILIES:
        probs = in_range(load_problems(os.path.join(root, "panda", fam), old.joint_names), (51, 100))
        for p in probs[: args.problems]:
            for key, L in (("jerk-limited", lib), ("before", before)):
                try:
                    plan = L.plan(p.start, p.goal, p.scene, timeout=args.timeout)
                except pg.PathgraphError as exc:
                    rows[key].append({"ok": False, "error": str(exc)})
                    continue
                if not plan.ok:
                    rows[key].append({"ok": False, "error": plan.reason})
                    continue
                r = command_rate_ratios(franka, plan.motion)
                rows[key].append(
                    {
                        "ok": True,
                        "acc": r["acceleration"]["value"],
                        "jerk": r["jerk"]["value"],
                        "duration": plan.duration,
                        "method": plan.method,
                        "profile": plan.pieces and type(plan.pieces[0].profile).__name__,
                    }
                )
                if key == "jerk-limited":
                    ref = L.planner.route_duration(plan, profile="time-optimal")
                    if ref:
                        durations.append(plan.duration / ref)
    n = args.problems * len(FAMILIES)
    print(
        f"## Panda plans with Franka's limits on MotionBenchMaker problems ({', '.join(FAMILIES)}, "
        f"instances 51-{50 + args.problems}; {time.perf_counter() - t0:.0f} s)"
    )
    print("| plans | ok | max acceleration / limit (1 kHz) | max jerk / limit (1 kHz) | median duration | goal |")
    print("|---|---|---|---|---|---|")
    for key, label in (
        ("before", "before the jerk-limited profiles (no acceleration/jerk limits, time-optimal)"),
        ("jerk-limited", "Franka's limits, jerk-limited (default)"),
    ):
        ok = [r for r in rows[key] if r["ok"]]
        acc = max((r["acc"] for r in ok), default=float("nan"))
        jerk = max((r["jerk"] for r in ok), default=float("nan"))
        goal = "" if key == "before" else ("met" if acc <= 1 + 1e-6 and jerk <= 1 + 1e-6 else "NOT met")
        med = float(np.median([r["duration"] for r in ok])) if ok else float("nan")
        print(f"| {label} | {len(ok)}/{n} | {acc:.4f} | {jerk:.4f} | {med:.2f} s | {goal} |")
    fails = [r["error"] for r in rows["jerk-limited"] if not r["ok"]]
    if fails:
        print(f"jerk-limited plans not ok: {len(fails)}; first: {fails[0][:160]}")
    d = np.array(durations)
    if d.size:
        print(
            f"duration of jerk-limited plans / the time-optimal duration of the same route (margin 0): median "
            f"{np.median(d):.3f}, p95 {pct(d, 95):.3f}, max {d.max():.3f} over {d.size} plans (goal: median <= 1.15): "
            f"{'met' if np.median(d) <= 1.15 else 'NOT met'}"
        )


SECTIONS = {"asymmetric_vs_toppra": asymmetric_vs_toppra, "mbm_plans": mbm_plans}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=20)
    ap.add_argument("--n-grid", type=int, default=200)
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--problems", type=int, default=10, help="test problems per MotionBenchMaker family")
    ap.add_argument("--primitives", type=int, default=3000, help="robot-level library size")
    ap.add_argument("--timeout", type=float, default=5.0, help="query budget (s)")
    ap.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these sections")
    args = ap.parse_args(argv)
    for name, section in SECTIONS.items():
        if args.only is None or name in args.only:
            section(args)


if __name__ == "__main__":
    main()
