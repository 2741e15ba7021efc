"""Bounded work in the service (real uvicorn on loopback): a fixed planning pool and queue, 503 with
Retry-After past them, and /metrics (Prometheus text format) that moves with the requests."""
from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from pathgraph.service import create_app

from test_service import configs, library, running  # noqa: F401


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
    assert all(c in (200, 409, 503) for c in codes), codes           # never another 5xx
    busy = [(r, dt) for r, dt in answers if r.status_code == 503]
    assert busy, codes                                                # 16 at once against 1 thread + 1 queued
    assert sum(c != 503 for c in codes) >= 2
    for r, dt in busy:
        assert r.headers["retry-after"] == "1" and "busy" in r.json()["detail"]["reason"]
    assert app.state.admission.admitted == 0 and app.state.admission.running == 0    # every slot given back
    assert httpx.get(f"{base}/health", timeout=10).status_code == 200
    m = _metrics(base)
    assert m[("pathgraph_requests_total", (("endpoint", "/plan"), ("status", "503")))] == len(busy)
    assert m[("pathgraph_planning_threads", ())] == 1 and m[("pathgraph_queue_depth", ())] == 0


def test_metrics_move_with_requests_and_requests_are_logged(small, configs, caplog):  # noqa: F811
    base, _ = small
    before = _metrics(base)
    key = ("pathgraph_requests_total", (("endpoint", "/health"), ("status", "200")))
    with caplog.at_level(logging.INFO, logger="pathgraph.access"):
        for _ in range(3):
            httpx.get(f"{base}/health", timeout=10)
        r = httpx.post(f"{base}/plan", json={"start": configs[0].tolist(), "goal": configs[1].tolist()}, timeout=60)
    assert r.status_code == 200
    after = _metrics(base)
    assert after[key] - before.get(key, 0.0) == 3
    assert after[("pathgraph_plans_stored", ())] >= 1 and after[("pathgraph_plans_bytes", ())] > 0
    assert any(name == "pathgraph_library_info" for name, _ in after)
    h = ("pathgraph_request_seconds_count", (("endpoint", "/plan"),))
    assert after[h] > before.get(h, 0.0)
    lines = [rec.getMessage() for rec in caplog.records if rec.name == "pathgraph.access"]
    assert any('"path": "/plan"' in ln and '"status": 200' in ln and '"outcome": "ok"' in ln for ln in lines), lines
    assert not any("positions" in ln for ln in lines)                # no plan contents in the log
