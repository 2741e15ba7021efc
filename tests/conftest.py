"""Shared robots, random paths, the toppra reference and the MotionBenchMaker data (the `mbm` fixture)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pytest

import pathgraph as pg  # first: it sets OMP_WAIT_POLICY=passive, which libgomp reads when pinocchio loads it
import pinocchio as pin  # noqa: E402  (after pathgraph; with libgomp's spinning waits builds run 2-3x slower)

logging.getLogger("toppra").setLevel(logging.ERROR)

_ROOT = Path(__file__).resolve().parent.parent


def _shared_base() -> Path:
    """The project's shared/ folder: $PATHGRAPH_SHARED if set, else ../shared beside the checkout, else
    /work/shared. Never raises: when none exists the first candidate is returned, so every path under it
    simply does not exist and the MotionBenchMaker tests skip (the ``mbm`` fixture, ``needs_mbm``)."""
    override = os.environ.get("PATHGRAPH_SHARED")
    if override:
        return Path(override)
    candidates = (_ROOT.parent / "shared", Path("/work/shared"))
    return next((base for base in candidates if base.is_dir()), candidates[0])


def shared_path(*parts: str) -> Path:
    """A file of the project's shared/ folder (it may not exist: check, or use the ``mbm`` fixture)."""
    return _shared_base().joinpath(*parts)


MBM = shared_path("data", "motionbenchmaker", "panda")
MBM_MISSING = f"MotionBenchMaker data not present ({MBM}; set PATHGRAPH_SHARED to the shared/ folder)"
needs_mbm = pytest.mark.skipif(not MBM.is_dir(), reason=MBM_MISSING)


def require_mbm() -> Path:
    """The MotionBenchMaker Panda folder (shared/data/motionbenchmaker/panda), or skip the calling test."""
    if not MBM.is_dir():
        pytest.skip(MBM_MISSING)
    return MBM


@pytest.fixture(scope="session")
def mbm() -> Path:
    """The MotionBenchMaker Panda folder (its families box_panda, ...; ``mbm.parent`` holds robots/); the
    test skips when the shared data is absent."""
    return require_mbm()


@pytest.fixture(scope="session")
def panda() -> pg.Robot:
    return pg.Robot.from_example("panda")


@pytest.fixture(scope="module")
def small_library(panda, tmp_path_factory) -> str:
    """A library file of 40 example-Panda primitives (a few seconds to build): what a test of a face plans on."""
    from library_builders.build import BuildOptions, build_library

    out = str(tmp_path_factory.mktemp("library") / "lib.db")
    build_library(panda, out, BuildOptions(primitives=40, seed=3, n_grid=20), robot_name="panda")
    return out


@pytest.fixture(scope="session")
def ur5() -> pg.Robot:
    return pg.Robot.from_example("ur5")


@pytest.fixture(scope="session")
def arm2() -> pg.Robot:
    """The paper's planar arm with a joint speed limit, so velocity constraints are exercised too."""
    return pg.Robot.planar_2link(velocity_limit=[3.0, 3.0])


@pytest.fixture(scope="session")
def robots(panda, ur5, arm2) -> dict[str, pg.Robot]:
    return {"panda": panda, "ur5": ur5, "planar_2link": arm2}


def random_spline(robot: pg.Robot, seed: int, n_waypoints: int = 5, spread: float = 0.6) -> pg.SplinePath:
    """A spline through random waypoints in the middle ``spread`` of each joint's range (capped at ±3 rad)."""
    rng = np.random.default_rng(seed)
    lo = np.maximum(robot.position_lower, -3.0)
    hi = np.minimum(robot.position_upper, 3.0)
    mid, half = 0.5 * (lo + hi), 0.5 * spread * (hi - lo)
    return pg.SplinePath(mid + half * rng.uniform(-1, 1, size=(n_waypoints, robot.dof)))


def toppra_instance(
    robot: pg.Robot, path, grid: np.ndarray, constraints=("torque", "velocity"), discretization: str = "collocation"
):
    """toppra's TOPPRA with the same torque bounds (lower, upper) and velocity limits, rnea as inverse
    dynamics, seidel solver."""
    import toppra as ta
    import toppra.constraint as tc

    data = robot.model.createData()

    def inv_dyn(q, v, a):
        return pin.rnea(robot.model, data, q, v, a)

    kind = tc.DiscretizationType.Collocation if discretization == "collocation" else tc.DiscretizationType.Interpolation
    cons = []
    if "velocity" in constraints:
        cons.append(tc.JointVelocityConstraint(np.stack([-robot.velocity_limit, robot.velocity_limit], 1)))
    if "torque" in constraints:
        tq = tc.JointTorqueConstraint(
            inv_dyn, np.stack(robot.torque_bounds, 1), np.zeros(robot.dof), discretization_scheme=kind
        )
        cons.append(tq)
    return ta.algorithm.TOPPRA(
        cons, path, gridpoints=grid, solver_wrapper="seidel", parametrizer="ParametrizeConstAccel"
    )
