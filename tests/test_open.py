"""Opening a library in a blink: what ``Library.open`` no longer does, and proof that what it does instead gives
the same library — the segments and switches read as arrays (library/data.py Segments, Switches), the node
index made from arrays (planners/attach.py NodeIndex), the text OBJ reader's one-pass form, a mesh file read
once, and the planner's warm-up on a background thread (planners/warmup.py)."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.geometry import meshes
from pathgraph.library.data import LibraryData, Segments, Switches, pack_records, read_records
from pathgraph.library.sidecar import folder_of
from pathgraph.library.storage import LibraryFile
from planners.attach import NodeIndex

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from conftest import shared_path  # noqa: E402  (shared/ beside the checkout)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def built(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("open") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=120, seed=4, n_grid=30), robot_name="panda")
    return out


def test_segments_and_switches_read_as_arrays_are_the_files(built):
    """Every primitive's segments and every switch, read through the sidecar's arrays, equal the file's rows."""
    data = LibraryData.open(built)
    assert isinstance(data.segments, Segments) and isinstance(data.switches, Switches)
    lib = LibraryFile.open(built)
    try:
        segs, sw = read_records(lib)
    finally:
        lib.close()
    assert list(data.segments) == sorted(segs) and len(data.segments) == len(segs)
    for pid, parts in segs.items():
        got = data.segments[pid]
        assert got is data.segments[pid]  # one list per primitive: the graph's arrays locate rows by identity
        assert len(got) == len(parts)
        for a, b in zip(got, parts):
            for f in ("s", "x_rest_lo", "x_rest_hi", "x_any_lo", "x_any_hi", "x0", "L", "U"):
                assert np.array_equal(getattr(a, f), getattr(b, f)), (pid, f)
                assert getattr(a, f).flags.writeable  # copied out of the mapped columns, as the file's are
            assert a.empty == b.empty
    assert len(data.switches) == len(sw) and list(data.switches) == [tuple(r) for r in sw]
    assert [data.switches[k] for k in (0, len(sw) - 1)] == [tuple(sw[0]), tuple(sw[-1])]
    assert data.counts() == LibraryData._load(LibraryFile.open(built), built, None).counts()
    assert 10**6 not in data.segments and "1" not in data.segments and data.segments.get(10**6) is None
    with pytest.raises(KeyError):
        data.segments[10**6]
    packed, _ = pack_records(segs, sw)  # packing what was read back gives the stored arrays again
    stored = Segments(packed)
    assert list(stored) == list(data.segments)


def _index_reference(library) -> tuple:
    """The node index as dicts: each distinct departure / arrival configuration (rounded to 1e-12, in the
    order first met) with its nodes and tangents, straight from the segments."""
    ends = library.endpoints
    dep: dict = {}
    arr: dict = {}
    row = 0
    for pid in range(len(library.primitives)):
        for seg in library.segments.get(pid, []):
            k, row = row, row + 1
            if seg.empty:
                continue
            u, v = (pid, float(seg.s[0])), (pid, float(seg.s[-1]))
            dep.setdefault(tuple(np.round(ends["q0"][k], 12).tolist()), []).append((u, ends["dq0"][k]))
            arr.setdefault(tuple(np.round(ends["q1"][k], 12).tolist()), []).append((u, v, ends["dq1"][k]))
    return dep, arr


def test_the_node_index_is_the_segments(built):
    data = LibraryData.open(built)
    index = NodeIndex.of(data)
    dep, arr = _index_reference(data)
    assert np.array_equal(index.dep_q, np.array(list(dep))) and np.array_equal(index.arr_q, np.array(list(arr)))
    ids = data.arrays.node_id
    for i, entries in enumerate(dep.values()):
        assert [n for n, _ in index.dep_nodes[i]] == [n for n, _ in entries]
        assert index.dep_ids[i].tolist() == [ids[n] for n, _ in entries]  # the switches' array form
        assert np.array_equal(index.dep_dq[i], np.array([t for _, t in entries]))
        for (_, unit), (_, t) in zip(index.dep_nodes[i], entries):
            assert np.allclose(unit, t / np.linalg.norm(t), rtol=0, atol=1e-15)
    for i, entries in enumerate(arr.values()):
        assert [e[:2] for e in index.arr_nodes[i]] == [e[:2] for e in entries]
        assert index.arr_ids[i].tolist() == [ids[e[1]] for e in entries]
        assert np.array_equal(index.arr_dq[i], np.array([e[2] for e in entries]))
    with pytest.raises(IndexError):
        index.dep_nodes[len(dep)]


def test_the_nearest_configurations_are_scipys(built):
    """The attachment's k nearest library configurations (a compiled scan, planners/attach.py ``_nearest``)
    are scipy's cKDTree's, in its order, on the library's configurations and on random ones with ties."""
    from scipy.spatial import cKDTree

    from planners.attach import _nearest

    index = NodeIndex.of(LibraryData.open(built))
    rng = np.random.default_rng(3)
    grid = rng.integers(0, 3, size=(200, 7)).astype(float)  # many equal distances
    for Q in (index.dep_q, index.arr_q, rng.normal(size=(500, 7)), grid):
        tree = cKDTree(Q)
        for q in [*Q[:5], *rng.normal(size=(20, 7))]:
            for k in (1, 6, 20):
                m = min(k, len(Q))
                d, ref = (np.atleast_1d(x) for x in tree.query(q, min(m + 1, len(Q))))  # one more: ties past k
                got = _nearest(Q, q, k)
                np.testing.assert_allclose(np.linalg.norm(Q[got] - q, axis=1), d[:m], rtol=0, atol=1e-12)
                if np.all(np.diff(d) > 1e-12):  # no ties: the same rows
                    assert got == ref[:m].tolist()
    assert _nearest(index.dep_q, index.dep_q[0], 0) == [] and len(_nearest(index.dep_q[:3], index.dep_q[0], 6)) == 3


def _in_a_fresh_process(code: str, *args: str) -> list[str]:
    """The lines ``python -c code *args`` prints, run from the checkout; it must exit 0."""
    env = {**os.environ, "PYTHONPATH": ROOT}
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.split("\n")


def test_an_open_loads_no_networkx_and_no_scipy(built):
    """``Library.open`` reads what queries need and nothing more: NetworkX (``lib.graph``) and scipy (the k-d
    trees, the build's graphs) are loaded by the warm-up or the first query, not by the open (tested in a
    fresh process, by what is loaded)."""
    code = (
        "import sys, pathgraph as pg; lib = pg.Library.open(sys.argv[1], warm=False); "
        "print(sorted(m for m in ('networkx', 'scipy.sparse', 'scipy.spatial') if m in sys.modules)); "
        "lib.graph; print('networkx' in sys.modules)"
    )
    assert _in_a_fresh_process(code, built)[:2] == ["[]", "True"]


def test_a_library_query_imports_no_scipy(built):
    """A fresh process's library queries — around an obstacle (the attachment's nearest configurations, the
    route drawn tight as a spline, its arc length, the verifier's hulls) and the fallback's — import no scipy
    package beyond its top (scipy's array-API layer alone cost ~0.3 s), and numba's BLAS and LAPACK work through
    scipy's two Cython modules that pathgraph/_blas.py registers (numba's own matmul and solve, compiled there),
    which a later ``import scipy.linalg`` uses as they are."""
    code = (
        "import sys, numpy as np, pathgraph as pg, numba; from planners.fallback import arc_length; "
        "lib = pg.Library.open(sys.argv[1], warm=False); "
        "start = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785]); goal = start + 0.3; "
        "box = pg.Scene([pg.Obstacle('post', 'box', [0.1, 0.1, 0.1], [0.0, 0.7, 0.05])]); "
        "plans = [lib.plan(start, goal, box, direct=False, fallback=False), lib.plan(start, goal, box)]; "
        "spline = pg.SplinePath(np.array([start, start + 0.1, goal])); "
        "print(plans[1].ok and plans[1].certificate.passed, arc_length(spline) > 0, spline(0.5).shape); "
        "print(sorted(m for m in sys.modules if m.startswith('scipy.') and m.count('.') == 1 "
        "and not m.startswith(('scipy._', 'scipy.version')))); "
        "print(sorted(m for m in sys.modules if m.startswith('scipy.linalg'))); "
        "f = numba.njit(lambda a, b: np.linalg.solve(a @ a.T + np.eye(3), b)); "
        "A, b = np.arange(9.0).reshape(3, 3), np.ones(3); "
        "print(bool(np.allclose(f(A, b), np.linalg.solve(A @ A.T + np.eye(3), b)))); "
        "import scipy.linalg; from scipy.linalg import cython_blas; "  # a later ordinary import: one copy
        "print(cython_blas is sys.modules['scipy.linalg.cython_blas'], scipy.linalg.solve(2 * np.eye(2), b[:2]))"
    )
    lines = _in_a_fresh_process(code, built)
    assert lines[0] == "True True (7,)", lines
    assert lines[1] == "[]", lines  # no scipy.linalg, .spatial, .interpolate, .special, .sparse
    assert lines[2] == "['scipy.linalg.cython_blas', 'scipy.linalg.cython_lapack']" and lines[3] == "True", lines
    assert lines[4] == "True [0.5 0.5]", lines


def test_kernels_cached_says_whether_numba_must_compile(built, tmp_path):
    """The CLI compiles its query's kernels first only where numba's cache misses one: after they are compiled
    here, every one is cached; in a fresh process whose numba cache folder is empty, none is."""
    from planners.warmup import kernels_cached, warm_kernels

    lib = pg.Library.open(built, warm=False)
    warm_kernels(lib.planner)
    assert kernels_cached(lib.planner)
    code = (
        "import sys, pathgraph as pg; from planners.warmup import kernels_cached; "
        "print(kernels_cached(pg.Library.open(sys.argv[1], warm=False).planner))"
    )
    env = {**os.environ, "PYTHONPATH": ROOT, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code, built], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]


@pytest.mark.slow
def test_after_warm_kernels_a_query_compiles_nothing(built, tmp_path):
    """On an empty numba cache (a first run after an install), ``warm_kernels`` compiles what a library query
    runs, so the query after it writes no new kernel to the cache (none was compiled within its budget) and
    the cache then counts as filled (a fresh process, ~1.5 min of compiling)."""
    code = """
import os, sys, numpy as np, pathgraph as pg
from planners.warmup import kernels_cached, warm_kernels
lib = pg.Library.open(sys.argv[1], warm=False)
warm_kernels(lib.planner)
files = lambda: {os.path.join(r, f) for r, _, fs in os.walk(os.environ["NUMBA_CACHE_DIR"]) for f in fs}
before = files()
mid = 0.5 * (lib.robot.position_lower + lib.robot.position_upper)
far = int(np.argmax(np.linalg.norm(lib.node_q - lib.node_q[0], axis=1)))
a, b = (q + 0.05 * np.sign(mid - q) for q in (lib.node_q[0], lib.node_q[far]))  # off the library: attached
plan = lib.plan(a, b, prefer_direct=False, direct=False)
print(plan.ok, plan.method, sorted(os.path.basename(f) for f in files() - before), kernels_cached(lib.planner))
"""
    env = {**os.environ, "PYTHONPATH": ROOT, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code, built], capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "library", "[]", "True"], out.stdout


def test_queries_wait_for_the_warm_up_and_their_budget_starts_after(built):
    lib = pg.Library.open(built, warm=False)
    assert lib.ready(0.0)  # nothing to wait for
    a, b = lib.node_q[0], lib.node_q[-1]
    plan = lib.plan(a, b, prefer_direct=False, direct=False)
    assert "warm" not in plan.timings
    warm = pg.Library.open(built)  # warm-up on a background thread
    early = warm.plan(a, b, prefer_direct=False, direct=False, timeout=5.0)
    assert warm.planner._warmed.is_set()  # what a query waits for; the fallback's part may still run
    assert warm.ready(60.0) and warm.ready(0.0)
    assert early.ok == plan.ok and early.duration == pytest.approx(plan.duration, abs=1e-12)
    if "warm" in early.timings:  # it waited: the wait is a stage of its own, inside the total
        parts = sum(v for k, v in early.timings.items() if k != "total")
        assert early.timings["warm"] > 0 and parts == pytest.approx(early.timings["total"], rel=1e-9, abs=1e-9)
    with pytest.raises(pg.InputError, match="warm must be True or False"):
        pg.Library.open(built, warm="yes")


def test_the_warm_up_query_plans(built):
    from planners.warmup import warm_query

    lib = pg.Library.open(built, warm=False)
    assert warm_query(lib.planner)


def test_the_planning_processes_are_forks_of_the_preloaded_library(built):
    """``PlanningPool`` forks its processes from a forkserver that opened and warmed the library once
    (faces/preload.py): each process reports the preloaded library, plans on it, and a pool of a Robot
    object (not JSON: nothing to preload) opens its own. In a fresh process: a forkserver preloads once."""
    code = (
        "import sys, numpy as np, pathgraph as pg\n"
        "from pathgraph.faces.pool import PlanningPool\n"
        "pool = PlanningPool(sys.argv[1], processes=2)\n"
        "print([p.state['preloaded'] for p in pool._procs])\n"
        "lib = pg.Library.open(sys.argv[1], warm=False)\n"
        "body = {'start': lib.node_q[0].tolist(), 'goal': lib.node_q[-1].tolist(), 'scene': None}\n"
        "job = pool.submit('plan', None, {**body, 'dt': 0.01, 'profile': None}, 30.0)\n"
        "print(job.future.result(60)[0])\n"
        "pool.close()\n"
        "other = PlanningPool(sys.argv[1], robot=lib.robot, processes=1)\n"
        "print([p.state['preloaded'] for p in other._procs]); other.close()\n"
    )
    assert _in_a_fresh_process(code, built)[:3] == ["[True, True]", "200", "[False]"]


# ------------------------------------------------------------------------------------------ mesh files
def _obj_files() -> list[str]:
    here = glob.glob(str(shared_path("data", "**", "*.obj")), recursive=True)
    import example_robot_data

    erd = os.path.dirname(example_robot_data.__file__)
    return sorted(set(here + glob.glob(os.path.join(erd, "..", "**", "*.obj"), recursive=True)))[:40]


def _line_by_line(path, monkeypatch) -> tuple:
    with monkeypatch.context() as m:
        m.setattr(meshes, "_read_obj_triangles", lambda text: None)
        return meshes._read_obj(path)


def test_the_one_pass_obj_reader_gives_the_line_readers_arrays(tmp_path, monkeypatch):
    files = _obj_files()
    for f in files:
        fast = meshes._read_obj_triangles(open(f).read())
        slow = _line_by_line(f, monkeypatch)
        if fast is not None:
            assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1]), f
    assert any(meshes._read_obj_triangles(open(f).read()) is not None for f in files)
    # what it leaves to the line reader: every case that reader treats in its own way
    cases = {
        "indented": "v 0 0 0\n  v 1 0 0\nv 0 1 0\nf 1 2 3\n",
        "quad": "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n",
        "negative": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n",
        "comment": "v 0 0 0 # corner\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        "continued": "v 0 0 \\\n0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        "four coordinates": "v 0 0 0 1\nv 1 0 0 1\nv 0 1 0 1\nf 1 2 3\n",
        "tabs": "v\t0 0 0\nv 1 0 0\nv 0 1 0\nf\t1/1 2/2 3/3\n",
    }
    for name, text in cases.items():
        path = tmp_path / f"{name.replace(' ', '-')}.obj"
        path.write_text(text)
        got = meshes._read_obj(str(path))
        slow = _line_by_line(str(path), monkeypatch)
        assert np.array_equal(got[0], slow[0]) and np.array_equal(got[1], slow[1]), name
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")  # beyond the vertices: the line reader says so
    with pytest.raises(pg.RobotError, match="beyond the 3 vertices"):
        meshes.read_mesh(str(bad))


def test_a_mesh_file_is_read_once_until_it_changes(tmp_path):
    path = tmp_path / "t.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    first = meshes.read_mesh(str(path))
    assert meshes.read_mesh(str(path)) is first
    time.sleep(0.01)
    path.write_text("v 0 0 0\nv 2 0 0\nv 0 2 0\nf 1 2 3\n")  # changed: read again
    again = meshes.read_mesh(str(path))
    assert again is not first and again.vertices[1, 0] == 2.0
    assert not again.vertices.flags.writeable


def test_near_rows_match_a_kd_trees_answer():
    """The comparison of meshes' triangles (same_triangles) asks which rows lie within r of another set in
    every coordinate: against scipy's k-d tree (p = inf, strictly within), on rows with shared coordinates,
    rows in one plane (a first coordinate shared by all), and rows too far out for integer cells."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    for trial in range(90):
        m = int(rng.integers(1, 200))
        Y = rng.normal(size=(m, 9))
        if trial % 3 == 1:
            Y = np.round(Y, 1)
        if trial % 3 == 2:
            Y[:, 0] = 0.0
        X = np.concatenate([Y[: m // 2] + rng.normal(scale=1e-6, size=(m // 2, 9)), rng.normal(size=(m, 9))])
        r = float(rng.choice([1e-7, 1e-6, 1e-5, 0.2, 1.0]))
        for Q in (X, X * 1e13):
            d, _ = cKDTree(Y).query(Q, p=np.inf, distance_upper_bound=r)
            assert np.array_equal(meshes._Near(Y, r).has(Q), np.isfinite(d)), trial


def test_a_library_without_its_records_group_makes_it(built, tmp_path):
    path = str(tmp_path / "lib.db")
    shutil.copy(built, path)
    shutil.copytree(folder_of(built), folder_of(path))
    for e in os.listdir(folder_of(path)):
        if e.startswith("records-"):
            shutil.rmtree(os.path.join(folder_of(path), e))
    data = LibraryData.open(path)
    assert "records" in data.sidecar.made
    assert list(data.switches) == list(LibraryData.open(built).switches)
