"""The library's sidecar of derived arrays (pathgraph/library/sidecar.py): written by the build, read back
memory-mapped and shared between processes, rebuilt when missing, damaged or another library's, never a
reason for an open to fail — and the same plans as a library opened without it."""

from __future__ import annotations

import json
import logging
import os
import shutil
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.library.storage import StorageError
from pathgraph.faces.cli import main as cli_main
from pathgraph.library.data import LibraryData, library_info
from pathgraph.library.sidecar import Sidecar, folder_of
from pathgraph.library.storage import LibraryFile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GROUPS = ("endpoints", "graph", "pairs", "records", "spheres", "sweep")
DATA = ["endpoints", "graph", "records", "sweep"]  # the groups LibraryData reads (spheres, pairs: the robot's)


@pytest.fixture(scope="module")
def built(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("sidecar") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=150, seed=3, n_grid=30), robot_name="panda")
    return out


def _copy(built, folder, sidecar: bool = True) -> str:
    out = str(folder / "lib.db")
    shutil.copy(built, out)
    if sidecar:
        shutil.copytree(folder_of(built), folder_of(out))
    return out


def _groups(path) -> dict:
    return {e.split("-")[0]: os.path.join(folder_of(path), e) for e in os.listdir(folder_of(path)) if "-" in e}


def _queries(lib, n: int = 4) -> list:
    rng = np.random.default_rng(5)
    nodes = [d["q"] for _, d in lib.graph.nodes(data=True)]
    picks = rng.choice(len(nodes), size=2 * n, replace=False)
    return [(nodes[a], nodes[b]) for a, b in zip(picks[0::2], picks[1::2])]


def _answers(lib, queries) -> list:
    out = []
    for a, b in queries:
        p = lib.plan(a, b, prefer_direct=False, direct=False, smooth=False)
        out.append((p.ok, [(r["primitive"], r["s0"], r["s1"]) for r in p.route] if p.ok else p.reason, p.duration))
    return out


@pytest.mark.slow
def test_the_build_writes_it_and_an_open_reads_it(built, panda):
    groups = _groups(built)
    assert sorted(groups) == list(GROUPS)
    data = LibraryData.open(built)
    assert sorted(data.sidecar.read) == DATA and data.sidecar.made == []
    assert isinstance(data.sweep.to_arrays()["outer_pids"], np.memmap)  # mapped, not copied
    lib = pg.Library.open(built)
    assert isinstance(lib.robot.spheres.tree.node_center, np.memmap)  # the robot's model: the stored one
    stored = lib.robot.spheres.to_arrays()[0]
    made = pg.SphereModel.of(panda).to_arrays()[0]
    assert sorted(stored) == sorted(made) and all(np.array_equal(stored[k], made[k]) for k in made)
    # the arrays equal those made from the file's rows
    data_made = LibraryData._load(LibraryFile.open(built), built, None)
    for k, v in data_made.sweep.to_arrays().items():
        assert np.array_equal(v, data.sweep.to_arrays()[k]), k
    for k, v in data_made.endpoints.items():
        assert np.array_equal(v, data.endpoints[k]), k


@pytest.mark.slow
def _tables(robot):
    from pathgraph.geometry.sphere_checker import SphereChecker

    return SphereChecker(robot).pair_table


def test_the_pair_tables_proven_blocks_are_stored_and_taken(built, tmp_path, caplog, monkeypatch):
    """The build stores the pair tables' proven blocks (pathgraph/geometry/pair_table.py): an open takes them
    (no prefill runs: warm=False starts none) and they equal a prefill's own; without the group a read-only
    open leaves them to the warm-up's background prefill, with a notice; a writable one stores them."""
    from pathgraph.geometry import pair_table
    from pathgraph.geometry.sphere_checker import SphereChecker

    fresh = pg.Robot.from_example("panda")
    proven = pair_table.prefilled(fresh, SphereChecker(fresh)).copy()
    assert (proven == 1).mean() > 0.5  # most cells proven apart: a table worth storing
    lib = pg.Library.open(built, robot=pg.Robot.from_example("panda"), warm=False)
    taken = _tables(lib.robot)
    assert np.array_equal(taken.state, proven) and taken.state.flags.writeable
    assert id(taken) in lib.robot.__dict__["_derived"]["pair_tables_prefilled"]  # no prefill of its own
    robot = pg.Robot.from_example("panda")
    robot.spheres  # a model of its own already (a checker made before the open): the tables are still read
    assert np.array_equal(_tables(pg.Library.open(built, robot=robot, warm=False).robot).state, proven)
    path = _copy(built, tmp_path)
    shutil.rmtree(_groups(path)["pairs"])
    monkeypatch.setattr(logging.getLogger("pathgraph.sidecar"), "disabled", False)
    with caplog.at_level(logging.INFO, logger="pathgraph.sidecar"):
        lib = pg.Library.open(path, robot=pg.Robot.from_example("panda"), warm=False)
    assert not _tables(lib.robot).state.any() and "pairs" not in _groups(path)
    assert any("'pairs' absent" in r.getMessage() for r in caplog.records)
    lib = pg.Library.open(path, robot=pg.Robot.from_example("panda"), writable=True, warm=False)
    assert np.array_equal(_tables(lib.robot).state, proven) and "pairs" in _groups(path)
    # a stored table of another shape (a damaged or foreign one the key did not catch) is not taken
    robot = pg.Robot.from_example("panda")
    assert not pair_table.adopt(robot, SphereChecker(robot), proven[:-1])
    assert not pair_table.adopt(robot, SphereChecker(robot), np.full_like(proven, 7))
    assert not _tables(robot).state.any()


def test_plans_are_the_same_with_and_without_it(built, tmp_path):
    with_it = pg.Library.open(built)
    queries = _queries(with_it)
    bare = _copy(built, tmp_path, sidecar=False)
    without = pg.Library.open(bare)
    assert sorted(without.data.sidecar.made) == DATA and not os.path.exists(folder_of(bare))
    assert _answers(with_it, queries) == _answers(without, queries)


@pytest.mark.slow
def test_damaged_missing_or_foreign_groups_are_made_again(built, tmp_path, panda, caplog, monkeypatch):
    path = _copy(built, tmp_path)
    groups = _groups(path)
    # truncated: a file shorter than its manifest says
    f = os.path.join(groups["sweep"], "outer_pids.npy")
    with open(f, "r+b") as fh:
        fh.truncate(os.path.getsize(f) // 2)
    shutil.rmtree(groups["endpoints"])  # missing
    # (a logging.config.dictConfig elsewhere in the process, Dask's or uvicorn's, may have disabled the logger)
    monkeypatch.setattr(logging.getLogger("pathgraph.sidecar"), "disabled", False)
    with caplog.at_level(logging.INFO, logger="pathgraph.sidecar"):
        data = LibraryData.open(path)  # read-only: made in memory, one notice each, nothing written
    assert sorted(data.sidecar.made) == ["endpoints", "sweep"] and sorted(data.sidecar.read) == ["graph", "records"]
    assert sum("made in memory" in r.getMessage() for r in caplog.records) == 2
    assert not os.path.exists(os.path.join(folder_of(path), os.path.basename(groups["endpoints"])))
    data = LibraryData.open(path, writable=True)  # writable: written back, then read
    assert sorted(data.sidecar.made) == ["endpoints", "sweep"]
    again = LibraryData.open(path)
    assert sorted(again.sidecar.read) == DATA and again.sidecar.made == []
    # another library's sidecar beside this file: its keys are not this library's
    other = str(tmp_path / "other.db")
    build_library(panda, other, BuildOptions(primitives=60, seed=9, n_grid=30), robot_name="panda")
    shutil.rmtree(folder_of(path))
    shutil.copytree(folder_of(other), folder_of(path))
    data = LibraryData.open(path)
    assert sorted(data.sidecar.made) == DATA
    assert data.sweep.n == len(data.primitives) == LibraryData.open(built).sweep.n


def test_a_writer_that_dies_leaves_the_library_usable(built, tmp_path, monkeypatch):
    path = _copy(built, tmp_path, sidecar=False)
    calls = {"n": 0}
    real = np.save

    def dies(*args, **kwargs):  # the third array of the group: the writer stops half-way
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(np, "save", dies)
    data = LibraryData.open(path, writable=True)  # a group that cannot be written costs time, not the open
    monkeypatch.setattr(np, "save", real)
    assert data.sweep is not None and len(data.primitives) == 150
    names = os.listdir(folder_of(path))
    assert not [n for n in names if n.startswith(".tmp-")]  # the half-written folder removed
    # a folder a killed writer left (no manifest) is ignored by readers and removed by the next writer
    leftover = os.path.join(folder_of(path), ".tmp-records-deadbeef0000")  # the group that died above
    os.makedirs(leftover)
    open(os.path.join(leftover, "flags.npy"), "wb").close()
    LibraryData.open(path, writable=True)
    assert not os.path.exists(leftover)
    assert sorted(LibraryData.open(path).sidecar.read) == DATA


@pytest.mark.slow
def test_a_library_of_the_previous_format_opens_and_gains_its_sidecar(built, tmp_path):
    path = _copy(built, tmp_path, sidecar=False)
    conn = sqlite3.connect(path)
    with conn:
        digest = conn.execute("SELECT value FROM meta WHERE key = 'digest'").fetchone()[0]
        conn.execute("DELETE FROM meta WHERE key = 'digest'")  # written before the digest was stored
    conn.close()
    old = pg.Library.open(path)
    assert old.digest == json.loads(digest) and not os.path.exists(folder_of(path))
    queries = _queries(old)
    before = _answers(old, queries)
    new = pg.Library.open(path, writable=True)
    assert sorted(_groups(path)) == list(GROUPS)
    lib = LibraryFile.open(path)
    assert lib._meta_raw("digest") == old.digest
    lib.close()
    assert _answers(pg.Library.open(path), queries) == before == _answers(new, queries)


def test_info_verify_recomputes_the_digest(built, tmp_path, capsys):
    path = _copy(built, tmp_path)
    assert library_info(path, verify=True)["digest_verified"]
    assert cli_main(["info", "--verify", path]) == 0
    assert "(verified" in capsys.readouterr().out
    conn = sqlite3.connect(path)
    with conn:
        conn.execute("UPDATE switches SET ratio = ratio * 1.5 WHERE ratio IS NOT NULL")  # changed outside
    conn.close()
    assert library_info(path)["digest"] == LibraryData.open(built).digest  # a plain open trusts the stored one
    with pytest.raises(StorageError, match="not the .* it stores"):
        library_info(path, verify=True)
    assert cli_main(["info", "--verify", path]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rebuild it" in err


PROBE = r"""
import os, sys, time
import numpy as np
from pathgraph.library.data import LibraryData
data = LibraryData.open(sys.argv[1])
total = sum(float(np.asarray(a, dtype=float).sum()) for a in data.sweep.to_arrays().values())  # every page read
folder = os.path.realpath(sys.argv[1] + ".arrays")
shared = private = 0
current = None
for line in open("/proc/self/smaps"):
    head = line.split()
    if head and head[0].count("-") == 1 and head[0].replace("-", "").isalnum() and not head[0].endswith(":"):
        current = head[5] if len(head) > 5 and head[5].startswith(folder) else None  # a mapping's header
    elif current and head[0] in ("Shared_Clean:", "Shared_Dirty:"):
        shared += int(head[1])
    elif current and head[0] in ("Private_Clean:", "Private_Dirty:"):
        private += int(head[1])
print(shared, private, flush=True)
sys.stdin.readline()  # held open until the parent is done
"""


@pytest.mark.slow
def test_two_processes_share_the_arrays(built):
    """The sweep arrays of two processes that opened the same library are one copy in the page cache: the
    second one's mappings of the sidecar are shared pages (/proc/self/smaps), not private ones."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])}
    procs = []
    try:
        for _ in range(2):
            p = subprocess.Popen(
                [sys.executable, "-c", PROBE, built], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
            )
            procs.append((p, [int(x) for x in p.stdout.readline().split()]))
        (_, first), (_, second) = procs
        assert second[0] > 0 and second[1] == 0, (first, second)  # kB shared, kB private
    finally:
        for p, _ in procs:
            p.communicate("\n", timeout=60)


def test_a_sidecar_is_not_written_beside_a_library_opened_read_only(built, tmp_path):
    path = _copy(built, tmp_path, sidecar=False)
    os.chmod(tmp_path, 0o555)
    try:
        data = LibraryData.open(path)
        assert sorted(data.sidecar.made) == DATA and not os.path.exists(folder_of(path))
    finally:
        os.chmod(tmp_path, 0o755)
    side = Sidecar(path, writable=True)
    arrays, meta = side.group("probe", "k1", lambda: ({"x": np.arange(5)}, {"n": 5}))
    assert Sidecar(path).group("probe", "k1", lambda: pytest.fail("made again"))[1] == {"n": 5}


def test_queries_never_build_the_networkx_graph(built):
    """A query searches the arrays; ``lib.graph`` (NetworkX) is made on first access, and the arrays and node
    configurations made without it equal those made from it (GraphArrays.of)."""
    from pathgraph.library.graph import GraphArrays

    lib = pg.Library.open(built)
    rng = np.random.default_rng(8)
    q = lib.node_q
    for _ in range(3):
        a, b = rng.choice(len(q), size=2, replace=False)
        lib.plan(q[a], q[b], prefer_direct=False, direct=False)
    assert "graph" not in lib.data.__dict__  # never made by open or plan
    made, of = lib.arrays, GraphArrays.of(lib.graph)
    assert made.nodes == of.nodes and made.primitives == of.primitives
    for name in ("indptr", "dst", "seg", "ratio"):
        assert np.array_equal(getattr(made, name), getattr(of, name), equal_nan=True), name
    for name in ("prim", "rest_lo", "rest_hi", "empty", "n", "x0", "L", "U", "bound", "s0", "s1"):
        assert np.array_equal(getattr(made.segments, name), getattr(of.segments, name)), name
    assert all(np.array_equal(lib.node_q[k], lib.graph.nodes[n]["q"]) for k, n in enumerate(made.nodes))


def test_graph_arrays_keep_networkx_rules_for_edges_added_twice(built):
    """GraphArrays.build of edges with repeats (a switch added twice, a switch onto a segment's own ends)
    equals GraphArrays.of of the DiGraph the same additions make: first place, last data."""
    import networkx as nx

    from pathgraph.library.graph import GraphArrays, SegmentEdge, SwitchEdge

    data = LibraryData.open(built)
    segs = [data.segments[p][0] for p in range(3)]
    nodes = [(p, e) for p in range(3) for e in (0.0, 1.0)]
    seg_u, seg_v = np.array([0, 2, 4]), np.array([1, 3, 5])
    sw_u, sw_v = np.array([1, 1, 3, 1, 0]), np.array([2, 4, 4, 2, 1])
    sw_ratio = np.array([0.5, np.nan, 2.0, 0.75, 1.25])  # 1 -> 2 twice; 0 -> 1 is segment 0's own edge
    g = nx.DiGraph()
    g.add_nodes_from(nodes)
    for k in range(3):
        g.add_edge(nodes[seg_u[k]], nodes[seg_v[k]], edge=SegmentEdge(k, segs[k]))
    for u, v, r in zip(sw_u, sw_v, sw_ratio):
        g.add_edge(nodes[u], nodes[v], edge=SwitchEdge(None if np.isnan(r) else float(r)))
    bounds = np.array([1.0, 2.0, 3.0])
    of = GraphArrays.of(g, bound=lambda u, v, seg: bounds[u[0]])
    made = GraphArrays.build(nodes, seg_u, seg_v, np.arange(3), segs, bounds, sw_u, sw_v, sw_ratio)
    for name in ("indptr", "dst", "seg", "ratio"):
        assert np.array_equal(getattr(made, name), getattr(of, name), equal_nan=True), name
    assert made.primitives == of.primitives and np.array_equal(made.segments.bound, of.segments.bound)
    assert made.ratio[made.indptr[1] : made.indptr[2]].tolist()[0] == 0.75  # 1 -> 2: the last ratio
