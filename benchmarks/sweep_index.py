"""The swept-volume scene index (pathgraph/library/sweep.py) on MotionBenchMaker scenes.

Measures, for the MotionBenchMaker Panda:

* index build time and memory per primitive (stored rows; in-memory lookup arrays);
* ``prepare(scene, exact=False)`` (the index alone) for ~10,000 primitives — the primitives of the cached
  robot-level libraries (5,000 + 3,000) and of the box workcell library (the first 2,000), indexed together
  — against an exact ``prepare`` of the 5,000-primitive robot-level library (ratio per primitive);
* shares free / certainly blocked / uncertain in the test instances (default 51-100, which no cached
  library was built on) of bookshelf_small, box and table_pick, for the robot-level 5,000 library and for
  each family's workcell library; on the first ``--exact`` instances of each family, the exact dense check
  of every primitive too: the false-"uncertain" share (uncertain but free) and a soundness count.

    PYTHONPATH=. python benchmarks/sweep_index.py [--instances 51-100] [--exact 5]

The cached libraries are copied to /tmp/sweep-bench/ before an index is added (the cache is left alone).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pathgraph.geometry.collision import make_checker  # noqa: E402
from pathgraph.library.data import LibraryData  # noqa: E402
from pathgraph.geometry.problem import load_problems, mbm_robot  # noqa: E402
from pathgraph.library.storage import LibraryFile  # noqa: E402
from pathgraph.library.sweep import BLOCKED, FREE, UNCERTAIN, SweepIndex, SweepParams, index_library, index_meta  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.path.join(HERE, ".cache")
if not os.path.isdir(CACHE):
    CACHE = "/work/main/benchmarks/.cache"
SCRATCH = "/tmp/sweep-bench"
FAMILIES = ("bookshelf_small_panda", "box_panda", "table_pick_panda")


def shared_root() -> str:
    for base in (os.path.join(os.path.dirname(HERE), "..", "shared"), "/work/shared"):
        if os.path.isdir(base):
            return os.path.join(base, "data", "motionbenchmaker")
    raise SystemExit("shared/data/motionbenchmaker not found")


def copy_lib(name: str) -> str:
    src = os.path.join(CACHE, name)
    dst = os.path.join(SCRATCH, name)
    if not os.path.exists(dst):
        shutil.copy(src, dst)
    return dst


def indexed(path: str, robot, params: SweepParams) -> tuple[LibraryData, float]:
    """The library at ``path`` (a scratch copy) with its index (built and stored if missing): (data, s)."""
    lib = LibraryFile.open(path)
    t = time.perf_counter()
    index_library(lib, robot, params)
    seconds = time.perf_counter() - t
    lib.close()
    return LibraryData.open(path), seconds


def shares(v: np.ndarray) -> np.ndarray:
    return np.array([np.mean(v == FREE), np.mean(v == BLOCKED), np.mean(v == UNCERTAIN)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--instances", default="51-100", help="test instances of each family (default %(default)s)")
    ap.add_argument(
        "--exact", type=int, default=5, help="instances per family also checked exactly (default %(default)s)"
    )
    ap.add_argument("--voxel", type=float, default=SweepParams.voxel)
    ap.add_argument("--inner-voxel", type=float, default=SweepParams.inner_voxel)
    args = ap.parse_args()
    a, b = (int(x) for x in args.instances.split("-"))
    params = SweepParams(voxel=args.voxel, inner_voxel=args.inner_voxel)
    os.makedirs(SCRATCH, exist_ok=True)
    root = shared_root()
    robot = mbm_robot(root)
    scenes = {
        f: [p.scene for p in load_problems(os.path.join(root, "panda", f), robot.joint_names)[a - 1 : b]]
        for f in FAMILIES
    }
    print(f"params {params}; instances {a}-{b} ({sum(len(s) for s in scenes.values())} scenes)", flush=True)

    # ---- robot-level library: build time, memory
    ro5, t5 = indexed(copy_lib("workcell-robot-only-panda-5000.db"), robot, params)
    ro3, t3 = indexed(copy_lib("workcell-robot-only-panda-3000.db"), robot, params)
    wc = {}
    for f in FAMILIES:
        wc[f] = indexed(copy_lib(f"workcell-{f}-5000-0001-0050.db"), robot, params)
    ix5 = ro5.sweep
    print(
        f"index build (stored, in one process): robot-level 5000: {t5:.1f} s ({1e3 * t5 / ix5.n:.1f} ms per "
        f"primitive; 0 s if the copy had one already), 3000: {t3:.1f} s; workcell "
        + ", ".join(f"{f.split('_panda')[0]} {s:.1f} s" for f, (_, s) in wc.items()),
        flush=True,
    )
    out_b, in_b = 4 * ix5.entries[0] / ix5.n, 4 * ix5.entries[1] / ix5.n
    from pathgraph.library.data import library_info

    stored = library_info(ro5.path)["sweep"]["bytes_per_primitive"]
    print(
        f"memory per primitive (robot-level 5000): in the file {stored:.0f} B (zlib of id differences); "
        f"uncompressed {ix5.bytes_per_primitive:.0f} B (outer {out_b:.0f} B = {ix5.entries[0] / ix5.n:.0f} voxels, "
        f"inner {in_b:.0f} B = {ix5.entries[1] / ix5.n:.0f} voxels); in-memory lookup {ix5.memory / ix5.n:.0f} B",
        flush=True,
    )

    # ---- 10,000 primitives: index only vs exact
    box_data = wc["box_panda"][0]
    rows = []
    for data, n in ((ro5, ro5.sweep.n), (ro3, ro3.sweep.n), (box_data, 2000)):
        lib = LibraryFile.open(data.path)
        rows += [tuple(_row((r.outer, r.inner, r.flags))) for r in lib.read_sweep()[:n]]
        lib.close()
    big = SweepIndex(index_meta(robot, params, 0.02), rows)
    all_scenes = [s for f in FAMILIES for s in scenes[f]]
    big.classify(all_scenes[0])  # compile
    t_index = []
    for s in all_scenes:
        t = time.perf_counter()
        big.classify(s)
        t_index.append(time.perf_counter() - t)
    from planners.planner import Planner
    from pathgraph.faces.facade import Library

    lib_on = Library.open(ro5.path)
    t_prep = []
    for s in all_scenes[:30]:
        t = time.perf_counter()
        lib_on.prepare(s, exact=False)
        t_prep.append(time.perf_counter() - t)
    print(
        f"index only, {big.n} primitives: classify median {1e3 * np.median(t_index):.1f} ms, max "
        f"{1e3 * np.max(t_index):.1f} ms over {len(t_index)} scenes; Library.prepare(scene, exact=False) on the "
        f"5000 library: median {1e3 * np.median(t_prep):.1f} ms",
        flush=True,
    )

    # ---- exact prepare (index off / on) on the 5000 library, first instances of each family
    ex_scenes = [(f, s) for f in FAMILIES for s in scenes[f][: args.exact]]
    t_off, t_on = [], []
    table = {f: {"ro": np.zeros(3), "wc": np.zeros(3), "n_ro": 0, "n_wc": 0} for f in FAMILIES}
    fu = {f: {"ro": [0, 0], "wc": [0, 0]} for f in FAMILIES}  # [uncertain, uncertain but free]
    unsound = 0
    for f, s in ex_scenes:
        off = Planner(ro5, robot, sweep=False)
        t = time.perf_counter()
        off.prepare(s)
        t_off.append(time.perf_counter() - t)
        on = Planner(ro5, robot)
        t = time.perf_counter()
        on.prepare(s)
        t_on.append(time.perf_counter() - t)
        exact = np.array([off.validity(s)[k] for k in range(ix5.n)])
        v = on.verdicts(s)
        unsound += int(np.sum((v == FREE) & ~exact) + np.sum((v == BLOCKED) & exact))
        fu[f]["ro"][0] += int(np.sum(v == UNCERTAIN))
        fu[f]["ro"][1] += int(np.sum((v == UNCERTAIN) & exact))
        data = wc[f][0]
        wp = Planner(data, robot)
        vw = wp.verdicts(s)
        unc = np.flatnonzero(vw == UNCERTAIN)
        ch = make_checker(robot, s)
        free_unc = sum(ch.path_valid(data.primitives[k], 0.02) for k in unc)
        fu[f]["wc"][0] += int(unc.size)
        fu[f]["wc"][1] += int(free_unc)
    print(
        f"exact prepare, 5000 primitives: index off median {np.median(t_off):.2f} s, index first "
        f"{np.median(t_on):.2f} s; index only {1e3 * np.median(t_prep):.1f} ms "
        f"(ratio exact-off / index-only {np.median(t_off) / np.median(t_prep):.0f}x); unsound verdicts {unsound} "
        f"of {len(ex_scenes) * ix5.n} primitive-scene pairs",
        flush=True,
    )

    # ---- shares over all test instances
    for f in FAMILIES:
        for s in scenes[f]:
            table[f]["ro"] += shares(ix5.classify(s))
            table[f]["n_ro"] += 1
            table[f]["wc"] += shares(wc[f][0].sweep.classify(s))
            table[f]["n_wc"] += 1
    print()
    print(f"| family | library | free | certainly blocked | uncertain | false-uncertain (first {args.exact}) |")
    print("|---|---|---|---|---|---|")
    for f in FAMILIES:
        for key, label in (("ro", "robot-level 5000"), ("wc", f"workcell {f.split('_panda')[0]} 5000")):
            sh = table[f][key] / table[f][f"n_{key}"]
            u, free_u = fu[f][key]
            print(
                f"| {f} | {label} | {100 * sh[0]:.1f}% | {100 * sh[1]:.1f}% | {100 * sh[2]:.1f}% | "
                f"{100 * free_u / max(u, 1):.1f}% of {u} |"
            )


def _row(r):
    from pathgraph.library.sweep import row_from_blobs

    return row_from_blobs(*r)


if __name__ == "__main__":
    main()
