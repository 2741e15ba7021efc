"""The bounds on every input, in one place: the Python API, the command line and the HTTP service read them
from here (README "Bounds"). Out of bounds is an InputError naming the bound (exit 2 on the command line,
HTTP 400 or 422 — 413 for a body over MAX_BODY_BYTES), never a MemoryError or a dead process.

=====================  ==============  ==============================================================
bound                  value           what
=====================  ==============  ==============================================================
``DT_MIN``, ``DT_MAX``  1e-4 s, 10 s   the trajectory sampling step ``dt``
``MAX_SAMPLES``        1,000,000       trajectory samples per plan (duration / dt + 1)
``MAX_TIMEOUT``        600 s           a query's wall-clock budget
``MAX_EXPANSIONS``     1,000,000       labels one library search may expand
``MAX_OBSTACLES``      10,000          obstacles (shapes; a mesh is one) in one scene; a workcell's union x instances
``MAX_BODY_BYTES``     8 MiB           an HTTP request body
=====================  ==============  ==============================================================
"""

from __future__ import annotations

import contextlib
import contextvars
from typing import Iterator

DT_MIN, DT_MAX = 1e-4, 10.0
MAX_SAMPLES = 1_000_000
MAX_TIMEOUT = 600.0
MAX_EXPANSIONS = 1_000_000
#: Every backend's checker build is linear in the obstacles (coal keeps them in a coal broad-phase manager,
#: outside pinocchio's GeometryModel, whose build was superlinear); 10,000 build in well under 0.5 s on each
#: (python benchmarks/scene_size.py). A workcell's union scene holds up to MAX_OBSTACLES x its instances.
MAX_OBSTACLES = 10_000
MAX_BODY_BYTES = 8 * 1024 * 1024


def check_samples(duration: float, dt: float) -> None:
    """InputError if sampling ``duration`` seconds every ``dt`` would give more than MAX_SAMPLES points."""
    from pathgraph.errors import InputError

    n = duration / dt + 1.0
    if not n <= MAX_SAMPLES:
        raise InputError(
            f"dt = {dt:g} s would sample the {duration:.4g} s trajectory at {n:.4g} points, more "
            f"than the bound MAX_SAMPLES = {MAX_SAMPLES:,}; choose dt >= {duration / (MAX_SAMPLES - 1):.3g} s"
        )


_INSTANCES: contextvars.ContextVar[int] = contextvars.ContextVar("pathgraph_union_instances", default=1)


@contextlib.contextmanager
def union_of(instances: int) -> Iterator[None]:
    """Within it, a scene may hold MAX_OBSTACLES x ``instances`` obstacles: a workcell's union of its
    instances (``SceneSetChecker``), each of which holds at most MAX_OBSTACLES."""
    token = _INSTANCES.set(max(1, int(instances)))
    try:
        yield
    finally:
        _INSTANCES.reset(token)


def check_obstacles(n: int, where: str = "scene") -> None:
    """InputError if a scene has more than MAX_OBSTACLES obstacles (x the instances in :func:`union_of`)."""
    from pathgraph.errors import InputError

    k = _INSTANCES.get()
    if n > MAX_OBSTACLES * k:
        bound = f"MAX_OBSTACLES = {MAX_OBSTACLES:,}" + (f" x {k} instances" if k > 1 else "")
        raise InputError(f"{where}: {n:,} obstacles, more than the bound {bound}")
