"""What opening a library costs a fresh process: import, ``Library.open``, memory, the CLI's wall time and the
first query — each beside same-run baselines (``python -c pass``, ``import numpy, pinocchio``), best of 3.

    python benchmarks/startup.py                 # the 5,000-primitive robot-level Panda library of latency.py
    python benchmarks/startup.py --repeat 5

Every row runs in a new Python process (``sys.executable``), so nothing is warm but the OS page cache and
numba's on-disk cache. The library is the one ``benchmarks/latency.py`` builds (MotionBenchMaker's Panda URDF,
5,000 primitives, seed 1; built here if missing), opened as a new user opens it: ``Library.open(path)``, the
robot rebuilt from the file. Goals of the issue "open in a blink" are printed beside each row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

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
    start, goal = json.loads(sys.argv[2])
    t3 = time.perf_counter()
    plan = lib.plan(start, goal, prefer_direct=False, direct=False)
    out["plan_wall"] = time.perf_counter() - t3
    out["planned_in"] = plan.timings["total"]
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


def probe(path: str, repeat: int, env, query: bool) -> dict:
    """The probe's measurements, the best of ``repeat`` runs of each (min per field)."""
    runs = []
    for _ in range(repeat):
        args = [sys.executable, "-c", PROBE, path] + ([json.dumps([START, GOAL])] if query else [])
        runs.append(json.loads(wall(args, env)[1].strip().splitlines()[-1]))
    out = dict(runs[0])
    for k, v in runs[0].items():
        if isinstance(v, float) or (isinstance(v, int) and not isinstance(v, bool) and k != "primitives"):
            out[k] = min(r[k] for r in runs)
    return out


def private_kb(pid: int) -> int:
    """Private memory of a process (Private_Clean + Private_Dirty of /proc/PID/smaps_rollup), kB."""
    total = 0
    with open(f"/proc/{pid}/smaps_rollup") as f:
        for line in f:
            if line.startswith(("Private_Clean:", "Private_Dirty:")):
                total += int(line.split()[1])
    return total


def children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return out


def serve_row(path: str, env) -> tuple[float, list[int], int]:
    """Seconds from ``pathgraph serve`` (2 planning processes) to /health 200 and one /plan answered; the
    private memory (kB) of each planning process and of a bare ``import pathgraph`` process beside it."""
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
        kids = children(proc.pid)
        sizes = sorted((private_kb(k) for k in kids), reverse=True)[:2]  # the planning processes (not the tracker)
        return seconds, sizes, private_kb(bare.pid)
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


def row(name: str, value: float, unit: str, goal: str = "", base: float | None = None) -> None:
    ratio = f"{value / base:.1f}x the baseline" if base else ""
    print(f"| {name} | {value:.3f} {unit} | {ratio} | {goal} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", default=os.path.join(HERE, ".cache", "workcell-robot-only-panda-5000.db"))
    ap.add_argument("--repeat", type=int, default=3, help="runs of each row; the best is reported")
    args = ap.parse_args()
    path = library(args.library)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])}
    py = sys.executable
    t_pass = best([py, "-c", "pass"], args.repeat, env)
    t_np = best([py, "-c", "import numpy, pinocchio"], args.repeat, env)
    t_import = best([py, "-c", "import pathgraph"], args.repeat, env)
    opened = probe(path, args.repeat, env, query=False)
    planned = probe(path, args.repeat, env, query=True)
    cli = [py, "-m", "pathgraph", "plan", "--library", path, "--start", ",".join(map(str, START))]
    t_cli = best(cli + ["--goal", ",".join(map(str, GOAL))], args.repeat, env)
    print(f"\nlibrary {path}: {opened['primitives']:,} primitives, {os.path.getsize(path) / 1e6:.1f} MB\n")
    print("| measure (fresh process, best of %d) | time | against | goal |" % args.repeat)
    print("|---|---|---|---|")
    row("`python -c pass`", t_pass, "s")
    row("`import numpy, pinocchio`", t_np, "s")
    row("`import pathgraph`", t_import, "s", "", t_np)
    row("`import pathgraph` + `Library.open`", opened["import"] + opened["open"], "s", "<= 0.8 s", t_np)
    row("`Library.open` alone", opened["open"], "s", "<= 0.3 s")
    print(f"| RssAnon added by open + one library plan | {planned['anon_added'] / 2**20:.0f} MB | | <= 100 MB |")
    first = f"first library query in a fresh process (`planned in`, {planned['method']})"
    row(first, planned["planned_in"], "s", "<= 0.1 s")
    row("`pathgraph plan`, a free-space query (wall)", t_cli, "s", "<= 1.5 s", t_np)
    runs = [serve_row(path, env) for _ in range(args.repeat)]
    t_serve = min(r[0] for r in runs)
    sizes, bare = runs[-1][1], runs[-1][2]
    row("`pathgraph serve`, 2 planning processes: until /health is 200 and a /plan is answered", t_serve, "s", "<= 3 s")
    extra = ", ".join(f"{(k - bare) / 1024:.0f} MB" for k in sizes)
    print(f"| each planning process of `serve`: private memory beyond a bare-import process | {extra} | | <= 50 MB |")
    print(
        f"\nopen + plan probe: open {planned['open']:.3f} s, plan call {planned['plan_wall']:.3f} s "
        f"(ok={planned['ok']}); RssAnon added by open alone {opened['anon_added'] / 2**20:.0f} MB"
    )


if __name__ == "__main__":
    main()
