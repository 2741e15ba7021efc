"""The service's planning processes: a fixed pool of them, a bounded queue in front, a deadline per request.

Each planning process opens the library file itself and plans one request at a time, so planning never
holds the serving process's GIL: the event loop answers health checks, metrics and 503 refusals in
milliseconds however busy the planners are, and two processes use two cores. A process keeps the plans it
made (a bounded :class:`PlanStore`); their ids name it (``p<k>-<128 random bits>``), so a retarget goes to
the process holding its plan. A process that dies or overruns its deadline is restarted (its plans are
lost: their ids then give 404); the request it was serving is answered, never dropped.

Answers cross the process boundary as ready-made JSON bytes (:func:`encode`): the serving process only
forwards them.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
import uuid
from collections import OrderedDict, deque
from concurrent.futures import Future
from dataclasses import dataclass, field

from pathgraph._validate import positive_int
from pathgraph.errors import InfeasibleError, InputError, PathgraphError
from pathgraph.geometry.scene import Scene
from pathgraph.library.storage import StorageError

__all__ = ["PlanningPool", "PlanStore", "ServiceError", "encode", "plan_bytes", "start_preload"]

log = logging.getLogger("pathgraph.service")

#: How long a planning process may take to open the library before the pool gives up on it (s).
STARTUP_TIMEOUT = 600.0
#: How much nicer than the serving process the planning processes run (os.nice): when planning takes every
#: core, the event loop still gets one at once, so health checks, metrics and 503s stay fast.
PLANNER_NICENESS = 10
#: A request's deadline: its budget, plus this grace and half the budget again, after which its planning
#: process is killed and restarted (the planner keeps to the budget itself; this bounds a bug).
DEADLINE_GRACE = 1.0
#: How often an idle planning process is looked at (s): one that died while idle is replaced then, not
#: when the next request reaches it.
WATCH_INTERVAL = 0.2

_PLAN_ID = re.compile(r"p(\d+)-[0-9a-f]{32}")


class ServiceError(Exception):
    """An HTTP error answer ``{"detail": {"reason", ...}}``."""

    def __init__(self, status: int, reason: str, headers: dict | None = None, **extra):
        super().__init__(reason)
        self.status, self.reason, self.extra, self.headers = status, reason, extra, headers or {}

    def reply(self) -> tuple:
        return self.status, encode({"detail": {"reason": self.reason, **self.extra}}), self.headers


def _finite(obj):
    """``obj`` with every non-finite float replaced by None (strict JSON has no NaN / Infinity)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):  # numpy scalar or array
        return _finite(obj.tolist())
    return obj


def encode(content) -> bytes:
    """``content`` as strict JSON bytes (non-finite floats become null)."""
    return json.dumps(_finite(content), allow_nan=False, separators=(",", ":"), default=str).encode()


# ============================================================================ the plans a process keeps
def plan_bytes(plan) -> int:
    """Memory a stored plan holds, roughly: its sampled trajectory and its pieces' grids and sets."""
    n = 0
    tr = getattr(plan, "trajectory", None)
    if tr is not None:
        n += sum(getattr(tr, k).nbytes for k in ("t", "s", "sd", "sdd", "q", "dq", "ddq", "tau"))
    for p in getattr(plan, "pieces", ()):
        prof = p.profile
        n += sum(getattr(prof, k).nbytes for k in ("s", "sd", "sdd") if hasattr(getattr(prof, k, None), "nbytes"))
        ras = getattr(prof, "ras", None)
        if ras is not None:
            n += ras.x_lower.nbytes + ras.x_upper.nbytes + ras.plane.rows.P.nbytes * 3
    return n + 4096


class PlanStore:
    """A bounded LRU map plan_id -> (Plan, Scene, owner), safe to share between threads: at most
    ``capacity`` plans and ``max_bytes`` bytes of them (:func:`plan_bytes`; the least recently used go first)."""

    def __init__(self, capacity: int = 256, max_bytes: int = 256 * 1024 * 1024):
        self.capacity = positive_int(capacity, "max_plans")
        self.max_bytes = positive_int(max_bytes, "max_plan_bytes")
        self._items: OrderedDict = OrderedDict()
        self._sizes: dict = {}
        self.bytes = 0
        self._lock = threading.Lock()

    def add(self, plan, scene, owner=None, prefix: str = "") -> str:
        """Store ``plan`` (made in ``scene``) for ``owner`` (the client's token index, None without auth);
        its id is ``prefix`` and 128 random bits."""
        key = prefix + uuid.uuid4().hex
        size = plan_bytes(plan)
        with self._lock:
            self._items[key] = (plan, scene, owner)
            self._sizes[key] = size
            self.bytes += size
            while len(self._items) > 1 and (len(self._items) > self.capacity or self.bytes > self.max_bytes):
                old, _ = self._items.popitem(last=False)
                self.bytes -= self._sizes.pop(old)
        return key

    def get(self, key: str, owner=None):
        """(plan, scene) of ``key`` if ``owner`` stored it, else None (another client's plan is unknown)."""
        with self._lock:
            item = self._items.get(key)
            if item is None or item[2] != owner:
                return None
            self._items.move_to_end(key)
            return item[:2]

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


def unknown_plan(plan_id: str, capacity: int) -> ServiceError:
    return ServiceError(
        404,
        f"unknown plan_id {plan_id!r}: never issued, or evicted (each planning process "
        f"keeps its last {capacity} plans)",
    )


# ============================================================================ inside a planning process
def parse_scene(data) -> Scene:
    """A scene from a request body (None: no obstacles); a 400 for anything else than a scene."""
    if data is None:
        return Scene.empty()
    try:
        return Scene.from_dict(data)
    except PathgraphError as exc:
        raise ServiceError(400, str(exc)) from None
    except Exception as exc:  # a scene pathgraph did not foresee: still the caller's input
        log.warning("unexpected error parsing a scene: %r", exc)
        raise ServiceError(400, f"invalid scene: {type(exc).__name__}: {exc}") from None


class _Planning:
    """One planning process's library and plan store, and how it answers a request."""

    def __init__(self, index: int, lib, store: PlanStore, learn: bool = False, preloaded: bool = False):
        self.index, self.lib, self.store, self.learn = index, lib, store, learn
        self.preloaded = preloaded  # the forkserver's library (faces/preload.py), not opened here

    @classmethod
    def open(cls, index: int, spec: dict) -> "_Planning":
        """The process's library: the forkserver's preloaded one (faces/preload.py) if it is this spec's, else
        opened here."""
        from pathgraph.faces.facade import Library

        preloaded = sys.modules.get("pathgraph.faces.preload")  # imported by the forkserver, if at all
        lib = None if preloaded is None else preloaded.take(spec)
        taken = lib is not None
        if lib is None:
            lib = Library.open(spec["path"], robot=spec["robot"], writable=spec["writable"], **spec["options"])
        return cls(index, lib, PlanStore(spec["max_plans"], spec["max_plan_bytes"]), spec["learn"], taken)

    def state(self) -> dict:
        lib = self.lib
        return {
            "plans": len(self.store),
            "bytes": self.store.bytes,
            "digest": lib.digest,
            "primitives": len(lib.primitives),
            "counts": lib.counts() if self.learn else None,
            "preloaded": self.preloaded,
        }

    def answer(self, kind: str, owner, body: dict, left: float) -> tuple:
        """(status, JSON bytes, headers) of one request; pathgraph's errors become 400 (bad input) or 409
        (infeasible), a bug 500."""
        try:
            if kind == "plan":
                scene = parse_scene(body["scene"])
                plan = self.lib.plan(
                    body["start"],
                    body["goal"],
                    scene,
                    dt=body["dt"],
                    timeout=left,
                    learn=self.learn,
                    profile=body["profile"],
                )
            else:
                item = self.store.get(body["plan_id"], owner)
                if item is None:
                    raise unknown_plan(body["plan_id"], self.store.capacity)
                old, old_scene = item
                scene = old_scene if body["scene"] is None else parse_scene(body["scene"])
                options = {"timeout": left, "profile": body["profile"]}
                if body["dt"] is not None:
                    options["dt"] = body["dt"]
                plan = self.lib.retarget(old, body["t"], body["goal"], scene, **options)
        except ServiceError as exc:
            return exc.reply()
        except InfeasibleError as exc:
            return ServiceError(409, str(exc), plan=None).reply()
        except PathgraphError as exc:
            return ServiceError(400, str(exc)).reply()
        except Exception as exc:
            log.error("internal error while planning", exc_info=exc)
            return ServiceError(500, f"internal error: {type(exc).__name__}: {exc}").reply()
        if plan.ok:
            plan_id = self.store.add(plan, scene, owner, prefix=f"p{self.index}-")
            return 200, encode({"plan_id": plan_id, **plan.to_json()}), {}
        return ServiceError(409, plan.reason or "no plan", plan=plan.to_json()).reply()


def _process_main(conn, index: int, spec: dict) -> None:
    """A planning process: open the library, say ready, then answer requests until told to stop (None)
    or the serving process goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the serving process's to handle
    try:
        os.nice(PLANNER_NICENESS)
    except OSError:  # not allowed here: plan at the same priority
        pass
    logging.basicConfig(level=logging.WARNING, format=f"pathgraph planner {index}: %(levelname)s %(message)s")
    try:
        planning = _Planning.open(index, spec)
    except PathgraphError as exc:  # raised again in the serving process, as it is
        conn.send(("error", exc))
        return
    except Exception as exc:
        conn.send(
            ("error", StorageError(f"a planning process could not open the library: {type(exc).__name__}: {exc}"))
        )
        return
    # warm before it says ready: a process that loaded (on a first run: compiled) its kernels in a request would
    # overrun the request's budget and be restarted (a forkserver's preloaded library is warm already)
    planning.lib.ready(STARTUP_TIMEOUT)
    conn.send(("ready", planning.state()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        status, content, headers = planning.answer(*msg)
        conn.send((status, content, headers, planning.state()))


# ============================================================================ the serving process's side
@dataclass(eq=False)
class Job:
    """A request admitted to the pool: its answer arrives in ``future`` as (status, JSON bytes, headers)."""

    kind: str
    owner: object
    body: dict
    budget: float
    worker: int | None  # the process that must answer it (a retarget), or any
    arrived: float = field(default_factory=time.perf_counter)
    future: Future = field(default_factory=Future)
    started: bool = False


class _Process:
    def __init__(self, index: int):
        self.index = index
        self.process = None
        self.conn = None
        self.state: dict = {}
        self.thread: threading.Thread | None = None


#: The environment variable that gives the forkserver the spec of the library to preload (faces/preload.py).
PRELOAD_ENV = "PATHGRAPH_PRELOAD"


def spec_json(spec: dict) -> str | None:
    """The pool's library spec as the preload reads it (JSON: path, writable, planner options), or None where
    it cannot: a pool given a Robot (its processes then open the library themselves), options not JSON."""
    if spec.get("robot") is not None:
        return None
    try:
        return json.dumps({k: spec[k] for k in ("path", "writable", "options")}, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError):
        return None


def _context(spec: dict):
    """The multiprocessing context of the planning processes: a forkserver (not fork: the server has threads)
    that preloads ``spec``'s library (faces/preload.py), so that every process is a fork sharing it. The
    preload is the forkserver's first: a later pool of another library in the same server opens its own."""
    ctx = multiprocessing.get_context("forkserver")
    text = spec_json(spec)
    if text is not None:
        os.environ[PRELOAD_ENV] = text  # read by the forkserver when it starts (with the first process)
    ctx.set_forkserver_preload(["pathgraph.faces.preload"])
    return ctx


def start_preload(path, writable: bool = False) -> None:
    """Start the planning processes' forkserver now, preloading the library file at ``path`` as a pool of it
    (no robot, default options) will ask (faces/preload.py): it opens the library in its own process while
    the caller goes on (``serve`` imports the web stack meanwhile). A pool of another spec made later in this
    process still works: its processes open their library themselves."""
    from multiprocessing import forkserver

    _context({"path": os.fspath(path), "robot": None, "writable": bool(writable), "options": {}})
    forkserver.ensure_running()


class PlanningPool:
    """``processes`` planning processes for the library file ``path`` and at most ``queue`` more requests
    waiting for one; :meth:`submit` refuses past that (None: answer 503).

    Each process opens ``Library.open(path, robot, writable=writable, **options)``. ``learn``: they add the
    paths of certified fallback answers to the library; one process then plans (a file has one writer),
    whatever ``processes`` says. The processes have opened the library when the constructor returns (one
    that cannot is a StorageError, with its reason)."""

    def __init__(
        self,
        path,
        robot=None,
        *,
        writable: bool = False,
        options: dict | None = None,
        processes: int = 2,
        queue: int = 8,
        learn: bool = False,
        max_plans: int = 256,
        max_plan_bytes: int = 256 * 1024 * 1024,
    ):
        self.check(processes, queue)
        PlanStore(max_plans, max_plan_bytes)  # its checks, here
        if not path:
            raise InputError(
                "the service plans in worker processes, which open the library's file: "
                "this library has none (save it first)"
            )
        if learn and processes > 1:
            log.info("learning: one planning process (the library file has one writer)")
        self.processes, self.queue = self.process_count(processes, learn), queue
        self._spec = {
            "path": os.fspath(path),
            "robot": robot,
            "writable": bool(writable),
            "options": dict(options or {}),
            "learn": bool(learn),
            "max_plans": max_plans,
            "max_plan_bytes": max_plan_bytes,
        }
        self._ctx = _context(self._spec)
        self._cond = threading.Condition()
        self._pending: deque[Job] = deque()
        self._closing = False
        self.admitted = 0  # running or waiting
        self.running = 0
        self.restarts = 0
        self._procs = [_Process(k) for k in range(self.processes)]
        try:
            for p in self._procs:
                self._spawn(p)
            for p in self._procs:
                self._ready(p)
        except BaseException:
            self._stop_processes()
            raise
        for p in self._procs:
            p.thread = threading.Thread(target=self._relay, args=(p,), name=f"pathgraph-planner-{p.index}", daemon=True)
            p.thread.start()

    @staticmethod
    def process_count(processes: int, learn: bool) -> int:
        """How many planning processes a pool of ``processes`` runs: one when learning (one writer)."""
        return 1 if learn else processes

    @staticmethod
    def check(processes, queue) -> None:
        """An InputError unless ``processes`` >= 1 and ``queue`` >= 0 are integers."""
        for name, v, low in (("threads", processes, 1), ("queue", queue, 0)):
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise InputError(f"--{name} must be an integer >= {low}, got {v!r}")

    # ---------------------------------------------------------------- what the service reads
    @property
    def waiting(self) -> int:
        with self._cond:
            return len(self._pending)

    @property
    def plans(self) -> int:
        return sum(p.state.get("plans", 0) for p in self._procs)

    @property
    def plan_bytes(self) -> int:
        return sum(p.state.get("bytes", 0) for p in self._procs)

    @property
    def library_state(self) -> dict:
        """digest, primitives and (learning) counts of the library the processes plan on now."""
        return self._procs[0].state

    def worker_of(self, plan_id: str) -> int | None:
        """The process holding ``plan_id``, or None if no process of this pool issued such an id."""
        m = _PLAN_ID.fullmatch(plan_id)
        return int(m.group(1)) if m and int(m.group(1)) < self.processes else None

    # ---------------------------------------------------------------- admission
    def submit(self, kind: str, owner, body: dict, budget: float, worker: int | None = None) -> Job | None:
        """Admit a request (``kind`` "plan" or "retarget", the body's fields, its budget in seconds), or
        None when every process is busy and the queue is full (or the pool is closing)."""
        job = Job(kind, owner, body, float(budget), worker)
        with self._cond:
            if self._closing or self.admitted >= self.processes + self.queue:
                return None
            self.admitted += 1
            self._pending.append(job)
            self._cond.notify_all()
        return job

    def cancel(self, job: Job) -> bool:
        """Drop ``job`` if it still waits (its client hung up); False once a process has it."""
        with self._cond:
            if job.started or job not in self._pending:
                return False
            self._pending.remove(job)
            self.admitted -= 1
        job.future.cancel()
        return True

    def _take(self, p: _Process) -> Job | str | None:
        """The oldest waiting job process ``p`` may take; "died" when the process died while it waited
        (looked at every WATCH_INTERVAL); None when the pool closes."""
        with self._cond:
            while True:
                if self._closing:
                    return None
                if p.process is not None and not p.process.is_alive():
                    return "died"
                for job in self._pending:
                    if job.worker is None or job.worker == p.index:
                        self._pending.remove(job)
                        job.started = True
                        self.running += 1
                        return job
                self._cond.wait(WATCH_INTERVAL)

    # ---------------------------------------------------------------- the relay threads
    def _relay(self, p: _Process) -> None:
        while True:
            job = self._take(p)
            if job is None:
                return
            if job == "died":  # replaced now, while the other processes keep serving
                self._restart(p, f"exited ({p.process.exitcode}) while idle")
                continue
            try:
                reply = self._run(p, job)
            except Exception as exc:  # a bug here must not lose the request
                log.error("internal error relaying a request", exc_info=exc)
                reply = ServiceError(500, f"internal error: {type(exc).__name__}: {exc}").reply()
            with self._cond:
                self.running -= 1
                self.admitted -= 1
            job.future.set_result(reply)

    def _run(self, p: _Process, job: Job) -> tuple:
        if not p.process.is_alive():  # died while idle: a new one serves this request
            self._restart(p, f"exited ({p.process.exitcode}) while idle")
            if p.conn is None:
                return ServiceError(503, "the service is shutting down", headers={"Retry-After": "1"}).reply()
        waited = time.perf_counter() - job.arrived
        left = job.budget - waited
        if left < 0.05 * job.budget:  # as the planner answers a budget it ran out of: 409
            return ServiceError(
                409,
                f"no plan within the {job.budget:g} s budget: {waited:.3g} s of it passed "
                "waiting for a planning process",
                plan=None,
            ).reply()
        try:
            p.conn.send((job.kind, job.owner, job.body, left))
            if not p.conn.poll(left * 1.5 + DEADLINE_GRACE):
                self._restart(p, f"overran its {job.budget:g} s budget")
                return ServiceError(
                    503,
                    f"planning overran the request's {job.budget:g} s budget; its process was restarted; retry later",
                    headers={"Retry-After": "1"},
                ).reply()
            status, content, headers, state = p.conn.recv()
        except (EOFError, OSError):
            code = p.process.exitcode
            self._restart(p, f"exited ({code})")
            return ServiceError(
                500, f"internal error: the planning process exited ({code}) while planning; it was restarted"
            ).reply()
        p.state = state
        return status, content, headers

    # ---------------------------------------------------------------- processes
    def _spawn(self, p: _Process) -> None:
        parent, child = self._ctx.Pipe()
        p.process = self._ctx.Process(
            target=_process_main, args=(child, p.index, self._spec), name=f"pathgraph-planner-{p.index}", daemon=True
        )
        p.process.start()
        child.close()
        p.conn = parent

    def _ready(self, p: _Process) -> None:
        try:
            if not p.conn.poll(STARTUP_TIMEOUT):
                raise StorageError(f"a planning process did not open {self._spec['path']} in {STARTUP_TIMEOUT:g} s")
            what, detail = p.conn.recv()
        except (EOFError, OSError):
            raise StorageError(
                f"a planning process exited ({p.process.exitcode}) while opening {self._spec['path']}"
            ) from None
        if what != "ready":
            raise detail
        p.state = detail

    def _restart(self, p: _Process, why: str) -> None:
        """Replace process ``p`` (its plans are lost); retried until a new one opens the library."""
        log.error("planning process %d %s: restarting it", p.index, why)
        self.restarts += 1
        self._stop(p)
        while not self._closing:
            try:
                self._spawn(p)
                self._ready(p)
                p.state = {**p.state, "plans": 0, "bytes": 0}
                return
            except StorageError as exc:
                log.error("planning process %d could not restart: %s", p.index, exc)
                self._stop(p)
                time.sleep(1.0)

    @staticmethod
    def _stop(p: _Process, timeout: float = 2.0) -> None:
        if p.conn is not None:
            try:
                p.conn.send(None)
            except (OSError, ValueError):
                pass
        if p.process is not None:
            p.process.join(timeout)
            if p.process.is_alive():
                p.process.kill()
                p.process.join(timeout)
        if p.conn is not None:
            p.conn.close()
        p.conn = p.process = None

    def _stop_processes(self) -> None:
        for p in self._procs:
            self._stop(p)

    def close(self) -> None:
        """Answer what still waits with 503, stop the processes (idempotent)."""
        with self._cond:
            if self._closing:
                return
            self._closing = True
            left = list(self._pending)
            self._pending.clear()
            self.admitted -= len(left)
            self._cond.notify_all()
        for job in left:
            job.future.set_result(
                ServiceError(503, "the service is shutting down", headers={"Retry-After": "1"}).reply()
            )
        for p in self._procs:
            if p.thread is not None and p.thread is not threading.current_thread():
                p.thread.join(60)  # a running request finishes first
        self._stop_processes()


class Starting:
    """The planning pool while its processes open the library, started in a thread (``serve``): :attr:`pool`
    is the pool once every process has opened it; before, a 503 ``{"status": "loading"}`` (Retry-After);
    ``error`` the reason it could not start (then ``on_error`` is called, once)."""

    def __init__(self, make, on_ready=None):
        self._pool: PlanningPool | None = None
        self.error: BaseException | None = None
        self.on_error = None  # called with the error (serve stops the server: the CLI then exits 2)
        self._make, self._on_ready = make, on_ready
        self._thread = threading.Thread(target=self._run, name="pathgraph-loading", daemon=True)
        self._thread.start()

    @classmethod
    def ready(cls, pool: PlanningPool) -> "Starting":
        out = cls.__new__(cls)
        out._pool, out.error, out.on_error, out._thread = pool, None, None, None
        return out

    def _run(self) -> None:
        try:
            pool = self._make()
            if self._on_ready is not None:
                self._on_ready(pool)
            self._pool = pool
        except BaseException as exc:  # reported by /health and the log, then the server stops
            self.error = exc
            log.error("the planning processes could not open the library: %s", exc)
            if self.on_error is not None:
                self.on_error(exc)

    @property
    def loaded(self) -> bool:
        return self._pool is not None

    @property
    def pool(self) -> PlanningPool:
        if self._pool is None:
            if self.error is not None:
                raise ServiceError(503, f"the library could not be opened: {self.error}", library="failed")
            why = "loading the library: the planning processes are opening it"
            raise ServiceError(503, why, {"Retry-After": "1"}, library="loading")
        return self._pool

    def wait(self, timeout: float | None = None) -> PlanningPool | None:
        if self._thread is not None:
            self._thread.join(timeout)
        return self._pool
