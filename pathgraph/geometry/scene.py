"""Scenes: immutable sets of primitive obstacles (boxes, cylinders, spheres) in the robot base frame.

Two file formats are read by :meth:`Scene.from_file` (JSON or YAML, chosen by content, not by suffix):

1. **MoveIt planning scenes** as MotionBenchMaker writes them (``sceneNNNN.yaml``). Obstacles are the
   ``world.collision_objects``; each object has ``id``, ``primitives`` (``type`` box / cylinder / sphere,
   or MoveIt's integer codes 1 / 3 / 2, with ``dimensions``) and one ``primitive_poses`` entry per
   primitive (``position: [x, y, z]``, ``orientation: [x, y, z, w]``). If the object has a ``pose`` of its
   own, its primitive poses are relative to it (newer MoveIt); if ``robot_state.multi_dof_joint_state``
   gives the virtual joint's transform (world -> robot base), obstacles are re-expressed in the base
   frame (it is the identity in every MotionBenchMaker file). ``header.frame_id`` is not interpreted:
   poses are taken in the planning (world) frame. The scene's ``allowed_collision_matrix`` is ignored:
   self-collision filtering comes from the robot's SRDF (see :mod:`pathgraph.geometry.collision`). Meshes and
   planes are rejected (InputError); objects with an ``operation`` other than ADD are rejected.
   An object with one primitive becomes an obstacle named by its ``id``; an object with k > 1 primitives
   becomes obstacles ``id/0`` ... ``id/(k-1)``.

2. **pathgraph's own format** (what :meth:`Scene.to_dict` writes and :meth:`Scene.to_file` saves)::

       {"obstacles": [
           {"name": "table", "type": "box", "size": [1.2, 2.0, 0.04],
            "position": [0.5, 0.0, -0.02], "orientation": [0, 0, 0, 1]},
           {"name": "can", "type": "cylinder", "size": [0.12, 0.03], "position": [0.4, 0.2, 0.06]},
           {"name": "ball", "type": "sphere", "size": [0.05], "position": [0.3, -0.2, 0.4]}
       ]}

   ``size`` follows MoveIt: box ``[x, y, z]`` full edge lengths (m); cylinder ``[height, radius]`` (the
   cylinder's axis is its local z, centred on ``position``); sphere ``[radius]``. ``orientation`` is a
   quaternion ``[x, y, z, w]`` (optional, default identity; it is normalised). ``name`` must be unique.
   Unknown keys are rejected, so a typo never passes silently.

Every problem (missing file, malformed JSON/YAML, unknown primitive type, wrong number of dimensions,
non-positive or non-finite numbers, zero quaternion, duplicate names) raises :class:`InputError` with a
message naming the file and the object.

Equality and :meth:`Scene.digest` treat a scene as a *set*: they do not depend on the order of the
obstacles, nor on the file format or its formatting (key order, spacing, comments, JSON vs YAML, MoveIt
vs own format) — only on the obstacles' names, kinds, dimensions and poses (exact float values; a
quaternion q and -q are the same rotation and are stored in one canonical sign).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path as _FsPath
from typing import Iterable, Iterator

import numpy as np

from pathgraph._validate import finite_number
from pathgraph.bounds import check_obstacles
from pathgraph._files import atomic_write
from pathgraph.errors import InputError

__all__ = ["Obstacle", "Scene", "KINDS"]

#: Obstacle kinds and the number of dimensions each takes.
KINDS = {"box": 3, "cylinder": 2, "sphere": 1}
_DIMS_DOC = {"box": "[x, y, z]", "cylinder": "[height, radius]", "sphere": "[radius]"}
# MoveIt's shape_msgs/SolidPrimitive type codes
_MOVEIT_TYPES = {1: "box", 2: "sphere", 3: "cylinder", 4: "cone"}
_OWN_KEYS = {"name", "type", "size", "position", "orientation"}
_EPS = np.finfo(float).eps


def _vector(value, n: int | None, what: str) -> tuple[float, ...]:
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        raise InputError(f"{what} must be a list of {n if n is not None else ''} numbers, got {value!r}")
    items = list(value)
    if n is not None and len(items) != n:
        raise InputError(f"{what} must have {n} entries, got {len(items)}: {items!r}")
    return tuple(finite_number(v, f"{what}[{i}]") for i, v in enumerate(items))


def check_quaternion_norm(norm: float, q, what: str) -> float:
    """``norm`` (= |q|), or an InputError naming ``what`` if q is zero (|q| <= 1e-12 cannot be normalised)."""
    if not norm > 1e-12:
        raise InputError(f"{what} must be non-zero (any non-zero quaternion [x, y, z, w] is normalised), got {list(q)}")
    return norm


def canonical_sign(q) -> tuple[float, ...]:
    """q [x, y, z, w] as a tuple in the sign that names its rotation (q and -q are one rotation): the first
    non-zero of (w, x, y, z) made positive, -0.0 made 0.0. The one rule for scenes and poses."""
    x, y, z, w = (float(c) for c in q)
    for c in (w, x, y, z):
        if c != 0.0:
            if c < 0.0:
                return (-x + 0.0, -y + 0.0, -z + 0.0, -w + 0.0)  # + 0.0 turns -0.0 into 0.0
            break
    return (x + 0.0, y + 0.0, z + 0.0, w + 0.0)


def canonical_quaternion(q: tuple[float, ...], what: str) -> tuple[float, ...]:
    """q normalised (left unchanged if already unit to rounding, so this is idempotent), sign canonical."""
    norm = check_quaternion_norm(math.sqrt(sum(c * c for c in q)), q, what)
    if abs(norm - 1.0) > 8 * _EPS:
        q = tuple(c / norm for c in q)
    return canonical_sign(q)


def quaternion_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion [x, y, z, w]."""
    return quaternion_matrices(np.asarray(q, dtype=float).reshape(1, 4))[0]


def quaternion_matrices(Q: np.ndarray) -> np.ndarray:
    """Rotation matrices (m, 3, 3) of unit quaternions (m, 4) [x, y, z, w]."""
    x, y, z, w = np.asarray(Q, dtype=float).reshape(-1, 4).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _quat_mul(a, b) -> tuple[float, ...]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


@dataclass(frozen=True)
class Obstacle:
    """One primitive obstacle, posed in the robot base frame.

    Attributes
    ----------
    name : str
        Unique within its scene.
    kind : str
        ``"box"``, ``"cylinder"`` or ``"sphere"``.
    dims : tuple of float
        box: (x, y, z) full edge lengths; cylinder: (height, radius) as MoveIt writes it (axis = local z);
        sphere: (radius,). Metres, all > 0.
    position : tuple of 3 floats
        Centre of the primitive.
    orientation : tuple of 4 floats
        Unit quaternion (x, y, z, w); normalised on construction, sign made canonical (q ~ -q).
    """

    name: str
    kind: str
    dims: tuple
    position: tuple = (0.0, 0.0, 0.0)
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"obstacle name must be a non-empty string, got {self.name!r}")
        what = f"obstacle {self.name!r}"
        kind = self.kind.lower() if isinstance(self.kind, str) else None
        if kind not in KINDS:
            raise InputError(f"{what}: unknown primitive type {self.kind!r} (expected one of {', '.join(KINDS)})")
        n = KINDS[kind]
        if isinstance(self.dims, (str, bytes)) or not hasattr(self.dims, "__len__"):
            raise InputError(f"{what}: {kind} dimensions must be a list {_DIMS_DOC[kind]}, got {self.dims!r}")
        if len(self.dims) != n:
            raise InputError(
                f"{what}: a {kind} needs {n} dimension{'s' if n > 1 else ''} "
                f"{_DIMS_DOC[kind]}, got {len(self.dims)}: {list(self.dims)!r}"
            )
        dims = _vector(self.dims, n, f"{what}: {kind} dimensions")
        if any(d <= 0 for d in dims):
            raise InputError(f"{what}: {kind} dimensions {_DIMS_DOC[kind]} must be positive, got {list(dims)}")
        position = _vector(self.position, 3, f"{what}: position")
        orientation = canonical_quaternion(_vector(self.orientation, 4, f"{what}: orientation"), f"{what}: orientation")
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "position", tuple(p + 0.0 for p in position))
        object.__setattr__(self, "orientation", orientation)

    @property
    def rotation(self) -> np.ndarray:
        """Rotation matrix (3, 3) of the obstacle's frame in the base frame."""
        return quaternion_matrix(self.orientation)

    @property
    def transform(self) -> np.ndarray:
        """Homogeneous transform (4, 4) base <- obstacle."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    def moved(self, position=None, orientation=None, name: str | None = None) -> "Obstacle":
        """A copy with another pose (and/or name)."""
        return Obstacle(
            self.name if name is None else name,
            self.kind,
            self.dims,
            self.position if position is None else position,
            self.orientation if orientation is None else orientation,
        )

    def to_dict(self) -> dict:
        """The obstacle in pathgraph's own format."""
        return {
            "name": self.name,
            "type": self.kind,
            "size": list(self.dims),
            "position": list(self.position),
            "orientation": list(self.orientation),
        }

    def _key(self) -> tuple:
        return (self.name, self.kind, self.dims, self.position, self.orientation)


class Scene:
    """An immutable set of obstacles in the robot base frame.

    ``Scene(obstacles)`` takes :class:`Obstacle` objects with unique names. ``len(scene)``, iteration
    (in the given order), ``scene[name]`` and ``name in scene`` work as expected. Equality, hashing and
    :meth:`digest` ignore the order of the obstacles.
    """

    __slots__ = ("_obstacles", "_by_name", "_digest", "source")

    def __init__(self, obstacles: Iterable[Obstacle] = (), *, source: str | None = None):
        obs = tuple(obstacles)
        check_obstacles(len(obs))
        by_name = {}
        for o in obs:
            if not isinstance(o, Obstacle):
                raise InputError(f"a scene holds Obstacle objects, got {type(o).__name__}")
            if o.name in by_name:
                raise InputError(f"duplicate obstacle name {o.name!r}")
            by_name[o.name] = o
        object.__setattr__(self, "_obstacles", obs)
        object.__setattr__(self, "_by_name", by_name)
        object.__setattr__(self, "_digest", None)
        object.__setattr__(self, "source", source)

    def __setattr__(self, key, value):
        raise AttributeError("Scene is immutable")

    def __getstate__(self):
        return {"obstacles": self._obstacles, "source": self.source}

    def __setstate__(self, state):
        Scene.__init__(self, state["obstacles"], source=state["source"])

    # ----------------------------------------------------------------- construction
    @classmethod
    def empty(cls) -> "Scene":
        """A scene with no obstacles."""
        return cls(())

    @classmethod
    def of(cls, value) -> "Scene":
        """``value`` as a Scene: a Scene itself, a parsed document (dict), a file path, or None (empty)."""
        if value is None:
            return cls.empty()
        if isinstance(value, Scene):
            return value
        if isinstance(value, dict):
            return cls.from_dict(value)
        return cls.from_file(value)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "Scene":
        """Read a MoveIt planning-scene YAML (MotionBenchMaker) or a scene in pathgraph's own format."""
        text = read_text_file(path, "scene")
        data = _load_text(text, str(path), json_first=_FsPath(path).suffix.lower() == ".json")
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data, *, source: str | None = None) -> "Scene":
        """A scene from a parsed document: own format ``{"obstacles": [...]}`` or a MoveIt planning scene."""
        where = f"scene {source}" if source else "scene"
        if not isinstance(data, dict):
            raise InputError(
                f"{where}: expected a mapping with 'obstacles' (pathgraph format) or 'world' "
                f"(MoveIt planning scene), got {type(data).__name__}"
            )
        if "obstacles" in data:
            obstacles = _parse_own(data, where)
        elif "world" in data:
            obstacles = _parse_moveit(data, where)
        else:
            raise InputError(
                f"{where}: neither 'obstacles' (pathgraph format) nor 'world' (MoveIt planning "
                f"scene) found; top-level keys are {sorted(map(str, data))}"
            )
        try:
            return cls(obstacles, source=source)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None

    # ----------------------------------------------------------------- output
    def to_dict(self) -> dict:
        """The scene in pathgraph's own format (``Scene.from_dict(s.to_dict()) == s``, digest included)."""
        return {"obstacles": [o.to_dict() for o in self._obstacles]}

    def to_file(self, path: str | os.PathLike) -> None:
        """Write the scene in pathgraph's own format: YAML if ``path`` ends in .yaml/.yml, else JSON; atomically,
        with the permissions the umask gives (pathgraph/_files.py)."""
        p = _FsPath(path)
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml

            text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
        else:
            text = json.dumps(self.to_dict(), indent=1)
        try:
            atomic_write(p, text)
        except OSError as exc:
            raise InputError(f"cannot write scene file {path}: {exc}") from None

    def digest(self) -> str:
        """SHA-256 (hex) of the content: sorted obstacles (names, kinds, dims, exact poses).

        Independent of obstacle order, file format and formatting; changes with any name, size or pose.
        """
        if self._digest is None:
            records = sorted(o._key() for o in self._obstacles)
            # "pathgraph.scene/1" is a format tag, not a module path: stored digests depend on it
            blob = json.dumps(["pathgraph.scene/1", [list(r) for r in records]], separators=(",", ":"))
            object.__setattr__(self, "_digest", hashlib.sha256(blob.encode()).hexdigest())
        return self._digest

    # ----------------------------------------------------------------- container protocol
    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return self._obstacles

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self._obstacles)

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Every obstacle's rotation (m, 3, 3) (``o.rotation``, from its quaternion) and position (m, 3), in
        order: one vectorised pass, what a checker's build places its obstacles with."""
        m = len(self._obstacles)
        R = quaternion_matrices(np.array([o.orientation for o in self._obstacles], dtype=float).reshape(m, 4))
        return R, np.array([o.position for o in self._obstacles], dtype=float).reshape(m, 3)

    def with_obstacles(self, *obstacles: Obstacle) -> "Scene":
        """A new scene with these obstacles added."""
        return Scene(self._obstacles + tuple(obstacles))

    def without(self, *names: str) -> "Scene":
        """A new scene without the named obstacles."""
        missing = [n for n in names if n not in self._by_name]
        if missing:
            raise InputError(f"scene has no obstacle {missing[0]!r}")
        return Scene(o for o in self._obstacles if o.name not in names)

    def __len__(self) -> int:
        return len(self._obstacles)

    def __iter__(self) -> Iterator[Obstacle]:
        return iter(self._obstacles)

    def __contains__(self, name) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> Obstacle:
        try:
            return self._by_name[name]
        except (KeyError, TypeError):
            raise InputError(f"scene has no obstacle {name!r}") from None

    def __eq__(self, other) -> bool:
        if not isinstance(other, Scene):
            return NotImplemented
        return self.digest() == other.digest()

    def __hash__(self) -> int:
        return hash(self.digest())

    def __repr__(self) -> str:
        kinds = {}
        for o in self._obstacles:
            kinds[o.kind] = kinds.get(o.kind, 0) + 1
        detail = ", ".join(f"{n} {k}{'es' if k == 'box' and n > 1 else 's' if n > 1 else ''}" for k, n in kinds.items())
        return f"Scene({len(self)} obstacles{': ' + detail if detail else ''}, digest={self.digest()[:12]})"


# --------------------------------------------------------------------------- parsing
def _load_text(text: str, source: str, json_first: bool):
    if not text.strip():
        raise InputError(f"scene file {source} is empty")
    if json_first:
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(
                f"scene file {source}: malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
            ) from None
    try:
        import yaml  # noqa: F401  (is PyYAML installed? JSON only otherwise)
    except ImportError:  # pragma: no cover - a dependency
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"scene file {source}: not JSON ({exc.msg}) and PyYAML is not installed") from None
    return parse_yaml(text, f"scene file {source}")


def read_text_file(path, what: str) -> str:
    """The UTF-8 text of the file ``path``; an InputError saying what is wrong (named as ``what``) if none."""
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"{what} path must be a file path, got {path!r}")
    p = _FsPath(path)
    if not p.is_file():
        raise InputError(f"{what} file not found: {path}" if not p.exists() else f"{what} path is not a file: {path}")
    try:
        return p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read {what} file {path}: {exc}") from None


def parse_yaml(text: str, label: str):
    """YAML text parsed safely; an InputError naming ``label``, the line and the column if it is malformed."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        return yaml.load(text, Loader=loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(f"{label}: malformed YAML{at}: {problem}") from None


def _parse_own(data: dict, where: str) -> list[Obstacle]:
    extra = set(map(str, data)) - {"obstacles"}
    if extra:
        raise InputError(f"{where}: unknown top-level key(s) {sorted(extra)} (pathgraph format has only 'obstacles')")
    items = data["obstacles"]
    if items is None:
        items = []
    if not isinstance(items, list):
        raise InputError(f"{where}: 'obstacles' must be a list, got {type(items).__name__}")
    check_obstacles(len(items), where)
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise InputError(f"{where}: obstacle #{i} must be a mapping, got {item!r}")
        label = f"{where}: obstacle #{i}" + (f" {item['name']!r}" if isinstance(item.get("name"), str) else "")
        unknown = set(map(str, item)) - _OWN_KEYS
        if unknown:
            raise InputError(f"{label}: unknown key(s) {sorted(unknown)} (allowed: {sorted(_OWN_KEYS)})")
        for key in ("name", "type", "size", "position"):
            if key not in item:
                raise InputError(f"{label}: missing '{key}'")
        try:
            out.append(
                Obstacle(
                    item["name"],
                    item["type"],
                    item["size"],
                    item["position"],
                    item.get("orientation", (0.0, 0.0, 0.0, 1.0)),
                )
            )
        except InputError as exc:
            raise InputError(f"{label}: {_strip_obstacle_prefix(str(exc))}") from None
    return out


def _strip_obstacle_prefix(msg: str) -> str:
    return re.sub(r"^obstacle '[^']*': ", "", msg)


def _get(d: dict, key: str, label: str, kind: type | tuple, default=...):
    if key not in d or d[key] is None:
        if default is ...:
            raise InputError(f"{label}: missing '{key}'")
        return default
    v = d[key]
    if not isinstance(v, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise InputError(f"{label}: '{key}' must be a {names}, got {type(v).__name__}")
    return v


def _pose(d, label: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if not isinstance(d, dict):
        raise InputError(f"{label} must be a mapping with position and orientation, got {d!r}")
    pos = _vector(_get(d, "position", label, (list, tuple)), 3, f"{label} position")
    quat = _vector(_get(d, "orientation", label, (list, tuple), (0.0, 0.0, 0.0, 1.0)), 4, f"{label} orientation")
    return pos, canonical_quaternion(quat, f"{label} orientation")


def _compose(parent, child):
    """Pose parent * child, poses as (position, quaternion)."""
    (p1, q1), (p2, q2) = parent, child
    p = np.asarray(p1) + quaternion_matrix(q1) @ np.asarray(p2)
    return tuple(float(v) for v in p), canonical_quaternion(_quat_mul(q1, q2), "composed orientation")


def _base_from_world(data: dict, where: str):
    """Pose base <- world from the virtual joint of robot_state, or None when it is the identity/absent."""
    rs = data.get("robot_state")
    if not isinstance(rs, dict):
        return None
    mdof = rs.get("multi_dof_joint_state")
    if not isinstance(mdof, dict):
        return None
    tfs = mdof.get("transforms") or []
    if not isinstance(tfs, list) or len(tfs) == 0:
        return None
    if len(tfs) != 1:
        raise InputError(
            f"{where}: robot_state.multi_dof_joint_state has {len(tfs)} transforms; only a single "
            f"virtual joint (world -> robot base) is supported"
        )
    label = f"{where}: robot_state.multi_dof_joint_state.transforms[0]"
    tf = tfs[0]
    if not isinstance(tf, dict):
        raise InputError(f"{label} must be a mapping with translation and rotation")
    t = _vector(tf.get("translation", (0, 0, 0)), 3, f"{label} translation")
    r = canonical_quaternion(_vector(tf.get("rotation", (0, 0, 0, 1)), 4, f"{label} rotation"), f"{label} rotation")
    if t == (0.0, 0.0, 0.0) and r == (0.0, 0.0, 0.0, 1.0):
        return None
    rinv = (-r[0], -r[1], -r[2], r[3])
    tinv = -(quaternion_matrix(rinv) @ np.asarray(t))
    return tuple(float(v) for v in tinv), canonical_quaternion(rinv, f"{label} rotation")


def _parse_moveit(data: dict, where: str) -> list[Obstacle]:
    world = data["world"]
    if world is None:
        return []
    if not isinstance(world, dict):
        raise InputError(f"{where}: 'world' must be a mapping, got {type(world).__name__}")
    objects = world.get("collision_objects") or []
    if not isinstance(objects, list):
        raise InputError(f"{where}: world.collision_objects must be a list, got {type(objects).__name__}")
    check_obstacles(len(objects), where)
    base = _base_from_world(data, where)
    out = []
    for i, obj in enumerate(objects):
        if not isinstance(obj, dict):
            raise InputError(f"{where}: collision object #{i} must be a mapping, got {obj!r}")
        oid = obj.get("id")
        if not isinstance(oid, str) or not oid:
            raise InputError(f"{where}: collision object #{i} has no 'id' (a non-empty string)")
        label = f"{where}: object {oid!r}"
        op = obj.get("operation")
        if op not in (None, 0, "0", "ADD", "add", b"\x00"):
            raise InputError(f"{label}: operation {op!r} is not supported (only ADD)")
        for unsupported in ("meshes", "planes"):
            if obj.get(unsupported):
                raise InputError(f"{label}: {unsupported} are not supported (only box, cylinder and sphere primitives)")
        prims = _get(obj, "primitives", label, list, [])
        poses = _get(obj, "primitive_poses", label, list, None)
        obj_pose = _pose(obj["pose"], f"{label} pose") if obj.get("pose") is not None else None
        if poses is None:
            if prims and obj_pose is None:
                raise InputError(f"{label}: missing 'primitive_poses'")
            poses = [None] * len(prims)
        if len(poses) != len(prims):
            raise InputError(f"{label}: {len(prims)} primitives but {len(poses)} primitive_poses")
        if not prims:
            raise InputError(f"{label}: no primitives (an object needs at least one box, cylinder or sphere)")
        for k, (prim, pose) in enumerate(zip(prims, poses)):
            plabel = f"{label} primitive {k}"
            if not isinstance(prim, dict):
                raise InputError(f"{plabel} must be a mapping with type and dimensions, got {prim!r}")
            ptype = prim.get("type")
            if isinstance(ptype, int) and not isinstance(ptype, bool):
                ptype = _MOVEIT_TYPES.get(ptype, ptype)
            if not isinstance(ptype, str) or ptype.lower() not in KINDS:
                raise InputError(
                    f"{plabel}: unknown primitive type {prim.get('type')!r} (expected box, cylinder or sphere)"
                )
            if "dimensions" not in prim:
                raise InputError(f"{plabel}: missing 'dimensions'")
            if pose is None:
                p = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
            else:
                p = _pose(pose, f"{plabel} pose")
            if obj_pose is not None:
                p = _compose(obj_pose, p)
            if base is not None:
                p = _compose(base, p)
            name = oid if len(prims) == 1 else f"{oid}/{k}"
            try:
                out.append(Obstacle(name, ptype.lower(), prim["dimensions"], p[0], p[1]))
            except InputError as exc:
                raise InputError(f"{plabel}: {_strip_obstacle_prefix(str(exc))}") from None
    return out
