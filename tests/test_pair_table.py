"""Joint-space tables of self-collision pairs (pathgraph/geometry/pair_table.py) in the spheres backend.

* which pairs get one (and the blocks proven when a table is prefilled): on the MotionBenchMaker Panda,
  link 5 against link 7, the hand and the fingers (their
  relative pose depends on q6 and q7 alone), and no pair with more joints between;
* every cell the table marks proven is free on the meshes: coal's own distance of the pair at random
  configurations inside those cells (every other joint random) is positive — and a table whose proofs ask
  for no gap (``pad`` 0, coarse cells) is caught by the same test, so the test can fail; likewise every
  cell marked in contact collides on the meshes everywhere inside it (coal's collide);
* the checker with its tables filled gives coal's verdicts on thousands of configurations, self-collision
  only and in MotionBenchMaker scenes, and skips the pairs it proved (the proven path is exercised).
"""

from __future__ import annotations

from dataclasses import replace

import coal
import numpy as np
import pinocchio as pin
import pytest

from pathgraph.geometry.collision import make_checker
from pathgraph.geometry.pair_table import pair_table, prefill
from pathgraph.geometry.problem import load_problems, mbm_robot
from pathgraph.geometry.scene import Scene


@pytest.fixture(scope="module")
def robot(mbm):
    return mbm_robot(mbm.parent)


@pytest.fixture(scope="module")
def checker(robot):
    return make_checker(robot, Scene.empty(), backend="spheres", threads=1)


def _fill(checker, robot, n=20000, seed=0):
    """Configurations spread over q6 x q7 (every other joint random), checked: the tables fill."""
    rng = np.random.default_rng(seed)
    Q = rng.uniform(robot.position_lower, robot.position_upper, (n, robot.dof))
    checker.verdicts(Q)
    return Q


def _per_pair(robot, ids, Q, ask):
    """``ask(geometry a, placement a, geometry b, placement b)`` of each pair of geometry ids at each row of Q:
    (n, len(ids)), coal on the robot's own geometry."""
    gm, model = robot.collision_model, robot.model
    data, gdata = model.createData(), pin.GeometryData(gm)
    out = []
    for q in Q:
        pin.updateGeometryPlacements(model, data, gm, gdata, q)
        out.append(
            [
                ask(
                    gm.geometryObjects[i].geometry,
                    coal.Transform3s(gdata.oMg[i]),
                    gm.geometryObjects[j].geometry,
                    coal.Transform3s(gdata.oMg[j]),
                )
                for i, j in ids
            ]
        )
    return np.array(out).reshape(len(Q), len(ids))


def _pair_distances(robot, pairs, Q):
    """coal's distance of each named link pair (geometry names) at each row of Q: (n, len(pairs))."""
    gm, req = robot.collision_model, coal.DistanceRequest()
    ids = [(gm.getGeometryId(a), gm.getGeometryId(b)) for a, b in pairs]
    return _per_pair(robot, ids, Q, lambda *g: coal.distance(*g, req, coal.DistanceResult())).astype(float)


def _cell_samples(table, t, robot, rng, n, state=1):
    """n random configurations inside cells of table t marked ``state`` (1 proven apart, 4 proven in contact),
    every other joint random."""
    lo, step, cells, off = table.lower[t], table.step[t], table.cells[t], table.offset[t]
    proven = np.flatnonzero(table.state[off : table.offset[t + 1]] == state)
    if proven.size == 0:
        return np.zeros((0, robot.dof))
    pick = rng.choice(proven, size=n)
    ia, ib = np.divmod(pick, cells[1])
    Q = rng.uniform(robot.position_lower, robot.position_upper, (n, robot.dof))
    Q[:, table.joint[t, 0]] = lo[0] + (ia + rng.random(n)) * step[0]
    if table.joint[t, 1] >= 0:
        Q[:, table.joint[t, 1]] = lo[1] + (ib + rng.random(n)) * step[1]
    return Q


def _tabled(checker):
    links = checker.model.links
    return {(links[a], links[b]): int(t) for (a, b), t in zip(checker._link_pairs, checker.pair_table.pair_table)}


def test_the_pairs_that_get_a_table(checker):
    tabled = {pair for pair, t in _tabled(checker).items() if t >= 0}
    assert tabled == {
        ("panda_link5", "panda_link7"),
        ("panda_link5", "panda_hand"),
        ("panda_link5", "panda_leftfinger"),
        ("panda_link5", "panda_rightfinger"),
    }
    table = checker.pair_table
    assert (table.joint == [5, 6]).all()  # q6 and q7
    assert np.all(table.pad > 0) and np.all(table.pad < 0.01)  # a gap of a few millimetres per cell


def _proven_cells_are_free(robot, checker, table, n=300, seed=1):
    """The smallest coal distance of each tabled pair over configurations inside its proven cells."""
    rng = np.random.default_rng(seed)
    gm = robot.collision_model
    names = {go.name.rsplit("_", 1)[0]: go.name for go in gm.geometryObjects}
    worst = {}
    for pair, t in _tabled(checker).items():
        if t < 0:
            continue
        Q = _cell_samples(table, t, robot, rng, n)
        worst[pair] = float(_pair_distances(robot, [(names[pair[0]], names[pair[1]])], Q).min())
    return worst


def _in_contact(robot, pair_rows, Q):
    """coal's collide of the link pairs' geometries at each row of Q: (n, len(pair_rows)) bools."""
    req = coal.CollisionRequest()
    return _per_pair(robot, pair_rows, Q, lambda *g: bool(coal.collide(*g, req, coal.CollisionResult()))).astype(bool)


def _contact_cells_collide(robot, checker, table, n=300, seed=2):
    """Per tabled pair, the share of configurations inside its cells marked in contact (state 4) where coal
    finds the pair's meshes colliding (every other joint random)."""
    rng = np.random.default_rng(seed)
    gm = robot.collision_model
    names = {go.name.rsplit("_", 1)[0]: go.name for go in gm.geometryObjects}
    share = {}
    for pair, t in _tabled(checker).items():
        Q = _cell_samples(table, t, robot, rng, n, state=4) if t >= 0 else np.zeros((0, robot.dof))
        if len(Q):
            rows = [(gm.getGeometryId(names[pair[0]]), gm.getGeometryId(names[pair[1]]))]
            share[pair] = float(_in_contact(robot, rows, Q).mean())
    return share


def test_every_proven_cell_is_free_on_the_meshes(robot, checker):
    _fill(checker, robot)
    shares = checker.pair_table.shares()
    assert np.all(shares[:, 1] > 0)  # cells of every table were proven
    worst = _proven_cells_are_free(robot, checker, checker.pair_table)
    assert min(worst.values()) > 0, worst


def test_every_cell_proven_in_contact_collides_on_the_meshes(robot, checker):
    """Cells whose proof found two triangles overlapping by more than the cell's gap on every axis (state 4:
    later checks answer "collision" at once) collide on the meshes everywhere inside them."""
    _fill(checker, robot)
    shares = checker.pair_table.shares()
    assert shares[:, 3].sum() > 0  # cells were proven in contact
    share = _contact_cells_collide(robot, checker, checker.pair_table)
    assert share and min(share.values()) == 1.0, share


def _gapless(robot):
    """A spheres checker whose tables have coarse cells (0.4 rad) and proofs that ask for no gap, filled by
    4,000 checks: (checker, its table)."""
    ck = make_checker(robot, Scene.empty(), backend="spheres", threads=1)
    bad = pair_table(robot, robot.spheres, ck._link_pairs, ck._kin, ck._tree, step=0.4)
    bad = replace(bad, pad=np.zeros_like(bad.pad), state=bad.state.copy())
    bad.pad.setflags(write=False)
    ck.pair_table, ck._pairs = bad, (ck._link_pairs, *bad.arrays())
    _fill(ck, robot, n=4000)
    return ck, bad


def test_a_table_proving_contact_without_a_gap_is_caught(robot):
    """A table with coarse cells whose proofs ask for no gap marks cells in contact that hold free
    configurations, and coal finds them: the test above can fail."""
    ck, bad = _gapless(robot)
    share = _contact_cells_collide(robot, ck, bad, n=400)
    assert share and min(share.values()) < 1.0, share


@pytest.mark.slow
def test_prefilled_blocks_are_free_on_the_meshes(robot, checker):
    """The blocks proven at their centres (pair_table.prefill) cover most of q6 x q7 for link 5 against link 7,
    and every configuration inside them is free on the meshes."""
    table = pair_table(robot, robot.spheres, checker._link_pairs, checker._kin, checker._tree)
    prefill(table, robot, checker._kin, checker._tree)
    t = _tabled(checker)[("panda_link5", "panda_link7")]
    shares = table.shares()
    assert shares[t, 1] > 0.5 and shares[t, 2] == 0  # proven or left for the checks, never marked unproven
    worst = _proven_cells_are_free(robot, checker, table, n=400, seed=3)
    assert min(worst.values()) > 0, worst


def test_a_table_proving_without_a_gap_is_caught(robot):
    """The same test on a table with coarse cells whose proofs ask for no gap: it marks cells proven that
    hold contacts, and coal finds them."""
    ck, bad = _gapless(robot)
    worst = _proven_cells_are_free(robot, ck, bad, n=400)
    assert min(worst.values()) <= 0, worst


@pytest.mark.parametrize("family", [None, "bookshelf_small_panda", "box_panda"])
def test_verdicts_with_filled_tables_are_coals(robot, checker, mbm, family):
    _fill(checker, robot)  # filled: most configurations meet proven cells
    scene = Scene.empty() if family is None else load_problems(mbm / family, robot.joint_names)[0].scene
    spheres = checker if family is None else make_checker(robot, scene, backend="spheres", threads=1)
    rng = np.random.default_rng(7)
    Q = rng.uniform(robot.position_lower, robot.position_upper, (3000, robot.dof))
    coal_ok = make_checker(robot, scene, backend="coal").valid_many(Q)
    assert (spheres.valid_many(Q) == coal_ok).all()
    table = spheres.pair_table  # the proven path was taken: rows in proven cells of link 5 / link 7
    t = _tabled(spheres)[("panda_link5", "panda_link7")]
    i = np.minimum(((Q[:, table.joint[t]] - table.lower[t]) / table.step[t]).astype(int), table.cells[t] - 1)
    assert np.mean(table.state[table.offset[t] + i[:, 0] * table.cells[t, 1] + i[:, 1]] == 1) > 0.03


def test_cells_where_the_trees_gave_up_go_to_coal_at_once(robot):
    """Where a check in a cell of link 5 / the hand or link 7 ends uncertain (the links close over a large area),
    the cell is marked (state 3) and later checks in it leave the pair to coal without following the trees:
    verdicts equal coal's on the first pass and on the second, and the second is not slower than the first."""
    import time

    import pathgraph as pg

    checker = make_checker(robot, Scene.empty(), backend="spheres", threads=1)
    coal_c = make_checker(robot, Scene.empty(), backend="coal")
    rng, lines = np.random.default_rng(7), []  # lines between random free configurations (some pass the wrist)
    while len(lines) < 30:
        a, b = rng.uniform(robot.position_lower, robot.position_upper, (2, robot.dof))
        if coal_c.is_valid(a) and coal_c.is_valid(b):
            lines.append(pg.LinearPath(a, b))
    Q = np.concatenate([checker._samples(line, 0.01)[1] for line in lines])
    want = coal_c.valid_many(Q)
    t = time.perf_counter()
    first = checker.valid_many(Q)
    t1 = time.perf_counter() - t
    state = checker.pair_table.state
    assert np.any(state == 3)
    t = time.perf_counter()
    second = checker.valid_many(Q)
    t2 = time.perf_counter() - t
    assert np.array_equal(first, want) and np.array_equal(second, want)
    assert 0 < want.sum() < len(want)
    verdict, _, _ = checker.verdicts(Q)
    assert np.mean(verdict == 2) > 0.005  # the marked cells' rows are coal's to decide
    assert t2 < 1.5 * t1  # (a loose bound: the second pass skips the trees in the marked cells)
