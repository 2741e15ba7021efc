"""A primitive library loaded for planning: primitives, their segment data and the switch graph.

The file is the source of truth (docs/DESIGN.md, decision 7); the NetworkX graph is rebuilt from it on load.
Nodes are primitive endpoints ``(primitive, s)`` with s in {0.0, 1.0}; each edge holds one attribute
``edge``: a :class:`SegmentEdge` (a segment traversal ``(p, 0) -> (p, 1)``) or a :class:`SwitchEdge`
(a switch ``(a, 1) -> (b, 0)`` with ``ratio`` — ṡ_b = ratio · ṡ_a — and ``at_speed``).
"""

from __future__ import annotations

import copy
import functools
import logging
import os
import sqlite3
import threading
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from pathgraph.library.graph import GraphArrays, SegmentEdge, SwitchEdge
from pathgraph.library.segment import SegmentData, segment_time_bound
from pathgraph.library.sidecar import Sidecar, code_key, group_key
from pathgraph.library.storage import LibraryFile, StorageError, stored_path

if TYPE_CHECKING:
    import networkx as nx

log = logging.getLogger("pathgraph.sidecar")


def library_info(path: str, verify: bool = False) -> dict:
    """What ``pathgraph info`` prints: robot, counts, switches by kind, completeness and digest (the stored one;
    ``verify``: recomputed from the contents and compared, a StorageError if they differ)."""
    lib = LibraryFile.open(path, require_complete=False)
    try:
        info = _info(lib, path)
        if verify:
            with lib.snapshot():
                computed, stored = lib.digest(), lib._meta_raw("digest")
            if stored is not None and computed != stored:
                raise StorageError(
                    f"{path}: its contents give digest {computed[:16]}..., not the {stored[:16]}... it stores "
                    "(changed outside pathgraph?): rebuild it"
                )
            info["digest"], info["digest_verified"] = computed, True
        return info
    finally:
        lib.close()


def stored_params(path: str) -> dict:
    """The build parameters a library file stores (``robot``, ``dof``, ``joint_names``, ...), read without
    loading its primitives or computing its digest: what a caller checks its input against before opening.
    No integrity scan: the open that follows makes it (one scan, not two, per CLI command)."""
    lib = LibraryFile.open(path, require_complete=False, check=False)
    try:
        return lib.meta("params")
    except sqlite3.DatabaseError as exc:
        raise StorageError(f"{path} is not a pathgraph library or is corrupt/truncated ({exc})") from None
    finally:
        lib.close()


def _info(lib: LibraryFile, path) -> dict:
    with lib.snapshot():  # counts and digest of one state (a learn may commit meanwhile)
        params = lib.meta("params")
        counts = lib.counts()
        return {
            "path": str(path),
            "robot": params["robot"],
            "robot_identity": params["robot_identity"],
            "dof": params["dof"],
            "primitives": counts["primitives"],
            "requested": params["primitives"],
            "vertices": counts["vertices"],
            "chains": counts["chains"],
            "user_primitives": counts["user_primitives"],
            "learned": counts["learned"],
            "switches": counts["switches"],
            "complete": bool(lib.meta("complete")),
            "scene": params["scene"],
            "seed": params["seed"],
            "workcell": {
                "scenes": len(params.get("scenes") or ()),
                "tasks": (params.get("tasks") or {}).get("count", 0),
                "scene_digests": params.get("scenes") or [],
                "vertex_kinds": lib._meta_raw("vertex_kinds"),
            },
            "n_grid": params["n_grid"],
            "resolution": params["resolution"],
            "digest": lib.stored_digest(),
            "sweep": _sweep_info(lib),
            "joint_names": params.get("joint_names"),
            "ee_frame": params.get("ee_frame"),  # None in libraries stored before it was: the robot's last frame
            "limits": stored_limits(params),
            "collision_geometry": params.get("collision_geometry"),
        }


def check_collision_geometry(params: dict, robot, path) -> None:
    """Refuse a library built with collision geometry other than its robot's files give (a StorageError, one
    line): its stored digest (``params["collision_geometry"]``, Robot.collision_geometry) must be the robot's.
    A library built before the digest was stored was built with pinocchio's load of the meshes: it is refused
    where that load differs from the files (the robot rebuilt a geometry; pathgraph/geometry/meshes.py)."""
    current = robot.collision_geometry() if robot.collision_model is not None else None
    if current is None:
        return  # a robot without collision geometry: nothing to compare (the planner checks limits only)
    stored = params.get("collision_geometry")
    if stored is None:
        differ = current["rebuilt"]
    elif stored.get("digest") == current["digest"]:
        return
    else:
        have = {e.get("geometry"): e.get("digest") for e in stored.get("report") or ()}
        differ = []
        for e in robot.collision_report():  # name the files whose triangles differ, else say what does
            name = os.path.basename(e["file"]) if e.get("file") else e["geometry"]
            if have.get(e["geometry"]) != e.get("digest") and name not in differ:
                differ.append(name)
        differ = differ or ["placements or primitives"]
    if differ:
        raise StorageError(
            f"{path} was built with collision geometry that differs from its files ({', '.join(differ)}); rebuild it"
        )


def stored_limits(params: dict) -> dict:
    """The limits in force of a library's robot, per joint (None where it has none): ``torque_lower``,
    ``torque_upper``, ``velocity`` (None for a joint without one), ``acceleration``, ``jerk``, and the
    ``position_lower`` / ``position_upper`` stored (None in libraries stored before the limits were: the
    loader's). Libraries stored before the limits were had no acceleration or jerk limit."""
    bounds = params.get("torque_bounds")
    tl = params.get("torque_limit")
    lower, upper = (
        bounds
        if bounds is not None
        else ([-float(v) for v in tl], [float(v) for v in tl])
        if tl is not None
        else (None, None)
    )
    vel = params.get("velocity_limit")
    return {
        "torque_lower": lower,
        "torque_upper": upper,
        "velocity": None if vel is None else [None if v == float("inf") else float(v) for v in vel],
        "acceleration": params.get("acceleration_limit"),
        "jerk": params.get("jerk_limit"),
        "position_lower": params.get("position_lower"),
        "position_upper": params.get("position_upper"),
        "energy": params.get("energy_limit"),
        "ee_speed": params.get("ee_speed_limit"),
    }


def _sweep_info(lib: LibraryFile) -> dict | None:
    """The stored swept-volume index in brief: primitives covered, bytes per primitive, parameters."""
    meta = lib.sweep_meta()
    if not meta:
        return None
    n, size = lib.sweep_size()
    return {
        "complete": bool(meta.get("complete")),
        "primitives": int(n),
        "bytes_per_primitive": round(size / n, 1) if n else 0.0,
        "voxel": meta["params"]["voxel"],
        "inner_voxel": meta["params"]["inner_voxel"],
    }


#: The modules whose code the segment endpoints derive from (the sidecar group's key hashes their source).
_ENDPOINTS_CODE = (
    "pathgraph.library.data",
    "pathgraph.library.segment",
    "pathgraph.library.storage",
    "pathgraph.geometry.path",
    "pathgraph.library.sidecar",
)


def endpoints_key(digest: str) -> str:
    """The sidecar key of a library's segment endpoints (its digest and the code that derives them)."""
    return group_key(digest, code_key(*_ENDPOINTS_CODE))


def records_key(digest: str) -> str:
    """The sidecar key of a library's segments and switches as arrays (:func:`pack_records`)."""
    return group_key("records", digest, code_key(*_ENDPOINTS_CODE))


def read_records(lib: LibraryFile) -> tuple[dict[int, list[SegmentData]], list]:
    """The segments ({primitive id: [SegmentData]}, in order of s) and switches of a library file."""
    segs: dict[int, list[SegmentData]] = {}
    for r in lib.read_segments():
        segs.setdefault(r.primitive, []).append(
            SegmentData(r.s, r.rest_lo, r.rest_hi, r.any_lo, r.any_hi, r.x0, r.lo_map, r.hi_map, r.empty)
        )
    return segs, lib.read_switches()


def graph_key(digest: str) -> str:
    """The sidecar key of a library's graph arrays (its digest and the code that derives them)."""
    return group_key("graph", digest, code_key(*_ENDPOINTS_CODE, "pathgraph.library.graph"))


def load_spheres(robot, sidecar: Sidecar) -> None:
    """Give ``robot`` its sphere model (Robot.spheres) from a library's ``sidecar``, where it is stored by the
    robot's identity and collision-geometry digest (made from the robot there once), and its pair tables'
    proven blocks (:func:`load_pair_tables`)."""
    if robot.collision_model is None:
        return
    if "spheres" in robot.__dict__["_derived"] and not sidecar.writable:  # its model made here already
        load_pair_tables(robot, sidecar)
        return
    from pathgraph.geometry.spheres import SphereModel

    geometry = robot.collision_geometry()["digest"]
    key = group_key(
        robot.identity(),
        geometry,
        code_key("pathgraph.geometry.spheres", "pathgraph.geometry.meshes", "pathgraph.library.sidecar"),
    )
    arrays, meta = sidecar.group("spheres", key, lambda: robot.spheres.to_arrays())
    robot.use_spheres(SphereModel.from_arrays(arrays, meta, robot))
    load_pair_tables(robot, sidecar)


#: The code the pair tables' proven cells derive from (beside the sphere model's).
_PAIRS_CODE = (
    "pathgraph.geometry.pair_table",
    "pathgraph.geometry.narrowphase",
    "pathgraph.geometry.sphere_kernels",
    "pathgraph.geometry.sphere_checker",
    "pathgraph.geometry.spheres",
    "pathgraph.geometry.meshes",
    "pathgraph.library.sidecar",
)


def load_pair_tables(robot, sidecar: Sidecar) -> None:
    """Give ``robot``'s self-collision pair tables (pathgraph/geometry/pair_table.py) their proven blocks from
    ``sidecar``, stored by the robot's identity, collision geometry and link pairs: made there (~1.7 s for
    the MotionBenchMaker Panda) only where the sidecar is writable; otherwise a query's warm-up proves them
    in the background (planners/warmup.py), as before the sidecar held them."""
    from pathgraph.geometry import pair_table
    from pathgraph.geometry.sphere_checker import SphereChecker

    checker = SphereChecker(robot)
    if checker.pair_table.links.shape[0] == 0:
        return
    key = group_key(
        "pairs",
        robot.identity(),
        robot.collision_geometry()["digest"],
        checker._link_pairs.tolist(),
        code_key(*_PAIRS_CODE),
    )
    if sidecar.writable:
        got = sidecar.group("pairs", key, lambda: ({"state": pair_table.prefilled(robot, checker)}, {}))
    else:
        got = sidecar.get("pairs", key)
        if got is None:
            why = "sidecar group 'pairs' absent: the pair tables are proven in the background"
            log.info("%s: %s", sidecar.library_path, why)
            return
    pair_table.adopt(robot, checker, np.asarray(got[0]["state"]))


def write_sidecar(path, robot) -> LibraryData:
    """Open the library at ``path`` writable and store every derived array its sidecar lacks (the build does
    this as it completes); returns the data opened."""
    data = LibraryData.open(path, robot, writable=True)
    load_spheres(robot, Sidecar(path, writable=True))
    return data


def segment_endpoints(primitives, segments: dict, only: set | None = None) -> dict[str, np.ndarray]:
    """Each segment's first and last configuration and tangent, ``q0``, ``q1``, ``dq0``, ``dq1`` (S, dof), and
    its time bound ``bound`` (S,) (segment_time_bound), rows in the order of primitive id, then s: what the
    switch graph's nodes, its array form and the attachment index read.
    ``only``: of these primitives alone (their ids, in order, also under ``"pids"``, a set)."""
    q0, q1, d0, d1, bound = [], [], [], [], []
    for pid in range(len(primitives)) if only is None else sorted(only):
        parts = segments.get(pid, [])
        if not parts:
            continue
        bound.extend(segment_time_bound(seg) for seg in parts)
        path = primitives[pid]
        s0 = np.array([float(seg.s[0]) for seg in parts])
        s1 = np.array([float(seg.s[-1]) for seg in parts])
        for s, q, d in ((s0, q0, d0), (s1, q1, d1)):
            for k in range(s.size):  # one configuration per call: the same floats as path(s) everywhere else
                q.append(path(s[k]))
                d.append(path(s[k], 1))
    dof = q0[0].size if q0 else 0
    out = {
        k: np.array(v, dtype=float).reshape(len(v), dof) for k, v in (("q0", q0), ("q1", q1), ("dq0", d0), ("dq1", d1))
    }
    out["bound"] = np.array(bound, dtype=float)
    if only is not None:
        out["pids"] = set(only)
    return out


#: A switch meets a segment end when their s agree to this (switch points are stored where segments split;
#: this absorbs round-off only).
SWITCH_SNAP = 1e-9


class Primitives(Sequence):
    """A library's primitive paths by id, each made from its stored row when first read (a query reads a few
    of thousands); ``list(...)`` or iteration makes every one."""

    def __init__(self, rows: list[tuple[str, bytes]]):
        self._rows = rows  # (kind, params) as stored (storage.stored_path)
        self._paths: list = [None] * len(rows)

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        path = self._paths[i]
        if path is None:
            path = self._paths[i] = stored_path(*self._rows[i])
        return path

    def plus(self, paths) -> "Primitives":
        """These primitives followed by ``paths`` (made already), sharing what is made of these."""
        out = Primitives.__new__(Primitives)
        out._rows = [*self._rows, *[None] * len(paths)]
        out._paths = [*self._paths, *paths]
        return out


#: A segment's arrays on its grid, and its transfer map's: the columns of the sidecar's "records" group.
_GRID_FIELDS = ("s", "x_rest_lo", "x_rest_hi", "x_any_lo", "x_any_hi")
_MAP_FIELDS = ("x0", "L", "U")


def pack_records(segments: Mapping, switches) -> tuple[dict[str, np.ndarray], dict]:
    """A library's segments and switches as flat arrays, what the sidecar's "records" group holds (and
    :class:`Segments` / :class:`Switches` read back): per segment row (primitive id, then s) ``seg_pid``,
    ``empty`` and offsets ``grid_at`` / ``map_at`` into the concatenated grid and transfer-map columns; per
    switch ``sw_a``, ``sw_b``, ``sw_sa``, ``sw_sb``, ``sw_ratio`` (NaN: stop-only)."""
    rows = [(pid, seg) for pid in sorted(segments) for seg in segments[pid]]
    out: dict[str, np.ndarray] = {
        "seg_pid": np.array([pid for pid, _ in rows], dtype=np.int64),
        "empty": np.array([bool(seg.empty) for _, seg in rows], dtype=bool),
    }
    for fields_, at in ((_GRID_FIELDS, "grid_at"), (_MAP_FIELDS, "map_at")):
        sizes = [len(getattr(seg, fields_[0])) for _, seg in rows]
        out[at] = np.cumsum([0, *sizes]).astype(np.int64)
        for f in fields_:
            cols = [np.asarray(getattr(seg, f), dtype=float).reshape(-1) for _, seg in rows]
            out[f] = np.concatenate(cols) if cols else np.zeros(0)
    sw = list(switches)
    out["sw_a"] = np.array([r[0] for r in sw], dtype=np.int64)
    out["sw_b"] = np.array([r[1] for r in sw], dtype=np.int64)
    out["sw_sa"] = np.array([r[2] for r in sw], dtype=float)
    out["sw_sb"] = np.array([r[3] for r in sw], dtype=float)
    out["sw_ratio"] = np.array([np.nan if r[4] is None else float(r[4]) for r in sw], dtype=float)
    return out, {}


class Segments(Mapping):
    """A library's segment data by primitive id ({id: [SegmentData]}, as a dict of them reads) over the
    arrays of :func:`pack_records`: a primitive's list is made when first read (a query reads a few of
    thousands), its arrays copied out of the (memory-mapped) columns."""

    def __init__(self, a: dict):
        self._a = a
        pid = np.asarray(a["seg_pid"])
        self._keys, self._first = np.unique(pid, return_index=True)
        self._last = np.append(self._first[1:], pid.size)
        self._made: dict[int, list] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return int(self._keys.size)

    def __iter__(self):
        return iter(self._keys.tolist())

    def __contains__(self, pid) -> bool:
        return self._where(pid) is not None

    def _where(self, pid) -> int | None:
        if isinstance(pid, bool) or not isinstance(pid, (int, np.integer)):
            return None
        k = int(np.searchsorted(self._keys, pid))
        return k if k < self._keys.size and self._keys[k] == pid else None

    def __getitem__(self, pid) -> list:
        got = self._made.get(pid)
        if got is not None:
            return got
        k = self._where(pid)
        if k is None:
            raise KeyError(pid)
        a = self._a
        parts = []
        for r in range(int(self._first[k]), int(self._last[k])):
            g0, g1, m0, m1 = a["grid_at"][r], a["grid_at"][r + 1], a["map_at"][r], a["map_at"][r + 1]
            grid = [np.array(a[f][g0:g1]) for f in _GRID_FIELDS]
            tmap = [np.array(a[f][m0:m1]) for f in _MAP_FIELDS]
            parts.append(SegmentData(*grid, *tmap, bool(a["empty"][r])))
        with self._lock:  # one list per primitive (the graph's arrays locate rows by identity)
            return self._made.setdefault(int(pid), parts)


class Switches(Sequence):
    """A library's switches (a, b, s_a, s_b, ratio or None for stop-only) over the arrays of
    :func:`pack_records`, each tuple made when read."""

    def __init__(self, a: dict):
        self._a = a

    def __len__(self) -> int:
        return int(self._a["sw_a"].size)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        a, r = self._a, float(self._a["sw_ratio"][i])
        return (int(a["sw_a"][i]), int(a["sw_b"][i]), float(a["sw_sa"][i]), float(a["sw_sb"][i]), None if r != r else r)

    def __iter__(self):
        a = self._a
        cols = (a["sw_a"], a["sw_b"], a["sw_sa"], a["sw_sb"], a["sw_ratio"])
        for row in zip(*(c.tolist() for c in cols)):
            yield (*row[:4], None if row[4] != row[4] else row[4])

    def at_speed(self) -> int:
        return int(np.count_nonzero(~np.isnan(self._a["sw_ratio"])))


def _at_speed(switches) -> int:
    """How many of ``switches`` are at speed."""
    return switches.at_speed() if isinstance(switches, Switches) else sum(r[4] is not None for r in switches)


class LibraryData:
    """Immutable, shareable planning data (a pinocchio ``Model``-like object)."""

    sidecar: Sidecar | None = None  # the sidecar it was opened with (open), if any

    def __init__(
        self, path, params, primitives, kinds, vertices, segments, switches, digest, sweep=None, endpoints=None
    ):
        self.path = str(path)
        self.params = params
        self.primitives = primitives  # pathgraph paths, by id (a list, or Primitives made on first read)
        self.kinds: list[str] = kinds  # "hermite" (edge), "chain", "user", "learned"
        self.vertex_of: list[tuple] = vertices  # (start, end) roadmap vertex, None for user
        self.segments: dict[int, list[SegmentData]] = segments  # per primitive, in order of s
        self.switches = switches  # [(a, b, s_a, s_b, ratio | None)]
        self.digest = digest
        self.sweep = sweep  # SweepIndex of primitives 0..sweep.n-1, or None
        if endpoints is None:
            endpoints = segment_endpoints(self.primitives, self.segments)
        self.endpoints: dict[str, np.ndarray] = endpoints  # see segment_endpoints

    @classmethod
    def open(cls, path, robot=None, writable: bool = False) -> "LibraryData":
        """Load a complete library (of ``robot``, if given: its identity must match). Derived arrays come from
        the library's sidecar (pathgraph/library/sidecar.py) where it holds them; ``writable``: those it
        lacks are written to it (else kept in memory)."""
        lib = LibraryFile.open(path, robot_identity=None if robot is None else robot.identity())
        try:
            if writable and lib._meta_raw("digest") is None:  # a file written before the digest was stored
                with lib.transaction() as c:
                    lib.store_digest(c)
            with lib.snapshot():  # one state of the file, even while a learn commits
                sidecar = Sidecar(path, writable)
                data = cls._load(lib, path, sidecar)
                data.sidecar = sidecar  # which groups it read, which it made
                return data
        finally:
            lib.close()

    @classmethod
    def _load(cls, lib: LibraryFile, path, sidecar: Sidecar | None = None) -> "LibraryData":
        params = lib.meta("params")
        rows, kinds, verts = [], [], []
        for row in lib.read_primitives():
            rows.append((row.kind, row.params))
            kinds.append(row.kind)
            verts.append((row.start_vertex, row.end_vertex))
        prims = Primitives(rows)
        digest = lib.stored_digest()
        if sidecar is None:
            segs, sw = read_records(lib)
        else:  # the segments and switches as arrays (made from the file once), each read when first used
            stored, _ = sidecar.group("records", records_key(digest), lambda: pack_records(*read_records(lib)))
            segs, sw = Segments(stored), Switches(stored)
        from pathgraph.library.sweep import load_index

        geometry = (params.get("collision_geometry") or {}).get("digest")
        index = load_index(lib, params.get("robot_identity"), params.get("resolution"), geometry, sidecar, digest)
        if index is not None and index.n > len(prims):
            index = None
        endpoints = None
        if sidecar is not None:
            make = lambda: (segment_endpoints(prims, segs), {})  # noqa: E731
            endpoints = sidecar.group("endpoints", endpoints_key(digest), make)[0]
        data = cls(path, params, prims, kinds, verts, segs, sw, digest, index, endpoints)
        if sidecar is not None:  # the graph's array form and node configurations, as the search reads them
            stored, _ = sidecar.group("graph", graph_key(digest), data._graph_arrays)
            if "arrays" not in data.__dict__:  # read, not made here (making it leaves the made ones in place)
                data.__dict__["arrays"] = GraphArrays.from_arrays(stored, segs)
                data.__dict__["node_q"] = stored["node_q"]
        return data

    def _graph_arrays(self) -> tuple[dict, dict]:
        """(arrays, meta) of the sidecar's "graph" group: :attr:`arrays` and :attr:`node_q`."""
        return {**self.arrays.to_arrays(self.segments), "node_q": self.node_q}, {}

    def store_sidecar(self) -> None:
        """Write this data's derived arrays to its file's sidecar under its digest, as they are in memory: after
        a learn (Library.learn on a writable library) the sidecar is extended, not made again from the file."""
        side = Sidecar(self.path, writable=True)
        side.group("records", records_key(self.digest), lambda: pack_records(self.segments, self.switches))
        side.group("endpoints", endpoints_key(self.digest), lambda: (dict(self.endpoints), {}))
        side.group("graph", graph_key(self.digest), self._graph_arrays)
        if self.sweep is not None:
            from pathgraph.library.sweep import sweep_key

            key = sweep_key(self.digest, self.sweep.meta, self.sweep.n)
            side.group("sweep", key, lambda: (self.sweep.to_arrays(), {}))

    @functools.cached_property
    def arrays(self) -> GraphArrays:
        """The switch graph's array form (CSR; library/graph.py), built on first use without the NetworkX graph
        (equal to ``GraphArrays.of(graph)``); the segments' time bounds are the endpoints' (``bound``:
        segment_time_bound of each, made once, stored in the sidecar)."""
        st = self._structure
        ratio = (
            np.array([np.nan if r[4] is None else float(r[4]) for r in self.switches])[st["sw"]]
            if st["sw"].size
            else np.zeros(0)
        )
        return GraphArrays.build(
            st["nodes"], st["seg_u"], st["seg_v"], st["seg_pid"], st["segs"], self.endpoints["bound"],
            st["sw_u"], st["sw_v"], ratio,
        )  # fmt: skip

    @property
    def learned(self) -> int:
        """How many primitives were learned from answers (kind "learned", planners/experience.py)."""
        return self.kinds.count("learned")

    def counts(self) -> dict:
        """The counts ``library_info`` reads from the file, of the data loaded (and learned since)."""
        at = _at_speed(self.switches)
        return {
            "primitives": len(self.primitives),
            "chains": self.kinds.count("chain"),
            "user_primitives": self.kinds.count("user"),
            "learned": self.kinds.count("learned"),
            "switches": {"at_speed": at, "stop_only": len(self.switches) - at},
        }

    def with_learned(self, paths, segments: dict, switches, digest: str) -> "LibraryData":
        """A new LibraryData: this one plus learned primitives ``paths`` (ids from len(primitives) on),
        ``segments`` {id: [SegmentData]} (replacing those of any id named), more ``switches``."""
        segs = dict(self.segments)
        segs.update(segments)
        sw = sorted(
            {tuple(r[:4]): tuple(r) for r in [*switches, *self.switches]}.values(),  # the file's kept
            key=lambda r: r[:4],
        )
        prims = self.primitives
        prims = prims.plus(paths) if isinstance(prims, Primitives) else [*prims, *paths]
        # the endpoints of the primitives whose segments are unchanged are kept, the others' made
        n_old = len(self.primitives)
        old, rows = self.endpoints, np.cumsum([0] + [len(self.segments.get(p, [])) for p in range(n_old)])
        fresh = segment_endpoints(prims, segs, only=set(segments) | set(range(n_old, len(prims))))
        parts, k = {name: [] for name in old}, 0
        for pid in range(len(prims)):
            made = pid in fresh["pids"]
            n = len(segs.get(pid, [])) if made else 0
            for name in old:
                parts[name].append(fresh[name][k : k + n] if made else old[name][rows[pid] : rows[pid + 1]])
            k += n
        endpoints = {name: np.concatenate(parts[name]) if parts[name] else old[name] for name in old}
        return LibraryData(
            self.path,
            self.params,
            prims,
            [*self.kinds, *["learned"] * len(paths)],
            [*self.vertex_of, *[(None, None)] * len(paths)],
            segs,
            sw,
            digest,
            self.sweep,
            endpoints,
        )  # learned primitives are uncertain to the index

    def with_sweep(self, sweep) -> "LibraryData":
        """The same data with the swept-volume index ``sweep`` (the graph is shared, not rebuilt)."""
        out = copy.copy(self)
        out.sweep = sweep
        return out

    @functools.cached_property
    def _structure(self) -> dict:
        """The switch graph as plain arrays, what both its forms are made of: ``nodes`` (primitive, s) in the
        order they are first met (each segment's first end, then its last, in the order of primitive id, then
        s), each node's ``q`` (N, dof) and ``vertex`` (set last, as NetworkX's add_node does), the segments'
        ends ``seg_u``/``seg_v`` (node ids), and the switches met (``sw``: their indices into
        :attr:`switches`) with their ends ``sw_u``/``sw_v``."""
        q0, q1 = self.endpoints["q0"], self.endpoints["q1"]
        nodes, node_id, vertex, at = [], {}, [], []
        seg_u, seg_v, seg_pid, segs = [], [], [], []
        for pid in range(len(self.primitives)):  # nodes and edges in one order (the search's tie-breaks follow it)
            start, end = self.vertex_of[pid]
            for seg in self.segments.get(pid, []):
                s0, s1 = float(seg.s[0]), float(seg.s[-1])
                for n, vtx, row in (
                    ((pid, s0), start if s0 == 0.0 else None, 0),
                    ((pid, s1), end if s1 == 1.0 else None, 1),
                ):
                    k = node_id.get(n)
                    if k is None:
                        k = node_id[n] = len(nodes)
                        nodes.append(n)
                        vertex.append(vtx)
                        at.append(None)
                    vertex[k] = vtx
                    at[k] = (row, len(segs))  # its q: the last end that named it
                seg_u.append(node_id[pid, s0])
                seg_v.append(node_id[pid, s1])
                seg_pid.append(pid)
                segs.append(seg)
        dof = q0.shape[1] if q0.ndim == 2 else 0
        q = np.empty((len(nodes), dof))
        for k, (row, j) in enumerate(at):
            q[k] = q1[j] if row else q0[j]
        # the segment end each switch meets (round-off of its s), all at once: per primitive its sorted ends
        # in one array keyed 2 pid + s, the nearest of the two neighbours of each switch's key
        ends = [
            np.array(sorted({float(x) for seg in self.segments.get(p, []) for x in (seg.s[0], seg.s[-1])}))
            for p in range(len(self.primitives))
        ]
        E = np.concatenate([e.reshape(-1) for e in ends]) if ends else np.zeros(0)
        off = np.cumsum([0] + [e.size for e in ends])
        key = 2.0 * np.repeat(np.arange(len(ends)), np.diff(off)) + E

        def meet(pid: np.ndarray, s: np.ndarray):
            lo, hi = off[pid], off[pid + 1]
            at = np.searchsorted(key, 2.0 * pid + s)
            left, right = np.clip(at - 1, lo, hi - 1), np.clip(at, lo, hi - 1)
            k = np.where(np.abs(E[left] - s) <= np.abs(E[right] - s), left, right)  # argmin: the first of a tie
            return k, (hi > lo) & (np.abs(E[k] - s) <= SWITCH_SNAP)

        sw = np.zeros(0, dtype=np.int64)
        sw_u = sw_v = np.zeros(0, dtype=np.int64)
        if self.switches and E.size:
            a, b = (np.array([r[i] for r in self.switches], dtype=np.int64) for i in (0, 1))
            s_a, s_b = (np.array([r[i] for r in self.switches], dtype=float) for i in (2, 3))
            ku, oku = meet(a, s_a)
            kv, okv = meet(b, s_b)
            sw = np.flatnonzero(oku & okv)
            Es, A, B, KU, KV = E.tolist(), a.tolist(), b.tolist(), ku.tolist(), kv.tolist()
            sw_u = np.array([node_id[A[j], Es[KU[j]]] for j in sw.tolist()], dtype=np.int64)
            sw_v = np.array([node_id[B[j], Es[KV[j]]] for j in sw.tolist()], dtype=np.int64)
        return {
            "nodes": nodes,
            "q": q,
            "vertex": vertex,
            "seg_u": np.array(seg_u, dtype=np.int64),
            "seg_v": np.array(seg_v, dtype=np.int64),
            "seg_pid": np.array(seg_pid, dtype=np.int64),
            "segs": segs,
            "sw": sw,
            "sw_u": sw_u,
            "sw_v": sw_v,
        }

    @functools.cached_property
    def node_q(self) -> np.ndarray:
        """(N, dof) each node's configuration, rows aligned with ``arrays.nodes``."""
        return self._structure["q"]

    @functools.cached_property
    def graph(self) -> "nx.DiGraph":
        """The switch graph as a NetworkX DiGraph (the build's and the user's view), made on first use: no
        query needs it (they search :attr:`arrays`)."""
        st = self._structure
        import networkx as nx  # the user's view, made on first access: no query, and no open, loads NetworkX

        g = nx.DiGraph(robot=self.params["robot"], digest=self.digest)
        g.add_nodes_from((n, {"q": st["q"][k], "vertex": st["vertex"][k]}) for k, n in enumerate(st["nodes"]))
        nodes = st["nodes"]
        g.add_edges_from(
            (nodes[u], nodes[v], {"edge": SegmentEdge(pid, seg)})
            for u, v, pid, seg in zip(st["seg_u"].tolist(), st["seg_v"].tolist(), st["seg_pid"].tolist(), st["segs"])
        )
        g.add_edges_from(
            (nodes[u], nodes[v], {"edge": SwitchEdge(self.switches[j][4])})
            for u, v, j in zip(st["sw_u"].tolist(), st["sw_v"].tolist(), st["sw"].tolist())
        )
        return g

    def __repr__(self) -> str:
        at = _at_speed(self.switches)
        return (
            f"Library({self.params['robot']!r}, {len(self.primitives)} primitives, "
            f"{at} at-speed / {len(self.switches) - at} stop-only switches)"
        )
