"""``MAX_OBSTACLES`` = 10,000 (pathgraph/bounds.py): checker build time against the number of obstacles for
each backend (coal, the default and the verifier's; the sphere model's "spheres"; python-fcl), and a plan's
time in a scene at the bound against the same plan with no obstacles (same run).

    python benchmarks/scene_size.py                       # 100 ... 10,000 obstacles, every backend
    python benchmarks/scene_size.py --counts 100,1000

Obstacles are small spheres far from the arm (each of its own size: no shape is shared), so every plan is
the same motion; what grows is the checker. The bound was 1,000 while coal's build held every obstacle in
pinocchio's GeometryModel (addGeometryObject superlinear: 1,000 objects 0.3 s, 2,000 3.7 s, 4,000 52 s);
coal now keeps a scene of more than ``PINOCCHIO_OBSTACLES`` (32) in a coal broad-phase manager of their own
(its "manager" layout; the coal column names the layout each scene got). The goal of the issue
"milliseconds, for real": a 10,000-obstacle checker in at most 0.5 s, printed met / not met for each backend.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import pathgraph as pg  # noqa: E402
from pathgraph import bounds  # noqa: E402
from pathgraph.geometry.collision import make_checker  # noqa: E402


def balls(n: int, z: float = 5.0) -> pg.Scene:
    return pg.Scene.from_dict(
        {
            "obstacles": [
                {"name": f"b{i}", "type": "sphere", "size": [0.01 + 1e-7 * i], "position": [z + i * 1e-3, z, z]}
                for i in range(n)
            ]
        }
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="30,100,300,1000,2000,3000,10000")
    args = ap.parse_args()
    robot = pg.Robot.from_example("panda")
    counts = [int(c) for c in args.counts.split(",")]
    bound = bounds.MAX_OBSTACLES
    bounds.MAX_OBSTACLES = max(counts + [bound])  # this script measures past the bound on purpose
    backends = ("coal", "spheres", "fcl")
    robot.spheres  # the sphere model is the robot's (built once); a checker adds the scene
    for backend in backends:  # warm
        make_checker(robot, balls(10), backend=backend).is_valid(np.zeros(robot.dof))
    print("| obstacles | " + " | ".join(f"{b} build" for b in backends) + " |")
    print("|---|" + "---|" * len(backends))
    rows, layouts = {}, {}
    for n in counts:
        scene = balls(n)
        for backend in backends:
            t = time.perf_counter()
            checker = make_checker(robot, scene, backend=backend)
            rows[n, backend] = time.perf_counter() - t
            if backend == "coal":
                layouts[n] = checker.layout
    for n in counts:
        cells = [f"{rows[n, b] * 1e3:,.0f} ms" + (f" ({layouts[n]})" if b == "coal" else "") for b in backends]
        print(f"| {n:,} | " + " | ".join(cells) + " |")
    big = max(counts)
    for b in backends:
        verdict = "not shown" if big < 10_000 else "met" if rows[big, b] <= 0.5 else "not met"
        print(f"{b} checker of {big:,} obstacles: {rows[big, b]:.3f} s (goal <= 0.5 s at 10,000: {verdict})")
    bounds.MAX_OBSTACLES = bound
    q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    q1 = np.array([0.45, 1.0, 0.19, -0.86, -0.38, 2.0, -0.19])
    from library_builders.build import BuildOptions, build_library

    out = os.path.join(HERE, ".cache", "scene-size-panda-200.db")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    build_library(robot, out, BuildOptions(primitives=200, seed=5, n_grid=50), robot_name="panda")
    lib = pg.Library.open(out)
    lib.plan(q0, q1)  # warm
    t = time.perf_counter()
    empty = lib.plan(q0, q1)
    t_empty = time.perf_counter() - t
    t = time.perf_counter()
    full = lib.plan(q0, q1, balls(bound, z=4.0))
    t_full = time.perf_counter() - t
    print(
        f"\nplan with no obstacles: {t_empty * 1e3:.0f} ms ({empty.method}, ok={empty.ok}); with MAX_OBSTACLES = "
        f"{bound:,}: {t_full * 1e3:.0f} ms ({full.method}, ok={full.ok}); ratio {t_full / t_empty:.1f}"
    )


if __name__ == "__main__":
    main()
