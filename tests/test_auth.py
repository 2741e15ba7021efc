"""Bearer-token authentication of the service (real uvicorn on loopback) and the refusal to serve an
unauthenticated arm on a non-loopback address."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time

import httpx
import pytest

from pathgraph.faces.service import create_app, is_loopback, read_tokens

from test_service import configs, library, running  # noqa: F401  (the service tests' library, configurations, server)

pytestmark = pytest.mark.service

TOKENS = ("alpha-0123456789abcdef", "bravo-0123456789abcdef")


@pytest.fixture(scope="module")
def secured(library):  # noqa: F811
    with (
        running(create_app(library, max_plans=16, tokens=TOKENS)) as base,
        httpx.Client(base_url=base, timeout=30) as c,
    ):
        yield c


def _auth(k: int) -> dict:
    return {"Authorization": f"Bearer {TOKENS[k]}"}


@pytest.mark.slow
def test_tokens_are_required_except_for_health(secured, configs):  # noqa: F811
    a, b = configs[0].tolist(), configs[1].tolist()
    assert secured.get("/health").status_code == 200
    for headers in (
        {},
        {"Authorization": "Bearer wrong-token-0123456789"},
        {"Authorization": TOKENS[0]},
        {"Authorization": "Basic " + TOKENS[0]},
    ):
        r = secured.post("/plan", json={"start": a, "goal": b}, headers=headers)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", r.text
        assert "bearer token" in r.json()["detail"]["reason"]
        assert secured.get("/library", headers=headers).status_code == 401
        assert secured.get("/openapi.json", headers=headers).status_code == 401
    r = secured.post("/plan", json={"start": a, "goal": b}, headers=_auth(0))
    assert r.status_code == 200, r.text
    assert secured.get("/library", headers=_auth(1)).status_code == 200


def test_each_token_sees_only_its_own_plans(secured, configs):  # noqa: F811
    a, b = configs[0].tolist(), configs[1].tolist()
    r = secured.post("/plan", json={"start": a, "goal": b}, headers=_auth(0))
    assert r.status_code == 200, r.text
    body = r.json()
    ask = {"plan_id": body["plan_id"], "t": 0.3 * body["duration"], "goal": configs[2].tolist()}
    r = secured.post("/retarget", json=ask, headers=_auth(1))
    assert r.status_code == 404, r.text  # another client's plan is unknown to it
    r = secured.post("/retarget", json=ask, headers=_auth(0))
    assert r.status_code in (200, 409), r.text


def test_token_files(tmp_path, monkeypatch):
    f = tmp_path / "tokens"
    f.write_text(f"# cell 1\n{TOKENS[0]}\n\n{TOKENS[1]}\n")
    assert read_tokens(str(f)) == list(TOKENS)
    monkeypatch.setenv("PATHGRAPH_TOKEN", TOKENS[1])
    assert read_tokens(None) == [TOKENS[1]]
    monkeypatch.delenv("PATHGRAPH_TOKEN")
    assert read_tokens(None) == []
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")


def _serve(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "pathgraph", "serve", *args], capture_output=True, text=True, timeout=60, env=env
    )


@pytest.mark.slow
@pytest.mark.subprocess
def test_non_loopback_without_a_token_is_refused_before_the_library_is_opened(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PATHGRAPH_TOKEN"}
    r = _serve("--library", str(tmp_path / "missing.db"), "--host", "0.0.0.0", env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "without a token" in r.stderr, r.stderr
    empty = tmp_path / "empty"
    empty.write_text("\n# none\n")
    for args in (("--token-file", str(tmp_path / "nope")), ("--token-file", str(empty))):
        r = _serve("--library", str(tmp_path / "missing.db"), *args, env=env)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "token-file" in r.stderr, r.stderr


@pytest.mark.slow
@pytest.mark.subprocess
def test_insecure_serves_and_warns(library):  # noqa: F811
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if k != "PATHGRAPH_TOKEN"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pathgraph",
            "serve",
            "--library",
            library.path,
            "--host",
            "0.0.0.0",
            "--port",
            str(port),
            "--insecure",
        ],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline, ok = time.monotonic() + 60, False
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                ok = httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).status_code == 200
            except httpx.HTTPError:
                ok = False
            if ok:
                break
            time.sleep(0.2)
        assert ok, "the insecure server did not answer /health"
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    assert "without authentication" in err
    # the service says what it loads and when it is ready, before uvicorn's own lines
    loading = re.search(r"INFO: +pathgraph: loading (\S+) \(([\d,]+) primitives\) in 2 planning processes", err)
    assert loading and loading.group(1) == os.path.abspath(library.path), err
    assert int(loading.group(2).replace(",", "")) == len(library.primitives)
    ready = re.search(r"INFO: +pathgraph: ready in ([\d.]+) s", err)
    # it listens while the planning processes load (/health: 503 "loading" meanwhile, tests/test_cli.py)
    assert ready and err.index("loading") < err.index("Uvicorn running") and err.index("loading") < ready.start(), err
