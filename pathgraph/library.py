"""A primitive library loaded for planning: primitives, their segment data and the switch graph.

The file is the source of truth (DESIGN decision 7); the NetworkX graph is rebuilt from it on load.
Nodes are primitive endpoints ``(primitive, s)`` with s in {0.0, 1.0}; edges are segment traversals
``(p, 0) -> (p, 1)`` (attribute ``kind="segment"``) and switches ``(a, 1) -> (b, 0)`` (``kind="switch"``,
with ``ratio`` — ṡ_b = ratio · ṡ_a — and ``at_speed``).
"""
from __future__ import annotations

import networkx as nx
import numpy as np

from .path import HermitePath
from .segment import SegmentData
from .storage import LibraryFile, unblob


def library_info(path: str) -> dict:
    """What ``pathgraph info`` prints: robot, counts, switches by kind, completeness and digest."""
    lib = LibraryFile.open(path, require_complete=False)
    try:
        params = lib.meta("params")
        counts = lib.counts()
        return {"path": str(path), "robot": params["robot"], "robot_identity": params["robot_identity"],
                "dof": params["dof"], "primitives": counts["primitives"], "requested": params["primitives"],
                "vertices": counts["vertices"], "switches": counts["switches"],
                "complete": bool(lib.meta("complete")), "scene": params["scene"], "seed": params["seed"],
                "n_grid": params["n_grid"], "resolution": params["resolution"], "digest": lib.digest()}
    finally:
        lib.close()


class Library:
    """Immutable, shareable planning data (a pinocchio ``Model``-like object)."""

    def __init__(self, path, params, primitives, vertices, segments, switches, digest):
        self.path = str(path)
        self.params = params
        self.primitives: list[HermitePath] = primitives
        self.vertex_of: list[tuple[int, int]] = vertices          # (start vertex, end vertex) per primitive
        self.segments: list[SegmentData] = segments
        self.switches = switches                                   # [(a, b, ratio | None)]
        self.digest = digest
        self.graph = self._graph()

    @classmethod
    def open(cls, path, robot=None) -> "Library":
        """Load a complete library (of ``robot``, if given: its identity must match)."""
        lib = LibraryFile.open(path, robot_identity=None if robot is None else robot.identity())
        try:
            params = lib.meta("params")
            dof = params["dof"]
            prims, verts = [], []
            for _, a, b, p in lib.conn.execute("SELECT id, start_vertex, end_vertex, params FROM primitives ORDER BY id"):
                x = unblob(p).reshape(4, dof)
                prims.append(HermitePath(*x))
                verts.append((a, b))
            segs = [SegmentData(*(unblob(r[k]) for k in range(1, 8)), bool(r[8]))
                    for r in lib.conn.execute("SELECT * FROM segments ORDER BY primitive")]
            sw = [(a, b, r) for a, b, r in lib.conn.execute("SELECT a, b, ratio FROM switches ORDER BY a, b")]
            return cls(path, params, prims, verts, segs, sw, lib.digest())
        finally:
            lib.close()

    def _graph(self) -> nx.DiGraph:
        g = nx.DiGraph(robot=self.params["robot"], digest=self.digest)
        for pid, (path, seg) in enumerate(zip(self.primitives, self.segments)):
            g.add_node((pid, 0.0), q=path.q0, vertex=self.vertex_of[pid][0])
            g.add_node((pid, 1.0), q=path.q1, vertex=self.vertex_of[pid][1])
            g.add_edge((pid, 0.0), (pid, 1.0), kind="segment", primitive=pid, segment=seg)
        for a, b, ratio in self.switches:
            g.add_edge((a, 1.0), (b, 0.0), kind="switch", ratio=ratio, at_speed=ratio is not None)
        return g

    def __repr__(self) -> str:
        at = sum(r is not None for _, _, r in self.switches)
        return (f"Library({self.params['robot']!r}, {len(self.primitives)} primitives, "
                f"{at} at-speed / {len(self.switches) - at} stop-only switches)")
