"""Collision checking: pathgraph's coal checker against its python-fcl checker, same configurations and scenes.

What is measured: the wall-clock time per configuration of ``checker.is_valid(q)`` (joint-limit test +
collision test, Python call included) over the same uniform random Panda configurations (fixed seed),
in MotionBenchMaker scenes of each family and with no obstacles (self-collision only):

    coal        CoalChecker, broad-phase manager (DynamicAABBTree), one configuration per call (default)
    coal-pairs  CoalChecker(broadphase=False): pin.computeCollisions over the pair list
    fcl         FclChecker: python-fcl broad-phase robot-vs-scene + Python loop over the self pairs
    coal-pool   CoalChecker.valid_many(Q) on the whole batch: computeCollisionsInParallel on a
                broad-phase manager pool (all CPUs, at most 8), measured last (its OpenMP workers spin
                after each batch and would slow the serial measurements)
    spheres     SphereChecker.valid_many(Q) (backend "spheres": the conservative sphere model, compiled,
                coal on the uncertain configurations' flagged pairs), one thread; spheres-pool: all threads.
                Its verdict split (free / collision / uncertain: the share that went to coal) is printed.

Each time is the median over ``--repeats`` passes over all configurations (garbage collector paused).
The ratio columns are fcl / coal (per-configuration, serial, same run) and coal / spheres (coal serial
against the one-thread spheres batch; the pooled pair below the table). The verdicts of coal and fcl are
compared on every configuration and the number of disagreements printed (expected: 0).

Run (about 45 s on 2 cores; ``--quick`` about 15 s)::

    python benchmarks/collision_checkers.py [--quick] [--robot panda|mbm|ur5] [--n N] [--repeats R] [--seed SEED]
        [--json FILE]

``--robot mbm``: the MotionBenchMaker Panda (the dataset's URDF, link6.obj as its file says) instead of
example-robot-data's; ``--robot ur5``: example-robot-data's UR5 in the same (Panda) scenes.

Run it on an idle machine: a warning is printed when other processes took CPU during the run.
"""

from __future__ import annotations

import os

# see benchmarks/reach_avoid_vs_toppra.py: bind libgomp's threads before pinocchio loads it
os.environ.setdefault("OMP_PROC_BIND", "true")

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path as FsPath  # noqa: E402
from typing import Sequence  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the checkout, installed or not
from machine import busy_cpu_seconds, contention_warning  # noqa: E402  (benchmarks/machine.py)
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import pathgraph as pg  # noqa: E402
from pathgraph.geometry.collision import CoalChecker, FclChecker, make_checker  # noqa: E402
from pathgraph.geometry.scene import Scene  # noqa: E402

MBM = (
    next(
        (d for d in (FsPath(__file__).resolve().parents[2] / "shared", FsPath("/work/shared")) if d.is_dir()),
        FsPath("../shared"),
    )
    / "data"
    / "motionbenchmaker"
    / "panda"
)  # shared/ beside the checkout
SCENES = [("table_pick_panda", 1), ("box_panda", 1), ("bookshelf_small_panda", 1)]
SERIAL = ("coal", "coal-pairs", "fcl")
ROBOT_NAMES = {"mbm": "MotionBenchMaker Panda", "panda": "Panda", "ur5": "UR5"}


def time_serial(checker, Q: np.ndarray, repeats: int) -> tuple[float, np.ndarray]:
    """Median seconds per configuration of ``checker.is_valid`` over ``repeats`` passes, and the verdicts."""
    is_valid = checker.is_valid
    rows = [np.ascontiguousarray(q) for q in Q]
    times = []
    verdicts = None
    for _ in range(repeats):
        gc.disable()
        t0 = time.perf_counter()
        out = [is_valid(q) for q in rows]
        times.append((time.perf_counter() - t0) / len(rows))
        gc.enable()
        verdicts = np.array(out)
    return statistics.median(times), verdicts


def time_batch(checker, Q: np.ndarray, repeats: int) -> tuple[float, np.ndarray]:
    times = []
    verdicts = None
    for _ in range(repeats):
        gc.disable()
        t0 = time.perf_counter()
        verdicts = checker.valid_many(Q)
        times.append((time.perf_counter() - t0) / len(Q))
        gc.enable()
    return statistics.median(times), verdicts


def sphere_model_check(robot, configurations: int = 20, samples: int = 3000, seed: int = 0) -> dict:
    """The sphere model against the meshes it must hold: every vertex and ``samples`` area-weighted surface
    points of every mesh (corners and interior points of every box), placed by pinocchio at ``configurations``
    random configurations, tested against the balls placed by ``SphereModel.at(q)``; counts outside."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    model, gm, sm = robot.model, robot.collision_model, robot.spheres
    local = []
    for go in gm.geometryObjects:
        g = go.geometry
        if hasattr(g, "num_tris"):
            V = np.asarray(g.vertices(), dtype=float).reshape(-1, 3)
            T = np.array([[g.tri_indices(k)[c] for c in range(3)] for k in range(g.num_tris)], dtype=np.int64)
            C = V[T]
            area = 0.5 * np.linalg.norm(np.cross(C[:, 1] - C[:, 0], C[:, 2] - C[:, 0]), axis=1)
            pick = rng.choice(len(C), size=samples, p=area / area.sum())
            u, v = rng.random(samples), rng.random(samples)
            u, v = np.where(u + v > 1, 1 - u, u), np.where(u + v > 1, 1 - v, v)
            P = np.concatenate(
                [V, C[pick, 0] + u[:, None] * (C[pick, 1] - C[pick, 0]) + v[:, None] * (C[pick, 2] - C[pick, 0])]
            )
        else:
            h = np.asarray(getattr(g, "halfSide", np.zeros(3)), dtype=float)
            P = np.concatenate(
                [
                    np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * h,
                    rng.uniform(-h, h, (samples, 3)),
                ]
            )
        local.append(P)
    data, gdata = model.createData(), gm.createData()
    outside = points = 0
    t0 = time.perf_counter()
    for _ in range(configurations):
        q = rng.uniform(robot.position_lower, robot.position_upper)
        pin.updateGeometryPlacements(model, data, gm, gdata, q)
        X = sm.at(q)
        tree, rmax = cKDTree(X), float(sm.radii.max())
        for g, P in enumerate(local):
            M = gdata.oMg[g]
            W = P @ M.rotation.T + M.translation
            pairs = cKDTree(W).sparse_distance_matrix(tree, rmax, output_type="ndarray")  # (point, ball, d)
            held = pairs["v"] <= sm.radii[pairs["j"]] * (1 + 1e-12)
            covered = np.zeros(len(W), dtype=bool)
            covered[pairs["i"][held]] = True
            outside += int(np.sum(~covered))
            points += len(W)
    return {
        "balls": sm.count,
        "points": points,
        "outside": outside,
        "configurations": configurations,
        "seconds": time.perf_counter() - t0,
    }


def sphere_model_size(robot, samples: int = 200_000, seed: int = 0) -> dict:
    """What the sphere model adds: its build time (``SphereModel.of``), the meshes' surface area and the volume
    they enclose (signed tetrahedra; boxes exactly), the balls' union volume per link (Monte Carlo with
    ``samples`` points in each link's box of balls) and the median and largest radius."""
    from scipy.spatial import cKDTree

    from pathgraph.geometry.meshes import geometry_triangles

    t0 = time.perf_counter()
    sm = pg.SphereModel.of(robot)
    build = time.perf_counter() - t0
    area = enclosed = 0.0
    for go in robot.collision_model.geometryObjects:
        C = geometry_triangles(go.geometry)
        if C is None:  # a box
            h = 2 * np.asarray(go.geometry.halfSide, dtype=float)
            area += 2 * (h[0] * h[1] + h[1] * h[2] + h[0] * h[2])
            enclosed += float(np.prod(h))
            continue
        area += 0.5 * float(np.linalg.norm(np.cross(C[:, 1] - C[:, 0], C[:, 2] - C[:, 0]), axis=1).sum())
        enclosed += abs(float(np.einsum("ij,ij->i", C[:, 0], np.cross(C[:, 1], C[:, 2])).sum()) / 6)
    rng = np.random.default_rng(seed)
    union = 0.0
    for li in range(len(sm.links)):
        X, R = sm.centers[sm.link_of == li], sm.radii[sm.link_of == li]
        lo, hi = (X - R[:, None]).min(axis=0), (X + R[:, None]).max(axis=0)
        P = rng.uniform(lo, hi, size=(samples, 3))
        pairs = cKDTree(P).sparse_distance_matrix(cKDTree(X), float(R.max()), output_type="ndarray")
        inside = np.zeros(samples, dtype=bool)
        inside[pairs["i"][pairs["v"] <= R[pairs["j"]]]] = True
        union += inside.mean() * float(np.prod(hi - lo))
    return {
        "balls": sm.count,
        "build_s": build,
        "area_m2": area,
        "enclosed_l": enclosed * 1e3,
        "union_l": union * 1e3,
        "median_radius_mm": float(np.median(sm.radii)) * 1e3,
        "max_radius_mm": float(sm.radii.max()) * 1e3,
    }


def checker_build_times(robot, seed: int = 0) -> dict:
    """Seconds to build a checker of MAX_OBSTACLES small boxes scattered about the robot, coal and spheres
    (best of 3; the sphere model itself is built before, once per robot)."""
    from pathgraph.bounds import MAX_OBSTACLES
    from pathgraph.geometry.scene import Obstacle

    rng = np.random.default_rng(seed)
    where = rng.uniform([-2, -2, 0], [2, 2, 2], size=(MAX_OBSTACLES, 3))
    scene = Scene([Obstacle(f"box{k}", "box", (0.01, 0.01, 0.01), tuple(p)) for k, p in enumerate(where)])
    robot.spheres
    out = {"obstacles": MAX_OBSTACLES}
    for backend in ("coal", "spheres"):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            make_checker(robot, scene, backend=backend)
            times.append(time.perf_counter() - t0)
        out[f"{backend}_s"] = min(times)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1000 configurations, 2 repeats")
    parser.add_argument("--n", type=int, default=None, help="configurations (default 3000; quick 1000)")
    parser.add_argument("--repeats", type=int, default=None, help="timed passes (default 5; quick 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--robot",
        choices=("panda", "mbm", "ur5"),
        default="panda",
        help="example-robot-data's panda or ur5, or the dataset's Panda (mbm)",
    )
    parser.add_argument("--json", type=str, default=None, help="write the results to this file")
    args = parser.parse_args(argv)
    n = args.n or (1000 if args.quick else 3000)
    repeats = args.repeats or (2 if args.quick else 5)

    if args.robot == "mbm":
        from pathgraph.geometry.problem import mbm_robot

        robot = mbm_robot(MBM.parent)
    else:
        robot = pg.Robot.from_example(args.robot)
    rng = np.random.default_rng(args.seed)
    Q = rng.uniform(robot.position_lower, robot.position_upper, size=(n, robot.dof))
    scenes = [
        (f"{fam}/scene{k:04d}", Scene.from_file(MBM / fam / f"scene{k:04d}.yaml"))
        for fam, k in SCENES
        if (MBM / fam).is_dir()
    ]
    scenes.append(("no obstacles", Scene.empty()))

    cpu_start = busy_cpu_seconds()
    wall_start = time.perf_counter()
    rows = []
    checkers = {}
    for label, scene in scenes:
        c = {
            "coal": CoalChecker(robot, scene, threads=1),
            "coal-pairs": CoalChecker(robot, scene, broadphase=False, threads=1),
            "fcl": FclChecker(robot, scene),
        }
        checkers[label] = c
        for ch in c.values():  # warm-up
            for q in Q[:50]:
                ch.is_valid(q)
        res = {name: time_serial(ch, Q, repeats) for name, ch in c.items()}
        invalid = 1.0 - res["coal"][1].mean()
        disagree = int(np.sum(res["coal"][1] != res["fcl"][1]) + np.sum(res["coal"][1] != res["coal-pairs"][1]))
        rows.append(
            {
                "scene": label,
                "obstacles": len(scene),
                "pairs": len(c["coal"].pairs),
                "invalid_fraction": invalid,
                "disagreements": disagree,
                **{f"{name}_us": res[name][0] * 1e6 for name in SERIAL},
            }
        )
    for row, (label, scene) in zip(rows, scenes):  # pooled batches last
        pooled = CoalChecker(robot, scene)
        pooled.valid_many(Q[:200])
        t, verdicts = time_batch(pooled, Q, repeats)
        row["coal-pool_us"] = t * 1e6
        row["coal-pool_threads"] = pooled.threads
        row["disagreements"] += int(np.sum(verdicts != checkers[label]["coal"].valid_many(Q)))
        for name, threads in (("spheres", 1), ("spheres-pool", None)):
            sph = make_checker(robot, scene, backend="spheres", threads=threads)
            sph.valid_many(Q[:200])  # compiled kernels loaded
            sph.stats = dict.fromkeys(sph.stats, 0)
            t, verdicts = time_batch(sph, Q, repeats)
            row[f"{name}_us"] = t * 1e6
            row["disagreements"] += int(np.sum(verdicts != checkers[label]["coal"].valid_many(Q)))
            total = sum(sph.stats.values())
            row["spheres_verdicts"] = {k: v / total for k, v in sph.stats.items()}
            row["spheres_count"] = sph.model.count
    wall = time.perf_counter() - wall_start

    head = (
        f"{'scene':34} {'obst':>4} {'pairs':>5} {'invalid':>7}  {'coal':>8} {'coal-pairs':>10} {'fcl':>8}"
        f"  {'fcl/coal':>8}  {'coal-pool':>9}  {'spheres':>8} {'coal/sph':>8}  {'sph-pool':>8}"
        f"  {'free/coll/unsure':>16}  {'disagree':>8}"
    )
    print(
        f"{ROBOT_NAMES[args.robot]}, {n} uniform random configurations "
        f"(seed {args.seed}), median of {repeats} passes, "
        f"microseconds per configuration (is_valid)\n"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = r["fcl_us"] / r["coal_us"]
        r["ratio_fcl_over_coal"] = ratio
        print(
            f"{r['scene']:34} {r['obstacles']:>4} {r['pairs']:>5} {100 * r['invalid_fraction']:6.1f}%  "
            f"{r['coal_us']:8.1f} {r['coal-pairs_us']:10.1f} {r['fcl_us']:8.1f}  {ratio:7.1f}x  "
            f"{r['coal-pool_us']:9.1f}  {r['spheres_us']:8.1f} {r['coal_us'] / r['spheres_us']:7.1f}x  "
            f"{r['spheres-pool_us']:8.1f}  "
            + "{:>16}".format("/".join(f"{100 * v:.0f}" for v in r["spheres_verdicts"].values()))
            + f"  {r['disagreements']:>8}"
        )
    ratios = [r["ratio_fcl_over_coal"] for r in rows]
    print(
        f"\nfcl / coal: median {statistics.median(ratios):.1f}x (range {min(ratios):.1f}x - {max(ratios):.1f}x); "
        f"coal-pool on {rows[0]['coal-pool_threads']} threads"
    )
    sr = [r["coal_us"] / r["spheres_us"] for r in rows]
    pr = [r["coal-pool_us"] / r["spheres-pool_us"] for r in rows]
    print(
        f"coal / spheres, one thread: median {statistics.median(sr):.1f}x (range {min(sr):.1f}x - {max(sr):.1f}x); "
        f"pooled: median {statistics.median(pr):.1f}x; spheres: {rows[0]['spheres_count']} balls; "
        f"configurations/s, spheres-pool: {1e6 / statistics.median(r['spheres-pool_us'] for r in rows):,.0f}"
    )
    total_dis = sum(r["disagreements"] for r in rows)
    print(
        f"verdicts: {'all identical' if total_dis == 0 else f'{total_dis} DISAGREEMENTS'} "
        f"({n} configurations x {len(rows)} scenes, coal vs coal-pairs vs fcl vs coal-pool vs spheres)"
    )
    build = checker_build_times(robot)
    print(
        f"checker build, {build['obstacles']:,} boxes (MAX_OBSTACLES): coal {build['coal_s']:.3f} s, "
        f"spheres {build['spheres_s']:.3f} s ({build['coal_s'] / build['spheres_s']:.1f}x)"
    )
    size = sphere_model_size(robot)
    print(
        f"sphere model: built in {size['build_s']:.2f} s; surface {size['area_m2']:.3f} m², enclosing "
        f"{size['enclosed_l']:.1f} L; balls' union {size['union_l']:.1f} L; radius median "
        f"{size['median_radius_mm']:.1f} mm, max {size['max_radius_mm']:.1f} mm"
    )
    cover = sphere_model_check(robot, samples=1000 if args.quick else 3000)
    print(
        f"sphere model: {cover['balls']} balls; every vertex + area-weighted samples of every mesh at "
        f"{cover['configurations']} random configurations: {cover['outside']} of {cover['points']:,} points outside"
    )
    warning = contention_warning(cpu_start, wall)
    if warning:
        print("\n" + warning)
    if args.json:
        info = {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "pinocchio": pin.__version__,
            "pathgraph": pg.__version__,
        }
        with open(args.json, "w") as fh:
            json.dump(
                {
                    "n": n,
                    "repeats": repeats,
                    "seed": args.seed,
                    "rows": rows,
                    "machine": info,
                    "contention_warning": warning,
                    "sphere_model": cover,
                    "checker_build": build,
                    "sphere_model_size": size,
                },
                fh,
                indent=1,
            )
    return 0 if total_dis == 0 and cover["outside"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
