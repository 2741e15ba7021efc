"""Projected dynamics M(s) s̈ + C(s) ṡ² + g(s) = τ along a path (eq. 2): a fused compiled pass
(pathgraph.phase.coefficients), or batched pinocchio rnea sweeps for models it does not handle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathgraph.phase import coefficients
from pathgraph._threads import threads
from pathgraph.geometry.path import HermitePath, PolynomialPath, SplinePath, path_jet
from pathgraph.geometry.robot import Robot


@dataclass(frozen=True, eq=False)
class PathDynamics:
    """Coefficients of eq. 2 at the grid points ``s`` (each array (N+1, dof), or (B, N+1, dof) stacked).

    ``M = M_L(q) q'``, ``C = M_L(q) q'' + C_L(q, q') q'``, ``g = g_L(q)``; ``q, dq, ddq`` are the path and its
    first two s-derivatives at the grid.
    """

    s: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    M: np.ndarray
    C: np.ndarray
    g: np.ndarray

    def path(self, k: int) -> "PathDynamics":
        """Path ``k`` of stacked (B, N+1, dof) coefficients, as views."""
        return PathDynamics(self.s, self.q[k], self.dq[k], self.ddq[k], self.M[k], self.C[k], self.g[k])

    def torque(self, sdd: np.ndarray, sd: np.ndarray) -> np.ndarray:
        """τ = M s̈ + C ṡ² + g at the grid points (eq. 2)."""
        return self.M * sdd[:, None] + self.C * (sd**2)[:, None] + self.g


#: Methods of ``projected_coefficients``: "auto" (the fused pass where the model allows, else rnea),
#: "fused" (the fused pass; a ValueError where the model has a joint it does not handle) and "rnea"
#: (three pinocchio rnea sweeps). ``METHOD`` is the default, for tests and comparisons.
METHODS = ("auto", "fused", "rnea")
METHOD = "auto"


def projected_coefficients(robot: Robot, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, method: str | None = None):
    """(M, C, g) of eq. 2 for rows of (n, dof) arrays.

    g = rnea(q, 0, 0); M = rnea₀(q, 0, q'); C = rnea₀(q, q', q''), where rnea₀ runs on the model without
    gravity, so M and C keep full precision where |M_L q'| << |g| (short paths, q' -> 0). ``method``
    (default ``METHOD``): "fused" computes the three in one compiled pass sharing the joint transforms
    (pathgraph.phase.coefficients), "rnea" as three batched pinocchio sweeps, "auto" fused where supported.
    """
    method = METHOD if method is None else method
    if method != "rnea":
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        km = coefficients.kernel_model(robot)
        if km is not None:
            return coefficients.fused_coefficients(km, q, dq, ddq, threads=threads())
        if method == "fused":
            raise ValueError(f"robot {robot.name!r} has joints the fused pass does not handle; use 'rnea'")
    zero = np.zeros_like(q)
    g = robot.rnea(q, zero, zero)
    M = robot.rnea(q, zero, dq, gravity=False)
    C = robot.rnea(q, dq, ddq, gravity=False)
    return M, C, g


def path_dynamics(robot: Robot, path, s: np.ndarray) -> PathDynamics:
    """Eq. 2 coefficients of ``path`` on the grid ``s``."""
    d = stacked_dynamics(robot, [path], s)
    return PathDynamics(d.s, d.q[0], d.dq[0], d.ddq[0], d.M[0], d.C[0], d.g[0])


def stacked_dynamics(robot: Robot, paths, s: np.ndarray) -> PathDynamics:
    """Eq. 2 coefficients of many paths on one grid, arrays (B, N+1, dof); one batched rnea per sweep."""
    s = np.asarray(s, dtype=float)
    B, n, dof = len(paths), s.size, robot.dof
    q = np.empty((B, n, dof))
    dq = np.empty((B, n, dof))
    ddq = np.empty((B, n, dof))
    checked = None
    cubic = []  # Hermite segments (attachment candidates: dozens a query), evaluated together
    for k, p in enumerate(paths):
        if type(p) is HermitePath:
            cubic.append(k)
        elif isinstance(p, SplinePath) and type(p).jet is SplinePath.jet:  # compiled, straight into place
            if checked is None:
                checked = p._check_s(s)
            p._jet_into(checked, q[k], dq[k], ddq[k])
        else:
            q[k], dq[k], ddq[k] = path_jet(p, s)
    if cubic:
        polys = [paths[k]._poly for k in cubic]
        Qc, dQc, ddQc = (np.empty((len(cubic), n, dof)) for _ in range(3))
        PolynomialPath.jets_into(polys, polys[0]._check_s(s), Qc, dQc, ddQc)
        q[cubic], dq[cubic], ddq[cubic] = Qc, dQc, ddQc
    M, C, g = projected_coefficients(robot, q.reshape(-1, dof), dq.reshape(-1, dof), ddq.reshape(-1, dof))
    return PathDynamics(s, q, dq, ddq, M.reshape(B, n, dof), C.reshape(B, n, dof), g.reshape(B, n, dof))


_WARM = False  # the compiled coefficient kernels ran in this process


def warm(robot: Robot) -> None:
    """Run the compiled coefficient kernels once (serial, and parallel on a batch large enough for it),
    so that their compilation or cache load happens here, not inside a query's budget."""
    global _WARM
    from pathgraph.phase.coefficients import PARALLEL_MIN_ROWS, kernel_model

    if _WARM or kernel_model(robot) is None:
        return
    q = np.tile(0.5 * (robot.position_lower + robot.position_upper), (PARALLEL_MIN_ROWS, 1))
    q = np.where(np.isfinite(q), q, 0.0)
    one = np.full_like(q, 0.1)
    projected_coefficients(robot, q[:1], one[:1], one[:1])
    projected_coefficients(robot, q, one, one)
    _WARM = True
