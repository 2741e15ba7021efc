"""The HTTP service (pathgraph.faces.service): a real uvicorn server on loopback, real requests with httpx."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pinocchio as pin
import pytest
import uvicorn

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.geometry.collision import make_checker
from pathgraph.library.data import library_info
from pathgraph.plans.plan import Plan
from pathgraph.faces.pool import PlanStore, _finite
from pathgraph.faces.service import create_app

pytestmark = pytest.mark.service

ROS_POINT_FIELDS = {"time_from_start", "positions", "velocities", "accelerations", "effort"}


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def library(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("service") / "panda.db")
    build_library(panda, out, BuildOptions(primitives=200, seed=5, n_grid=50))
    return pg.Library.open(out)


@contextlib.contextmanager
def running(app):
    """``app`` served by a real uvicorn server in a background thread on a free loopback port (port 0: the
    OS picks); yields its base URL."""
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not srv.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.01)
    port = srv.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        srv.should_exit = True
        thread.join(10)


@pytest.fixture(scope="module")
def server(library):
    with running(create_app(library, max_plans=64)) as base:
        yield base


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server, timeout=30) as c:
        yield c


@pytest.fixture(scope="module")
def configs(library):
    """Random collision-free configurations in the middle of the joint ranges (seeded)."""
    robot = library.robot
    checker = make_checker(robot)
    rng = np.random.default_rng(11)
    lo, hi = robot.position_lower, robot.position_upper
    out = []
    while len(out) < 24:
        q = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=robot.dof)
        if checker.is_valid(q):
            out.append(q)
    return out


def _ok_plan(r: httpx.Response) -> dict:
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/json")
    body = r.json()
    assert body["ok"] and body["certificate"]["passed"] and isinstance(body["plan_id"], str)
    return body


def _error(r: httpx.Response, *statuses) -> str:
    """The reason of an error answer: JSON, one of ``statuses``, never a 5xx."""
    assert r.status_code < 500, r.text
    assert r.status_code in statuses, (r.status_code, r.text)
    assert r.headers["content-type"].startswith("application/json")
    reason = r.json()["detail"]["reason"]
    assert isinstance(reason, str) and reason
    return reason


# ----------------------------------------------------------------------------- read-only endpoints
@pytest.mark.slow
def test_health(client, library):
    r = client.get("/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "library": library.digest, "primitives": len(library.primitives)}
    assert len(library.primitives) == 200


@pytest.mark.slow
def test_library_info(client, library):
    r = client.get("/library")
    assert r.status_code == 200
    info = r.json()
    assert info == json.loads(json.dumps(library_info(library.path)))
    assert info["robot"] == "panda" and info["dof"] == 7 and info["complete"] and info["digest"] == library.digest
    limits = info["limits"]  # the limits in force (Franka's), None where there is none
    assert limits["torque_upper"] == list(library.robot.torque_bounds[1])
    assert limits["acceleration"] == list(library.robot.acceleration_limit)
    assert limits["jerk"] == list(library.robot.jerk_limit)


def test_openapi_lists_the_endpoints(client):
    r = client.get("/openapi.json")
    assert r.status_code == 200
    spec = r.json()
    assert spec["info"]["title"] == "pathgraph" and spec["info"]["version"] == pg.__version__
    paths = spec["paths"]
    assert {"/health", "/library", "/plan", "/retarget"} <= set(paths)
    assert set(paths["/health"]) == {"get"} and set(paths["/library"]) == {"get"}
    assert set(paths["/plan"]) == {"post"} and set(paths["/retarget"]) == {"post"}
    assert {"200", "400", "409", "422"} <= set(paths["/plan"]["post"]["responses"])
    assert "404" in paths["/retarget"]["post"]["responses"]
    schemas = spec["components"]["schemas"]
    assert {"start", "goal", "scene", "dt", "timeout", "profile"} == set(schemas["PlanRequest"]["properties"])
    assert {"plan_id", "t", "goal"} <= set(schemas["RetargetRequest"]["properties"])


# ----------------------------------------------------------------------------- planning
def test_plan_between_free_configurations(client, library, configs):
    q0, q1 = configs[0], configs[1]
    body = _ok_plan(client.post("/plan", json={"start": q0.tolist(), "goal": q1.tolist()}))
    assert body["joint_names"] == list(library.robot.joint_names)
    points = body["points"]
    assert len(points) > 2 and all(set(p) == ROS_POINT_FIELDS for p in points)
    assert points[0]["time_from_start"] == 0.0
    assert points[-1]["time_from_start"] == pytest.approx(body["duration"])
    assert all(len(p[k]) == 7 for p in points for k in ROS_POINT_FIELDS - {"time_from_start"})
    np.testing.assert_allclose(points[0]["positions"], q0, atol=1e-9)
    np.testing.assert_allclose(points[-1]["positions"], q1, atol=1e-6)
    np.testing.assert_allclose(points[-1]["velocities"], 0.0, atol=1e-6)
    assert body["dt"] == 0.01 and body["route"] and body["certificate"]["checks"]["collision"]["passed"]


def test_plan_dt_and_pose_goal(client, library, configs):
    robot = library.robot
    q0, q1 = configs[2], configs[3]
    body = _ok_plan(client.post("/plan", json={"start": q0.tolist(), "goal": q1.tolist(), "dt": 0.05}))
    assert body["dt"] == 0.05 and len(body["points"]) <= body["duration"] / 0.05 + 2
    # the goal as an end-effector pose (IK on the server)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q1)
    xyzquat = pin.SE3ToXYZQUAT(data.oMf[robot.ee_frame_id])
    pose = {"position": list(xyzquat[:3]), "quaternion": list(xyzquat[3:])}
    body = _ok_plan(client.post("/plan", json={"start": q0.tolist(), "goal": pose}))
    q_end = np.array(body["points"][-1]["positions"])
    pin.framesForwardKinematics(robot.model, data, q_end)
    np.testing.assert_allclose(data.oMf[robot.ee_frame_id].translation, xyzquat[:3], atol=1e-3)


def test_retarget(client, configs):
    plan = _ok_plan(client.post("/plan", json={"start": configs[4].tolist(), "goal": configs[5].tolist()}))
    T = plan["duration"]
    # at the end of the motion (at rest at the old goal): a new plan from there
    new = _ok_plan(
        client.post("/retarget", json={"plan_id": plan["plan_id"], "t": T, "goal": configs[6].tolist(), "dt": 0.02})
    )
    assert new["plan_id"] != plan["plan_id"] and new["dt"] == 0.02
    np.testing.assert_allclose(new["points"][0]["positions"], configs[5], atol=1e-9)
    np.testing.assert_allclose(new["points"][-1]["positions"], configs[6], atol=1e-6)
    # a retargeted plan is stored too: it can be retargeted in turn
    again = _ok_plan(
        client.post("/retarget", json={"plan_id": new["plan_id"], "t": new["duration"], "goal": configs[4].tolist()})
    )
    np.testing.assert_allclose(again["points"][0]["positions"], configs[6], atol=1e-9)
    # in mid-motion (at sample times): a plan that continues from the robot's state without stopping, or a
    # 409 with the planner's reason (never a 5xx); at least one of three must be possible
    joined = 0
    for frac in (0.25, 0.5, 0.75):
        mid = plan["points"][int(frac * len(plan["points"]))]
        r = client.post(
            "/retarget", json={"plan_id": plan["plan_id"], "t": mid["time_from_start"], "goal": configs[6].tolist()}
        )
        if r.status_code == 200:
            moving = _ok_plan(r)
            np.testing.assert_allclose(moving["points"][0]["positions"], mid["positions"], atol=1e-8)
            np.testing.assert_allclose(moving["points"][0]["velocities"], mid["velocities"], atol=1e-8)
            np.testing.assert_allclose(moving["points"][-1]["positions"], configs[6], atol=1e-6)
            assert np.abs(mid["velocities"]).max() > 1e-3  # it was moving
            joined += 1
        else:
            _error(r, 409)
    assert joined >= 1
    # t outside the plan: bad input
    assert "outside the plan" in _error(
        client.post("/retarget", json={"plan_id": plan["plan_id"], "t": T + 1, "goal": configs[6].tolist()}), 400
    )
    # unknown plan id
    assert "unknown plan_id" in _error(
        client.post("/retarget", json={"plan_id": "nope", "t": 0.0, "goal": configs[6].tolist()}), 404
    )


def test_retarget_before_the_motion_starts(client, configs):
    plan = _ok_plan(client.post("/plan", json={"start": configs[4].tolist(), "goal": configs[5].tolist()}))
    new = _ok_plan(client.post("/retarget", json={"plan_id": plan["plan_id"], "t": 0.0, "goal": configs[6].tolist()}))
    np.testing.assert_allclose(new["points"][0]["positions"], configs[4], atol=1e-9)


def test_plan_store_is_a_bounded_lru():
    store = PlanStore(2)
    a, b = store.add("A", None), store.add("B", None)
    assert store.get(a) == ("A", None)  # a is now the most recent
    c = store.add("C", None)
    assert store.get(b) is None and store.get(a) is not None and store.get(c) is not None and len(store) == 2
    with pytest.raises(pg.InputError):
        PlanStore(0)


def test_plan_store_is_bounded_by_bytes(library, configs):
    plan = library.plan(configs[0], configs[1])
    from pathgraph.faces.pool import plan_bytes

    size = plan_bytes(plan)
    assert size > plan.trajectory.q.nbytes
    store = PlanStore(100, max_bytes=int(2.5 * size))
    ids = [store.add(plan, None) for _ in range(5)]
    assert len(store) == 2 and store.bytes <= 2.5 * size
    assert store.get(ids[0]) is None and store.get(ids[-1]) is not None


# ----------------------------------------------------------------------------- bad input
def _bodies(q0, q1):
    s, g = q0.tolist(), q1.tolist()
    return {
        "missing goal": ({"start": s}, (422,)),
        "missing start": ({"goal": g}, (422,)),
        "empty body": ({}, (422,)),
        "start is a string no named state has": ({"start": "home", "goal": g}, (400,)),  # (names: the SRDF's)
        "start is an empty string": ({"start": "", "goal": g}, (422,)),
        "goal is a number": ({"start": s, "goal": 3}, (422,)),
        "joint is a string": ({"start": ["a"] * 7, "goal": g}, (422,)),
        "joint is a numeric string": ({"start": [str(v) for v in s], "goal": g}, (422,)),
        "joint is a boolean": ({"start": s[:6] + [True], "goal": g}, (422,)),
        "integer joints are numbers": ({"start": [0, 0, 0, -2, 0, 2, 0], "goal": [0, 0, 0, -2, 0, 2, 0]}, (200,)),
        "joint is null": ({"start": s[:6] + [None], "goal": g}, (422,)),
        "nested list": ({"start": [s], "goal": g}, (422,)),
        "too few joints": ({"start": s[:6], "goal": g}, (400,)),
        "too many joints": ({"start": s, "goal": g + [0.0]}, (400,)),
        "no joints": ({"start": [], "goal": g}, (422,)),
        "outside the limits": ({"start": [10.0] * 7, "goal": g}, (400,)),
        "unknown field": ({"start": s, "goal": g, "goals": g}, (422,)),
        "dt negative": ({"start": s, "goal": g, "dt": -0.01}, (422,)),
        "dt zero": ({"start": s, "goal": g, "dt": 0}, (422,)),
        "dt tiny": ({"start": s, "goal": g, "dt": 1e-12}, (422,)),
        "dt a string": ({"start": s, "goal": g, "dt": "fast"}, (422,)),
        "dt a numeric string": ({"start": s, "goal": g, "dt": "0.01"}, (422,)),
        "scene a file path": ({"start": s, "goal": g, "scene": "/etc/passwd"}, (422,)),
        "scene a list": ({"start": s, "goal": g, "scene": [1, 2]}, (422,)),
        "scene without obstacles": ({"start": s, "goal": g, "scene": {"things": []}}, (400,)),
        "scene bad obstacle": (
            {
                "start": s,
                "goal": g,
                "scene": {"obstacles": [{"name": "b", "type": "cone", "size": [1], "position": [0, 0, 0]}]},
            },
            (400,),
        ),
        "scene bad moveit": ({"start": s, "goal": g, "scene": {"world": {"collision_objects": 3}}}, (400,)),
        "pose without rotation": ({"start": s, "goal": {"position": [0.4, 0.0, 0.5]}}, (422,)),
        "pose short position": ({"start": s, "goal": {"position": [0.4, 0.0], "quaternion": [0, 0, 0, 1]}}, (422,)),
        "pose zero quaternion": (
            {"start": s, "goal": {"position": [0.4, 0.0, 0.5], "quaternion": [0, 0, 0, 0]}},
            (400,),
        ),
        "pose unknown frame": (
            {"start": s, "goal": {"frame": "nowhere", "position": [0.4, 0.0, 0.5], "quaternion": [0, 0, 0, 1]}},
            (400,),
        ),
        "pose unknown key": (
            {"start": s, "goal": {"position": [0.4, 0.0, 0.5], "quaternion": [0, 0, 0, 1], "speed": 1}},
            (422,),
        ),
    }


def test_malformed_bodies_give_4xx_json_with_a_reason(client, configs):
    for name, (body, statuses) in _bodies(configs[8], configs[9]).items():
        r = client.post("/plan", json=body)
        try:
            if statuses == (200,):
                _ok_plan(r)
                continue
            _error(r, *statuses)
        except AssertionError as exc:
            raise AssertionError(f"{name}: {exc}") from None
    r = client.post("/plan", json={"start": configs[8].tolist()})
    assert "goal" in _error(r, 422) and r.json()["detail"]["errors"][0]["loc"] == ["body", "goal"]
    assert "start" in _error(
        client.post("/plan", json={"start": configs[8].tolist()[:6], "goal": configs[9].tolist()}), 400
    )


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_give_422(client, configs, token):
    s = json.dumps(configs[8].tolist()[:6])[:-1] + f", {token}]"
    g = json.dumps(configs[9].tolist())
    for raw in (
        f'{{"start": {s}, "goal": {g}}}',
        f'{{"start": {g}, "goal": {g}, "dt": {token}}}',
        f'{{"plan_id": "x", "t": {token}, "goal": {g}}}',
    ):
        url = "/retarget" if "plan_id" in raw else "/plan"
        r = client.post(url, content=raw, headers={"content-type": "application/json"})
        _error(r, 422)
    # inside a free-form scene, pathgraph's own validation answers
    raw = (
        f'{{"start": {g}, "goal": {g}, "scene": {{"obstacles": [{{"name": "b", "type": "sphere", '
        f'"size": [{token}], "position": [0, 0, 0]}}]}}}}'
    )
    _error(client.post("/plan", content=raw, headers={"content-type": "application/json"}), 400)


def test_not_json_gives_422(client):
    _error(client.post("/plan", content="{start: [1, 2", headers={"content-type": "application/json"}), 422)
    _error(client.post("/plan", content="[1, 2, 3]", headers={"content-type": "application/json"}), 422)
    _error(client.post("/retarget", json={"plan_id": 3, "t": "now", "goal": {}}), 422)
    assert client.get("/plan").status_code == 405


def test_start_in_collision_gives_400(client, library, configs):
    robot = library.robot
    checker = make_checker(robot)
    rng = np.random.default_rng(3)
    lo, hi = robot.position_lower, robot.position_upper
    while True:  # a self-colliding configuration within the limits
        q = lo + (hi - lo) * rng.uniform(0.0, 1.0, size=robot.dof)
        if checker.within_limits(q) and not checker.is_valid(q):
            break
    reason = _error(client.post("/plan", json={"start": q.tolist(), "goal": configs[10].tolist()}), 400)
    assert "start configuration is in collision" in reason


# ----------------------------------------------------------------------------- scenes
def _box_on_the_way(library, configs):
    """(start, goal, scene) with a box around the end-effector halfway along the straight joint path."""
    robot = library.robot
    for a, b in zip(configs[12::2], configs[13::2]):
        centre = robot.frame_position(0.5 * (a + b))[0]
        scene = {"obstacles": [{"name": "box", "type": "box", "size": [0.12, 0.12, 0.12], "position": centre.tolist()}]}
        checker = make_checker(robot, pg.Scene.from_dict(scene))
        if checker.is_valid(a) and checker.is_valid(b) and not checker.path_valid(pg.LinearPath(a, b), 0.02):
            return a, b, scene, checker
    pytest.skip("no configuration pair with a box on the way")


def test_scene_in_the_body_is_honoured(client, library, configs):
    a, b, scene, checker = _box_on_the_way(library, configs)
    free = _ok_plan(client.post("/plan", json={"start": a.tolist(), "goal": b.tolist()}))
    body = _ok_plan(client.post("/plan", json={"start": a.tolist(), "goal": b.tolist(), "scene": scene}))
    Q = np.array([p["positions"] for p in body["points"]])
    assert checker.valid_many(Q).all()  # clear of the box at every sample
    assert [p["primitive"] for p in body["route"]] != [p["primitive"] for p in free["route"]]
    assert not make_checker(library.robot, pg.Scene.from_dict(scene)).path_valid(pg.LinearPath(a, b), 0.02)
    # the same box as a MoveIt planning scene gives the same plan
    box = scene["obstacles"][0]
    moveit = {
        "name": "s",
        "world": {
            "collision_objects": [
                {
                    "id": "box",
                    "primitives": [{"type": "box", "dimensions": box["size"]}],
                    "primitive_poses": [{"position": box["position"], "orientation": [0, 0, 0, 1]}],
                }
            ]
        },
    }
    same = _ok_plan(client.post("/plan", json={"start": a.tolist(), "goal": b.tolist(), "scene": moveit}))
    assert same["route"] == body["route"]
    # the retarget of a plan made in a scene is checked in that scene by default
    goal_in_box = {
        "obstacles": [
            {**box, "size": [0.3, 0.3, 0.3], "position": library.robot.frame_position(configs[11])[0].tolist()}
        ]
    }
    reason = _error(
        client.post("/plan", json={"start": a.tolist(), "goal": configs[11].tolist(), "scene": goal_in_box}), 400
    )
    assert "goal configuration is in collision" in reason and "obstacle:box" in reason
    r = client.post("/retarget", json={"plan_id": body["plan_id"], "t": body["duration"], "goal": a.tolist()})
    back = _ok_plan(r)
    assert checker.valid_many(np.array([p["positions"] for p in back["points"]])).all()


# ----------------------------------------------------------------------------- concurrency
def test_concurrent_plans_all_succeed(server, configs):
    pairs = [(configs[i], configs[(i + 5) % len(configs)]) for i in range(8)]
    barrier = threading.Barrier(len(pairs))

    def one(pair):
        with httpx.Client(base_url=server, timeout=60) as c:
            barrier.wait()
            return c.post("/plan", json={"start": pair[0].tolist(), "goal": pair[1].tolist()})

    with ThreadPoolExecutor(len(pairs)) as pool:
        answers = list(pool.map(one, pairs))
    for (a, b), r in zip(pairs, answers):
        body = _ok_plan(r)
        np.testing.assert_allclose(body["points"][-1]["positions"], b, atol=1e-6)
    assert len({r.json()["plan_id"] for r in answers}) == len(pairs)


# ----------------------------------------------------------------------------- error mapping
def test_no_plan_is_409_and_bugs_are_json_500(library, configs, monkeypatch):
    """How a planning process answers (pathgraph.faces.pool._Planning, here in this process so that the
    library's answers can be replaced): no plan 409, infeasible 409, a bug a JSON 500."""
    from pathgraph.faces.pool import _Planning

    planning = _Planning(0, library, PlanStore(4))
    q = configs[0]
    body = {"start": q.tolist(), "goal": configs[1].tolist(), "scene": None, "dt": 0.01, "profile": None}

    def answer():
        status, content, headers = planning.answer("plan", None, body, 5.0)
        return status, json.loads(content)

    failed = Plan(
        False,
        "no route from ('start',) to ('goal',) in the library",
        tuple(library.robot.joint_names),
        q,
        q,
        info={"score": float("inf")},
    )
    monkeypatch.setattr(library, "plan", lambda *a, **k: failed)
    status, data = answer()
    assert status == 409 and "no route" in data["detail"]["reason"]
    assert data["detail"]["plan"]["ok"] is False and data["detail"]["plan"]["info"]["score"] is None

    def infeasible(*a, **k):
        raise pg.InfeasibleError("no motion satisfies the limits")

    monkeypatch.setattr(library, "plan", infeasible)
    status, data = answer()
    assert status == 409 and data["detail"]["reason"] == "no motion satisfies the limits"
    assert data["detail"]["plan"] is None

    def bug(*a, **k):
        raise ZeroDivisionError("oops")

    monkeypatch.setattr(library, "plan", bug)
    status, data = answer()
    assert status == 500 and "ZeroDivisionError" in data["detail"]["reason"]
    monkeypatch.undo()
    status, data = answer()  # the real library: a plan, stored under its id
    assert status == 200 and data["plan_id"].startswith("p0-") and len(planning.store) == 1


def test_strict_json_helper():
    assert _finite({"a": [1.0, float("nan"), np.float64("inf")], "b": np.arange(2), 3: (np.int64(4),)}) == {
        "a": [1.0, None, None],
        "b": [0, 1],
        "3": [4],
    }


def test_planner_caches_stay_bounded(library, client, configs):
    """Distinct scenes per request do not make the planner's per-scene caches grow without end."""
    from planners.planner import MAX_SCENES

    for k in range(MAX_SCENES + 4):
        scene = {
            "obstacles": [{"name": "ball", "type": "sphere", "size": [0.01], "position": [2.0 + 0.01 * k, 2.0, 2.0]}]
        }
        r = client.post("/plan", json={"start": configs[0].tolist(), "goal": configs[1].tolist(), "scene": scene})
        _ok_plan(r)
    assert len(library.planner._valid) <= MAX_SCENES
    for thread_cache in [library.planner.checker(pg.Scene.empty()) and library.planner._local.checkers]:
        assert len(thread_cache) <= MAX_SCENES


def test_profile_over_http(client, configs):
    """``profile``: jerk-limited by default for the Panda (Franka's jerk limits), checked at 1 kHz; a profile
    name that is not one is a 422 naming the field."""
    a, b = configs[0].tolist(), configs[1].tolist()
    r = client.post("/plan", json={"start": a, "goal": b})
    assert r.status_code == 200, r.text
    checks = r.json()["certificate"]["checks"]
    assert checks["jerk_limits"]["passed"] and checks["jerk_limits"]["command_dt"] == 0.001
    r = client.post("/plan", json={"start": a, "goal": b, "profile": "fastest"})
    assert r.status_code == 422 and "profile" in r.json()["detail"]["reason"], r.text
