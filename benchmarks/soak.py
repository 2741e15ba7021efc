"""Soak: many random queries on a Panda library, with and without MotionBenchMaker scenes.

Every returned plan is checked again by a stricter independent check than the planner's own certificate:
the verifier at half the collision resolution (0.01 rad) with the *other* collision library (python-fcl).
Reported: plans, plans failing that check (must be 0), and the count of each reason for queries without a
plan; bad input (e.g. a random start in collision with a scene) is counted by its error message.

    python benchmarks/soak.py                       # 10,000 queries (about an hour on 2 cores)
    python benchmarks/soak.py --queries 500
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from collections import Counter

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import pathgraph as pg  # noqa: E402
from library_builders.build import BuildOptions, build_library  # noqa: E402
from pathgraph.geometry.collision import make_checker  # noqa: E402
from pathgraph.geometry.problem import load_problems, mbm_robot  # noqa: E402
from pathgraph.plans.verify import verify  # noqa: E402
from query_vs_rrtconnect import shared  # noqa: E402

FAMILIES = ("table_pick_panda", "box_panda", "bookshelf_small_panda")


def reason_key(text: str) -> str:
    """A reason with its numbers and names of configurations stripped, for counting."""
    return re.sub(r"[-+]?\d[\d.e+-]*", "#", text)[:110]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=10000)
    ap.add_argument("--library", default=os.path.join(HERE, ".cache", "mbm-panda-5000.db"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    root = shared("data", "motionbenchmaker")
    robot = mbm_robot(root)
    urdf = os.path.join(root, "robots", "panda", "panda.urdf")
    os.makedirs(os.path.dirname(args.library), exist_ok=True)
    build_library(robot, args.library, BuildOptions(primitives=5000, seed=1), robot_name=urdf)
    lib = pg.Library.open(args.library, robot=robot)
    problems = [p for fam in FAMILIES for p in load_problems(os.path.join(root, "panda", fam), robot.joint_names)]
    rng = np.random.default_rng(args.seed)
    free = make_checker(robot)
    counts: Counter = Counter()
    reasons: Counter = Counter()
    failures = []
    latencies = []
    t0 = time.time()
    for k in range(args.queries):
        with_scene = k % 2 == 1
        if with_scene:
            p = problems[rng.integers(len(problems))]
            scene = p.scene
            # the problem's own query half of the time, else random configurations in its scene
            start, goal = (
                (p.start, p.goal)
                if rng.random() < 0.5
                else (
                    rng.uniform(robot.position_lower, robot.position_upper),
                    rng.uniform(robot.position_lower, robot.position_upper),
                )
            )
        else:
            scene = pg.Scene.empty()
            start, goal = (rng.uniform(robot.position_lower, robot.position_upper) for _ in range(2))
            while not free.is_valid(start):
                start = rng.uniform(robot.position_lower, robot.position_upper)
            while not free.is_valid(goal):
                goal = rng.uniform(robot.position_lower, robot.position_upper)
        tag = "scene" if with_scene else "free"
        try:
            plan = lib.plan(start, goal, scene)
        except pg.PathgraphError as exc:
            counts[f"{tag}: error"] += 1
            reasons[f"{type(exc).__name__}: {reason_key(str(exc))}"] += 1
            continue
        if not plan.ok:
            counts[f"{tag}: no plan"] += 1
            reasons[reason_key(plan.reason)] += 1
            continue
        counts[f"{tag}: plan ({plan.method})"] += 1
        latencies.append(plan.timings["total"])
        cert = verify(  # python-fcl on the verifier's own read of the robot's files
            robot,
            plan.motion,
            scene=scene,
            collision_backend="fcl",
            start=start,
            goal=goal,
            start_velocity=np.zeros(robot.dof),
            goal_velocity=np.zeros(robot.dof),
            samples=plan.trajectory,
            resolution=0.01,
        )
        if not cert.passed:
            failures.append((k, tag, plan.method, cert.reason))
        if (k + 1) % 500 == 0:
            print(f"  {k + 1} queries, {time.time() - t0:.0f} s, {len(failures)} failing the strict check", flush=True)
    print(
        f"\n{args.queries} queries in {time.time() - t0:.0f} s; plan latency p50 "
        f"{np.percentile(latencies, 50) * 1e3:.1f} ms, p99 {np.percentile(latencies, 99) * 1e3:.1f} ms"
    )
    print("| outcome | count |\n|---|---|")
    for key, n in sorted(counts.items()):
        print(f"| {key} | {n} |")
    print(f"| **plans failing the strict independent check** | **{len(failures)}** |")
    print("\n| reason (no plan or bad input) | count |\n|---|---|")
    for key, n in reasons.most_common():
        print(f"| {key} | {n} |")
    for f in failures[:20]:
        print("FAILED", f)


if __name__ == "__main__":
    main()
