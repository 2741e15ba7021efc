"""The swept-volume scene index (pathgraph/library/sweep.py): soundness against the dense check, identical plans
with the index on and off, storage, bad input."""

from __future__ import annotations

import shutil
import sqlite3

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.geometry.collision import make_checker
from pathgraph.errors import InputError
from pathgraph.library.data import LibraryData, library_info
from pathgraph.geometry.scene import Obstacle, Scene
from pathgraph.library.storage import LibraryFile
from pathgraph.library.sweep import (
    BLOCKED,
    FREE,
    UNCERTAIN,
    SweepParams,
    build_index,
    index_library,
    row_from_blobs,
    sweep_rows,
)
from planners.planner import Planner

RES = 0.02


def random_scene(rng, n: int) -> Scene:
    obs = []
    for k in range(n):
        kind = ["box", "sphere", "cylinder"][rng.integers(3)]
        dims = {
            "box": tuple(rng.uniform(0.03, 0.5, 3)),
            "sphere": (rng.uniform(0.02, 0.25),),
            "cylinder": (rng.uniform(0.03, 0.6), rng.uniform(0.01, 0.2)),
        }[kind]
        quat = rng.normal(size=4)
        obs.append(
            Obstacle(
                f"o{k}",
                kind,
                dims,
                tuple(rng.uniform([-0.9, -0.9, -0.3], [0.9, 0.9, 1.2])),
                tuple(quat / np.linalg.norm(quat)),
            )
        )
    return Scene(obs)


def random_paths(robot, rng, n: int) -> list:
    lo, hi = robot.position_lower, robot.position_upper
    paths = []
    for k in range(n):
        q0, q1 = rng.uniform(lo, hi), rng.uniform(lo, hi)
        q1 = q0 + rng.uniform(0.05, 0.6) * (q1 - q0)  # library-like lengths
        d = q1 - q0
        t0, t1 = (
            d + 0.3 * np.linalg.norm(d) * rng.normal(size=robot.dof),
            d + 0.3 * np.linalg.norm(d) * rng.normal(size=robot.dof),
        )
        h = pg.HermitePath(q0, q1, t0, t1)
        if k % 5 == 4:  # chains of two pieces (cubic breaks)
            q2 = q1 + 0.5 * (rng.uniform(lo, hi) - q1) * rng.uniform(0.05, 0.5)
            h = (
                pg.PiecewisePath.chain([h, pg.HermitePath(q1, q2, t1, (q2 - q1) + 0.2 * rng.normal(size=robot.dof))])
                if np.linalg.norm(q2 - q1) > 1e-3
                else h
            )
        paths.append(h)
    paths.append(pg.SplinePath(rng.uniform(0.3 * lo, 0.3 * hi, size=(4, robot.dof))))
    return paths


@pytest.mark.slow
def test_index_is_sound_against_the_dense_check(panda):
    """Over thousands of primitive-scene pairs (random Hermite paths and chains, random box / sphere /
    cylinder scenes): nothing the dense check blocks is called free, nothing it passes is called blocked —
    and the index does decide many pairs both ways (the test could fail)."""
    rng = np.random.default_rng(11)
    paths = random_paths(panda, rng, 120)
    index = build_index(panda, paths, RES)
    counts = {FREE: 0, BLOCKED: 0, UNCERTAIN: 0}
    pairs = 0
    for trial in range(26):
        scene = random_scene(rng, int(rng.integers(1, 6)))
        verdict = index.classify(scene)
        checker = make_checker(panda, scene)
        exact = np.array([checker.path_valid(p, RES) for p in paths])
        assert not np.any((verdict == FREE) & ~exact), (trial, np.flatnonzero((verdict == FREE) & ~exact))
        assert not np.any((verdict == BLOCKED) & exact), (trial, np.flatnonzero((verdict == BLOCKED) & exact))
        for k in counts:
            counts[k] += int(np.sum(verdict == k))
        pairs += len(paths)
    assert pairs >= 3000
    assert counts[FREE] > 0.15 * pairs and counts[BLOCKED] > 0.05 * pairs, counts


def test_an_obstacle_on_the_path_is_never_free(panda):
    """A small sphere placed on a link at a configuration between the dense samples blocks the primitive
    in the dense check; the index never calls it free."""
    rng = np.random.default_rng(3)
    paths = random_paths(panda, rng, 30)[:30]
    index = build_index(panda, paths, RES)
    import pinocchio as pin

    data = panda.model.createData()
    for k, p in enumerate(paths):
        q = p(float(rng.uniform(0.1, 0.9)))
        pin.forwardKinematics(panda.model, data, q)
        x = data.oMi[int(rng.integers(2, panda.model.njoints))].translation
        scene = Scene([Obstacle("ball", "sphere", (0.04,), tuple(x))])
        v = index.classify(scene)[k]
        ok = make_checker(panda, scene).path_valid(p, RES)
        assert v != FREE or ok
        assert v != BLOCKED or not ok


@pytest.fixture(scope="module")
def built(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("sweep") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=300, seed=4, n_grid=40), robot_name="panda")
    return out


def _scene(panda) -> Scene:
    return Scene(
        [
            Obstacle("box", "box", (0.25, 0.25, 0.25), (0.45, 0.15, 0.45)),
            Obstacle("post", "cylinder", (0.8, 0.05), (0.3, -0.35, 0.4)),
        ]
    )


def _queries(lib, checker, n: int = 6) -> list:
    """n start-goal pairs of roadmap configurations free in the checker's scene whose straight line is
    not (so that the library's search runs)."""
    rng = np.random.default_rng(2)
    nodes = [d["q"] for _, d in lib.graph.nodes(data=True)]
    nodes = [nodes[k] for k in rng.permutation(len(nodes))]
    nodes = [q for q in nodes if checker.is_valid(q)]
    out = []
    for a, b in zip(nodes[0::2], nodes[1::2]):
        if not checker.path_valid(pg.LinearPath(a, b), RES):
            out.append((a, b))
    return out[:n]


def _answer(plan) -> tuple:
    """The route of a plan: ok, and the primitives with their s ranges (bridges by name)."""
    return (plan.ok, [(r["primitive"], round(r["s0"], 9), round(r["s1"], 9)) for r in plan.route] if plan.ok else None)


@pytest.mark.slow
def test_validity_is_identical_with_the_index_on_and_off(built, panda):
    """What the search sees: every primitive's validity, with the index on (free and blocked from the index,
    uncertain ones checked) and off (all checked), in random scenes — identical."""
    rng = np.random.default_rng(5)
    on, off = pg.Library.open(built), pg.Library.open(built, sweep=False)
    decided = 0
    for _ in range(4):
        scene = random_scene(rng, 4)
        v = on.planner.verdicts(scene)
        decided += int(np.sum(v != UNCERTAIN))
        a = [on.planner.primitive_valid(pid, scene) for pid in range(len(on.primitives))]
        b = [off.planner.primitive_valid(pid, scene) for pid in range(len(off.primitives))]
        assert a == b
        # what the searches block before their first round: the index's certainly blocked, each blocked
        blocked = on.planner.index_blocked(scene)
        assert blocked == np.flatnonzero(v == BLOCKED).tolist() and not any(b[pid] for pid in blocked)
        assert off.planner.index_blocked(scene) == []
    assert decided > 0.3 * 4 * len(on.primitives)


@pytest.mark.slow
def test_plans_are_identical_with_the_index_on_and_off(built, panda):
    """The same queries give the same routes with the index on and off: cold, after
    prepare(scene, exact=False) and after an exact prepare. The planner's time-bounded bridges (RRTConnect)
    are not deterministic from run to run, index or not: queries whose route differs between two runs
    without the index are left out, and a route may match either of the two."""
    scene = _scene(panda)
    off_a, off_b = pg.Library.open(built, sweep=False), pg.Library.open(built, sweep=False)
    queries = _queries(off_a, make_checker(panda, scene), 6)
    assert len(queries) == 6
    opts = dict(fallback=False, smooth=False, timeout=30.0)
    ref = [_answer(off_a.plan(a, b, scene, **opts)) for a, b in queries]
    keep = [k for k, (a, b) in enumerate(queries) if _answer(off_b.plan(a, b, scene, **opts)) == ref[k]]
    assert len(keep) >= 3 and any(ref[k][0] for k in keep)

    def same(lib) -> bool:  # up to three runs: the bridges' RRTConnect may differ run to run
        return all(any(_answer(lib.plan(*queries[k], scene, **opts)) == ref[k] for _ in range(3)) for k in keep)

    on = pg.Library.open(built)
    assert on.sweep is not None and on.planner.sweep_index is not None and off_a.planner.sweep_index is None
    assert same(on)
    assert on.planner.verdicts(scene) is not None
    cache_on = on.planner.validity(scene)
    assert cache_on and all(off_a.planner.primitive_valid(pid, scene) == ok for pid, ok in cache_on.items())
    on2 = pg.Library.open(built)
    quick = on2.prepare(scene, exact=False)
    assert quick.free + quick.blocked + quick.uncertain == len(on2.primitives)
    assert quick.free > 0 and quick.blocked > 0 and int(quick) == quick.blocked and not quick.exact
    assert not on2.planner.validity(scene)  # the index alone: nothing checked yet
    assert same(on2)
    # an exact prepare: the same count and the same validity of every primitive as without the index
    exact_on, exact_off = on2.prepare(scene), off_b.prepare(scene)
    assert int(exact_on) == int(exact_off) and exact_on.uncertain == 0 and exact_on.exact
    assert exact_on.index == quick.index[:3] and exact_off.index == (0, 0, len(on2.primitives))
    assert on2.planner.validity(scene) == off_b.planner.validity(scene)


@pytest.mark.slow
def test_storage_round_trip_resume_and_digest(built, panda, tmp_path):
    """The stored index is the one built in memory; an interrupted index stage resumes; the digest does
    not cover the index; info reports its size; a library without one opens read-only untouched."""
    data = LibraryData.open(built)
    assert data.sweep is not None and data.sweep.n == len(data.primitives)
    rows = sweep_rows(panda, data.primitives[:20], data.params["resolution"])
    for k, (outer, inner, flags) in enumerate(rows):
        lib = LibraryFile.open(built)
        stored = lib.conn.execute("SELECT outer, inner, flags FROM sweep WHERE primitive = ?", (k,)).fetchone()
        lib.close()
        o, i, f = row_from_blobs(*stored)
        assert o.tolist() == outer.tolist() and i.tolist() == inner.tolist() and f == flags
        assert len(stored[0]) < 4 * max(outer.size, 1)  # stored compressed
    info = library_info(built)
    assert info["sweep"]["complete"] and info["sweep"]["primitives"] == len(data.primitives)
    assert 0 < info["sweep"]["bytes_per_primitive"]
    # interrupt: drop the meta's completeness and half the rows; the library loads without an index
    copy = str(tmp_path / "copy.db")
    shutil.copy(built, copy)
    digest = data.digest
    conn = sqlite3.connect(copy)
    with conn:
        conn.execute("DELETE FROM sweep WHERE primitive >= 150")
        meta = (
            conn.execute("SELECT value FROM meta WHERE key = 'sweep'")
            .fetchone()[0]
            .replace('"complete": true', '"complete": false')
        )
        conn.execute("UPDATE meta SET value = ? WHERE key = 'sweep'", (meta,))
    conn.close()
    assert LibraryData.open(copy).sweep is None
    lib = LibraryFile.open(copy)
    index_library(lib, panda)
    assert lib.digest() == digest
    lib.close()
    again = LibraryData.open(copy)
    assert again.sweep is not None and again.digest == digest
    scene = _scene(panda)
    assert np.array_equal(again.sweep.classify(scene), data.sweep.classify(scene))
    # no index: nothing written on open; an in-memory one gives the same verdicts
    bare = str(tmp_path / "bare.db")
    shutil.copy(built, bare)
    conn = sqlite3.connect(bare)
    with conn:
        conn.execute("DROP TABLE sweep")
        conn.execute("DELETE FROM meta WHERE key = 'sweep'")
    conn.close()
    lib = pg.Library.open(bare)
    assert lib.sweep is None and lib.prepare(scene, exact=False).uncertain == len(lib.primitives)
    lib.build_index()
    assert lib.sweep is not None
    assert np.array_equal(lib.planner.verdicts(scene), data.sweep.classify(scene))
    assert LibraryFile.open(bare).sweep_meta() is None


@pytest.mark.slow
def test_learned_primitives_are_uncertain(built, panda):
    data = LibraryData.open(built)
    v = data.sweep.classify(_scene(panda), len(data.primitives) + 3)
    assert v.shape == (len(data.primitives) + 3,) and np.all(v[-3:] == UNCERTAIN)


@pytest.mark.slow
def test_workcell_build_gets_an_index(panda, tmp_path):
    scenes = (
        Scene([Obstacle("a", "box", (0.2, 0.2, 0.2), (0.5, 0.0, 0.3))]),
        Scene([Obstacle("b", "box", (0.2, 0.2, 0.2), (0.5, 0.2, 0.3))]),
    )
    out = str(tmp_path / "wc.db")
    build_library(panda, out, BuildOptions(primitives=60, seed=1, n_grid=20, scenes=scenes), robot_name="panda")
    data = LibraryData.open(out)
    assert data.sweep is not None and data.sweep.n == len(data.primitives)
    checker = make_checker(panda, scenes[0])
    v = data.sweep.classify(scenes[0])
    exact = np.array([checker.path_valid(p, RES) for p in data.primitives])
    assert not np.any((v == FREE) & ~exact) and not np.any((v == BLOCKED) & exact)


def test_bad_input(built, panda):
    lib = pg.Library.open(built)
    scene = _scene(panda)
    for bad in ("yes", 1, None):
        with pytest.raises(InputError, match="exact must be True or False"):
            lib.prepare(scene, exact=bad)
    with pytest.raises(InputError, match="sweep must be True or False"):
        Planner(lib.data, panda, sweep="on")
    with pytest.raises(InputError, match="voxel"):
        SweepParams(voxel=-0.05)
    with pytest.raises(InputError, match="stride"):
        SweepParams(stride=0)
    with pytest.raises(InputError, match="Scene"):
        lib.sweep.classify({"obstacles": []})


def test_the_index_arrays_are_a_sort_of_the_rows():
    """``sweep._csr`` (a counting sort) against the sort it replaced: argsort of the voxel ids (stable), the
    occupied voxels and their offsets from np.unique — the same arrays, dtypes included, for no rows, empty
    rows, and more rows than a uint16 primitive id holds."""
    from pathgraph.library.sweep import _csr

    def by_sorting(rows):
        lens = np.array([r.size for r in rows], dtype=np.int64)
        vox = np.concatenate(rows).astype(np.int64) if rows else np.zeros(0, np.int64)
        pid = np.repeat(np.arange(len(rows), dtype=np.uint16 if len(rows) <= 65536 else np.int32), lens)
        order = np.argsort(vox, kind="stable")
        vox, pid = vox[order], pid[order]
        occupied, start = np.unique(vox, return_index=True)
        return occupied, np.concatenate([start, [vox.size]]).astype(np.int64), pid

    rng = np.random.default_rng(3)
    for n, top in ((0, 10), (1, 10), (7, 3), (400, 5000), (70_000, 200_000)):
        rows = [np.unique(rng.integers(0, top, rng.integers(0, 12))).astype(np.int32) for _ in range(n)]
        got, want = _csr(rows), by_sorting(rows)
        for g, w in zip(got, want):
            assert g.dtype == w.dtype and np.array_equal(g, w), n
    with pytest.raises(ValueError, match="non-negative"):
        _csr([np.array([-1, 2], dtype=np.int32)])
