"""Build a primitive library: roadmap -> tangent-consistent primitives checked for collision -> reach-avoid
data -> switches -> one SQLite file. Resumable stage by stage and chunk by chunk; the same seed and
parameters give the same library (the same digest) on any number of local workers or on Dask.
"""

from __future__ import annotations

import json
import math
import os
import sys
import multiprocessing as mp
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from pathgraph._extras import require_extra
from pathgraph._threads import set_threads
from pathgraph.errors import InputError
from pathgraph.geometry.path import PiecewisePath, check_path, path_from_dict, path_to_dict
from pathgraph.geometry.robot import Robot, is_urdf_path
from pathgraph.library.data import write_sidecar
from pathgraph.library.segment import segment_data, split_point, split_segment_data
from pathgraph.library.storage import EDGE_COLLIDES, EDGE_MISALIGNED, EDGE_VALID, LibraryFile, blob, stored_path, unblob
from pathgraph.library.switching import (
    ENDPOINT_TOL,
    find_endpoint_switches,
    tangent_ratio,
    tangent_ratios,
    user_switches,
)
from library_builders.roadmap import Roadmap, build_roadmap, edge_path, edge_ranks, reverse, sample_configurations
from library_builders.workcell import task_region_vertices

EDGE_CHUNK = 256  # roadmap edges per unit of collision work
SEGMENT_CHUNK = 512  # primitives per unit of reach-avoid work
WORKCELL_PRIMITIVES_PER_VERTEX = (
    8.0  # measured on box_panda 1-30 -> 31-50: 4, 6, 8 (with k 8, 8, 12) gave 7, 9, 11 of 20
)
WORKCELL_K = 12
#: Stored with the options: a file built by another version of the builder's algorithm is not resumed.
BUILDER_VERSION = 3


@dataclass(frozen=True)
class BuildOptions:
    """What a library depends on; stored in the file and compared on resume."""

    primitives: int
    seed: int = 0
    k: int | None = None  # roadmap neighbours (default 8; 12 for a workcell with tasks)
    n_grid: int = 100  # grid intervals of every primitive's sets
    resolution: float = 0.02  # joint-space collision-check resolution (rad, infinity norm)
    backend: str = "coal"
    n_starts: int = 16  # transfer-map samples
    chains: float = 0.2  # share of the primitives that are chains of two edges through a vertex
    scenes: tuple = ()  # instances of the workcell (pathgraph Scenes): primitives free in one of them
    tasks: tuple = ()  # example queries (pathgraph.geometry.tasks.Task): roadmap vertices where the work is

    def __post_init__(self):
        from pathgraph._validate import finite_number, positive_int
        from pathgraph.geometry.collision import BACKENDS
        from pathgraph.geometry.scene import Scene
        from pathgraph.geometry.tasks import Task

        for name, kind in (("scenes", Scene), ("tasks", Task)):
            value = getattr(self, name)
            if isinstance(value, (str, bytes, kind)) or not hasattr(value, "__iter__"):
                raise InputError(f"{name} must be a list of {kind.__name__} objects, got {value!r}"[:300])
            value = tuple(value)
            bad = [type(v).__name__ for v in value if not isinstance(v, kind)]
            if bad:
                raise InputError(f"{name} must hold {kind.__name__} objects, got {bad[0]}")
            object.__setattr__(self, name, value)
        if self.k is None:  # a workcell's scenes block about half of the edges: more neighbours
            object.__setattr__(self, "k", WORKCELL_K if self.tasks else 8)
        for name in ("primitives", "k", "n_grid", "n_starts"):
            positive_int(getattr(self, name), f"--{name.replace('_', '-')}")
        if self.n_starts < 2:
            raise InputError(f"n_starts must be at least 2, got {self.n_starts}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise InputError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if finite_number(self.resolution, "--resolution") <= 0:
            raise InputError(f"--resolution must be positive, got {self.resolution}")
        if not 0.0 <= finite_number(self.chains, "chains") < 1.0:
            raise InputError(f"chains must lie in [0, 1), got {self.chains}")
        if self.backend not in BACKENDS:
            raise InputError(f"unknown collision backend {self.backend!r}; choose from {', '.join(BACKENDS)}")

    def stored(self) -> dict:
        """The options as stored in the library file: scenes by digest, tasks by count and digest."""
        from pathgraph.geometry.tasks import tasks_digest

        d = {k: v for k, v in self.__dict__.items() if k not in ("scenes", "tasks")}
        d["scenes"] = [sc.digest() for sc in self.scenes]
        d["tasks"] = {"count": len(self.tasks), "digest": tasks_digest(self.tasks) if self.tasks else None}
        return d

    def n_vertices(self) -> int:
        if self.tasks:
            # a workcell: a scene blocks about half of the edges, so a vertex needs more of them than in
            # free space for the roadmap to stay connected (about 5 primitives per vertex, measured)
            return max(8, math.ceil(self.primitives / WORKCELL_PRIMITIVES_PER_VERTEX))
        # both directions of ~0.65 k/2 usable edges per vertex (alignment and collision drop some)
        return max(8, math.ceil(1.6 * self.primitives / (0.65 * self.k)))


@dataclass
class BuildSummary:
    path: str
    primitives: int
    requested: int
    switches: dict
    seconds: float
    resumed: bool
    digest: str
    timings: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- work units (run anywhere)
_WORKER: dict = {}


def _make_checker(robot: Robot, scenes: tuple, backend: str):
    """The build's checker: robot only, one scene, or free in at least one of the workcell's instances."""
    from pathgraph.geometry.collision import SceneSetChecker, make_checker

    if len(scenes) > 1:
        return SceneSetChecker(robot, scenes, backend)
    return make_checker(robot, scenes[0] if scenes else None, backend)


def _init_worker(robot: Robot, scenes: tuple, backend: str) -> None:
    """Per-process state: the robot and a collision checker (pinocchio Data is not shareable)."""
    _WORKER["robot"] = robot
    _WORKER["checker"] = _make_checker(robot, scenes, backend)


def _init_pool_worker(robot: Robot, scenes: tuple, backend: str) -> None:
    """A local worker process: one thread in the kernels, since the workers already share the cores; any
    CPU affinity inherited from a parent whose OpenMP threads were bound is lifted."""
    os.sched_setaffinity(0, range(os.cpu_count() or 1))
    set_threads(1)
    _init_worker(robot, scenes, backend)


def _state(robot=None, scenes=(), backend="coal"):
    if "robot" not in _WORKER or (robot is not None and _WORKER["robot"] is not robot):
        _init_worker(robot, scenes, backend)
    return _WORKER["robot"], _WORKER["checker"]


def check_edges(task) -> list[tuple[int, int]]:
    """[(edge id, status)] for a chunk of roadmap edges: alignment, then dense collision of the curve.

    The last item of every task is the worker context: None where the process was initialised
    (locally, or a pool initializer), the scattered (robot, scene, backend) on Dask."""
    edges, vertices, tangents, resolution, ctx = task
    _, checker = _state(*ctx) if ctx is not None else _state()
    roadmap = Roadmap(vertices, tangents, np.zeros((0, 2), np.int64))
    out = []
    for eid, i, j in edges:
        path = edge_path(roadmap, i, j)
        if path is None:
            out.append((eid, EDGE_MISALIGNED))
        else:
            out.append((eid, EDGE_VALID if checker.path_valid(path, resolution) else EDGE_COLLIDES))
    return out


def compute_segments(task):
    """[(primitive id, [SegmentData per segment between its switch points])] for a chunk of primitives."""
    items, n_grid, n_starts, ctx = task
    robot, _ = _state(*ctx) if ctx is not None else _state()
    whole = [(pid, stored_path(kind, params)) for pid, kind, params, splits in items if not splits]
    out = dict(
        zip(
            [pid for pid, _ in whole],
            ([d] for d in segment_data(robot, [p for _, p in whole], n_grid=n_grid, n_starts=n_starts))
            if whole
            else [],
        )
    )
    for pid, kind, params, splits in items:
        if splits:
            out[pid] = split_segment_data(robot, stored_path(kind, params), splits, n_grid=n_grid, n_starts=n_starts)
    return [(pid, out[pid]) for pid, *_ in items]


def _remote(fn, task, ctx):
    """One work unit on a Dask worker: ``task`` with the worker's context in its last place."""
    return fn(task[:-1] + (ctx,))


class _Runner:
    """Maps work units over the current process, local worker processes, or a Dask cluster."""

    def __init__(
        self, robot, scenes: tuple, backend, workers: int = 1, scheduler: str | None = None, in_process: bool = True
    ):
        self.ctx = (robot, scenes, backend)
        self.pool = self.client = self._checker = None
        if scheduler is not None:
            require_extra("dask", "a library build on a Dask scheduler")
            from distributed import Client

            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
            self.remote_ctx = self.client.scatter([self.ctx], broadcast=True)[0]
            self.in_flight = 4 * max(1, len(self.client.scheduler_info().get("workers", {})))
        elif workers > 1 or not in_process:
            self.pool = ProcessPoolExecutor(
                workers, mp_context=mp.get_context("spawn"), initializer=_init_pool_worker, initargs=self.ctx
            )
        else:
            _init_worker(*self.ctx)

    @property
    def checker(self):
        """A collision checker for work done in this process (the worker's own when work runs here)."""
        if self.local:
            return _WORKER["checker"]
        if self._checker is None:
            self._checker = _make_checker(*self.ctx)
        return self._checker

    @property
    def local(self) -> bool:
        """Work runs in this process (its checker is ``_WORKER['checker']``)."""
        return self.pool is None and self.client is None

    def map(self, fn, tasks):
        """Results in the order of ``tasks``, yielded as soon as each (and all before it) is done."""
        if self.client is not None:
            # a window of units in flight, each its own small graph: one graph of a stage's units is tens of MB at
            # 100,000 primitives (Dask warns), and scattering them all keeps every unit on the workers at once
            window: deque = deque()
            for t in tasks:
                window.append(self.client.submit(_remote, fn, t, self.remote_ctx, pure=False))
                if len(window) >= self.in_flight:
                    yield window.popleft().result()
            while window:
                yield window.popleft().result()
        elif self.pool is not None:
            yield from self.pool.map(fn, tasks)
        else:
            for t in tasks:
                yield fn(t)

    def close(self):
        if self.pool is not None:
            self.pool.shutdown()
        if self.client is not None:
            self.client.close()


class _Progress:
    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.t0 = time.perf_counter()

    def __call__(self, stage: str, done: int, total: int):
        if not self.enabled:
            return
        width = 30
        filled = int(width * done / max(total, 1))
        sys.stderr.write(
            f"\r{stage:<12} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} "
            f"{time.perf_counter() - self.t0:6.1f} s"
        )
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _within_limits(robot: Robot, path, k: int):
    """``path`` if it stays inside the joint limits (checked at 1,001 points), else an InputError."""
    s = np.linspace(0.0, 1.0, 1001)
    q = path(s)
    out = (q < robot.position_lower - 1e-9) | (q > robot.position_upper + 1e-9)
    if out.any():
        i, j = np.argwhere(out)[0]
        raise InputError(
            f"user path {k} leaves the joint limits: {robot.joint_names[j]} = {q[i, j]:.4g} at "
            f"s = {s[i]:.3g}, limits [{robot.position_lower[j]:.4g}, {robot.position_upper[j]:.4g}]"
        )
    return path


# ----------------------------------------------------------------------------- the build
def build_library(
    robot: Robot,
    out: str,
    options: BuildOptions,
    scene=None,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
    robot_name: str | None = None,
    user_paths=(),
    in_process: bool = True,
) -> BuildSummary:
    """Build (or resume) the library ``out`` for ``robot``.

    Without a scene the library serves any scene (checked at query time). With one (``scene``, or one in
    ``options.scenes``) its colliding primitives are dropped. With several (a workcell's instances) a
    primitive is kept where it is free in at least one of them, and ``options.tasks`` (example queries)
    put roadmap vertices at and around the tasks' ends and in their end-effector region
    (library_builders/workcell.py). Tasks are resolved, and rejected if an end collides in every scene, before
    any file is written.

    ``user_paths``: primitives of any pathgraph path type added to the roadmap's; their switches with each
    other and with the roadmap primitives (anywhere along them) come from ``find_switches``.
    ``workers=1`` works in this process, whose kernels use every core; ``in_process=False`` puts even one
    worker in a process of its own (single-threaded, like each of several workers).
    """
    if workers < 1:
        raise InputError(f"--workers must be a positive integer, got {workers}")
    if scheduler is not None:  # before any file is written
        require_extra("dask", "a library build on a Dask scheduler")
    user = [path_to_dict(_within_limits(robot, check_path(p, robot.dof), k)) for k, p in enumerate(user_paths)]
    scenes = ((scene,) if scene is not None else ()) + options.scenes
    if len({s.digest() for s in scenes}) < len(scenes):
        raise InputError("the same scene is given twice")
    ends = None
    if options.tasks:
        from pathgraph.geometry.collision import make_checker
        from pathgraph.geometry.tasks import resolve_tasks

        checkers = [make_checker(robot, s, options.backend) for s in scenes] or [
            make_checker(robot, None, options.backend)
        ]
        ends = resolve_tasks(robot, options.tasks, checkers).reshape(-1, robot.dof)
    t0 = time.perf_counter()
    params = {
        "robot": robot_name or robot.name,
        "robot_identity": robot.identity(),
        "dof": robot.dof,
        "joint_names": robot.joint_names,
        **robot.limit_params(),  # every limit: Library.open rebuilds the robot with exactly these
        "constraints": list(robot.available_constraints),
        "scene": scenes[0].digest() if len(scenes) == 1 else None,
        "user_primitives": user,
        "builder": BUILDER_VERSION,
        **options.stored(),
    }
    geometry = robot.collision_geometry()
    if geometry is not None:  # the files' geometry the library is built with (outside the digest)
        params["collision_geometry"] = {**geometry, "report": robot.collision_report()}
    if robot_name is not None and is_urdf_path(robot_name) and robot.srdf is not None:
        params["srdf"] = os.path.abspath(robot.srdf)  # Library.open rebuilds the robot from these
    lib, resumed = LibraryFile.create_or_resume(out, params)
    show = _Progress(progress)
    runner = None
    timings = {}
    try:
        runner = _Runner(robot, scenes, options.backend, workers, scheduler, in_process)
        t = time.perf_counter()
        if not lib.stage_done("roadmap"):
            _stage_roadmap(lib, robot, options, runner, ends, scenes)
        timings["roadmap"] = time.perf_counter() - t
        t = time.perf_counter()
        _stage_edges(lib, options, runner, show)
        timings["collision"] = time.perf_counter() - t
        if not lib.stage_done("primitives"):
            _stage_primitives(lib, options, user, runner)
        t = time.perf_counter()
        if not lib.stage_done("switches"):
            _stage_switches(lib)
        timings["switches"] = time.perf_counter() - t
        t = time.perf_counter()
        _stage_segments(lib, options, runner, show)
        timings["reach_avoid"] = time.perf_counter() - t
        t = time.perf_counter()
        if not lib.stage_done("sweep"):
            _stage_sweep(lib, robot, options, runner, show)
        timings["sweep"] = time.perf_counter() - t
        with lib.transaction() as c:
            lib.set_meta(c, "complete", True)
            lib.store_digest(c)  # read back by every open (pathgraph info --verify recomputes it)
        counts = lib.counts()
        t = time.perf_counter()
        write_sidecar(out, robot)  # what an open would derive, stored beside the file
        timings["sidecar"] = time.perf_counter() - t
        return BuildSummary(
            out,
            counts["primitives"],
            options.primitives,
            counts["switches"],
            time.perf_counter() - t0,
            resumed,
            lib.stored_digest(),
            timings,
        )
    finally:
        if runner is not None:
            runner.close()
        lib.close()


def _stage_roadmap(
    lib: LibraryFile,
    robot: Robot,
    options: BuildOptions,
    runner: _Runner,
    ends: np.ndarray | None = None,
    scenes: tuple = (),
) -> None:
    """Vertices (uniform; for a workcell with tasks, at and around the tasks first: library_builders/workcell.py),
    their k nearest neighbours and tangents."""
    if ends is None:
        V = sample_configurations(
            robot.position_lower, robot.position_upper, options.n_vertices(), runner.checker.valid_many, options.seed
        )
        kinds, first = None, np.zeros((0, 2), np.int64)
    else:
        V, kinds, first = task_region_vertices(
            robot, runner.checker, ends, options.n_vertices(), options.seed, scenes, options.resolution, options.backend
        )
    roadmap = build_roadmap(V, options.k, first)
    with lib.transaction() as c:
        lib.write_vertices(roadmap.vertices, roadmap.tangents)
        lib.write_edges(roadmap.edges)
        if kinds is not None:
            lib.set_meta(c, "vertex_kinds", kinds)
            lib.set_meta(c, "first_edges", first.tolist())
        lib.mark_stage(c, "roadmap")


def _stage_edges(lib: LibraryFile, options: BuildOptions, runner: _Runner, show) -> None:
    total = lib.row_count("edges")
    todo = lib.read_unchecked_edges()
    if not todo:
        return
    V, T = lib.read_vertices()
    tasks = [(todo[c : c + EDGE_CHUNK], V, T, options.resolution, None) for c in range(0, len(todo), EDGE_CHUNK)]
    done = total - len(todo)
    for result in runner.map(check_edges, tasks):
        with lib.transaction():
            lib.write_edge_status(result)
        done += len(result)
        show("collision", done, total)


def _stage_primitives(lib: LibraryFile, options: BuildOptions, user: list[dict], runner: _Runner) -> None:
    """Both directions of every valid edge, in edge order; chains of two of them that pass straight
    through a vertex (the ``chains`` share of the count); then the user's primitives that are free of
    collision at the build's resolution (robot and scene)."""
    V, T = lib.read_vertices()
    roadmap = Roadmap(V, T, np.zeros((0, 2), np.int64))
    n_chains = int(round(options.chains * options.primitives))
    n_edges = options.primitives - n_chains
    valid = lib.read_edges(EDGE_VALID)
    # nearest neighbours first, so that every vertex gets its shortest edges before any vertex gets long
    # ones (edges along the tasks' solutions first of all)
    rank = edge_ranks(V, np.array([(i, j) for _, i, j in valid], dtype=np.int64).reshape(-1, 2), options.k)
    first = {tuple(e) for e in (lib._meta_raw("first_edges") or [])}
    order = sorted(range(len(valid)), key=lambda e: (-1 if tuple(valid[e][1:]) in first else int(rank[e]), e))
    candidates = []  # both directions of every valid edge, by rank
    for e in order:
        eid, i, j = valid[e]
        fwd = edge_path(roadmap, i, j)
        candidates += [(i, j, eid, fwd), (j, i, eid, reverse(fwd))]
    chosen = candidates[:n_edges]
    leaving: dict[int, list[int]] = {}
    for k, (a, *_) in enumerate(chosen):
        leaving.setdefault(a, []).append(k)
    chains = []
    for u, v, _, p in chosen:  # p ends at v: continue straight through v
        for m in leaving.get(v, []):
            w, q = chosen[m][1], chosen[m][3]
            if len(chains) < n_chains and w != u and tangent_ratio(p(1.0, 1), q(0.0, 1)) is not None:
                chains.append((u, w, PiecewisePath.chain([p, q])))
    chosen = candidates[: options.primitives - len(chains)]  # too few chains: more single edges instead
    rows = [
        (k, "hermite", a, b, eid, blob(np.concatenate([p.q0, p.q1, p.dq0, p.dq1])))
        for k, (a, b, eid, p) in enumerate(chosen)
    ]
    rows += [
        (len(rows) + k, "chain", u, w, None, json.dumps(path_to_dict(c), sort_keys=True).encode())
        for k, (u, w, c) in enumerate(chains)
    ]
    for d in user:
        if runner.checker.path_valid(path_from_dict(d), options.resolution):
            rows.append((len(rows), "user", None, None, None, json.dumps(d, sort_keys=True).encode()))
    with lib.transaction() as c:
        lib.write_primitives(rows)
        lib.mark_stage(c, "primitives")


def _splits(lib: LibraryFile) -> dict[int, list[float]]:
    """Interior switch points of each primitive (where a switch leaves or enters it)."""
    out: dict[int, set] = {}
    for sw in lib.read_switches():
        for p, s in ((sw.a, sw.s_a), (sw.b, sw.s_b)):
            if 0.0 < s < 1.0:
                out.setdefault(p, set()).add(float(s))
    return {p: sorted(v) for p, v in out.items()}


def _stage_segments(lib: LibraryFile, options: BuildOptions, runner: _Runner, show) -> None:
    total = lib.row_count("primitives")
    todo = [(r.id, r.kind, r.params) for r in lib.read_primitives_without_segments()]
    if not todo:
        return
    splits = _splits(lib)
    items = [(pid, kind, params, splits.get(pid, [])) for pid, kind, params in todo]
    tasks = [
        (items[c : c + SEGMENT_CHUNK], options.n_grid, options.n_starts, None)
        for c in range(0, len(items), SEGMENT_CHUNK)
    ]
    done = total - len(todo)
    for result in runner.map(compute_segments, tasks):
        with lib.transaction():
            lib.write_segments(result)
        done += len(result)
        show("reach-avoid", done, total)


def sweep_rows_task(task) -> list[tuple]:
    """The stored index rows of a chunk of primitives (pathgraph/library/sweep.py); the worker keeps one row
    maker per index parameters. The last item of the task is the worker context, as for check_edges."""
    from pathgraph.library.sweep import SweepParams, sweep_chunk, sweeper

    params, resolution, backend, chunk, ctx = task
    robot, _ = _state(*ctx) if ctx is not None else _state()
    key = ("sweeper", json.dumps(params, sort_keys=True), resolution, backend)
    sw = _WORKER.get(key)
    if sw is None:
        sw = _WORKER[key] = sweeper(robot, SweepParams(**params), resolution, backend)
    return sweep_chunk(sw, chunk)


def _stage_sweep(lib: LibraryFile, robot: Robot, options: BuildOptions, runner: _Runner, show) -> None:
    """The swept-volume scene index of every primitive (pathgraph/library/sweep.py), a chunk per transaction;
    the chunks over the runner's worker processes (or Dask) when it has them, as the other stages'."""
    from dataclasses import asdict

    from pathgraph.library.sweep import index_library

    rows = None
    if not runner.local:

        def rows(params, resolution, backend, chunks):
            return runner.map(sweep_rows_task, [(asdict(params), resolution, backend, c, None) for c in chunks])

    index_library(lib, robot, backend=options.backend, progress=show, rows=rows)
    with lib.transaction() as c:
        lib.mark_stage(c, "sweep")


def _chain_joint_switches(paths, chain_ids, starts, ends, d0, d1, tol: float = ENDPOINT_TOL):
    """Switches at the vertices inside chains: onto primitives leaving there, from primitives ending
    there, and between chains passing through the same vertex (k-d trees; tangents classified at once)."""
    if not chain_ids:
        return []
    joints = [(c, float(s)) for c in chain_ids for s in paths[c].breaks[1:-1]]
    jq = np.array([paths[c](s) for c, s in joints])
    jd = np.array([paths[c](s, 1) for c, s in joints])
    pairs = []  # (a, b, s_a, s_b, tangent of a, tangent of b)
    for (c, s), q, dq, on_start, on_end, on_joint in zip(
        joints,
        jq,
        jd,
        cKDTree(starts).query_ball_point(jq, tol),
        cKDTree(ends).query_ball_point(jq, tol),
        cKDTree(jq).query_ball_point(jq, tol),
    ):
        pairs += [(c, b, s, 0.0, dq, d0[b]) for b in on_start if b != c]
        pairs += [(a, c, 1.0, s, d1[a], dq) for a in on_end if a != c]
        pairs += [(c, joints[k][0], s, joints[k][1], dq, jd[k]) for k in on_joint if joints[k][0] != c]
    if not pairs:
        return []
    ratio, ok = tangent_ratios(np.array([p[4] for p in pairs]), np.array([p[5] for p in pairs]))
    return [
        (int(a), int(b), s_a, s_b, float(r) if k else None) for (a, b, s_a, s_b, _, _), r, k in zip(pairs, ratio, ok)
    ]


def _stage_switches(lib: LibraryFile) -> None:
    rows = [(r.id, r.kind, r.params) for r in lib.read_primitives()]
    dof = lib.meta("params")["dof"]
    n = len(rows)
    starts, ends, d0, d1 = (np.empty((n, dof)) for _ in range(4))
    paths: list = [None] * n  # built only where needed (chains, user primitives)
    for pid, kind, params in rows:
        if kind == "hermite":  # endpoints and end tangents are the stored parameters
            starts[pid], ends[pid], d0[pid], d1[pid] = unblob(params).reshape(4, dof)
        else:
            p = paths[pid] = stored_path(kind, params)
            starts[pid], ends[pid], d0[pid], d1[pid] = p(0.0), p(1.0), p(0.0, 1), p(1.0, 1)
    found = [(a, b, 1.0, 0.0, r) for a, b, r in find_endpoint_switches(starts, ends, d0, d1)]
    found += _chain_joint_switches(paths, [pid for pid, kind, _ in rows if kind == "chain"], starts, ends, d0, d1)
    users = [pid for pid, kind, _ in rows if kind == "user"]
    if users:
        paths = [p if p is not None else stored_path(k, x) for p, (_, k, x) in zip(paths, rows)]
        found += user_switches(paths, users)
    n_grid = lib.meta("params")["n_grid"]
    with lib.transaction() as c:
        lib.write_switches((a, b, split_point(s_a, n_grid), split_point(s_b, n_grid), r) for a, b, s_a, s_b, r in found)
        lib.mark_stage(c, "switches")
