"""The HTTP service under load: ``pathgraph serve`` in its own process, N concurrent clients for T seconds.

Each client loops POST /plan between random collision-free Panda configurations (and, every fifth request,
a malformed body that must get a 4xx); a 503 (the pool and its queue full) is counted apart, and the client
waits its Retry-After before the next request. Reported: requests, throughput, latency p50/p99 of the plans, and
every status code; an error is a 5xx, a dropped connection or a malformed answer.

Then ``schemathesis`` (``st run``) fuzzes every operation of the service's OpenAPI spec against the same
server with the ``not_a_server_error`` check (no 5xx for anything the schema allows or nearly allows).

    python benchmarks/load.py                       # 50 clients, 60 s, then schemathesis
    python benchmarks/load.py --clients 8 --seconds 10 --examples 50
    python benchmarks/load.py --rates 5,20,50,100 --seconds 60   # open loop, no schemathesis

Open loop (``--rates``): for each rate, requests are sent at fixed arrival times (rate per second, one in
five malformed) whatever the server answers, for ``--seconds``; reported per rate: statuses, the p50/p99 of
answered plans, the p99 of 503 refusals, goodput (ok plans/s), and the server's resident memory (VmRSS
after the rate, VmHWM peak; the server and its planning processes summed), with the server's ``--threads``
(planning processes).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time
from collections import Counter

import httpx
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import pathgraph as pg  # noqa: E402
from library_builders.build import BuildOptions, build_library  # noqa: E402
from pathgraph.geometry.collision import make_checker  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (the server and its planning processes)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, ()))
    return out


def _memory(pid: int) -> tuple[float, float]:
    """(VmRSS, VmHWM) in MB of process ``pid`` and its descendants, summed (the sum of the peaks bounds the
    peak of the sum)."""
    rss = hwm = 0.0
    for p in _tree(pid):
        try:
            with open(f"/proc/{p}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        rss += int(line.split()[1]) / 1024
                    elif line.startswith("VmHWM:"):
                        hwm += int(line.split()[1]) / 1024
        except OSError:
            continue
    return rss, hwm


def open_loop(base: str, server, pool: list, rates: list[float], args) -> None:
    """Fixed arrival rates, one after the other, against the running server (module docstring)."""
    from concurrent.futures import ThreadPoolExecutor

    rows = []
    rss0, _ = _memory(server.pid)
    with (
        ThreadPoolExecutor(max_workers=256) as senders,
        httpx.Client(base_url=base, timeout=120, limits=httpx.Limits(max_connections=256)) as c,
    ):
        for rate in rates:
            rng = np.random.default_rng(int(rate))
            n = int(rate * args.seconds)
            results = []
            lock = threading.Lock()

            def send(k: int, bad: bool, body: dict) -> None:
                t0 = time.perf_counter()
                try:
                    resp = c.post("/plan", json=body)
                    dt = time.perf_counter() - t0
                    code = resp.status_code
                    ok = code == 200 and bool(resp.json().get("certificate", {}).get("passed"))
                except (httpx.HTTPError, ValueError) as exc:
                    code, dt, ok = type(exc).__name__, time.perf_counter() - t0, False
                with lock:
                    results.append((code, dt, bad, ok))

            start = time.perf_counter()
            futures = []
            for k in range(n):
                target = start + k / rate
                delay = target - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                bad = k % 5 == 4
                body = (
                    {"start": "left", "goal": [1, 2]}
                    if bad
                    else {"start": pool[rng.integers(len(pool))], "goal": pool[rng.integers(len(pool))]}
                )
                futures.append(senders.submit(send, k, bad, body))
            for f in futures:
                f.result()
            wall = time.perf_counter() - start
            codes = Counter(r[0] for r in results)
            answered = np.array([r[1] for r in results if r[0] == 200]) * 1e3
            refused = np.array([r[1] for r in results if r[0] == 503]) * 1e3
            errors = sum(1 for r in results if not isinstance(r[0], int) or (r[0] >= 500 and r[0] != 503))
            unrefused_bad = sum(1 for r in results if r[2] and not (isinstance(r[0], int) and 400 <= r[0] < 500))
            rss, hwm = _memory(server.pid)
            rows.append(
                {
                    "rate": rate,
                    "sent": n,
                    "codes": dict(sorted(codes.items(), key=str)),
                    "p50": np.percentile(answered, 50) if answered.size else float("nan"),
                    "p99": np.percentile(answered, 99) if answered.size else float("nan"),
                    "p99_503": np.percentile(refused, 99) if refused.size else float("nan"),
                    "share_503": refused.size / max(n, 1),
                    "goodput": sum(r[3] for r in results) / wall,
                    "errors": errors + unrefused_bad,
                    "rss": rss,
                    "hwm": hwm,
                }
            )
            print(f"rate {rate:g}/s done: {dict(codes)}", flush=True)
    alive = httpx.get(base + "/health", timeout=10).status_code == 200
    print(
        f"\nopen loop, {args.seconds:g} s per rate, server with {args.threads} planning processes (queue 8), "
        f"one in five bodies malformed, 2 cores shared with the senders; server + planners RSS after start-up "
        f"{rss0:.0f} MB:"
    )
    print(
        "| rate /s | sent | statuses | plan p50 | plan p99 | 503 share | 503 p99 | goodput ok/s | errors (5xx, drops) "
        "| server RSS / peak |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['rate']:g} | {r['sent']} | {r['codes']} | {r['p50']:.0f} ms | {r['p99']:.0f} ms | "
            f"{100 * r['share_503']:.0f} % | {r['p99_503']:.1f} ms | {r['goodput']:.1f} | {r['errors']} | "
            f"{r['rss']:.0f} / {r['hwm']:.0f} MB |"
        )
    low = rows[0]["p99"]
    for label, limit in (("without a refusal", 0.0), ("with under 1 % refused", 0.01)):
        sustained = [r for r in rows if r["share_503"] <= limit]
        if sustained:
            top = sustained[-1]
            print(
                f"p99 at the highest rate served {label} ({top['rate']:g}/s) / p99 at {rows[0]['rate']:g}/s: "
                f"{top['p99'] / low:.2f} (goal <= 2)"
            )
    print(
        f"server + planners memory after start-up {rss0:.0f} MB, after each rate: "
        + ", ".join(f"{r['rss']:.0f}" for r in rows)
        + " MB"
    )
    print(f"server alive afterwards: {alive}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--library", default=os.path.join(HERE, ".cache", "panda-franka-2000.db"))
    ap.add_argument("--examples", type=int, default=200, help="schemathesis cases per operation")
    ap.add_argument("--rates", default=None, help="open loop: arrival rates per second, e.g. 5,20,50,100")
    ap.add_argument("--threads", type=int, default=2, help="the server's planning threads")
    args = ap.parse_args()
    os.makedirs(os.path.dirname(args.library), exist_ok=True)
    robot = pg.Robot.from_example("panda")  # Franka's limits (a library of its own)
    build_library(robot, args.library, BuildOptions(primitives=2000, seed=3), robot_name="panda")
    checker = make_checker(robot)
    rng = np.random.default_rng(0)
    pool = []
    while len(pool) < 400:
        q = rng.uniform(robot.position_lower, robot.position_upper)
        if checker.is_valid(q):
            pool.append(q.tolist())
    port = free_port()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pathgraph",
            "serve",
            "--library",
            args.library,
            "--port",
            str(port),
            "--threads",
            str(args.threads),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while True:
        try:
            if httpx.get(base + "/health", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if time.time() > deadline or server.poll() is not None:
            raise SystemExit("the server did not start")
        time.sleep(0.1)
    if args.rates:
        open_loop(base, server, pool, [float(r) for r in args.rates.split(",")], args)
        server.terminate()
        server.wait(10)
        return
    statuses: Counter = Counter()
    errors: Counter = Counter()
    latencies: list[float] = []
    lock = threading.Lock()
    stop = time.time() + args.seconds

    def client(k: int) -> None:
        r = np.random.default_rng(k)
        with httpx.Client(base_url=base, timeout=120) as c:
            n = 0
            while time.time() < stop:
                n += 1
                bad = n % 5 == 0
                body = (
                    {"start": "left", "goal": [1, 2]}
                    if bad
                    else {"start": pool[r.integers(len(pool))], "goal": pool[r.integers(len(pool))]}
                )
                t0 = time.perf_counter()
                try:
                    resp = c.post("/plan", json=body)
                    dt = time.perf_counter() - t0
                    data = resp.json()
                except (httpx.HTTPError, ValueError) as exc:
                    with lock:
                        errors[type(exc).__name__] += 1
                    continue
                with lock:
                    statuses[resp.status_code] += 1
                    if resp.status_code == 503 and "retry-after" in resp.headers:
                        pass  # refused under overload: wait as told, below
                    elif resp.status_code >= 500:
                        errors[f"HTTP {resp.status_code}"] += 1
                    elif bad and not 400 <= resp.status_code < 500:
                        errors["malformed body not refused"] += 1
                    elif not bad and resp.status_code == 200:
                        latencies.append(dt)
                        if not data.get("certificate", {}).get("passed"):
                            errors["ok plan without a passed certificate"] += 1
                if resp.status_code == 503:
                    time.sleep(float(resp.headers.get("retry-after", 1)))

    t0 = time.time()
    threads = [threading.Thread(target=client, args=(k,)) for k in range(args.clients)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.time() - t0
    alive = httpx.get(base + "/health", timeout=10).status_code == 200
    fuzz = subprocess.run(
        [
            "st",
            "run",
            f"{base}/openapi.json",
            "--checks",
            "not_a_server_error",
            "--max-examples",
            str(args.examples),
            "--no-color",
        ],
        capture_output=True,
        text=True,
    )
    alive_after = httpx.get(base + "/health", timeout=10).status_code == 200
    server.terminate()
    server.wait(10)
    total = sum(statuses.values())
    lat = np.array(latencies) * 1e3
    print(f"{args.clients} clients for {wall:.0f} s on loopback (2 cores shared with the clients):")
    print("| requests | throughput | plan p50 | plan p99 | statuses | errors | server alive |")
    print("|---|---|---|---|---|---|---|")
    print(
        f"| {total} | {total / wall:.1f}/s | {np.percentile(lat, 50):.0f} ms | {np.percentile(lat, 99):.0f} ms | "
        f"{dict(sorted(statuses.items()))} | {dict(errors) or 0} | {alive} |"
    )
    print(
        f"\nschemathesis (not_a_server_error, {args.examples} cases per operation): exit {fuzz.returncode}; "
        f"server alive afterwards: {alive_after}"
    )
    print("\n".join(line for line in fuzz.stdout.splitlines()[-25:] if line.strip()))


if __name__ == "__main__":
    main()
