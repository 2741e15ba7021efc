"""Library build time against size, switch detection against all pairs, and 1 vs 2 workers (Panda).

    python benchmarks/build_scaling.py [--sizes 500 1000 2000 5000 10000] [--workers-size 2000]
    python benchmarks/build_scaling.py --sizes --workers-size 0 --dask-size 100000   # the Dask build alone

For each size: a full `build_library` (roadmap, collision of every edge's curve, reach-avoid data,
switches) into a fresh file with one worker, its stage times, and the switch detection alone (k-d tree
over primitive endpoints) against the all-pairs comparison it replaces, in the same run. Then the same
build in this process (its kernels use every core), in 1 worker process and in 2 worker processes (every
stage, the swept-volume index too, maps its chunks over the workers). Goals: 10,000 primitives in <= 120 s
on 2 cores (<= 60 s with the index complete: the issue "open in a blink");
switch detection close to P log P; 2 workers >= 1.7x one. ``--dask-size N``: a build of N primitives on a
Dask LocalCluster of this machine (one single-threaded worker process per core), its stage times and its peak
memory — the proportional set size (PSS, /proc/PID/smaps_rollup: shared pages counted once) summed over this
process and every process under it, sampled every 0.5 s; goal 100,000 in <= 15 min, <= 8 GB.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import pathgraph as pg  # noqa: E402
from library_builders.build import BuildOptions, build_library  # noqa: E402
from pathgraph.library.switching import find_endpoint_switches  # noqa: E402
from pathgraph.library.data import LibraryData  # noqa: E402
from machine import descendants, smaps_kb  # noqa: E402


def endpoints(lib: LibraryData):
    P = lib.primitives
    return (
        np.array([p(0.0) for p in P]),
        np.array([p(1.0) for p in P]),
        np.array([p(0.0, 1) for p in P]),
        np.array([p(1.0, 1) for p in P]),
    )


def all_pairs(starts, ends, tol=1e-9) -> int:
    """The comparison the k-d tree replaces: every end against every start (vectorised by rows)."""
    n = 0
    for a in range(len(ends)):
        n += int(np.count_nonzero(np.linalg.norm(starts - ends[a], axis=1) <= tol)) - int(
            np.linalg.norm(starts[a] - ends[a]) <= tol
        )
    return n


def timed_build(robot, size: int, workers: int, folder: str, tag: str = "", in_process: bool = True):
    out = os.path.join(folder, f"lib_{size}_{workers}{tag}.db")
    t = time.perf_counter()
    summary = build_library(robot, out, BuildOptions(primitives=size, seed=1), workers=workers, in_process=in_process)
    return time.perf_counter() - t, summary, out


def tree_pss() -> int:
    """PSS (bytes) of this process and every process below it."""
    return 1024 * sum(smaps_kb(pid, "Pss:") for pid in descendants(os.getpid()))


def dask_build(robot, size: int, folder: str) -> None:
    """``size`` primitives on a Dask LocalCluster (a worker process per core, one thread each)."""
    import threading

    from distributed import LocalCluster

    cores = os.cpu_count() or 1
    samples, done = [], threading.Event()  # (seconds since the build began, PSS)

    def sample() -> None:
        while not done.wait(0.5):
            samples.append((time.perf_counter() - t, tree_pss()))

    with LocalCluster(n_workers=cores, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        out = os.path.join(folder, f"dask-{size}.db")
        t = time.perf_counter()
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        summary = build_library(robot, out, BuildOptions(primitives=size, seed=1), scheduler=cluster.scheduler_address)
        seconds = time.perf_counter() - t
        done.set()
        sampler.join()
    ends = np.cumsum(list(summary.timings.values()))  # the stages run in this order, one after another
    peaks = {k: 0 for k in summary.timings}
    for at, pss in samples:
        k = min(int(np.searchsorted(ends, at)), len(ends) - 1)
        peaks[list(summary.timings)[k]] = max(peaks[list(summary.timings)[k]], pss)
    stages = ", ".join(
        f"{k} {v:.0f} s ({100 * v / seconds:.0f} %, peak {peaks[k] / 1e9:.1f} GB)" for k, v in summary.timings.items()
    )
    minutes, gb = seconds / 60, max((p for _, p in samples), default=0) / 1e9
    print(
        f"Dask LocalCluster, {cores} workers: {summary.primitives:,} primitives in {minutes:.1f} min "
        f"({stages}); peak memory (PSS, all processes) {gb:.2f} GB; {os.path.getsize(out) / 1e6:.0f} MB file"
    )
    ok = minutes <= 15 and gb <= 8
    verdict = "NOT met" if not ok else "met" if size >= 100_000 else "not shown"
    print(f"goal: 100,000 in <= 15 min, <= 8 GB: {verdict}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[500, 1000, 2000, 5000, 10000])
    ap.add_argument("--workers-size", type=int, default=10000, help="size of the 1-vs-2-worker comparison (0: none)")
    ap.add_argument("--dask-size", type=int, default=0, help="a build of this size on a Dask LocalCluster (0: none)")
    args = ap.parse_args()
    robot = pg.Robot.from_example("panda")
    with tempfile.TemporaryDirectory() as folder:
        timed_build(robot, 50, 1, folder)  # compile numba kernels, warm caches
        print(
            f"{'P':>6} {'build s':>8} {'roadmap':>8} {'collision':>9} {'reach-avoid':>11} {'switches':>8} "
            f"{'sweep':>6} {'sidecar':>7} "
            f"{'kd-tree ms':>10} {'all-pairs ms':>12} {'ratio':>6} {'kd/(P log P) us':>15} {'at speed':>8} "
            f"{'stop-only':>9}"
        )
        for size in args.sizes:
            seconds, summary, out = timed_build(robot, size, 1, folder)
            lib = LibraryData.open(out)
            q0, q1, dq0, dq1 = endpoints(lib)
            t = time.perf_counter()
            found = find_endpoint_switches(q0, q1, dq0, dq1)
            kd = time.perf_counter() - t
            t = time.perf_counter()
            brute = all_pairs(q0, q1)
            ap_t = time.perf_counter() - t
            assert brute == len(found), (brute, len(found))
            tm = summary.timings
            p = summary.primitives
            print(
                f"{p:>6} {seconds:>8.1f} {tm['roadmap']:>8.1f} {tm['collision']:>9.1f} {tm['reach_avoid']:>11.1f} "
                f"{tm['switches']:>8.2f} {tm.get('sweep', 0.0):>6.1f} {tm.get('sidecar', 0.0):>7.1f} "
                f"{1e3 * kd:>10.1f} {1e3 * ap_t:>12.1f} {ap_t / kd:>5.1f}x "
                f"{1e6 * kd / (p * math.log(p)):>15.3f} {summary.switches['at_speed']:>8} "
                f"{summary.switches['stop_only']:>9}",
                flush=True,
            )
            if size == max(args.sizes):
                status = "met" if seconds <= 120 else "NOT met"
                print(f"goal: {p} primitives in <= 120 s: {seconds:.1f} s, {status}")
        if args.dask_size:
            dask_build(robot, args.dask_size, folder)
        if not args.workers_size:
            return
        here, s0, _ = timed_build(robot, args.workers_size, 1, folder, "-here")
        one, s1, _ = timed_build(robot, args.workers_size, 1, folder, "-one", in_process=False)
        two, s2, _ = timed_build(robot, args.workers_size, 2, folder, "-two")
        assert s0.digest == s1.digest == s2.digest
        print(
            f"workers ({args.workers_size} primitives, same digest for all three): this process (kernels on "
            f"every core) {here:.1f} s; 1 worker process {one:.1f} s; 2 worker processes {two:.1f} s"
        )
        print(
            f"speedup 2 workers / 1 worker {one / two:.2f}x (goal >= 1.7x: "
            f"{'met' if one / two >= 1.7 else 'NOT met'}); 2 workers / this process {here / two:.2f}x"
        )
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in s2.timings.items())
        best = min(here, two)
        print(
            f"{args.workers_size} primitives, index complete, 2 cores: best {best:.1f} s (2 workers: {stages}); "
            f"goal <= 60 s at 10,000 (the issue 'open in a blink'): "
            + ("not shown" if args.workers_size < 10_000 else "met" if best <= 60 else "NOT met")
        )


if __name__ == "__main__":
    main()
