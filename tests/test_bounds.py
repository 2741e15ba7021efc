"""The input bounds of pathgraph/bounds.py, shared by the Python API, the command line and the HTTP service:
out of bounds is an InputError / exit 2 / a 4xx naming the bound, and the server answers /health after."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import pathgraph as pg
from pathgraph import bounds
from planners.options import PlanOptions

from test_service import client, configs, library, server  # noqa: F401  (the real-uvicorn fixtures)


def _ball(i: int) -> dict:
    return {"name": f"b{i}", "type": "sphere", "size": [0.01], "position": [5.0 + i * 1e-3, 5.0, 5.0]}


def test_plan_options_bounds():
    for bad in (1e-9, 0.0, -1.0, 11.0):
        with pytest.raises(pg.InputError, match="dt"):
            PlanOptions(dt=bad)
    assert PlanOptions(dt=bounds.DT_MIN).dt == bounds.DT_MIN and PlanOptions(dt=bounds.DT_MAX).dt == bounds.DT_MAX
    with pytest.raises(pg.InputError, match="MAX_TIMEOUT"):
        PlanOptions(timeout=1e9)
    with pytest.raises(pg.InputError, match="MAX_EXPANSIONS"):
        PlanOptions(max_expansions=bounds.MAX_EXPANSIONS + 1)


@pytest.mark.slow
def test_samples_per_plan_are_bounded(library, configs, monkeypatch):  # noqa: F811
    a, b = configs[0], configs[1]
    plan = library.plan(a, b)
    assert plan.ok
    monkeypatch.setattr(bounds, "MAX_SAMPLES", 50)  # a 50-point bound: a plan of > 0.5 s at dt = 0.01
    with pytest.raises(pg.InputError, match="MAX_SAMPLES"):
        library.plan(a, b)
    with pytest.raises(pg.InputError, match="MAX_SAMPLES"):
        plan.pieces[0].profile.trajectory(dt=1e-4)


def test_obstacles_per_scene_are_bounded():
    n = bounds.MAX_OBSTACLES + 1
    with pytest.raises(pg.InputError, match="MAX_OBSTACLES"):
        pg.Scene.from_dict({"obstacles": [_ball(i) for i in range(n)]})
    moveit = {
        "world": {
            "collision_objects": [
                {
                    "id": f"o{i}",
                    "primitives": [{"type": "sphere", "dimensions": [0.01]}],
                    "primitive_poses": [{"position": [5, 5, 5]}],
                }
                for i in range(n)
            ]
        }
    }
    with pytest.raises(pg.InputError, match="MAX_OBSTACLES"):
        pg.Scene.from_dict(moveit)
    assert len(pg.Scene.from_dict({"obstacles": [_ball(i) for i in range(50)]})) == 50


@pytest.mark.slow
def test_a_scene_at_the_obstacle_bound_is_planned_in(library, configs):  # noqa: F811
    """The bound is one a query can use: MAX_OBSTACLES obstacles (away from the arm) and a certified plan."""
    scene = pg.Scene.from_dict({"obstacles": [_ball(i) for i in range(bounds.MAX_OBSTACLES)]})
    plan = library.plan(configs[0], configs[1], scene)
    assert plan.ok and plan.certificate.passed, plan.reason


@pytest.mark.slow
@pytest.mark.service
def test_bounds_over_http(client, configs):  # noqa: F811
    a, b = configs[0].tolist(), configs[1].tolist()

    def healthy():
        assert client.get("/health").status_code == 200

    for dt in (1e-9, 0):
        r = client.post("/plan", json={"start": a, "goal": b, "dt": dt})
        assert r.status_code == 422 and "dt" in r.json()["detail"]["reason"], r.text
        healthy()
    r = client.post("/plan", json={"start": a, "goal": b, "timeout": 1e9})
    assert r.status_code == 422 and "timeout" in r.json()["detail"]["reason"], r.text
    healthy()
    # a 20 MB body: refused by its Content-Length, nothing parsed
    big = json.dumps({"start": a, "goal": b, "scene": {"obstacles": [], "pad": "x" * 20_000_000}})
    r = client.post("/plan", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "MAX_BODY_BYTES" in r.json()["detail"]["reason"], r.text
    healthy()

    # the same streamed without a Content-Length (chunked): refused once it passes the bound
    def chunks():
        for k in range(0, len(big), 1 << 20):
            yield big[k : k + (1 << 20)].encode()

    r = client.post("/plan", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413 and "MAX_BODY_BYTES" in r.json()["detail"]["reason"], r.text
    healthy()
    # a scene of 10^6 obstacles is over the body bound; one of MAX_OBSTACLES + 1 small ones is a 400
    million = {"start": a, "goal": b, "scene": {"obstacles": [_ball(i) for i in range(1_000_000)]}}
    r = client.post("/plan", json=million)
    assert r.status_code == 413, r.text
    healthy()
    many = {"start": a, "goal": b, "scene": {"obstacles": [_ball(i) for i in range(bounds.MAX_OBSTACLES + 1)]}}
    r = client.post("/plan", json=many)
    assert r.status_code == 400 and "MAX_OBSTACLES" in r.json()["detail"]["reason"], r.text
    healthy()
    r = client.post("/plan", json={"start": a, "goal": b})
    assert r.status_code == 200, r.text


@pytest.mark.slow
@pytest.mark.subprocess
def test_bounds_on_the_cli(library, configs, tmp_path):  # noqa: F811
    q = lambda v: ",".join(repr(float(x)) for x in v)  # noqa: E731
    for dt in ("1e-9", "0", "20"):
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "pathgraph",
                "plan",
                "--library",
                library.path,
                f"--start={q(configs[0])}",
                f"--goal={q(configs[1])}",
                "--out",
                str(tmp_path / "p.json"),
                f"--dt={dt}",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and "dt" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "p.json").exists()
