"""Bad input everywhere, one table: each case through the Python API must raise a specific pathgraph error
whose message names the problem (or, for goal = start, give a valid empty plan); the same queries through the
CLI exit 2 with one line on stderr and no traceback; over HTTP (tests/test_service.py) they get a 4xx with a
JSON reason, never a 5xx.

CASES is (id, call, expected error, message fragment). The class is checked exactly (a RobotError where a
RobotError is due, not just any InputError), never a bare ValueError/TypeError from numpy, Python or
pinocchio; the message is one line and contains the fragment (or one of a tuple of fragments). A call's
parameters name what it is given: ``L`` the module's Panda library, ``F`` the folder of bad files, ``R`` the
Panda (fixtures, built on first use), ``r`` the planar arm; a call without parameters builds what it needs
through the cached helpers below.
"""

from __future__ import annotations

import functools
import inspect
import json
import sqlite3
import subprocess
import sys
from pathlib import Path as FsPath

import numpy as np
import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.errors import InfeasibleError, InputError, PathgraphError, RobotError
from pathgraph.geometry.scene import Obstacle, Scene
from pathgraph.library.storage import StorageError

NAN, INF = float("nan"), float("inf")
Q_PANDA = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
START = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
GOAL = [0.45, 1.0, 0.19, -0.86, -0.38, 2.0, -0.19]


@pytest.fixture(scope="module")
def lib(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("bad") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=120, seed=2, n_grid=30), robot_name="panda")
    return pg.Library.open(out)


@pytest.fixture(scope="module")
def files(lib, tmp_path_factory, ur5):
    d = tmp_path_factory.mktemp("files")
    data = open(lib.path, "rb").read()
    (d / "truncated.db").write_bytes(data[: len(data) // 3])
    (d / "garbage.db").write_bytes(b"not a database at all" * 100)
    other = d / "schema.db"
    other.write_bytes(data)
    with sqlite3.connect(other) as c:
        c.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    build_library(ur5, str(d / "ur5.db"), BuildOptions(primitives=8, seed=1, n_grid=20), robot_name="ur5")
    (d / "bad-scene.yaml").write_text("world: {collision_objects: [{id: a, primitives: [{type: box}]}]}\n")
    (d / "words.json").write_text("{not json")
    sqlite3.connect(d / "empty.db").close()
    hollow = d / "hollow.db"
    hollow.write_bytes(data)
    with sqlite3.connect(hollow) as c:
        c.execute("DELETE FROM segments")
        c.execute("DELETE FROM switches")
        c.execute("DELETE FROM primitives")
    return d


def _blocking_scene(panda) -> Scene:
    """A box around the start's hand: the start is in collision."""
    p = panda.frame_position(np.array(START))[0]
    return Scene([Obstacle("block", "box", (0.3, 0.3, 0.3), tuple(p))])


# Lazily built, shared objects (the table is built at import time; robots load on first use only).
@functools.lru_cache(maxsize=None)
def _planar() -> pg.Robot:
    return pg.Robot.planar_2link()


@functools.lru_cache(maxsize=None)
def _panda() -> pg.Robot:
    return pg.Robot.from_example("panda")


@functools.lru_cache(maxsize=None)
def line2() -> pg.LinearPath:
    return pg.LinearPath([0.0, 0.0], [0.5, 0.5])


@functools.lru_cache(maxsize=None)
def line7() -> pg.LinearPath:
    return pg.LinearPath(Q_PANDA, Q_PANDA + 0.3)


@functools.lru_cache(maxsize=None)
def ras2() -> pg.ReachAvoidSet:
    return pg.reach_avoid_set(_planar(), line2(), n_grid=50)


@functools.lru_cache(maxsize=None)
def prof2() -> pg.Profile:
    return ras2().time_optimal(0.0)


def ras(**kw):
    """reach_avoid_set on the planar arm and a straight line, with keyword overrides."""
    args = dict(robot=_planar(), path=line2(), n_grid=20)
    args.update(kw)
    return pg.reach_avoid_set(args.pop("robot"), args.pop("path"), **args)


class _NanPath:
    """A protocol path (callable, .dof) that returns NaN positions beyond s = 0.5."""

    dof = 2

    def __call__(self, s, order=0):
        s = np.asarray(s, dtype=float)
        out = np.zeros(s.shape + (2,))
        out[..., 0] = np.where(s > 0.5, NAN, s) if order == 0 else 1.0
        return out


_LP2 = pg.LinearPath([0.0, 0.0], [0.5, 0.5])
RobotE, PathE, InputE, InfE = pg.RobotError, pg.PathError, pg.InputError, pg.InfeasibleError

CASES = [
    # ------------------------------------------------------------------ queries, libraries, files, limits
    ("start-wrong-dimension", lambda L, F, R: L.plan(START[:6], GOAL), RobotError, "7 joint positions"),
    ("goal-wrong-dimension", lambda L, F, R: L.plan(START, GOAL + [0.0]), RobotError, "7 joint positions"),
    ("start-nan", lambda L, F, R: L.plan([np.nan] + START[1:], GOAL), RobotError, "finite"),
    ("goal-inf", lambda L, F, R: L.plan(START, GOAL[:6] + [np.inf]), RobotError, "finite"),
    ("start-words", lambda L, F, R: L.plan(["a"] * 7, GOAL), RobotError, "numeric"),
    ("goal-none", lambda L, F, R: L.plan(START, None), RobotError, "goal"),
    ("start-outside-limits", lambda L, F, R: L.plan([5.0] + START[1:], GOAL), RobotError, "outside the limits"),
    (
        "goal-outside-limits",
        lambda L, F, R: L.plan(START, GOAL[:3] + [1.0] + GOAL[4:]),
        RobotError,
        "outside the limits",
    ),
    ("start-in-collision", lambda L, F, R: L.plan(START, GOAL, _blocking_scene(R)), InputError, "in collision"),
    ("goal-unknown-named-state", lambda L, F, R: L.plan(START, "nowhere"), InputError, "known states default"),
    (
        "unknown-frame",
        lambda L, F, R: L.plan(START, {"frame": "nose", "position": [0.3, 0, 0.5], "quaternion": [0, 0, 0, 1]}),
        RobotError,
        "no frame",
    ),
    (
        "pose-zero-quaternion",
        lambda L, F, R: L.plan(START, {"position": [0.3, 0, 0.5], "quaternion": [0, 0, 0, 0]}),
        InputError,
        "non-zero",
    ),
    (
        "pose-nan",
        lambda L, F, R: L.plan(START, {"position": [np.nan, 0, 0.5], "quaternion": [0, 0, 0, 1]}),
        InputError,
        "finite",
    ),
    ("dt-zero", lambda L, F, R: L.plan(START, GOAL, dt=0), InputError, "dt"),
    ("dt-words", lambda L, F, R: L.plan(START, GOAL, dt="fast"), InputError, "dt"),
    ("goal-speed-reversed", lambda L, F, R: L.plan(START, GOAL, goal_speed=(1.0, 0.5)), InputError, "goal_speed"),
    ("scene-missing-file", lambda L, F, R: L.plan(START, GOAL, str(F / "nope.yaml")), InputError, "not found"),
    ("scene-malformed", lambda L, F, R: L.plan(START, GOAL, str(F / "bad-scene.yaml")), InputError, "primitive_poses"),
    ("scene-not-json", lambda L, F, R: L.plan(START, GOAL, str(F / "words.json")), InputError, "words.json"),
    (
        "scene-dict-malformed",
        lambda L, F, R: L.plan(START, GOAL, {"obstacles": [{"type": "box"}]}),
        InputError,
        "obstacle",
    ),
    ("retarget-not-a-plan", lambda L, F, R: L.retarget("plan", 0.0, GOAL), InputError, "retarget"),
    ("retarget-t-outside", lambda L, F, R: L.retarget(L.plan(START, GOAL), 99.0, START), InputError, "outside"),
    ("library-missing", lambda L, F, R: pg.Library.open(str(F / "missing.db")), StorageError, "not found"),
    (
        "library-truncated",
        lambda L, F, R: pg.Library.open(str(F / "truncated.db")),
        StorageError,
        ("corrupt", "truncated", "not a pathgraph library"),
    ),
    (
        "library-garbage",
        lambda L, F, R: pg.Library.open(str(F / "garbage.db")),
        StorageError,
        ("corrupt", "truncated", "not a pathgraph library"),
    ),
    ("library-schema-99", lambda L, F, R: pg.Library.open(str(F / "schema.db")), StorageError, "schema version 99"),
    ("library-other-robot", lambda L, F, R: pg.Library.open(str(F / "ur5.db"), robot=R), StorageError, "robot"),
    (
        "library-empty-sqlite",
        lambda L, F, R: pg.Library.open(str(F / "empty.db")),
        StorageError,
        "not a pathgraph library",
    ),
    ("robot-unknown-name", lambda L, F, R: pg.Robot.from_example("wall-e"), RobotError, "unknown robot"),
    ("limits-empty", lambda L, F, R: R.with_limits(torque_limit=[]), RobotError, "torque_limit"),
    ("limits-inconsistent", lambda L, F, R: R.with_limits(velocity_limit=[1.0, 2.0]), RobotError, "7 entries"),
    ("limits-negative", lambda L, F, R: R.with_limits(torque_limit=-1.0), RobotError, "positive"),
    (
        "library-other-limits",
        lambda L, F, R: pg.Library.open(L.path, robot=R.with_limits(torque_limit=0.5)),
        StorageError,
        "robot",
    ),
    (
        "path-leaving-joint-limits",
        lambda L, F, R: build_library(
            R, str(F / "user.db"), BuildOptions(primitives=4), user_paths=[pg.LinearPath(START, [4.0] + START[1:])]
        ),
        InputError,
        "leaves the joint limits",
    ),
    (
        "library-without-primitives",
        lambda L, F, R: pg.Library.open(str(F / "hollow.db")),
        StorageError,
        "no primitives",
    ),
    ("build-zero-primitives", lambda L, F, R: BuildOptions(primitives=0), InputError, "primitives"),
    ("build-negative-grid", lambda L, F, R: BuildOptions(primitives=10, n_grid=-3), InputError, "n-grid"),
    ("build-words-count", lambda L, F, R: BuildOptions(primitives="many"), InputError, "primitives"),
    # ------------------------------------------------------------------ non-finite input
    ("spline-waypoint-nan", lambda r: pg.SplinePath([[0, 0], [NAN, 0], [1, 1]]), pg.PathError, "finite"),
    ("spline-waypoint-inf", lambda r: pg.SplinePath([[0, 0], [1, INF], [1, 1]]), pg.PathError, "finite"),
    ("spline-knots-nan", lambda r: pg.SplinePath([[0, 0], [1, 0], [1, 1]], knots=[0, NAN, 1]), pg.PathError, "finite"),
    ("linear-q0-nan", lambda r: pg.LinearPath([0, NAN], [1, 1]), pg.PathError, "q0 must be finite"),
    ("linear-q1-inf", lambda r: pg.LinearPath([0, 0], [1, -INF]), pg.PathError, "q1 must be finite"),
    ("poly-coeffs-nan", lambda r: pg.PolynomialPath([[0, NAN], [0, 1]]), pg.PathError, "coeffs must be finite"),
    ("hermite-dq1-inf", lambda r: pg.HermitePath([0, 0], [1, 1], [0, 0], [INF, 0]), pg.PathError, "dq1 must be finite"),
    (
        "torque-limit-nan",
        lambda r: r.with_limits(torque_limit=[NAN, 1.0]),
        pg.RobotError,
        "torque_limit must be finite",
    ),
    (
        "torque-limit-inf",
        lambda r: r.with_limits(torque_limit=[INF, 1.0]),
        pg.RobotError,
        "torque_limit must be finite",
    ),
    (
        "velocity-limit-nan",
        lambda r: r.with_limits(velocity_limit=[1.0, NAN]),
        pg.RobotError,
        "velocity_limit must be finite",
    ),
    (
        "acceleration-limit-inf",
        lambda r: r.with_limits(acceleration_limit=[INF, 1.0]),
        pg.RobotError,
        "acceleration_limit must be finite",
    ),
    ("energy-limit-nan", lambda r: r.with_limits(energy_limit=NAN), pg.RobotError, "energy_limit"),
    (
        "target-nan",
        lambda r: pg.reach_avoid_set(r, _LP2, target=(NAN, 1.0), n_grid=10),
        pg.InputError,
        "target must be finite",
    ),
    (
        "target-hi-nan",
        lambda r: pg.reach_avoid_set(r, _LP2, target=(0.0, NAN), n_grid=10),
        pg.InputError,
        "target must be finite",
    ),
    (
        "target-inf-lo",
        lambda r: pg.reach_avoid_set(r, _LP2, target=(INF, INF), n_grid=10),
        pg.InputError,
        "target must be finite",
    ),
    ("margin-nan", lambda r: pg.reach_avoid_set(r, _LP2, margin=NAN, n_grid=10), pg.InputError, "margin"),
    ("s-target-nan", lambda r: pg.reach_avoid_set(r, _LP2, s_target=NAN, n_grid=10), pg.InputError, "s_target"),
    ("grid-nan", lambda r: pg.reach_avoid_set(r, _LP2, grid=[0.0, NAN, 1.0]), pg.InputError, "grid must be finite"),
    (
        "forward-start-nan",
        lambda r: pg.forward_reachable_set(r, _LP2, start=(NAN, 0.0), n_grid=10),
        pg.InputError,
        "start must be finite",
    ),
    ("path-returns-nan", lambda r: pg.reach_avoid_set(r, _NanPath(), n_grid=10), pg.InputError, "non-finite"),
    ("path-s-nan", lambda r: _LP2(NAN), pg.PathError, "finite"),
    ("path-s-inf-array", lambda r: _LP2(np.array([0.1, INF])), pg.PathError, "finite"),
    ("path-s-nan-order2", lambda r: _LP2(NAN, 2), pg.PathError, "finite"),
    ("sd-start-nan", lambda r: pg.reach_avoid_set(r, _LP2, n_grid=10).time_optimal(NAN), pg.InputError, "sd_start"),
    ("lam-nan", lambda r: pg.reach_avoid_set(r, _LP2, n_grid=10).profile(0.0, lam=NAN), pg.InputError, "lam"),
    (
        "dt-nan",
        lambda r: pg.reach_avoid_set(r, _LP2, n_grid=10).time_optimal().trajectory(dt=NAN),
        pg.InputError,
        "dt must be positive and finite",
    ),
    ("slice-nan", lambda r: pg.reach_avoid_set(r, _LP2, n_grid=10).slice(NAN), pg.InputError, "finite"),
    # ------------------------------------------------------------------ Robot construction
    ("example-unknown", lambda: pg.Robot.from_example("no_such_robot"), RobotE, "unknown robot 'no_such_robot'"),
    ("example-none", lambda: pg.Robot.from_example(None), RobotE, "unknown robot"),
    (
        "example-bad-limit-length",
        lambda: pg.Robot.from_example("ur5", torque_limit=[1.0, 2.0]),
        RobotE,
        "torque_limit must have 6 entries",
    ),
    ("urdf-missing", lambda: pg.Robot.from_urdf("/nonexistent/robot.urdf"), RobotE, "URDF file not found"),
    ("urdf-directory", lambda: pg.Robot.from_urdf(FsPath(__file__).parent), RobotE, "URDF file not found"),
    ("urdf-not-xml", lambda: pg.Robot.from_urdf(__file__), RobotE, "cannot read URDF"),
    pytest.param("urdf-none", lambda: pg.Robot.from_urdf(None), RobotE, "urdf must be a file path"),
    ("model-not-pinocchio", lambda: pg.Robot("model"), RobotE, "must be a pinocchio.Model"),
    (
        "torque-wrong-length",
        lambda: _planar().with_limits(torque_limit=[1.0, 2.0, 3.0]),
        RobotE,
        "torque_limit must have 2 entries, got 3",
    ),
    ("torque-empty", lambda: _planar().with_limits(torque_limit=[]), RobotE, "torque_limit must have 2 entries"),
    ("torque-zero", lambda: _planar().with_limits(torque_limit=[0.0, 1.0]), RobotE, "torque_limit must be positive"),
    (
        "torque-negative",
        lambda: _planar().with_limits(torque_limit=[-1.0, 1.0]),
        RobotE,
        "torque_limit must be positive",
    ),
    ("torque-strings", lambda: _planar().with_limits(torque_limit=["a", "b"]), RobotE, "torque_limit must be numeric"),
    (
        "torque-string-scalar",
        lambda: _planar().with_limits(torque_limit="strong"),
        RobotE,
        "torque_limit must be numeric",
    ),
    (
        "torque-dict",
        lambda: _planar().with_limits(torque_limit={"joint1": 1.0}),
        RobotE,
        "torque_limit must be numeric",
    ),
    ("torque-nan", lambda: _planar().with_limits(torque_limit=[NAN, 1.0]), RobotE, "torque_limit must be finite"),
    ("torque-inf", lambda: _planar().with_limits(torque_limit=[1.0, INF]), RobotE, "torque_limit must be finite"),
    (
        "velocity-negative",
        lambda: _planar().with_limits(velocity_limit=[-1.0, 1.0]),
        RobotE,
        "velocity_limit must be positive",
    ),
    (
        "velocity-wrong-length",
        lambda: _panda().with_limits(velocity_limit=[1.0] * 6),
        RobotE,
        "velocity_limit must have 7 entries, got 6",
    ),
    (
        "acceleration-zero",
        lambda: _planar().with_limits(acceleration_limit=[0.0, 1.0]),
        RobotE,
        "acceleration_limit must be positive",
    ),
    (
        "energy-negative",
        lambda: _planar().with_limits(energy_limit=-1.0),
        RobotE,
        "energy_limit must be positive and finite",
    ),
    ("energy-string", lambda: _planar().with_limits(energy_limit="x"), RobotE, "energy_limit must be a number"),
    (
        "ee-speed-zero",
        lambda: _planar().with_limits(ee_speed_limit=0.0),
        RobotE,
        "ee_speed_limit must be positive and finite",
    ),
    ("ee-frame-unknown", lambda: _planar().with_limits(ee_frame="no_frame"), RobotE, "has no frame 'no_frame'"),
    pytest.param("ee-frame-int", lambda: _planar().with_limits(ee_frame=3), RobotE, "frame"),
    (
        "position-limits-crossed",
        lambda: _planar().with_limits(position_lower=[0.0, 0.0], position_upper=[-1.0, -1.0]),
        RobotE,
        "inconsistent position limits",
    ),
    (
        "position-limits-length",
        lambda: _planar().with_limits(position_lower=[0.0], position_upper=[1.0]),
        RobotE,
        "position limits must have 2 entries",
    ),
    pytest.param(
        "position-limits-strings", lambda: _planar().with_limits(position_lower=["a", "b"]), RobotE, "position"
    ),
    # ------------------------------------------------------------------ paths
    ("linear-q0-2d", lambda: pg.LinearPath([[0.0, 0.0]], [[1.0, 1.0]]), PathE, "q0 must have 1 dimension"),
    ("linear-q0-scalar", lambda: pg.LinearPath(0.0, 1.0), PathE, "q0 must have 1 dimension"),
    (
        "linear-dof-mismatch",
        lambda: pg.LinearPath([0.0, 0.0], [1.0, 1.0, 1.0]),
        PathE,
        "q1 must have shape (2,), got (3,)",
    ),
    ("linear-strings", lambda: pg.LinearPath(["a", "b"], [1.0, 1.0]), PathE, "q0 must be numeric"),
    ("linear-ragged", lambda: pg.LinearPath([[0.0, 0.0], [1.0]], [0.0, 0.0]), PathE, "q0 must be numeric"),
    ("spline-one-waypoint", lambda: pg.SplinePath([[0.0, 0.0]]), PathE, "at least 2 waypoints, got 1"),
    ("spline-1d-waypoints", lambda: pg.SplinePath([0.0, 1.0, 2.0]), PathE, "waypoints must have 2 dimension"),
    ("spline-3d-waypoints", lambda: pg.SplinePath(np.zeros((3, 2, 2))), PathE, "waypoints must have 2 dimension"),
    (
        "spline-duplicate-waypoints",
        lambda: pg.SplinePath([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]),
        PathE,
        "consecutive waypoints coincide",
    ),
    ("spline-ragged", lambda: pg.SplinePath([[0.0, 0.0], [1.0, 0.0, 3.0]]), PathE, "waypoints must be numeric"),
    (
        "spline-knots-name",
        lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1]], knots="foo"),
        PathE,
        "knots must be 'chord', 'uniform' or an array",
    ),
    (
        "spline-knots-decreasing",
        lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1]], knots=[0.0, 2.0, 1.0]),
        PathE,
        "knots must be strictly increasing",
    ),
    (
        "spline-knots-length",
        lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1]], knots=[0.0, 1.0]),
        PathE,
        "knots must have shape (3,)",
    ),
    (
        "spline-bc-type",
        lambda: pg.SplinePath([[0, 0], [1, 0], [1, 1], [2, 2]], bc_type="foo"),
        PathE,
        "cannot build spline",
    ),
    pytest.param("spline-zero-dof", lambda: pg.SplinePath(np.zeros((3, 0))), PathE, "waypoints"),
    ("poly-1d", lambda: pg.PolynomialPath([1.0, 2.0, 3.0]), PathE, "coeffs must be a (dof, degree + 1) array"),
    ("poly-no-columns", lambda: pg.PolynomialPath(np.zeros((2, 0))), PathE, "coeffs must be a (dof, degree + 1) array"),
    ("poly-string", lambda: pg.PolynomialPath("abc"), PathE, "coeffs must be numeric"),
    (
        "hermite-dq0-shape",
        lambda: pg.HermitePath([0, 0], [1, 1], [0.0], [0, 0]),
        PathE,
        "dq0 must have shape (2,), got (1,)",
    ),
    (
        "hermite-q1-shape",
        lambda: pg.HermitePath([0, 0], [1, 1, 1], [0, 0], [0, 0]),
        PathE,
        "q1 must have shape (2,), got (3,)",
    ),
    ("eval-order-5", lambda: line2()(0.5, 5), PathE, "order must be 0, 1, 2 or 3, got 5"),
    ("eval-order-negative", lambda: line2()(0.5, -1), PathE, "order must be 0, 1, 2 or 3"),
    ("eval-order-string", lambda: line2()(0.5, "1"), PathE, "order must be 0, 1, 2 or 3"),
    ("eval-s-above-1", lambda: line2()(1.5), PathE, "must lie in [0, 1]"),
    ("eval-s-below-0", lambda: line2()(-0.1), PathE, "must lie in [0, 1]"),
    ("eval-s-array-out", lambda: line2()(np.array([0.2, 1.01])), PathE, "must lie in [0, 1]"),
    ("eval-s-string", lambda: line2()("half"), PathE, "path parameter s must be numeric"),
    ("eval-s-none", lambda: line2()(None), PathE, "path parameter s must be finite"),
    # ------------------------------------------------------------------ reach_avoid_set
    ("ras-path-dof", lambda: ras(robot=_panda()), PathE, "path has 2 joints, the robot has 7"),
    ("ras-not-a-path", lambda: ras(path=3), PathE, "a path must be callable"),
    ("ras-not-a-robot", lambda: ras(robot="panda"), InputE, "robot must be a pathgraph.Robot"),
    ("ras-n-grid-0", lambda: ras(n_grid=0), InputE, "n_grid must be a positive integer, got 0"),
    ("ras-n-grid-negative", lambda: ras(n_grid=-3), InputE, "n_grid must be a positive integer, got -3"),
    ("ras-n-grid-float", lambda: ras(n_grid=2.5), InputE, "n_grid must be a positive integer, got 2.5"),
    ("ras-n-grid-bool", lambda: ras(n_grid=True), InputE, "n_grid must be a positive integer, got True"),
    ("ras-n-grid-string", lambda: ras(n_grid="10"), InputE, "n_grid must be a positive integer"),
    ("ras-constraint-unknown", lambda: ras(constraints=("torque", "jerk")), InputE, "unknown constraint 'jerk'"),
    (
        "ras-constraint-acceleration-missing",
        lambda: ras(constraints=("torque", "acceleration")),
        InputE,
        "constraint 'acceleration' selected but robot 'planar_2link' has no such limit",
    ),
    (
        "ras-constraint-velocity-missing",
        lambda: ras(constraints=("torque", "velocity")),
        InputE,
        "constraint 'velocity' selected",
    ),
    (
        "ras-constraint-energy-missing",
        lambda: ras(constraints=("torque", "energy")),
        InputE,
        "constraint 'energy' selected",
    ),
    (
        "ras-constraint-no-acceleration-bound",
        lambda: ras(robot=_panda(), path=line7(), constraints=("velocity",)),
        InputE,
        "select 'torque' or 'acceleration'",
    ),
    ("ras-constraint-empty", lambda: ras(constraints=()), InputE, "select 'torque' or 'acceleration'"),
    pytest.param("ras-constraint-int", lambda: ras(constraints=3), InputE, "constraint"),
    pytest.param("ras-constraint-unhashable", lambda: ras(constraints=[["torque"]]), InputE, "constraint"),
    ("ras-margin-negative", lambda: ras(margin=-0.1), InputE, "margin must lie in [0, 1), got -0.1"),
    ("ras-margin-one", lambda: ras(margin=1.0), InputE, "margin must lie in [0, 1), got 1.0"),
    ("ras-margin-string", lambda: ras(margin="x"), InputE, "margin must be a number"),
    ("ras-s-target-zero", lambda: ras(s_target=0), InputE, "s_target must lie in (0, 1], got 0.0"),
    ("ras-s-target-above-1", lambda: ras(s_target=1.5), InputE, "s_target must lie in (0, 1], got 1.5"),
    pytest.param("ras-s-target-string", lambda: ras(s_target="end"), InputE, "s_target"),
    pytest.param("ras-s-target-none", lambda: ras(s_target=None), InputE, "s_target"),
    (
        "ras-s-target-off-grid",
        lambda: ras(grid=[0.0, 0.5, 1.0], s_target=0.3),
        InputE,
        "s_target = 0.3 is not a grid point",
    ),
    ("ras-discretization", lambda: ras(discretization="foo"), InputE, "discretization must be one of"),
    ("ras-grid-not-from-0", lambda: ras(grid=[0.1, 0.5, 1.0]), InputE, "grid must increase strictly from 0 to 1"),
    ("ras-grid-not-to-1", lambda: ras(grid=[0.0, 0.5, 0.9]), InputE, "grid must increase strictly from 0 to 1"),
    ("ras-grid-decreasing", lambda: ras(grid=[0.0, 0.6, 0.5, 1.0]), InputE, "grid must increase strictly from 0 to 1"),
    ("ras-grid-repeated", lambda: ras(grid=[0.0, 0.5, 0.5, 1.0]), InputE, "grid must increase strictly"),
    ("ras-grid-2d", lambda: ras(grid=[[0.0, 1.0]]), InputE, "grid must have 1 dimension"),
    ("ras-target-empty", lambda: ras(target=(2.0, 1.0)), InputE, "target is empty: lo = 2.0 > hi = 1.0"),
    ("ras-target-negative", lambda: ras(target=(-1.0, 1.0)), InputE, "target must have lo >= 0"),
    ("ras-target-triple", lambda: ras(target=(0.0, 1.0, 2.0)), InputE, "target must be a pair (lo, hi)"),
    ("ras-target-none", lambda: ras(target=None), InputE, "target must be a pair (lo, hi)"),
    (
        "ras-target-outside",
        lambda: ras(robot=_panda(), path=line7(), target=(1e3, 2e3)),
        InputE,
        "lies outside the admissible speeds",
    ),
    ("ras-batch-no-paths", lambda: pg.reach_avoid_sets(_planar(), [], n_grid=10), InputE, "no paths given"),
    # ------------------------------------------------------------------ sets
    ("slice-above", lambda: ras2().slice(1.5), InputE, "lies outside the set's interval"),
    pytest.param("slice-string", lambda: ras2().slice("end"), InputE, "'end'"),
    pytest.param("contains-string", lambda: ras2().contains(0.5, "fast"), InputE, "'fast'"),
    ("reachable-start-negative", lambda: ras2().reachable(start=(-1.0, 0.0)), InputE, "start must have lo >= 0"),
    ("reachable-start-empty", lambda: ras2().reachable(start=(2.0, 1.0)), InputE, "start is empty"),
    (
        "plane-reachable-backwards",
        lambda: ras2().plane.reachable_set(s_start=0.5, s_end=0.2),
        InputE,
        "s_end = 0.2 must exceed s_start = 0.5",
    ),
    (
        "forward-n-grid-0",
        lambda: pg.forward_reachable_set(_planar(), line2(), n_grid=0),
        InputE,
        "n_grid must be a positive integer",
    ),
    # ------------------------------------------------------------------ profiles
    ("profile-sd-start-negative", lambda: ras2().time_optimal(-1.0), InputE, "sd_start >= 0"),
    ("profile-sd-start-far-above", lambda: ras2().time_optimal(1e3), InfE, "outside the reach-avoid set"),
    ("profile-sd-start-string", lambda: ras2().time_optimal("fast"), InputE, "sd_start and lam must be numbers"),
    ("profile-lam-above-1", lambda: ras2().profile(0.0, lam=1.5), InputE, "lam in [0, 1]"),
    ("profile-lam-negative", lambda: ras2().profile(0.0, lam=-0.1), InputE, "lam in [0, 1]"),
    (
        "profile-s-start-off-grid",
        lambda: ras2().time_optimal(0.0, s_start=0.33),
        InputE,
        "s_start = 0.33 is not a grid point",
    ),
    ("profile-s-start-at-target", lambda: ras2().time_optimal(0.0, s_start=1.0), InputE, "must lie before the target"),
    pytest.param("profile-s-start-string", lambda: ras2().time_optimal(0.0, s_start="begin"), InputE, "s_start"),
    ("trajectory-dt-zero", lambda: prof2().trajectory(dt=0), InputE, "dt must be positive and finite, got 0.0"),
    ("trajectory-dt-negative", lambda: prof2().trajectory(dt=-1), InputE, "dt must be positive and finite, got -1.0"),
    ("trajectory-dt-nan", lambda: prof2().trajectory(dt=NAN), InputE, "dt must be positive and finite, got nan"),
    ("trajectory-dt-inf", lambda: prof2().trajectory(dt=INF), InputE, "dt must be positive and finite"),
    pytest.param("trajectory-dt-string", lambda: prof2().trajectory(dt="fine"), InputE, "dt"),
]


def _case_id(case) -> str:
    return case.values[0] if hasattr(case, "values") else case[0]


def _arguments(call, request) -> list:
    """What the call's parameters name (see the module's docstring)."""
    given = {
        "L": lambda: request.getfixturevalue("lib"),
        "F": lambda: request.getfixturevalue("files"),
        "R": lambda: request.getfixturevalue("panda"),
        "r": _planar,
    }
    return [given[name]() for name in inspect.signature(call).parameters]


@pytest.mark.parametrize("case_id,call,error,fragment", CASES, ids=[_case_id(c) for c in CASES])
def test_python_api_bad_input(case_id, call, error, fragment, request):
    with pytest.raises(PathgraphError) as info:
        call(*_arguments(call, request))
    err, message = info.value, str(info.value)
    assert type(err) is error, f"{case_id}: expected {error.__name__}, got {type(err).__name__}: {err}"
    fragments = (fragment,) if isinstance(fragment, str) else fragment
    assert any(f in message for f in fragments), f"{case_id}: {fragment!r} not in message {message!r}"
    assert "Traceback" not in message and message.count("\n") == 0, f"{case_id}: {message!r}"


def test_table_is_large_and_ids_unique():
    ids = [_case_id(c) for c in CASES]
    assert len(ids) >= 177  # the three tables merged here had 38 + 27 + 112 cases
    assert len(set(ids)) == len(ids)
    cli_ids = [c[0] for c in CLI_CASES]
    assert len(cli_ids) >= 9 and len(set(cli_ids)) == len(cli_ids)


def test_goal_equal_to_start_is_an_empty_plan(lib):
    plan = lib.plan(START, START)
    assert plan.ok and plan.method == "empty" and plan.duration == 0.0
    assert json.loads(json.dumps(plan.to_json()))["points"][0]["positions"] == START


def test_gravity_too_strong_for_the_limits(lib, panda):
    """Limits that cannot hold the arm at the start (or at a new goal): no plan, saying why — an answer,
    never a motion and not an exception."""
    from planners.planner import Planner

    robot = panda.with_limits(torque_limit=0.5)
    g = robot.rnea(np.array(START)[None], np.zeros((1, 7)), np.zeros((1, 7)))[0]
    assert np.any(np.abs(g) > 0.5)  # gravity needs more than 0.5 N·m
    weak = Planner(lib.data, robot)
    plan = weak.plan(START, GOAL)
    assert not plan.ok and "cannot hold the robot against gravity at the start" in plan.reason, plan.reason
    assert plan.pieces == () and "resolve" in plan.timings
    moving = lib.plan(START, GOAL)
    assert moving.ok
    again = weak.retarget(moving, 0.2 * moving.duration, START)
    assert not again.ok and "against gravity at the goal" in again.reason, again.reason


def test_unreachable_pose_is_no_plan(lib):
    """A pose no IK solution reaches: Plan(ok=False) from plan and retarget, with IK's reason (exit 3 on the
    command line, HTTP 409), as a search that finds nothing."""
    far = {"position": [3.0, 0, 0], "quaternion": [0, 0, 0, 1]}
    plan = lib.plan(START, far)
    assert not plan.ok and "unreachable" in plan.reason and "IK" in plan.reason, plan.reason
    moving = lib.plan(START, GOAL)
    again = lib.retarget(moving, 0.3, far)
    assert not again.ok and "unreachable" in again.reason
    with pytest.raises(InfeasibleError):  # IK itself still raises
        from pathgraph.geometry.ik import solve_ik

        solve_ik(lib.robot, far)


def _fmt(q) -> str:
    return ",".join(str(v) for v in q)


CLI_CASES = [
    ("wrong-dimension", ["--start", _fmt(START[:6]), "--goal", _fmt(GOAL)], 2),
    ("words", ["--start", "a,b,c,d,e,f,g", "--goal", _fmt(GOAL)], 2),
    ("nan", ["--start", _fmt([float("nan")] + START[1:]), "--goal", _fmt(GOAL)], 2),
    ("outside-limits", ["--start", _fmt([5.0] + START[1:]), "--goal", _fmt(GOAL)], 2),
    ("missing-scene", ["--start", _fmt(START), "--goal", _fmt(GOAL), "--scene", "/nonexistent.yaml"], 2),
    ("missing-library", ["--library", "/nonexistent.db", "--start", _fmt(START), "--goal", _fmt(GOAL)], 2),
    ("out-in-missing-dir", ["--start", _fmt(START), "--goal", _fmt(GOAL), "--out", "/nonexistent/dir/p.json"], 2),
    ("no-goal", ["--start", _fmt(START)], 2),
    ("unknown-profile", ["--start", _fmt(START), "--goal", _fmt(GOAL), "--profile", "fastest"], 2),
]


@pytest.mark.slow
@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
@pytest.mark.subprocess
def test_cli_bad_input(case, lib, tmp_path):
    _, extra, code = case
    args = [sys.executable, "-m", "pathgraph", "plan"]
    if "--library" not in extra:
        args += ["--library", lib.path]
    if "--out" not in extra:
        args += ["--out", str(tmp_path / "plan.json")]
    r = subprocess.run(args + extra, capture_output=True, text=True, timeout=120)
    assert r.returncode == code, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("pathgraph: ") and "Traceback" not in r.stderr
    assert not (tmp_path / "plan.json").exists()
