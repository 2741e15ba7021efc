"""Validity in a family of scenes at once: the checker of a workcell (library_builders/workcell.py), where a
configuration or path counts as free when some instance of the cell leaves it free."""

from __future__ import annotations

import numpy as np

from pathgraph import bounds
from pathgraph.errors import InputError
from pathgraph.geometry.clearance import Clearance
from pathgraph.geometry.collision import CLEARANCE_FLOOR, make_checker
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.scene import Scene

__all__ = ["SceneSetChecker"]


class SceneSetChecker:
    """Validity in *at least one* of several scenes (instances of one workcell), for library builds.

    A configuration or path is accepted when some instance leaves it free: the union of all instances'
    obstacles is tried first (free there means free in every instance), then the instances one by one
    until one is free. Each instance is bounded by ``MAX_OBSTACLES``, the union by ``MAX_OBSTACLES`` x the
    instances (its checker builds in time linear in its obstacles; ``union`` is None for one instance,
    where it would be that instance). It offers the
    checker methods a build uses (``is_valid``, ``valid_many``, ``path_valid``, ``path_clearance``,
    ``within_limits``, ``colliding_pairs``); like a checker it is not thread-safe and pickles as
    (robot, scenes, backend).
    """

    def __init__(self, robot: Robot, scenes, backend: str = "coal"):
        self.robot, self.scenes, self.backend = robot, tuple(scenes), backend
        if not self.scenes:
            raise InputError("a scene set needs at least one scene")
        for k, s in enumerate(self.scenes):  # before any checker is built
            if not isinstance(s, Scene):
                raise InputError(f"scene {k} of the set must be a pathgraph Scene, got {type(s).__name__}")
            bounds.check_obstacles(len(s), f"scene {k} of the set")
        self.checkers = [make_checker(robot, s, backend) for s in self.scenes]
        self.union = None
        if len(self.scenes) > 1:
            with bounds.union_of(len(self.scenes)):
                union = Scene([o.moved(name=f"{k}/{o.name}") for k, s in enumerate(self.scenes) for o in s])
            self.union = make_checker(robot, union, backend)
        self._first = self.checkers if self.union is None else [self.union, *self.checkers]
        self.dof = robot.dof

    def __reduce__(self):
        return (SceneSetChecker, (self.robot, self.scenes, self.backend))

    def within_limits(self, q) -> bool:
        return self.checkers[0].within_limits(q)

    def colliding_pairs(self, q) -> list[tuple[str, str]]:
        """The pairs in collision in the first instance."""
        return self.checkers[0].colliding_pairs(q)

    def is_valid(self, q) -> bool:
        return any(c.is_valid(q) for c in self._first)

    def valid_many(self, Q) -> np.ndarray:
        ok = self._first[0].valid_many(Q)
        for c in self._first[1:]:
            rest = np.flatnonzero(~ok)
            if rest.size == 0:
                break
            ok[rest] = c.valid_many(np.asarray(Q)[rest])
        return ok

    def free_count(self, Q) -> np.ndarray:
        """In how many instances each row of Q (n, dof) is valid."""
        return np.sum([c.valid_many(Q) for c in self.checkers], axis=0)

    def path_valid(self, path, resolution: float = 0.01, guarantee: str = "sampled") -> bool:
        return any(c.path_valid(path, resolution, guarantee) for c in self._first)

    def paths_valid(self, paths, resolution: float = 0.01) -> np.ndarray:
        """:meth:`path_valid` of each of ``paths`` (each free in some instance), as a boolean array."""
        ok = np.zeros(len(paths), dtype=bool)
        for c in self._first:  # the union first: what it leaves free needs no instance
            rest = np.flatnonzero(~ok)
            if rest.size == 0:
                break
            ok[rest] = c.paths_valid([paths[int(k)] for k in rest], resolution)
        return ok

    @property
    def continuous(self) -> bool:
        return self.checkers[0].continuous

    def path_clearance(
        self, path, s0: float = 0.0, s1: float = 1.0, floor: float = CLEARANCE_FLOOR, max_queries: int | None = None
    ) -> Clearance:
        """Certified if free in at least one instance (the union first): that instance's result, with the
        queries of every attempt; otherwise the first instance's failure (queries of every attempt).
        ``max_queries`` is the budget of each attempt."""
        queries, first = 0, None
        if self.union is not None:
            res = self.union.path_clearance(path, s0, s1, floor, max_queries)
            if res.certified:
                return res
            queries = res.queries
        for c in self.checkers:
            r = c.path_clearance(path, s0, s1, floor, max_queries)
            queries += r.queries
            if r.certified:
                return Clearance(True, r.min_clearance, queries)
            first = first or r
        return Clearance(False, first.min_clearance, queries, first.reason, first.s, first.inconclusive)

    def __repr__(self) -> str:
        return f"SceneSetChecker({self.robot.name!r}, {len(self.scenes)} scenes)"
