"""Warming a planner up (docs/DESIGN.md, decision 13): everything a first query would otherwise pay for — numba
loading the compiled kernels from its on-disk cache (compiling them on a fresh checkout), the node index,
the verifier's own geometry — paid on a background thread that ``Planner`` starts, so that
``Library.open`` returns at once. Queries wait for the library query's part (``plan.timings["warm"]``) and
their budgets start after; the fallback's kernels and modules load last, and queries do not wait for them
(a fallback that comes first waits on numba's compile lock instead); ``Planner.ready`` waits for the end.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

log = logging.getLogger("pathgraph.planner")

__all__ = ["warm_up", "warm_kernels", "kernels_cached", "warm_query", "release_freed_memory"]


def warm_up(planner, warmed: threading.Event, finished: threading.Event | None = None) -> None:
    """Load the kernels of ``planner``'s queries, build its node index and answer one small query
    (:func:`warm_query`); set ``warmed``; then load the fallback's kernels and modules, and set ``finished``.
    Failures are logged, never raised: a query loads what it needs itself, the warm-up only moves that cost."""
    try:
        _library_kernels(planner, prefill=True)
        planner.index
        warm_query(planner)
    except Exception:
        log.exception("warming the planner up failed; queries load their kernels themselves")
    finally:
        warmed.set()
    try:
        _fallback_kernels(planner)
    except Exception:
        log.exception("warming the fallback up failed; it loads what it needs itself")
    finally:
        release_freed_memory()
        if finished is not None:
            finished.set()


#: One kernel a query may run from each source file of compiled kernels: numba's on-disk cache is keyed by
#: the file (its modification time and size) and numba's version, so an edit or an upgrade leaves every
#: kernel of the file to compile again at once.
_ENTRY_KERNELS = (
    ("pathgraph.geometry.narrowphase", "tri_tri"),
    ("pathgraph.geometry.path", "_spline_jet"),
    ("pathgraph.geometry.sphere_checker", "_check_serial"),
    ("pathgraph.geometry.spheres", "_tree_kernel"),
    ("pathgraph.library.sweep", "_raster"),
    ("pathgraph.phase.coefficients", "_fused_parallel"),
    ("pathgraph.phase.recursion", "transfer_many"),
    ("planners.connect", "_rounds"),
    ("planners.labels", "run"),
    ("planners.lazy", "_shortest"),
    ("planners.search", "_window_min"),
)


def kernels_cached() -> bool:
    """True if numba's on-disk cache holds a compiled kernel of every source file a query may run kernels
    from (for these sources and this numba): a query then loads what it runs, milliseconds a kernel. False
    on a first run after an install or an edit — or when numba's cache cannot be read (its layout is not
    public API: in doubt, compile first)."""
    import importlib

    try:
        for module, name in _ENTRY_KERNELS:
            if not getattr(importlib.import_module(module), name)._cache._cache_file._load_index():
                return False
    except Exception:  # noqa: BLE001 - any failure to read the cache means: compile first
        return False
    return True


def warm_kernels(planner) -> None:
    """On a first run after an install or an edit (:func:`kernels_cached` False), compile every kernel a
    query may run (the search's, the spheres', the index's, the dynamics', the spline's and the fallback's)
    and nothing more: no node index, no query, no pair-table proofs — what a process that asks one query
    (the CLI's ``plan``) pays before the query, so that the query's budget never holds a compile. With
    the cache filled, nothing: the query loads the kernels it runs (a free-space plan needs neither the
    search's nor the fallback's; loading every kernel first cost ~1 s of a ~2 s command)."""
    if kernels_cached():
        return
    _library_kernels(planner, prefill=False)
    _fallback_kernels(planner)


def _library_kernels(planner, prefill: bool) -> None:
    from pathgraph.phase.dynamics import warm as warm_dynamics

    planner.search.warm()
    if planner.backend == "spheres":
        from pathgraph.geometry.sphere_checker import warm

        warm(planner.robot, prefill=prefill)  # the sphere model built and its kernels loaded
    if planner.sweep_index is not None:
        planner.sweep_index.warm()
    warm_dynamics(planner.robot)  # the coefficients' kernels (pathgraph.phase.coefficients)


def _fallback_kernels(planner) -> None:
    """A fallback's smoothing and quadrature (scipy's interpolation, 0.2 s to import; the spline's kernel) and
    its compiled RRTConnect."""
    import scipy.special  # noqa: F401

    from pathgraph.geometry.path import SplinePath

    dof = planner.robot.dof
    SplinePath(np.array([np.zeros(dof), np.full(dof, 0.1), np.full(dof, 0.3)])).jet(np.linspace(0.0, 1.0, 3))
    if planner.backend == "spheres":
        from .connect import warm as warm_connect

        warm_connect(planner.robot)


def release_freed_memory() -> None:
    """Give the memory the warm-up allocated and freed back to the OS (glibc's ``malloc_trim``): its compile
    and query temporaries, in this thread's malloc arena, would otherwise stay resident (~20 MB of the
    Panda's ~105 MB). Nothing where the C library is not glibc."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


def warm_query(planner) -> bool:
    """Answer one query without obstacles between two configurations near the ends of a library segment
    (attach, sets, search, timing and the certificate, on the verifier's geometry): every kernel of a
    library query loaded. True if it gave a plan; no fallback, a budget of 2 s."""
    from .options import PlanOptions

    lib = planner.library
    a = lib.arrays
    seg = np.flatnonzero(a.seg >= 0)
    if seg.size == 0 or lib.node_q.shape[0] == 0:
        return False
    j = int(seg[0])
    u = int(np.searchsorted(a.indptr, j, side="right") - 1)
    v = int(a.dst[j])
    robot = planner.robot
    lo, hi = np.asarray(robot.position_lower, float), np.asarray(robot.position_upper, float)
    mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    ends = [q + 0.02 * np.sign(mid - q) for q in (lib.node_q[u], lib.node_q[v])]
    options = PlanOptions.of(None, timeout=2.0, fallback=False, prefer_direct=False, direct=False)
    try:
        plan = planner._plan(ends[0], ends[1], None, options, time.perf_counter())
    except Exception as exc:  # a start or goal in collision, ...: the kernels it reached are loaded
        log.debug("the warm-up query failed: %s", exc)
        return False
    return bool(plan.ok)
