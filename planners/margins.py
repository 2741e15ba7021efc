"""Stages "time" and "certify" of a route (planners/planner.py): timed at a margin below the limits, sampled,
certified by the independent verifier, and timed again with a larger margin while the verifier finds a
limit exceeded between the grid points the route was timed on."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pathgraph.phase.control import ActuationLaw
from pathgraph.plans.jerk import jerk_limited
from pathgraph.plans.plan import Motion, Piece, Plan, sample_pieces
from pathgraph.plans.verify import verify

from .query import CURRENT, Query
from .search import QueryGraph

__all__ = ["with_margins", "certified", "route_pieces", "FIRST_MARGIN", "MARGIN_TRIALS", "MAX_MARGIN"]

#: Timings of a route tried with growing margins until the verifier passes it (limits between grid points).
MARGIN_TRIALS = 5
#: The margin a route is first timed with (limits x (1 - margin)). A time-optimal profile rides its limits,
#: and between the grid points it is timed on the dense verifier finds them exceeded by ~1e-5: at margin 0,
#: 9 of 10 warm plans on bookshelf_small 51-60 were timed and certified twice. Durations grow by ~0.1 %.
FIRST_MARGIN = 0.002
MAX_MARGIN = 0.3
DYNAMIC_LIMITS = ("torque_limits", "velocity_limits", "acceleration_limits", "jerk_limits")


def with_margins(
    planner,
    query: Query,
    route,
    start_speed: float,
    qg: QueryGraph,
    method: str,
    goal_speed,
    *,
    profiles=None,
    found=None,
    lead=None,
    after=(),
    at_rest: bool | None = None,
    trials: int | None = None,
) -> Plan | None:
    """Stages "time" and "certify" of ``route``, from FIRST_MARGIN, raising the margin until the verifier
    passes the limits between samples: margin' = 1 - (1 - margin) / (worst value/limit) + 0.1 %, at most
    ``trials`` (default MARGIN_TRIALS) times, while the budget lasts. ``profiles``: the route's timing at
    FIRST_MARGIN, if known. None if the route cannot be timed at all."""
    margin, plan = FIRST_MARGIN, None
    for trial in range(MARGIN_TRIALS if trials is None else trials):
        if plan is not None and query.expired():
            return query.no_time_for(plan, "a larger margin")
        if profiles is None or trial > 0:
            with query.stage("time"):
                timed = planner.search.exact(route, start_speed, qg, margin, goal_speed, query.jerk)
            if timed is None:
                return plan
            profiles = timed[1]
        plan = certified(
            planner,
            query,
            route,
            profiles,
            qg,
            method,
            margin=margin,
            found=found,
            lead=lead,
            after=after,
            at_rest=goal_speed == (0.0, 0.0) if at_rest is None else at_rest,
        )
        if plan.ok or not limit_failure(plan.certificate, query.jerk):
            return plan
        worst = max(plan.certificate.checks[k]["value"] for k in DYNAMIC_LIMITS if k in plan.certificate.checks)
        if margin >= MAX_MARGIN:
            return plan  # the largest margin did not cure it: no use trying it again
        margin = min(MAX_MARGIN, max(margin + 0.002, 1.0 - (1.0 - margin) / worst + 0.001))
    return plan


def certified(
    planner,
    query: Query,
    route,
    profiles,
    qg: QueryGraph,
    method: str,
    *,
    margin: float = 0.0,
    found=None,
    lead=None,
    after=(),
    at_rest: bool = True,
) -> Plan:
    """The plan of a timed route (after the ``lead`` piece, followed by the pieces ``after``): sampled
    (stage "time") and certified by the independent verifier (stage "certify")."""
    opts = query.options
    with query.stage("time"):
        pieces = route_pieces(planner, route, profiles, qg, lead)
        if query.jerk:  # the route's own pieces filtered; a lead-in is kept as executed
            own = pieces[1:] if lead is not None else pieces
            pieces = ([lead] if lead is not None else []) + list(jerk_limited(planner.robot, own, lead=lead))
        if after:
            t1 = pieces[-1].t0 + pieces[-1].duration
            pieces += [replace(p, t0=p.t0 + t1, entry="stop" if i == 0 else p.entry) for i, p in enumerate(after)]
        traj = sample_pieces(planner.robot, pieces, opts.dt)
        feedback = tuple(ActuationLaw(p.profile.ras) for p in pieces)
    cert = None
    if opts.verify_plan:
        with query.stage("certify"):
            q0, qT = query.origin, query.goal
            cert = verify(
                planner.robot,
                Motion(tuple(pieces)),
                scene=query.scene,
                start=q0,
                goal=qT,
                start_velocity=np.zeros_like(q0) if query.velocity is None else query.velocity,
                goal_velocity=np.zeros_like(qT) if at_rest else None,
                samples=traj,
                resolution=planner.resolution,
                fail_fast=True,  # a limit failure is re-timed with a margin: its collision proof would be lost
            )
    ok = cert is None or cert.passed
    info = {
        "margin": margin,
        "expanded": getattr(found, "expanded", 0),
        "pruned": getattr(found, "pruned", 0),
        "switches_at_speed": sum(p.entry == "at-speed" for p in pieces),
        "stops": sum(p.entry == "stop" for p in pieces),
        "query_checked": sum(1 for name in query.valid if name in qg.paths and name != CURRENT),
        "query_primitives": sum(1 for name in qg.paths if name != CURRENT),
    }
    return Plan(
        ok,
        None if ok else f"the verifier rejected the plan: {cert.reason}",
        query.names,
        query.origin,
        query.goal,
        tuple(pieces),
        traj,
        feedback,
        cert,
        method,
        opts.dt,
        query.done(),
        info,
    )


def route_pieces(planner, route, profiles, qg, lead=None) -> list[Piece]:
    """Timed pieces of a route (after the ``lead`` piece of a retargeted plan, if any)."""
    pieces, t = ([], 0.0) if lead is None else ([lead], lead.t0 + lead.duration)
    for k, (step, prof) in enumerate(zip(route, profiles)):
        path = qg.paths[step.primitive][0] if step.primitive in qg.paths else planner.library.primitives[step.primitive]
        entry = (
            ("start" if lead is None else "continue")
            if k == 0
            else (
                "stop" if step.ratio is None else "continue" if route[k - 1].primitive == step.primitive else "at-speed"
            )
        )
        pieces.append(Piece(step.primitive, path, prof, t, entry, step.ratio))
        t += prof.duration
    return pieces


def limit_failure(cert, jerk: bool = True) -> bool:
    """The certificate failed on torque, velocity or acceleration only — or jerk, for a jerk-limited
    profile (a margin can cure that; a time-optimal profile's jumps of s̈ it cannot)."""
    cured = DYNAMIC_LIMITS if jerk else tuple(k for k in DYNAMIC_LIMITS if k != "jerk_limits")
    return cert is not None and not cert.passed and all(v["passed"] for k, v in cert.checks.items() if k not in cured)


def failing_primitive(plan: Plan | None):
    """The primitive of the piece where the verifier found the plan's first failure, if it says when."""
    if plan is None or plan.certificate is None or not plan.pieces:
        return None
    times = [c["t"] for c in plan.certificate.checks.values() if not c["passed"] and "t" in c]
    if not times:
        return None
    t = min(times)
    k = int(plan.motion.piece_index(np.array([t]))[0])
    return plan.pieces[k].primitive
