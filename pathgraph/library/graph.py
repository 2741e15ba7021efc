"""The switch graph's vocabulary: primitive ids (a library id, or a primitive made for one query) and the
two kinds of edge, a segment traversal and a switch. The graph itself is a NetworkX DiGraph whose nodes are
primitive endpoints ``(primitive, s)`` and whose edges hold one attribute, ``edge`` (library/data.py builds
the library's, planners/attach.py a query's).

:class:`GraphArrays` is the graph's one array form (CSR), which the compiled label search runs on
(planners/labels.py): the NetworkX graph stays the build's and the user's view."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pathgraph.library.segment import SegmentData


@dataclass(frozen=True, slots=True)
class QueryPrimitive:
    """A primitive made for one query, not stored in the library: its ``role`` ("current", "direct",
    "direct-curve", "start", "start-line", "goal", "goal-line", "approach", "approach-in", "depart",
    "depart-out", "start-bridge", "fallback", "smoothed", ...), the library configuration or piece ``index`` it
    was made for, the approach ``retreat`` it leads to or from and a ``tag``; ``str()`` is its name in plans
    ("now-start-line-3", "approach1-4", "approach1-in", "depart0-out", "fallback-2")."""

    role: str
    index: int | None = None
    retreat: int | None = None
    tag: str = ""

    def __str__(self) -> str:
        head, dash, rest = self.role.partition("-")
        name = f"{self.tag}{head}{'' if self.retreat is None else self.retreat}{dash}{rest}"
        return name if self.index is None else f"{name}-{self.index}"


#: A primitive of a route: a library primitive's id, or one made for the query.
PrimitiveId = int | QueryPrimitive


def primitive_name(pid: PrimitiveId) -> int | str:
    """``pid`` as plans write it: the library id, or the query primitive's name."""
    return str(pid) if isinstance(pid, QueryPrimitive) else pid


@dataclass(frozen=True, slots=True, eq=False)
class SegmentEdge:
    """A segment of ``primitive`` traversed from its first to its last s, with its ``segment`` data."""

    primitive: PrimitiveId
    segment: SegmentData


@dataclass(frozen=True, slots=True)
class SwitchEdge:
    """A switch: ṡ_b = ``ratio`` · ṡ_a at speed (eqs. 12-13), or stop-only (``ratio`` None)."""

    ratio: float | None

    @property
    def at_speed(self) -> bool:
        return self.ratio is not None


@dataclass(frozen=True)
class SegmentTable:
    """Segments as arrays, one row each, for compiled searches: the primitive (an index into the table's
    owner's primitive list), the bounds of R_rest at the segment's first s (``rest_lo``, ``rest_hi``),
    ``empty``, the transfer map's ``n`` points ``x0``, ``L``, ``U`` (rows padded to the widest), the
    time bound and the segment's first and last s."""

    prim: np.ndarray  # (S,) int64
    rest_lo: np.ndarray  # (S,)
    rest_hi: np.ndarray
    empty: np.ndarray  # (S,) bool
    n: np.ndarray  # (S,) int64
    x0: np.ndarray  # (S, K)
    L: np.ndarray
    U: np.ndarray
    bound: np.ndarray  # (S,) the time bound (library/segment.py segment_time_bound)
    s0: np.ndarray
    s1: np.ndarray

    def __post_init__(self):  # read-only however made (stored ones are mapped read-only): one compiled signature
        for f in fields(self):
            getattr(self, f.name).setflags(write=False)

    @classmethod
    def of(cls, segments: list, prims, bounds) -> "SegmentTable":
        """The table of ``segments`` (SegmentData) of primitives ``prims`` (indices) with time ``bounds``."""
        S = len(segments)
        K = max([len(seg.x0) for seg in segments], default=1)
        x0, L, U = (np.zeros((S, K)) for _ in range(3))
        for r, seg in enumerate(segments):
            k = len(seg.x0)
            x0[r, :k], L[r, :k], U[r, :k] = seg.x0, seg.L, seg.U
        return cls(
            np.asarray(prims, dtype=np.int64).reshape(S),
            np.array([float(seg.x_rest_lo[0]) for seg in segments]).reshape(S),
            np.array([float(seg.x_rest_hi[0]) for seg in segments]).reshape(S),
            np.array([bool(seg.empty) for seg in segments], dtype=bool).reshape(S),
            np.array([len(seg.x0) for seg in segments], dtype=np.int64).reshape(S),
            x0,
            L,
            U,
            np.asarray(bounds, dtype=float).reshape(S),
            np.array([float(seg.s[0]) for seg in segments]).reshape(S),
            np.array([float(seg.s[-1]) for seg in segments]).reshape(S),
        )

    def columns(self) -> tuple:
        """The arrays the compiled search reads, in its order."""
        return (self.prim, self.rest_lo, self.rest_hi, self.empty, self.n, self.x0, self.L, self.U, self.bound)


@dataclass(frozen=True)
class GraphArrays:
    """A switch graph in CSR form: node ``k`` is ``nodes[k]``; its out-edges are ``indptr[k]:indptr[k+1]``
    in the graph's adjacency order, each to ``dst``, a segment (``seg`` its row in ``segments``) or a
    switch (``seg`` -1, ``ratio`` its ratio, NaN stop-only); primitive ``i`` is ``primitives[i]``."""

    nodes: list
    node_id: dict
    indptr: np.ndarray  # (N+1,) int64
    dst: np.ndarray  # (E,) int64
    seg: np.ndarray  # (E,) int64
    ratio: np.ndarray  # (E,) float
    primitives: list
    prim_id: dict
    segments: SegmentTable
    segment_data: list = None  # the SegmentData of each row of ``segments``

    def __post_init__(self):  # read-only however made, as SegmentTable's
        for a in (self.indptr, self.dst, self.seg, self.ratio):
            a.setflags(write=False)

    @classmethod
    def build(
        cls,
        nodes: list,
        seg_u: np.ndarray,
        seg_v: np.ndarray,
        seg_pid: np.ndarray,
        segs: list,
        seg_bound: np.ndarray,
        sw_u: np.ndarray,
        sw_v: np.ndarray,
        sw_ratio: np.ndarray,
    ) -> "GraphArrays":
        """The array form of the graph whose nodes are ``nodes`` (ids their positions) and whose edges were
        added in this order: segment ``k`` (``segs[k]`` of primitive ``seg_pid[k]``, time bound
        ``seg_bound[k]``) from node ``seg_u[k]`` to ``seg_v[k]``, then switch ``j`` from ``sw_u[j]`` to
        ``sw_v[j]`` (``sw_ratio[j]``, NaN stop-only). An edge added twice keeps its first place and its last
        data, as a NetworkX DiGraph's does: the arrays equal ``GraphArrays.of`` of that DiGraph, without it."""
        N, S = len(nodes), len(segs)
        u = np.concatenate([np.asarray(seg_u, np.int64), np.asarray(sw_u, np.int64)])
        v = np.concatenate([np.asarray(seg_v, np.int64), np.asarray(sw_v, np.int64)])
        key = u * max(N, 1) + v
        _, first = np.unique(key, return_index=True)  # an edge's place: where it was first added
        _, last_rev = np.unique(key[::-1], return_index=True)
        last = key.size - 1 - last_rev  # its data: the last addition's (both sorted by key, so aligned)
        order = np.lexsort((first, u[first]))  # per node, in the order its edges were first added
        pos, data = first[order], last[order]
        indptr = np.zeros(N + 1, dtype=np.int64)
        np.add.at(indptr, u[pos] + 1, 1)
        is_seg = data < S
        seg = np.full(data.size, -1, dtype=np.int64)
        seg[is_seg] = np.arange(int(is_seg.sum()))  # rows in the order the edges are met
        ratio = np.ones(data.size)
        ratio[~is_seg] = np.asarray(sw_ratio, dtype=float)[data[~is_seg] - S]
        rows = data[is_seg]
        pids = np.asarray(seg_pid, np.int64)[rows].tolist()
        prims, prim_id = [], {}
        for pid in pids:
            if pid not in prim_id:
                prim_id[pid] = len(prims)
                prims.append(pid)
        table_segs = [segs[k] for k in rows.tolist()]
        table = SegmentTable.of(table_segs, [prim_id[p] for p in pids], np.asarray(seg_bound, dtype=float)[rows])
        return cls(
            list(nodes), {n: k for k, n in enumerate(nodes)}, np.cumsum(indptr), v[pos], seg, ratio, prims, prim_id,
            table, table_segs,
        )  # fmt: skip

    @classmethod
    def of(cls, graph, bound=None) -> "GraphArrays":
        """The array form of a switch graph (NetworkX DiGraph, ``edge`` attributes); ``bound(u, v, segment)``
        gives a segment edge's time bound (default library/segment.py segment_time_bound)."""
        from pathgraph.library.segment import segment_time_bound

        nodes = list(graph.nodes)
        node_id = {n: k for k, n in enumerate(nodes)}
        adj = graph._adj  # networkx's adjacency dict, in insertion order
        indptr = np.zeros(len(nodes) + 1, dtype=np.int64)
        dst, seg, ratio = [], [], []
        prims: list = []
        prim_id: dict = {}
        segs, seg_prim, seg_bound, seg_row = [], [], [], {}
        for k, u in enumerate(nodes):
            for v, attrs in adj[u].items():
                e = attrs["edge"]
                dst.append(node_id[v])
                if isinstance(e, SegmentEdge):
                    row = seg_row.get(id(e))
                    if row is None:
                        i = prim_id.setdefault(e.primitive, len(prims))
                        if i == len(prims):
                            prims.append(e.primitive)
                        row = seg_row[id(e)] = len(segs)
                        segs.append(e.segment)
                        seg_prim.append(i)
                        seg_bound.append(segment_time_bound(e.segment) if bound is None else bound(u, v, e.segment))
                    seg.append(row)
                    ratio.append(1.0)
                else:
                    seg.append(-1)
                    ratio.append(np.nan if e.ratio is None else float(e.ratio))
            indptr[k + 1] = len(dst)
        return cls(
            nodes,
            node_id,
            indptr,
            np.array(dst, dtype=np.int64),
            np.array(seg, dtype=np.int64),
            np.array(ratio, dtype=float),
            prims,
            prim_id,
            SegmentTable.of(segs, seg_prim, seg_bound),
            segs,
        )

    #: The names of :meth:`to_arrays` besides the segment table's columns (``table_<column>``).
    ARRAYS = ("node_pid", "node_s", "indptr", "dst", "seg", "ratio", "prims", "row_k")

    def to_arrays(self, segments: dict) -> dict[str, np.ndarray]:
        """The arrays of a library's graph (its nodes (primitive id, s), primitives library ids): what the
        library's sidecar stores; ``segments`` (the library's, per primitive) locate each row's SegmentData."""
        where = {id(seg): k for parts in segments.values() for k, seg in enumerate(parts)}
        out = {
            "node_pid": np.array([n[0] for n in self.nodes], dtype=np.int64),
            "node_s": np.array([n[1] for n in self.nodes], dtype=float),
            "indptr": self.indptr,
            "dst": self.dst,
            "seg": self.seg,
            "ratio": self.ratio,
            "prims": np.array(self.primitives, dtype=np.int64),
            "row_k": np.array([where[id(seg)] for seg in self.segment_data], dtype=np.int64),
        }
        out.update({f"table_{f.name}": getattr(self.segments, f.name) for f in fields(SegmentTable)})
        return out

    @classmethod
    def from_arrays(cls, a: dict, segments: dict) -> "GraphArrays":
        """The graph of :meth:`to_arrays`' arrays (read-only, memory-mapped or not) over the library's
        ``segments``: the same nodes, CSR, primitives, table and SegmentData."""
        nodes = list(zip(a["node_pid"].tolist(), a["node_s"].tolist()))
        prims = a["prims"].tolist()
        table = SegmentTable(**{f.name: a[f"table_{f.name}"] for f in fields(SegmentTable)})
        data = SegmentRows(segments, a["prims"][a["table_prim"]], a["row_k"])
        return cls(
            nodes, {n: k for k, n in enumerate(nodes)}, a["indptr"], a["dst"], a["seg"], a["ratio"], prims,
            {p: i for i, p in enumerate(prims)}, table, data,
        )  # fmt: skip

    @property
    def max_degree(self) -> int:
        return int(np.diff(self.indptr).max(initial=0))

    @functools.cached_property
    def reverse(self) -> tuple:
        """The reversed CSR (indptr, tail, seg, ratio): each node's in-edges (built on first use)."""
        return reverse_csr(self.indptr, self.dst, self.seg, self.ratio)


class SegmentRows(Sequence):
    """The SegmentData of each row of a graph's segment table, ``segments[row_pid[r]][row_k[r]]``, looked up
    when read (a library's segments are made per primitive on first read: library/data.py Segments)."""

    def __init__(self, segments, row_pid: np.ndarray, row_k: np.ndarray):
        self._segments, self._pid, self._k = segments, row_pid, row_k

    def __len__(self) -> int:
        return int(self._pid.size)

    def __getitem__(self, r):
        if isinstance(r, slice):
            return [self[k] for k in range(*r.indices(len(self)))]
        return self._segments[int(self._pid[r])][int(self._k[r])]


def reverse_csr(indptr: np.ndarray, dst: np.ndarray, seg: np.ndarray, ratio: np.ndarray) -> tuple:
    """(indptr, tail, seg, ratio) of the in-edges of each node of a CSR (indptr, dst, seg, ratio)."""
    n = indptr.size - 1
    tail = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
    order = np.argsort(dst, kind="stable")
    rindptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(rindptr, dst + 1, 1)
    return np.cumsum(rindptr), tail[order], seg[order], ratio[order]
