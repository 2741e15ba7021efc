"""Shared robots, random paths and the toppra reference."""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

import pathgraph as pg  # first: it sets OMP_WAIT_POLICY=passive, which libgomp reads when pinocchio loads it
import pinocchio as pin  # noqa: E402  (after pathgraph; with libgomp's spinning waits builds run 2-3x slower)

logging.getLogger("toppra").setLevel(logging.ERROR)

_ROOT = Path(__file__).resolve().parent.parent


def shared_path(*parts: str) -> Path:
    """A file of the project's shared/ folder, which lies beside the checkout (../shared)."""
    for base in (_ROOT.parent / "shared", Path("/work/shared")):
        if base.is_dir():
            return base.joinpath(*parts)
    raise FileNotFoundError("shared/ not found beside the checkout")


MBM = shared_path("data", "motionbenchmaker", "panda")


@pytest.fixture(scope="session")
def panda() -> pg.Robot:
    return pg.Robot.from_example("panda")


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


def toppra_instance(robot: pg.Robot, path, grid: np.ndarray, constraints=("torque", "velocity"),
                    discretization: str = "collocation"):
    """toppra's TOPPRA with the same torque bounds (lower, upper) and velocity limits, rnea as inverse dynamics, seidel solver."""
    import toppra as ta
    import toppra.constraint as tc
    data = robot.model.createData()

    def inv_dyn(q, v, a):
        return pin.rnea(robot.model, data, q, v, a)

    kind = (tc.DiscretizationType.Collocation if discretization == "collocation"
            else tc.DiscretizationType.Interpolation)
    cons = []
    if "velocity" in constraints:
        cons.append(tc.JointVelocityConstraint(np.stack([-robot.velocity_limit, robot.velocity_limit], 1)))
    if "torque" in constraints:
        tq = tc.JointTorqueConstraint(inv_dyn, np.stack(robot.torque_bounds, 1),
                                      np.zeros(robot.dof), discretization_scheme=kind)
        cons.append(tq)
    return ta.algorithm.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel",
                               parametrizer="ParametrizeConstAccel")
