"""Two trees of pathgraph asked the same warm MotionBenchMaker queries in turn: the A/B a machine whose speed
drifts by tens of per cent within minutes needs (two benchmark runs one after the other compare the moments
as much as the trees).

One long-lived process per tree — this checkout, and ``--base`` (a commit, checked out into a temporary git
worktree) — opens the family's 5,000-primitive workcell library of ``benchmarks/latency.py`` (built there;
read-only here, so neither tree writes its sidecar), asks each test instance once cold and prepares its
scene, and then, round after round, both answer the same warm query in alternating order: the request's goal
moved by 1e-4 rad per round towards the middle of the joint ranges, so that no answer is a repeat. Printed:
the medians of the wall time and of every stage per tree, each query's fastest round per tree, and the
median and geometric mean of their ratios (this tree / base).

    python benchmarks/interleaved.py --base 787dc2d
    python benchmarks/interleaved.py --base 787dc2d --family box_panda --problems 51-57 --rounds 3

Keep the instances to at most 8: the verifier keeps 8 scene checkers per thread (pathgraph/plans/verify.py),
and more instances rebuild one for every query.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
STAGES = ("attach", "search", "time", "certify", "fallback")


def worker(root: str, family: str, ids: list[int], data: str, library: str) -> None:
    """Serve queries for the tree at ``root``: one line per query index read from stdin, one JSON line out."""
    sys.path.insert(0, root)
    import numpy as np

    import pathgraph as pg
    from pathgraph.geometry.problem import load_problems, mbm_robot

    robot = mbm_robot(data)
    probs = load_problems(os.path.join(data, "panda", family), robot.joint_names)
    test = [probs[i - 1] for i in ids]
    lib = pg.Library.open(library, robot=robot)
    q0 = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    lib.plan(q0, q0 + 0.1)
    lib.ready()
    for p in test:  # cold once, then the scene prepared: what follows is warm
        lib.plan(p.start, p.goal, p.scene)
        lib.prepare(p.scene)
    print("ready", flush=True)
    mid = 0.5 * (np.asarray(robot.position_lower) + np.asarray(robot.position_upper))
    rounds = 0
    for line in sys.stdin:
        k = int(line)
        p = test[k]
        rounds += 1
        goal = p.goal + 1e-4 * rounds * np.sign(mid - p.goal)
        t = time.perf_counter()
        plan = lib.plan(p.start, goal, p.scene, timeout=5)
        wall = time.perf_counter() - t
        row = {"k": k, "wall": wall, "ok": bool(plan.ok), "duration": plan.duration if plan.ok else None}
        print(json.dumps({**row, **{s: plan.timings.get(s, 0.0) for s in STAGES}}), flush=True)


def parse_ids(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", help="the commit to compare this checkout with")
    ap.add_argument("--family", default="bookshelf_small_panda")
    ap.add_argument("--problems", default="51,52,53,55,57,59,60", help="test instances (default: %(default)s)")
    ap.add_argument("--rounds", type=int, default=4, help="warm queries per instance and tree")
    ap.add_argument("--worker", nargs=5, metavar=("ROOT", "FAMILY", "IDS", "DATA", "LIBRARY"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        root, family, ids, data, library = args.worker
        worker(root, family, parse_ids(ids), data, library)
        return
    sys.path.insert(0, HERE)
    from pipeline import shared

    data = shared("data", "motionbenchmaker")
    library = os.path.join(HERE, ".cache", f"workcell-{args.family}-5000-0001-0050.db")
    if not args.base:
        raise SystemExit("interleaved.py: --base COMMIT is required")
    if not os.path.exists(library):
        raise SystemExit(f"interleaved.py: {library} is missing (python benchmarks/latency.py builds it)")
    ids = parse_ids(args.problems)
    tmp = tempfile.mkdtemp(prefix="pathgraph-base-")
    base = os.path.join(tmp, "tree")
    subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", "-q", base, args.base], check=True)
    try:
        subprocess.run([sys.executable, "-m", "compileall", "-q", os.path.join(base, "pathgraph"),
                        os.path.join(base, "planners")], check=True)  # fmt: skip
        trees = {"this tree": ROOT, f"base {args.base}": base}
        procs = {}
        for name, root in trees.items():
            cmd = [sys.executable, __file__, "--worker", root, args.family, ",".join(map(str, ids)), data, library]
            procs[name] = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        for p in procs.values():
            while (line := p.stdout.readline()) and line.strip() != "ready":
                pass
        rows: dict = {name: [] for name in trees}
        names = list(trees)
        for r in range(args.rounds):
            for k in range(len(ids)):
                for name in names if (r + k) % 2 == 0 else names[::-1]:
                    procs[name].stdin.write(f"{k}\n")
                    procs[name].stdin.flush()
                    rows[name].append(json.loads(procs[name].stdout.readline()))
        for p in procs.values():
            p.stdin.close()
            p.wait()
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", base], check=False)
    report(args, ids, rows)


def report(args, ids, rows: dict) -> None:
    import numpy as np

    print(f"\n{args.family} {args.problems}, {args.rounds} warm rounds per instance, the trees alternating\n")
    print("| tree | ok | wall | " + " | ".join(STAGES) + " |")
    print("|---|---|---|" + "---|" * len(STAGES))
    for name, rs in rows.items():
        med = [1e3 * float(np.median([r[s] for r in rs])) for s in ("wall", *STAGES)]
        print(f"| {name} | {sum(r['ok'] for r in rs)}/{len(rs)} | " + " | ".join(f"{v:.2f} ms" for v in med) + " |")
    this, base = rows.values()
    best = [[min(r["wall"] for r in rs if r["k"] == k) for k in range(len(ids))] for rs in (this, base)]
    ratio = np.array(best[0]) / np.array(best[1])
    print(f"\neach instance's fastest round, this tree (ms): {np.round(1e3 * np.array(best[0]), 1).tolist()}")
    print(f"each instance's fastest round, base (ms):      {np.round(1e3 * np.array(best[1]), 1).tolist()}")
    print(f"this / base: median {np.median(ratio):.3f}, geometric mean {np.exp(np.mean(np.log(ratio))):.3f}")


if __name__ == "__main__":
    main()
