"""The planning pool's forkserver preload (faces/pool.py): the library opened and warmed once, before any
planning process exists, so that each of them is a fork that shares it.

``PlanningPool`` starts its processes from a multiprocessing *forkserver* that imports this module first. At
import it reads the pool's library spec from ``PATHGRAPH_PRELOAD`` (JSON: path, robot name, writable,
planner options), opens the library (``Library.open``), answers one small query (planners/warmup.py, on
this thread) and waits for pathgraph's background threads to end: the planning processes forked from it
then start with the library, its robot, the verifier's geometry and numba's loaded kernels in pages they
share with it (copy-on-write) — no process opens, loads or compiles anything of its own
(:func:`take`). numba's threading layer is set to ``workqueue`` here: its default OpenMP layer kills a
process forked after a parallel kernel ran (GNU OpenMP is not fork-safe); each planning process runs one
query at a time, which is all workqueue supports.

Nothing here raises: a library that cannot be opened is opened again by each planning process, which then
reports why, as without a preload.
"""

from __future__ import annotations

import json
import logging
import os
import threading

log = logging.getLogger("pathgraph.serve")

_preloaded: tuple | None = None  # (key, Library)


def _key(spec: dict) -> tuple | None:
    """What makes a preloaded library the one ``spec`` asks for: its spec and the file's state now."""
    from pathgraph.faces.pool import spec_json

    text = spec_json(spec)
    try:
        st = os.stat(spec["path"])
    except (OSError, KeyError, TypeError):
        return None
    return text, os.path.realpath(spec["path"]), st.st_size, st.st_mtime_ns, st.st_ino


def preload(text: str | None = None) -> bool:
    """Open and warm the library of the spec ``text`` (default: ``PATHGRAPH_PRELOAD``); True if it is kept.
    Only the forkserver imports this module (the serving process reads :func:`take` through sys.modules)."""
    from pathgraph.faces.pool import PRELOAD_ENV

    global _preloaded
    text = os.environ.get(PRELOAD_ENV) if text is None else text
    if not text:
        return False
    try:
        import numba

        numba.config.THREADING_LAYER = "workqueue"  # before any parallel kernel runs (module docstring)
        from pathgraph.faces.facade import Library
        from planners.warmup import warm_up

        spec = json.loads(text)
        key = _key(spec)
        options = {**spec["options"], "warm": False}
        lib = Library.open(spec["path"], writable=spec["writable"], **options)
        from pathgraph import _threads

        threads = _threads.threads()
        _threads.set_threads(1)  # no OpenMP team here: GNU OpenMP's threads do not survive a fork either
        try:
            warm_up(lib.planner, threading.Event())  # here, on this thread: nothing runs once the forks begin
        finally:
            _threads.set_threads(threads)
        _threads.release_batch_pool()  # a fork copies no thread: they end here, and start again in each process
        for t in threading.enumerate():  # the pair tables' prefill, ...: finished before any fork
            if t is not threading.current_thread() and t.name.startswith("pathgraph-"):
                t.join()
        _preloaded = (key, lib)
        return True
    except Exception as exc:  # each planning process opens the library itself, and says what is wrong
        log.warning("preloading the library for the planning processes failed: %s", exc)
        return False


def take(spec: dict):
    """The preloaded library if it is the one ``spec`` asks for, the file unchanged since (a learn, a
    rebuild: opened again), else None."""
    if _preloaded is None or spec.get("options", {}).get("warm") is False:
        return None
    key, lib = _preloaded
    return lib if key is not None and key == _key(spec) else None


preload()
