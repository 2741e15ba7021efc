"""The error hierarchy and the public names (the bad-input cases that were here are in the one bad-input
table, tests/test_bad_input.py)."""

from __future__ import annotations

import pathgraph as pg


def test_error_hierarchy():
    """Callers can catch every pathgraph error, and the input errors as ValueError."""
    assert issubclass(pg.RobotError, pg.InputError) and issubclass(pg.PathError, pg.InputError)
    assert issubclass(pg.InputError, ValueError) and issubclass(pg.InputError, pg.PathgraphError)
    assert issubclass(pg.InfeasibleError, pg.PathgraphError) and not issubclass(pg.InfeasibleError, ValueError)


def test_public_names_of_the_issues_are_importable():
    """The names the issues spell out are the public contract."""
    for name in (
        "Robot",
        "LinearPath",
        "PolynomialPath",
        "SplinePath",
        "HermitePath",
        "reach_avoid_set",
        "ReachAvoidSet",
        "find_switches",
        "Switch",
        "switching_interval",
        "Scene",
        "Library",
    ):
        assert hasattr(pg, name), name
    for attr in ("model", "dof", "torque_limit", "velocity_limit", "acceleration_limit"):
        assert hasattr(pg.Robot.planar_2link(), attr)
