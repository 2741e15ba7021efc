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
``MAX_OBSTACLES``      1,000           obstacles (shapes; a mesh is one) in one scene
``MAX_BODY_BYTES``     8 MiB           an HTTP request body
=====================  ==============  ==============================================================
"""

from __future__ import annotations

DT_MIN, DT_MAX = 1e-4, 10.0
MAX_SAMPLES = 1_000_000
MAX_TIMEOUT = 600.0
MAX_EXPANSIONS = 1_000_000
#: A collision checker's build grows superlinearly in its obstacles (pinocchio's GeometryModel, per obstacle
#: added): 1,000 in 0.19 s, 2,000 in 1.1 s, 3,000 in 5.3 s (python benchmarks/scene_size.py).
MAX_OBSTACLES = 1_000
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


def check_obstacles(n: int, where: str = "scene") -> None:
    """InputError if a scene has more than MAX_OBSTACLES obstacles."""
    from pathgraph.errors import InputError

    if n > MAX_OBSTACLES:
        raise InputError(f"{where}: {n:,} obstacles, more than the bound MAX_OBSTACLES = {MAX_OBSTACLES:,}")
