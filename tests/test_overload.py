"""Bounded work in the service (real uvicorn on loopback): a fixed pool of planning processes and a queue,
503 with Retry-After past them, memory that stays put, slots freed by clients that hang up, processes
replaced when they die, and /metrics (Prometheus text format) that moves with the requests."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from pathgraph import bounds
from pathgraph.faces.service import create_app

from test_service import configs, library, running  # noqa: F401

pytestmark = pytest.mark.service


@pytest.fixture(scope="module")
def small(library):  # noqa: F811
    """One planning thread and a queue of one."""
    app = create_app(library, max_plans=16, threads=1, queue=1)
    with running(app) as base:
        yield base, app


def _metrics(base) -> dict:
    text = httpx.get(f"{base}/metrics", timeout=10).text
    out = {}
    for fam in text_string_to_metric_families(text):
        for sample in fam.samples:
            out[(sample.name, tuple(sorted(sample.labels.items())))] = sample.value
    return out


@pytest.mark.slow
def test_overload_is_refused_with_503_and_retry_after(small, configs):  # noqa: F811
    base, app = small
    bodies = [{"start": configs[i].tolist(), "goal": configs[i + 8].tolist()} for i in range(8)]

    def post(body):
        t = time.perf_counter()
        r = httpx.post(f"{base}/plan", json=body, timeout=60)
        return r, time.perf_counter() - t

    with ThreadPoolExecutor(16) as pool:
        answers = list(pool.map(post, bodies * 2))
    codes = [r.status_code for r, _ in answers]
    assert all(c in (200, 409, 503) for c in codes), codes  # never another 5xx
    busy = [(r, dt) for r, dt in answers if r.status_code == 503]
    assert busy, codes  # 16 at once against 1 thread + 1 queued
    assert sum(c != 503 for c in codes) >= 2
    for r, dt in busy:
        assert r.headers["retry-after"] == "1" and "busy" in r.json()["detail"]["reason"]
    assert app.state.pool.admitted == 0 and app.state.pool.running == 0  # every slot given back
    assert httpx.get(f"{base}/health", timeout=10).status_code == 200
    m = _metrics(base)
    assert m[("pathgraph_requests_total", (("endpoint", "/plan"), ("status", "503")))] == len(busy)
    assert m[("pathgraph_planning_threads", ())] == 1 and m[("pathgraph_queue_depth", ())] == 0


@pytest.mark.slow
def test_metrics_move_with_requests_and_requests_are_logged(small, configs, caplog):  # noqa: F811
    base, _ = small
    before = _metrics(base)
    key = ("pathgraph_requests_total", (("endpoint", "/health"), ("status", "200")))
    with caplog.at_level(logging.INFO, logger="pathgraph.access"):
        for _ in range(3):
            httpx.get(f"{base}/health", timeout=10)
        r = httpx.post(f"{base}/plan", json={"start": configs[0].tolist(), "goal": configs[1].tolist()}, timeout=60)
        deadline = time.monotonic() + 30  # the access line is written once the answer is sent: it may trail it
        while time.monotonic() < deadline and not any('"/plan"' in rec.getMessage() for rec in caplog.records):
            time.sleep(0.05)
    assert r.status_code == 200
    after = _metrics(base)
    assert after[key] - before.get(key, 0.0) == 3
    assert after[("pathgraph_plans_stored", ())] >= 1 and after[("pathgraph_plans_bytes", ())] > 0
    assert any(name == "pathgraph_library_info" for name, _ in after)
    h = ("pathgraph_request_seconds_count", (("endpoint", "/plan"),))
    assert after[h] > before.get(h, 0.0)
    lines = [rec.getMessage() for rec in caplog.records if rec.name == "pathgraph.access"]
    assert any('"path": "/plan"' in ln and '"status": 200' in ln and '"outcome": "ok"' in ln for ln in lines), lines
    assert not any("positions" in ln for ln in lines)  # no plan contents in the log


def _rss_mb(pids) -> float:
    total = 0.0
    for pid in pids:
        with open(f"/proc/{pid}/status") as f:
            total += next(int(ln.split()[1]) for ln in f if ln.startswith("VmRSS:")) / 1024
    return total


@pytest.mark.slow
def test_memory_returns_after_bursts(small, configs):  # noqa: F811
    """The plan store and the caches are bounded: after a first burst, more bursts leave the service's
    memory (this process and its planning process) where it was."""
    base, app = small
    pids = [os.getpid(), *(p.process.pid for p in app.state.pool._procs)]
    bodies = [{"start": configs[i % 24].tolist(), "goal": configs[(i * 7 + 3) % 24].tolist()} for i in range(48)]

    def burst():
        with ThreadPoolExecutor(8) as pool:
            codes = [r.status_code for r in pool.map(lambda b: httpx.post(f"{base}/plan", json=b, timeout=60), bodies)]
        assert all(c in (200, 409, 503) for c in codes), codes
        for b in bodies[:20]:  # and some answered one by one: plans stored
            assert httpx.post(f"{base}/plan", json=b, timeout=60).status_code in (200, 409)

    burst()
    before = _rss_mb(pids)
    for _ in range(3):
        burst()
    after = _rss_mb(pids)
    assert _metrics(base)[("pathgraph_plans_stored", ())] <= 16  # the store's bound (max_plans)
    assert after <= before * 1.05 + 25, (before, after)


def test_a_client_that_hangs_up_while_queued_frees_its_slot(small, configs):  # noqa: F811
    base, app = small
    pool = app.state.pool
    # a request that keeps the one planning process busy for a while: a new scene of many obstacles
    balls = [
        {"name": f"b{i}", "type": "sphere", "size": [0.01], "position": [4.0 + i * 1e-3, 4.0, 4.0]}
        for i in range(bounds.MAX_OBSTACLES)
    ]
    slow = {"start": configs[2].tolist(), "goal": configs[9].tolist(), "scene": {"obstacles": balls}, "timeout": 60.0}
    with ThreadPoolExecutor(1) as ex:
        first = ex.submit(httpx.post, f"{base}/plan", json=slow, timeout=120)
        deadline = time.monotonic() + 30
        while pool.running == 0:
            assert time.monotonic() < deadline and not first.done()
            time.sleep(0.005)
        body = json.dumps({"start": configs[0].tolist(), "goal": configs[1].tolist()}).encode()
        s = socket.create_connection(("127.0.0.1", int(base.rsplit(":", 1)[1])))
        s.sendall(
            b"POST /plan HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: %d\r\n\r\n%s" % (len(body), body)
        )
        while pool.waiting == 0:
            assert time.monotonic() < deadline and not first.done(), "the second request was not queued"
            time.sleep(0.005)
        s.close()  # hang up while queued
        while pool.waiting:
            assert time.monotonic() < deadline
            time.sleep(0.005)
        assert not first.done(), "the slow request ended before the hang-up was seen: the test proves nothing"
        r = httpx.post(
            f"{base}/plan",
            json={"start": configs[3].tolist(), "goal": configs[4].tolist(), "timeout": 60.0},
            timeout=120,
        )
        assert r.status_code == 200, r.text  # the freed slot: queued behind the slow one, not a 503
        assert first.result().status_code == 200
    assert pool.admitted == 0 and pool.running == 0


@pytest.mark.slow
def test_a_planning_process_that_dies_is_replaced(small, configs):  # noqa: F811
    base, app = small
    pool = app.state.pool
    body = {"start": configs[5].tolist(), "goal": configs[6].tolist()}
    r = httpx.post(f"{base}/plan", json=body, timeout=60)
    assert r.status_code == 200
    old_id = r.json()["plan_id"]
    restarts = _metrics(base)[("pathgraph_planner_restarts", ())]
    victim = pool._procs[0].process
    os.kill(victim.pid, signal.SIGKILL)
    victim.join(10)
    deadline = time.monotonic() + 120  # replaced while idle, before any request reaches it
    while _metrics(base)[("pathgraph_planner_restarts", ())] == restarts and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _metrics(base)[("pathgraph_planner_restarts", ())] == restarts + 1
    assert pool._procs[0].process is not victim
    r = httpx.post(f"{base}/plan", json={**body, "timeout": 60.0}, timeout=120)  # served by its replacement
    assert r.status_code == 200 and r.json()["certificate"]["passed"], r.text
    assert _metrics(base)[("pathgraph_planner_restarts", ())] == restarts + 1
    gone = httpx.post(f"{base}/retarget", json={"plan_id": old_id, "t": 0.1, "goal": configs[7].tolist()}, timeout=60)
    assert gone.status_code == 404 and "unknown plan_id" in gone.json()["detail"]["reason"]
    assert httpx.get(f"{base}/health", timeout=10).status_code == 200


def test_a_budget_too_small_to_plan_is_a_409_not_a_5xx(small, configs):  # noqa: F811
    base, _ = small
    for timeout in (5e-324, 1e-9):
        r = httpx.post(
            f"{base}/plan",
            json={"start": configs[0].tolist(), "goal": configs[1].tolist(), "timeout": timeout},
            timeout=60,
        )
        assert r.status_code == 409 and "budget" in r.json()["detail"]["reason"], r.text
