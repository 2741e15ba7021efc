"""Projected dynamics M(s) s̈ + C(s) ṡ² + g(s) = τ along a path (eq. 2), from batched rnea sweeps."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import Robot


@dataclass(frozen=True, eq=False)
class PathDynamics:
    """Coefficients of eq. 2 at the grid points ``s`` (each array (N+1, dof)).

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

    def torque(self, sdd: np.ndarray, sd: np.ndarray) -> np.ndarray:
        """τ = M s̈ + C ṡ² + g at the grid points (eq. 2)."""
        return self.M * sdd[:, None] + self.C * (sd ** 2)[:, None] + self.g


def projected_coefficients(robot: Robot, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray):
    """(M, C, g) of eq. 2 for rows of (n, dof) arrays: three batched rnea sweeps.

    g = rnea(q, 0, 0); M = rnea₀(q, 0, q'); C = rnea₀(q, q', q''), where rnea₀ runs on the model without
    gravity, so M and C keep full precision where |M_L q'| << |g| (short paths, q' -> 0).
    """
    zero = np.zeros_like(q)
    g = robot.rnea(q, zero, zero)
    M = robot.rnea(q, zero, dq, gravity=False)
    C = robot.rnea(q, dq, ddq, gravity=False)
    return M, C, g


def path_dynamics(robot: Robot, path, s: np.ndarray) -> PathDynamics:
    """Eq. 2 coefficients of ``path`` on the grid ``s``."""
    return path_dynamics_batch(robot, [path], s)[0]


def path_dynamics_batch(robot: Robot, paths, s: np.ndarray) -> list[PathDynamics]:
    """Eq. 2 coefficients of many paths on one grid, with one batched rnea call per sweep."""
    s = np.asarray(s, dtype=float)
    n = s.size
    q = np.concatenate([p(s, 0) for p in paths])
    dq = np.concatenate([p(s, 1) for p in paths])
    ddq = np.concatenate([p(s, 2) for p in paths])
    M, C, g = projected_coefficients(robot, q, dq, ddq)
    out = []
    for k in range(len(paths)):
        sl = slice(k * n, (k + 1) * n)
        out.append(PathDynamics(s, q[sl], dq[sl], ddq[sl], M[sl], C[sl], g[sl]))
    return out
