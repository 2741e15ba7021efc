"""Route search against brute-force enumeration of every simple switched route on small libraries."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

import pathgraph as pg

from library_builders.build import BuildOptions, build_library
from pathgraph.library.data import LibraryData
from planners.search import RouteSearch, RouteStep, route_from_nodes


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


@pytest.mark.slow
def test_search_matches_brute_force(small):
    lib, search = small
    assert sum(r is not None for *_, r in lib.switches) > 20  # at-speed switches to use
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
        assert brute[0] * (1 - 1e-9) <= exact.duration <= brute[0] * (1 + 1e-9)  # branch and bound: the best
        plan = search.search(start, goal, max_segments=MAX_SEGMENTS)  # with dominance pruning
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
        assert np.linalg.norm(qa - qb) <= 1e-9  # the switch is on both paths
        expected = 0.0 if step.ratio is None else step.ratio * a.sd[-1]
        assert b.sd[0] == pytest.approx(expected, rel=1e-6, abs=1e-9)  # ṡ_b = ratio ṡ_a, or at rest
    assert plan.duration == pytest.approx(sum(p.duration for p in plan.profiles))


@pytest.mark.slow
def test_lazy_attachment_gives_the_eager_plans(small, panda):
    """Start and goal candidates checked only when a route uses them (lazy, the default) give the same
    plans as checking them all before the search (eager): same routes, same durations, in scenes that
    block some of the candidates and some library primitives."""
    from pathgraph.geometry.collision import make_checker

    lib, _ = small
    library = pg.Library.open(lib.path, robot=panda)
    rng = np.random.default_rng(5)
    qs = np.array([lib.graph.nodes[n]["q"] for n in lib.graph])
    compared = blocked_any = fewer = 0
    for k in range(12):
        # a ball near the middle of a random pair of library configurations
        a, b = qs[rng.integers(len(qs))], qs[rng.integers(len(qs))]
        centre = panda.frame_position(0.5 * (a + b))[0] + rng.normal(0, 0.05, 3)
        scene = pg.Scene([pg.Obstacle("ball", "sphere", (0.06 + 0.04 * rng.random(),), tuple(centre))])
        checker = make_checker(panda, scene)
        start = a + rng.normal(0, 0.05, a.size)
        goal = b + rng.normal(0, 0.05, b.size)
        if not (checker.is_valid(start) and checker.is_valid(goal)) or np.max(np.abs(start - goal)) < 0.3:
            continue
        plans = [
            library.plan(
                start, goal, scene, fallback=False, smooth=False, prefer_direct=False, lazy_attach=lazy, timeout=120.0
            )
            for lazy in (True, False)  # a budget no loaded machine runs out of: the search decides, not time
        ]
        lazy, eager = plans
        assert lazy.ok == eager.ok, (k, lazy.reason, eager.reason)
        if lazy.ok:
            compared += 1
            assert [p.primitive for p in lazy.pieces] == [p.primitive for p in eager.pieces]
            assert abs(lazy.duration - eager.duration) <= 1e-9 * eager.duration
            assert lazy.certificate.passed
            assert lazy.info["query_checked"] <= eager.info["query_checked"] == eager.info["query_primitives"]
            fewer += lazy.info["query_checked"] < eager.info["query_checked"]
        checked = library.planner.validity(scene)  # blocked by a check, or known blocked from the index
        blocked_any += not all(checked.values()) or bool(library.planner.index_blocked(scene))
    assert compared >= 4 and blocked_any >= 2 and fewer >= 2, (compared, blocked_any, fewer)


def _python_search(search: RouteSearch, start, goal, max_segments=None, dominance=True, max_expansions=100000, qg=None):
    """The label search as a plain Python loop over the NetworkX graph (the search before it was compiled,
    validation and deadlines left out): the reference the compiled loop (planners/labels.py) must equal,
    route for route and label for label. (route, duration, expanded, pruned), or (None, status, expanded)."""
    import heapq
    import itertools

    from pathgraph.library.graph import SegmentEdge
    from planners.search import DOMINANCE_MARGIN, RouteStep, SearchStatus

    from planners.search import QueryGraph

    graph = search.graph
    qg = QueryGraph(graph) if qg is None else qg
    goal_q = qg.node_q(goal)
    bound = search.goal_bounds(qg, goal)  # per node of the query's arrays: the library's, then its own
    qa = qg.arrays(search.arrays, search._bound)
    vmax = search.robot.velocity_limit
    h = {}
    for n in [*search.nodes, *qg.q, *qg.extra, *(v for edges in qg.extra.values() for v, _ in edges)]:
        h.setdefault(n, max(float(bound[qa.id_of(n)]), float(np.max(np.abs(qg.node_q(n) - goal_q) / vmax))))
    tie = itertools.count()
    # (f, tie, cost, node, (lo, hi), route, ratio, used, switched, state)
    heap = [(h[start], next(tie), 0.0, start, (0.0, 0.0), (), 1.0, frozenset(), False, None)]
    labels: dict = {}
    expanded = pruned = 0
    while heap and expanded < max_expansions:
        f, _, cost, node, (lo, hi), route, ratio, used, switched, state = heapq.heappop(heap)
        if state is not None:
            if state != "bound":
                return route, state[0], expanded, pruned
            timed = search.exact(route, qg=qg)
            if timed is not None:
                heapq.heappush(heap, (timed[0], next(tie), timed[0], node, (lo, hi), route, 1.0, used, False, timed))
            continue
        if dominance:
            kept = labels.setdefault((node, switched), [])
            margin = DOMINANCE_MARGIN
            if any(a <= lo * (1 + 1e-12) and b >= hi * (1 - 1e-12) and c <= cost * margin for a, b, c in kept):
                pruned += 1
                continue
            kept.append((lo, hi, cost))
        expanded += 1
        for nxt, e in qg.out_edges(node):
            if isinstance(e, SegmentEdge):
                seg, pid = e.segment, e.primitive
                if seg.empty or pid in qg.blocked or (pid in used and not (route and route[-1].primitive == pid)):
                    continue
                new_route = route + (RouteStep(pid, float(seg.s[0]), float(seg.s[-1]), ratio),)
                if max_segments is not None and len(new_route) > max_segments:
                    continue
                c = cost + search._bound(node, nxt, seg)
                if nxt == goal:
                    if lo <= seg.x_rest_hi[0] * (1 + 1e-9) + 1e-15 and hi >= seg.x_rest_lo[0] * (1 - 1e-9):
                        heapq.heappush(heap, (c, next(tie), c, nxt, (lo, hi), new_route, 1.0, used, False, "bound"))
                    continue
                out = seg.transfer(lo, hi)
                if out is None or not np.isfinite(h[nxt]):
                    continue
                heapq.heappush(heap, (c + h[nxt], next(tie), c, nxt, out, new_route, 1.0, used | {pid}, False, None))
            elif not switched:
                r = e.ratio
                if e.at_speed:
                    out = (lo * r * r, hi * r * r)
                elif lo <= 1e-12:
                    out, r = (0.0, 0.0), None
                else:
                    continue
                heapq.heappush(heap, (f, next(tie), cost, nxt, out, route, r, used, True, None))
    return None, (SearchStatus.EXPANSION_LIMIT if expanded >= max_expansions else SearchStatus.EXHAUSTED), expanded


def test_compiled_search_equals_the_python_loop(small):
    """The compiled label loop gives the Python loop's routes, durations and label counts (expanded,
    pruned), with and without dominance and a segment cap, where routes exist and where none does."""
    _, search = small
    rng = np.random.default_rng(3)
    starts = [n for n in search.graph if n[1] == 0.0]
    goals = [n for n in search.graph if n[1] == 1.0]
    found = failed = 0
    for _ in range(12):
        start, goal = starts[rng.integers(len(starts))], goals[rng.integers(len(goals))]
        for dominance, max_segments in ((True, None), (False, MAX_SEGMENTS), (True, MAX_SEGMENTS)):
            ref = _python_search(search, start, goal, max_segments, dominance, max_expansions=3000)
            try:
                plan = search.search(start, goal, max_segments=max_segments, dominance=dominance, max_expansions=3000)
            except pg.InfeasibleError as exc:
                assert ref[0] is None and (exc.status, exc.expanded) == ref[1:], (start, goal, ref, exc)
                failed += 1
                continue
            assert ref[0] == plan.route and ref[1] == plan.duration, (start, goal, ref, plan.route)
            assert (plan.expanded, plan.pruned) == ref[2:]
            found += 1
    assert found >= 8 and failed >= 2, (found, failed)


def test_compiled_search_equals_the_python_loop_with_query_nodes(small, panda):
    """The same on query graphs: start and goal joined to the library by attachment primitives (the query's
    own nodes, edges and primitives beside the library's arrays), with a third of the library blocked."""
    from planners.attach import GOAL, START, NodeIndex, attach
    from planners.search import QueryGraph

    lib, search = small
    index = NodeIndex.of(lib)
    rng = np.random.default_rng(6)
    qs = np.array([lib.graph.nodes[n]["q"] for n in lib.graph])
    compared = 0
    for k in range(6):
        start = qs[rng.integers(len(qs))] + rng.normal(0, 0.05, qs.shape[1])
        goal = qs[rng.integers(len(qs))] + rng.normal(0, 0.05, qs.shape[1])
        blocked = set(rng.choice(len(lib.primitives), len(lib.primitives) // 3, replace=False).tolist())
        qg = QueryGraph(lib, blocked=set(blocked) if k % 2 else set())  # (attach's switches: by the arrays' ids)
        attach(qg, lib, panda, index, start, goal, direct=False)
        ref = _python_search(search, START, GOAL, None, True, 2000, qg=qg)
        try:
            plan = search.search(START, GOAL, qg=qg, max_expansions=2000)
        except pg.InfeasibleError as exc:
            assert ref[0] is None and (exc.status, exc.expanded) == ref[1:], (k, ref, exc)
            continue
        assert ref[0] == plan.route and ref[1] == plan.duration, (k, ref, plan.route)
        assert any(not isinstance(st.primitive, int) for st in plan.route)  # through the query's own primitives
        compared += 1
    assert compared >= 3, compared


def test_lazy_route_is_the_shortest_path(small):
    """The compiled shortest paths of planners/lazy.py find a route as short by time bounds as NetworkX's
    Dijkstra over the same graph (blocked primitives removed, and those the validation rejects), and none
    where NetworkX finds none."""
    from pathgraph.library.graph import SegmentEdge
    from planners.lazy import lazy_route
    from planners.search import QueryGraph

    _, search = small
    rng = np.random.default_rng(4)
    nodes = list(search.graph)
    prims = sorted({e.primitive for *_, e in search.graph.edges(data="edge") if isinstance(e, SegmentEdge)})
    routes = none = rejected = 0
    for k in range(20):
        start, goal = nodes[rng.integers(len(nodes))], nodes[rng.integers(len(nodes))]
        blocked = set(rng.choice(prims, size=len(prims) // 4, replace=False).tolist()) if k % 2 else set()
        qg = QueryGraph(search.graph, blocked=set(blocked))
        # every third query finds a quarter of the primitives in collision only when it validates a route
        # (lazy rounds, A* after the first): the route is then the shortest with those removed as well
        hidden = set(rng.choice(prims, size=len(prims) // 4, replace=False).tolist()) if k % 3 == 0 else set()
        out = blocked | hidden

        def weight(u, v, attrs):
            e = attrs["edge"]
            if not isinstance(e, SegmentEdge):
                return 1e-12
            if e.segment.empty or e.primitive in out or not np.isfinite(search.bound[(u, v)]):
                return None
            return max(search.bound[(u, v)], 1e-12)

        try:
            expected = nx.dijkstra_path_length(search.graph, start, goal, weight=weight)
        except nx.NetworkXNoPath:
            expected = None

        def validate(pid):
            nonlocal rejected
            rejected += pid in hidden
            return pid not in hidden

        route = lazy_route(search, qg, start, goal, validate) if start != goal else ()
        if expected is None:
            assert route is None
            none += 1
            continue
        assert route is not None
        # the route's own length, by the same bounds, edge by edge
        length = sum(max(search.bound[((st.primitive, st.s0), (st.primitive, st.s1))], 1e-12) for st in route)
        assert length == pytest.approx(expected, rel=1e-9, abs=1e-9 * len(route) + 1e-10)
        assert all(st.primitive not in out for st in route)
        routes += start != goal
    assert rejected >= 3, rejected  # rounds after a rejection were searched
    assert routes >= 5 and none >= 1, (routes, none)


def test_lazy_rounds_that_reject_goal_connectors_go_on_as_a_new_search_would(small):
    """A query goal joined to the library by many connectors of its own, most of them in collision: the
    rounds that reject only connectors into the goal go on with the search they have (the goal reopened)
    rather than starting again — and still find the route NetworkX's Dijkstra finds with them removed."""
    from pathgraph.library.graph import QueryPrimitive, SegmentEdge
    from planners.lazy import lazy_route
    from planners.search import QueryGraph

    _, search = small
    rng = np.random.default_rng(8)
    nodes = list(search.graph)
    segs = [(u, v, e) for u, v, e in search.graph.edges(data="edge") if isinstance(e, SegmentEdge)]
    goal = ("goal",)
    checked = 0
    for k in range(12):
        start = nodes[rng.integers(len(nodes))]
        qg = QueryGraph(search.graph)
        qg.q[goal] = np.zeros(7)
        G = search.graph.copy()
        connectors = {}
        for i, c in enumerate(rng.choice(len(nodes), size=25, replace=False).tolist()):
            u, v, e = segs[rng.integers(len(segs))]  # a library segment's sets, for a connector of the query's
            name = QueryPrimitive("goal-line", i)
            qg.add_edge(nodes[c], goal, SegmentEdge(name, e.segment))
            connectors[name] = (nodes[c], search.bound[(u, v)])
        hidden = {n for n in connectors if rng.random() < 0.8}  # "in collision": found when a route uses them
        for name, (u, b) in connectors.items():
            if name not in hidden and np.isfinite(b):
                w = max(b, 1e-12)
                if not G.has_edge(u, goal) or G[u][goal]["w"] > w:
                    G.add_edge(u, goal, w=w)

        def weight(u, v, attrs):
            if v == goal:
                return attrs["w"]
            e = attrs["edge"]
            if not isinstance(e, SegmentEdge):
                return 1e-12
            if e.segment.empty or not np.isfinite(search.bound[(u, v)]):
                return None
            return max(search.bound[(u, v)], 1e-12)

        try:
            expected = nx.dijkstra_path_length(G, start, goal, weight=weight)
        except nx.NetworkXNoPath:
            expected = None
        rejected = []

        def validate(pid):
            if pid in hidden:
                rejected.append(pid)
            return pid not in hidden

        route = lazy_route(search, qg, start, goal, validate)
        if expected is None:
            assert route is None
            continue
        assert route is not None and route[-1].primitive in connectors
        assert not any(st.primitive in hidden for st in route)
        u, b = connectors[route[-1].primitive]
        length = sum(max(search.bound[((st.primitive, st.s0), (st.primitive, st.s1))], 1e-12) for st in route[:-1])
        assert length + max(b, 1e-12) == pytest.approx(expected, rel=1e-9, abs=1e-9 * len(route) + 1e-10)
        checked += len(rejected) >= 2
    assert checked >= 3, checked  # routes found after several goal connectors were rejected


def test_a_workspace_that_grows_mid_search_gives_the_same_route(small):
    """Labels, heap and dominance lists copied when the workspace doubles (from 4 labels here, so it grows
    many times inside one search) give the route a roomy workspace gives; one grown past TRIM is trimmed."""
    import threading

    from planners import labels

    _, search = small
    start, goal = (75, 0.0), (95, 1.0)
    roomy = search.search(start, goal)
    out = {}

    def tight():  # a fresh thread: its own workspace, made small
        labels._local.workspace = labels.Workspace(capacity=4)
        out["plan"] = search.search(start, goal)
        ws = labels._local.workspace
        out["grown"] = ws.LF.shape[0]
        ws.grow()
        while ws.LF.shape[0] <= labels.TRIM:
            ws.grow()
        ws.trim()
        out["trimmed"] = ws.LF.shape[0]

    t = threading.Thread(target=tight)
    t.start()
    t.join()
    assert out["plan"].route == roomy.route and out["plan"].duration == roomy.duration
    assert (out["plan"].expanded, out["plan"].pruned) == (roomy.expanded, roomy.pruned)
    assert out["grown"] > 4 and out["trimmed"] == 1 << 12


def test_a_moving_start_enters_the_first_step_across_its_switch(small):
    """exact() from ṡ = start_speed enters the route's first step at ṡ x its ratio (a moving start's switch onto
    a new primitive), and not at all across a stop-only one (None): such a route timed as if the speed carried
    over unchanged had q̇ jump at the start, which the verifier caught (3 rad/s) after a retarget's search."""
    from dataclasses import replace

    lib, search = small
    for pid, seg in ((p, s) for p, segs in lib.segments.items() for s in segs):
        step = RouteStep(pid, float(seg.s[0]), float(seg.s[-1]), 1.0)
        ras = search.plane(pid, 0.0).reach_avoid_set((0.0, 0.0), s_target=step.s1)
        if not ras.empty and ras.slice(step.s0)[1] > 0.2:
            break
    else:
        pytest.fail("no segment that can be entered at speed")
    v = 0.5 * ras.slice(step.s0)[1]
    carried = search.exact((step,), v)
    assert carried is not None and carried[1][0].sd[0] == pytest.approx(v)
    halved = search.exact((replace(step, ratio=0.5),), 2 * v)
    assert halved is not None and halved[1][0].sd[0] == pytest.approx(v) and halved[0] == pytest.approx(carried[0])
    assert search.exact((replace(step, ratio=None),), v) is None  # no stop at speed
    assert search.exact((replace(step, ratio=None),), 0.0) is not None  # from rest it is the same step


def test_a_query_paths_plane_is_made_once(small, panda):
    """The phase plane of a query's own path is kept for the next asks of the same path, grid and margin (a
    retarget's current piece: its braking point, then the route), equal to one made afresh; another margin, or
    another path object, is made anew; only the last few are kept."""
    from pathgraph.library.segment import segment_grid
    from pathgraph.phase.sets import phase_plane

    from planners import search as search_module

    _, search = small
    q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    path = pg.LinearPath(q0, q0 + 0.3)
    grid = segment_grid(40, [0.0])
    a = search.plane("p", 0.002, path, [0.0, 1.0], grid)
    assert search.plane("p", 0.002, path, [0.0, 1.0], grid) is a
    fresh = phase_plane(panda, path, grid=grid, margin=0.002, discretization=search.discretization)
    assert np.array_equal(a.x_adm_hi, fresh.x_adm_hi) and np.array_equal(a.x_adm_lo, fresh.x_adm_lo)
    assert search.plane("p", 0.01, path, [0.0, 1.0], grid) is not a  # another margin
    assert search.plane("p", 0.002, pg.LinearPath(q0, q0 + 0.3), [0.0, 1.0], grid) is not a  # another path
    for k in range(search_module._OWN_PLANES):
        search.plane("p", 0.002, pg.LinearPath(q0, q0 + 0.1 * (k + 1)), [0.0, 1.0], grid)
    assert search.plane("p", 0.002, path, [0.0, 1.0], grid) is not a  # dropped: only the last few are kept
    assert len(search._own_planes) <= search_module._OWN_PLANES
