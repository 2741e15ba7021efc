"""Collision checking: pathgraph's coal checker against its python-fcl checker, same configurations and scenes.

What is measured: the wall-clock time per configuration of ``checker.is_valid(q)`` (joint-limit test +
collision test, Python call included) over the same uniform random Panda configurations (fixed seed),
in MotionBenchMaker scenes of each family and with no obstacles (self-collision only):

    coal        CoalChecker, broad-phase manager (DynamicAABBTree), one configuration per call (default)
    coal-pairs  CoalChecker(broadphase=False): pin.computeCollisions over the pair list
    fcl         FclChecker: python-fcl broad-phase robot-vs-scene + Python loop over the self pairs
    coal-pool   CoalChecker.valid_many(Q) on the whole batch: computeCollisionsInParallel on a
                broad-phase manager pool (all CPUs, at most 8), measured last (its OpenMP workers spin
                after each batch and would slow the serial measurements)

Each time is the median over ``--repeats`` passes over all configurations (garbage collector paused).
The ratio column is fcl / coal (per-configuration, serial, same run). The verdicts of coal and fcl are
compared on every configuration and the number of disagreements printed (expected: 0).

Run (about 30 s on 2 cores; ``--quick`` about 8 s)::

    python benchmarks/collision_checkers.py [--quick] [--n N] [--repeats R] [--seed SEED] [--json FILE]

Run it on an idle machine: a warning is printed when other processes took CPU during the run.
"""

from __future__ import annotations

import os

# see benchmarks/reach_avoid_vs_toppra.py: bind libgomp's threads before pinocchio loads it
os.environ.setdefault("OMP_PROC_BIND", "true")

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path as FsPath  # noqa: E402
from typing import Sequence  # noqa: E402

from machine import busy_cpu_seconds, contention_warning  # noqa: E402  (benchmarks/machine.py)
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import pathgraph as pg  # noqa: E402
from pathgraph.geometry.collision import CoalChecker, FclChecker  # noqa: E402
from pathgraph.geometry.scene import Scene  # noqa: E402

MBM = (
    next(
        (d for d in (FsPath(__file__).resolve().parents[2] / "shared", FsPath("/work/shared")) if d.is_dir()),
        FsPath("../shared"),
    )
    / "data"
    / "motionbenchmaker"
    / "panda"
)  # shared/ beside the checkout
SCENES = [("table_pick_panda", 1), ("box_panda", 1), ("bookshelf_small_panda", 1)]
SERIAL = ("coal", "coal-pairs", "fcl")


def time_serial(checker, Q: np.ndarray, repeats: int) -> tuple[float, np.ndarray]:
    """Median seconds per configuration of ``checker.is_valid`` over ``repeats`` passes, and the verdicts."""
    is_valid = checker.is_valid
    rows = [np.ascontiguousarray(q) for q in Q]
    times = []
    verdicts = None
    for _ in range(repeats):
        gc.disable()
        t0 = time.perf_counter()
        out = [is_valid(q) for q in rows]
        times.append((time.perf_counter() - t0) / len(rows))
        gc.enable()
        verdicts = np.array(out)
    return statistics.median(times), verdicts


def time_batch(checker, Q: np.ndarray, repeats: int) -> tuple[float, np.ndarray]:
    times = []
    verdicts = None
    for _ in range(repeats):
        gc.disable()
        t0 = time.perf_counter()
        verdicts = checker.valid_many(Q)
        times.append((time.perf_counter() - t0) / len(Q))
        gc.enable()
    return statistics.median(times), verdicts


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1000 configurations, 2 repeats")
    parser.add_argument("--n", type=int, default=None, help="configurations (default 3000; quick 1000)")
    parser.add_argument("--repeats", type=int, default=None, help="timed passes (default 5; quick 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=str, default=None, help="write the results to this file")
    args = parser.parse_args(argv)
    n = args.n or (1000 if args.quick else 3000)
    repeats = args.repeats or (2 if args.quick else 5)

    robot = pg.Robot.from_example("panda")
    rng = np.random.default_rng(args.seed)
    Q = rng.uniform(robot.position_lower, robot.position_upper, size=(n, robot.dof))
    scenes = [
        (f"{fam}/scene{k:04d}", Scene.from_file(MBM / fam / f"scene{k:04d}.yaml"))
        for fam, k in SCENES
        if (MBM / fam).is_dir()
    ]
    scenes.append(("no obstacles", Scene.empty()))

    cpu_start = busy_cpu_seconds()
    wall_start = time.perf_counter()
    rows = []
    checkers = {}
    for label, scene in scenes:
        c = {
            "coal": CoalChecker(robot, scene, threads=1),
            "coal-pairs": CoalChecker(robot, scene, broadphase=False, threads=1),
            "fcl": FclChecker(robot, scene),
        }
        checkers[label] = c
        for ch in c.values():  # warm-up
            for q in Q[:50]:
                ch.is_valid(q)
        res = {name: time_serial(ch, Q, repeats) for name, ch in c.items()}
        invalid = 1.0 - res["coal"][1].mean()
        disagree = int(np.sum(res["coal"][1] != res["fcl"][1]) + np.sum(res["coal"][1] != res["coal-pairs"][1]))
        rows.append(
            {
                "scene": label,
                "obstacles": len(scene),
                "pairs": len(c["coal"].pairs),
                "invalid_fraction": invalid,
                "disagreements": disagree,
                **{f"{name}_us": res[name][0] * 1e6 for name in SERIAL},
            }
        )
    for row, (label, scene) in zip(rows, scenes):  # pooled batches last
        pooled = CoalChecker(robot, scene)
        pooled.valid_many(Q[:200])
        t, verdicts = time_batch(pooled, Q, repeats)
        row["coal-pool_us"] = t * 1e6
        row["coal-pool_threads"] = pooled.threads
        row["disagreements"] += int(np.sum(verdicts != checkers[label]["coal"].valid_many(Q)))
    wall = time.perf_counter() - wall_start

    head = (
        f"{'scene':34} {'obst':>4} {'pairs':>5} {'invalid':>7}  {'coal':>8} {'coal-pairs':>10} {'fcl':>8}"
        f"  {'fcl/coal':>8}  {'coal-pool':>9}  {'disagree':>8}"
    )
    print(
        f"Panda, {n} uniform random configurations (seed {args.seed}), median of {repeats} passes, "
        f"microseconds per configuration (is_valid)\n"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = r["fcl_us"] / r["coal_us"]
        r["ratio_fcl_over_coal"] = ratio
        print(
            f"{r['scene']:34} {r['obstacles']:>4} {r['pairs']:>5} {100 * r['invalid_fraction']:6.1f}%  "
            f"{r['coal_us']:8.1f} {r['coal-pairs_us']:10.1f} {r['fcl_us']:8.1f}  {ratio:7.1f}x  "
            f"{r['coal-pool_us']:9.1f}  {r['disagreements']:>8}"
        )
    ratios = [r["ratio_fcl_over_coal"] for r in rows]
    print(
        f"\nfcl / coal: median {statistics.median(ratios):.1f}x (range {min(ratios):.1f}x - {max(ratios):.1f}x); "
        f"coal-pool on {rows[0]['coal-pool_threads']} threads"
    )
    total_dis = sum(r["disagreements"] for r in rows)
    print(
        f"verdicts: {'all identical' if total_dis == 0 else f'{total_dis} DISAGREEMENTS'} "
        f"({n} configurations x {len(rows)} scenes, coal vs coal-pairs vs fcl vs coal-pool)"
    )
    warning = contention_warning(cpu_start, wall)
    if warning:
        print("\n" + warning)
    if args.json:
        info = {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "pinocchio": pin.__version__,
            "pathgraph": pg.__version__,
        }
        with open(args.json, "w") as fh:
            json.dump(
                {
                    "n": n,
                    "repeats": repeats,
                    "seed": args.seed,
                    "rows": rows,
                    "machine": info,
                    "contention_warning": warning,
                },
                fh,
                indent=1,
            )
    return 0 if total_dis == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
