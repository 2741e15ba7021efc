"""The Robot is pinocchio's Model, not its Data: immutable, safe to call from several threads at once (each
thread computes in Data of its own), and the same after pickling (the service's planning processes and the
library builders' workers receive it pickled)."""

from __future__ import annotations

import pickle
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import pathgraph as pg

N_THREADS = 6
ROWS = 40  # >= the batch from which rnea runs in parallel (ModelPool), so both of its branches are exercised


def _states(robot: pg.Robot, seed: int, rows: int = ROWS):
    rng = np.random.default_rng(seed)
    lo, hi = robot.position_lower, robot.position_upper
    q = lo + (hi - lo) * rng.random((rows, robot.dof))
    v = rng.normal(0.0, 1.0, (rows, robot.dof))
    a = rng.normal(0.0, 1.0, (rows, robot.dof))
    return q, v, a


def _helpers(robot: pg.Robot, q, v, a) -> dict[str, np.ndarray]:
    """Everything the robot computes in its pinocchio Data, over rows q, v, a."""
    return {
        "frame_position": robot.frame_position(q),
        "hand_position": robot.frame_position(q, "panda_hand") if robot.name == "panda" else robot.frame_position(q),
        "frame_velocity": robot.frame_velocity(q, v),
        "rnea": robot.rnea(q, v, a),
        "rnea_free": robot.rnea(q, v, a, gravity=False),
        "rnea_row": robot.rnea(q[:1], v[:1], a[:1]),  # one row: the serial branch
        "rnea_rows": robot.rnea(q[:5], v[:5], a[:5], gravity=False),
    }


def _assert_same(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_concurrent_calls_give_the_serial_results(name, robots):
    robot = robots[name]
    states = [_states(robot, seed) for seed in range(2 * N_THREADS)]
    serial = [_helpers(robot, *s) for s in states]
    start = threading.Barrier(N_THREADS)

    def work(i: int):
        start.wait()  # all threads in the robot's helpers at once
        out = []
        for _ in range(5):  # over and over, interleaved with the other threads' configurations
            out.append([(k, _helpers(robot, *states[k])) for k in (i, i + N_THREADS)])
        return out

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # threads switch between any two pinocchio calls: a shared Data would show
    try:
        with ThreadPoolExecutor(N_THREADS) as ex:
            results = list(ex.map(work, range(N_THREADS)))
    finally:
        sys.setswitchinterval(interval)
    for rounds in results:
        for round_ in rounds:
            for k, got in round_:
                _assert_same(got, serial[k])


def test_each_thread_has_data_of_its_own(panda):
    seen = []

    def record():
        panda.frame_position(np.zeros(panda.dof))
        seen.append((panda._scratch.data, panda._scratch.free_data))

    threads = [threading.Thread(target=record) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    record()
    datas = [d for pair in seen for d in pair]
    assert len({id(d) for d in datas}) == len(datas) == 8


@pytest.mark.parametrize("name", ["panda", "ur5", "planar_2link"])
def test_a_pickled_robot_gives_the_same_results(name, robots):
    robot = robots[name]
    q, v, a = _states(robot, seed=3)
    if name == "planar_2link":
        q = np.clip(q, -np.pi, np.pi)
    want = {
        "frame_position": robot.frame_position(q),
        "frame_velocity": robot.frame_velocity(q, v),
        "rnea": robot.rnea(q, v, a),
        "rnea_free": robot.rnea(q, v, a, gravity=False),
        "rnea_row": robot.rnea(q[:1], v[:1], a[:1]),
    }
    clone = pickle.loads(pickle.dumps(robot))
    assert clone is not robot
    assert clone.identity() == robot.identity()
    assert clone.limit_params() == robot.limit_params()
    got = {
        "frame_position": clone.frame_position(q),
        "frame_velocity": clone.frame_velocity(q, v),
        "rnea": clone.rnea(q, v, a),
        "rnea_free": clone.rnea(q, v, a, gravity=False),
        "rnea_row": clone.rnea(q[:1], v[:1], a[:1]),
    }
    _assert_same(got, want)
    assert clone._scratch is not robot._scratch and clone._free is not robot._free
    with pytest.raises(AttributeError, match="immutable"):
        clone.name = "other"  # the copy is immutable too


def test_the_robot_is_immutable(panda):
    for attr, value in [
        ("torque_limit", np.ones(panda.dof)),
        ("velocity_limit", np.ones(panda.dof)),
        ("model", None),
        ("name", "other"),
        ("ee_frame", "panda_hand"),
        ("torque_symmetric", False),
        ("anything_new", 1),
    ]:
        with pytest.raises(AttributeError, match="immutable"):
            setattr(panda, attr, value)
    with pytest.raises(AttributeError, match="immutable"):
        del panda.name
    with pytest.raises(ValueError):
        panda.torque_limit[0] = 1.0  # the arrays are read-only
    assert panda.name == "panda" and panda.torque_symmetric
    slower = panda.with_limits(velocity_limit=0.5 * panda.velocity_limit)  # the way to other limits
    np.testing.assert_array_equal(slower.velocity_limit, 0.5 * panda.velocity_limit)
    assert slower.model is panda.model and slower.identity() != panda.identity()
    with pytest.raises(AttributeError, match="immutable"):
        slower.velocity_limit = panda.velocity_limit


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_an_example_robot_is_the_one_its_loader_builds(name):
    """``Robot.from_example`` builds the model and collision geometry of example-robot-data's loader itself,
    without the visual meshes (robot.py ``_example_models``): the same joints, inertias, limits, collision
    objects (meshes, placements, parents) and collision pairs as the loader's own robot."""
    import example_robot_data as erd
    import pinocchio as pin

    from pathgraph.geometry.robot import _example_models

    loader = erd.ROBOTS[name]()
    model, collision, srdf, urdf, model_path = _example_models(erd.ROBOTS[name])
    want, want_geom = loader.robot.model, loader.robot.collision_model
    assert (urdf, srdf, model_path) == (loader.df_path, loader.srdf_path, loader.model_path)
    assert list(model.names) == list(want.names) and model.nq == want.nq
    assert [f.name for f in model.frames] == [f.name for f in want.frames]
    for a, b in zip(model.inertias, want.inertias):
        assert a == b
    for field in ("lowerPositionLimit", "upperPositionLimit", "velocityLimit", "effortLimit", "rotorInertia"):
        np.testing.assert_array_equal(getattr(model, field), getattr(want, field), err_msg=field)
    assert collision.ngeoms == want_geom.ngeoms and collision.ngeoms > 0
    for a, b in zip(collision.geometryObjects, want_geom.geometryObjects):
        assert (a.name, a.parentJoint, a.parentFrame, a.meshPath) == (b.name, b.parentJoint, b.parentFrame, b.meshPath)
        assert a.placement == b.placement
        np.testing.assert_array_equal(a.meshScale, b.meshScale)
    pairs = lambda g: [(p.first, p.second) for p in g.collisionPairs]  # noqa: E731
    assert pairs(collision) == pairs(want_geom) and len(pairs(collision)) > 0
    assert pin.WITH_COLLISION
