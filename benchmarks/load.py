"""The HTTP service under load: ``pathgraph serve`` in its own process, N concurrent clients for T seconds.

Each client loops POST /plan between random collision-free Panda configurations (and, every fifth request,
a malformed body that must get a 4xx). Reported: requests, throughput, latency p50/p99 of the plans, and
every status code; an error is a 5xx, a dropped connection or a malformed answer.

Then ``schemathesis`` (``st run``) fuzzes every operation of the service's OpenAPI spec against the same
server with the ``not_a_server_error`` check (no 5xx for anything the schema allows or nearly allows).

    python benchmarks/load.py                       # 50 clients, 60 s, then schemathesis
    python benchmarks/load.py --clients 8 --seconds 10 --examples 50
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
from pathgraph.collision import make_checker  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--library", default=os.path.join(HERE, ".cache", "panda-2000.db"))
    ap.add_argument("--examples", type=int, default=200, help="schemathesis cases per operation")
    args = ap.parse_args()
    os.makedirs(os.path.dirname(args.library), exist_ok=True)
    robot = pg.Robot.from_example("panda")
    build_library(robot, args.library, BuildOptions(primitives=2000, seed=3), robot_name="panda")
    checker = make_checker(robot)
    rng = np.random.default_rng(0)
    pool = []
    while len(pool) < 400:
        q = rng.uniform(robot.position_lower, robot.position_upper)
        if checker.is_valid(q):
            pool.append(q.tolist())
    port = free_port()
    server = subprocess.Popen([sys.executable, "-m", "pathgraph", "serve", "--library", args.library,
                               "--port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while True:
        try:
            if httpx.get(base + "/health", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if time.time() > deadline or server.poll() is not None:
            raise SystemExit(f"the server did not start: {server.stderr.read().decode()[-500:]}")
        time.sleep(0.1)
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
                body = ({"start": "left", "goal": [1, 2]} if bad else
                        {"start": pool[r.integers(len(pool))], "goal": pool[r.integers(len(pool))]})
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
                    if resp.status_code >= 500:
                        errors[f"HTTP {resp.status_code}"] += 1
                    elif bad and not 400 <= resp.status_code < 500:
                        errors["malformed body not refused"] += 1
                    elif not bad and resp.status_code == 200:
                        latencies.append(dt)
                        if not data.get("certificate", {}).get("passed"):
                            errors["ok plan without a passed certificate"] += 1

    t0 = time.time()
    threads = [threading.Thread(target=client, args=(k,)) for k in range(args.clients)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.time() - t0
    alive = httpx.get(base + "/health", timeout=10).status_code == 200
    fuzz = subprocess.run(["st", "run", f"{base}/openapi.json", "--checks", "not_a_server_error",
                           "--max-examples", str(args.examples), "--no-color"], capture_output=True, text=True)
    alive_after = httpx.get(base + "/health", timeout=10).status_code == 200
    server.terminate()
    server.wait(10)
    total = sum(statuses.values())
    lat = np.array(latencies) * 1e3
    print(f"{args.clients} clients for {wall:.0f} s on loopback (2 cores shared with the clients):")
    print("| requests | throughput | plan p50 | plan p99 | statuses | errors | server alive |")
    print("|---|---|---|---|---|---|---|")
    print(f"| {total} | {total / wall:.1f}/s | {np.percentile(lat, 50):.0f} ms | {np.percentile(lat, 99):.0f} ms | "
          f"{dict(sorted(statuses.items()))} | {dict(errors) or 0} | {alive} |")
    print(f"\nschemathesis (not_a_server_error, {args.examples} cases per operation): exit {fuzz.returncode}; "
          f"server alive afterwards: {alive_after}")
    print("\n".join(line for line in fuzz.stdout.splitlines()[-25:] if line.strip()))


if __name__ == "__main__":
    main()
