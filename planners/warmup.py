"""Warming a planner up (docs/DESIGN.md, decision 13): everything a first query would otherwise pay for — numba
loading the compiled kernels from its on-disk cache (compiling them on a fresh checkout), the node index,
the verifier's own geometry — paid on a background thread that ``Planner`` starts, so that
``Library.open`` returns at once. Queries wait for the library query's part (``plan.timings["warm"]``) and
their budgets start after; the fallback's kernels and modules load last, and queries do not wait for them
(a fallback that comes first waits on numba's compile lock instead); ``Planner.ready`` waits for the end.
"""

from __future__ import annotations

import atexit
import gc
import logging
import threading
import time

import numpy as np

log = logging.getLogger("pathgraph.planner")

__all__ = ["warm_up", "warm_kernels", "kernels_cached", "warm_query", "release_freed_memory"]


def warm_up(planner, warmed: threading.Event, finished: threading.Event | None = None) -> None:
    """Load the kernels of ``planner``'s queries, build its node index and answer one small query
    (:func:`warm_query`); set ``warmed``; then load the fallback's kernels and modules, and set ``finished``.
    Failures are logged, never raised: a query loads what it needs itself, the warm-up only moves that cost.

    At the end of the first warm-up in a process the objects alive are moved out of the garbage collector's
    generations (:func:`_freeze_once`)."""
    try:
        cached = kernels_cached(planner)
        _library_kernels(planner, prefill=True)
        planner.index
        if cached:
            warm_query(planner)
        else:  # its kernels compile in it: a budget for that (in 2 s it did not reach the exact pass's and the
            warm_query(planner, timeout=_COMPILE_TIMEOUT)  # profile's, compiled then in the first real query)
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
        _freeze_once()
        if finished is not None:
            finished.set()


#: Kernels a query runs, called from Python (numba caches each on disk, keyed by its file's modification time
#: and size and by numba's version: an edit or an upgrade leaves a file's kernels to compile again at once;
#: one never run has no cache at all). :func:`kernels_cached` adds the sphere model's build where the robot has
#: no model yet and the jerk-limited erosion where its profile is jerk-limited.
_ENTRY_KERNELS = (
    ("pathgraph.geometry.clearance", "_motion_rows"),
    ("pathgraph.geometry.clearance", "_shift_kernel"),
    ("pathgraph.geometry.clearance", "cover_balls"),
    ("pathgraph.geometry.ik", "_dls"),
    ("pathgraph.geometry.narrowphase", "tri_tri"),
    ("pathgraph.geometry.path", "_spline_coefficients"),
    ("pathgraph.geometry.path", "_spline_eval"),
    ("pathgraph.geometry.path", "_spline_jet"),
    ("pathgraph.geometry.path", "polynomial_samples"),
    ("pathgraph.geometry.separation", "_verdicts"),
    ("pathgraph.geometry.sphere_kernels", "_check_serial"),
    ("pathgraph.library.sweep", "_obstacle_kernel"),
    ("pathgraph.phase.coefficients", "_fused_parallel"),
    ("pathgraph.phase.recursion", "admissible_many"),
    ("pathgraph.phase.recursion", "backward_one"),
    ("pathgraph.phase.recursion", "profile_one"),
    ("pathgraph.phase.recursion", "transfer_many"),
    ("planners.attach", "_k_nearest"),
    ("planners.connect", "_rounds"),
    ("planners.connect", "_shortcut"),
    ("planners.labels", "run"),
    ("planners.lazy", "_reopen"),
    ("planners.lazy", "_shortest"),
)


#: The budget of :func:`warm_kernels`' query, which compiles what it runs on a first run (a minute or more).
_COMPILE_TIMEOUT = 600.0


def kernels_cached(planner) -> bool:
    """True if numba's on-disk cache holds every kernel a query of ``planner`` may run (for these sources and
    this numba): a query then loads what it runs, milliseconds a kernel. False on a first run after an install
    or an edit — or when numba's cache cannot be read (its layout is not public API: in doubt, compile first)."""
    import importlib

    from pathgraph.plans.jerk import resolve_profile

    entries = list(_ENTRY_KERNELS)
    if "spheres" not in planner.robot._derived:  # the model built at the first check (not read with the library)
        entries.append(("pathgraph.geometry.spheres", "_tree_kernel"))
    if resolve_profile(planner.robot, None) == "jerk-limited":
        entries.append(("planners.search", "_window_min"))
    try:
        for module, name in entries:
            if not getattr(importlib.import_module(module), name)._cache._cache_file._load_index():
                return False
    except Exception:  # noqa: BLE001 - any failure to read the cache means: compile first
        return False
    return True


def warm_kernels(planner) -> None:
    """On a first run after an install or an edit (:func:`kernels_cached` False), compile every kernel a
    query may run (the search's, the spheres', the index's, the dynamics', then one small library query's —
    the exact pass's recursions, the attachment sets' transfer maps, the lazy route's search — and the
    spline's and the fallback's), but no pair-table proofs: what a process that asks one query (the CLI's
    ``plan``) pays before the query, so that the query's budget never holds a compile (without the small
    query, the README's crate query on an empty numba cache compiled the exact pass in its budget and found
    no plan). With the cache filled, nothing: the query loads the kernels it runs (a free-space plan needs
    neither the search's nor the fallback's; loading every kernel first cost ~1 s of a ~2 s command)."""
    if kernels_cached(planner):
        return
    _library_kernels(planner, prefill=False)
    warm_query(planner, timeout=_COMPILE_TIMEOUT)  # what the library's kernels leave: the query path's own
    _fallback_kernels(planner)


def _library_kernels(planner, prefill: bool) -> None:
    from pathgraph.geometry.collision import warm_samples
    from pathgraph.geometry.ik import warm as warm_ik
    from pathgraph.phase.dynamics import warm as warm_dynamics

    planner.search.warm()
    warm_ik(planner.robot)  # the approach configurations' inverse kinematics
    warm_samples()  # path checks' samples of the query's Hermite primitives
    _spline_kernels(planner.robot.dof)  # a route drawn tight is a spline (and a fallback's path)
    if planner.backend == "spheres":
        from pathgraph.geometry.sphere_checker import warm

        warm(planner.robot, prefill=prefill)  # the sphere model built and its kernels loaded
        from .connect import warm as warm_connect

        warm_connect(planner.robot, search=False)  # the compiled shortcut a library query's tight drawing runs
    if planner.sweep_index is not None:
        planner.sweep_index.warm()
    warm_dynamics(planner.robot)  # the coefficients' kernels (pathgraph.phase.coefficients)


def _spline_kernels(dof: int) -> None:
    """SplinePath's kernels: its coefficients, its values, its jets."""
    from pathgraph.geometry.path import SplinePath

    path = SplinePath(np.array([np.zeros(dof), np.full(dof, 0.1), np.full(dof, 0.3)]))
    path.jet(np.linspace(0.0, 1.0, 3))
    path(np.linspace(0.0, 1.0, 3))


def _fallback_kernels(planner) -> None:
    """A fallback's compiled RRTConnect."""
    if planner.backend == "spheres":
        from .connect import warm as warm_connect

        warm_connect(planner.robot)


_FROZEN = threading.Event()


def _freeze_once() -> None:
    """``gc.freeze()``, once per process: a full collection over the ~210,000 objects of an open 5,000-primitive
    Panda library took ~135 ms, a pause in whichever query set it off (one in ~40 warm bookshelf queries);
    frozen, it takes microseconds, and forked planning processes share the frozen pages, which no collection
    touches. Frozen objects are never collected by the cycle collector (reference counts still free them), so
    an object in a reference cycle alive then and dropped later stays allocated: hence once, when the first
    library is warm (45 unreachable objects at that moment after that library and one plan), not at every
    open (a process that opens and drops libraries would keep each one's cycles)."""
    if not _FROZEN.is_set():
        _FROZEN.set()
        gc.freeze()
        # thawed at exit, so that the interpreter's last collection frees them as before (else nanobind, which
        # OMPL's bindings use, reports every frozen instance of theirs as leaked, on stderr)
        atexit.register(gc.unfreeze)


def release_freed_memory() -> None:
    """Give the memory the warm-up allocated and freed back to the OS (glibc's ``malloc_trim``): its compile
    and query temporaries, in this thread's malloc arena, would otherwise stay resident (~20 MB of the
    Panda's ~105 MB). Nothing where the C library is not glibc."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


def warm_query(planner, timeout: float = 2.0) -> bool:
    """Answer one query without obstacles between two configurations near the ends of a library segment
    (attach, sets, search, timing and the certificate, on the verifier's geometry): every kernel of a
    library query loaded. True if it gave a plan; no fallback, a budget of ``timeout`` s."""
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
    options = PlanOptions.of(None, timeout=timeout, fallback=False, prefer_direct=False, direct=False)
    try:
        plan = planner._plan(ends[0], ends[1], None, options, time.perf_counter())
    except Exception as exc:  # a start or goal in collision, ...: the kernels it reached are loaded
        log.debug("the warm-up query failed: %s", exc)
        return False
    return bool(plan.ok)
