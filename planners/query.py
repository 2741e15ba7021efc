"""A query in flight (planners/planner.py): what it asks, its budget (deadline = arrival + timeout), where its
time goes, and the answers it gives when it finds no plan."""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np

from pathgraph.geometry.scene import Scene
from pathgraph.library.graph import QueryPrimitive
from pathgraph.plans.plan import Piece, Plan

from .options import PlanOptions

__all__ = ["Query", "RESERVE", "RESERVE_FRACTION", "CURRENT", "DIRECT"]

#: Of the budget left, kept back from the search and RRTConnect to time and certify what they find: at
#: most RESERVE s, and RESERVE_FRACTION of what is left.
RESERVE = 0.25
RESERVE_FRACTION = 0.2
#: The rest of the piece a retargeted plan is on, and the straight line from start to goal.
CURRENT, DIRECT = QueryPrimitive("current"), QueryPrimitive("direct")


@dataclass
class Query:
    """One query in flight: what it asks, its budget (deadline = start + timeout) and where its time goes
    (``timings``: wall seconds per stage; :meth:`done` adds "other" and "total", the parts add up)."""

    options: PlanOptions
    t_start: float  # time.perf_counter() when the query arrived
    waited: float = 0.0  # seconds it waited for the planner's warm-up (stage "warm"); the budget starts after
    names: tuple = ()  # the robot's joint names (a plan's)
    scene: Scene | None = None
    checker: object = None
    start: np.ndarray | None = None  # where the new route begins (the lead-in's end when moving)
    goal: np.ndarray | None = None
    origin: np.ndarray | None = None  # the robot's configuration at the plan's time 0
    velocity: np.ndarray | None = None  # its velocity then (None: at rest)
    moving: tuple | None = None  # retarget at speed: (rest of the current piece, its ṡ, its grid)
    current_stops: bool = False  # retarget at speed: the current piece ends at rest (a stop), stop-then-go follows
    valid: dict = field(default_factory=dict)  # the query's own primitives checked so far: {name: free?}
    lead: Piece | None = None  # retarget at speed: the current piece up to its next grid point
    bridges_failed: set = field(default_factory=set)  # (side, library configuration) bridges not found
    profile: str = "time-optimal"  # the options' profile, resolved for the robot
    timings: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.waited > 0.0:
            self.timings["warm"] = self.waited

    @property
    def goal_speed(self) -> tuple[float, float]:
        return self.options.goal_speed

    @property
    def jerk(self) -> bool:
        return self.profile == "jerk-limited"

    @property
    def deadline(self) -> float:
        return self.t_start + self.waited + self.options.timeout

    def left(self) -> float:
        """Seconds of the budget left (negative: overrun)."""
        return self.deadline - time.perf_counter()

    def expired(self) -> bool:
        return self.left() <= 0.0

    def reserve(self) -> float:
        """Time kept back from a search or RRTConnect to time and certify what it finds."""
        return min(RESERVE, RESERVE_FRACTION * max(self.left(), 0.0))

    @contextmanager
    def stage(self, name: str):
        """Add the wall time of the block to ``timings[name]``."""
        t = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t

    def done(self) -> dict:
        """The timings so far, with "other" (time outside the stages) and "total" (since the query arrived)."""
        total = time.perf_counter() - self.t_start
        out = {k: v for k, v in self.timings.items() if k not in ("other", "total")}
        out["other"] = max(0.0, total - sum(out.values()))
        out["total"] = total
        return out

    # ----------------------------------------------------------------- answers without a plan
    def no_plan(self, reason: str, method: str = "library", **info) -> Plan:
        """The answer ``Plan(ok=False, reason)`` from the query's origin to its goal."""
        return Plan(
            False,
            reason,
            self.names,
            self.origin,
            self.goal,
            method=method,
            dt=self.options.dt,
            timings=self.done(),
            info=info,
        )

    def out_of_time(self, what: str, method: str = "library") -> Plan:
        """The answer of a query whose budget ran out: no plan, saying where the time went."""
        return self.no_plan(f"no plan within the {self.options.timeout:g} s budget: {what}", method, out_of_time=True)

    def no_time_for(self, plan: Plan, what: str) -> Plan:
        """``plan`` (rejected by the verifier) as the answer of a query whose budget ran out before ``what``."""
        return replace(
            plan,
            reason=f"{plan.reason}; no time left for {what} within the {self.options.timeout:g} s budget",
            timings=self.done(),
            info={**plan.info, "out_of_time": True},
        )
