"""The label search's compiled loop (numba) over the switch graph's array form, and its workspace.

planners/search.py says what a label is and how one is expanded (interval propagation along segments and
through switches, eqs. 12-13; dominance; admissible bounds); this module holds that loop once, in arrays:
the library's :class:`~pathgraph.library.graph.GraphArrays` (built once) beside a :class:`QueryArrays`
(the query's own nodes, edges and primitives, built per search), and a :class:`Workspace` (pinocchio's
``Data``: per thread, reused, grown when full) of labels, the heap and the dominance lists. The loop
returns to Python only for what needs it: a complete route (validated against the scene and timed
exactly by planners/search.py), a full workspace, or a batch of pops done (the deadline is Python's).

A label's route is its chain of parents; ``used`` (no primitive twice) and the blocked test walk it.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass

import numpy as np
from numba import njit

from pathgraph.library.graph import GraphArrays, SegmentEdge, SegmentTable, reverse_csr

# label columns: floats
F, COST, LO, HI, RATIO, STEP_RATIO = range(6)
# ints
TIE, NODE, PARENT, SEG, DEPTH, SWITCHED, STATE, LAST = range(8)
# state counters
N_LABELS, HEAP_N, N_KEPT, NEXT_TIE, EXPANDED, PRUNED, OUT = range(7)
# what the loop returns
COMPLETE, EMPTY, LIMIT, AGAIN, FULL = range(5)
# label states
OPEN, BOUND, TIMED = range(3)

#: pops per call of the compiled loop between the deadline checks in Python
POPS = 128
#: labels a thread's workspace keeps between searches (more are freed when the search ends)
TRIM = 1 << 18


@njit(cache=True, inline="always")
def _before(LF, LI, a, b) -> bool:
    """Label a comes off the heap before label b: by (f, tie), as heapq orders search.Label."""
    fa, fb = LF[a, F], LF[b, F]
    return fa < fb or (fa == fb and LI[a, TIE] < LI[b, TIE])


@njit(cache=True)
def heap_push(H, st, LF, LI, lab) -> None:
    i = st[HEAP_N]
    st[HEAP_N] = i + 1
    while i > 0:
        parent = (i - 1) >> 1
        if not _before(LF, LI, lab, H[parent]):
            break
        H[i] = H[parent]
        i = parent
    H[i] = lab


@njit(cache=True)
def _heap_pop(H, st, LF, LI) -> int:
    top = H[0]
    n = st[HEAP_N] - 1
    st[HEAP_N] = n
    if n == 0:
        return top
    last = H[n]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and _before(LF, LI, H[c + 1], H[c]):
            c += 1
        if not _before(LF, LI, H[c], last):
            break
        H[i] = H[c]
        i = c
    H[i] = last
    return top


@njit(cache=True)
def new_label(LF, LI, st, f, cost, node, lo, hi, ratio, step_ratio, parent, seg, depth, switched, state, last) -> int:
    lab = st[N_LABELS]
    st[N_LABELS] = lab + 1
    LF[lab, F], LF[lab, COST], LF[lab, LO], LF[lab, HI] = f, cost, lo, hi
    LF[lab, RATIO], LF[lab, STEP_RATIO] = ratio, step_ratio
    LI[lab, TIE] = st[NEXT_TIE]
    st[NEXT_TIE] += 1
    LI[lab, NODE], LI[lab, PARENT], LI[lab, SEG], LI[lab, DEPTH] = node, parent, seg, depth
    LI[lab, SWITCHED], LI[lab, STATE], LI[lab, LAST] = switched, state, last
    return lab


@njit(cache=True, inline="always")
def _prim(tb, tx, Sb, r) -> int:
    return tb[0][r] if r < Sb else tx[0][r - Sb]


@njit(cache=True)
def _transfer(t, r, lo, hi):
    """SegmentData.transfer on row r of table t: (ok, lo', hi')."""
    if t[3][r]:
        return False, 0.0, 0.0
    n = t[4][r]
    x0 = t[5][r, :n]
    tol = 1e-9 * max(1.0, x0[n - 1])
    if lo > x0[n - 1] + tol or hi < x0[0] - tol or lo > hi:
        return False, 0.0, 0.0
    lo = min(max(lo, x0[0]), x0[n - 1])
    hi = max(min(hi, x0[n - 1]), x0[0])
    return True, np.interp(lo, x0, t[6][r, :n]), np.interp(hi, x0, t[7][r, :n])


@njit(cache=True)
def _in_route(LI, tb, tx, Sb, lab, flags) -> bool:
    """Some step of label ``lab``'s route is of a primitive with ``flags`` set."""
    k = lab
    while k >= 0:
        r = LI[k, SEG]
        if r >= 0 and flags[_prim(tb, tx, Sb, r)]:
            return True
        k = LI[k, PARENT]
    return False


@njit(cache=True)
def _uses(LI, tb, tx, Sb, lab, pid) -> bool:
    k = lab
    while k >= 0:
        r = LI[k, SEG]
        if r >= 0 and _prim(tb, tx, Sb, r) == pid:
            return True
        k = LI[k, PARENT]
    return False


@njit(cache=True)
def _expand(gi, gd, gs, gr, u, lab, tb, tx, Sb, h, goal, glo, ghi, max_segments, blocked, LF, LI, H, st):
    """Push the labels of the out-edges of node u (in CSR ``gi, gd, gs, gr``) of label ``lab``."""
    lo, hi, cost = LF[lab, LO], LF[lab, HI], LF[lab, COST]
    switched = LI[lab, SWITCHED]
    at_rest = glo == 0.0 and ghi == 0.0
    for j in range(gi[u], gi[u + 1]):
        nxt, r = gd[j], gs[j]
        if r >= 0:
            t = tb if r < Sb else tx
            rr = r if r < Sb else r - Sb
            pid = t[0][rr]
            if t[3][rr] or blocked[pid]:
                continue
            if LI[lab, LAST] != pid and _uses(LI, tb, tx, Sb, lab, pid):
                continue
            depth = LI[lab, DEPTH] + 1
            if depth > max_segments:
                continue
            c = cost + t[8][rr]
            if nxt == goal:  # arrive in the goal interval
                if at_rest:
                    ok = lo <= t[2][rr] * (1 + 1e-9) + 1e-15 and hi >= t[1][rr] * (1 - 1e-9)
                else:
                    got, a, b = _transfer(t, rr, lo, hi)
                    ok = got and a <= ghi and b >= glo
                if ok:
                    k = new_label(LF, LI, st, c, c, nxt, lo, hi, 1.0, LF[lab, RATIO], lab, r, depth, 0, BOUND, pid)
                    heap_push(H, st, LF, LI, k)
                continue
            got, a, b = _transfer(t, rr, lo, hi)
            if not got:
                continue
            hn = h[nxt]
            if not np.isfinite(hn):  # the goal cannot be reached from there
                continue
            k = new_label(LF, LI, st, c + hn, c, nxt, a, b, 1.0, LF[lab, RATIO], lab, r, depth, 0, OPEN, pid)
            heap_push(H, st, LF, LI, k)
        elif not switched:  # one switch at a time between segments
            ratio = gr[j]
            if not np.isnan(ratio):
                a, b = lo * ratio * ratio, hi * ratio * ratio
            elif lo <= 1e-12:
                a, b = 0.0, 0.0
            else:
                continue
            k = new_label(
                LF, LI, st, LF[lab, F], cost, nxt, a, b, ratio, 0.0, lab, -1, LI[lab, DEPTH], 1, OPEN, LI[lab, LAST]
            )
            heap_push(H, st, LF, LI, k)


@njit(cache=True)
def run(gb, gx, tb, tx, h, goal, glo, ghi, max_segments, dominance, margin, blocked, LF, LI, H, head, KF, KN, st,
        max_expansions, room, pops, cutoff):  # fmt: skip
    """Pop and expand up to ``pops`` labels; returns COMPLETE (a complete route's label in st[OUT]), EMPTY
    (no label left, or none whose bound is below ``cutoff``: no route is faster than it), LIMIT
    (max_expansions expanded), AGAIN (pops done) or FULL (fewer than ``room`` free label slots)."""
    Sb = tb[0].shape[0]
    N = gb[0].shape[0] - 1
    for _ in range(pops):
        if st[HEAP_N] == 0:
            return EMPTY
        if st[EXPANDED] >= max_expansions:
            return LIMIT
        if st[N_LABELS] + room > LF.shape[0]:
            return FULL
        lab = _heap_pop(H, st, LF, LI)
        if LF[lab, F] >= cutoff:  # labels leave in the order of their bounds: none after it is faster
            return EMPTY
        if _in_route(LI, tb, tx, Sb, lab, blocked):
            continue
        if LI[lab, STATE] != OPEN:
            st[OUT] = lab
            return COMPLETE
        node = LI[lab, NODE]
        if dominance:
            lo, hi, cost = LF[lab, LO], LF[lab, HI], LF[lab, COST]
            key = 2 * node + LI[lab, SWITCHED]
            k = head[key]
            dominated = False
            while k >= 0:
                if KF[k, 0] <= lo * (1 + 1e-12) and KF[k, 1] >= hi * (1 - 1e-12) and KF[k, 2] <= cost * margin:
                    dominated = True
                    break
                k = KN[k]
            if dominated:
                st[PRUNED] += 1
                continue
            k = st[N_KEPT]
            st[N_KEPT] = k + 1
            KF[k, 0], KF[k, 1], KF[k, 2] = lo, hi, cost
            KN[k] = head[key]
            head[key] = k
        st[EXPANDED] += 1
        if node < N:
            _expand(gb[0], gb[1], gb[2], gb[3], node, lab, tb, tx, Sb, h, goal, glo, ghi, max_segments, blocked,
                    LF, LI, H, st)  # fmt: skip
        _expand(gx[0], gx[1], gx[2], gx[3], node, lab, tb, tx, Sb, h, goal, glo, ghi, max_segments, blocked,
                LF, LI, H, st)  # fmt: skip
    return AGAIN


@dataclass(frozen=True)
class QueryArrays:
    """A query's own part of the graph searched (planners/search.py's QueryGraph) beside the library's
    :class:`GraphArrays`: nodes from ``len(base.nodes)`` on, out-edges of every node (the library's too)
    in CSR over all nodes, its segments as rows from ``len(base segments)`` on, and primitives from
    ``len(base.primitives)`` on."""

    base: GraphArrays
    nodes: list  # the query's own nodes, ids len(base.nodes) + k
    node_id: dict  # every node of the query's edges -> id (the library's by base.node_id)
    csr: tuple  # (indptr over all nodes, dst, seg, ratio)
    segments: SegmentTable
    primitives: list  # the query's own primitives, ids len(base.primitives) + k
    prim_id: dict

    @classmethod
    def of(cls, base: GraphArrays, qg, bound) -> "QueryArrays":
        """The arrays of ``qg``'s extra nodes and edges; ``bound(u, v, segment)`` gives a time bound."""
        N, P = len(base.nodes), len(base.primitives)
        node_id: dict = {}
        nodes: list = []

        def nid(n) -> int:
            k = base.node_id.get(n)
            if k is None:
                k = node_id.get(n)
                if k is None:
                    k = node_id[n] = N + len(nodes)
                    nodes.append(n)
            return k

        for n in qg.q:
            nid(n)
        src, dst, seg, ratio = [], [], [], []
        segs, seg_prim, seg_bound = [], [], []
        prims: list = []
        prim_id: dict = {}
        Sb = len(base.segments.prim)
        for u, edges in qg.extra.items():
            iu = nid(u)
            for v, e in edges:
                src.append(iu)
                dst.append(nid(v))
                if isinstance(e, SegmentEdge):
                    i = base.prim_id.get(e.primitive)
                    if i is None:
                        i = prim_id.get(e.primitive)
                        if i is None:
                            i = prim_id[e.primitive] = P + len(prims)
                            prims.append(e.primitive)
                    seg.append(Sb + len(segs))
                    segs.append(e.segment)
                    seg_prim.append(i)
                    seg_bound.append(bound(u, v, e.segment))
                    ratio.append(1.0)
                else:
                    seg.append(-1)
                    ratio.append(np.nan if e.ratio is None else float(e.ratio))
        # the switches in array form (qg.add_switches), after the edges one at a time
        parts = [(np.array(src, dtype=np.int64), np.array(dst, dtype=np.int64), np.array(seg, dtype=np.int64),
                  np.array(ratio, dtype=float))]  # fmt: skip
        for own, ids, r, out in qg.switches:
            one, no_seg = np.full(ids.size, nid(own), dtype=np.int64), np.full(ids.size, -1, dtype=np.int64)
            parts.append((one, ids, no_seg, r) if out else (ids, one, no_seg, r))
        src, dst, seg, ratio = (np.concatenate(c) for c in zip(*parts))
        order = np.argsort(src, kind="stable")  # per node, in the order the edges were added
        indptr = np.zeros(N + len(nodes) + 1, dtype=np.int64)
        np.add.at(indptr, src + 1, 1)
        csr = (np.cumsum(indptr), dst[order], seg[order], ratio[order])
        return cls(base, nodes, node_id, csr, SegmentTable.of(segs, seg_prim, seg_bound), prims, prim_id)

    @functools.cached_property
    def reverse(self) -> tuple:
        """The query's edges reversed (planners/lazy.py's distances to the goal)."""
        return reverse_csr(*self.csr)

    @property
    def n_nodes(self) -> int:
        return len(self.base.nodes) + len(self.nodes)

    @property
    def n_primitives(self) -> int:
        return len(self.base.primitives) + len(self.primitives)

    def node(self, k: int):
        N = len(self.base.nodes)
        return self.base.nodes[k] if k < N else self.nodes[k - N]

    def id_of(self, node) -> int:
        k = self.base.node_id.get(node)
        return self.node_id[node] if k is None else k

    def primitive(self, i: int):
        P = len(self.base.primitives)
        return self.base.primitives[i] if i < P else self.primitives[i - P]

    def prim_index(self, pid) -> int | None:
        i = self.base.prim_id.get(pid)
        return self.prim_id.get(pid) if i is None else i

    def segment(self, r: int) -> tuple:
        """(primitive, first s, last s) of segment row ``r``."""
        Sb = len(self.base.segments.prim)
        t, k = (self.base.segments, r) if r < Sb else (self.segments, r - Sb)
        return self.primitive(int(t.prim[k])), float(t.s0[k]), float(t.s1[k])

    @property
    def max_degree(self) -> int:
        own = int(np.diff(self.csr[0]).max(initial=0))
        return self.base.max_degree + own


class Workspace:
    """Labels, heap and dominance lists of one search at a time (per thread; grown when full)."""

    def __init__(self, capacity: int = 1 << 12):
        self._alloc(int(capacity))  # (trim() returns to 1 << 12)
        self.head = np.full(0, -1, dtype=np.int64)
        self.st = np.zeros(7, dtype=np.int64)

    def _alloc(self, cap: int, keep: int = 0) -> None:
        old = getattr(self, "LF", None)
        LF, LI = np.zeros((cap, 6)), np.zeros((cap, 8), dtype=np.int64)
        H, KF, KN = np.zeros(cap, dtype=np.int64), np.zeros((cap, 3)), np.zeros(cap, dtype=np.int64)
        if old is not None and keep:
            LF[:keep], LI[:keep] = self.LF[:keep], self.LI[:keep]
            H[:keep], KF[:keep], KN[:keep] = self.H[:keep], self.KF[:keep], self.KN[:keep]
        self.LF, self.LI, self.H, self.KF, self.KN = LF, LI, H, KF, KN

    def reset(self, n_nodes: int) -> None:
        if self.head.size < 2 * n_nodes:
            self.head = np.empty(2 * n_nodes, dtype=np.int64)
        self.head[: 2 * n_nodes] = -1
        self.st[:] = 0

    def trim(self) -> None:
        """Back to the initial room once a search has grown it past TRIM labels (~40 MB)."""
        if self.LF.shape[0] > TRIM:
            self._alloc(1 << 12)

    def grow(self) -> None:
        """Twice the room, the labels, heap and lists kept."""
        self._alloc(2 * self.LF.shape[0], keep=self.LF.shape[0])

    def ensure(self, room: int) -> None:
        while self.st[N_LABELS] + room > self.LF.shape[0]:
            self.grow()

    def push(self, f, cost, node, lo, hi, ratio, step_ratio, parent, seg, depth, switched, state, last) -> int:
        """A new label, on the heap; its index."""
        self.ensure(1)
        lab = new_label(
            self.LF, self.LI, self.st, f, cost, node, lo, hi, ratio, step_ratio, parent, seg, depth, switched,
            state, last,
        )  # fmt: skip
        heap_push(self.H, self.st, self.LF, self.LI, lab)
        return lab

    def steps(self, lab: int) -> list[tuple[int, float]]:
        """(segment row, ratio of its entry: NaN stop-only) of label ``lab``'s route, first to last."""
        out = []
        k = lab
        while k >= 0:
            r = int(self.LI[k, SEG])
            if r >= 0:
                out.append((r, float(self.LF[k, STEP_RATIO])))
            k = int(self.LI[k, PARENT])
        return out[::-1]


_local = threading.local()


def workspace() -> Workspace:
    """This thread's workspace."""
    ws = getattr(_local, "workspace", None)
    if ws is None:
        ws = _local.workspace = Workspace()
    return ws
