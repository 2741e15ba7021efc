"""The 3-D view of a plan (pathgraph/faces/view.py): one self-contained HTML page, checked in a real headless
browser — Debian's Chromium (/usr/bin/chromium; .ci/run installs it) driven by Playwright, WebGL through
SwiftShader: it opens offline (no request leaves the file), logs no error, plays on load, opens paused at
``#t=...``, shows the robot in another pose at another time (pixels of two screenshots compared, and the same
comparison with the robot hidden shows it would fail on a blank page), and toggles the collision geometry."""

from __future__ import annotations

import io
import json
import os
import re

import numpy as np
import pytest

import pathgraph as pg
from pathgraph.faces import cli
from pathgraph.faces.view import FPS, PlanView, certificate_summary, view_plan

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
START = [-0.3, -0.785, 0, -2.356, 0, 1.571, 0.785]
GOAL = [-0.45, 1.0, 0.19, -0.86, -0.38, 2.0, -0.19]
SCENE = os.path.join(os.path.dirname(__file__), "..", "examples", "crate.json")


@pytest.fixture(scope="module")
def lib(small_library) -> pg.Library:
    return pg.Library.open(small_library)


@pytest.fixture(scope="module")
def plan(lib) -> pg.Plan:
    """A library route around the crate in pieces (no straight line, not drawn tight): switches to mark."""
    plan = lib.plan(START, GOAL, SCENE, direct=False, smooth=False)
    assert plan.ok and len(plan.pieces) > 1, plan
    return plan


@pytest.fixture(scope="module")
def page_file(lib, plan, tmp_path_factory) -> str:
    path = str(tmp_path_factory.mktemp("page") / "plan.html")
    view = lib.view(plan, SCENE, path)
    assert isinstance(view, PlanView) and view.path == path
    return path


@pytest.mark.slow
def test_the_page_is_one_file_with_everything_inlined(lib, plan, page_file):
    text = open(page_file, encoding="utf-8").read()
    assert text.startswith("<!DOCTYPE html>") and text.count("<script") == 2  # the viewer, then the page's own
    assert not re.search(r"<(script|link|img|iframe)\b[^>]*\b(src|href)\s*=", text, re.I)  # nothing loaded
    assert "MeshCat" in text and "three" in text.lower()  # meshcat's viewer (three.js inside) inlined
    size = os.path.getsize(page_file)
    assert 1e6 < size < 8e6, size  # the viewer 0.85 MB, the Panda's visual meshes 3.3 MB, the motion
    data = json.loads(re.search(r"const D = (\{.*?\});\n", text).group(1).replace("<\\/", "</"))
    assert data["duration"] == pytest.approx(plan.duration)
    assert data["frames"] == int(np.ceil(plan.duration * FPS)) + 1
    assert [p[2] for p in data["pieces"]] == [p.entry for p in plan.pieces]
    assert len(data["nodes"]) == lib.robot.dof  # one moving frame per joint
    assert "certificate passed" in text and "1 obstacle" in text
    shown = view_plan(lib.robot, plan.to_json(), SCENE)  # a plan's JSON document gives the same page
    assert shown.path is None and len(shown.html) == pytest.approx(len(text), rel=1e-3)
    frame = shown._repr_html_()  # inline in a notebook: the page in an iframe's srcdoc
    assert frame.startswith("<iframe srcdoc=") and "&lt;!DOCTYPE html&gt;" in frame
    assert re.fullmatch(r"PlanView\(\d+\.\d MB\)", repr(shown))


def test_the_certificate_summary(plan):
    cert = plan.certificate.to_dict()
    lines = certificate_summary(cert)
    assert lines[0] == "certificate passed"
    for name in ("torque", "velocity", "acceleration", "jerk"):
        assert f"{name} {cert['checks'][f'{name}_limits']['value']:.3f}" in lines[1]
    assert f"{1e3 * cert['min_clearance']:.1f} mm (continuous)" in lines[2]
    assert cert["collision_geometry"]["digest"] in lines[3]
    failed = dict(cert, passed=False, reason="torque 1.2 x its limit", min_clearance=None, collision_guarantee=None)
    assert certificate_summary(failed)[0] == "certificate FAILED: torque 1.2 x its limit"
    assert "collisions not checked" in certificate_summary(failed)
    assert certificate_summary(None) == ["no certificate"]


def test_bad_plans_are_refused_with_one_line(small_library, lib, plan, ur5, tmp_path, capsys):
    good = tmp_path / "plan.json"
    plan.write_json(good)
    other = plan.to_json()
    other["joint_names"] = list(ur5.joint_names)
    other["points"] = [dict(p, positions=p["positions"][:6]) for p in other["points"]]
    failed = dict(plan.to_json(), ok=False, reason="no route", points=[])
    cases = {
        "missing.json": "plan file not found: ",
        "scene.json": "is not a pathgraph plan",
        "text.json": "is not JSON",
        "failed.json": "has no trajectory: no route",
        "ur5.json": "is for the joints shoulder_pan_joint",
        "route.json": "route must be a list of pieces with t_start and t_end",
    }
    (tmp_path / "route.json").write_text(json.dumps(dict(plan.to_json(), route=[{"t_start": "0"}])))
    (tmp_path / "scene.json").write_text(open(SCENE).read())
    (tmp_path / "text.json").write_text("not json")
    (tmp_path / "failed.json").write_text(json.dumps(failed))
    (tmp_path / "ur5.json").write_text(json.dumps(other))
    for name, said in cases.items():
        with pytest.raises(pg.InputError, match=re.escape(said)):
            lib.view(str(tmp_path / name))
        out = str(tmp_path / "out.html")
        assert cli.main(["view", str(tmp_path / name), "--library", small_library, "--out", out]) == cli.EXIT_INPUT
        stdout, stderr = capsys.readouterr()
        assert stdout == "" and stderr.count("\n") == 1 and said in stderr, stderr
        assert not os.path.exists(out)
    assert cli.main(["view", str(good), "--library", small_library, "--out", str(tmp_path / "no" / "p.html")]) == 2
    assert "directory" in capsys.readouterr().err
    assert cli.main(["view", str(good), "--library", small_library, "--out", str(tmp_path / "p.html")]) == cli.EXIT_OK
    assert capsys.readouterr().out.startswith(f"wrote {tmp_path / 'p.html'} (")


def test_plan_writes_the_view(small_library, tmp_path, capsys):
    out = tmp_path / "plan.html"
    args = [
        "plan",
        "--library",
        small_library,
        "--start",
        ",".join(map(str, START)),
        "--goal",
        ",".join(map(str, GOAL)),
    ]
    assert cli.main([*args, "--scene", SCENE, "--html", str(out)]) == cli.EXIT_OK
    assert f"wrote {out}" in capsys.readouterr().out
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>") and "1 obstacle" in out.read_text()
    assert cli.main([*args, "--html", str(tmp_path / "no" / "p.html")]) == cli.EXIT_INPUT  # before planning
    assert "--html: directory" in capsys.readouterr().err


# --------------------------------------------------------------------------- in a real browser
def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """The fraction of pixels whose colour differs by more than 24 in a channel."""
    return float(np.mean(np.abs(a - b).max(axis=2) > 24))


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK), reason=f"no Chromium at {CHROMIUM} (.ci/run installs it)")
def test_in_a_real_browser(page_file, plan):
    from playwright.sync_api import sync_playwright

    url = "file://" + os.path.abspath(page_file)
    T = plan.duration
    errors, requests = [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 900, "height": 640})
            page.on("console", lambda m: m.type == "error" and errors.append(m.text))
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("request", lambda r: r.url.startswith(("file:", "data:", "blob:")) or requests.append(r.url))

            def load(fragment: str = "") -> None:
                page.goto(url + fragment)
                page.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)

            def now() -> float:
                return float(page.evaluate("document.body.dataset.t"))

            def shot(t: float) -> np.ndarray:
                page.evaluate(f"location.hash = '#t={t}'")  # the fragment alone changes: paused at t
                page.wait_for_function(f"Math.abs(document.body.dataset.t - {t}) < 1e-4")
                page.wait_for_timeout(200)
                return _pixels(page.screenshot())

            load()  # plays on load, at real time
            page.wait_for_timeout(600)
            assert 0.2 < now() < min(T, 3.0), now()
            assert page.text_content("#play") == "pause"
            at = min(1.5, T / 2)
            load(f"#t={at}")  # opens paused at t
            assert now() == pytest.approx(at, abs=1e-4) and page.text_content("#play") == "play"
            page.wait_for_timeout(300)
            assert now() == pytest.approx(at, abs=1e-4)  # and stays there
            page.add_style_tag(content="#info, #bar { visibility: hidden; }")  # the 3-D view alone from here
            page.wait_for_timeout(200)
            middle = _pixels(page.screenshot())
            start, end = shot(0), shot(T)
            moved = _changed(start, end)
            assert moved > 0.005 and _changed(start, middle) > 0.005, moved  # the robot in different poses
            # the same comparison with the robot hidden (trace, marks, crate and grid stay): a blank page fails it
            page.evaluate("viewer.set_property(['pathgraph', 'robot'], 'visible', false); viewer.set_dirty()")
            still = _changed(shot(0), shot(T))
            assert still < 0.0005 < moved, (still, moved)
            assert _changed(start, shot(0)) > 0.005  # and the robot is drawn at all
            page.evaluate("viewer.set_property(['pathgraph', 'robot'], 'visible', true); viewer.set_dirty()")
            assert _changed(start, shot(0)) == 0.0
            # the collision geometry the certificate checked, orange where the toggle shows it
            page.evaluate("document.getElementById('collision').click()")
            page.wait_for_timeout(200)
            shown = _pixels(page.screenshot())
            orange = lambda img: float(np.mean((img[..., 0] - img[..., 2] > 80) & (img[..., 1] > 80)))  # noqa: E731
            assert orange(start) < 0.001 < orange(shown), (orange(start), orange(shown))
        finally:
            browser.close()
    assert errors == [] and requests == [], (errors, requests)
