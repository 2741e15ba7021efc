"""A planned motion: the route, its time-parameterised trajectory, the feedback law and the certificate.

A plan is a sequence of pieces; piece k follows its primitive's path from s0 to s1 with a velocity
profile (s, ṡ, s̈ on the piece's grid) starting at time ``t0``. The motion as a function of time is exact
(q(t) = path(s(t)), q̇ = q' ṡ, q̈ = q' s̈ + q'' ṡ²); ``trajectory`` samples it every ``dt`` seconds and ends
exactly at the goal. ``to_json`` gives the ROS ``JointTrajectory`` field names.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass, field

import numpy as np

from pathgraph._files import atomic_write
from pathgraph._text import plural
from pathgraph.bounds import check_samples
from pathgraph.errors import InputError
from pathgraph.geometry.path import path_jet
from pathgraph.geometry.scene import read_text_file
from pathgraph.library.graph import PrimitiveId, QueryPrimitive, primitive_name
from pathgraph.phase.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class Piece:
    """One step of a route, timed: ``path`` (the primitive) from ``s0`` to ``s1`` along ``profile``."""

    primitive: PrimitiveId
    path: object
    profile: object  # pathgraph.Profile on the piece's grid (s from s0 to s1)
    t0: float
    entry: str  # "start", "continue", "at-speed" or "stop"
    ratio: float | None  # ṡ after / ṡ before at an at-speed switch

    @property
    def s0(self) -> float:
        return float(self.profile.s[0])

    @property
    def s1(self) -> float:
        return float(self.profile.s[-1])

    @property
    def duration(self) -> float:
        return self.profile.duration

    def state(self, t: np.ndarray):
        """(q, q̇, q̈, s, ṡ) at times ``t`` relative to the plan's start (clipped to the piece)."""
        s, sd, sdd = self.profile.sample(np.asarray(t, float) - self.t0)
        q, d1, d2 = path_jet(self.path, s)
        return q, d1 * sd[:, None], d1 * sdd[:, None] + d2 * (sd**2)[:, None], s, sd

    def describe(self) -> dict:
        q_in = self.path(self.s0)
        return {
            "primitive": primitive_name(self.primitive),
            "s0": self.s0,
            "s1": self.s1,
            "t_start": self.t0,
            "t_end": self.t0 + self.duration,
            "entry": self.entry,
            "ratio": self.ratio,
            "sd_start": float(self.profile.sd[0]),
            "sd_end": float(self.profile.sd[-1]),
            "q_start": q_in.tolist(),
        }


@dataclass(frozen=True, eq=False)
class Motion:
    """The exact motion of a sequence of pieces, as the verifier sees it (a function of time)."""

    pieces: tuple[Piece, ...]

    @property
    def duration(self) -> float:
        return self.pieces[-1].t0 + self.pieces[-1].duration if self.pieces else 0.0

    def piece_index(self, t: np.ndarray) -> np.ndarray:
        starts = np.array([p.t0 for p in self.pieces])
        return np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.pieces) - 1)

    def state(self, t):
        """(q, q̇, q̈) at times ``t`` (at a join: the later piece)."""
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        k = self.piece_index(t)
        dof = self.pieces[0].path.dof
        q, dq, ddq = (np.empty((t.size, dof)) for _ in range(3))
        for i in np.unique(k):
            m = k == i
            q[m], dq[m], ddq[m], _, _ = self.pieces[i].state(t[m])
        return q, dq, ddq

    def joins(self) -> list:
        """[(t, q⁻, q̇⁻, q⁺, q̇⁺)] where one piece hands over to the next."""
        out = []
        for a, b in zip(self.pieces[:-1], self.pieces[1:]):
            tj = b.t0
            qa, va, *_ = a.state(np.array([tj]))
            qb, vb, *_ = b.state(np.array([tj]))
            out.append((tj, qa[0], va[0], qb[0], vb[0]))
        return out


@dataclass(frozen=True, eq=False)
class Plan:
    """The answer to a query. ``ok`` only if a route was found and the independent verifier passed it."""

    ok: bool
    reason: str | None
    joint_names: tuple[str, ...]
    start: np.ndarray
    goal: np.ndarray
    pieces: tuple[Piece, ...] = ()
    trajectory: Trajectory | None = None
    feedback: tuple = ()  # pathgraph.phase.control.ActuationLaw per piece
    certificate: object = None  # pathgraph.plans.verify.Certificate
    method: str = "library"  # "library", "direct", "fallback (RRTConnect)", "empty"
    dt: float = 0.01
    timings: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)  # margin, route optimum, expansions, ...

    @property
    def duration(self) -> float:
        return self.motion.duration if self.pieces else 0.0

    @property
    def motion(self) -> Motion:
        return Motion(self.pieces)

    @property
    def route(self) -> list[dict]:
        return [p.describe() for p in self.pieces]

    def state(self, t: float):
        """(q, q̇, q̈, piece index, s, ṡ) at time ``t`` into the plan."""
        if not self.pieces:
            z = np.zeros_like(self.goal)
            return self.goal.copy(), z, z, -1, 0.0, 0.0
        t = float(np.clip(t, 0.0, self.duration))
        k = int(self.motion.piece_index(np.array([t]))[0])
        q, dq, ddq, s, sd = self.pieces[k].state(np.array([t]))
        return q[0], dq[0], ddq[0], k, float(s[0]), float(sd[0])

    def __repr__(self) -> str:
        if not self.ok:
            return f"Plan(ok=False, reason={self.reason!r})"
        points = len(self.trajectory.t) if self.trajectory is not None else 0
        return (
            f"Plan(ok=True, {self.method}, duration={self.duration:.4f} s, "
            f"{plural(len(self.pieces), 'piece')}, {plural(points, 'point')})"
        )

    # ----------------------------------------------------------------- export
    def to_json(self) -> dict:
        """``{"joint_names", "points": [{"time_from_start", "positions", "velocities", "accelerations",
        "effort"}], "route", "certificate", ...}`` (ROS JointTrajectory field names)."""
        points = []
        tr = self.trajectory
        if tr is not None:
            for k in range(len(tr.t)):
                points.append(
                    {
                        "time_from_start": float(tr.t[k]),
                        "positions": tr.q[k].tolist(),
                        "velocities": tr.dq[k].tolist(),
                        "accelerations": tr.ddq[k].tolist(),
                        "effort": tr.tau[k].tolist(),
                    }
                )
        feedback = []
        for p, law in zip(self.pieces, self.feedback):
            ras = law.ras
            feedback.append(
                {
                    "primitive": primitive_name(p.primitive),
                    "law": "actuation level λ(s, ṡ) (eq. 6)",
                    "band": law.band,
                    "s": ras.s.tolist(),
                    "sd_lower": ras.lower.tolist(),
                    "sd_upper": ras.upper.tolist(),
                }
            )
        return {
            "ok": self.ok,
            "reason": self.reason,
            "method": self.method,
            "duration": self.duration,
            "dt": self.dt,
            "joint_names": list(self.joint_names),
            "points": points,
            "route": self.route,
            "feedback": feedback,
            "certificate": None if self.certificate is None else self.certificate.to_dict(),
            "timings": {k: float(v) for k, v in self.timings.items()},
            "info": _plain(self.info),
        }

    def write_json(self, path: str | os.PathLike) -> None:
        """Write ``to_json()`` atomically (a temporary file renamed into place)."""
        atomic_write(path, json.dumps(self.to_json(), indent=1))

    def to_csv(self, path: str | os.PathLike | None = None) -> str:
        """time, positions, velocities, accelerations and efforts per sample (one row each); written
        atomically to ``path`` if given; the CSV text is returned."""
        if self.trajectory is None:
            raise InputError(f"the plan has no trajectory: {self.reason}")
        buf = io.StringIO()
        w = csv.writer(buf)
        names = list(self.joint_names)
        w.writerow(
            ["time_from_start"]
            + [f"{k}_{n}" for k in ("position", "velocity", "acceleration", "effort") for n in names]
        )
        tr = self.trajectory
        for k in range(len(tr.t)):
            w.writerow(
                [repr(float(tr.t[k]))]
                + [repr(float(v)) for v in np.concatenate([tr.q[k], tr.dq[k], tr.ddq[k], tr.tau[k]])]
            )
        text = buf.getvalue()
        if path is not None:
            atomic_write(path, text)
        return text


def sample_pieces(robot, pieces, dt: float) -> Trajectory:
    """The motion of ``pieces`` every ``dt`` seconds, ending exactly at its end (τ by rnea)."""
    motion = Motion(tuple(pieces))
    T = motion.duration
    check_samples(T, dt)
    t = np.arange(0.0, T, dt)
    if t.size and T - t[-1] < 1e-9:
        t = t[:-1]
    t = np.append(t, T)
    k = motion.piece_index(t)
    dof = robot.dof
    q, dq, ddq = (np.empty((t.size, dof)) for _ in range(3))
    s, sd, sdd = np.empty(t.size), np.empty(t.size), np.empty(t.size)
    for i in np.unique(k):
        m = k == i
        q[m], dq[m], ddq[m], s[m], sd[m] = pieces[i].state(t[m])
        sdd[m] = pieces[i].profile.sample(t[m] - pieces[i].t0)[2]
    last = pieces[-1]
    q[-1], dq[-1] = last.path(last.s1), last.path(last.s1, 1) * last.profile.sd[-1]
    return Trajectory(t, s, sd, sdd, q, dq, ddq, robot.rnea(q, dq, ddq), tuple(robot.joint_names))


def _plain(obj):
    if isinstance(obj, QueryPrimitive):
        return str(obj)
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


def read_plan(source, joint_names=None) -> dict:
    """The JSON document of a plan (:meth:`Plan.to_json`) from a Plan, that document as a dict, or a file that
    :meth:`Plan.write_json` (``pathgraph plan --out``) wrote — checked: an InputError names what is wrong
    (no such file, not JSON, not a plan, no trajectory, or, with ``joint_names``, another robot's joints)."""
    if isinstance(source, Plan):
        doc, where = source.to_json(), "the plan"
    elif isinstance(source, dict):
        doc, where = source, "the plan"
    else:
        text = read_text_file(source, "plan")
        where = f"plan file {source}"
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{where} is not JSON: {exc}") from None
    if not isinstance(doc, dict) or not {"joint_names", "points"} <= set(doc):
        raise InputError(f"{where} is not a pathgraph plan (a JSON object with joint_names and points)")
    names = doc["joint_names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise InputError(f"{where}: joint_names must be a list of joint names")
    points = doc["points"]
    if not isinstance(points, list) or not points:
        raise InputError(f"{where} has no trajectory: {doc.get('reason') or 'no points'}")
    try:
        t = np.array([p["time_from_start"] for p in points], dtype=float)
        q = np.array([p["positions"] for p in points], dtype=float)
    except (TypeError, KeyError, ValueError):
        raise InputError(f"{where}: every point needs a time_from_start and {len(names)} positions") from None
    if q.shape != (len(points), len(names)) or not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise InputError(f"{where}: every point needs a time_from_start and {len(names)} finite positions")
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise InputError(f"{where}: time_from_start must start at 0 and increase")
    route = doc.get("route") or []
    if not isinstance(route, list) or not all(
        isinstance(r, dict) and all(isinstance(r.get(k), (int, float)) for k in ("t_start", "t_end")) for r in route
    ):
        raise InputError(f"{where}: route must be a list of pieces with t_start and t_end")
    if not isinstance(doc.get("certificate") or {}, dict):
        raise InputError(f"{where}: certificate must be an object")
    if joint_names is not None and list(joint_names) != names:
        raise InputError(
            f"{where} is for the joints {', '.join(names)}; the robot's are {', '.join(joint_names)} (another robot?)"
        )
    return doc
