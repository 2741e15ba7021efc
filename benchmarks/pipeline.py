"""The standard peer pipeline, for benchmark scripts: RRTConnect, OMPL's simplifier, toppra.

:func:`pipeline_plan` is what a user without pathgraph would run to move a robot from ``start`` to
``goal`` among obstacles, time-optimally under the same torque and velocity limits:

1. OMPL RRTConnect on the collision checker (``planners.rrt.plan_rrt_connect``: motions checked every
   ``resolution`` rad, every segment of the result verified with ``checker.path_valid``);
2. OMPL's path simplifier (shortcuts, vertex reduction, B-spline smoothing of the polyline);
3. toppra 0.6 (``solver_wrapper="seidel"``, ``ParametrizeConstAccel``): a cubic spline through the
   simplified waypoints (``ta.SplineInterpolator``, knots at the cumulative joint-space chord length,
   not-a-knot ends), ``n_grid + 1`` equally spaced gridpoints, ``JointVelocityConstraint`` and
   ``JointTorqueConstraint`` (toppra's default collocation, inverse dynamics ``robot.rnea``, no friction;
   the robot's lower/upper torque bounds), and ``JointAccelerationConstraint`` where the robot has an
   acceleration limit, with the robot's limits; the trajectory starts and ends at rest.

toppra's spline between the waypoints is not collision-checked by anyone in this pipeline: the waypoints'
polyline is collision-free, the curve through them may cut corners. So the result also reports
``collision_free``, measured after the fact (not timed in ``total``): the spline is sampled at the
parameters ``checker.path_samples`` picks (at most ``resolution`` rad apart in every joint) and every
sample goes through ``checker.valid_many`` (joint limits and collisions).

Usage (from a script in benchmarks/)::

    from pipeline import pipeline_plan
    out = pipeline_plan(robot, checker, problem.start, problem.goal, time_limit=1.0, seed=1)
    if out["ok"]:
        q, qd, qdd = out["sample"](np.linspace(0, out["duration"], 200))
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import toppra as ta
import toppra.constraint as tc

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pathgraph.errors import InfeasibleError, InputError  # noqa: E402
from pathgraph.geometry.path import Path  # noqa: E402
from pathgraph.plans.verify import verify  # noqa: E402
from planners.rrt import plan_rrt_connect  # noqa: E402

__all__ = ["pipeline_plan", "toppra_parameterize"]


class _UnitPath(Path):
    """A toppra path on [0, L] seen as a pathgraph path on [0, 1] (for the checker's path sampling)."""

    def __init__(self, path, length: float):
        self._path = path
        self._length = float(length)
        self.dof = int(path.dof)

    def _eval(self, s, order):
        return np.atleast_2d(self._path(s * self._length, order)) * self._length**order


def _grid_times(gridpoints: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """Times at the gridpoints of a constant-acceleration parameterisation (toppra's own formula)."""
    dt = 2.0 * np.diff(gridpoints) / (sd[:-1] + sd[1:])
    return np.concatenate([[0.0], np.cumsum(dt)])


def toppra_parameterize(robot, waypoints: np.ndarray, n_grid: int = 100) -> dict:
    """toppra's time-optimal trajectory along the spline through ``waypoints`` (see the module doc).

    Returns ``ok``, ``reason``, ``path`` (the ``ta.SplineInterpolator``), ``trajectory`` (toppra's
    ``ParametrizeConstAccel``, or None), ``gridpoints`` (s), ``grid_times`` (t at each gridpoint),
    ``duration``.
    """
    w = np.asarray(waypoints, dtype=float)
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
    out = {
        "ok": False,
        "reason": "",
        "path": None,
        "trajectory": None,
        "gridpoints": None,
        "grid_times": None,
        "duration": float("nan"),
    }
    if ss[-1] <= 0.0:
        out["reason"] = "start and goal coincide: nothing to parameterise"
        return out
    path = ta.SplineInterpolator(ss, w)
    grid = np.linspace(0.0, ss[-1], int(n_grid) + 1)

    def inv_dyn(q, v, a):
        return robot.rnea(q, v, a)[0]

    vlim = np.stack([-robot.velocity_limit, robot.velocity_limit], axis=1)
    tlim = np.stack(robot.torque_bounds, axis=1)  # (dof, 2): lower, upper (asymmetric bounds too)
    constraints = [tc.JointVelocityConstraint(vlim), tc.JointTorqueConstraint(inv_dyn, tlim, np.zeros(robot.dof))]
    if robot.acceleration_limit is not None:  # the same limits as pathgraph's default sets
        alim = np.stack([-robot.acceleration_limit, robot.acceleration_limit], axis=1)
        constraints.append(tc.JointAccelerationConstraint(alim))
    out["path"], out["gridpoints"] = path, grid
    try:
        instance = ta.algorithm.TOPPRA(
            constraints, path, gridpoints=grid, solver_wrapper="seidel", parametrizer="ParametrizeConstAccel"
        )
        traj = instance.compute_trajectory(0.0, 0.0)
    except Exception as exc:  # toppra raises assorted errors on degenerate input
        out["reason"] = f"toppra failed: {type(exc).__name__}: {exc}"
        return out
    if traj is None:
        out["reason"] = f"toppra found no parameterisation (return code {instance.problem_data.return_code})"
        return out
    sd = np.asarray(instance.problem_data.sd_vec, dtype=float)
    out.update(ok=True, trajectory=traj, grid_times=_grid_times(grid, sd), duration=float(traj.duration))
    return out


def pipeline_plan(
    robot,
    checker,
    start,
    goal,
    time_limit: float = 1.0,
    n_grid: int = 100,
    seed: int | None = None,
    resolution: float = 0.01,
    simplify_time: float = 1.0,
) -> dict:
    """Plan with RRTConnect + OMPL simplification + toppra and measure the result.

    Returns a dict:

    ``ok`` (bool), ``reason`` (why not, else ""), ``duration`` (s of trajectory), ``timings`` (s):
    ``rrt`` (RRTConnect solve), ``simplify`` (OMPL's simplifier), ``verify`` (segment re-check and any
    repair), ``toppra`` (constraints, controllable sets, parameterisation), ``total`` (their sum, the
    pipeline's cost) and ``collision_check`` (the after-the-fact measurement, not in ``total``);
    ``waypoints`` (simplified, (n, dof)), ``raw_waypoints`` (RRTConnect's), ``sample(t) -> (q, qd, qdd)``
    for an array of times (clipped to [0, duration]), ``gridpoints`` and ``grid_times`` (toppra's grid in
    s and t), ``trajectory`` (toppra's object), ``collision_free`` (the spline valid at every sample),
    ``invalid_fraction`` and ``first_invalid_s`` (s in [0, 1] of the spline, or None).

    Invalid ``start`` / ``goal`` raise InputError; no RRTConnect path in ``time_limit`` gives ``ok=False``.
    """
    if isinstance(n_grid, bool) or not isinstance(n_grid, (int, np.integer)) or n_grid < 2:
        raise InputError(f"n_grid must be an integer >= 2, got {n_grid!r}")
    timings = {"rrt": 0.0, "simplify": 0.0, "verify": 0.0, "toppra": 0.0, "total": 0.0, "collision_check": 0.0}
    out = {
        "ok": False,
        "reason": "",
        "duration": float("nan"),
        "timings": timings,
        "waypoints": None,
        "raw_waypoints": None,
        "sample": None,
        "gridpoints": None,
        "grid_times": None,
        "trajectory": None,
        "collision_free": None,
        "invalid_fraction": None,
        "first_invalid_s": None,
    }
    t0 = time.perf_counter()
    try:
        res = plan_rrt_connect(
            robot,
            checker,
            start,
            goal,
            time_limit=time_limit,
            resolution=resolution,
            simplify=True,
            simplify_time=simplify_time,
            seed=seed,
        )
    except InfeasibleError as exc:
        timings["rrt"] = timings["total"] = time.perf_counter() - t0
        out["reason"] = str(exc)
        return out
    timings.update(rrt=res.solve_time, simplify=res.simplify_time, verify=res.check_time)
    out.update(waypoints=res.waypoints, raw_waypoints=res.raw)

    t1 = time.perf_counter()
    top = toppra_parameterize(robot, res.waypoints, n_grid)
    timings["toppra"] = time.perf_counter() - t1
    timings["total"] = res.solve_time + res.simplify_time + res.check_time + timings["toppra"]
    out.update(gridpoints=top["gridpoints"], grid_times=top["grid_times"], trajectory=top["trajectory"])
    if not top["ok"]:
        out["reason"] = top["reason"]
        return out
    traj, duration = top["trajectory"], top["duration"]

    def sample(t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd), each (len(t), dof), of the toppra trajectory at times t (clipped to [0, duration])."""
        ts = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, duration)
        return (np.atleast_2d(traj(ts)), np.atleast_2d(traj(ts, 1)), np.atleast_2d(traj(ts, 2)))

    t2 = time.perf_counter()
    unit = _UnitPath(top["path"], top["gridpoints"][-1])
    s = checker.path_samples(unit, resolution)
    valid = checker.valid_many(unit(s))
    timings["collision_check"] = time.perf_counter() - t2
    out.update(
        ok=True,
        duration=duration,
        sample=sample,
        collision_free=bool(valid.all()),
        invalid_fraction=float(1.0 - valid.mean()),
        first_invalid_s=None if valid.all() else float(s[int(np.argmin(valid))]),
    )
    return out


def shared(*parts: str) -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    for root in (os.path.join(os.path.dirname(here), "..", "shared"), "/work/shared"):
        p = os.path.join(root, *parts)
        if os.path.exists(p):
            return os.path.abspath(p)
    raise SystemExit(f"shared data not found: {os.path.join(*parts)}")


class PipelineMotion:
    """The pipeline's toppra trajectory as the verifier sees a motion."""

    def __init__(self, out):
        self.duration = out["duration"]
        self._sample = out["sample"]

    def state(self, t):
        q, qd, qdd = self._sample(np.clip(np.atleast_1d(t), 0.0, self.duration))
        return np.atleast_2d(q), np.atleast_2d(qd), np.atleast_2d(qdd)

    def joins(self):
        return []


def verify_pipeline(robot, out: dict, problem, resolution: float):
    """pathgraph's independent verifier on the pipeline's trajectory ``out`` for ``problem`` (at rest at both
    ends, in its scene): the same check pathgraph's own plans get."""
    return verify(
        robot,
        PipelineMotion(out),
        scene=problem.scene,
        start=problem.start,
        goal=problem.goal,
        start_velocity=np.zeros(robot.dof),
        goal_velocity=np.zeros(robot.dof),
        resolution=resolution,
    )
