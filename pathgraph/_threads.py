"""The one owner of pathgraph's thread count and of its OpenMP setting.

OpenMP wait policy: pinocchio's ``rneaInParallel`` and ``computeCollisionsInParallel`` run on libgomp. With
its default wait policy (spinning), a worker thread that the OS put on the caller's CPU stalls every call
(~8 ms whatever the batch size; seen in about half of the processes on a 2-vCPU machine). Passive waiting
avoids that without pinning threads to cores (OMP_PROC_BIND=true also cures it, but pins the main thread,
and every thread and child process it starts, to one core). So this module sets ``OMP_WAIT_POLICY=passive``
unless it is set; ``pathgraph/__init__.py`` imports it before anything loads pinocchio. Set OMP_WAIT_POLICY
yourself before importing pinocchio to choose otherwise.

Thread count: the OpenMP threads of the batched dynamics (``Robot.rnea``), of the coal checker's batches
and the threads of the fused coefficient pass and the other numba kernels: the CPU count up to 8, until
:func:`set_threads` changes it (1 in worker processes that already share the cores). Readers call
:func:`threads` when they need it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "passive")

#: The thread count a process starts with.
DEFAULT_THREADS = max(1, min(os.cpu_count() or 1, 8))
_threads = DEFAULT_THREADS


def threads() -> int:
    """The thread count pathgraph's parallel kernels use now (see the module docstring)."""
    return _threads


def set_threads(n: int) -> None:
    """Threads of the batched rnea (pinocchio's rneaInParallel), of the coal checker's batches (checkers made
    from now on), of the fused coefficient pass and of numba's parallel kernels run from the calling thread;
    1 in worker processes that share cores. At least 1."""
    global _threads
    _threads = max(1, int(n))
    import numba  # numba's own count is per thread: this sets the calling thread's, for its prange kernels

    numba.set_num_threads(min(_threads, numba.config.NUMBA_NUM_THREADS))


_POOL = None  # (pid, ThreadPoolExecutor) of batch_pool


def batch_pool():
    """The threads the chunks of a batch run on (compiled kernels that release the GIL: the spheres backend's
    checks), shared by every caller in the process and made on first use."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        from concurrent.futures import ThreadPoolExecutor

        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=8, thread_name_prefix="pathgraph-batch"))
    return _POOL[1]


def release_batch_pool() -> None:
    """End the batch threads (made again when next needed): before a fork (faces/preload.py), which copies no
    thread. A forked child drops its parent's pool unused (a pool's threads live in the process that made it)."""
    global _POOL
    got, _POOL = _POOL, None
    if got is not None and got[0] == os.getpid():
        got[1].shutdown(wait=True)


os.register_at_fork(after_in_child=release_batch_pool)
