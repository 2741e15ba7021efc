"""Faults: builds killed at random moments, a library read while another process writes it, clients that
hang up mid-request."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest
import uvicorn

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.library.data import LibraryData, library_info
from pathgraph.faces.service import create_app
from pathgraph.library.storage import StorageError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARGS = ["--robot", "panda", "--primitives", "300", "--seed", "6", "--n-grid", "30", "--resolution", "0.01"]
OPTIONS = BuildOptions(primitives=300, seed=6, n_grid=30, resolution=0.01)


def _start_build(target: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "pathgraph", "build", *ARGS, "--out", target],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


@pytest.mark.subprocess
@pytest.mark.slow
def test_build_killed_at_ten_random_moments_resumes_to_the_same_digest(panda, tmp_path):
    reference = build_library(panda, str(tmp_path / "reference.db"), OPTIONS)
    target = str(tmp_path / "killed.db")
    rng = np.random.default_rng(2026)
    landed = 0
    for delay in rng.uniform(0.0, 1.2, size=10):  # seconds after the file appears
        proc = _start_build(target)
        t0 = time.time()
        while not os.path.exists(target) and proc.poll() is None and time.time() - t0 < 60:
            time.sleep(0.005)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if os.path.exists(target):
            landed += not library_info(target)["complete"]
    assert landed >= 5  # most kills really interrupted a build
    proc = _start_build(target)
    assert proc.wait(timeout=300) == 0
    info = library_info(target)
    assert info["complete"] and info["digest"] == reference.digest


@pytest.mark.subprocess
@pytest.mark.slow
def test_a_library_being_written_is_never_seen_half_written(panda, tmp_path):
    """While another process builds (appends to) the file, every open either refuses it as incomplete or
    sees the complete library; never a half-written one, never a low-level error."""
    reference = build_library(panda, str(tmp_path / "reference.db"), OPTIONS)
    target = str(tmp_path / "growing.db")
    proc = _start_build(target)
    refused = seen = 0
    try:
        while proc.poll() is None:
            if os.path.exists(target):
                try:
                    lib = LibraryData.open(target)
                except StorageError as exc:
                    assert "unfinished build" in str(exc), exc
                    refused += 1
                else:
                    assert lib.digest == reference.digest and len(lib.primitives) == 300
                    seen += 1
            time.sleep(0.01)
    finally:
        proc.wait(timeout=300)
    assert proc.returncode == 0 and refused >= 3
    lib = LibraryData.open(target)
    assert lib.digest == reference.digest


@pytest.fixture(scope="module")
def served(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("faults") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=150, seed=5, n_grid=30), robot_name="panda")
    srv = uvicorn.Server(
        uvicorn.Config(create_app(pg.Library.open(out)), host="127.0.0.1", port=0, log_level="warning")
    )
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    while not srv.started:
        assert thread.is_alive()
        time.sleep(0.01)
    yield srv.servers[0].sockets[0].getsockname()[1]
    srv.should_exit = True
    thread.join(10)


@pytest.mark.service
def test_clients_that_hang_up_do_not_disturb_the_service(served):
    port = served
    start = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    goal = [0.45, 1.0, 0.19, -0.86, -0.38, 2.0, -0.19]
    body = ('{"start": %s, "goal": %s}' % (start, goal)).encode()
    for partial in (True, False):
        for _ in range(5):
            s = socket.create_connection(("127.0.0.1", port))
            head = (
                f"POST /plan HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                f"Content-Length: {len(body)}\r\n\r\n"
            ).encode()
            s.sendall(head + (body[: len(body) // 2] if partial else body))
            s.close()  # hang up: mid-body, or before the answer
    with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as c:
        assert c.get("/health").json()["status"] == "ok"
        r = c.post("/plan", json={"start": start, "goal": goal})
        assert r.status_code == 200 and r.json()["certificate"]["passed"]
