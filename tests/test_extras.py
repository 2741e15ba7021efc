"""The optional extras: ``[service]``, ``[dask]`` and ``[plot]`` are not core dependencies; without
them ``import pathgraph``, ``pathgraph.Library`` and ``pathgraph build/info/plan`` work, and each face that needs
one fails with one line naming it. Real child processes in which the extras' packages cannot be imported:
a folder first on PYTHONPATH holds a package of each name whose import raises ImportError."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pathgraph._extras import EXTRAS

ROOT = Path(__file__).resolve().parent.parent
START = "-0.3,-0.785,0,-2.356,0,1.571,0.785"
GOAL = "-0.45,1.0,0.19,-0.86,-0.38,2.0,-0.19"
HIDDEN = sorted({module for modules in EXTRAS.values() for module in modules})


def _message(what: str, extra: str) -> str:
    return f"{what} needs the {extra} extra: pip install 'pathgraph[{extra}]'\n"


@pytest.fixture(scope="module")
def without_extras(tmp_path_factory) -> dict:
    """The environment of a child process in which fastapi, uvicorn, prometheus_client, matplotlib, dask and
    distributed cannot be imported."""
    hidden = tmp_path_factory.mktemp("hidden")
    for module in HIDDEN:
        (hidden / module).mkdir()
        (hidden / module / "__init__.py").write_text(
            f"raise ImportError('{module} is hidden by tests/test_extras.py')\n"
        )
    path = os.pathsep.join([str(hidden), str(ROOT), os.environ.get("PYTHONPATH", "")])
    return dict(os.environ, PYTHONPATH=path)


def _python(env: dict, *args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300, env=env, cwd=cwd)


def test_pyproject_extras():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    core = " ".join(project["dependencies"]).lower()
    for name in ("fastapi", "uvicorn", "prometheus", "matplotlib", "dask"):
        assert name not in core, name
    extras = project["optional-dependencies"]
    assert set(EXTRAS) <= set(extras)
    assert "pathgraph[service,dask,plot,dae,view,ros2]" in extras["test"]  # .[test]: all the tests and the demo need
    named = {
        "service": ("fastapi", "uvicorn", "prometheus-client"),
        "dask": ("dask",),
        "plot": ("matplotlib",),
        "view": ("meshcat",),
        "ros2": ("rosbags",),
    }
    for extra, distributions in named.items():
        assert all(any(req.startswith(d) for req in extras[extra]) for d in distributions), extra


@pytest.mark.slow
@pytest.mark.subprocess
def test_the_core_works_without_the_extras(without_extras, tmp_path):
    env = without_extras
    r = _python(env, "-c", "import fastapi")
    assert r.returncode != 0 and "hidden by tests/test_extras.py" in r.stderr  # the hiding works
    lib = str(tmp_path / "lib.db")
    r = _python(
        env, "-m", "pathgraph", "build", "--robot", "panda", "--primitives", "10", "--n-grid", "20", "--out", lib
    )
    assert r.returncode == 0, r.stderr
    r = _python(env, "-m", "pathgraph", "info", lib)
    assert r.returncode == 0 and "primitives 10 of 10 requested" in r.stdout, r.stderr
    r = _python(
        env,
        "-m",
        "pathgraph",
        "plan",
        "--library",
        lib,
        "--start",
        START,
        "--goal",
        GOAL,
        "--csv",
        "p.csv",
        cwd=tmp_path,
    )
    assert r.returncode == 0 and "certificate passed" in r.stdout, r.stderr
    assert (tmp_path / "p.csv").is_file()
    code = f"""
import sys
import pathgraph as pg
lib = pg.Library.open({lib!r})
plan = lib.plan([{START}], [{GOAL}])
assert plan.ok and plan.certificate.passed, plan.reason
lib.ready()  # the warm-up's thread done importing too (it counts; and sys.modules no longer changes)
loaded = sorted(m for m in list(sys.modules) if m.split(".")[0] in {HIDDEN!r})
assert not loaded, loaded
print("ok", plan.method)
"""
    r = _python(env, "-c", code)
    assert r.returncode == 0 and r.stdout.startswith("ok "), r.stderr


@pytest.mark.subprocess
@pytest.mark.parametrize(
    "args, what, extra",
    [
        (["serve", "--library", "lib.db", "--port", "0"], "pathgraph serve", "service"),
        (["demo", "--out", "demo.png"], "pathgraph demo", "plot"),
        (["paper-example", "--out-dir", "figures"], "pathgraph paper-example", "plot"),
        (
            ["plan", "--library", "lib.db", "--start", START, "--goal", GOAL, "--plot", "p.png"],
            "pathgraph plan --plot",
            "plot",
        ),
        (
            ["build", "--robot", "panda", "--primitives", "5", "--out", "lib.db", "--scheduler", "tcp://127.0.0.1:1"],
            "pathgraph build --scheduler",
            "dask",
        ),
        (
            ["plan", "--library", "lib.db", "--start", START, "--goal", GOAL, "--html", "p.html"],
            "pathgraph plan --html",
            "view",
        ),
        (["view", "p.json", "--library", "lib.db", "--out", "p.html"], "pathgraph view", "view"),
        (
            ["plan", "--library", "lib.db", "--start", START, "--goal", GOAL, "--bag", "bag"],
            "pathgraph plan --bag",
            "ros2",
        ),
    ],
    ids=["serve", "demo", "paper-example", "plan-plot", "build-scheduler", "plan-html", "view", "plan-bag"],
)
@pytest.mark.slow
def test_a_face_without_its_extra_says_which(without_extras, tmp_path, args, what, extra):
    from pathgraph.faces.cli import EXIT_INPUT

    r = _python(without_extras, "-m", "pathgraph", *args, cwd=tmp_path)
    assert (r.returncode, r.stderr, r.stdout) == (EXIT_INPUT, _message(what, extra), "")
    assert not os.listdir(tmp_path)  # it stopped before doing anything


@pytest.mark.subprocess
def test_the_library_faces_raise_missing_extra_error(without_extras, tmp_path):
    code = """
import pathgraph as pg
from pathgraph.errors import MissingExtraError
from library_builders.build import BuildOptions, build_library
for module in ("pathgraph.faces.plotting", "pathgraph.faces.service", "pathgraph.faces.demo"):
    try:
        __import__(module)
        if module == "pathgraph.faces.demo":
            from pathgraph.faces.demo import run_demo
            run_demo("demo.png", n_grid=10)
    except ImportError as exc:  # a MissingExtraError is an ImportError and a PathgraphError
        assert isinstance(exc, MissingExtraError) and isinstance(exc, pg.PathgraphError), repr(exc)
        print(exc)
try:
    build_library(pg.Robot.planar_2link(), "lib.db", BuildOptions(primitives=3), scheduler="tcp://127.0.0.1:1")
except MissingExtraError as exc:
    print(exc, exc.name)
"""
    r = _python(without_extras, "-c", code, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [
        _message("pathgraph.faces.plotting", "plot").strip(),
        _message("pathgraph.faces.service", "service").strip(),
        _message("pathgraph.faces.plotting", "plot").strip(),
        _message("a library build on a Dask scheduler", "dask").strip() + " dask",
    ]
    assert not os.listdir(tmp_path)  # the build stopped before writing its file
