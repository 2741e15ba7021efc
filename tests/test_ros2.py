"""ROS 2 out (pathgraph/plans/ros2.py): ``plan --ros2`` writes a trajectory_msgs/msg/JointTrajectory as
``ros2 topic echo`` prints it, ``plan --bag`` a rosbag2 (sqlite3) with it on /joint_trajectory. Both read back
with rosbags' ROS 2 message types (its own CDR and bag reader, not pathgraph's code) and compared with the
plan's samples."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import yaml

import pathgraph as pg
from pathgraph.faces import cli
from pathgraph.plans import ros2

START = "-0.3,-0.785,0,-2.356,0,1.571,0.785"
GOAL = "-0.45,1.0,0.19,-0.86,-0.38,2.0,-0.19"
FIELDS = ("positions", "velocities", "accelerations", "effort")


@pytest.fixture(scope="module")
def written(small_library, tmp_path_factory):
    """The folder of one ``pathgraph plan ... --out --ros2 --bag``."""
    folder = tmp_path_factory.mktemp("out")
    args = ["plan", "--library", small_library, "--start", START, "--goal", GOAL, "--out", str(folder / "plan.json")]
    args += ["--ros2", str(folder / "plan.yaml"), "--bag", str(folder / "bag")]
    code = cli.main(args)
    assert code == cli.EXIT_OK
    return folder


@pytest.fixture(scope="module")
def store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _samples(folder) -> dict:
    """The plan's samples as its JSON has them (float time_from_start)."""
    doc = json.loads((folder / "plan.json").read_text())
    out = {k: np.array([p[k] for p in doc["points"]]) for k in FIELDS}
    out["t"] = np.array([p["time_from_start"] for p in doc["points"]])
    out["joint_names"] = doc["joint_names"]
    return out


def _message(store, doc: dict):
    """A rosbags JointTrajectory built field by field from a ``ros2 topic echo`` dict (a key too many or too
    few is a TypeError)."""
    T = store.types
    header = doc["header"]
    return T["trajectory_msgs/msg/JointTrajectory"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](**header["stamp"]), frame_id=header["frame_id"]
        ),
        joint_names=doc["joint_names"],
        points=[
            T["trajectory_msgs/msg/JointTrajectoryPoint"](
                **{k: np.asarray(p[k], dtype=np.float64) for k in FIELDS},
                time_from_start=T["builtin_interfaces/msg/Duration"](**p["time_from_start"]),
            )
            for p in doc["points"]
        ],
    )


def _compare(msg, samples) -> None:
    assert list(msg.joint_names) == samples["joint_names"] == [f"panda_joint{k}" for k in range(1, 8)]
    assert msg.header.frame_id == "panda_link0" and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
    assert len(msg.points) == len(samples["t"])
    for k, point in enumerate(msg.points):
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(point, name), samples[name][k])  # exact: no rounding
        t = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
        assert abs(t - samples["t"][k]) <= 1e-9 and 0 <= point.time_from_start.nanosec < 1_000_000_000


@pytest.mark.slow
def test_the_yaml_is_a_joint_trajectory_as_ros2_topic_echo_prints_it(written, store):
    text = (written / "plan.yaml").read_text()
    doc = yaml.safe_load(text)  # one YAML document
    assert list(doc) == ["header", "joint_names", "points"]
    assert list(doc["header"]) == ["stamp", "frame_id"] and list(doc["header"]["stamp"]) == ["sec", "nanosec"]
    assert list(doc["points"][0]) == [*FIELDS, "time_from_start"]
    assert list(doc["points"][-1]["time_from_start"]) == ["sec", "nanosec"]
    assert text.startswith("header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: panda_link0\njoint_names:\n- ")
    msg = _message(store, doc)  # rosbags' own ROS 2 types take it field for field
    again = store.deserialize_cdr(store.serialize_cdr(msg, ros2.MSGTYPE), ros2.MSGTYPE)
    _compare(again, _samples(written))
    T = store.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    assert [f for f in T.__dataclass_fields__ if not f.startswith("__")] == [*FIELDS, "time_from_start"]


def test_the_bag_holds_the_trajectory_on_joint_trajectory(written, store):
    from rosbags.rosbag2 import Reader

    bag = written / "bag"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "sqlite3" and meta["version"] == ros2.BAG_VERSION
    assert [f.suffix for f in bag.iterdir() if f.name != "metadata.yaml"] == [".db3"]
    assert not [f for f in written.iterdir() if f.name.startswith(".pathgraph-")]  # the temporary folder is gone
    with Reader(bag) as reader:
        assert [(c.topic, c.msgtype) for c in reader.connections] == [(ros2.TOPIC, ros2.MSGTYPE)]
        messages = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()]
    assert len(messages) == 1
    _compare(messages[0], _samples(written))


def test_the_plan_json_keeps_float_times(written):
    points = json.loads((written / "plan.json").read_text())["points"]
    assert all(isinstance(p["time_from_start"], float) for p in points) and points[1]["time_from_start"] > 0


def test_durations_round_to_the_nanosecond():
    assert ros2.ros_duration(0.0) == {"sec": 0, "nanosec": 0}
    assert ros2.ros_duration(1.5) == {"sec": 1, "nanosec": 500_000_000}
    assert ros2.ros_duration(2.0 - 1e-12) == {"sec": 2, "nanosec": 0}  # carried, never nanosec = 10⁹
    assert ros2.ros_duration(0.01) == {"sec": 0, "nanosec": 10_000_000}


def test_a_bag_folder_that_exists_is_refused(small_library, written, tmp_path, capsys):
    (tmp_path / "bag").mkdir()
    args = ["plan", "--library", small_library, "--start", START, "--goal", GOAL, "--bag", str(tmp_path / "bag")]
    assert cli.main([*args, "--ros2", str(tmp_path / "p.yaml")]) == cli.EXIT_INPUT
    out, err = capsys.readouterr()
    assert out == "" and err == f"pathgraph: --bag {tmp_path / 'bag'} exists (a bag is written to a new folder)\n"
    assert sorted(os.listdir(tmp_path)) == ["bag"] and not os.listdir(tmp_path / "bag")  # nothing planned or written
    with pytest.raises(pg.InputError, match="exists"):
        ros2.write_bag(str(written / "plan.json"), tmp_path / "bag")
    with pytest.raises(pg.InputError, match="does not exist"):
        ros2.write_bag(str(written / "plan.json"), tmp_path / "no" / "bag")


def test_a_plan_file_converts_too(written, tmp_path, store):
    ros2.write_yaml(str(written / "plan.json"), tmp_path / "p.yaml", frame_id="panda_link0")
    assert (tmp_path / "p.yaml").read_text() == (written / "plan.yaml").read_text()
    with pytest.raises(pg.InputError, match="not a pathgraph plan"):
        ros2.joint_trajectory({"points": []})
