"""Continuous collision certificates vs the 0.02 rad sampled check, on library plans in MotionBenchMaker scenes.

For each test problem of a family (default: the first 50 of problems 51-100 of box_panda, bookshelf_small_panda
and table_pick_panda, split evenly) the workcell library of that family (benchmarks/.cache, copied to a scratch
folder first: the cache is never written) answers the query; for every ok plan, its pieces (each a primitive's
path over [s0, s1]) are checked

* continuously: ``checker.path_clearance(piece.path, s0, s1)`` (proves every configuration free);
* sampled: ``checker.path_valid(SubPath(piece.path, s0, s1), 0.02)`` (configurations 0.02 rad apart);
* by a dense FCL re-check: ``valid_many`` of a python-fcl checker on the verifier's own read of the robot's files
  (``verifier_checker(robot, scene, "fcl")``) on ``path_samples(..., 0.002)`` of every piece — the count
  of plans it finds in collision must be 0;
* and the whole certificate both ways: ``verify(..., collision="continuous")`` vs
  ``verify(..., collision="sampled", resolution=0.02)``.

Before the plans, ``--primitives`` library primitives are checked whole in one test scene of each family (what
the build and the query-time checks do), sampled vs continuous: time and verdicts.

Each timing is the best of ``--repeat`` runs (default 3) on a warm checker (margin managers already built).
Printed: per-family and overall medians and totals of time and queries (continuous / sampled ratios), the
min clearances proven, the plans' certificate guarantee, and the FCL count.

    python benchmarks/clearance.py                       # 50 plans (17/17/16 over the three families)
    python benchmarks/clearance.py --plans 9 --repeat 1  # quick look
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import pathgraph as pg  # noqa: E402
from pathgraph.geometry.collision import make_checker  # noqa: E402
from pathgraph.geometry.path import SubPath  # noqa: E402
from pathgraph.geometry.problem import load_problems, mbm_robot  # noqa: E402
from pathgraph.plans.verify import verifier_checker  # noqa: E402

DATA = "/work/shared/data/motionbenchmaker"
CACHE = os.path.join(HERE, ".cache")
FAMILIES = ("box_panda", "bookshelf_small_panda", "table_pick_panda")
LIBRARY = "workcell-{family}-3000-0001-0030.db"


def best_of(fn, repeat: int):
    out, best = None, float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


def pieces_of(plan):
    return [(p.path, p.s0, p.s1) for p in plan.pieces if p.s1 > p.s0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plans", type=int, default=50)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--first", type=int, default=51, help="first test problem number")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=1.0)
    ap.add_argument("--cache", default=CACHE, help="folder of the workcell libraries (read only; copied)")
    ap.add_argument(
        "--primitives",
        type=int,
        default=300,
        help="library primitives checked whole in one test scene per family (the build's and the "
        "query-time check), sampled vs continuous; 0 skips",
    )
    args = ap.parse_args(argv)
    robot = mbm_robot(DATA)
    families = args.families.split(",")
    per = [args.plans // len(families) + (k < args.plans % len(families)) for k in range(len(families))]
    scratch = tempfile.mkdtemp(prefix="clearance-bench-")
    rows = []
    try:
        for family, want in zip(families, per):
            src = os.path.join(args.cache, LIBRARY.format(family=family))
            lib_path = os.path.join(scratch, os.path.basename(src))
            shutil.copy(src, lib_path)
            lib = pg.Library.open(lib_path, robot=robot)
            problems = load_problems(os.path.join(DATA, "panda", family), robot.joint_names)
            problems = problems[args.first - 1 :]
            if args.primitives:
                prims = lib.data.primitives[: args.primitives]
                checker = make_checker(robot, problems[10].scene)
                for x in prims[:20]:  # warm
                    checker.path_valid(x, 0.02), checker.path_clearance(x)
                t = time.perf_counter()
                samp_ok = np.array([checker.path_valid(x, 0.02) for x in prims])
                t_samp = time.perf_counter() - t
                t = time.perf_counter()
                cont = [checker.path_clearance(x) for x in prims]
                t_cont = time.perf_counter() - t
                cont_ok = np.array([c.certified for c in cont])
                print(
                    f"{family:>22} primitives: {len(prims)} in scene {problems[10].name} | sampled 0.02 rad "
                    f"{t_samp * 1e3:.0f} ms ({samp_ok.sum()} valid) | continuous {t_cont * 1e3:.0f} ms "
                    f"({cont_ok.sum()} certified) = {t_cont / t_samp:.2f}x | valid, not certified "
                    f"{int((samp_ok & ~cont_ok).sum())}; certified, sampled-invalid {int((cont_ok & ~samp_ok).sum())}",
                    flush=True,
                )
            got = 0
            for p in problems:
                if got >= want:
                    break
                plan = lib.plan(p.start, p.goal, p.scene, timeout=args.timeout)
                if not plan.ok:
                    print(f"{family}: a plan failed ({plan.reason}); skipped", file=sys.stderr)
                    continue
                got += 1
                checker = make_checker(robot, p.scene)
                pcs = pieces_of(plan)
                cont = lambda: [checker.path_clearance(path, a, b) for path, a, b in pcs]  # noqa: E731
                samp = lambda: [checker.path_valid(SubPath(path, a, b), 0.02) for path, a, b in pcs]  # noqa: E731
                cont(), samp()  # warm: margin managers, pools
                c_res, t_c = best_of(cont, args.repeat)
                s_res, t_s = best_of(samp, args.repeat)
                cert_kw = dict(
                    scene=p.scene,
                    start=p.start,
                    goal=p.goal,
                    start_velocity=np.zeros(robot.dof),
                    goal_velocity=np.zeros(robot.dof),
                    samples=plan.trajectory,
                )
                motion = plan.motion
                vc, t_vc = best_of(lambda: pg.verify(robot, motion, collision="continuous", **cert_kw), args.repeat)
                vs, t_vs = best_of(
                    lambda: pg.verify(robot, motion, collision="sampled", resolution=0.02, **cert_kw), args.repeat
                )
                n_s = sum(checker.path_samples(SubPath(path, a, b), 0.02).size for path, a, b in pcs)
                fcl = verifier_checker(robot, p.scene, "fcl")  # python-fcl on the verifier's own read
                dense = [fcl.valid_many(fcl._samples(SubPath(path, a, b), 0.002)[1]) for path, a, b in pcs]
                fcl_bad = not all(d.all() for d in dense)
                clear = [c.min_clearance for c in c_res if c.min_clearance is not None]
                rows.append(
                    {
                        "family": family,
                        "cert": bool(all(c.certified for c in c_res)),
                        "samp": bool(all(s_res)),
                        "t_c": t_c,
                        "t_s": t_s,
                        "q_c": sum(c.queries for c in c_res),
                        "q_s": n_s,
                        "clear": min(clear) if clear else float("nan"),
                        "fcl_bad": fcl_bad,
                        "guarantee": plan.certificate.collision_guarantee if plan.certificate else None,
                        "method": plan.method,
                        "pieces": len(pcs),
                        "dense": int(sum(d.size for d in dense)),
                        "t_vc": t_vc,
                        "t_vs": t_vs,
                        "vq_c": vc.collision_checks,
                        "vq_s": vs.collision_checks,
                        "v_ok": (vc.passed, vs.passed),
                    }
                )
                r = rows[-1]
                print(
                    f"{family:>22} {p.name if hasattr(p, 'name') else '':>12} {r['method']:>24} "
                    f"pieces {r['pieces']:3d} cont {t_c * 1e3:7.2f} ms {r['q_c']:6d} q | sampled "
                    f"{t_s * 1e3:7.2f} ms {r['q_s']:6d} q | ratio t {t_c / t_s:5.2f} q {r['q_c'] / r['q_s']:5.2f}"
                    f" | clear >= {r['clear'] * 1e3:7.3f} mm | cert {r['cert']} samp {r['samp']} "
                    f"| verify cont {t_vc * 1e3:6.1f} ms ({r['vq_c']} q) sampled {t_vs * 1e3:6.1f} ms "
                    f"({r['vq_s']} q) passed {r['v_ok']} | fcl dense {r['dense']} "
                    f"{'COLLIDES' if fcl_bad else 'free'} | {r['guarantee']}",
                    flush=True,
                )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    if not rows:
        print("no plans")
        return 1
    print()
    for fam in families + ["all"]:
        sel = [r for r in rows if fam == "all" or r["family"] == fam]
        if not sel:
            continue
        tc, ts = np.array([r["t_c"] for r in sel]), np.array([r["t_s"] for r in sel])
        qc, qs = np.array([r["q_c"] for r in sel]), np.array([r["q_s"] for r in sel])
        print(
            f"{fam:>22}: {len(sel)} plans | time cont/sampled: total {tc.sum() * 1e3:.1f} / {ts.sum() * 1e3:.1f} ms "
            f"= {tc.sum() / ts.sum():.2f}, median per plan {np.median(tc / ts):.2f} | queries cont/sampled: total "
            f"{qc.sum()} / {qs.sum()} = {qc.sum() / qs.sum():.2f}, median {np.median(qc / qs):.2f} | min clearance "
            f"proven: min {np.nanmin([r['clear'] for r in sel]) * 1e3:.3f} mm, median "
            f"{np.nanmedian([r['clear'] for r in sel]) * 1e3:.2f} mm | certified {sum(r['cert'] for r in sel)}"
            f"/{len(sel)}, sampled-valid {sum(r['samp'] for r in sel)}/{len(sel)}"
        )
    tc, ts = np.array([r["t_vc"] for r in rows]), np.array([r["t_vs"] for r in rows])
    qc, qs = np.array([r["vq_c"] for r in rows]), np.array([r["vq_s"] for r in rows])
    print(
        f"{'verify (whole cert.)':>22}: {len(rows)} plans | time continuous/sampled(0.02 rad): total "
        f"{tc.sum() * 1e3:.1f} / {ts.sum() * 1e3:.1f} ms = {tc.sum() / ts.sum():.2f}, median per plan "
        f"{np.median(tc / ts):.2f} | collision queries {qc.sum()} / {qs.sum()} = {qc.sum() / qs.sum():.2f} | "
        f"passed continuous {sum(r['v_ok'][0] for r in rows)}, sampled {sum(r['v_ok'][1] for r in rows)}"
    )
    print(
        f"plans found in collision by the 0.002 rad dense FCL re-check: {sum(r['fcl_bad'] for r in rows)} "
        f"of {len(rows)}"
    )
    print(
        f"plan certificates' collision_guarantee: "
        f"{ {g: sum(r['guarantee'] == g for r in rows) for g in set(r['guarantee'] for r in rows)} }"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
