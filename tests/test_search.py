"""Route search against brute-force enumeration of every simple switched route on small libraries."""
from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

import pathgraph as pg

from library_builders.build import BuildOptions, build_library
from pathgraph.library import LibraryData
from planners.search import RouteSearch, route_from_nodes


MAX_SEGMENTS = 4


@pytest.fixture(scope="module")
def small(panda, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("search") / "small.db")
    build_library(panda, out, BuildOptions(primitives=100, seed=11, n_grid=30, resolution=0.05))
    lib = LibraryData.open(out)
    return lib, RouteSearch(lib, panda)


def _brute(search: RouteSearch, start, goal, max_segments: int = MAX_SEGMENTS):
    """Every simple route of at most ``max_segments`` segments, timed exactly."""
    best = None
    for nodes in nx.all_simple_paths(search.graph, start, goal, cutoff=2 * max_segments - 1):
        route = route_from_nodes(search.graph, nodes)
        if route is None or len({s.primitive for s in route}) != len(route):
            continue
        timed = search.exact(route)
        if timed is not None and (best is None or timed[0] < best[0]):
            best = (timed[0], route)
    return best


def test_search_matches_brute_force(small):
    lib, search = small
    assert sum(r is not None for *_, r in lib.switches) > 20          # at-speed switches to use
    rng = np.random.default_rng(1)
    starts = [n for n in search.graph if n[1] == 0.0]
    goals = [n for n in search.graph if n[1] == 1.0]
    found = infeasible = at_speed = 0
    gaps = []
    for _ in range(30):
        start, goal = starts[rng.integers(len(starts))], goals[rng.integers(len(goals))]
        brute = _brute(search, start, goal)
        if brute is None:
            infeasible += 1
            for dominance in (True, False):
                with pytest.raises(pg.InfeasibleError, match="no route"):
                    search.search(start, goal, max_segments=MAX_SEGMENTS, dominance=dominance)
            continue
        found += 1
        exact = search.search(start, goal, max_segments=MAX_SEGMENTS, dominance=False)
        assert brute[0] * (1 - 1e-9) <= exact.duration <= brute[0] * (1 + 1e-9)   # branch and bound: the best
        plan = search.search(start, goal, max_segments=MAX_SEGMENTS)             # with dominance pruning
        assert plan.duration >= brute[0] * (1 - 1e-9)
        gaps.append(plan.duration / brute[0] - 1)
        at_speed += any(s.ratio not in (None, 1.0) for s in plan.route)
    assert found >= 10 and infeasible >= 1 and at_speed >= 2
    gaps = np.array(gaps)
    # dominance compares time bounds, not times: it may drop the optimum; measured, bounded here
    assert np.mean(gaps <= 0.01) >= 0.9 and gaps.max() <= 0.05, gaps


def test_found_route_is_continuous_and_ends_at_rest(small):
    lib, search = small
    plan = search.search((75, 0.0), (95, 1.0))
    first, last = plan.profiles[0], plan.profiles[-1]
    assert first.sd[0] == 0.0 and last.sd[-1] == pytest.approx(0.0, abs=1e-9)
    for a, b, step in zip(plan.profiles[:-1], plan.profiles[1:], plan.route[1:]):
        qa = lib.primitives[plan.route[plan.profiles.index(a)].primitive](a.s[-1])
        qb = lib.primitives[step.primitive](b.s[0])
        assert np.linalg.norm(qa - qb) <= 1e-9                         # the switch is on both paths
        expected = 0.0 if step.ratio is None else step.ratio * a.sd[-1]
        assert b.sd[0] == pytest.approx(expected, rel=1e-6, abs=1e-9)   # ṡ_b = ratio ṡ_a, or at rest
    assert plan.duration == pytest.approx(sum(p.duration for p in plan.profiles))
