"""What opening a library costs a fresh process: import, ``Library.open``, memory, the CLI's wall time and the
first query — each beside same-run baselines (``python -c pass``, ``import numpy, pinocchio``), best of 3.

    python benchmarks/startup.py                 # the 5,000-primitive robot-level Panda library of latency.py
    python benchmarks/startup.py --repeat 5

Every row runs in a new Python process (``sys.executable``), so nothing is warm but the OS page cache and
numba's on-disk cache; pathgraph's modules are byte-compiled first (as a wheel install has them). A
library opens without loading a kernel: the warm-up (planners/warmup.py) runs on a background thread, and
the first query is measured both after it (``Library.ready()``) and at once after the open (then it waits
for the warm-up, which its ``planned in`` includes). The library is the one ``benchmarks/latency.py``
builds (MotionBenchMaker's Panda URDF, 5,000 primitives, seed 1; built here if missing), opened as a new
user opens it: ``Library.open(path)``, the robot rebuilt from the file. Goals of the issue "open in a
blink" are printed beside each row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from machine import child_map, smaps_kb  # noqa: E402

#: One probe: run in a fresh process, prints one JSON line of its own measurements.
PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import pathgraph as pg
t1 = time.perf_counter()

def anon():
    for line in open("/proc/self/status"):
        if line.startswith("RssAnon:"):
            return int(line.split()[1]) * 1024
    return 0

a0 = anon()
lib = pg.Library.open(sys.argv[1])
t2 = time.perf_counter()
out = {"import": t1 - t0, "open": t2 - t1, "primitives": len(lib.primitives)}
if len(sys.argv) > 2:
    start, goal, wait = json.loads(sys.argv[2])
    if wait:  # the warm-up (planners/warmup.py, a background thread) first: then the query alone
        lib.ready()
        out["ready"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    plan = lib.plan(start, goal, prefer_direct=False, direct=False)
    out["plan_wall"] = time.perf_counter() - t3
    out["planned_in"] = plan.timings["total"]
    out["waited"] = plan.timings.get("warm", 0.0)
    out["ok"] = bool(plan.ok)
    out["method"] = plan.method
out["anon_added"] = anon() - a0
print(json.dumps(out))
"""

START = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
GOAL = [0.1, -0.7, 0.1, -2.2, 0.1, 1.6, 0.8]


def wall(cmd: list[str], env=None) -> tuple[float, str]:
    """Wall seconds of ``cmd`` (a fresh process) and its stdout; raises if it fails."""
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    dt = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:3])} ... failed ({res.returncode}): {res.stderr.strip()[-500:]}")
    return dt, res.stdout


def best(cmd: list[str], repeat: int, env=None) -> float:
    return min(wall(cmd, env)[0] for _ in range(repeat))


def probe(path: str, repeat: int, env, query: bool, wait: bool = True) -> dict:
    """The probe's measurements, the best of ``repeat`` runs of each (min per field); ``query``: one library
    query, after the warm-up (``wait``) or at once (then it waits for the warm-up itself)."""
    runs = []
    for _ in range(repeat):
        args = [sys.executable, "-c", PROBE, path] + ([json.dumps([START, GOAL, wait])] if query else [])
        runs.append(json.loads(wall(args, env)[1].strip().splitlines()[-1]))
    out = dict(runs[0])
    for k, v in runs[0].items():
        if isinstance(v, float) or (isinstance(v, int) and not isinstance(v, bool) and k != "primitives"):
            out[k] = min(r[k] for r in runs)
    return out


def private_kb(pid: int) -> int:
    """Private memory of a process (Private_Clean + Private_Dirty of /proc/PID/smaps_rollup), kB."""
    return smaps_kb(pid, "Private_Clean:", "Private_Dirty:")


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def serve_row(path: str, env) -> tuple[float, list[int], int, list[int]]:
    """Seconds from ``pathgraph serve`` (2 planning processes) to /health 200 and one /plan answered; the
    private memory (kB) of each planning process, of a bare ``import pathgraph`` process beside it, and of the
    forkserver the planning processes are forked from."""
    import urllib.error
    import urllib.request

    bare = [sys.executable, "-c", "import pathgraph, sys; sys.stdin.readline()"]
    bare = subprocess.Popen(bare, stdin=subprocess.PIPE, env=env)
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "pathgraph", "serve", "--library", path, "--port", "0", "--threads", "2"],
        stdout=subprocess.DEVNULL,  # uvicorn's access log
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    try:
        port = None
        for line in proc.stderr:
            if "running on http://127.0.0.1:" in line:
                port = int(line.split("127.0.0.1:")[1].split()[0])
                break
        threading.Thread(target=proc.stderr.read, daemon=True).start()  # the access log, drained
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=30) as r:
                    if r.status == 200:
                        break
            except urllib.error.HTTPError:
                time.sleep(0.01)
        body = json.dumps({"start": START, "goal": GOAL}).encode()
        req = urllib.request.Request(f"http://127.0.0.1:{port}/plan", body, {"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=60) as r:
            assert r.status == 200
        seconds = time.perf_counter() - t0
        # the planning processes: forks of the pool's forkserver (faces/preload.py), which holds the copy they share
        family = child_map()
        servers = [k for k in family.get(proc.pid, []) if "forkserver" in _cmdline(k)]
        kids = [k for f in servers for k in family.get(f, [])]
        sizes = sorted((private_kb(k) for k in kids), reverse=True)[:2]
        return seconds, sizes, private_kb(bare.pid), [private_kb(f) for f in servers]
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
        bare.communicate(b"\n", timeout=30)


def library(path: str) -> str:
    """The 5,000-primitive robot-level library of benchmarks/latency.py (built if missing)."""
    if not os.path.exists(path):
        from library_builders.build import BuildOptions
        from pathgraph.geometry.problem import mbm_robot
        from pipeline import shared
        from workcell import build

        root = shared("data", "motionbenchmaker")
        urdf = os.path.join(root, "robots", "panda", "panda.urdf")
        build(mbm_robot(root), path, BuildOptions(primitives=5000, seed=1), urdf, 1)
    return path


#: The README's first plan: its library and its query around a crate (README.md, "A first plan").
CRATE_GOAL = [0.45, 1.0, 0.19, -0.86, -0.38, 2.0, -0.19]


def crate_command(path: str, out: str) -> list[str]:
    """The README's crate query as it is written there (a plan file, a plot, a CSV), its files in ``out``."""
    return [
        sys.executable, "-m", "pathgraph", "plan", "--library", path, "--start", ",".join(map(str, START)),
        "--goal", ",".join(map(str, CRATE_GOAL)), "--scene", os.path.join(ROOT, "examples", "crate.json"),
        "--out", os.path.join(out, "plan.json"), "--plot", os.path.join(out, "plan.png"),
        "--csv", os.path.join(out, "plan.csv"),
    ]  # fmt: skip


def crate_library(path: str, env) -> str:
    """The README's 2,000-primitive library of the example Panda, built as the README builds it (if missing)."""
    if not os.path.exists(path):
        cmd = [sys.executable, "-m", "pathgraph", "build", "--robot", "panda", "--primitives", "2000", "--out", path]
        print(f"building the README's library: {' '.join(cmd[1:])}", flush=True)
        wall(cmd, env)
    return path


def row(name: str, value: float, unit: str, goal: str = "", base: float | None = None) -> None:
    ratio = f"{value / base:.1f}x the baseline" if base else ""
    print(f"| {name} | {value:.3f} {unit} | {ratio} | {goal} |", flush=True)


def compile_bytecode() -> None:
    """Byte-compile pathgraph's modules into __pycache__, as installing a wheel does: an editable checkout run
    with PYTHONDONTWRITEBYTECODE (set on this project's machines) would otherwise compile every module at
    every import, which is not what a user's install pays."""
    import compileall

    for pkg in ("pathgraph", "planners", "library_builders"):
        compileall.compile_dir(os.path.join(ROOT, pkg), quiet=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", default=os.path.join(HERE, ".cache", "workcell-robot-only-panda-5000.db"))
    ap.add_argument(
        "--crate-library",
        default=os.path.join(HERE, ".cache", "readme-panda-2000.db"),
        help="the README's library (`pathgraph build --robot panda --primitives 2000`; built if missing)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs of each row; the best is reported")
    args = ap.parse_args()
    path = library(args.library)
    compile_bytecode()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])}
    crate = crate_library(args.crate_library, env)
    py = sys.executable
    t_pass = best([py, "-c", "pass"], args.repeat, env)
    t_np = best([py, "-c", "import numpy, pinocchio"], args.repeat, env)
    t_import = best([py, "-c", "import pathgraph"], args.repeat, env)
    opened = probe(path, args.repeat, env, query=False)
    planned = probe(path, args.repeat, env, query=True)
    at_once = probe(path, args.repeat, env, query=True, wait=False)
    cli = [py, "-m", "pathgraph", "plan", "--library", path, "--start", ",".join(map(str, START))]
    t_cli = best(cli + ["--goal", ",".join(map(str, GOAL))], args.repeat, env)
    with tempfile.TemporaryDirectory() as out:
        t_crate = best(crate_command(crate, out), args.repeat, env)
        crate_line = wall(crate_command(crate, out), env)[1].strip().splitlines()[-1]
    print(f"\nlibrary {path}: {opened['primitives']:,} primitives, {os.path.getsize(path) / 1e6:.1f} MB")
    print("(pathgraph's modules byte-compiled first, as a wheel install has them)\n")
    print("| measure (fresh process, best of %d) | time | against | goal |" % args.repeat)
    print("|---|---|---|---|")
    row("`python -c pass`", t_pass, "s")
    row("`import numpy, pinocchio`", t_np, "s")
    row("`import pathgraph`", t_import, "s", "", t_np)
    row("`import pathgraph` + `Library.open`", opened["import"] + opened["open"], "s", "<= 0.8 s", t_np)
    row("`Library.open` alone", opened["open"], "s", "<= 0.3 s")
    row("the warm-up after the open (background thread; `Library.ready()`)", planned["ready"], "s")
    print(f"| RssAnon added by open + one library plan | {planned['anon_added'] / 2**20:.0f} MB | | <= 100 MB |")
    first = f"first library query in a fresh process, after the warm-up (`planned in`, {planned['method']})"
    row(first, planned["planned_in"], "s", "<= 0.1 s")
    row(
        f"first library query at once after the open (`planned in`; of it waiting for the warm-up "
        f"{at_once['waited']:.3f} s)",
        at_once["planned_in"],
        "s",
        "<= 0.1 s",
    )
    row("`pathgraph plan`, a free-space query (wall)", t_cli, "s", "<= 1.5 s", t_np)
    row("`pathgraph plan`, the README's crate query with its plan file, plot and CSV (wall)", t_crate, "s", "<= 2 s")
    runs = [serve_row(path, env) for _ in range(args.repeat)]
    t_serve = min(r[0] for r in runs)
    sizes, bare, server = runs[-1][1], runs[-1][2], runs[-1][3]
    row("`pathgraph serve`, 2 planning processes: until /health is 200 and a /plan is answered", t_serve, "s", "<= 3 s")
    extra = ", ".join(f"{(k - bare) / 1024:.0f} MB" for k in sizes)
    own = ", ".join(f"{k / 1024:.0f}" for k in sizes)
    print(
        f"| each planning process of `serve`: private memory beyond a bare-import process ({own} MB private; the "
        f"bare import {bare / 1024:.0f} MB) | {extra} | | <= 50 MB |"
    )
    held = ", ".join(f"{(k - bare) / 1024:.0f} MB" for k in server) or "none"
    print(f"| the forkserver they are forked from (the preloaded copy they share), beyond a bare import | {held} | | |")
    print(
        f"\nopen + plan probe: open {planned['open']:.3f} s, plan call {planned['plan_wall']:.3f} s "
        f"(ok={planned['ok']}); RssAnon added by open alone {opened['anon_added'] / 2**20:.0f} MB"
    )
    print(f"the crate query ({crate}): {crate_line}")


if __name__ == "__main__":
    main()
