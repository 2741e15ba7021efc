"""A primitive library loaded for planning: primitives, their segment data and the switch graph.

The file is the source of truth (docs/DESIGN.md, decision 7); the NetworkX graph is rebuilt from it on load.
Nodes are primitive endpoints ``(primitive, s)`` with s in {0.0, 1.0}; each edge holds one attribute
``edge``: a :class:`SegmentEdge` (a segment traversal ``(p, 0) -> (p, 1)``) or a :class:`SwitchEdge`
(a switch ``(a, 1) -> (b, 0)`` with ``ratio`` — ṡ_b = ratio · ṡ_a — and ``at_speed``).
"""

from __future__ import annotations

import copy
import functools
import os

import networkx as nx
import numpy as np

from pathgraph.library.graph import GraphArrays, SegmentEdge, SwitchEdge
from pathgraph.library.segment import SegmentData
from pathgraph.library.storage import LibraryFile, StorageError, stored_path


def library_info(path: str) -> dict:
    """What ``pathgraph info`` prints: robot, counts, switches by kind, completeness and digest."""
    lib = LibraryFile.open(path, require_complete=False)
    try:
        return _info(lib, path)
    finally:
        lib.close()


def stored_params(path: str) -> dict:
    """The build parameters a library file stores (``robot``, ``dof``, ``joint_names``, ...), read without
    loading its primitives or computing its digest: what a caller checks its input against before opening."""
    lib = LibraryFile.open(path, require_complete=False)
    try:
        return lib.meta("params")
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
            "digest": lib.digest(),
            "sweep": _sweep_info(lib),
            "joint_names": params.get("joint_names"),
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


#: A switch meets a segment end when their s agree to this (switch points are stored where segments split;
#: this absorbs round-off only).
SWITCH_SNAP = 1e-9


class LibraryData:
    """Immutable, shareable planning data (a pinocchio ``Model``-like object)."""

    def __init__(self, path, params, primitives, kinds, vertices, segments, switches, digest, sweep=None):
        self.path = str(path)
        self.params = params
        self.primitives = primitives  # pathgraph paths, by id
        self.kinds: list[str] = kinds  # "hermite" (edge), "chain", "user", "learned"
        self.vertex_of: list[tuple] = vertices  # (start, end) roadmap vertex, None for user
        self.segments: dict[int, list[SegmentData]] = segments  # per primitive, in order of s
        self.switches = switches  # [(a, b, s_a, s_b, ratio | None)]
        self.digest = digest
        self.sweep = sweep  # SweepIndex of primitives 0..sweep.n-1, or None
        self.graph = self._graph()

    @classmethod
    def open(cls, path, robot=None) -> "LibraryData":
        """Load a complete library (of ``robot``, if given: its identity must match)."""
        lib = LibraryFile.open(path, robot_identity=None if robot is None else robot.identity())
        try:
            with lib.snapshot():  # one state of the file, even while a learn commits
                return cls._load(lib, path)
        finally:
            lib.close()

    @classmethod
    def _load(cls, lib: LibraryFile, path) -> "LibraryData":
        params = lib.meta("params")
        prims, kinds, verts = [], [], []
        for row in lib.read_primitives():
            prims.append(stored_path(row.kind, row.params))
            kinds.append(row.kind)
            verts.append((row.start_vertex, row.end_vertex))
        segs: dict[int, list[SegmentData]] = {}
        for r in lib.read_segments():
            segs.setdefault(r.primitive, []).append(
                SegmentData(r.s, r.rest_lo, r.rest_hi, r.any_lo, r.any_hi, r.x0, r.lo_map, r.hi_map, r.empty)
            )
        sw = lib.read_switches()
        from pathgraph.library.sweep import load_index

        geometry = (params.get("collision_geometry") or {}).get("digest")
        index = load_index(lib, params.get("robot_identity"), params.get("resolution"), geometry)
        if index is not None and index.n > len(prims):
            index = None
        return cls(path, params, prims, kinds, verts, segs, sw, lib.digest(), index)

    @functools.cached_property
    def arrays(self) -> GraphArrays:
        """The switch graph's array form (CSR; library/graph.py), built on first use."""
        return GraphArrays.of(self.graph)

    @property
    def learned(self) -> int:
        """How many primitives were learned from answers (kind "learned", planners/experience.py)."""
        return self.kinds.count("learned")

    def counts(self) -> dict:
        """The counts ``library_info`` reads from the file, of the data loaded (and learned since)."""
        at = sum(r is not None for *_, r in self.switches)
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
        return LibraryData(
            self.path,
            self.params,
            [*self.primitives, *paths],
            [*self.kinds, *["learned"] * len(paths)],
            [*self.vertex_of, *[(None, None)] * len(paths)],
            segs,
            sw,
            digest,
            self.sweep,
        )  # learned primitives are uncertain to the index

    def with_sweep(self, sweep) -> "LibraryData":
        """The same data with the swept-volume index ``sweep`` (the graph is shared, not rebuilt)."""
        out = copy.copy(self)
        out.sweep = sweep
        return out

    def _graph(self) -> nx.DiGraph:
        g = nx.DiGraph(robot=self.params["robot"], digest=self.digest)
        for pid, path in enumerate(self.primitives):
            for seg in self.segments.get(pid, []):
                a, b = (pid, float(seg.s[0])), (pid, float(seg.s[-1]))
                g.add_node(a, q=path(seg.s[0]), vertex=self.vertex_of[pid][0] if seg.s[0] == 0.0 else None)
                g.add_node(b, q=path(seg.s[-1]), vertex=self.vertex_of[pid][1] if seg.s[-1] == 1.0 else None)
                g.add_edge(a, b, edge=SegmentEdge(pid, seg))
        ends = {
            pid: np.array(sorted({float(x) for seg in segs for x in (seg.s[0], seg.s[-1])}))
            for pid, segs in self.segments.items()
        }

        def node(pid, s):  # the segment end a switch meets (round-off of its s); None if none
            e = ends.get(pid)
            if e is None or e.size == 0:
                return None
            k = int(np.argmin(np.abs(e - s)))
            return (pid, float(e[k])) if abs(e[k] - s) <= SWITCH_SNAP else None

        for a, b, s_a, s_b, ratio in self.switches:
            u, v = node(a, float(s_a)), node(b, float(s_b))
            if u is not None and v is not None:
                g.add_edge(u, v, edge=SwitchEdge(ratio))
        return g

    def __repr__(self) -> str:
        at = sum(r is not None for *_, r in self.switches)
        return (
            f"Library({self.params['robot']!r}, {len(self.primitives)} primitives, "
            f"{at} at-speed / {len(self.switches) - at} stop-only switches)"
        )
