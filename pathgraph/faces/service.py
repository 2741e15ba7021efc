"""The HTTP service behind ``pathgraph serve``: a library opened once, queried over JSON.

Endpoints (all bodies and answers are JSON; the OpenAPI spec is at ``/openapi.json``, docs at ``/docs``):

======  ===========  ==============================================  ==========================================
method  path         body                                            status
======  ===========  ==============================================  ==========================================
GET     /health      --                                              200 ``{"status", "library", "primitives"}``;
                                                                     503 ``{"status": "loading"}`` until the
                                                                     planning processes have opened the library
GET     /library     --                                              200 what ``pathgraph info`` prints
POST    /plan        ``{"start", "goal", "scene"?, "dt"?, ...}``     200 plan, 409 no plan, 400 bad input, 422
POST    /retarget    ``{"plan_id", "t", "goal", "scene"?, ...}``     200 plan, 409 no plan, 404 unknown plan_id,
                                                                     400 bad input, 422
======  ===========  ==============================================  ==========================================

* ``start`` / ``goal``: a joint configuration ``[q1, ..., qn]`` (the library robot's joint order, see
  ``/library``), an end-effector pose ``{"frame"?, "position": [x, y, z], "quaternion": [x, y, z, w]}``
  (``"orientation"`` is accepted instead of ``"quaternion"``; in the robot's root frame), or a named state of
  the robot's SRDF such as ``"ready"`` (an unknown name is a 400 listing the known ones). ``scene``:
  pathgraph's own scene format ``{"obstacles": [...]}`` or a MoveIt planning-scene mapping (``{"world":
  {"collision_objects": ...}}``); omitted or null = no obstacles for ``/plan``, and the scene of the plan
  being retargeted for ``/retarget``. Scene *file paths* are not accepted over HTTP. ``dt``: the sampling step
  of the returned trajectory in seconds, in [1e-4, 10] (default 0.01 for ``/plan``, the old plan's for
  ``/retarget``). ``timeout``: the wall-clock budget of the query in seconds, in (0, 600] (default 5),
  fallback included; a query that runs out of it is a 409 whose reason says so. ``profile``:
  ``"time-optimal"`` or ``"jerk-limited"`` (default: jerk-limited where the library's robot has jerk limits;
  asking for it on a robot without is a 400).
* 200: ``Plan.to_json()`` (ROS ``JointTrajectory`` field names: ``joint_names``, ``points`` with
  ``time_from_start``, ``positions``, ``velocities``, ``accelerations``, ``effort``; plus ``route``,
  ``certificate``, ...) and ``"plan_id"``, the id to retarget it by. Each planning process keeps
  the last ``max_plans`` ok plans it made (least recently used first out); an evicted or never issued id,
  or one of a planning process since replaced, gives 404.
* 409 Conflict: the request is well formed but no certified plan exists (no route, the verifier rejected
  the one found, or an :class:`~pathgraph.errors.InfeasibleError`):
  ``{"detail": {"reason": "...", "plan": Plan.to_json() or null}}``.
* 400: pathgraph rejected an input (wrong number of joints, outside the limits, start or goal in
  collision, malformed scene, an unknown named state, ``t`` outside the plan, ...): ``{"detail": {"reason"}}``.
  An unreachable pose, or a start or goal the torque limits cannot hold against gravity, is a 409.
* 413: the body is over ``MAX_BODY_BYTES`` (8 MiB, pathgraph/bounds.py): ``{"detail": {"reason"}}``, nothing
  read past the bound.
* 422: the body does not have the shape above (missing field, wrong type, unknown field, NaN or infinity,
  invalid JSON): ``{"detail": {"reason": "...", "errors": [{"loc", "msg", "type"}]}}``.
* 500 only for a bug (an exception pathgraph did not raise on purpose), still as JSON
  ``{"detail": {"reason"}}``.

Every answer is strict JSON: non-finite floats in a plan (e.g. an unbounded check value) become null.

* 401: a bearer token is required (``tokens`` / ``--token-file``) and was missing or wrong (all but
  ``GET /health``). 503 with ``Retry-After``: the planning pool and its queue are full, or the request's
  planning process overran its budget and was restarted. A request whose budget passed while it waited in
  the queue is a 409, as one whose planning ran out of it.

Concurrency: /plan and /retarget are planned by a fixed pool of ``threads`` planning processes
(:class:`~pathgraph.faces.pool.PlanningPool`: each opens the library file and plans one request at a time, at a
lower CPU priority) with at most ``queue`` more waiting; this process only parses, admits and forwards, so
it answers at once however busy the planners are. ``GET /metrics``: Prometheus text format
(:class:`Metrics`); one JSON line per request on the ``pathgraph.access`` logger (:class:`Observe`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import time
from typing import Annotated, Any, Literal, Optional, Union

from pathgraph import __version__
from pathgraph._extras import require_extra
from pathgraph.bounds import DT_MAX, DT_MIN, MAX_BODY_BYTES, MAX_TIMEOUT
from pathgraph.errors import InputError
from pathgraph.faces.access import BearerAuth, check_address, is_loopback, read_tokens
from pathgraph.faces.pool import (
    DEADLINE_GRACE,
    PlanningPool,
    PlanStore,
    ServiceError,
    Starting,
    encode,
    unknown_plan,
)

require_extra("service", "pathgraph.faces.service")  # fastapi, uvicorn, prometheus_client: else one clear error

from fastapi import FastAPI, Request  # noqa: E402
from fastapi.exceptions import RequestValidationError  # noqa: E402
from fastapi.responses import Response  # noqa: E402
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator  # noqa: E402


__all__ = ["create_app", "serve", "PlanStore", "PlanningPool"]

access = logging.getLogger("pathgraph.access")
log = logging.getLogger("pathgraph.service")

#: Environment variable through which ``serve(..., workers > 1)`` hands the library path to its workers.
LIBRARY_ENV = "PATHGRAPH_SERVICE_LIBRARY"
#: ... and whether they learn from fallback answers ("1").
LEARN_ENV = "PATHGRAPH_SERVICE_LEARN"
#: Bearer tokens: a file of them (worker processes read it), or one token in PATHGRAPH_TOKEN.
TOKEN_FILE_ENV = "PATHGRAPH_SERVICE_TOKEN_FILE"
#: ... and the planning pool ("threads,queue").
POOL_ENV = "PATHGRAPH_SERVICE_POOL"

#: A JSON number: finite, and not a string or a boolean (strict: "1.5" and true are type errors).
FiniteFloat = Annotated[float, Field(allow_inf_nan=False, strict=True)]


# ============================================================================ request / response models
class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PoseModel(_Body):
    """An end-effector pose (solved by IK): position in metres, unit quaternion [x, y, z, w]."""

    frame: Optional[str] = Field(None, description="frame of the robot to place (default: its end-effector)")
    position: Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
    quaternion: Optional[Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]] = None
    orientation: Optional[Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]] = Field(
        None, description="alias of quaternion (give one of them)"
    )

    @model_validator(mode="after")
    def _one_rotation(self):
        if (self.quaternion is None) == (self.orientation is None):
            raise ValueError("a pose needs exactly one of 'quaternion' or 'orientation' [x, y, z, w]")
        return self

    def to_pose_dict(self) -> dict:
        out = {"position": self.position, "quaternion": self.quaternion or self.orientation}
        if self.frame is not None:
            out["frame"] = self.frame
        return out


Configuration = Annotated[
    list[FiniteFloat], Field(min_length=1, max_length=256, description="joint positions, in the robot's joint order")
]
StateName = Annotated[
    str,
    Field(min_length=1, max_length=128, description="a named state of the library robot's SRDF, e.g. 'ready'"),
]
Target = Annotated[
    Union[
        Annotated[Configuration, Tag("joints")], Annotated[PoseModel, Tag("pose")], Annotated[StateName, Tag("name")]
    ],
    Discriminator(lambda v: "pose" if isinstance(v, (dict, PoseModel)) else "name" if isinstance(v, str) else "joints"),
]
SceneBody = Optional[dict[str, Any]]
Timeout = Annotated[
    float,
    Field(
        gt=0.0,
        le=MAX_TIMEOUT,
        allow_inf_nan=False,
        strict=True,
        description="wall-clock budget of the whole query (s), fallback included",
    ),
]
Dt = Annotated[
    float, Field(ge=DT_MIN, le=DT_MAX, allow_inf_nan=False, strict=True, description="trajectory sampling step (s)")
]
Profile = Optional[Literal["time-optimal", "jerk-limited"]]
_PROFILE = Field(
    None,
    description="velocity profile: 'time-optimal' or 'jerk-limited'; omitted: jerk-limited "
    "where the library's robot has jerk limits, else time-optimal",
)


class PlanRequest(_Body):
    start: Target
    goal: Target
    scene: SceneBody = Field(
        None, description="pathgraph scene {'obstacles': [...]} or a MoveIt planning scene; omitted: no obstacles"
    )
    dt: Dt = 0.01
    timeout: Timeout = 5.0
    profile: Profile = _PROFILE


class RetargetRequest(_Body):
    plan_id: Annotated[str, Field(min_length=1, max_length=128)]
    t: Annotated[float, Field(ge=0.0, allow_inf_nan=False, strict=True, description="time into that plan (s)")]
    goal: Target
    scene: SceneBody = Field(None, description="omitted: the scene the plan was made in")
    dt: Optional[Dt] = Field(None, description="default: the plan's")
    timeout: Timeout = 5.0
    profile: Profile = _PROFILE


class HealthResponse(BaseModel):
    status: str
    library: str
    primitives: int


class TrajectoryPoint(BaseModel):
    time_from_start: float
    positions: list[float]
    velocities: list[float]
    accelerations: list[float]
    effort: list[float]


class PlanResponse(BaseModel):
    plan_id: str
    ok: bool
    reason: Optional[str]
    method: str
    duration: float
    dt: float
    joint_names: list[str]
    points: list[TrajectoryPoint]
    route: list[dict[str, Any]]
    feedback: list[dict[str, Any]]
    certificate: Optional[dict[str, Any]]
    timings: dict[str, Optional[float]]
    info: dict[str, Any]


class ErrorDetail(BaseModel):
    reason: str
    plan: Optional[dict[str, Any]] = None
    errors: Optional[list[dict[str, Any]]] = None


class ErrorResponse(BaseModel):
    detail: ErrorDetail


_ERRORS = {
    400: {"model": ErrorResponse, "description": "pathgraph rejected an input"},
    409: {"model": ErrorResponse, "description": "well formed, but no certified plan exists"},
    422: {"model": ErrorResponse, "description": "malformed body"},
    500: {"model": ErrorResponse, "description": "internal error (a bug)"},
}


# ============================================================================ helpers
def json_response(content, status: int = 200) -> Response:
    return Response(encode(content), status_code=status, media_type="application/json")


def _error_response(status: int, reason: str, **extra) -> Response:
    return json_response({"detail": {"reason": reason, **extra}}, status)


class BodyLimit:
    """ASGI middleware: a request body over ``limit`` bytes is answered 413 with a JSON reason (by its
    Content-Length before anything is read, or once a chunked body passes the limit) and not read further."""

    def __init__(self, app, limit: int = MAX_BODY_BYTES):
        self.app, self.limit = app, int(limit)

    def _reason(self, size: str) -> bytes:
        return json.dumps(
            {
                "detail": {
                    "reason": f"request body of {size} bytes is over the bound MAX_BODY_BYTES = {self.limit:,} bytes"
                }
            }
        ).encode()

    async def _refuse(self, send, size: str) -> None:
        body = self._reason(size)
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                declared = 0
            if declared > self.limit:
                return await self._refuse(send, f"{declared:,}")
        state = {"received": 0, "refused": False}

        async def limited_receive():
            if state["refused"]:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                state["received"] += len(message.get("body", b""))
                if state["received"] > self.limit:
                    state["refused"] = True
                    await self._refuse(send, f"more than {self.limit:,}")
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message):
            if not state["refused"]:  # the 413 went out: what the app says after it is dropped
                await send(message)

        await self.app(scope, limited_receive, guarded_send)


class Metrics:
    """The service's Prometheus metrics (its own registry): requests by endpoint and status, latency,
    planning processes busy and requests waiting, plans stored and their bytes, restarts, the library."""

    ENDPOINTS = ("/health", "/library", "/plan", "/retarget", "/metrics", "/docs", "/openapi.json")

    def __init__(self, info: dict, starting: "Starting", processes: int):
        from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, Info

        def of(name: str):  # a gauge of the pool: 0 while it starts
            return lambda: getattr(starting.pool, name) if starting.loaded else 0

        r = self.registry = CollectorRegistry()
        self.requests = Counter(
            "pathgraph_requests", "HTTP requests answered, by endpoint and status", ["endpoint", "status"], registry=r
        )
        self.latency = Histogram(
            "pathgraph_request_seconds",
            "wall time from request to answer, by endpoint",
            ["endpoint"],
            registry=r,
            buckets=(0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30),
        )
        Gauge("pathgraph_planning_busy", "planning processes computing a plan", registry=r).set_function(of("running"))
        Gauge("pathgraph_queue_depth", "admitted requests waiting for a planning process", registry=r).set_function(
            of("waiting")
        )
        Gauge(
            "pathgraph_planning_threads", "size of the planning pool (processes, one plan at a time each)", registry=r
        ).set(processes)
        Gauge(
            "pathgraph_planner_restarts", "planning processes restarted (died or overran a deadline)", registry=r
        ).set_function(of("restarts"))
        Gauge("pathgraph_plans_stored", "plans kept for /retarget", registry=r).set_function(of("plans"))
        Gauge("pathgraph_plans_bytes", "memory of the plans kept (estimate)", registry=r).set_function(of("plan_bytes"))
        Info("pathgraph_library", "the library served", registry=r).info(
            {
                "digest": str(info.get("digest")),
                "robot": str(info.get("robot")),
                "primitives": str(info.get("primitives")),
            }
        )

    def endpoint(self, path: str) -> str:
        return path if path in self.ENDPOINTS else "other"


class Observe:
    """ASGI middleware: every request counted and timed (:class:`Metrics`) and logged as one JSON line on
    the ``pathgraph.access`` logger (method, path, status, seconds, outcome; never a plan's contents)."""

    def __init__(self, app, metrics: "Metrics"):
        self.app, self.metrics = app, metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t = time.perf_counter()
        status = {"code": 500}

        async def watched_send(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, watched_send)
        finally:
            code, seconds = status["code"], time.perf_counter() - t
            endpoint = self.metrics.endpoint(scope.get("path", ""))
            self.metrics.requests.labels(endpoint, str(code)).inc()
            self.metrics.latency.labels(endpoint).observe(seconds)
            access.info(
                json.dumps(
                    {
                        "method": scope.get("method"),
                        "path": scope.get("path"),
                        "status": code,
                        "seconds": round(seconds, 6),
                        "outcome": _OUTCOMES.get(code, "error" if code >= 500 else "refused"),
                    }
                )
            )


_OUTCOMES = {
    200: "ok",
    400: "bad input",
    401: "unauthorised",
    404: "unknown",
    409: "no plan",
    413: "too large",
    422: "malformed",
    503: "busy",
}


def _target(value):
    return value.to_pose_dict() if isinstance(value, PoseModel) else value


def _validation_summary(errors) -> tuple[str, list[dict]]:
    plain, parts = [], []
    for e in errors:
        loc = [str(x) if not isinstance(x, int) else x for x in e.get("loc", ())]
        msg = str(e.get("msg", "invalid"))
        plain.append({"loc": loc, "msg": msg, "type": str(e.get("type", ""))})
        if e.get("type") == "json_invalid":
            parts.append(f"the body is not valid JSON (error at character {loc[-1]})")
            continue
        where = ".".join(str(x) for x in loc[1:] if x not in ("joints", "pose")) or "body"
        parts.append(f"{where}: {msg}")
    return "malformed request: " + "; ".join(dict.fromkeys(parts)), plain


# ============================================================================ the app
def create_app(
    library,
    *,
    max_plans: int = 256,
    learn: bool = False,
    tokens=None,
    threads: int = 2,
    queue: int = 8,
    max_plan_bytes: int = 256 * 1024 * 1024,
    background: bool = False,
) -> FastAPI:
    """The FastAPI app serving ``library`` (the path of a library file, or a :class:`pathgraph.Library`
    opened from one: its file, robot and planner options are what the planning processes open).

    ``threads``, ``queue``: the planning pool (:class:`~pathgraph.faces.pool.PlanningPool`: ``threads`` processes,
    each planning one request at a time) and how many requests may wait for it; the processes have opened
    the library when this returns (``background=True``, as ``serve`` does: they open it in a thread
    meanwhile; until they have, /health answers 503 ``{"status": "loading"}`` and the other endpoints but
    /metrics 503 with ``detail.library`` "loading"; ``app.state.starting``), and stop when the app shuts down.
    ``learn``: /plan adds the paths of certified fallback answers to the library file (one planning process
    then; ``Library.plan(..., learn=True)``); /health and /library then describe the library grown.
    ``tokens``: bearer tokens, one of which every endpoint but GET /health then requires (:class:`BearerAuth`);
    None or empty: no auth.
    ``max_plans``, ``max_plan_bytes``: the bounds of each process's plan store."""
    from pathgraph.faces.facade import Library
    from pathgraph.library.data import library_info

    if isinstance(library, (str, os.PathLike)):
        path, robot, writable, options = os.fspath(library), None, bool(learn), {}
    elif isinstance(library, Library):
        path, robot, writable, options = library.path, library.robot, library.writable, library._planner_options
    else:
        raise InputError(f"create_app needs a pathgraph.Library (or a library path), got {type(library).__name__}")
    info = library_info(path)  # once: it describes the library loaded, whatever the file becomes
    t_open = time.perf_counter()
    processes = PlanningPool.process_count(threads, learn)
    log.info(
        "loading %s (%s primitives) in %d planning process%s…",
        path,
        f"{info.get('primitives', 0):,}",
        processes,
        "" if processes == 1 else "es",
    )

    def make() -> PlanningPool:
        return PlanningPool(
            path,
            robot,
            writable=writable,
            options=options,
            processes=threads,
            queue=queue,
            learn=learn,
            max_plans=max_plans,
            max_plan_bytes=max_plan_bytes,
        )

    described = {"info": info, "loaded": info.get("digest")}

    def on_ready(pool: PlanningPool) -> None:
        log.info("ready in %.1f s", time.perf_counter() - t_open)
        loaded = described["loaded"] = pool.library_state["digest"]
        if info.get("digest") != loaded:
            described["info"] = {**info, "digest": loaded, "note": "the file changed since it was loaded"}

    if background:
        starting = Starting(make, on_ready)
    else:
        pool = make()
        on_ready(pool)
        starting = Starting.ready(pool)
    metrics = Metrics(described["info"], starting, processes)

    @contextlib.asynccontextmanager
    async def lifespan(_app):
        try:
            yield
        finally:
            pool = await asyncio.get_running_loop().run_in_executor(None, starting.wait)
            if pool is not None:
                await asyncio.get_running_loop().run_in_executor(None, pool.close)

    app = FastAPI(
        title="pathgraph",
        version=__version__,
        lifespan=lifespan,
        description="Certified kinodynamic plans from a pathgraph primitive library "
        f"({info.get('robot')}, {info.get('primitives')} primitives).",
    )
    app.state.library = library
    app.state.starting = starting
    if not background:
        app.state.pool = starting.pool
    app.state.metrics = metrics
    app.add_middleware(BodyLimit, limit=MAX_BODY_BYTES)
    if tokens:
        app.add_middleware(BearerAuth, tokens=list(tokens))  # before the body: nothing is read before it
    app.add_middleware(Observe, metrics=metrics)  # outermost: every answer counted and logged

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        reason, errors = _validation_summary(exc.errors())
        return _error_response(422, reason, errors=errors)

    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError):
        response = _error_response(exc.status, exc.reason, **exc.extra)
        response.headers.update(exc.headers)
        return response

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception):  # a bug: still JSON
        log.error("internal error on %s %s", request.method, request.url.path, exc_info=exc)
        return _error_response(500, f"internal error: {type(exc).__name__}: {exc}")

    async def planned(request: Request, kind: str, body: dict, budget: float, worker=None) -> Response:
        """The answer of the planning pool to one request: a 503 (Retry-After) at once when every process
        is busy and the queue is full; a request whose client hangs up while it waits leaves the queue."""
        pool = starting.pool
        job = pool.submit(kind, _owner(request), body, budget, worker)
        if job is None:
            raise ServiceError(
                503,
                f"busy: all {pool.processes} planning processes and the queue of {pool.queue} are taken; retry later",
                headers={"Retry-After": "1"},
            )
        fut = asyncio.wrap_future(job.future)
        give_up = job.arrived + 1.5 * budget + DEADLINE_GRACE + 10.0  # its process never came back
        while True:
            done, _ = await asyncio.wait({fut}, timeout=0.05)
            if done:
                status, content, headers = fut.result()
                return Response(content, status_code=status, headers=headers, media_type="application/json")
            if not job.started:
                if await request.is_disconnected() and pool.cancel(job):
                    raise ServiceError(499, "the client hung up while its request waited")
                if time.perf_counter() > give_up and pool.cancel(job):
                    raise ServiceError(
                        503, "no planning process took the request in time; retry later", headers={"Retry-After": "1"}
                    )

    @app.get("/metrics", summary="Prometheus metrics (text format)")
    def metrics_endpoint():
        from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

        return Response(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)

    @app.get("/health", response_model=HealthResponse, summary="Liveness and the library served")
    def health():
        if not starting.loaded:  # 503 until every planning process has opened the library and warmed it
            failed = starting.error is not None
            body = {"status": "failed" if failed else "loading", "reason": str(starting.error) if failed else None}
            headers = {} if failed else {"Retry-After": "1"}
            return Response(encode(body), status_code=503, headers=headers, media_type="application/json")
        state = starting.pool.library_state
        return {"status": "ok", "library": state["digest"], "primitives": state["primitives"]}

    @app.get("/library", response_model=dict[str, Any], summary="What `pathgraph info` prints")
    def library_endpoint():
        state, info = starting.pool.library_state, described["info"]
        if state["digest"] == described["loaded"]:
            return json_response(info)
        return json_response({**info, **(state.get("counts") or {}), "digest": state["digest"]})  # learned

    @app.post(
        "/plan",
        response_model=None,
        summary="A certified plan from start to goal",
        responses={200: {"model": PlanResponse, "description": "the plan (ROS JointTrajectory fields)"}, **_ERRORS},
    )
    async def plan(body: PlanRequest, request: Request):
        fields = {
            "start": _target(body.start),
            "goal": _target(body.goal),
            "scene": body.scene,
            "dt": body.dt,
            "profile": body.profile,
        }
        return await planned(request, "plan", fields, body.timeout)

    @app.post(
        "/retarget",
        response_model=None,
        summary="Continue a plan from its state at time t to a new goal",
        responses={
            200: {"model": PlanResponse, "description": "the new plan; its time 0 is t of the old"},
            404: {"model": ErrorResponse, "description": "unknown (or evicted) plan_id"},
            **_ERRORS,
        },
    )
    async def retarget(body: RetargetRequest, request: Request):
        worker = starting.pool.worker_of(body.plan_id)
        if worker is None:
            raise unknown_plan(body.plan_id, max_plans)
        fields = {
            "plan_id": body.plan_id,
            "t": body.t,
            "goal": _target(body.goal),
            "scene": body.scene,
            "dt": body.dt,
            "profile": body.profile,
        }
        return await planned(request, "retarget", fields, body.timeout, worker)

    return app


# ============================================================================ serving
def _owner(request: Request):
    """The index of the client's bearer token (None without auth)."""
    return getattr(request.state, "owner", None)


def app_from_env() -> FastAPI:
    """App factory of the worker processes of ``serve(..., workers > 1)`` (library path from the env)."""
    path = os.environ.get(LIBRARY_ENV)
    if not path:
        raise InputError(f"{LIBRARY_ENV} is not set: start the service with pathgraph.faces.service.serve")
    tokens = read_tokens(os.environ.get(TOKEN_FILE_ENV) or None)
    threads, queue = (int(v) for v in os.environ.get(POOL_ENV, "2,8").split(","))
    return create_app(path, learn=os.environ.get(LEARN_ENV) == "1", tokens=tokens, threads=threads, queue=queue)


def _announce_on_stderr() -> None:
    """The service's own INFO lines ("loading ...", "ready in ...") on stderr beside uvicorn's, once."""
    if not any(getattr(h, "pathgraph", False) for h in log.handlers):
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s:     pathgraph: %(message)s"))
        handler.pathgraph = True
        log.addHandler(handler)
    if log.level == logging.NOTSET or log.level > logging.INFO:
        log.setLevel(logging.INFO)


def serve(
    library_path,
    host: str = "127.0.0.1",
    port: int = 8000,
    workers: int = 1,
    log_level: str = "info",
    learn: bool = False,
    token_file=None,
    insecure: bool = False,
    threads: int = 2,
    queue: int = 8,
) -> None:
    """Open the library at ``library_path`` and serve it with uvicorn until interrupted; ``learn``: open
    it for writing and add the paths of fallback answers to it (see :func:`create_app`).

    ``workers > 1`` starts that many processes (each opens the library; plans and ``plan_id`` are per
    process, so retarget needs sticky routing — prefer one worker, which serves requests in parallel).
    ``token_file`` (else the environment variable PATHGRAPH_TOKEN): bearer tokens, one per line, required by
    every endpoint but GET /health. Binding to an address other than loopback without a token is refused
    (an InputError, before the library is opened) unless ``insecure``; an address that cannot be bound (the
    port in use, ...) is a :class:`BindError`, before the library is opened too."""
    import uvicorn

    from pathgraph.faces.facade import Library
    from pathgraph.library.data import library_info

    if not isinstance(host, str) or not host:
        raise InputError(f"--host must be a host name or address, got {host!r}")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f"--port must be an integer in [0, 65535] (0: any free port), got {port!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be a positive integer, got {workers!r}")
    tokens = read_tokens(token_file)
    if not tokens and not is_loopback(host):
        if not insecure:
            raise InputError(
                f"refusing to serve on {host} without a token: anyone who reaches the port could "
                "command the arm (--token-file FILE or PATHGRAPH_TOKEN; --insecure to serve anyway)"
            )
        log.warning("serving on %s without authentication (--insecure): anyone who reaches the port may plan", host)
    PlanningPool.check(threads, queue)  # before the library is opened
    check_address(host, port)
    _announce_on_stderr()
    path = os.path.abspath(os.fspath(library_path))
    if workers == 1:
        # the address is bound at once; /health answers 503 {"status": "loading"} until every planning process
        # has opened the library ("ready in X s"); if they cannot, the server stops and this raises why
        app = create_app(path, learn=learn, tokens=tokens, threads=threads, queue=queue, background=True)
        server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level=log_level))
        starting = app.state.starting
        starting.on_error = lambda exc: setattr(server, "should_exit", True)
        if starting.error is None:
            server.run()
        if starting.error is not None:
            raise starting.error
        return
    if not library_info(path)["complete"]:  # fail here, not in every worker
        Library.open(path)
    os.environ[LIBRARY_ENV] = path
    os.environ[LEARN_ENV] = "1" if learn else "0"
    if token_file is not None:
        os.environ[TOKEN_FILE_ENV] = os.path.abspath(os.fspath(token_file))
    os.environ[POOL_ENV] = f"{threads},{queue}"
    uvicorn.run(
        "pathgraph.faces.service:app_from_env", factory=True, host=host, port=port, workers=workers, log_level=log_level
    )
