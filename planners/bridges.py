"""Bridges: RRTConnect from a start or goal that no short primitive joins to the library without collision, or
to the goal from the library configurations the start reaches when the library holds no route (stage
"attach"). Each attempt runs for at most the planner's ``bridge_time`` within the query's budget; an attempt
that found no bridge is not made again in the query (planners/attach.py ``bridge``)."""

from __future__ import annotations

from .attach import START, bridge, departures
from .fallback import MIN_RRT_TIME

__all__ = ["unattached", "lazy", "to_goal"]


def unattached(planner, query, qg, added: dict) -> bool:
    """Bridges (RRTConnect, ``bridge_time`` s per attempt) for the start or goal where none of its
    candidate primitives is collision-free (unless the direct one is) — for a start at rest, first its
    departures (planners/attach.py: out along its approach retreats), RRTConnect only if it has none;
    the candidates are checked here (at once when attachment is eager; after a failed search when
    lazy). True if one was added."""
    if planner.bridge_time <= 0:
        return False
    kinds = set()  # the kinds that have a collision-free candidate: checked until each has one
    for kind in ("direct", "start", "goal"):
        for name in (n for n, k in added.items() if k == kind):
            if planner._query_valid(query, qg, name):
                kinds.add(kind)
                break
            qg.blocked.add(name)
        if "direct" in kinds:
            return False
    new: dict = {}
    for side, q in (("start", query.start), ("goal", query.goal)):
        if side in kinds or (side == "start" and query.moving is not None):
            continue
        if side == "start":  # out the way a goal is approached (its lines checked), before RRTConnect
            ways = departures(
                qg, planner.library, planner.robot, planner.index, q, query.checker, planner.attach_k,
                planner.resolution, query.deadline,
            )  # fmt: skip
            if ways:
                new.update(ways)
                continue
        limit = _limit(planner, query)
        if limit is None:  # the budget is spent: no bridges
            break
        new.update(
            bridge(
                qg,
                planner.library,
                planner.robot,
                planner.index,
                query.checker,
                q,
                side,
                time_limit=limit,
                resolution=planner.resolution,
                failed=query.bridges_failed,
            )  # fmt: skip
        )
    added.update(new)
    query.valid.update({name: True for name in new})  # the departures and RRTConnect's bridges are checked
    return bool(new)


def lazy(planner, query, qg, added: dict) -> bool:
    """Lazy attachment, after a search that found no route: the bridges eager attachment would have
    made before it (stage "attach")."""
    with query.stage("attach"):
        return unattached(planner, query, qg, added)


def to_goal(planner, query, qg, added: dict) -> bool:
    """Stage "attach", again, when the library holds no route: RRTConnect from the library
    configurations that the start reaches (so far as the scene is known) to the goal, the bridge a
    new primitive (``bridge_time`` s per attempt). True if one was added."""
    from .lazy import reachable

    if planner.bridge_time <= 0 or query.moving is not None:
        return False
    with query.stage("attach"):
        limit = _limit(planner, query)
        if limit is None:
            return False
        allowed = reachable(planner.search, qg, START)
        new = bridge(
            qg, planner.library, planner.robot, planner.index, query.checker, query.goal, "goal",
            time_limit=limit, resolution=planner.resolution, allowed=allowed, failed=query.bridges_failed,
        )  # fmt: skip
    added.update(new)
    query.valid.update({name: True for name in new})
    return bool(new)


def _limit(planner, query) -> float | None:
    """RRTConnect's time per bridge attempt (bridge() tries its 3 nearest library configurations):
    ``bridge_time``, within what is left of the budget; None where too little is left."""
    limit = min(planner.bridge_time, (query.left() - query.reserve()) / 3)
    return None if limit <= MIN_RRT_TIME else limit
