"""Scenes: MotionBenchMaker planning scenes, pathgraph's own format, digests and every bad input."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path as FsPath

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from pathgraph.errors import InputError
from pathgraph.geometry.scene import Obstacle, Scene, quaternion_matrix

from conftest import require_mbm  # noqa: E402  (shared/ beside the checkout)

FAMILIES = {"table_pick_panda": 12, "box_panda": 7, "bookshelf_small_panda": 7}  # obstacles per scene


def scene_files(family: str) -> list[FsPath]:
    """A MotionBenchMaker family's scene files; the calling test skips when the shared data is absent."""
    return sorted((require_mbm() / family).glob("scene*.yaml"))


# --------------------------------------------------------------------------- MotionBenchMaker
@pytest.fixture(scope="module")
def all_scenes() -> dict[str, list[Scene]]:
    return {fam: [Scene.from_file(f) for f in scene_files(fam)] for fam in FAMILIES}


def test_every_motionbenchmaker_scene_parses(all_scenes):
    assert sum(len(v) for v in all_scenes.values()) == 300
    for family, scenes in all_scenes.items():
        assert len(scenes) == 100, family
        for scene in scenes:
            assert len(scene) == FAMILIES[family], (family, scene.source)
            kinds = {o.kind for o in scene}
            assert kinds <= {"box", "cylinder"} and "box" in kinds
            for o in scene:
                assert np.linalg.norm(o.position) < 3.0  # within reach of the base
                assert math.isclose(np.linalg.norm(o.orientation), 1.0, abs_tol=1e-12)
                if o.kind == "box":
                    assert len(o.dims) == 3 and 0 < min(o.dims) and max(o.dims) <= 2.5
                else:  # cans: [height, radius]
                    height, radius = o.dims
                    assert 0.05 <= height <= 0.5 and 0 < radius <= 0.1, o


def test_family_specific_obstacles(all_scenes):
    names = {fam: set(scenes[0].names) for fam, scenes in all_scenes.items()}
    assert {"table_top", "table_leg_left_back"} <= names["table_pick_panda"]
    assert {"base", "side_back", "side_cap", "side_front", "side_left", "side_right"} <= names["box_panda"]
    assert "shelf_bottom" in names["bookshelf_small_panda"]
    s = all_scenes["table_pick_panda"][0]  # scene0001, checked by hand
    can = s["Can1"]
    assert can.kind == "cylinder" and can.dims == (0.12, 0.03)
    assert can.position == (0.308907161037877, 0.8398608492910964, 0.2984669621486253)
    assert s["table_top"].dims == (1.2, 2.0, 0.04)


def test_digest_stable_across_reloads_and_distinct(all_scenes):
    digests = [s.digest() for scenes in all_scenes.values() for s in scenes]
    assert len(set(digests)) == 300
    assert all(len(d) == 64 and int(d, 16) >= 0 for d in digests)
    for fam in FAMILIES:
        f = scene_files(fam)[3]
        assert Scene.from_file(f).digest() == Scene.from_file(f).digest() == all_scenes[fam][3].digest()
        assert Scene.from_file(f) == all_scenes[fam][3]


def test_digest_ignores_order_and_formatting(tmp_path):
    src = scene_files("box_panda")[0]
    scene = Scene.from_file(src)
    doc = yaml.safe_load(src.read_text())
    doc["world"]["collision_objects"].reverse()  # other order, other layout, JSON
    for o in doc["world"]["collision_objects"]:
        o.update(dict(reversed(list(o.items()))))
    reformatted = tmp_path / "reformatted.yaml"
    reformatted.write_text("# a comment\n" + yaml.safe_dump(doc, default_flow_style=False, indent=4))
    as_json = tmp_path / "scene.json"
    as_json.write_text(json.dumps(doc, indent=3))
    for other in (Scene.from_file(reformatted), Scene.from_file(as_json), Scene(reversed(scene.obstacles))):
        assert other.digest() == scene.digest() and other == scene
    # own format, JSON and YAML
    for name in ("own.json", "own.yaml"):
        scene.to_file(tmp_path / name)
        assert Scene.from_file(tmp_path / name).digest() == scene.digest()


def test_digest_changes_with_content():
    a = Scene([Obstacle("b", "box", [0.1, 0.2, 0.3], [0.5, 0.0, 0.2])])
    variants = [
        Scene([Obstacle("c", "box", [0.1, 0.2, 0.3], [0.5, 0.0, 0.2])]),
        Scene([Obstacle("b", "box", [0.1, 0.2, 0.31], [0.5, 0.0, 0.2])]),
        Scene([Obstacle("b", "box", [0.1, 0.2, 0.3], [0.5, 0.0, 0.2 + 1e-12])]),
        Scene([Obstacle("b", "box", [0.1, 0.2, 0.3], [0.5, 0.0, 0.2], [0, 0, 0.1, 1])]),
        a.with_obstacles(Obstacle("s", "sphere", [0.1], [1, 1, 1])),
        Scene.empty(),
    ]
    assert len({v.digest() for v in variants} | {a.digest()}) == len(variants) + 1
    # q and -q are one rotation: same obstacle, same digest
    q = [0.1, -0.2, 0.3, 0.9]
    assert Obstacle("b", "box", [1, 1, 1], [0, 0, 0], q) == Obstacle("b", "box", [1, 1, 1], [0, 0, 0], [-c for c in q])


# --------------------------------------------------------------------------- own format
def test_own_format_round_trip(tmp_path):
    scene = Scene.from_file(scene_files("table_pick_panda")[7])
    d = scene.to_dict()
    assert set(d) == {"obstacles"} and len(d["obstacles"]) == 12
    assert set(d["obstacles"][0]) == {"name", "type", "size", "position", "orientation"}
    back = Scene.from_dict(d)
    assert back == scene and back.to_dict() == d and back.names == scene.names
    assert Scene.from_dict(json.loads(json.dumps(d))).to_dict() == d
    for name in ("s.json", "s.yaml", "s.yml"):
        scene.to_file(tmp_path / name)
        assert Scene.from_file(tmp_path / name).to_dict() == d
    assert pickle.loads(pickle.dumps(scene)) == scene
    assert Scene.from_dict(Scene.empty().to_dict()) == Scene.empty() and len(Scene.empty()) == 0


def test_own_format_defaults_and_normalisation():
    s = Scene.from_dict(
        {
            "obstacles": [
                {"name": "a", "type": "Box", "size": [1, 2, 3], "position": [0, 0, 0]},
                {"name": "b", "type": "sphere", "size": [0.5], "position": [1, 2, 3], "orientation": [0, 0, 2, 0]},
                {"name": "c", "type": "cylinder", "size": ["0.2", "1e-2"], "position": [0, 0, 0]},  # YAML-1.1 strings
            ]
        }
    )
    assert s["a"].kind == "box" and s["a"].orientation == (0.0, 0.0, 0.0, 1.0)
    assert s["b"].orientation == (0.0, 0.0, 1.0, 0.0)
    assert s["c"].dims == (0.2, 0.01)
    assert "a" in s and "z" not in s and len(s) == 3
    with pytest.raises(InputError, match="no obstacle 'z'"):
        s["z"]
    assert s.without("a").names == ("b", "c")


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(sorted(["box", "cylinder", "sphere"])),
            st.lists(st.floats(0.001, 5.0), min_size=3, max_size=3),
            st.lists(st.floats(-3, 3), min_size=3, max_size=3),
            st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: sum(c * c for c in q) > 1e-6),
        ),
        max_size=6,
    )
)
def test_round_trip_property(items):
    n = {"box": 3, "cylinder": 2, "sphere": 1}
    scene = Scene(Obstacle(f"o{i}", k, d[: n[k]], p, q) for i, (k, d, p, q) in enumerate(items))
    back = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert back == scene and back.to_dict() == scene.to_dict()
    assert Scene(reversed(scene.obstacles)).digest() == scene.digest()


def test_quaternion_matrix_matches_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    for q in rng.normal(size=(20, 4)):
        q /= np.linalg.norm(q)
        assert np.allclose(quaternion_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)


def test_one_canonical_sign_for_scenes_and_poses():
    from pathgraph.geometry.ik import Pose
    from pathgraph.geometry.scene import canonical_quaternion, canonical_sign

    assert canonical_sign((0.0, -0.0, -0.6, -0.8)) == (0.0, 0.0, 0.6, 0.8)  # w < 0: flipped
    assert canonical_sign((-0.6, 0.0, 0.0, 0.8)) == (-0.6, 0.0, 0.0, 0.8)  # w > 0: kept
    assert canonical_sign((0.0, -1.0, 0.0, 0.0)) == (0.0, 1.0, 0.0, 0.0)  # w = 0: next is x, then y
    assert all(str(v) != "-0.0" for v in canonical_sign((-0.0, -1.0, -0.0, 0.0)))
    rng = np.random.default_rng(5)
    for q in rng.normal(size=(50, 4)):
        c = canonical_quaternion(tuple(q), "q")
        assert c == canonical_quaternion(tuple(-q), "q") == canonical_quaternion(c, "q")  # q ~ -q, idempotent
        # an obstacle and a pose given q and -q agree on the rotation's one sign
        ob = Obstacle("o", "sphere", [0.1], [0, 0, 0], tuple(-q))
        pose = Pose(None, [0, 0, 0], -q)
        assert ob.orientation == c and Pose(None, [0, 0, 0], q) == pose
        np.testing.assert_allclose(canonical_sign(pose.quaternion), c, atol=1e-15)
    for bad in (
        lambda: canonical_quaternion((0.0, 0.0, 0.0, 0.0), "thing orientation"),
        lambda: Pose(None, [0, 0, 0], [0, 0, 0, 0]),
    ):
        with pytest.raises(InputError, match=r"(thing orientation|pose quaternion) must be non-zero"):
            bad()


# --------------------------------------------------------------------------- MoveIt variants
def test_moveit_object_pose_and_multi_primitive(tmp_path):
    doc = {
        "world": {
            "collision_objects": [
                {
                    "id": "shelf",
                    "pose": {
                        "position": [1.0, 0.0, 0.0],
                        "orientation": [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)],
                    },
                    "primitives": [{"type": "box", "dimensions": [0.1, 0.2, 0.3]}, {"type": 2, "dimensions": [0.05]}],
                    "primitive_poses": [
                        {"position": [0.5, 0.0, 0.0], "orientation": [0, 0, 0, 1]},
                        {"position": [0.0, 0.0, 0.2]},
                    ],
                }
            ]
        }
    }
    s = Scene.from_dict(doc)
    assert s.names == ("shelf/0", "shelf/1")
    assert np.allclose(s["shelf/0"].position, [1.0, 0.5, 0.0])  # rotated 90° about z, then moved
    assert np.allclose(s["shelf/0"].rotation @ [1, 0, 0], [0, 1, 0])
    assert s["shelf/1"].kind == "sphere" and np.allclose(s["shelf/1"].position, [1.0, 0.0, 0.2])


def test_moveit_virtual_joint_moves_obstacles_into_base_frame():
    doc = {
        "robot_state": {
            "multi_dof_joint_state": {
                "joint_names": ["virtual_joint"],
                "transforms": [{"translation": [0.0, 0.0, 0.5], "rotation": [0, 0, 0, 1]}],
            }
        },
        "world": {
            "collision_objects": [
                {
                    "id": "ball",
                    "primitives": [{"type": "sphere", "dimensions": [0.1]}],
                    "primitive_poses": [{"position": [0.4, 0.0, 0.5], "orientation": [0, 0, 0, 1]}],
                }
            ]
        },
    }
    assert np.allclose(Scene.from_dict(doc)["ball"].position, [0.4, 0.0, 0.0])


# --------------------------------------------------------------------------- bad inputs (table-driven)
def _moveit(obj: dict) -> dict:
    base = {
        "id": "Thing",
        "primitives": [{"type": "box", "dimensions": [0.1, 0.2, 0.3]}],
        "primitive_poses": [{"position": [0.5, 0.0, 0.2], "orientation": [0, 0, 0, 1]}],
    }
    base.update(obj)
    return {"world": {"collision_objects": [base]}}


def _own(**fields) -> dict:
    base = {"name": "crate", "type": "box", "size": [0.1, 0.2, 0.3], "position": [0.5, 0.0, 0.2]}
    base.update(fields)
    return {"obstacles": [{k: v for k, v in base.items() if v is not ...}]}


NAN, INF = float("nan"), float("inf")
BAD = [
    # (id, file name, content: str written verbatim or dict dumped as YAML/JSON, message fragments)
    ("empty", "e.yaml", "", ["is empty"]),
    ("malformed-yaml", "m.yaml", "world: {collision_objects: [unclosed\n", ["malformed YAML", "line"]),
    ("malformed-json", "m.json", '{"obstacles": [', ["malformed JSON", "line 1"]),
    ("not-a-mapping", "l.yaml", "- 1\n- 2\n", ["expected a mapping"]),
    ("neither-format", "n.yaml", "foo: 1\n", ["neither 'obstacles'", "foo"]),
    (
        "moveit-cone",
        "c.yaml",
        _moveit({"primitives": [{"type": "cone", "dimensions": [0.1, 0.1]}]}),
        ["'Thing'", "unknown primitive type 'cone'"],
    ),
    (
        "moveit-type-code",
        "c.yaml",
        _moveit({"primitives": [{"type": 4, "dimensions": [0.1, 0.1]}]}),
        ["'Thing'", "unknown primitive type 4"],
    ),
    (
        "moveit-box-2-dims",
        "b.yaml",
        _moveit({"primitives": [{"type": "box", "dimensions": [0.1, 0.2]}]}),
        ["'Thing'", "box needs 3 dimensions [x, y, z], got 2"],
    ),
    (
        "moveit-cylinder-3-dims",
        "b.yaml",
        _moveit({"primitives": [{"type": "cylinder", "dimensions": [0.1, 0.2, 0.3]}]}),
        ["'Thing'", "cylinder needs 2 dimensions [height, radius], got 3"],
    ),
    (
        "moveit-sphere-no-dims",
        "b.yaml",
        _moveit({"primitives": [{"type": "sphere"}]}),
        ["'Thing'", "missing 'dimensions'"],
    ),
    (
        "moveit-negative-dim",
        "b.yaml",
        _moveit({"primitives": [{"type": "sphere", "dimensions": [-0.1]}]}),
        ["'Thing'", "must be positive"],
    ),
    (
        "moveit-text-dim",
        "b.yaml",
        _moveit({"primitives": [{"type": "box", "dimensions": [0.1, "abc", 0.3]}]}),
        ["'Thing'", "dimensions[1] must be a number, got 'abc'"],
    ),
    (
        "moveit-nan-position",
        "p.yaml",
        _moveit({"primitive_poses": [{"position": [0.5, NAN, 0.2]}]}),
        ["'Thing'", "position[1] must be finite"],
    ),
    (
        "moveit-inf-orientation",
        "p.yaml",
        _moveit({"primitive_poses": [{"position": [0, 0, 0], "orientation": [0, 0, INF, 1]}]}),
        ["'Thing'", "orientation[2] must be finite"],
    ),
    (
        "moveit-zero-quaternion",
        "p.yaml",
        _moveit({"primitive_poses": [{"position": [0, 0, 0], "orientation": [0, 0, 0, 0]}]}),
        ["'Thing'", "non-zero quaternion"],
    ),
    (
        "moveit-short-position",
        "p.yaml",
        _moveit({"primitive_poses": [{"position": [0, 0]}]}),
        ["'Thing'", "position must have 3 entries, got 2"],
    ),
    (
        "moveit-pose-count",
        "p.yaml",
        _moveit({"primitive_poses": []}),
        ["'Thing'", "1 primitives but 0 primitive_poses"],
    ),
    ("moveit-no-poses", "p.yaml", _moveit({"primitive_poses": None}), ["'Thing'", "missing 'primitive_poses'"]),
    ("moveit-no-id", "i.yaml", _moveit({"id": None}), ["collision object #0 has no 'id'"]),
    ("moveit-mesh", "x.yaml", _moveit({"meshes": [{"vertices": []}]}), ["'Thing'", "meshes are not supported"]),
    ("moveit-remove", "x.yaml", _moveit({"operation": "REMOVE"}), ["'Thing'", "operation 'REMOVE'"]),
    (
        "moveit-no-primitives",
        "x.yaml",
        _moveit({"primitives": [], "primitive_poses": []}),
        ["'Thing'", "no primitives"],
    ),
    (
        "moveit-duplicate-id",
        "d.yaml",
        {"world": {"collision_objects": _moveit({})["world"]["collision_objects"] * 2}},
        ["duplicate obstacle name 'Thing'"],
    ),
    (
        "moveit-bool-number",
        "b.yaml",
        _moveit({"primitives": [{"type": "sphere", "dimensions": [True]}]}),
        ["'Thing'", "must be a number, got True"],
    ),
    ("own-unknown-key", "o.json", _own(sizes=[1, 1, 1]), ["'crate'", "unknown key(s) ['sizes']"]),
    ("own-missing-size", "o.json", _own(size=...), ["'crate'", "missing 'size'"]),
    ("own-missing-name", "o.json", _own(name=...), ["obstacle #0", "missing 'name'"]),
    ("own-pyramid", "o.yaml", _own(type="pyramid"), ["'crate'", "unknown primitive type 'pyramid'"]),
    ("own-sphere-dims", "o.yaml", _own(type="sphere"), ["'crate'", "sphere needs 1 dimension [radius], got 3"]),
    ("own-position-2", "o.json", _own(position=[1, 2]), ["'crate'", "position must have 3 entries, got 2"]),
    ("own-nan-orientation", "o.yaml", _own(orientation=[0, 0, NAN, 1]), ["'crate'", "orientation[2] must be finite"]),
    ("own-not-list", "o.json", {"obstacles": {"name": "x"}}, ["'obstacles' must be a list"]),
    ("own-item-not-mapping", "o.json", {"obstacles": [3]}, ["obstacle #0 must be a mapping"]),
    ("own-extra-top-key", "o.json", {"obstacles": [], "robot": "panda"}, ["unknown top-level key(s) ['robot']"]),
    ("own-duplicate-name", "o.json", {"obstacles": _own()["obstacles"] * 2}, ["duplicate obstacle name 'crate'"]),
    ("own-name-not-string", "o.json", _own(name=5), ["obstacle name must be a non-empty string"]),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_scene_file(tmp_path, case):
    _, fname, content, fragments = case
    path = tmp_path / fname
    if isinstance(content, str):
        path.write_text(content)
    elif fname.endswith(".json"):
        path.write_text(json.dumps(content))
    else:
        path.write_text(yaml.safe_dump(content))
    with pytest.raises(InputError) as info:
        Scene.from_file(path)
    assert type(info.value) is InputError
    msg = str(info.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_missing_file_and_bad_path(tmp_path):
    with pytest.raises(InputError, match="scene file not found: .*nope.yaml"):
        Scene.from_file(tmp_path / "nope.yaml")
    with pytest.raises(InputError, match="not a file"):
        Scene.from_file(tmp_path)
    with pytest.raises(InputError, match="must be a file path"):
        Scene.from_file(42)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("a", "cone", [1, 1]), "unknown primitive type 'cone'"),
        (("a", ["box"], [1, 1, 1]), "unknown primitive type ['box']"),
        (("a", "box", 1.0), "dimensions must be a list"),
        (("a", "box", [1, 0, 1]), "must be positive"),
        (("a", "box", [1, 1, 1], [0, 0, INF]), "position[2] must be finite"),
        (("a", "box", [1, 1, 1], [0, 0, 0], [0, 0, 0, 0]), "non-zero quaternion"),
        (("a", "box", [1, 1, 1], [0, 0, 0], [0, 0, 1]), "orientation must have 4 entries"),
        (("", "box", [1, 1, 1]), "non-empty string"),
    ],
)
def test_obstacle_validation(args, fragment):
    with pytest.raises(InputError) as info:
        Obstacle(*args)
    assert fragment in str(info.value)


def test_scene_is_immutable():
    s = Scene([Obstacle("a", "sphere", [0.1])])
    with pytest.raises(AttributeError):
        s.source = "x"
    with pytest.raises(Exception):
        s["a"].dims = (1.0,)
    with pytest.raises(InputError, match="duplicate obstacle name 'a'"):
        s.with_obstacles(Obstacle("a", "sphere", [0.2]))
    with pytest.raises(InputError, match="holds Obstacle objects"):
        Scene([{"name": "a"}])


def test_scene_files_are_written_atomically_with_the_umask(tmp_path):
    import os

    scene = Scene([Obstacle("crate", "box", (0.2, 0.2, 0.2), (0.45, -0.35, 0.3))])
    old = os.umask(0o022)
    try:
        for name in ("s.json", "s.yaml"):
            scene.to_file(tmp_path / name)
            assert os.stat(tmp_path / name).st_mode & 0o777 == 0o644
            assert Scene.from_file(str(tmp_path / name)).digest() == scene.digest()
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json", "s.yaml"]  # no temporary file left
    with pytest.raises(InputError, match="does not exist"):
        scene.to_file(tmp_path / "missing" / "s.json")


def test_digest_is_pinned():
    """Libraries store their scenes' digests and compare them on resume: a digest computed by an older
    pathgraph must stay valid (value computed by the code that built the cached benchmark libraries)."""
    scene = Scene.from_dict(
        {
            "obstacles": [
                {
                    "name": "shelf",
                    "type": "box",
                    "size": [0.4, 0.8, 0.02],
                    "position": [0.6, 0.0, 0.5],
                    "orientation": [0, 0, 0, 1],
                },
                {"name": "ball", "type": "sphere", "size": [0.05], "position": [0.5, 0.1, 0.56]},
            ]
        }
    )
    assert scene.digest() == "c063b4491f9b29a3404753cfcd1e56085b670cecc10c80430da4ed7e86d11e20"
