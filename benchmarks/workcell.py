"""Workcell libraries on MotionBenchMaker: built from one range of a family's problems, asked the others.

For each family (table_pick_panda, box_panda, bookshelf_small_panda; the robot of the dataset's
robots/panda), in the same run:

- **workcell library**: ``build_library`` with the scenes and the requests of the training range
  (``BuildOptions(scenes=..., tasks=...)``; default 5,000 primitives from 0001-0050, and 3,000 from
  0001-0030), then the problems of the test range (default 0051-0100: instances the library never saw);
- **pipeline**: OMPL RRTConnect + OMPL simplification + toppra (benchmarks/pipeline.py ``pipeline_plan``,
  RRTConnect time limit = the budget), its trajectory handed to pathgraph's independent verifier (not timed);
- **robot-only library**: the same primitive count without scenes or tasks (``BuildOptions(primitives=N,
  seed=1)``), on the same test problems: what the workcell build buys.

Every library answers each test problem twice: **cold** (the first query in that scene, nothing prepared;
one open library, each test problem has its own scene) and **warm** (after ``lib.prepare(scene)``; answers
are never cached, so this is a fresh plan). Latency is the wall time of ``lib.plan`` with the budget
(``timeout=``), certification included, over every query (failures too). "From the library" means an
ok plan whose method is "library" or "direct" (not the RRTConnect fallback). Plan durations are compared
with the pipeline's on the problems both solved (warm plans). The learn measure copies the workcell
library to a scratch file, opens it ``writable``, asks the test queries twice with ``learn=True`` and
counts the second pass's answers from the library. Build time is the wall time of ``build_library`` when
it built the file from nothing ("reused" for a complete file of the same inputs in benchmarks/.cache/).

    python benchmarks/workcell.py                        # 3 families, 5,000:1-50 and 3,000:1-30, test 51-100
    python benchmarks/workcell.py --primitives 300 --train 1-4 --test 5-6 --families box_panda   # quick look
    python benchmarks/workcell.py --only-learn             # the learn=True measure alone
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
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
from pathgraph.library.storage import LibraryFile  # noqa: E402
from pathgraph.geometry.tasks import Task  # noqa: E402
from pipeline import pipeline_plan, shared, verify_pipeline  # noqa: E402

FAMILIES = ("table_pick_panda", "box_panda", "bookshelf_small_panda")
CACHE = os.path.join(HERE, ".cache")
LIBRARY_METHODS = ("library", "direct")
GOALS = {"from_library": 0.90, "warm_p50": 0.010, "warm_p95": 0.050, "cold_p50": 0.050, "learn": 0.98, "build": 180.0}


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- arguments
def parse_range(text: str) -> tuple[int, int]:
    """ "1-50" -> (1, 50): problem numbers NNNN of requestNNNN.yaml, both ends included."""
    try:
        a, b = (int(v) for v in text.split("-"))
    except ValueError:
        raise SystemExit(f"a range is FIRST-LAST (problem numbers), got {text!r}") from None
    if not 1 <= a <= b:
        raise SystemExit(f"a range needs 1 <= FIRST <= LAST, got {text!r}")
    return a, b


def parse_configs(text: str) -> list[tuple[int, tuple[int, int]]]:
    """ "5000:1-50,3000:1-30" -> [(5000, (1, 50)), (3000, (1, 30))]."""
    out = []
    for item in text.split(","):
        n, _, rng = item.strip().partition(":")
        try:
            n = int(n)
        except ValueError:
            raise SystemExit(f"a config is PRIMITIVES:FIRST-LAST, got {item!r}") from None
        out.append((n, parse_range(rng or "1-50")))
    return out


def in_range(problems, rng):
    a, b = rng
    return [p for p in problems if a <= int(p.name.rsplit("/", 1)[-1]) <= b]


# ----------------------------------------------------------------------------- building
def build(robot, path: str, options: BuildOptions, urdf: str, workers: int) -> dict:
    """Build or reuse ``path``; {"status": built/reused/resumed, "seconds" (built only), counts}."""
    before = None
    if os.path.exists(path) and os.path.getsize(path) > 0:
        try:
            f = LibraryFile.open(path, require_complete=False)
            before = "complete" if f.meta("complete") else "partial"
            f.close()
        except pg.PathgraphError as exc:
            raise SystemExit(f"{path}: {exc} (delete it to rebuild)") from None
    t = time.perf_counter()
    s = build_library(robot, path, options, workers=workers, robot_name=urdf)
    wall = time.perf_counter() - t
    if not s.resumed:
        status = "built"
    elif before == "complete":
        status = "reused"
    else:
        status = "resumed"  # part of it built earlier: its time is not a build time
    return {
        "status": status,
        "seconds": wall if status == "built" else None,
        "wall": wall,
        "summary_seconds": s.seconds,
        "primitives": s.primitives,
        "switches": s.switches,
        "digest": s.digest,
    }


# ----------------------------------------------------------------------------- querying
class Asker:
    """``lib.plan`` with the budget when the planner takes ``timeout=`` (else without), timed."""

    def __init__(self, timeout: float):
        self.timeout = timeout
        self.with_timeout = True

    def __call__(self, lib, p, **kw) -> tuple[object, float, str | None]:
        """(plan or None, wall seconds, error)."""
        t = time.perf_counter()
        try:
            plan = self._plan(lib, p, **kw)
        except pg.PathgraphError as exc:
            return None, time.perf_counter() - t, f"{type(exc).__name__}: {exc}"
        return plan, time.perf_counter() - t, None

    def _plan(self, lib, p, **kw):
        if self.with_timeout:
            try:
                return lib.plan(p.start, p.goal, p.scene, timeout=self.timeout, **kw)
            except (TypeError, pg.InputError) as exc:
                msg = str(exc)
                if "timeout" not in msg or not (isinstance(exc, TypeError) or msg.startswith("unknown")):
                    raise
                log(f"  (lib.plan takes no timeout= yet: {msg[:120]}; asking without the budget)")
                self.with_timeout = False
        return lib.plan(p.start, p.goal, p.scene, **kw)


def record(plan, wall: float, error: str | None, **extra) -> dict:
    r = {"ok": bool(plan is not None and plan.ok), "latency": wall, "error": error, **extra}
    if plan is not None:
        r.update(
            method=plan.method,
            reason=plan.reason,
            timings_total=plan.timings.get("total"),
            from_library=bool(plan.ok and plan.method in LIBRARY_METHODS),
        )
        if plan.ok:
            r.update(
                duration=float(plan.duration), certified=bool(plan.certificate is not None and plan.certificate.passed)
            )
        if isinstance(plan.info, dict) and "learned" in plan.info:
            r.update(learned=plan.info["learned"], learn=plan.info.get("learn"))
    else:
        r.update(method=None, from_library=False)
    return r


def short(r: dict) -> str:
    if r["ok"]:
        return f"{r['method']:>8} {r['latency'] * 1e3:7.1f} ms {r['duration']:5.2f} s"
    return f"{'FAIL':>8} {r['latency'] * 1e3:7.1f} ms ({(r.get('reason') or r.get('error') or '')[:40]})"


def run_pipeline(robot, p, seed: int, timeout: float, resolution: float) -> dict:
    checker = make_checker(robot, p.scene)
    try:
        out = pipeline_plan(robot, checker, p.start, p.goal, time_limit=timeout, seed=seed)
    except pg.PathgraphError as exc:
        return {"ok": False, "latency": float("nan"), "reason": f"{type(exc).__name__}: {exc}"}
    r = {
        "ok": bool(out["ok"]),
        "latency": out["timings"]["total"],
        "reason": out["reason"],
        "timings": {k: float(v) for k, v in out["timings"].items()},
    }
    if out["ok"]:
        cert = verify_pipeline(robot, out, p, resolution)
        r.update(
            duration=float(out["duration"]), verifier=bool(cert.passed), collision_free=bool(out["collision_free"])
        )
    return r


def learn_passes(path: str, robot, test, ask: Asker) -> dict:
    """Two passes of the test queries with learn=True on a scratch copy of ``path``."""
    scratch = tempfile.mkdtemp(prefix="workcell-learn-")
    try:
        copy = os.path.join(scratch, os.path.basename(path))
        shutil.copy(path, copy)
        for ext in ("-wal", "-shm"):  # a closed library has none; copied if a reader left them
            if os.path.exists(path + ext):
                shutil.copy(path + ext, copy + ext)
        try:
            lib = pg.Library.open(copy, robot=robot, writable=True)
        except TypeError as exc:
            return {"available": False, "why": str(exc)}
        passes = []
        for k in (1, 2):
            rows = []
            for p in test:
                try:
                    plan, wall, err = ask(lib, p, learn=True)
                except TypeError as exc:
                    return {"available": False, "why": str(exc)}
                rows.append(record(plan, wall, err, problem=p.name))
                log(
                    f"    learn pass {k} {p.name}: {short(rows[-1])}"
                    + (f"; learned {rows[-1]['learned']}" if rows[-1].get("learned") else "")
                    + (f"; {rows[-1]['learn']}" if str(rows[-1].get("learn") or "").startswith("not") else "")
                )
            passes.append(rows)
        return {
            "available": True,
            "pass1": passes[0],
            "pass2": passes[1],
            "learned_primitives": int(getattr(lib, "learned", 0)),
        }
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# ----------------------------------------------------------------------------- tables
def pct(values, q) -> float:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.percentile(v, q)) if v else float("nan")


def ms(v: float) -> str:
    return f"{v * 1e3:.1f}" if np.isfinite(v) else "—"


def met(flag) -> str:
    return "—" if flag is None else ("met" if flag else "NOT met")


def measures(lib_rows: dict, pipe: list[dict], workcell: bool) -> list[tuple[str, object]]:
    """[(value text, met flag)] per measure row for one family (or all families pooled)."""
    cold, warm, n = lib_rows["cold"], lib_rows["warm"], len(lib_rows["warm"])
    out = []
    for rows in (cold, warm):
        k = sum(r["from_library"] for r in rows)
        out.append((f"{k}/{n} ({k / n:.0%})" if n else "—", (k >= GOALS["from_library"] * n) if n else None))
    ps = sum(r["ok"] for r in pipe)
    for rows in (cold, warm):
        k = sum(r["ok"] for r in rows)
        over = sum(r["ok"] and r["latency"] > lib_rows["timeout"] for r in rows)
        out.append((f"{k} vs {ps}" + (f" ({over} over budget)" if over else ""), k >= ps if n else None))
    w50, w95 = pct([r["latency"] for r in warm], 50), pct([r["latency"] for r in warm], 95)
    out.append((f"{ms(w50)} / {ms(w95)} ms", (w50 <= GOALS["warm_p50"] and w95 <= GOALS["warm_p95"]) if n else None))
    c = [r["latency"] for r in cold if r.get("cold")]
    c50 = pct(c, 50)
    out.append((f"{ms(c50)} ms (n={len(c)})", c50 <= GOALS["cold_p50"] if c else None))
    both = [(w["duration"], q["duration"]) for w, q in zip(warm, pipe) if w["ok"] and q["ok"]]
    if both:
        a, b = np.median([x for x, _ in both]), np.median([y for _, y in both])
        out.append((f"{a:.2f} vs {b:.2f} s (n={len(both)})", bool(a <= b)))
    else:
        out.append(("— (no problem solved by both)", None))
    if workcell:
        lr = lib_rows.get("learn")
        if lr is None:
            out.append(("not measured (--no-learn)", None))
        elif not lr["available"]:
            out.append(("not measured (learn unavailable)", None))
        else:
            k, m = sum(r["from_library"] for r in lr["pass2"]), len(lr["pass2"])
            first = sum(r["from_library"] for r in lr["pass1"])
            errors = sum(str(r.get("learn") or "").startswith("not learned:") for r in lr["pass1"] + lr["pass2"])
            out.append(
                (
                    f"{k}/{m} ({k / m:.0%}; 1st pass {first}/{m}" + (f"; {errors} learn errors" if errors else "") + ")"
                    if m
                    else "—",
                    (k >= GOALS["learn"] * m) if m else None,
                )
            )
    b = lib_rows["build"]
    if b is None:
        out.append(("—", None))
    elif b["seconds"] is None:
        out.append((b["status"], None))
    else:
        out.append((f"{b['seconds']:.0f} s", b["seconds"] <= GOALS["build"] if workcell else None))
    ver = [
        r["certified"]
        for r in cold
        + warm
        + sum(
            (
                lib_rows["learn"][k]
                for k in ("pass1", "pass2")
                if lib_rows.get("learn") and lib_rows["learn"]["available"]
            ),
            [],
        )
        if r["ok"]
    ]
    out.append((f"{sum(ver)}/{len(ver)}", all(ver)))
    return out


MEASURES = [
    ("queries answered from the library, cold (method library/direct, not fallback)", "≥ 90 %"),
    ("queries answered from the library, warm", "≥ 90 %"),
    ("solved cold vs pipeline, same budget", "≥ pipeline, every family"),
    ("solved warm vs pipeline, same budget", "≥ pipeline, every family"),
    ("warm latency p50 / p95 (prepare(scene) first; certification included)", "≤ 10 / ≤ 50 ms"),
    ("cold latency p50 (first query in the scene)", "≤ 50 ms"),
    ("plan duration median vs pipeline's (problems both solved)", "≤ pipeline"),
    ("learn=True, second pass from the library", "≥ 98 %"),
    ("build time (primitives, scenes; wall of build_library)", "≤ 3 min"),
    ("returned ok plans passing the independent verifier", "all"),
]


def pooled(per_family: dict) -> dict:
    fams = list(per_family.values())
    out = {
        "cold": sum((f["cold"] for f in fams), []),
        "warm": sum((f["warm"] for f in fams), []),
        "timeout": fams[0]["timeout"],
        "build": None,
        "learn": None,
    }
    learns = [f.get("learn") for f in fams]
    if all(lr is not None for lr in learns):
        if all(lr["available"] for lr in learns):
            out["learn"] = {
                "available": True,
                "pass1": sum((lr["pass1"] for lr in learns), []),
                "pass2": sum((lr["pass2"] for lr in learns), []),
            }
        else:
            out["learn"] = {"available": False}
    builds = [f["build"] for f in fams if f["build"] is not None]
    if builds and all(b["seconds"] is not None for b in builds):
        out["build"] = {"status": "built", "seconds": max(b["seconds"] for b in builds)}
    elif builds:
        out["build"] = {
            "status": "reused" if all(b["status"] == "reused" for b in builds) else "reused/resumed (not all built)",
            "seconds": None,
        }
    return out


def print_table(title: str, per_family: dict, pipes: dict, workcell: bool) -> None:
    fams = list(per_family)
    cols = {f: measures(per_family[f], pipes[f], workcell) for f in fams}
    allp = sum((pipes[f] for f in fams), [])
    overall = measures(pooled(per_family), allp, workcell)
    rows = [m for m in MEASURES if workcell or not m[0].startswith("learn")]
    print()
    print(f"**{title}**")
    print()
    head = ["measure", "goal"] + sum(([f, ""] for f in [*fams, "overall"]), [])
    print("| " + " | ".join(head) + " |")
    print("|---|---|" + "---|---|" * (len(fams) + 1))
    for k, (name, goal) in enumerate(rows):
        cells = []
        for f in fams:
            v, ok = cols[f][k]
            cells += [v, met(ok)]
        v, ok = overall[k]
        if name.startswith("solved"):  # "on every family"
            flags = [cols[f][k][1] for f in fams]
            ok = None if all(x is None for x in flags) else all(x is not False for x in flags)
        if name.startswith("build"):
            v = f"max {v}" if v.endswith(" s") else v
            flags = [cols[f][k][1] for f in fams]
            ok = None if any(x is None for x in flags) else all(flags)
        cells += [v, met(ok)]
        print(f"| {name} | {goal} | " + " | ".join(cells) + " |")


def print_learn(results: dict, test_range) -> None:
    """The learn=True row alone (``--only-learn``): per library and family, the second pass's answers
    from the library (goal ≥ 98 %), the first pass's, and the primitives learned."""
    print()
    print(
        f"**learn=True, test problems {test_range[0]:04d}-{test_range[1]:04d} asked twice (goal: second pass "
        f"≥ 98 % from the library)**"
    )
    print()
    print("| library | family | 1st pass from the library | 2nd pass from the library | learned primitives | |")
    print("|---|---|---|---|---|---|")
    for label, per_family in results.items():
        for fam, lr in [*per_family.items(), ("overall", None)]:
            rows = [x for x in per_family.values() if x.get("available")] if lr is None else [lr]
            if not rows or not all(x.get("available") for x in rows):
                print(f"| {label} | {fam} | — | not measured | — | |")
                continue
            p1 = sum((x["pass1"] for x in rows), [])
            p2 = sum((x["pass2"] for x in rows), [])
            k1, k2, m = sum(r["from_library"] for r in p1), sum(r["from_library"] for r in p2), len(p2)
            learned = sum(x["learned_primitives"] for x in rows)
            print(
                f"| {label} | {fam} | {k1}/{m} ({k1 / m:.0%}) | {k2}/{m} ({k2 / m:.0%}) | {learned} | "
                f"{met(k2 >= GOALS['learn'] * m)} |"
            )


def print_pipeline(pipes: dict) -> None:
    print()
    print("**pipeline (RRTConnect + simplify + toppra), the same test problems, same run**")
    print()
    print(
        "| family | solved | p50 / p95 latency ms | median duration s | pass pathgraph's verifier | "
        "collision-free spline |"
    )
    print("|---|---|---|---|---|---|")
    for fam, rows in [*pipes.items(), ("overall", sum(pipes.values(), []))]:
        ok = [r for r in rows if r["ok"]]
        lat = [r["latency"] for r in ok]
        dur = np.median([r["duration"] for r in ok]) if ok else float("nan")
        print(
            f"| {fam} | {len(ok)}/{len(rows)} | {ms(pct(lat, 50))} / {ms(pct(lat, 95))} | {dur:.2f} | "
            f"{sum(r['verifier'] for r in ok)}/{len(ok)} | {sum(r['collision_free'] for r in ok)}/{len(ok)} |"
        )


# ----------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument(
        "--configs",
        default="5000:1-50,3000:1-30",
        help="workcell libraries, PRIMITIVES:TRAIN-RANGE,... (default: %(default)s)",
    )
    ap.add_argument(
        "--primitives", type=int, default=None, help="one workcell library of this many primitives (replaces --configs)"
    )
    ap.add_argument("--train", default=None, help="its training range with --primitives (default 1-50)")
    ap.add_argument("--test", default="51-100", help="test range (default: %(default)s)")
    ap.add_argument("--timeout", type=float, default=5.0, help="budget per query, both planners (s)")
    ap.add_argument("--no-learn", action="store_true", help="skip the learn=True measure")
    ap.add_argument("--no-robot-only", action="store_true", help="skip the robot-only libraries")
    ap.add_argument("--workers", type=int, default=1, help="build workers (default: %(default)s)")
    ap.add_argument("--json", default=None, help="write the per-problem results to this file")
    ap.add_argument(
        "--only-learn",
        action="store_true",
        help="the learn=True measure alone (two passes of the test queries), on the same libraries",
    )
    args = ap.parse_args()

    if args.primitives is not None or args.train is not None:
        configs = [(args.primitives or 5000, parse_range(args.train or "1-50"))]
    else:
        configs = parse_configs(args.configs)
    test_range = parse_range(args.test)
    families = [f for f in args.families.split(",") if f]
    for _, (a, b) in configs:
        if not (b < test_range[0] or a > test_range[1]):
            log(f"WARNING: training range {a}-{b} overlaps the test range {args.test}")

    root = shared("data", "motionbenchmaker")
    robot = mbm_robot(root)
    urdf = os.path.join(root, "robots", "panda", "panda.urdf")
    os.makedirs(CACHE, exist_ok=True)
    ask = Asker(args.timeout)
    cpu0, wall0 = busy_cpu_seconds(), time.perf_counter()
    q0 = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    q1 = np.array([0.1, -0.7, 0.1, -2.2, 0.1, 1.6, 0.8])

    counts = sorted({n for n, _ in configs})
    robot_only_builds = {}
    if not (args.no_robot_only or args.only_learn):
        for n in counts:
            path = os.path.join(CACHE, f"workcell-robot-only-panda-{n}.db")
            b = build(robot, path, BuildOptions(primitives=n, seed=1), urdf, args.workers)
            robot_only_builds[n] = (path, b)
            log(
                f"robot-only library {path}: {b['primitives']} primitives, {b['status']}"
                + (f" in {b['seconds']:.1f} s" if b["seconds"] is not None else "")
            )

    raw = {"args": vars(args), "cpus": os.cpu_count(), "families": {}}
    pipes: dict = {}
    results: dict = {}  # label -> family -> {"cold", "warm", "build", "learn", "timeout"}
    for fam in families:
        probs = load_problems(os.path.join(root, "panda", fam), robot.joint_names)
        test = in_range(probs, test_range)
        if not test:
            raise SystemExit(f"{fam}: no problem in the test range {args.test}")
        libs = []  # (label, path, build, workcell?)
        for n, rng in configs:
            train = in_range(probs, rng)
            path = os.path.join(CACHE, f"workcell-{fam}-{n}-{rng[0]:04d}-{rng[1]:04d}.db")
            opts = BuildOptions(
                primitives=n, seed=1, scenes=[p.scene for p in train], tasks=[Task(p.start, p.goal) for p in train]
            )
            log(f"{fam}: workcell library {n} primitives from {len(train)} problems {rng[0]}-{rng[1]} ...")
            b = build(robot, path, opts, urdf, args.workers)
            log(
                f"{fam}: {path}: {b['primitives']} primitives, {b['switches']}, {b['status']}"
                + (f" in {b['seconds']:.1f} s" if b["seconds"] is not None else "")
            )
            libs.append((f"workcell library, {n} primitives from {rng[0]:04d}-{rng[1]:04d}", path, b, True))
        for n, (path, b) in robot_only_builds.items():
            libs.append((f"robot-only library, {n} primitives (no scenes, no tasks)", path, b, False))
        if args.only_learn:
            for label, path, _, wc in libs:
                if wc:
                    log(f"{fam}: learn passes on a copy of {path}")
                    results.setdefault(label, {})[fam] = learn_passes(path, robot, test, ask)
            continue
        opened = []
        for label, path, b, wc in libs:
            lib = pg.Library.open(path, robot=robot)
            lib.plan(q0, q1)  # warm the JIT and the pools (no test scene)
            opened.append(lib)
            results.setdefault(label, {})[fam] = {
                "cold": [],
                "warm": [],
                "build": b,
                "learn": None,
                "timeout": args.timeout,
                "workcell": wc,
            }
        resolution = opened[0].planner.resolution
        seen = [set() for _ in opened]
        pipes[fam] = []
        log(f"{fam}: {len(test)} test problems {test[0].name} .. {test[-1].name}")
        for i, p in enumerate(test):
            pr = run_pipeline(robot, p, i + 1, args.timeout, resolution)
            pr["problem"] = p.name
            pipes[fam].append(pr)
            line = [
                f"  {p.name}: pipeline "
                + (f"ok {pr['latency'] * 1e3:7.1f} ms {pr['duration']:5.2f} s" if pr["ok"] else "FAIL")
            ]
            digest = p.scene.digest()
            for k, ((label, _, _, _), lib) in enumerate(zip(libs, opened)):
                R = results[label][fam]
                plan, wall, err = ask(lib, p)
                R["cold"].append(record(plan, wall, err, problem=p.name, cold=digest not in seen[k]))
                seen[k].add(digest)
                lib.prepare(p.scene)
                plan, wall, err = ask(lib, p)
                R["warm"].append(record(plan, wall, err, problem=p.name))
                line.append(f"[{k}] cold {short(R['cold'][-1])}; warm {short(R['warm'][-1])}")
            log(" | ".join(line))
        del opened
        if not args.no_learn:
            for label, path, _, wc in libs:
                if wc:
                    log(f"{fam}: learn passes on a copy of {path}")
                    results[label][fam]["learn"] = learn_passes(path, robot, test, ask)
        raw["families"][fam] = {
            "pipeline": pipes[fam],
            "libraries": {
                label: {
                    "path": path,
                    "build": b,
                    "cold": results[label][fam]["cold"],
                    "warm": results[label][fam]["warm"],
                    "learn": results[label][fam]["learn"],
                }
                for label, path, b, _ in libs
            },
        }
    wall = time.perf_counter() - wall0
    if args.only_learn:
        print_learn(results, test_range)
        return

    print(
        f"Test problems {test_range[0]:04d}-{test_range[1]:04d} of {', '.join(families)}; budget "
        f"{args.timeout:g} s per query{'' if ask.with_timeout else ' (NOT passed to lib.plan: no timeout= yet)'}; "
        f"{os.cpu_count()} cpus; run {wall:.0f} s."
    )
    for label, per_family in results.items():
        print_table(label, per_family, pipes, next(iter(per_family.values()))["workcell"])
    print_pipeline(pipes)
    errors = sorted(
        {
            r["learn"]
            for per_family in results.values()
            for R in per_family.values()
            if R.get("learn") and R["learn"].get("available")
            for r in R["learn"]["pass1"] + R["learn"]["pass2"]
            if str(r.get("learn") or "").startswith("not learned:")
        }
    )
    unavailable = sorted(
        {
            R["learn"].get("why", "")
            for per_family in results.values()
            for R in per_family.values()
            if R.get("learn") and not R["learn"]["available"]
        }
    )
    if errors or unavailable:
        print()
    for e in errors:
        print(f"- learn error reported by plan.info['learn']: {e}")
    for e in unavailable:
        print(f"- learn unavailable: {e}")
    warn = contention_warning(cpu0, wall)
    if warn:
        print()
        print(warn)
    raw["wall"] = wall
    raw["contention_warning"] = warn
    raw["timeout_passed"] = ask.with_timeout
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(raw, fh, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
        print(f"\nper-problem results: {args.json}")


if __name__ == "__main__":
    main()
