"""Planning queries on MotionBenchMaker problems: pathgraph's library against the standard pipeline.

For every problem (scene, start, goal; the robot of the dataset's robots/panda), in the same run:

- **pipeline**: OMPL RRTConnect + OMPL simplification + toppra time-optimal parameterisation under the same
  torque and velocity limits (benchmarks/pipeline.py); its trajectory is then handed to pathgraph's
  independent verifier (dense rnea torques, limits, dense collision) — not timed;
- **pathgraph cold**: the first query in a scene the planner has never seen (primitives validated
  lazily on candidate routes);
- **pathgraph warm**: the same query after ``library.prepare(scene)`` (the scene known in advance);
- family ``free``: random start/goal pairs without obstacles (where the library's own primitives serve).
- **retarget**: the warm plan, 30 % into it, sent to the goal of another problem of the family (when that
  goal is collision-free in this scene).

pathgraph's latency includes its certification (the verifier runs on every plan before it is returned);
the pipeline's does not. Durations of each plan are compared with the time-optimal duration of its own
route (margin 0), with stopping at every switch of that route, and with the pipeline's trajectory.

    python benchmarks/query_vs_rrtconnect.py                  # 30 problems per family, 5,000 primitives
    python benchmarks/query_vs_rrtconnect.py --problems 5     # quick look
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
from library_builders.build import BuildOptions, build_library  # noqa: E402
from machine import busy_cpu_seconds, contention_warning  # noqa: E402
from pathgraph.geometry.collision import make_checker  # noqa: E402
from pathgraph.geometry.problem import load_problems, mbm_robot  # noqa: E402
from pipeline import pipeline_plan, shared, verify_pipeline  # noqa: E402

FAMILIES = ("table_pick_panda", "box_panda", "bookshelf_small_panda", "free")


def free_problems(robot, n: int, seed: int = 0):
    """Random collision-free start/goal pairs without obstacles (the robot alone): family "free"."""
    from pathgraph.geometry.problem import Problem

    rng = np.random.default_rng(seed)
    checker = make_checker(robot)
    out = []
    while len(out) < n:
        q = [rng.uniform(robot.position_lower, robot.position_upper) for _ in range(2)]
        if all(checker.is_valid(x) for x in q):
            out.append(Problem(f"free/{len(out) + 1:04d}", pg.Scene.empty(), q[0], q[1]))
    return out


def pct(values, q) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=30, help="problems per family (default: %(default)s)")
    ap.add_argument("--primitives", type=int, default=5000)
    ap.add_argument(
        "--library",
        default=None,
        help="library file (default: benchmarks/.cache/workcell-robot-only-panda-N.db, the robot-level "
        "library benchmarks/workcell.py and latency.py build with the same options)",
    )
    ap.add_argument("--time-limit", type=float, default=1.0, help="RRTConnect time limit (s)")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument(
        "--bridge-time",
        type=float,
        default=None,
        help="RRTConnect time per bridge attempt (0: no bridges; default: the planner's)",
    )
    args = ap.parse_args()
    if args.library is None:
        args.library = os.path.join(HERE, ".cache", f"workcell-robot-only-panda-{args.primitives}.db")
    root = shared("data", "motionbenchmaker")
    robot = mbm_robot(root)
    os.makedirs(os.path.dirname(os.path.abspath(args.library)), exist_ok=True)
    urdf = os.path.join(root, "robots", "panda", "panda.urdf")
    t = time.perf_counter()
    s = build_library(robot, args.library, BuildOptions(primitives=args.primitives, seed=1), robot_name=urdf)
    print(
        f"library {args.library}: {s.primitives} primitives, {s.switches['at_speed']} at-speed / "
        f"{s.switches['stop_only']} stop-only switches ({'resumed/reused' if s.resumed else 'built'} in "
        f"{time.perf_counter() - t:.1f} s)"
    )
    opts = {} if args.bridge_time is None else {"bridge_time": args.bridge_time}
    lib = pg.Library.open(args.library, robot=robot, **opts)
    lib.plan(
        robot.position_lower * 0.0 + np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785]),
        np.array([0.1, -0.7, 0.1, -2.2, 0.1, 1.6, 0.8]),
    )  # warm the JIT and the pools
    cpu0, wall0 = busy_cpu_seconds(), time.perf_counter()
    rows = {}
    for fam in args.families.split(","):
        probs = (
            free_problems(robot, args.problems)
            if fam == "free"
            else load_problems(os.path.join(root, "panda", fam), robot.joint_names, limit=args.problems)
        )
        R = {
            k: []
            for k in (
                "pipe_ok",
                "pipe_lat",
                "pipe_dur",
                "pipe_ver",
                "pipe_cf",
                "cold_ok",
                "cold_lat",
                "cold_ver",
                "warm_ok",
                "warm_lat",
                "warm_noverify",
                "warm_dur",
                "warm_ver",
                "optimal",
                "stop",
                "vs_pipe",
                "method",
                "retarget_lat",
                "retarget_ok",
                "fallback",
                "warm_timings",
            )
        }
        for i, p in enumerate(probs):
            checker = make_checker(robot, p.scene)
            out = pipeline_plan(robot, checker, p.start, p.goal, time_limit=args.time_limit, seed=i + 1)
            R["pipe_ok"].append(out["ok"])
            if out["ok"]:
                R["pipe_lat"].append(out["timings"]["total"])
                R["pipe_dur"].append(out["duration"])
                R["pipe_cf"].append(out["collision_free"])
                cert = verify_pipeline(robot, out, p, lib.planner.resolution)
                R["pipe_ver"].append(cert.passed)
            cold = lib.plan(p.start, p.goal, p.scene)
            R["cold_ok"].append(cold.ok)
            if cold.ok:
                R["cold_lat"].append(cold.timings["total"])
                R["cold_ver"].append(cold.certificate.passed)
            lib.prepare(p.scene)
            warm = lib.plan(p.start, p.goal, p.scene)
            R["warm_ok"].append(warm.ok)
            if warm.ok:
                R["warm_lat"].append(warm.timings["total"])
                R["warm_timings"].append(warm.timings)
                R["warm_noverify"].append(warm.timings["total"] - warm.timings.get("certify", 0.0))
                R["warm_dur"].append(warm.duration)
                R["warm_ver"].append(warm.certificate.passed)
                R["method"].append(warm.method)
                R["fallback"].append(warm.method.startswith("fallback"))
                opt = lib.planner.route_duration(warm, margin=0.0)
                if opt is not None:
                    R["optimal"].append(warm.duration / opt)
            # at-speed switching against stopping at every switch, on library routes (no direct primitive)
            routed = (
                warm
                if warm.ok and warm.method == "library"
                else lib.plan(p.start, p.goal, p.scene, direct=False, prefer_direct=False, fallback=False)
            )
            if routed.ok and any(x.entry == "at-speed" for x in routed.pieces):
                stop = lib.planner.route_duration(routed, margin=routed.info["margin"], stop_at_switches=True)
                if stop is not None:
                    R["stop"].append(1.0 - routed.duration / stop)
            if warm.ok:
                if out["ok"]:
                    R["vs_pipe"].append(warm.duration / out["duration"])
                other = probs[(i + 1) % len(probs)].goal
                if checker.is_valid(other) and np.max(np.abs(other - p.goal)) > 1e-6:
                    try:
                        new = lib.retarget(warm, 0.3 * warm.duration, other, p.scene)
                    except pg.PathgraphError:
                        new = None
                    R["retarget_ok"].append(bool(new is not None and new.ok))
                    if new is not None and new.ok:
                        R["retarget_lat"].append(new.timings["total"])
            print(
                f"  {p.name}: pipeline {'ok' if out['ok'] else 'FAIL'} "
                f"{out['timings'].get('total', float('nan')) * 1e3:7.1f} ms; cold {'ok' if cold.ok else 'FAIL'} "
                f"{cold.timings['total'] * 1e3:7.1f} ms; warm {warm.method if warm.ok else 'FAIL'} "
                f"{warm.timings['total'] * 1e3:7.1f} ms {warm.duration:.2f} s vs "
                f"{out.get('duration', float('nan')):.2f} s",
                flush=True,
            )
        rows[fam] = R
    wall = time.perf_counter() - wall0
    allr = {k: sum((rows[f][k] for f in rows), []) for k in next(iter(rows.values()))}
    rows["all"] = allr
    ms = lambda v: f"{v * 1e3:.1f}"  # noqa: E731
    print()
    print("| family | planner | success | p50 ms | p95 ms | p99 ms | verifier pass | median duration s |")
    print("|---|---|---|---|---|---|---|---|")
    for fam, R in rows.items():
        n = len(R["pipe_ok"])
        print(
            f"| {fam} | pipeline (RRTConnect+simplify+toppra) | {sum(R['pipe_ok'])}/{n} | "
            f"{ms(pct(R['pipe_lat'], 50))} | "
            f"{ms(pct(R['pipe_lat'], 95))} | {ms(pct(R['pipe_lat'], 99))} | "
            f"{sum(R['pipe_ver'])}/{len(R['pipe_ver'])} | "
            f"{np.median(R['pipe_dur']) if R['pipe_dur'] else float('nan'):.2f} |"
        )
        print(
            f"| {fam} | pathgraph cold | {sum(R['cold_ok'])}/{n} | {ms(pct(R['cold_lat'], 50))} | "
            f"{ms(pct(R['cold_lat'], 95))} | {ms(pct(R['cold_lat'], 99))} | "
            f"{sum(R['cold_ver'])}/{len(R['cold_ver'])} | |"
        )
        print(
            f"| {fam} | pathgraph warm | {sum(R['warm_ok'])}/{n} | {ms(pct(R['warm_lat'], 50))} | "
            f"{ms(pct(R['warm_lat'], 95))} | {ms(pct(R['warm_lat'], 99))} | "
            f"{sum(R['warm_ver'])}/{len(R['warm_ver'])} | "
            f"{np.median(R['warm_dur']) if R['warm_dur'] else float('nan'):.2f} |"
        )
    A = allr
    print()
    print("| measurement | value | goal |")
    print("|---|---|---|")
    F = rows.get("free")
    if F is not None:
        print(
            f"| warm median / p99 latency, no obstacles (incl. certification) | {ms(pct(F['warm_lat'], 50))} / "
            f"{ms(pct(F['warm_lat'], 99))} ms | ≤ 2 / ≤ 10 ms |"
        )
    S = {k: sum((rows[f][k] for f in rows if f not in ("free", "all")), []) for k in allr}
    if S["warm_ok"]:
        print(
            f"| warm median / p99 latency in MotionBenchMaker scenes (robot-level library) | "
            f"{ms(pct(S['warm_lat'], 50))} / {ms(pct(S['warm_lat'], 99))} ms | ≤ 5 / ≤ 30 ms |"
        )
        print(f"| cold median latency in MotionBenchMaker scenes | {ms(pct(S['cold_lat'], 50))} ms | ≤ 20 ms |")
    print(f"| warm median latency (all) | {ms(pct(A['warm_lat'], 50))} ms | |")
    print(f"| warm median latency without the verifier (all) | {ms(pct(A['warm_noverify'], 50))} ms | |")
    sp = pct(A["pipe_lat"], 50) / pct(A["warm_lat"], 50)
    print(f"| pipeline median / warm median | {sp:.2f}x | ≥ 20x |")
    print(
        f"| cold success vs pipeline | {sum(A['cold_ok'])} vs {sum(A['pipe_ok'])} of {len(A['pipe_ok'])} | ≥ pipeline |"
    )
    print(
        f"| cold median vs pipeline median | {ms(pct(A['cold_lat'], 50))} vs {ms(pct(A['pipe_lat'], 50))} ms "
        "| no slower |"
    )
    print(
        f"| plans passing the verifier (returned as ok) | {sum(A['warm_ver']) + sum(A['cold_ver'])}/"
        f"{len(A['warm_ver']) + len(A['cold_ver'])} | all |"
    )
    print(
        f"| pipeline trajectories passing the verifier | {sum(A['pipe_ver'])}/{len(A['pipe_ver'])} "
        f"(collision-free spline {sum(A['pipe_cf'])}/{len(A['pipe_cf'])}) | |"
    )
    if A["optimal"]:
        print(
            f"| duration / time-optimal of own route (max, median) | {max(A['optimal']):.4f}, "
            f"{np.median(A['optimal']):.4f} | ≤ 1.01 |"
        )
    if A["vs_pipe"]:
        print(
            f"| duration / pipeline's (median, share ≤ 1.2) | {np.median(A['vs_pipe']):.3f}, "
            f"{np.mean(np.array(A['vs_pipe']) <= 1.2):.0%} | ≤ 1.2 |"
        )
    if A["stop"]:
        print(
            f"| at-speed switching saves vs stopping at each switch (median, on {len(A['stop'])} routes) | "
            f"{np.median(A['stop']):.1%} | ≥ 20% |"
        )
    print(
        f"| plans by the library / by the RRTConnect fallback | {len(A['fallback']) - sum(A['fallback'])} / "
        f"{sum(A['fallback'])} | |"
    )
    if A["retarget_lat"]:
        print(
            f"| retarget median latency ({sum(A['retarget_ok'])}/{len(A['retarget_ok'])} ok) | "
            f"{ms(pct(A['retarget_lat'], 50))} ms | ≤ 5 ms |"
        )
    stages = ("resolve", "attach", "search", "time", "certify", "fallback", "other")
    print()
    print("Median milliseconds per stage of the warm plans:")
    print("| family | " + " | ".join(stages) + " |")
    print("|---|" + "---|" * len(stages))
    for fam, R in rows.items():
        if R["warm_timings"]:
            print(
                f"| {fam} | "
                + " | ".join(ms(float(np.median([t.get(s, 0.0) for t in R["warm_timings"]]))) for s in stages)
                + " |"
            )
    warn = contention_warning(cpu0, wall)
    if warn:
        print(warn)


if __name__ == "__main__":
    main()
