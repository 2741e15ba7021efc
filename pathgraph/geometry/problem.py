"""Planning problems: a scene, a start and a goal configuration (MotionBenchMaker / MoveIt files).

A MotionBenchMaker problem is a pair of files in one family folder (``box_panda/``, ...):

* ``sceneNNNN.yaml``: a MoveIt planning scene, read by :meth:`pathgraph.Scene.from_file`;
* ``requestNNNN.yaml``: a MoveIt motion plan request, read by
  :meth:`pathgraph.geometry.request.MotionRequest.from_moveit` (the rules of ``pathgraph plan --request``).
  The start is ``start_state.joint_state`` (parallel lists ``name`` and ``position``; joints not in
  ``joint_names``, such as the Panda's fingers, are ignored); the goal is
  ``goal_constraints[0].joint_constraints`` (one ``{joint_name, position}`` entry per joint; tolerances
  accepted). The planner id and the time budget of the request are not used here.

Every problem with a file (missing, unreadable, malformed YAML, a missing key, a joint missing or given
twice, a non-numeric position) raises :class:`~pathgraph.errors.InputError` naming the file and the entry.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path as _FsPath
from typing import Sequence

import numpy as np

from pathgraph._validate import finite_array, positive_int
from pathgraph.errors import InputError
from pathgraph.geometry.robot import Robot
from pathgraph.geometry.request import MotionRequest
from pathgraph.geometry.scene import Scene

__all__ = ["Problem", "load_problems", "mbm_robot", "read_request"]

_REQUEST = re.compile(r"^request(\d+)\.ya?ml$")


@dataclass(frozen=True, eq=False)
class Problem:
    """A named planning problem: reach ``goal`` from ``start`` (joint vectors, rad) among ``scene``.

    ``start`` and ``goal`` are stored as read-only float copies. Two problems are equal when their names,
    scenes and configurations are.
    """

    name: str
    scene: Scene
    start: np.ndarray
    goal: np.ndarray

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"problem name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.scene, Scene):
            raise InputError(f"problem {self.name!r}: scene must be a pathgraph Scene, got {type(self.scene).__name__}")
        start = finite_array(self.start, f"problem {self.name!r}: start", ndim=1).copy()
        goal = finite_array(self.goal, f"problem {self.name!r}: goal", shape=start.shape).copy()
        start.flags.writeable = False
        goal.flags.writeable = False
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)

    @classmethod
    def from_files(
        cls,
        scene_path: str | os.PathLike,
        request_path: str | os.PathLike,
        joint_names: Sequence[str],
        name: str | None = None,
    ) -> "Problem":
        """The problem of a MoveIt scene file and request file; configurations ordered as ``joint_names``.

        ``name`` defaults to ``<folder>/<NNNN>`` for ``requestNNNN.yaml`` (else ``<folder>/<stem>``).
        """
        start, goal = read_request(request_path, joint_names)
        scene = Scene.from_file(scene_path)
        if name is None:
            p = _FsPath(request_path)
            m = _REQUEST.match(p.name)
            name = f"{p.parent.name}/{m.group(1) if m else p.stem}"
        return cls(name, scene, start, goal)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Problem):
            return NotImplemented
        return (
            self.name == other.name
            and self.scene == other.scene
            and np.array_equal(self.start, other.start)
            and np.array_equal(self.goal, other.goal)
        )

    def __hash__(self) -> int:
        return hash((self.name, self.scene.digest(), self.start.tobytes(), self.goal.tobytes()))

    def __repr__(self) -> str:
        return f"Problem({self.name!r}, {len(self.scene)} obstacles, dof={self.start.size})"


# --------------------------------------------------------------------------- request files
def _joint_names(joint_names) -> list[str]:
    if isinstance(joint_names, (str, bytes)) or not hasattr(joint_names, "__iter__"):
        raise InputError(f"joint_names must be a list of joint names, got {joint_names!r}")
    names = list(joint_names)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise InputError(f"joint_names must be a non-empty list of non-empty strings, got {names!r}")
    if len(set(names)) != len(names):
        raise InputError(f"joint_names lists a joint twice: {names!r}")
    return names


def read_request(path: str | os.PathLike, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(start, goal) of a MoveIt motion plan request file, ordered as ``joint_names``: the joint start and
    joint goal :class:`~pathgraph.geometry.request.MotionRequest` reads (see module doc)."""
    names = _joint_names(joint_names)
    return MotionRequest.from_moveit(path).joint_ends(names)


# --------------------------------------------------------------------------- families, robot
def load_problems(family_dir: str | os.PathLike, joint_names: Sequence[str], limit: int | None = None) -> list[Problem]:
    """Every ``requestNNNN.yaml`` of ``family_dir`` with its ``sceneNNNN.yaml``, sorted by NNNN
    (the first ``limit`` of them if given)."""
    if not isinstance(family_dir, (str, os.PathLike)):
        raise InputError(f"family_dir must be a folder path, got {family_dir!r}")
    d = _FsPath(family_dir)
    if not d.is_dir():
        raise InputError(
            f"problem folder not found: {family_dir}"
            if not d.exists()
            else f"problem folder is not a folder: {family_dir}"
        )
    if limit is not None:
        limit = positive_int(limit, "limit")
    names = _joint_names(joint_names)
    found = sorted((int(m.group(1)), p) for p in d.iterdir() if (m := _REQUEST.match(p.name)))
    if not found:
        raise InputError(f"problem folder {family_dir} holds no requestNNNN.yaml files")
    numbers = [k for k, _ in found]
    if len(set(numbers)) != len(numbers):
        raise InputError(f"problem folder {family_dir} holds two request files with the same number")
    problems = []
    for k, req in found[:limit]:
        digits = _REQUEST.match(req.name).group(1)
        scene = d / f"scene{digits}{req.suffix}"
        if not scene.is_file():
            raise InputError(f"request file {req} has no scene file {scene.name} beside it")
        problems.append(Problem.from_files(scene, req, names, name=f"{d.name}/{digits}"))
    return problems


def mbm_robot(root: str | os.PathLike) -> Robot:
    """The MotionBenchMaker Panda (7 arm joints, fingers fixed, collision meshes, SRDF) from the dataset
    folder ``root`` (``root/robots/panda/panda.urdf`` + ``panda.srdf``; ``root`` may also be that
    ``robots/panda`` folder itself)."""
    if not isinstance(root, (str, os.PathLike)):
        raise InputError(f"root must be a folder path, got {root!r}")
    r = _FsPath(root)
    d = r if (r / "panda.urdf").is_file() else r / "robots" / "panda"
    urdf, srdf = d / "panda.urdf", d / "panda.srdf"
    for f in (urdf, srdf):
        if not f.is_file():
            raise InputError(
                f"MotionBenchMaker robot file not found: {f} (root {root} should hold "
                f"robots/panda/panda.urdf and panda.srdf)"
            )
    return Robot.from_urdf(urdf, srdf=srdf, package_dirs=[d])
