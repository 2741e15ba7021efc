"""The fallback alone (``use_library=False``) against the RRTConnect + coal pipeline, per MotionBenchMaker family.

The issue "milliseconds, for real" asks the fallback to solve at least what the pipeline solves at 5 s, with
a median of 50 ms or less. In the same run, on the test instances (51 on) of every family in
``../shared/data``, with the dataset's Panda and its limits:

- **pipeline**: OMPL RRTConnect + simplification + toppra on a coal checker (benchmarks/pipeline.py), 5 s;
- **fallback (coal / spheres)**: ``lib.plan(start, goal, scene, use_library=False, timeout=5)`` on a small
  library opened with that backend: RRTConnect + simplification + spline + exact timing + the certificate
  (the pipeline's time has no certificate in it).

Both RRTConnects check a motion in one batched ``checker.path_valid`` call (planners/rrt.py ``_Motions``),
not a Python callback per state. The stage that holds the fallback's time is printed
(``plan.timings``).

    python benchmarks/fallback.py                 # 10 problems per family
    python benchmarks/fallback.py --problems 3
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import pathgraph as pg  # noqa: E402
from library_builders.build import BuildOptions  # noqa: E402
from machine import busy_cpu_seconds, contention_warning  # noqa: E402
from pathgraph.geometry.collision import make_checker  # noqa: E402
from pathgraph.geometry.problem import load_problems, mbm_robot  # noqa: E402
from pipeline import pipeline_plan, shared  # noqa: E402
from workcell import CACHE, FAMILIES, build, in_range, ms, pct  # noqa: E402

BACKENDS = ("coal", "spheres")
GOAL_MEDIAN = 0.050


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=10, help="test instances per family (default: %(default)s)")
    ap.add_argument("--timeout", type=float, default=5.0, help="budget per query, both sides (s)")
    args = ap.parse_args()
    root = shared("data", "motionbenchmaker")
    robot = mbm_robot(root)
    urdf = os.path.join(root, "robots", "panda", "panda.urdf")
    os.makedirs(CACHE, exist_ok=True)
    path = os.path.join(CACHE, "fallback-panda-100.db")  # the planner needs a library; it is not searched
    build(robot, path, BuildOptions(primitives=100, seed=1), urdf, 1)
    libs = {b: pg.Library.open(path, robot=robot, backend=b) for b in BACKENDS}
    q0 = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    for lib in libs.values():
        lib.plan(q0, q0 + 0.1, use_library=False)  # the pools
        lib.ready()  # the warm-up thread's end: the fallback's kernels loaded (compiled on an empty cache)
    cpu0, wall0 = busy_cpu_seconds(), time.perf_counter()
    rows = []
    for fam in FAMILIES:
        probs = in_range(load_problems(os.path.join(root, "panda", fam), robot.joint_names), (51, 10_000))
        for k, p in enumerate(probs[: args.problems]):
            row = {"family": fam, "problem": p.name}
            checker = make_checker(robot, p.scene)
            t = time.perf_counter()
            out = pipeline_plan(robot, checker, p.start, p.goal, time_limit=args.timeout, seed=k)
            row["pipeline"] = (bool(out["ok"]), time.perf_counter() - t)
            for b, lib in libs.items():
                t = time.perf_counter()
                plan = lib.plan(p.start, p.goal, p.scene, use_library=False, timeout=args.timeout)
                row[b] = (bool(plan.ok), time.perf_counter() - t)
                row[b + "_timings"] = dict(plan.timings)
            rows.append(row)
            print(
                f"  {p.name}: pipeline {'ok' if row['pipeline'][0] else 'FAIL'} {ms(row['pipeline'][1])} ms; "
                + "; ".join(f"{b} {'ok' if row[b][0] else 'FAIL'} {ms(row[b][1])} ms" for b in BACKENDS),
                flush=True,
            )
    print("\n| family | pipeline (RRTConnect + coal + toppra): solved, median | "
          + " | ".join(f"fallback on {b}: solved, median" for b in BACKENDS) + " |")  # fmt: skip
    print("|---|---|" + "---|" * len(BACKENDS))
    for fam in [*FAMILIES, "all"]:
        sub = [r for r in rows if fam in ("all", r["family"])]
        cells = []
        for side in ("pipeline", *BACKENDS):
            ok = [r[side][1] for r in sub if r[side][0]]
            cells.append(f"{len(ok)}/{len(sub)}, {ms(pct(ok, 50)) if ok else '—'} ms")
        print(f"| {fam} | " + " | ".join(cells) + " |")
    for b in BACKENDS:
        ok = [r for r in rows if r[b][0]]
        stages = {}
        for r in ok:
            for name, v in r[b + "_timings"].items():
                if name != "total":
                    stages.setdefault(name, []).append(v)
        held = {name: float(np.median(v)) for name, v in stages.items()}
        solved_pipe = sum(r["pipeline"][0] for r in rows)
        med = pct([r[b][1] for r in ok], 50) if ok else float("inf")
        print(
            f"fallback on {b}: solved {len(ok)} vs the pipeline's {solved_pipe} "
            f"({'met' if len(ok) >= solved_pipe else 'not met'}); median {ms(med)} ms, goal <= "
            f"{ms(GOAL_MEDIAN)} ms ({'met' if med <= GOAL_MEDIAN else 'not met'}); median stage times: "
            + ", ".join(f"{name} {ms(v)} ms" for name, v in sorted(held.items(), key=lambda kv: -kv[1]))
        )
    warning = contention_warning(cpu0, time.perf_counter() - wall0)
    if warning:
        print(warning)


if __name__ == "__main__":
    main()
