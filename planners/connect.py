"""RRTConnect compiled over the sphere checker's kernel (Kuffner & LaValle 2000): the fallback's search for a
path when the checker is the ``"spheres"`` backend (issue 22, item 3).

OMPL's RRTConnect calls back into Python for every motion it checks (``checker.path_valid``, ~0.3–0.8 ms a
call), so a hard scene costs seconds. Here the whole loop — uniform samples in the joint box, nearest
neighbours by a scan of the tree (L2 in joint space, as OMPL's RealVectorStateSpace), extend by at most
``step`` (OMPL's default range: a fifth of the box's diagonal), connect — runs in numba, each motion checked
coarse to fine at configurations at most ``resolution`` rad apart in every joint by the sphere kernel
(pathgraph/geometry/sphere_kernels.py ``check_one``). Its three verdicts are used conservatively: only
*free* passes, so an *uncertain* configuration (contact within a micrometre, a case only coal decides) counts
as blocked, never as free — so the kernel is asked for no flagged pairs and stops at the first pair its spheres
cannot clear, with one scratch per search (bookshelf_small, box and table_pick 51-60, seeds 1-2: the same
trees, 3.88 -> 1.31 s in all). The loop runs in rounds of ``_ROUND`` iterations between which Python checks the
deadline; the trees persist across rounds, and numba's generator is seeded once per search (the same seed,
the same path).

What it returns is a polyline of tree configurations, each segment of which the kernel found free at that
resolution; :func:`planners.rrt.plan_rrt_connect` checks every segment again with the checker's
own ``path_valid`` (coal deciding what the spheres leave uncertain) before anything uses it.

The trees grow at :data:`EXPLORE` times the resolution asked for (as OMPL's default checks motions at 1 % of
the joint box's diagonal, ~0.13 rad on the Panda): a search checks most configurations along motions it then
discards, and one of a path's segments seldom hides a contact between samples that far apart. Where one
does, the caller's check at the full resolution finds it when the trees meet; that edge is cut from its tree
with the nodes below it, and the search goes on with the rest (lazy checking, as Lazy PRM's). Measured on
MotionBenchMaker table_pick, box and bookshelf_small instances 51-58 (``lib.plan(..., use_library=False)``,
5 s, same process, alternating): EXPLORE 1 / 4 / 8 solved 24 / 24 / 24, median 52 / 38 / 47 ms, mean 199 /
99 / 97 ms, slowest 2.7 / 1.1 / 0.9 s.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from numba import njit

from pathgraph.geometry.collision import _INITIAL_INTERVALS
from pathgraph.geometry.sphere_kernels import FREE, check_one, scratch

__all__ = ["connect", "shortcut_indices", "warm", "EXPLORE", "MAX_SEARCHES", "SOLO_ROUNDS", "SEED_STRIDE"]

#: The trees' motions are checked at this multiple of the resolution asked for (module docstring).
EXPLORE = 4
_ROUND = 256  # iterations between deadline checks (the first rounds fewer: 16, 32, ...)
_FIRST_ROUND = 16
_MAX_NODES = 50_000  # per tree (then it gives up)
#: Searches :func:`connect` runs side by side at most (one per thread), the first alone for this many rounds,
#: and the seed stride between them.
MAX_SEARCHES = 4
SOLO_ROUNDS = 3
SEED_STRIDE = 1_000_003
_TRAPPED, _ADVANCED, _REACHED = 0, 1, 2
#: check_one's flags row here: none (only *free* passes, so the kernel stops at the first pair it cannot clear)
_NO_FLAGS = np.empty((0, 3), dtype=np.int64)


@njit(cache=True, nogil=True)
def _seed(seed):  # pragma: no cover - compiled
    np.random.seed(seed)


@njit(cache=True)
def _free(q, lo, hi, ck):  # pragma: no cover - compiled
    """True if q is inside the joint box and the sphere kernel finds it free (``ck``: the arguments of
    ``check_one`` after q: :meth:`SphereChecker.kernel`, a flags row and a scratch — :func:`_kernel`)."""
    for j in range(q.size):
        if q[j] < lo[j] or q[j] > hi[j]:
            return False
    v, _ = check_one(q, *ck)
    return v == FREE


@njit(cache=True)
def _walk(a, b, N, start, lo, hi, ck, q):  # pragma: no cover - compiled
    """True if the configurations a + s (b - a), s = k / N (k * (1 / N), numpy's linspace values), k = 1..N —
    and k = 0 with ``start`` — are free; visited coarse to fine (the ends, then halves, quarters, ...),
    stopping at the first that is not (:func:`_free`)."""
    ds = 1.0 / N
    stride = 1
    while stride * 2 <= N:
        stride *= 2
    for k in (0, N):
        if k == 0 and not start:
            continue
        t = 1.0 if k == N else 0.0
        for j in range(a.size):
            q[j] = a[j] + t * (b[j] - a[j])
        if not _free(q, lo, hi, ck):
            return False
    top = stride
    while stride >= 1:
        for k in range(stride, N, stride):
            if stride != top and (k // stride) % 2 == 0:
                continue  # checked at a coarser level
            t = k * ds
            for j in range(a.size):
                q[j] = a[j] + t * (b[j] - a[j])
            if not _free(q, lo, hi, ck):
                return False
        stride //= 2
    return True


@njit(cache=True, inline="always")
def _gap(a, b):  # pragma: no cover - compiled
    """max_j |b_j - a_j|."""
    gap = 0.0
    for j in range(a.size):
        gap = max(gap, abs(b[j] - a[j]))
    return gap


@njit(cache=True)
def _motion(a, b, res, lo, hi, ck, q):  # pragma: no cover - compiled
    """True if the configurations a + (k / n)(b - a), k = 1..n, n = ceil(max |b - a| / res), are free (a is
    not checked: it is a tree node); checked coarse to fine (b first, then halves, quarters, ...)."""
    n = max(int(np.ceil(_gap(a, b) / res * (1 + 1e-12))), 1)
    return _walk(a, b, n, False, lo, hi, ck, q)


@njit(cache=True)
def _nearest(T, count, q):  # pragma: no cover - compiled
    best, arg = np.inf, 0
    for i in range(count):
        d = 0.0
        for j in range(q.size):
            e = T[i, j] - q[j]
            d += e * e
        if d < best:
            best, arg = d, i
    return arg, np.sqrt(best)


@njit(cache=True)
def _extend(T, P, count, target, step, res, lo, hi, ck, q, new):  # pragma: no cover - compiled
    """Extend tree (T, P, count[0]) towards ``target`` by at most ``step``: (status, index of the new node)."""
    i, d = _nearest(T, count[0], target)
    if d <= 0.0:
        return _REACHED, i
    reach = d <= step
    f = 1.0 if reach else step / d
    for j in range(target.size):
        new[j] = T[i, j] + f * (target[j] - T[i, j])
    if count[0] >= T.shape[0]:
        return _TRAPPED, -1
    if not _motion(T[i], new, res, lo, hi, ck, q):
        return _TRAPPED, -1
    k = count[0]
    T[k] = new
    P[k] = i
    count[0] = k + 1
    return (_REACHED if reach else _ADVANCED), k


@njit(cache=True, nogil=True)
def _rounds(TA, PA, nA, TB, PB, nB, swap, iters, step, res, lo, hi, ck, link):  # pragma: no cover - compiled
    """``iters`` RRTConnect iterations on trees A (from the start) and B (from the goal); True and ``link`` =
    (node of A, node of B) when they meet. ``swap[0]``: which tree extends first next (kept across rounds)."""
    dof = lo.size
    q = np.empty(dof)
    new = np.empty(dof)
    target = np.empty(dof)
    for _ in range(iters):
        for j in range(dof):
            target[j] = lo[j] + np.random.random() * (hi[j] - lo[j])
        first = swap[0] == 0
        T1, P1, n1 = (TA, PA, nA) if first else (TB, PB, nB)
        T2, P2, n2 = (TB, PB, nB) if first else (TA, PA, nA)
        swap[0] = 1 - swap[0]
        st, i = _extend(T1, P1, n1, target, step, res, lo, hi, ck, q, new)
        if st == _TRAPPED:
            continue
        goal = T1[i].copy()
        while True:
            st2, k = _extend(T2, P2, n2, goal, step, res, lo, hi, ck, q, new)
            if st2 == _REACHED:
                link[0], link[1] = (i, k) if first else (k, i)
                return True
            if st2 == _TRAPPED:
                break
    return False


@njit(cache=True)
def _line_free(a, b, res, lo, hi, ck, q):  # pragma: no cover - compiled
    """True if every sample of ``CollisionChecker.path_valid(LinearPath(a, b), res)`` — s = k / N, N = 32 m
    equal steps with m = ceil(max |b - a| / 32 / res) (one when that is within res), q = a + s (b - a), the
    same floating-point values — is inside the joint box and free in the sphere kernel, visited coarse to
    fine (:func:`_walk`). *Uncertain* counts as not free (coal is not asked here): True implies path_valid's
    True."""
    step = _gap(a, b) / _INITIAL_INTERVALS
    m = int(np.ceil(step / res * (1 + 1e-12))) if step > res else 1
    return _walk(a, b, _INITIAL_INTERVALS * m, True, lo, hi, ck, q)


@njit(cache=True)
def _shortcut(W, res, rounds, seed, lo, hi, ck):  # pragma: no cover - compiled
    """planners.rrt.shortcut's two passes over the waypoints W (rows), each straight line checked by
    :func:`_line_free`: the indices of the waypoints kept."""
    n = W.shape[0]
    q = np.empty(W.shape[1])
    keep = np.empty(n, dtype=np.int64)
    keep[0], k, i = 0, 1, 0
    while i < n - 1:
        gap = n - 1 - i
        j = i + 1
        while gap >= 1:
            if gap == 1 or _line_free(W[i], W[i + gap], res, lo, hi, ck, q):
                j = i + gap
                break
            gap //= 2
        keep[k] = j
        k += 1
        i = j
    np.random.seed(seed)
    for _ in range(rounds):
        if k < 3:
            break
        a = np.random.randint(0, k)
        b = np.random.randint(0, k - 1)
        if b >= a:
            b += 1
        a, b = min(a, b), max(a, b)
        if b - a >= 2 and _line_free(W[keep[a]], W[keep[b]], res, lo, hi, ck, q):
            drop = b - a - 1
            for r in range(a + 1, k - drop):
                keep[r] = keep[r + drop]
            k -= drop
    return keep[:k].copy()


def _kernel(checker, own: bool = False) -> tuple:
    """The arguments of ``check_one`` after the configuration for the loops of this module: the checker's
    arrays, no flags row, and a scratch of this call's own (``own``: its check workspace too, for a search on
    another thread)."""
    return (*checker.kernel(own=own), _NO_FLAGS, scratch())


def shortcut_indices(checker, W: np.ndarray, resolution: float, rounds: int, seed: int) -> np.ndarray:
    """The waypoints (indices into ``W``) :func:`planners.rrt.shortcut` keeps, in one compiled pass over
    a SphereChecker's kernel (:func:`_shortcut`): greedy from the start, then ``rounds`` random shortcuts
    (numba's generator seeded with ``seed``). Every line it takes passes ``checker.path_valid`` at
    ``resolution``; one with an uncertain sample (contact within a micrometre: coal's to decide) is not
    taken."""
    lo = np.ascontiguousarray(checker._lower, dtype=float)  # path_valid's box (the limits, within round-off)
    hi = np.ascontiguousarray(checker._upper, dtype=float)
    ck = _kernel(checker)
    W = np.ascontiguousarray(W, dtype=float)
    return _shortcut(W, float(resolution), int(rounds), int(seed), lo, hi, ck)


def _chain(P, k) -> list[int]:
    """Node ``k`` and its ancestors up to the root (parents ``P``)."""
    out = []
    while k >= 0:
        out.append(int(k))
        k = int(P[k])
    return out


def _cut(T, P, n: int, k: int) -> None:
    """Remove node ``k`` and its subtree from a tree: their rows become +inf, so that no nearest-neighbour
    scan picks them again (a child is always stored after its parent: one pass in order finds the subtree)."""
    dead = np.zeros(n, dtype=bool)
    dead[k] = True
    for i in range(k + 1, n):
        dead[i] = dead[P[i]]
    T[:n][dead] = np.inf


class _Trees:
    """One RRTConnect search: its two trees (A from ``a``, B from ``b``), whose extends first next, where they
    met, and the check kernel's arguments with a workspace of its own (``ck``)."""

    def __init__(self, a: np.ndarray, b: np.ndarray, ck: tuple):
        cap, dof = _MAX_NODES, a.size
        self.TA, self.TB = np.empty((cap, dof)), np.empty((cap, dof))
        self.PA, self.PB = np.full(cap, -1, dtype=np.int64), np.full(cap, -1, dtype=np.int64)
        self.TA[0], self.TB[0] = a, b
        self.nA, self.nB = np.ones(1, dtype=np.int64), np.ones(1, dtype=np.int64)
        self.swap, self.link = np.zeros(1, dtype=np.int64), np.zeros(2, dtype=np.int64)
        self.ck = ck

    def round(self, iters: int, step: float, res: float, lo: np.ndarray, hi: np.ndarray) -> bool:
        return bool(
            _rounds(
                self.TA, self.PA, self.nA, self.TB, self.PB, self.nB, self.swap, iters, step, res, lo, hi, self.ck,
                self.link,
            )
        )  # fmt: skip

    @property
    def nodes(self) -> int:
        return int(self.nA[0] + self.nB[0])

    @property
    def full(self) -> bool:
        return self.nA[0] >= _MAX_NODES or self.nB[0] >= _MAX_NODES

    def path(self) -> tuple[np.ndarray, list]:
        """The path where the trees met, and its (tree, node) sequence: tree A root -> link, then tree B link ->
        root (the trees meet at one configuration: B's last node was made at A's)."""
        nodes = [(0, k) for k in _chain(self.PA, int(self.link[0]))[::-1]]
        nodes += [(1, k) for k in _chain(self.PB, int(self.link[1]))]
        return np.array([(self.TA if t == 0 else self.TB)[k] for t, k in nodes]), nodes

    def cut(self, nodes: list, bad) -> None:
        """Cut the path's ``bad`` segments' edges: each edge's lower end (the node farther from its tree's
        root) and its subtree."""
        for j in bad:
            (t0, k0), (t1, k1) = nodes[j], nodes[j + 1]
            if t0 == t1 == 0:
                _cut(self.TA, self.PA, int(self.nA[0]), k1)
            elif t0 == t1 == 1:
                _cut(self.TB, self.PB, int(self.nB[0]), k0)


def connect(
    checker,
    a: np.ndarray,
    b: np.ndarray,
    time_limit: float,
    resolution: float,
    seed: int = 1,
    bad_segments=None,
    searches: int | None = None,
):
    """(waypoints (m, dof) from ``a`` to ``b`` or None, nodes grown) by compiled RRTConnect on a
    SphereChecker ``checker`` within ``time_limit`` seconds (rounds of _ROUND iterations: it may overrun by one
    round, the first rounds being shorter), motions checked every ``resolution`` rad (the caller's
    :data:`EXPLORE` multiple of its own). ``a`` and ``b`` must be valid (the caller checked them).

    ``searches`` (default: pathgraph's thread count, at most :data:`MAX_SEARCHES`): independent searches,
    each on a thread of its own in lockstep rounds — the first alone for its first :data:`SOLO_ROUNDS` rounds
    (an easy query pays for no thread), then all of them round for round, the first path of a round taken
    in the searches' order. Search k is seeded ``seed + k * SEED_STRIDE``: the same seed and count, the same
    path (and search 0 alone is the single search's). RRTConnect's time to a path is heavy-tailed, so the
    first of two searches comes sooner than one search on average (one-off measurement, 2 cores, seeds 1-12,
    the planner's check at 0.02 rad cutting failing edges: bookshelf_small 0054 mean 441 -> 315 ms, median
    324 -> 226 ms; 0053 mean 161 -> 94 ms, slowest 539 -> 322 ms).

    ``bad_segments(waypoints) -> [segment index]``: the segments of a path found that fail the caller's own
    check (at its finer resolution). Their edges are cut from the trees with what hangs below them (Lazy
    PRM's way, Bohlin & Kavraki 2000, on trees) and the search goes on with the rest of the trees, until a
    path passes or the time is up."""
    import threading

    from pathgraph import _threads

    robot = checker.robot
    lo = np.ascontiguousarray(robot.position_lower, dtype=float)
    hi = np.ascontiguousarray(robot.position_upper, dtype=float)
    step = 0.2 * float(np.linalg.norm(hi - lo))  # OMPL's default range for RRTConnect
    n = max(1, min(MAX_SEARCHES, _threads.threads() if searches is None else int(searches)))
    trees = [_Trees(a, b, _kernel(checker))]
    _seed(int(seed))
    deadline = time.perf_counter() + float(time_limit)
    res = float(resolution)
    state = {"iters": _FIRST_ROUND, "stop": False, "error": None}
    found = [False] * n
    barrier = threading.Barrier(n) if n > 1 else None
    workers: list = []

    def work(k: int) -> None:  # search k >= 1, on its own thread (numba's generator is per thread)
        try:
            _seed(int(seed) + k * SEED_STRIDE)
            while True:
                barrier.wait()
                if state["stop"]:
                    return
                found[k] = trees[k].round(state["iters"], step, res, lo, hi)
                barrier.wait()
        except threading.BrokenBarrierError:
            return
        except BaseException as exc:  # pragma: no cover - a kernel error: the caller raises it
            state["error"] = exc
            barrier.abort()

    def sync() -> None:  # the searches' rounds start and end together
        if workers:
            try:
                barrier.wait()
            except threading.BrokenBarrierError:
                raise state["error"] or RuntimeError("a search thread ended") from None

    try:
        for r in itertools.count():
            if r == SOLO_ROUNDS and n > 1:  # the other searches join, round for round from here
                trees += [_Trees(a, b, _kernel(checker, own=True)) for _ in range(n - 1)]
                workers = [
                    threading.Thread(target=work, args=(k,), name=f"pathgraph-search-{k}", daemon=True)
                    for k in range(1, n)
                ]
                for w in workers:
                    w.start()
            sync()
            found[0] = trees[0].round(state["iters"], step, res, lo, hi)
            sync()
            state["iters"] = min(2 * state["iters"], _ROUND)
            for k, t in enumerate(trees):
                if not found[k]:
                    continue
                path, nodes = t.path()
                bad = [] if bad_segments is None else bad_segments(path)
                if not bad:
                    return path, sum(x.nodes for x in trees)
                t.cut(nodes, bad)
            if time.perf_counter() >= deadline or any(t.full for t in trees):
                return None, sum(x.nodes for x in trees)
    finally:
        if workers:  # each worker ends at its next wait (after the round it may be in)
            state["stop"] = True
            barrier.abort()
            for w in workers:
                w.join()


_WARM: set = set()


def warm(robot, search: bool = True) -> None:
    """Compile the kernels (or load them from numba's on-disk cache) once per process, so that no query's
    budget pays for them: the shortcut's (a library query's tight drawing runs it) and, with ``search``, the
    search's (one search in an empty scene)."""
    want = {"shortcut", "search"} if search else {"shortcut"}
    if want <= _WARM:
        return
    from pathgraph.geometry.scene import Scene
    from pathgraph.geometry.sphere_checker import SphereChecker

    checker = SphereChecker(robot, Scene.empty())
    lo, hi = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
    q = 0.5 * (lo + hi)
    shortcut_indices(checker, np.stack([q, q + 1e-3 * np.sign(hi - q), q + 2e-3 * np.sign(hi - q)]), 0.01, 1, 0)
    if search:
        connect(checker, q, q + 1e-3 * np.sign(hi - q), 0.0, 0.01)
    _WARM.update(want)
