"""Joint-space tables of self-collision pairs: where two links' relative pose depends on one or two joints,
a grid over those joints says in which cells the pair is certainly apart.

The sphere backend's most expensive checks are link pairs that stay close to each other — on the Panda,
link 5 against link 7 and the hand, a few millimetres apart over large areas — where following the two
sphere trees visits hundreds of node pairs and often ends "uncertain" (coal decides). But their relative
pose is a function of the joints between them only (here q6 and q7), so it can be tabulated once per robot.

A cell of the grid is **proven** when, at a configuration q inside it, the pair's geometry is apart by more
than ``δ = Σ_j ρ_j h_j`` over the chain's joints, with ``h_j`` the cell's width in joint j (every other
configuration of the cell is within one width of q) and ``ρ_j`` a bound on how far a point of the lower link
moves relative to the upper one per radian of joint j (its distance from joint j's origin: the root ball of
the lower link, plus the joint offsets below j). Distances are 1-Lipschitz in the points' displacement, so
every configuration of a proven cell keeps the pair apart: the pair is skipped, and its verdict "free" is
exact. The same test proves a cell **in contact**: two triangles whose projections overlap by more than ``δ``
on every separating axis (the facet normals of their Minkowski difference among them) penetrate by more than
``δ``, and moving their vertices by at most ``δ`` cannot part them — every configuration of the cell is in
collision, at once. The proof is the trees' own test (``_trees_overlap`` of
pathgraph/geometry/sphere_kernels.py) with every ball inflated by ``δ`` and the triangles' separating axes
asked for a gap of more than ``δ``.

When a table is made, blocks of ``2**TOP`` cells a side are proven at their centres (δ for the block's
half-widths), unproven blocks split in four down to ``2**BOTTOM`` cells (:func:`prefill`: most of the joint
box, far from contact, in a fraction of a second); the cells left are proven when a check first meets one.
A cell proven neither way — near contact, or beyond the test's budget — is remembered as such and falls
through to the sphere trees and coal as before. So the table only ever removes work and never changes a
verdict (tests/test_pair_table.py checks both against coal).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from numba import njit

from pathgraph.geometry.sphere_kernels import _PROOF_PAIRS, _apart, _at, _fk, _tree_arrays

__all__ = ["PairTable", "pair_table", "tables_of", "prefill", "prefill_soon", "compile_prefill", "prefilled", "adopt"]
__all__ += ["STEP", "TOP", "BOTTOM"]

#: Cell width (rad).
STEP = 0.01
#: Blocks of 2**TOP cells a side are proven first; unproven blocks are split down to 2**BOTTOM cells a side.
TOP, BOTTOM = 5, 2


@dataclass(frozen=True)
class PairTable:
    """The tables of one robot's link pairs, as arrays (the compiled check's one array form).

    ``pair_table`` (P,) the table of each checked link pair (rows of the checker's link pairs) or -1;
    per table t: ``joint`` (t, 2) the q indices of its one or two joints (-1: none), ``lower`` (t, 2) the
    grid's start, ``step`` (t, 2) its cell widths, ``cells`` (t, 2) its cell counts, ``offset`` (t + 1,) CSR
    offsets into ``state`` (cells row-major), ``pad`` (t,) the gap a proof at any configuration of a cell
    asks for, ``links`` (t, 2) its pair's links, ``reach`` (t, 2) ρ per joint (m per rad). ``state``: 0 not
    yet tried, 1 proven apart, 2 not proven, 3 not proven and the trees left a check in it uncertain (later
    checks in the cell leave the pair to coal without following the trees), 4 proven in contact (every
    configuration of the cell collides: checks in it answer at once) — the one writable array, filled by the
    checks as they meet cells (threads racing on a cell may write different values, every one of them true
    of the cell: a race costs work, never a verdict)."""

    pair_table: np.ndarray
    joint: np.ndarray
    lower: np.ndarray
    step: np.ndarray
    cells: np.ndarray
    offset: np.ndarray
    pad: np.ndarray
    state: np.ndarray
    links: np.ndarray
    reach: np.ndarray

    def arrays(self) -> tuple:
        """The arrays the check takes, in its order."""
        return (self.pair_table, self.joint, self.lower, self.step, self.cells, self.offset, self.pad, self.state)

    def shares(self) -> np.ndarray:
        """(t, 4): per table, the shares of its cells not yet tried, proven apart, not proven and proven in
        contact."""
        o = self.offset
        rows = []
        for t in range(o.size - 1):
            n = np.bincount(self.state[o[t] : o[t + 1]], minlength=5)
            rows.append(np.array([n[0], n[1], n[2] + n[3], n[4]]) / (o[t + 1] - o[t]))
        return np.array(rows).reshape(-1, 4)


def _chain(parent: np.ndarray, upper: int, lower: int) -> list[int] | None:
    """The joints from ``upper`` (exclusive) down to ``lower`` (inclusive), if ``upper`` is an ancestor of
    (or is) ``lower``; else None."""
    out, j = [], lower
    while j != upper:
        if j <= 0:
            return None
        out.append(j)
        j = int(parent[j])
    return out[::-1]


def pair_table(robot, model, link_pairs: np.ndarray, kin: tuple, tree: tuple, step: float = STEP) -> PairTable:
    """The (empty) tables of ``link_pairs`` (P, 2) rows into ``model.links`` (a SphereModel) whose relative
    pose depends on one or two revolute joints with finite limits, cells about ``step`` rad wide; ``kin``
    and ``tree`` the checker's kinematic and tree arrays (pathgraph/geometry/sphere_checker.py)."""
    parent, _, Jp, jkind, _, iq = kin
    node_center, node_radius, root = tree[0], tree[1], tree[5]
    lo_q, hi_q = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
    P = link_pairs.shape[0]
    which = np.full(P, -1, dtype=np.int64)
    rows = []  # (joints, rho) per table
    for p in range(P):
        a, b = int(link_pairs[p, 0]), int(link_pairs[p, 1])
        ja, jb = int(model.joint_of[a]), int(model.joint_of[b])
        chain, lower = _chain(parent, ja, jb), b
        if chain is None:
            chain, lower = _chain(parent, jb, ja), a
        if chain is None or not 1 <= len(chain) <= 2 or any(jkind[j] != 0 for j in chain):
            continue
        if not all(np.isfinite(lo_q[iq[j]]) and np.isfinite(hi_q[iq[j]]) for j in chain):
            continue
        r0 = int(root[lower])
        reach = float(np.linalg.norm(node_center[r0]) + node_radius[r0])  # the lower link from its joint's origin
        rho = [reach + sum(float(np.linalg.norm(Jp[k])) for k in chain[i + 1 :]) for i in range(len(chain))]
        which[p] = len(rows)
        rows.append((chain, rho, (a, b)))
    T = len(rows)
    joint = np.full((T, 2), -1, dtype=np.int64)
    lower = np.zeros((T, 2))
    width = np.ones((T, 2))
    cells = np.ones((T, 2), dtype=np.int64)
    rho = np.zeros((T, 2))
    links = np.zeros((T, 2), dtype=np.int64)
    for t, (chain, r, ab) in enumerate(rows):
        links[t] = ab
        for i, j in enumerate(chain):
            k = int(iq[j])
            joint[t, i] = k
            lower[t, i] = lo_q[k]
            cells[t, i] = max(1, int(np.ceil((hi_q[k] - lo_q[k]) / step)))
            width[t, i] = (hi_q[k] - lo_q[k]) / cells[t, i]
            rho[t, i] = r[i]
    offset = np.zeros(T + 1, dtype=np.int64)
    offset[1:] = np.cumsum(cells[:, 0] * cells[:, 1])
    pad = (rho * width).sum(axis=1)  # a cell lies within one step of each of its configurations
    state = np.zeros(int(offset[-1]), dtype=np.uint8)
    out = PairTable(which, joint, lower, width, cells, offset, pad, state, links, rho)
    for f in fields(out):
        if f.name != "state":
            getattr(out, f.name).setflags(write=False)
    return out


def tables_of(robot, link_pairs: np.ndarray, kin: tuple) -> PairTable:
    """The tables of a checker's link pairs, proven on the robot's unpadded sphere model (a statement about
    the geometry itself, so one for every padding), made once per robot and kept on it: every checker of the
    robot shares its cells."""
    model = robot.spheres
    cache = robot.__dict__["_derived"].setdefault("pair_tables", {})
    key = (id(model), link_pairs.tobytes())
    got = cache.get(key)
    if got is None or got[0] is not model:
        got = cache[key] = (model, pair_table(robot, model, link_pairs, kin, _tree_arrays(model.tree)))
    return got[1]


def prefill_soon(robot, checker) -> None:
    """Prove the blocks of ``checker``'s pair tables (:func:`prefill`, ~1 s for the MotionBenchMaker Panda's
    four) on a background thread (the kernel runs without the GIL), once per table: checks meanwhile prove
    cells themselves, and either writes only proven statements."""
    import threading

    table = checker.pair_table
    started = _started(robot)
    if id(table) in started or table.links.shape[0] == 0:
        return
    started.add(id(table))
    tree = _tree_arrays(robot.spheres.tree)
    compile_prefill(robot, checker._kin, tree)  # here, not on the thread: numba's compiler holds the GIL
    args = (table, robot, checker._kin, tree)
    threading.Thread(target=prefill, args=args, name="pathgraph-pair-tables", daemon=True).start()


def prefilled(robot, checker) -> np.ndarray:
    """The cell states of ``checker``'s pair tables with their blocks proven (:func:`prefill`, here, on this
    thread, on empty tables: what the geometry and this code give, whichever cells checks have met): what a
    library's sidecar stores (pathgraph/library/data.py, ``load_pair_tables``), so that no open proves them
    again. The checker's tables, kept on the robot, take them (:func:`adopt`)."""
    table = checker.pair_table
    fresh = replace(table, state=np.zeros_like(table.state))  # the other arrays shared (read-only)
    if table.links.shape[0]:
        tree = _tree_arrays(robot.spheres.tree)
        compile_prefill(robot, checker._kin, tree)
        prefill(fresh, robot, checker._kin, tree)
        adopt(robot, checker, fresh.state)
    return fresh.state


def adopt(robot, checker, state: np.ndarray) -> bool:
    """Give ``checker``'s pair tables (kept on the robot, shared by all its checkers) the cell states
    ``state`` (:func:`prefilled`'s, read from a sidecar) and mark their blocks proven: True if taken; False
    where the shapes differ or a prefill of these tables has begun already (it proves them itself)."""
    table = checker.pair_table
    started = _started(robot)
    if id(table) in started or state.shape != table.state.shape or state.dtype != table.state.dtype:
        return False
    if int(state.max(initial=0)) > 4:
        return False
    started.add(id(table))
    np.copyto(table.state, state, where=table.state == 0)  # cells checks have met meanwhile keep their own
    return True


def _started(robot) -> set:
    """The ids of ``robot``'s pair tables whose blocks are proven or being proven."""
    return robot.__dict__["_derived"].setdefault("pair_tables_prefilled", set())


def prefill(table: PairTable, robot, kin: tuple, tree: tuple) -> None:
    """Prove ``table``'s cells block by block, coarse to fine (module docstring): blocks of 2**TOP cells a side
    at their centres, unproven ones split down to 2**BOTTOM; the cells of proven blocks are marked proven."""
    lo, hi = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
    base = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    t = table
    _prefill(
        base, kin, tree, t.links, t.joint, t.lower, t.step, t.cells, t.offset, t.reach, t.state, TOP, BOTTOM,
        _PROOF_PAIRS,
    )  # fmt: skip


_COMPILED = False


def compile_prefill(robot, kin: tuple, tree: tuple) -> None:
    """Compile (or load from numba's cache) :func:`prefill`'s kernel, once per process, by proving a table of
    no pairs (the arrays a real one has): a thread that proves blocks then never runs numba's compiler, which
    holds the GIL for seconds."""
    global _COMPILED
    if not _COMPILED:
        prefill(pair_table(robot, robot.spheres, np.zeros((0, 2), dtype=np.int64), kin, tree), robot, kin, tree)
        _COMPILED = True


@njit(cache=True, nogil=True)
def _prefill(base, kin, tree, links, joint, lower, width, cells, offset, reach, state, top, bottom, visits):
    """:func:`prefill`'s loop (compiled, without the GIL)."""
    parent, JR, Jp, jkind, axis, iq = kin
    ncen, nrad, njoint, nskip, nleaf, root, end, pts, leaf_pts, tris, leaf_tris, tri_ids, leaf_exact = tree
    nj = parent.shape[0]
    WR = np.empty((nj, 3, 3))
    Wp = np.empty((nj, 3))
    # centres in columns 0-2; a (nodes, 3) array crashed the tests (some access past the last node,
    # not found yet), so the old (nodes + 1, 4) shape stays
    X = np.zeros((nrad.size + 1, 4))
    S = np.empty((3, 3))
    S2 = np.empty((3, 3))
    axes = np.empty((17, 3))
    e = np.empty((3, 3))
    f = np.empty((3, 3))
    descent = np.empty((128, 2), dtype=np.int64)  # the tree descent's stack (sphere_kernels._trees_overlap)
    q = base.copy()
    stack = np.empty((4 * (top + 2), 4), dtype=np.int64)
    block, least = 1 << top, 1 << bottom
    for t in range(links.shape[0]):
        A, B = links[t, 0], links[t, 1]
        na, nb = cells[t, 0], cells[t, 1]
        for ia in range(0, na, block):
            for ib in range(0, nb, block):
                stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = ia, ib, min(block, na - ia), min(block, nb - ib)
                n = 1
                while n > 0:
                    n -= 1
                    a0, b0, sa, sb = stack[n, 0], stack[n, 1], stack[n, 2], stack[n, 3]
                    pad = 0.0
                    for d in range(2):
                        if joint[t, d] >= 0:
                            first, size = (a0, sa) if d == 0 else (b0, sb)
                            q[joint[t, d]] = lower[t, d] + (first + 0.5 * size) * width[t, d]
                            pad += reach[t, d] * 0.5 * size * width[t, d]
                    _fk(q, parent, JR, Jp, jkind, axis, iq, WR, Wp)
                    ra, rb = root[A], root[B]
                    _at(X, WR, Wp, njoint, ncen, ra)
                    _at(X, WR, Wp, njoint, ncen, rb)
                    v = _apart(
                        X, WR, Wp, njoint, ncen, nrad, nskip, nleaf, tris, leaf_tris, tri_ids, leaf_exact,
                        ra, end[A], rb, end[B], pad, S, S2, axes, e, f, descent, visits,
                    )  # fmt: skip
                    if v == 0 or v == 1:  # apart / in contact throughout the block
                        for i in range(a0, a0 + sa):
                            for j in range(b0, b0 + sb):
                                state[offset[t] + i * nb + j] = 1 if v == 0 else 4
                    elif v == 2 and (sa > least or sb > least):
                        ha, hb = (sa + 1) // 2, (sb + 1) // 2
                        for da in range(2):
                            for db in range(2):
                                wa = ha if da == 0 else sa - ha
                                wb = hb if db == 0 else sb - hb
                                if wa > 0 and wb > 0:
                                    stack[n, 0], stack[n, 1], stack[n, 2], stack[n, 3] = (
                                        a0 + da * ha,
                                        b0 + db * hb,
                                        wa,
                                        wb,
                                    )
                                    n += 1
        for d in range(2):  # the chain's joints back to the base configuration for the next table
            if joint[t, d] >= 0:
                q[joint[t, d]] = base[joint[t, d]]
