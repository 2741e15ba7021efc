"""``pathgraph.Library``: a library file opened for planning — the user's face of the whole pipeline.

The core keeps the library's data (:class:`pathgraph.library.data.LibraryData`); this adds the robot it was
built for and a planning workspace (planners.planner.Planner), so that ``Library.open(path).plan(start,
goal)`` answers a query. It is the one module of the package that reaches into ``planners`` at module level;
nothing below the faces imports it (docs/DESIGN.md, "The layers and what each may import").
"""

from __future__ import annotations

import logging
import os
import sqlite3
import threading

from planners.experience import learn_from, learnable
from planners.planner import Planner

from pathgraph.errors import PathgraphError
from pathgraph.library.data import LibraryData, check_collision_geometry, load_spheres
from pathgraph.library.sidecar import Sidecar
from pathgraph.plans.plan import Plan
from pathgraph.geometry.robot import Robot, limits_from_params, robot_by_name
from pathgraph.geometry.srdf import target
from pathgraph.library.storage import LibraryChanged, StorageError
from pathgraph.library.sweep import Prepared, SweepIndex, SweepParams, build_index

log = logging.getLogger("pathgraph.learn")

#: Scenes given to Library.prepare that are prepared again on the planner a learn swaps in.
MAX_PREPARED = 8


def library_robot(params: dict) -> Robot:
    """The robot a library was built for, rebuilt from its stored name (robot.robot_by_name: example-robot-data
    name or URDF path, with SRDF) and every stored limit (robot.limits_from_params: libraries stored before the
    limits were have no acceleration or jerk limit); a StorageError if it cannot be, or is not the same robot."""
    name = params["robot"]
    try:
        robot = robot_by_name(name, srdf=params.get("srdf")).with_limits(**limits_from_params(params))
    except Exception as exc:
        raise StorageError(
            f"cannot rebuild the library's robot {name!r} ({exc}); pass robot= to Library.open"
        ) from None
    if robot.identity() != params["robot_identity"]:
        raise StorageError(
            f"the library's robot {name!r} rebuilt here is not the one it was built for "
            f"(identity {robot.identity()} != {params['robot_identity']}); pass robot= to Library.open"
        )
    return robot


def _data_attribute(name: str, doc: str) -> property:
    """A read-only attribute of the library data planned on now."""
    return property(lambda self: getattr(self._state[0], name), doc=doc)


class Library:
    """A primitive library opened for planning: ``plan``, ``retarget``, ``prepare`` — and learning from
    fallback answers (``plan(..., learn=True)``, planners/experience.py).

    What it plans on is one immutable pair, the library's data (a :class:`LibraryData`, ``data``) and its
    Planner (``planner``); a learn that adds primitives builds a new pair and swaps it in whole, under a
    lock. A query reads the pair once, so queries in flight keep the old one. The data's attributes
    (``primitives``, ``segments``, ``switches``, ``graph``, ``digest``, ``learned``, ...) read those of the
    current pair. Opened ``writable``, learned primitives are added to the file (one transaction); otherwise
    they live in memory only and no file is touched.
    """

    robot: Robot

    path = _data_attribute("path", "The library file.")
    params = _data_attribute("params", "The build parameters stored in the file (robot, limits, grid, ...).")
    primitives = _data_attribute("primitives", "The primitive paths, by id.")
    kinds = _data_attribute("kinds", 'Each primitive\'s kind: "hermite", "chain", "user" or "learned".')
    vertex_of = _data_attribute("vertex_of", "Each primitive's (start, end) roadmap vertex (None where none).")
    segments = _data_attribute("segments", "Each primitive's segment data, in order of s.")
    switches = _data_attribute("switches", "The switches: (a, b, s_a, s_b, ratio or None for stop-only).")
    digest = _data_attribute("digest", "The digest of the library's contents.")
    sweep = _data_attribute("sweep", "The swept-volume scene index, or None.")
    graph = _data_attribute("graph", "The switch graph (NetworkX DiGraph).")
    arrays = _data_attribute("arrays", "The switch graph's array form (CSR), which queries search.")
    endpoints = _data_attribute("endpoints", "Each segment's end configurations, tangents and time bound (arrays).")
    node_q = _data_attribute("node_q", "Each node's configuration, rows aligned with arrays.nodes.")
    learned = _data_attribute("learned", "How many primitives were learned from answers.")

    def __init__(self, data: LibraryData, robot: Robot, *, writable: bool = False, **planner_options):
        self.robot = robot
        self.writable = bool(writable)
        self._planner_options = dict(planner_options)
        self._learn_lock = threading.Lock()
        self._prepared: list = []  # scenes given to prepare(): prepared again after a learn
        self._state = (data, Planner(data, robot, **planner_options))

    def counts(self) -> dict:
        """The library's counts (primitives, chains, user and learned primitives, switches by kind)."""
        return self.data.counts()

    def __repr__(self) -> str:
        return repr(self.data)

    @classmethod
    def open(cls, path, robot: Robot | None = None, writable: bool = False, **planner_options) -> "Library":
        """Open a complete library file; ``robot`` defaults to the one it was built for. ``writable``:
        what ``plan(..., learn=True)`` learns is added to the file (else kept in memory only).
        ``sweep=False`` (a planner option) plans without the file's swept-volume index (pathgraph/library/sweep.py)."""
        data = LibraryData.open(path, robot, writable=writable)
        if not data.primitives:
            raise StorageError(f"{path} holds no primitives: nothing to plan with")
        if writable:
            folder = os.path.dirname(os.path.abspath(path))
            if not (os.access(path, os.W_OK) and os.access(folder, os.W_OK)):  # SQLite writes its WAL beside it
                raise StorageError(f"{path} cannot be opened for writing (the file and its folder must be writable)")
        robot = library_robot(data.params) if robot is None else robot
        check_collision_geometry(data.params, robot, path)
        load_spheres(robot, Sidecar(path, writable))  # the sphere model stored beside the library, if it is
        return cls(data, robot, writable=writable, **planner_options)

    @property
    def data(self) -> LibraryData:
        """The library data planned on now."""
        return self._state[0]

    @property
    def planner(self) -> Planner:
        """The planner of the library data planned on now."""
        return self._state[1]

    def ready(self, timeout: float | None = None) -> bool:
        """Wait (at most ``timeout`` s) until the planner's warm-up is done: ``Library.open`` returns before
        the compiled kernels are loaded and the node index is built, which a background thread does (the
        planner option ``warm=False`` leaves them to the first query). A query arriving earlier waits for the
        library query's part of it (``plan.timings["warm"]``; its budget starts after), not for the
        fallback's. True once the whole warm-up has ended."""
        return self.planner.ready(timeout)

    def plan(self, start, goal, scene=None, *, learn: bool = False, **options) -> Plan:
        """A certified plan from ``start`` to ``goal`` (joint configurations, end-effector poses
        ``{"frame", "position", "quaternion"}``, or named states of the robot's SRDF such as ``"ready"``) in
        ``scene`` (a Scene, a dict, or a file path).

        ``learn``: a certified fallback answer is added to the library (:meth:`learn`); the plan's
        ``info`` then says how many primitives were learned (``"learned"``) and why (``"learn"``)."""
        learn = bool(learn) or bool(getattr(options.get("options"), "learn", False))
        plan = self.planner.plan(target(self.robot, start, "start"), target(self.robot, goal), scene, **options)
        if learn:
            self.learn(plan, scene, **options)
        return plan

    def learn(self, plan: Plan, scene=None, **options) -> int:
        """Add the path of ``plan`` — a certified fallback answer to a query in ``scene`` with ``options``
        — to the library as new primitives, unless the library already covers it
        (planners/experience.py); returns how many primitives were added. A failure to learn (the file
        cannot be written, ...) is reported in ``plan.info["learn"]`` and logged, never raised: the plan
        stands."""
        added, reason = 0, learnable(plan)
        if reason is None:
            with self._learn_lock:
                try:
                    added, reason = self._learn(plan, scene, options)
                except (PathgraphError, sqlite3.Error, OSError) as exc:
                    log.warning("learning from a fallback answer failed: %s", exc)
                    reason = f"not learned: {exc}"
                except Exception as exc:  # a bug in learning must not lose the answer
                    log.error("learning from a fallback answer failed", exc_info=exc)
                    reason = f"not learned: internal error: {type(exc).__name__}: {exc}"
        if isinstance(plan.info, dict):
            plan.info["learned"] = added
            plan.info["learn"] = reason
        return added

    def _learn(self, plan, scene, options) -> tuple[int, str]:
        data, planner = self._state
        backend = self._planner_options.get("backend", "coal")
        for attempt in (0, 1):
            try:
                out = learn_from(
                    data.path if self.writable else None,
                    data,
                    self.robot,
                    plan,
                    planner=planner,
                    scene=scene,
                    options=options,
                    backend=backend,
                )
                break
            except LibraryChanged:  # another process learned into the file: take its library
                if attempt:
                    raise
                data = LibraryData.open(data.path, self.robot)
                planner = Planner(data, self.robot, **self._planner_options)
                self._state = (data, planner)
        if out.added:
            if self.writable:
                try:  # the sidecar extended by what was learned (else the next open makes it again)
                    out.library.store_sidecar()
                except OSError as exc:
                    log.warning("the sidecar of %s was not extended: %s", data.path, exc)
            planner = Planner(out.library, self.robot, **self._planner_options)
            for prepared, exact in list(self._prepared):  # warm before it is swapped in
                planner.prepare(prepared, exact)
            self._state = (out.library, planner)
        return out.added, out.reason

    def retarget(self, plan: Plan, t: float, goal, scene=None, **options) -> Plan:
        """Continue the executing ``plan`` from its state at time ``t`` to a new ``goal``."""
        return self.planner.retarget(plan, t, target(self.robot, goal), scene, **options)

    def plan_request(self, request, scene=None, **options) -> Plan:
        """A certified plan for a MoveIt motion plan request: a :class:`~pathgraph.MotionRequest` or its YAML
        file (pathgraph/faces/moveit.py has the rules: budget, scaling, ``start=`` / ``goal=`` overrides)."""
        from pathgraph.faces.moveit import plan_request

        return plan_request(self, request, scene, **options)

    def view(self, plan, scene=None, path=None):
        """The 3-D view of ``plan`` (a Plan, its JSON or a plan file) in ``scene``: a
        :class:`~pathgraph.PlanView`, one self-contained HTML page (shown inline in a notebook), written to
        ``path`` if given (pathgraph/faces/view.py; the ``[view]`` extra)."""
        from pathgraph.faces.view import view_plan

        return view_plan(self.robot, plan, scene, path)

    def prepare(self, scene, exact: bool = True) -> Prepared:
        """Classify all primitives in a scene known in advance. ``exact=True``: every primitive decided
        (the swept-volume index first, the dense check for what it leaves uncertain); ``exact=False``: the
        index alone (uncertain primitives are checked lazily when a route needs them). Returns a
        :class:`~pathgraph.library.sweep.Prepared`: an int, how many primitives are (certainly) blocked, with the
        counts ``free``, ``blocked``, ``uncertain``."""
        result = self.planner.prepare(scene, exact)
        self._prepared = [*self._prepared, (scene, exact)][-MAX_PREPARED:]
        return result

    def build_index(self, params: SweepParams | None = None) -> SweepIndex:
        """Give a library opened without a stored swept-volume index one, built in memory now (nothing is
        written; ``pathgraph index FILE`` stores one); returns it. A library that has one keeps it."""
        with self._learn_lock:
            data, planner = self._state
            if data.sweep is None:
                index = build_index(
                    self.robot,
                    data.primitives,
                    float(data.params["resolution"]),
                    params,
                    self._planner_options.get("backend", data.params.get("backend", "coal")),
                )
                data = data.with_sweep(index)
                planner = Planner(data, self.robot, **self._planner_options)
                for prepared, exact in list(self._prepared):
                    planner.prepare(prepared, exact)
                self._state = (data, planner)
            return data.sweep
