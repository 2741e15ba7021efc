"""Query latency, stage by stage: where a query's milliseconds go (docs/benchmarks.md's latency table).

Every query timed is one not asked before (plans are never cached; the per-scene validation results and
checkers are, which is what "warm" means). The robot is the MotionBenchMaker Panda (its default profile:
the dataset URDF's torque and velocity limits). Libraries come from ``benchmarks/.cache`` (built by
``benchmarks/workcell.py`` with the same options, or built here when missing):

- **free**: no obstacles, random collision-free start/goal pairs (seeded, distinct), the 5,000-primitive
  robot-level library; warm (the robot-only scene is prepared on the first query).
- **scenes**: MotionBenchMaker instances of the test range (51-100: the workcell libraries were built on
  1-50 and never saw them), each family's 5,000-primitive workcell library. **cold** is the first query
  in an instance; **warm** the same start/goal after ``prepare(scene)`` — a second query would be the same
  one, so warm asks it again with the goal nudged by 1e-4 rad (still a query not asked before).
- **retarget**: the warm plan, 30 % into it, sent to the goal of the next instance (when free here).
- **prepare**: ``prepare(scene, exact=False)`` (the swept-volume index only) against ``prepare(scene)``.
- **certificate**: each warm plan's motion certified again by the continuous check and by the 0.02 rad
  sampled check (time and configurations queried), and re-checked at 0.002 rad with the FCL backend:
  plans found in collision there are counted (the goal is 0).

    python benchmarks/latency.py                     # 25 instances per family, 100 free queries
    python benchmarks/latency.py --problems 5 --free 20
"""

from __future__ import annotations

import argparse
import json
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
from pathgraph.geometry.tasks import Task  # noqa: E402
from pathgraph.plans.verify import verify  # noqa: E402
from pipeline import shared  # noqa: E402
from query_vs_rrtconnect import free_problems  # noqa: E402
from workcell import CACHE, FAMILIES, build, in_range, ms, parse_range, pct  # noqa: E402

STAGES = ("resolve", "attach", "search", "time", "certify", "fallback", "other")
GOALS = {
    "free_p50": 0.002,
    "free_p99": 0.010,
    "scene_p50": 0.005,
    "scene_p99": 0.030,
    "cold_p50": 0.020,
    "prepare_10k": 0.050,
    "retarget_p50": 0.005,
}


def met(value: float, goal: float) -> str:
    return "n/a" if not np.isfinite(value) else ("met" if value <= goal else "NOT met")


def row(plan, wall: float, **extra) -> dict:
    r = {"ok": bool(plan is not None and plan.ok), "latency": wall, **extra}
    if plan is not None:
        r["timings"] = dict(plan.timings)
        r["method"] = plan.method
        r["reason"] = plan.reason
        cert = plan.certificate.to_dict() if plan.certificate is not None else {}
        r["guarantee"] = cert.get("collision_guarantee")
        r["min_clearance"] = cert.get("min_clearance")
    return r


def ask(lib, start, goal, scene, **kw):
    t = time.perf_counter()
    try:
        plan = lib.plan(start, goal, scene, **kw)
    except pg.PathgraphError as exc:
        return None, time.perf_counter() - t, str(exc)
    return plan, time.perf_counter() - t, None


def certificate_costs(robot, plan, scene, resolution: float) -> dict:
    """The plan's motion certified by the continuous and the sampled check (time, queries), and its dense
    0.002 rad re-check with python-fcl (an independent backend), both on the verifier's own read of the
    robot's files (verify's geometry: no pinocchio mesh loader)."""
    out = {}
    for mode in ("continuous", "sampled"):
        t = time.perf_counter()
        cert = verify(robot, plan.motion, scene=scene, resolution=resolution, collision=mode)
        out[mode] = {
            "seconds": time.perf_counter() - t,
            "queries": cert.collision_checks,
            "passed": bool(cert.checks.get("collision", {}).get("passed", cert.passed)),
        }
    dense = verify(robot, plan.motion, scene=scene, collision_backend="fcl", resolution=0.002, collision="sampled")
    out["dense_fcl_collision_free"] = bool(dense.checks.get("collision", {}).get("passed", False))
    return out


def prepare_index(lib, scene) -> dict:
    """prepare(scene, exact=False) (index only) and prepare(scene) (exact), timed, on a fresh planner."""
    out = {"primitives": len(lib.primitives)}
    fresh = pg.Library.open(lib.path, robot=lib.robot)
    fresh.ready()  # its warm-up (a background thread) first: prepare alone is timed
    out["indexed"] = fresh.data.sweep is not None
    t = time.perf_counter()
    res = fresh.prepare(scene, exact=False)
    out["index_seconds"] = time.perf_counter() - t if out["indexed"] else float("nan")
    out["index_result"] = {"free": res.free, "blocked": res.blocked, "uncertain": res.uncertain}
    t = time.perf_counter()
    exact = fresh.prepare(scene)
    out["exact_seconds"] = time.perf_counter() - t
    out["exact_blocked"] = int(exact)
    # uncertain primitives the exact check finds free: the index's false-"uncertain" share
    v = fresh.planner.verdicts(fresh.planner.scene(scene))
    if v is not None:
        from pathgraph.library.sweep import UNCERTAIN

        valid = fresh.planner.validity(fresh.planner.scene(scene))
        unc = np.flatnonzero(v == UNCERTAIN)
        out["uncertain_free"] = int(sum(valid[int(p)] for p in unc))
    return out


def breakdown(rows: list[dict]) -> dict:
    """Median milliseconds per stage over the ok rows."""
    ok = [r for r in rows if r["ok"]]
    return {s: float(np.median([r["timings"].get(s, 0.0) for r in ok])) if ok else float("nan") for s in STAGES}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=25, help="test instances per family (default: %(default)s)")
    ap.add_argument("--free", type=int, default=100, help="queries without obstacles (default: %(default)s)")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--test", default="51-100", help="test range (default: %(default)s)")
    ap.add_argument("--timeout", type=float, default=5.0, help="budget per query (s)")
    ap.add_argument("--no-certificates", action="store_true", help="skip the certificate comparison")
    ap.add_argument("--json", default=None, help="write the per-query results to this file")
    args = ap.parse_args()
    root = shared("data", "motionbenchmaker")
    robot = mbm_robot(root)
    urdf = os.path.join(root, "robots", "panda", "panda.urdf")
    os.makedirs(CACHE, exist_ok=True)
    q0 = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    q1 = np.array([0.1, -0.7, 0.1, -2.2, 0.1, 1.6, 0.8])
    test_range = parse_range(args.test)
    cpu0, wall0 = busy_cpu_seconds(), time.perf_counter()
    results: dict = {"free": [], "cold": [], "warm": [], "retarget": [], "prepare": [], "certificates": []}

    # ---------------------------------------------------------------- free space, robot-level library
    path = os.path.join(CACHE, "workcell-robot-only-panda-5000.db")
    b = build(robot, path, BuildOptions(primitives=5000, seed=1), urdf, 1)
    print(f"robot-level library {path}: {b['primitives']} primitives ({b['status']})", flush=True)
    lib = pg.Library.open(path, robot=robot)
    lib.plan(q0, q1)  # the JIT and the pools
    probs = free_problems(robot, args.free, seed=7)
    for p in probs:
        plan, wall, err = ask(lib, p.start, p.goal, None, timeout=args.timeout)
        results["free"].append(row(plan, wall, problem=p.name, error=err))
    print(
        f"free: {sum(r['ok'] for r in results['free'])}/{len(probs)} ok, p50 "
        f"{ms(pct([r['latency'] for r in results['free']], 50))} ms",
        flush=True,
    )
    free_lib = lib

    # ---------------------------------------------------------------- MotionBenchMaker scenes
    for fam in [f for f in args.families.split(",") if f]:
        all_probs = load_problems(os.path.join(root, "panda", fam), robot.joint_names)
        train, test = in_range(all_probs, (1, 50)), in_range(all_probs, test_range)[: args.problems]
        path = os.path.join(CACHE, f"workcell-{fam}-5000-0001-0050.db")
        opts = BuildOptions(
            primitives=5000, seed=1, scenes=[p.scene for p in train], tasks=[Task(p.start, p.goal) for p in train]
        )
        b = build(robot, path, opts, urdf, 1)
        print(f"{fam}: workcell library {path}: {b['primitives']} primitives ({b['status']})", flush=True)
        lib = pg.Library.open(path, robot=robot)
        lib.plan(q0, q1)
        for i, p in enumerate(test):
            plan, wall, err = ask(lib, p.start, p.goal, p.scene, timeout=args.timeout)
            results["cold"].append(row(plan, wall, problem=p.name, family=fam, error=err))
            if i < 5:
                results["prepare"].append({"family": fam, "problem": p.name, **prepare_index(lib, p.scene)})
            lib.prepare(p.scene)
            goal = p.goal + 1e-4 * np.sign(0.5 * (robot.position_lower + robot.position_upper) - p.goal)
            plan, wall, err = ask(lib, p.start, goal, p.scene, timeout=args.timeout)
            results["warm"].append(row(plan, wall, problem=p.name, family=fam, error=err))
            line = (
                f"  {p.name}: cold {'ok' if results['cold'][-1]['ok'] else 'FAIL'} "
                f"{results['cold'][-1]['latency'] * 1e3:7.1f} ms; warm "
                f"{plan.method if plan is not None and plan.ok else 'FAIL'} {wall * 1e3:7.1f} ms"
            )
            if plan is not None and plan.ok:
                other = test[(i + 1) % len(test)].goal
                if make_checker(robot, p.scene).is_valid(other) and np.max(np.abs(other - goal)) > 1e-6:
                    t = time.perf_counter()
                    try:
                        new = lib.retarget(plan, 0.3 * plan.duration, other, p.scene, timeout=args.timeout)
                    except pg.PathgraphError:
                        new = None
                    results["retarget"].append(row(new, time.perf_counter() - t, problem=p.name, family=fam))
                    line += f"; retarget {results['retarget'][-1]['latency'] * 1e3:.1f} ms"
                if not args.no_certificates:
                    c = certificate_costs(robot, plan, p.scene, lib.planner.resolution)
                    results["certificates"].append({"problem": p.name, **c})
            print(line, flush=True)
        del lib
    if not args.no_certificates:  # free-space plans too
        for r, p in list(zip(results["free"], probs))[:20]:
            if r["ok"]:
                plan = free_lib.plan(p.start, p.goal, timeout=args.timeout)
                if plan.ok:
                    results["certificates"].append(
                        {
                            "problem": p.name,
                            **certificate_costs(robot, plan, pg.Scene.empty(), free_lib.planner.resolution),
                        }
                    )
    wall = time.perf_counter() - wall0
    report(results)
    warn = contention_warning(cpu0, wall)
    if warn:
        print()
        print(warn)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
        print(f"\nper-query results: {args.json}")


def report(R: dict) -> None:
    lat = {k: [r["latency"] for r in R[k] if r["ok"]] for k in ("free", "cold", "warm", "retarget")}
    n = {k: (sum(r["ok"] for r in R[k]), len(R[k])) for k in ("free", "cold", "warm", "retarget")}
    print()
    print("| measure | value | goal | |")
    print("|---|---|---|---|")
    print(
        f"| warm query, no obstacles, 5,000-primitive library (p50 / p99; {n['free'][0]}/{n['free'][1]} ok) | "
        f"{ms(pct(lat['free'], 50))} / {ms(pct(lat['free'], 99))} ms | ≤ 2 / ≤ 10 ms | "
        f"{met(pct(lat['free'], 50), GOALS['free_p50'])} / {met(pct(lat['free'], 99), GOALS['free_p99'])} |"
    )
    print(
        f"| warm query in MotionBenchMaker scenes, workcell libraries (p50 / p99; {n['warm'][0]}/{n['warm'][1]} ok) | "
        f"{ms(pct(lat['warm'], 50))} / {ms(pct(lat['warm'], 99))} ms | ≤ 5 / ≤ 30 ms | "
        f"{met(pct(lat['warm'], 50), GOALS['scene_p50'])} / {met(pct(lat['warm'], 99), GOALS['scene_p99'])} |"
    )
    print(
        f"| cold query, first in a new instance (p50; {n['cold'][0]}/{n['cold'][1]} ok) | "
        f"{ms(pct(lat['cold'], 50))} ms | ≤ 20 ms | {met(pct(lat['cold'], 50), GOALS['cold_p50'])} |"
    )
    prep = [r for r in R["prepare"] if np.isfinite(r.get("index_seconds", np.nan))]
    if prep:
        per10k = [r["index_seconds"] * 10_000 / r["primitives"] for r in prep]
        exact = [r["exact_seconds"] * 10_000 / r["primitives"] for r in prep]
        print(
            f"| prepare(scene, exact=False), scaled to 10,000 primitives (median of {len(prep)}; exact "
            f"prepare {ms(float(np.median(exact)))} ms) | {ms(float(np.median(per10k)))} ms | ≤ 50 ms | "
            f"{met(float(np.median(per10k)), GOALS['prepare_10k'])} |"
        )
    else:
        print("| prepare(scene, exact=False) | not available | ≤ 50 ms | NOT met |")
    print(
        f"| retarget mid-motion (p50; {n['retarget'][0]}/{n['retarget'][1]} ok) | {ms(pct(lat['retarget'], 50))} ms | "
        f"≤ 5 ms | {met(pct(lat['retarget'], 50), GOALS['retarget_p50'])} |"
    )
    C = R["certificates"]
    both = [c for c in C if "continuous" in c and "sampled" in c]
    if both:
        ratio = float(np.median([c["continuous"]["seconds"] / c["sampled"]["seconds"] for c in both]))
        qr = float(np.median([c["continuous"]["queries"] / max(c["sampled"]["queries"], 1) for c in both]))
        print(
            f"| continuous certificate / 0.02 rad sampled check, per plan (median time ratio; queries ratio "
            f"{qr:.2f}; {len(both)} plans) | {ratio:.2f}x | ≤ 1x | {'met' if ratio <= 1.0 else 'NOT met'} |"
        )
    else:
        print("| continuous certificate vs sampled check | not available | no slower | NOT met |")
    returned = [r for k in ("free", "cold", "warm", "retarget") for r in R[k] if r["ok"]]
    if returned:
        cont = sum(r.get("guarantee") == "continuous" for r in returned)
        print(
            f"| returned plans certified continuously (the rest: sampled, the proof over its query budget) | "
            f"{cont} of {len(returned)} | all | {'met' if cont == len(returned) else 'NOT met'} |"
        )
    if C:
        bad = sum(not c["dense_fcl_collision_free"] for c in C)
        print(
            f"| returned plans a 0.002 rad dense FCL re-check finds in collision | {bad} of {len(C)} | 0 | "
            f"{'met' if bad == 0 else 'NOT met'} |"
        )
    uncertain = [r["index_result"]["uncertain"] / r["primitives"] for r in prep]
    if uncertain:
        false_unc = [
            r["uncertain_free"] / max(r["index_result"]["uncertain"], 1) for r in prep if "uncertain_free" in r
        ]
        print(
            f"| share of primitives the index leaves uncertain (median of {len(uncertain)} instances; of "
            f"those, free by the exact check: {float(np.median(false_unc)):.0%}) | "
            f"{float(np.median(uncertain)):.1%} | reported | |"
        )
    print()
    print("Median milliseconds per stage (ok queries):")
    print("| queries | " + " | ".join(STAGES) + " | total |")
    print("|---|" + "---|" * (len(STAGES) + 1))
    for k in ("free", "cold", "warm", "retarget"):
        bd = breakdown(R[k])
        print(f"| {k} | " + " | ".join(ms(bd[s]) for s in STAGES) + f" | {ms(pct(lat[k], 50))} |")
    methods: dict = {}
    for r in R["warm"]:
        methods[r.get("method") if r["ok"] else "failed"] = methods.get(r.get("method") if r["ok"] else "failed", 0) + 1
    print()
    print("warm plans by method: " + ", ".join(f"{k} {v}" for k, v in sorted(methods.items(), key=str)))


if __name__ == "__main__":
    main()
