"""The front door: the command line as a newcomer first meets it, through ``pathgraph.faces.cli.main`` and
``python -m pathgraph``; output files' permissions; LICENSE, .gitignore and the README's install facts."""

from __future__ import annotations

import json
import os
import re
import socket
import stat
import subprocess
import sys
import threading
import time
import tomllib
import urllib.error
import urllib.request
from contextlib import contextmanager
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.faces import cli
from pathgraph._files import atomic_path, atomic_write
from pathgraph._text import plural
from pathgraph.faces.plotting import save_figure

ROOT = Path(__file__).resolve().parent.parent
START = "-0.3,-0.785,0,-2.356,0,1.571,0.785"  # leading minus: argparse alone takes it for an option
GOAL = "-0.45,1.0,0.19,-0.86,-0.38,2.0,-0.19"


@pytest.fixture(scope="module")
def library(panda, tmp_path_factory) -> str:
    out = str(tmp_path_factory.mktemp("cli") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=40, seed=3, n_grid=20), robot_name="panda")
    return out


@pytest.fixture(scope="module")
def plan(library) -> pg.Plan:
    plan = pg.Library.open(library).plan([float(v) for v in START.split(",")], [float(v) for v in GOAL.split(",")])
    assert plan.ok, plan.reason
    return plan


def _run(*args: str, cwd=None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "pathgraph", *args], capture_output=True, text=True, timeout=120, cwd=cwd, env=env
    )


@contextmanager
def _umask(mask: int):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.subprocess
def test_number_lists_may_start_with_a_minus():
    assert cli.number_list_argv(["plan", "--start", START, "--goal", GOAL, "--dt", "0.02"]) == [
        "plan",
        f"--start={START}",
        f"--goal={GOAL}",
        "--dt",
        "0.02",
    ]
    for value in ("-.5,1", "-1e-3,2", "-0.3"):
        assert cli.number_list_argv(["--goal", value]) == [f"--goal={value}"]
    unchanged = (
        ["--start", "0.3,-1"],
        ["--start=-0.3,1"],
        ["--start", "--goal", "1"],
        ["--start", "-x"],
        ["--scene", "-0.3,1"],
        ["--", "--start", "-1,2"],
    )
    for argv in unchanged:
        assert cli.number_list_argv(argv) == argv
    r = _run("plan", "--help")
    assert r.returncode == 0 and "may start with a minus" in " ".join(r.stdout.split())
    assert all(flag in r.stdout for flag in cli.NUMBER_LISTS)


@pytest.mark.slow
@pytest.mark.subprocess
def test_plan_with_negative_values_and_without_out(library, plan, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["plan", "--library", library, "--start", START, "--goal", GOAL]) == cli.EXIT_OK
    out, err = capsys.readouterr()
    assert err == "" and out.count("\n") == 1 and "certificate passed" in out
    assert plan.method == "direct" and ", 1 piece (0 switches at speed, 0 stops), " in out
    assert not re.search(r"\b1 (pieces|switches|stops|points)\b", out)
    assert not os.listdir(tmp_path)  # nothing written without --out
    r = _run(
        "plan",
        "--library",
        library,
        "--start",
        START,
        "--goal",
        GOAL,
        "--out",
        "p.json",
        "--csv",
        "p.csv",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["p.csv", "p.json"]
    assert json.loads((tmp_path / "p.json").read_text())["points"][0]["positions"][0] == pytest.approx(-0.3)
    assert "wrote p.json" in r.stdout and "wrote p.csv" in r.stdout


@pytest.mark.slow
def test_plot_drawn_in_a_forked_process_is_the_figure_drawn_here(library, plan, tmp_path, monkeypatch, capsys):
    """``plan --plot`` draws in a child forked before the library opens (pathgraph/faces/drawing.py): the file
    is the one plot_plan draws in this process, byte for byte; a drawing that fails is one line and exit 2
    (the plan's other files still written); a plan that fails stops the child, which writes nothing."""
    from pathgraph.faces import drawing, plotting

    forked, init = [], drawing.Drawing.__init__

    def recorded(self, out):
        init(self, out)
        forked.append(self.pid)

    monkeypatch.setattr(drawing.Drawing, "__init__", recorded)
    png, here = tmp_path / "p.png", tmp_path / "here.png"
    argv = ["plan", "--library", library, "--start", START, "--goal", GOAL]
    assert cli.main(argv + ["--plot", str(png)]) == cli.EXIT_OK
    assert f"wrote {png}" in capsys.readouterr().out
    plotting.plot_plan(plan, pg.Library.open(library).robot, str(here))
    assert png.read_bytes() == here.read_bytes()

    def fails(figure, out, dpi=110):
        if out != "warm":
            raise OSError("disk full")

    real_draw, real_warm = plotting.draw_plan, plotting.warm_drawing
    monkeypatch.setattr(plotting, "draw_plan", fails)  # in the child too: it is a fork of this process
    monkeypatch.setattr(plotting, "warm_drawing", lambda: None)
    bad = tmp_path / "bad.png"
    assert cli.main(argv + ["--plot", str(bad), "--out", str(tmp_path / "b.json")]) == cli.EXIT_INPUT
    err = capsys.readouterr().err
    assert err == f"pathgraph: could not draw --plot {bad}: OSError: disk full\n", err
    assert not bad.exists() and (tmp_path / "b.json").exists()
    monkeypatch.setattr(plotting, "draw_plan", real_draw)
    monkeypatch.setattr(plotting, "warm_drawing", real_warm)
    none, scene = tmp_path / "none.png", tmp_path / "ball.json"
    ball = {"name": "ball", "type": "sphere", "size": [3.0], "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}
    scene.write_text(json.dumps({"obstacles": [ball]}))  # the whole arm inside it: refused once planning
    assert cli.main(argv + ["--scene", str(scene), "--plot", str(none)]) == cli.EXIT_INPUT
    assert "collision" in capsys.readouterr().err
    assert not none.exists()
    assert len(forked) == 3 and all(forked)  # a child per command, each reaped:
    for pid in forked:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)


def test_joint_lists_in_brackets_and_the_joint_count_checked_before_the_library_loads(
    library, monkeypatch, capsys, tmp_path
):
    bracketed = "[" + ", ".join(START.split(",")) + "]"  # as Python and JSON print a list
    assert cli.main(["plan", "--library", library, "--start", bracketed, "--goal", f"[{GOAL}]"]) == cli.EXIT_OK
    assert "certificate passed" in capsys.readouterr().out
    from pathgraph.faces import facade

    def never(*args, **kwargs):
        raise AssertionError("the library was loaded")

    monkeypatch.setattr(facade.Library, "open", never)  # a wrong joint count: refused from the stored parameters
    six = ",".join(START.split(",")[:6])
    assert cli.main(["plan", "--library", library, "--start", six, "--goal", GOAL]) == cli.EXIT_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--start needs 7 joint positions (panda_joint1, " in err and "got 6" in err, err
    assert cli.main(["plan", "--library", library, "--start", START, "--goal", "[1,2"]) == cli.EXIT_INPUT
    assert "--goal must be comma-separated joint positions" in capsys.readouterr().err
    # malformed values and a malformed scene file, also before the library is opened
    bad_scene = tmp_path / "scene.yaml"
    bad_scene.write_text("world: [unclosed\n")
    for extra, words in (
        (["--dt", "-1"], "dt"),
        (["--timeout", "0"], "timeout"),
        (["--scene", str(bad_scene)], "scene"),
        (["--scene", str(tmp_path / "missing.yaml")], "missing.yaml"),
    ):
        assert cli.main(["plan", "--library", library, "--start", START, "--goal", GOAL, *extra]) == cli.EXIT_INPUT
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err and "the library was loaded" not in err, (extra, err)


def test_degrees_get_a_hint(library, panda, capsys):
    """Joint positions in degrees are refused as outside the limits, with the hint that they are radians; a
    configuration outside the limits in radians gets no such hint."""
    rad = np.array([float(v) for v in START.split(",")])
    assert (
        cli.main(
            ["plan", "--library", library, "--start", ",".join(f"{v:.3f}" for v in np.degrees(rad)), "--goal", GOAL]
        )
        == cli.EXIT_INPUT
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "outside the limits" in err and "joint positions are radians" in err, err
    wrong = rad.copy()
    wrong[0] = 5.0  # outside joint 1's limits in radians, and no turn: no hint
    with pytest.raises(pg.RobotError, match="outside the limits") as info:
        panda.check_configuration(wrong, "start")
    assert "radians" not in str(info.value)


def test_plural(plan):
    assert plural(1, "piece") == "1 piece" and plural(0, "piece") == "0 pieces" and plural(2, "piece") == "2 pieces"
    assert plural(1, "switch", "switches") == "1 switch" and plural(3, "switch", "switches") == "3 switches"
    n = len(plan.pieces)
    assert f", {n} piece{'' if n == 1 else 's'}, " in repr(plan)
    assert repr(pg.PiecewisePath([pg.LinearPath([0.0, 0.0], [1.0, 1.0])], [0.0, 1.0])) == "PiecewisePath(1 piece)"


@pytest.mark.subprocess
def test_version(capsys):
    r = _run("--version")
    assert r.returncode == 0 and r.stdout == f"pathgraph {pg.__version__}\n" and r.stderr == ""
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out == f"pathgraph {pg.__version__}\n"


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.service
def test_serve_on_a_port_in_use(library):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = _run("serve", "--library", library, "--port", str(port))
    assert r.returncode == cli.EXIT_ADDRESS == 4, r.stderr
    assert (
        r.stderr == f"pathgraph: cannot serve on 127.0.0.1:{port}: the port is in use (another server?); "
        "choose another --port\n"
    )
    with socket.socket() as s:  # before the library is opened
        s.bind(("127.0.0.1", 0))
        s.listen()
        r = _run("serve", "--library", "/nonexistent.db", "--port", str(s.getsockname()[1]))
    assert r.returncode == 4 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    for exit_code in ("4 ", "4 serve"):
        assert exit_code in (cli.__doc__ + cli.build_parser().epilog)
    assert issubclass(pg.BindError, pg.PathgraphError)


@pytest.mark.slow
def test_one_port_range_for_cli_and_service(library):
    """service.serve checks the port for both faces: [0, 65535], 0 being any free port (the log names it)."""
    from pathgraph.faces.service import serve

    for bad in ("65536", "-1"):
        r = _run("serve", "--library", library, "--port", bad)
        assert r.returncode == cli.EXIT_INPUT == 2, r.stderr
        assert r.stderr == f"pathgraph: --port must be an integer in [0, 65535] (0: any free port), got {bad}\n"
        with pytest.raises(pg.InputError, match=r"--port must be an integer in \[0, 65535\]"):
            serve(library, port=int(bad))
    with _serving(library, threads=1) as (port, _):
        assert _until_ready(port)[-1] == (200, "ok")


@contextmanager
def _serving(library: str, threads: int):
    """``pathgraph serve --port 0`` in a subprocess: (the port it says it listens on, its stderr lines so far;
    the rest are appended when it has been stopped)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [sys.executable, "-m", "pathgraph", "serve", "--library", library, "--port", "0", "--threads", str(threads)],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    watchdog = threading.Timer(120, proc.kill)
    watchdog.start()
    lines = []
    try:
        port = None
        for line in proc.stderr:
            lines.append(line)
            found = re.search(r"running on http://127\.0\.0\.1:(\d+)", line)
            if found:
                port = int(found.group(1))
                break
        assert port, "serve --port 0 did not say which port it listens on: " + "".join(lines)
        yield port, lines
    finally:
        watchdog.cancel()
        proc.terminate()
        lines.append(proc.communicate(timeout=30)[1])


def _health(port: int) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=10) as r:
            return r.status, json.loads(r.read())["status"]
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())["status"]


def _until_ready(port: int, limit: float = 90.0) -> list[tuple[int, str]]:
    """Every /health answer, polled every 20 ms, until the first 200 (or ``limit`` s)."""
    seen, t0 = [], time.monotonic()
    while time.monotonic() - t0 < limit:
        seen.append(_health(port))
        if seen[-1][0] == 200:
            break
        time.sleep(0.02)
    return seen


@pytest.mark.slow
def test_serve_says_loading_until_every_process_has_opened_the_library(library):
    """serve binds at once, logs "loading LIBRARY (N primitives)…", answers /health with 503 {"status": "loading"}
    (and /plan with a 503 saying so) until both planning processes have opened the library, then logs
    "ready in X s" and answers 200 and plans."""
    with _serving(library, threads=2) as (port, lines):
        body = json.dumps({"start": [float(v) for v in START.split(",")], "goal": [float(v) for v in GOAL.split(",")]})
        early = urllib.request.Request(
            f"http://127.0.0.1:{port}/plan", body.encode(), {"Content-Type": "application/json"}
        )
        try:
            early_status = urllib.request.urlopen(early, timeout=60).status
        except urllib.error.HTTPError as e:
            early_status = e.code
            assert e.code == 503 and json.loads(e.read())["detail"]["library"] == "loading"
        seen = _until_ready(port)
        assert seen[-1] == (200, "ok") and all(a == (503, "loading") for a in seen[:-1]), seen
        assert len(seen) > 1 or early_status == 503, "the processes were ready before the server answered"
        with urllib.request.urlopen(early, timeout=60) as r:
            assert r.status == 200 and json.loads(r.read())["ok"]
    log = "".join(lines)
    assert re.search(r"pathgraph: loading .*lib.db \([0-9,]+ primitives\) in 2 planning processes…", log), log
    assert re.search(r"pathgraph: ready in [0-9.]+ s", log), log


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077])
def test_output_files_honour_the_umask(plan, panda, tmp_path, mask):
    with _umask(mask):
        plan.write_json(tmp_path / "p.json")
        plan.to_csv(tmp_path / "p.csv")
        fig, _ = plt.subplots()
        save_figure(fig, str(tmp_path / "p.png"))
        atomic_write(tmp_path / "p.json", "{}")  # replacing a file: the new one's mode
        if mask == 0o002:
            build_library(
                panda, str(tmp_path / "lib.db"), BuildOptions(primitives=4, seed=1, n_grid=10), robot_name="panda"
            )
    names = sorted(os.listdir(tmp_path))
    assert names == sorted(["p.json", "p.csv", "p.png"] + (["lib.db", "lib.db.arrays"] if mask == 0o002 else [])), names
    for name in names:
        if name != "lib.db.arrays":
            assert _mode(tmp_path / name) == 0o666 & ~mask, name
    for folder, dirs, files in os.walk(tmp_path / "lib.db.arrays"):  # the library's sidecar, too
        assert _mode(folder) == 0o777 & ~mask, folder
        for name in files:
            assert _mode(os.path.join(folder, name)) == 0o666 & ~mask, name
    if mask == 0o002:
        assert len(pg.Library.open(str(tmp_path / "lib.db")).primitives) == 4


def test_atomic_writes_leave_the_old_file_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    atomic_write(target, b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            Path(tmp).write_bytes(b"half")
            raise RuntimeError("writer failed")
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["out.bin"]
    with atomic_path(target, suffix=".bin") as tmp:
        assert tmp.endswith(".bin") and os.path.dirname(tmp) == str(tmp_path)
        Path(tmp).write_bytes(b"new")
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["out.bin"]
    with pytest.raises(pg.InputError, match="does not exist"):
        atomic_write(tmp_path / "missing" / "x.json", "{}")
    with pytest.raises(pg.InputError, match="is a directory"):
        atomic_write(tmp_path, "{}")


@pytest.mark.subprocess
def test_license_gitignore_and_readme_install():
    text = (ROOT / "LICENSE").read_text()
    assert "Copyright (c) 2026, the pathgraph developers" in text and "Redistribution and use" in text
    assert "Neither the name of the copyright holder" in text  # the third clause
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == {"text": "BSD-3-Clause"}
    readme = (ROOT / "README.md").read_text()
    version = project["requires-python"].removeprefix(">=")
    assert f"Python {version} or later" in readme and "GB" in readme
    assert re.search(r"Exit codes of the `pathgraph` command: .*4 `serve`", readme.replace("\n", " "))
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    written = [
        "panda.db",
        "box.db",
        "panda.db-wal",
        "plan.json",
        "plan.csv",
        "plan.png",
        "pathgraph-demo.png",
        "paper-figures/fig1_joint_space.png",
        "tokens",
    ]
    r = subprocess.run(["git", "check-ignore", *written], cwd=ROOT, capture_output=True, text=True)
    assert sorted(r.stdout.split()) == sorted(written), r.stdout
    r = subprocess.run(
        ["git", "check-ignore", "docs/demo.png", "examples/crate.json"], cwd=ROOT, capture_output=True, text=True
    )
    assert r.stdout == ""


@pytest.mark.slow
def test_serve_stops_when_its_planning_processes_cannot_open_the_library(library, tmp_path):
    """A library the planning processes cannot open (here its robot cannot be rebuilt) is found after the
    server listens: /health says "failed", the server stops, and serve exits 2 saying why."""
    import shutil
    import sqlite3

    broken = str(tmp_path / "broken.db")
    shutil.copy(library, broken)
    conn = sqlite3.connect(broken)
    with conn:
        params = json.loads(conn.execute("SELECT value FROM meta WHERE key = 'params'").fetchone()[0])
        params["robot"] = "no-such-robot"
        conn.execute("UPDATE meta SET value = ? WHERE key = 'params'", (json.dumps(params, sort_keys=True),))
    conn.close()
    r = _run("serve", "--library", broken, "--port", "0")
    assert r.returncode == cli.EXIT_INPUT, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("pathgraph: ") and "cannot rebuild the library's robot 'no-such-robot'" in last, r.stderr
    assert "Traceback" not in r.stderr
