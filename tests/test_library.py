"""Primitive libraries: build, store, resume, reproduce on any worker count and on Dask, load, reject."""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.library.data import LibraryData, library_info
from pathgraph.library.graph import SegmentEdge, SwitchEdge
from pathgraph.library.storage import LibraryFile, StorageError

SMALL = BuildOptions(primitives=60, seed=4, n_grid=40, resolution=0.05)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def built(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("lib") / "panda.db")
    summary = build_library(panda, out, SMALL)
    return out, summary


def test_build_summary_and_info(built):
    out, summary = built
    info = library_info(out)
    assert info["complete"] and info["robot"] == "panda" and info["primitives"] == summary.primitives == 60
    assert info["switches"] == summary.switches
    assert info["switches"]["at_speed"] > 0 and info["switches"]["stop_only"] > 0
    assert info["digest"] == summary.digest


def test_rebuild_gives_the_same_digest_and_another_seed_does_not(panda, built, tmp_path):
    out, summary = built
    again = build_library(panda, str(tmp_path / "again.db"), SMALL)
    assert again.digest == summary.digest
    other = build_library(panda, str(tmp_path / "other.db"), BuildOptions(**{**SMALL.__dict__, "seed": 5}))
    assert other.digest != summary.digest


def _sweep_rows(path) -> list:
    """The stored swept-volume index rows of a library file (derived data, outside the digest)."""
    lib = LibraryFile.open(path)
    try:
        return [tuple(r) for r in lib.read_sweep()]
    finally:
        lib.close()


@pytest.mark.slow
def test_two_local_workers_give_the_same_library(panda, built, tmp_path):
    out, summary = built
    two = build_library(panda, str(tmp_path / "two.db"), SMALL, workers=2)
    assert two.digest == summary.digest
    rows = _sweep_rows(out)  # the index too: its chunks made in the worker processes
    assert rows and _sweep_rows(two.path) == rows


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_library(panda, built, tmp_path):
    from distributed import LocalCluster

    out, summary = built
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = build_library(panda, str(tmp_path / "dask.db"), SMALL, scheduler=cluster.scheduler_address)
    assert remote.digest == summary.digest
    assert _sweep_rows(remote.path) == _sweep_rows(out)


def test_library_graph_and_switches(built, panda):
    out, _ = built
    lib = LibraryData.open(out, robot=panda)
    P = len(lib.primitives)
    g = lib.graph
    assert g.number_of_nodes() >= 2 * P
    segments = [e for e in g.edges(data="edge") if isinstance(e[2], SegmentEdge)]
    switches = [e for e in g.edges(data="edge") if isinstance(e[2], SwitchEdge)]
    assert len(segments) + len(switches) == g.number_of_edges()
    assert len(segments) == sum(len(v) for v in lib.segments.values()) >= P
    assert len(switches) == len(lib.switches)
    # brute force over all pairs: the k-d trees found every meeting, and classified it right
    brute = set()
    for a, pa in enumerate(lib.primitives):
        points_a = [1.0] + ([float(s) for s in pa.breaks[1:-1]] if lib.kinds[a] == "chain" else [])
        for b, pb in enumerate(lib.primitives):
            points_b = [0.0] + ([float(s) for s in pb.breaks[1:-1]] if lib.kinds[b] == "chain" else [])
            for s_a in points_a:
                for s_b in points_b:
                    inside = 0.0 < s_a < 1.0 or 0.0 < s_b < 1.0
                    if a != b and np.linalg.norm(pa(s_a) - pb(s_b)) <= 1e-9 and (inside or (s_a, s_b) == (1.0, 0.0)):
                        brute.add((a, b, s_a, s_b))
    assert brute == {(a, b, s_a, s_b) for a, b, s_a, s_b, _ in lib.switches}
    assert any(k == "chain" for k in lib.kinds)
    for (a, s_a), (b, s_b), e in switches:
        ta, tb = lib.primitives[a](s_a, 1), lib.primitives[b](s_b, 1)
        cos = ta @ tb / np.linalg.norm(ta) / np.linalg.norm(tb)
        if e.at_speed:
            assert cos > 1 - 1e-9
            assert e.ratio == pytest.approx(np.linalg.norm(ta) / np.linalg.norm(tb), rel=1e-9)
        else:
            assert cos < 1 - 1e-9


def test_segment_data_equals_direct_computation(built, panda):
    out, _ = built
    lib = LibraryData.open(out)
    rng = np.random.default_rng(0)
    whole = [pid for pid, parts in lib.segments.items() if len(parts) == 1]
    for pid in rng.choice(whole, 3, replace=False):
        path, (seg,) = lib.primitives[pid], lib.segments[pid]
        rest = pg.reach_avoid_set(panda, path, target=(0, 0), n_grid=SMALL.n_grid)
        np.testing.assert_array_equal(rest.x_upper, seg.x_rest_hi)
        anyv = pg.reach_avoid_set(panda, path, target=(0, np.inf), n_grid=SMALL.n_grid)
        np.testing.assert_array_equal(anyv.x_upper, seg.x_any_hi)
        k = 7
        x0 = seg.x0[k]
        reach = anyv.plane.reachable_set((np.sqrt(x0),) * 2, within=anyv)  # independent: Fourier-Motzkin
        assert seg.L[k] == pytest.approx(reach.x_lower[-1], rel=1e-9, abs=1e-12)
        assert seg.U[k] == pytest.approx(reach.x_upper[-1], rel=1e-9, abs=1e-12)


def test_primitives_are_collision_free_by_the_other_checker(built, panda):
    """Built with coal; every primitive re-checked densely with python-fcl."""
    from pathgraph.geometry.collision import make_checker

    out, _ = built
    lib = LibraryData.open(out)
    fcl = make_checker(panda, None, "fcl")
    assert all(fcl.path_valid(p, resolution=0.02) for p in lib.primitives)


# ----------------------------------------------------------------------------- storage failures
def test_opening_bad_files_fails_clearly(built, tmp_path, ur5):
    out, _ = built
    with pytest.raises(StorageError, match="not found"):
        LibraryFile.open(str(tmp_path / "missing.db"))
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StorageError, match="not a pathgraph library|corrupt"):
        LibraryFile.open(str(garbage))
    data = open(out, "rb").read()
    truncated = tmp_path / "truncated.db"
    truncated.write_bytes(data[: len(data) // 3])
    with pytest.raises(StorageError):
        LibraryData.open(str(truncated))
    other = tmp_path / "other_version.db"
    other.write_bytes(data)
    with sqlite3.connect(other) as c:
        c.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    with pytest.raises(StorageError, match="schema version 99"):
        LibraryData.open(str(other))
    with pytest.raises(StorageError, match="another robot"):
        LibraryData.open(out, robot=ur5)
    empty_sqlite = tmp_path / "plain.db"
    with sqlite3.connect(empty_sqlite) as c:
        c.execute("CREATE TABLE t (x)")
    with pytest.raises(StorageError, match="not a pathgraph library"):
        LibraryData.open(str(empty_sqlite))


# ----------------------------------------------------------------------------- the CLI
def _cli(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "pathgraph", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


@pytest.mark.subprocess
@pytest.mark.slow
def test_cli_build_info_and_resume_after_sigkill(tmp_path, panda):
    """A build killed (SIGKILL) mid-way, three times, then finished, equals the uninterrupted build."""
    options = BuildOptions(primitives=400, seed=4, n_grid=40, resolution=0.005)
    reference = build_library(panda, str(tmp_path / "reference.db"), options)
    target = str(tmp_path / "cli.db")
    args = [
        "build",
        "--robot",
        "panda",
        "--primitives",
        "400",
        "--seed",
        "4",
        "--n-grid",
        "40",
        "--resolution",
        "0.005",
        "--out",
        target,
    ]
    interrupted = 0
    for delay in (0.3, 0.8, 1.5):
        proc = subprocess.Popen(
            [sys.executable, "-m", "pathgraph", *args], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        t0 = time.time()
        while not os.path.exists(target) and time.time() - t0 < 60:
            time.sleep(0.02)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        interrupted += not library_info(target)["complete"]
    assert interrupted >= 2  # the kills really landed mid-build
    done = _cli(*args)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("resumed") and f"digest {reference.digest}" in done.stdout
    data = json.loads(_cli("info", target, "--json").stdout)
    assert data["complete"] is True and data["digest"] == reference.digest
    assert set(data["switches"]) == {"at_speed", "stop_only"}


@pytest.mark.parametrize(
    "args,message",
    [
        (["build", "--robot", "nonesuch", "--primitives", "5", "--out", "{tmp}/x.db"], "unknown robot"),
        (["build", "--robot", "panda", "--primitives", "0", "--out", "{tmp}/x.db"], "--primitives"),
        (["build", "--robot", "panda", "--primitives", "5", "--out", "{tmp}"], "is a directory"),
        (
            ["build", "--robot", "panda", "--primitives", "5", "--scene", "{tmp}/none.yaml", "--out", "{tmp}/x.db"],
            "none.yaml",
        ),
        (["build", "--robot", "/nope/robot.urdf", "--primitives", "5", "--out", "{tmp}/x.db"], "URDF file not found"),
        (["build", "--robot", "panda", "--primitives", "5", "--workers", "0", "--out", "{tmp}/x.db"], "--workers"),
        (
            ["build", "--robot", "panda", "--primitives", "5", "--resolution", "0", "--out", "{tmp}/x.db"],
            "--resolution",
        ),
        (["build", "--robot", "panda", "--primitives", "5", "--n-grid", "0", "--out", "{tmp}/x.db"], "--n-grid"),
        (["build", "--robot", "panda", "--primitives", "5", "--seed", "-1", "--out", "{tmp}/x.db"], "--seed"),
        (["build", "--robot", "panda", "--primitives", "x", "--out", "{tmp}/x.db"], "invalid int"),
        (["info", "{tmp}/missing.db"], "not found"),
    ],
)
@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_bad_input_is_one_line_exit_2(tmp_path, args, message):
    res = _cli(*[a.format(tmp=tmp_path) for a in args])
    assert res.returncode == 2
    assert message in res.stderr and res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert not (tmp_path / "x.db").exists()  # nothing written


@pytest.mark.slow
@pytest.mark.subprocess
def test_resuming_with_other_parameters_is_refused_and_nothing_is_overwritten(built, tmp_path):
    out, _ = built
    copy = tmp_path / "copy.db"
    copy.write_bytes(open(out, "rb").read())
    before = copy.read_bytes()
    res = _cli(
        "build",
        "--robot",
        "panda",
        "--primitives",
        "61",
        "--seed",
        "4",
        "--n-grid",
        "40",
        "--resolution",
        "0.05",
        "--out",
        str(copy),
    )
    assert res.returncode == 2 and "other parameters" in res.stderr
    assert copy.read_bytes() == before


def test_user_primitives_switch_anywhere_along_them(panda, tmp_path):
    """User paths of any type join the library; their switches come from find_switches, at interior
    points, and their segments are split there."""
    c = 0.5 * (panda.position_lower + panda.position_upper)
    e1, e2 = np.eye(7)[0] * 0.6, np.eye(7)[1] * 0.4
    cross_a = pg.LinearPath(c - e1, c + e1)  # crosses cross_b at its middle: stop-only
    cross_b = pg.LinearPath(c - e2, c + e2)
    along = pg.LinearPath(c + 0.5 * e1, c + 1.5 * e1)  # continues cross_a on the same line: at speed
    options = BuildOptions(primitives=20, seed=2, n_grid=40, resolution=0.05)
    build_library(panda, str(tmp_path / "user.db"), options, user_paths=[cross_a, cross_b, along])
    lib = LibraryData.open(str(tmp_path / "user.db"))
    users = [pid for pid, k in enumerate(lib.kinds) if k == "user"]
    assert len(users) == 3
    ua, ub, ul = users
    sw: dict = {}
    for a, b, s_a, s_b, r in lib.switches:
        if a in users and b in users:
            sw.setdefault((a, b), []).append((s_a, s_b, r))
    ((s_a, s_b, r),) = sw[(ua, ub)]
    assert (s_a, s_b) == pytest.approx((0.5, 0.5), abs=1e-6) and r is None
    assert len(sw[(ub, ua)]) == 1
    (s_a, s_b, r), end = sorted(sw[(ua, ul)])  # the overlap's start and end: at speed, 2 / 1
    assert (s_a, s_b) == pytest.approx((0.75, 0.0), abs=1e-6) and r == pytest.approx(2.0, rel=1e-9)
    assert end[:2] == pytest.approx((1.0, 0.5), abs=1e-6)
    parts = lib.segments[ua]
    assert [float(p.s[0]) for p in parts] == pytest.approx([0.0, 0.5, 0.75], abs=1e-5)
    assert all(p.s[-1] == q.s[0] for p, q in zip(parts[:-1], parts[1:]))
    import networkx as nx

    assert nx.has_path(lib.graph, (ua, 0.0), (ul, 1.0)) and nx.has_path(lib.graph, (ua, 0.0), (ub, 1.0))


@pytest.mark.slow
def test_library_built_in_a_scene_drops_colliding_primitives(panda, mbm, tmp_path):
    from pathgraph.geometry.collision import make_checker
    from pathgraph.geometry.scene import Scene

    scene_file = str(mbm / "box_panda" / "scene0001.yaml")
    scene = Scene.from_file(scene_file)
    options = BuildOptions(primitives=80, seed=3, n_grid=30, resolution=0.05)
    free = build_library(panda, str(tmp_path / "free.db"), options)
    boxed = build_library(panda, str(tmp_path / "boxed.db"), options, scene=scene)
    info = library_info(str(tmp_path / "boxed.db"))
    assert info["scene"] == scene.digest() and library_info(str(tmp_path / "free.db"))["scene"] is None
    lib = LibraryData.open(str(tmp_path / "boxed.db"))
    fcl = make_checker(panda, scene, "fcl")  # built with coal, checked with FCL
    assert all(fcl.path_valid(p, resolution=0.02) for p in lib.primitives)
    free_lib = LibraryData.open(str(tmp_path / "free.db"))
    assert any(not fcl.path_valid(p, resolution=0.05) for p in free_lib.primitives)  # the scene mattered
    assert boxed.digest != free.digest


#: SQL in source: a statement run on a connection, an SQL statement's keywords, a connection opened or used
_SQL = re.compile(
    r"\.execute(many|script)?\(|\b(SELECT|INSERT( OR \w+)? INTO|UPDATE \w+ SET|DELETE FROM|CREATE (TABLE|INDEX)"
    r"|DROP TABLE|ALTER TABLE|PRAGMA)\b|sqlite3\.connect|\blib\.conn\b"
)


def test_storage_owns_all_sql():
    """Only pathgraph/library/storage.py writes SQL: everything else calls its typed readers and writers."""
    found = []
    for folder in ("pathgraph", "planners", "library_builders"):
        for base, _, files in os.walk(os.path.join(ROOT, folder)):
            for name in sorted(files):
                path = os.path.join(base, name)
                if not name.endswith(".py") or path == os.path.join(ROOT, "pathgraph", "library", "storage.py"):
                    continue
                with open(path, encoding="utf-8") as f:
                    for n, line in enumerate(f, 1):
                        if _SQL.search(line):
                            found.append(f"{os.path.relpath(path, ROOT)}:{n}: {line.strip()}")
    assert not found, "SQL outside pathgraph/library/storage.py:\n" + "\n".join(found)
    assert _SQL.search('conn.execute("SELECT id FROM primitives")')  # the pattern finds what it should
