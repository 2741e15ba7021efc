"""The options of one planning query (:class:`PlanOptions`), shared by ``Planner.plan``, ``Planner.retarget``,
the command line and the HTTP body.

``timeout`` is one wall-clock budget for the whole query — resolving the start and goal, attaching,
searching, timing, certifying and the RRTConnect fallback — so a query returns within it (plus the length
of the one stage running when it runs out) whatever happens; a query that runs out of time is an answer
``Plan(ok=False, reason="... within the 0.05 s budget ...")``, not an exception.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from pathgraph._validate import positive_int, positive_number, speed_interval
from pathgraph.bounds import DT_MAX, DT_MIN, MAX_EXPANSIONS, MAX_TIMEOUT
from pathgraph.errors import InputError
from pathgraph.plans.jerk import PROFILES

__all__ = ["PlanOptions", "MAX_TIMEOUT", "DEFAULT_TIMEOUT"]

#: The largest budget a query may be given (s); pathgraph.faces.service keeps the same bound for HTTP bodies.
DEFAULT_TIMEOUT = 5.0
#: Labels the interval search expands before the lazy shortest-path search (planners/lazy.py) takes over.
#: Chosen on training data only (40 random free-space queries, seed 3, and MotionBenchMaker instances
#: 1-20 of three families, robot-level library): 5,000 -> 1,000 halved the median latency (293 -> 146 ms)
#: with the same plans' total duration within run-to-run noise (192 vs 197 s over 91 plans; the bridges'
#: RRTConnect varies between runs): where the interval search needs more, the lazy search finds the route.
DEFAULT_EXPANSIONS = 1000

_FLAGS = (
    "fallback",
    "verify_plan",
    "dominance",
    "direct",
    "use_library",
    "prefer_direct",
    "smooth",
    "learn",
    "lazy_attach",
)


@dataclass(frozen=True)
class PlanOptions:
    """How to answer one query; every field is checked on construction (an InputError naming it).

    dt: sampling step of the returned trajectory (s). goal_speed: (lo, hi) of the path speed at the goal
    (default at rest). timeout: the wall-clock budget of the whole query (s, at most MAX_TIMEOUT), the
    fallback included. fallback: RRTConnect when the library holds no route. max_expansions: labels the
    library search may expand. verify_plan: certify with the independent verifier. dominance: prune
    dominated search labels. direct: the straight line from start to goal is a candidate primitive;
    prefer_direct: take it without searching when it is free. use_library: search the library at all.
    smooth: also time the library's route drawn tight (shortcut in the scene, a C² spline) and return the
    faster certified plan; False keeps the library's switched route (its at-speed switches, its pieces).
    learn: keep what the query found for later queries (read by the facade; the planner only carries it).
    lazy_attach: the start and goal candidates get their sets but are collision-checked only when a
    route that uses them comes out of the search (False: all are checked before the search; same plans).
    profile: "time-optimal" (bang-bang in s̈) or "jerk-limited" (pathgraph.plans.jerk: the path acceleration
    filtered in time, at-speed switches slowed to the jerk limits; needs a robot with jerk limits); None
    (default) is "jerk-limited" where the robot has jerk limits, else "time-optimal".
    """

    dt: float = 0.01
    goal_speed: tuple[float, float] = (0.0, 0.0)
    timeout: float = DEFAULT_TIMEOUT
    fallback: bool = True
    max_expansions: int = DEFAULT_EXPANSIONS
    verify_plan: bool = True
    dominance: bool = True
    direct: bool = True
    use_library: bool = True
    prefer_direct: bool = True
    smooth: bool = True
    learn: bool = False
    lazy_attach: bool = True
    profile: str | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalise the values once, here
        dt = positive_number(self.dt, "dt")
        if not DT_MIN <= dt <= DT_MAX:
            raise InputError(f"dt must be in [DT_MIN, DT_MAX] = [{DT_MIN:g}, {DT_MAX:g}] s, got {self.dt!r}")
        set_(self, "dt", dt)
        lo, hi = speed_interval(self.goal_speed, "goal_speed")
        if not np.isfinite(hi):
            raise InputError(f"goal_speed must be finite, got ({lo}, {hi})")
        set_(self, "goal_speed", (lo, hi))
        timeout = positive_number(self.timeout, "timeout")
        if timeout > MAX_TIMEOUT:
            raise InputError(f"timeout must be at most the bound MAX_TIMEOUT = {MAX_TIMEOUT:g} s, got {self.timeout!r}")
        set_(self, "timeout", timeout)
        expansions = positive_int(self.max_expansions, "max_expansions")
        if expansions > MAX_EXPANSIONS:
            raise InputError(
                f"max_expansions must be at most the bound MAX_EXPANSIONS = {MAX_EXPANSIONS:,}, "
                f"got {self.max_expansions!r}"
            )
        set_(self, "max_expansions", expansions)
        if self.profile is not None and self.profile not in PROFILES:
            raise InputError(
                f"profile must be one of {', '.join(PROFILES)} (or None: the robot's default), got {self.profile!r}"
            )
        for name in _FLAGS:
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise InputError(f"{name} must be true or false, got {value!r}")
            set_(self, name, bool(value))

    @classmethod
    def of(cls, options: "PlanOptions | None" = None, **kwargs) -> "PlanOptions":
        """``options`` (default: the defaults) with the keyword arguments ``kwargs`` replaced; unknown
        keywords are an InputError listing them."""
        if options is not None and not isinstance(options, PlanOptions):
            raise InputError(f"options must be a PlanOptions, got {type(options).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise InputError(f"unknown planning options: {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        if options is None:
            return cls(**kwargs)
        return replace(options, **kwargs) if kwargs else options
