"""pathgraph: kinodynamic path switching for robot manipulators.

Robot → path → projected dynamics (eq. 2) → constraints (eqs. 3-4) → reach-avoid sets (Definition 1)
→ profiles (eq. 6) → trajectories.
"""

from . import _threads  # noqa: F401  first: it sets OMP_WAIT_POLICY=passive (unless set) before pinocchio loads libgomp
from . import _blas  # noqa: F401  before numba's first kernel: its BLAS without scipy.linalg's package

from .errors import BindError, InfeasibleError, InputError, PathError, PathgraphError, RobotError
from .geometry.robot import Robot
from .geometry.path import HermitePath, LinearPath, Path, PiecewisePath, PolynomialPath, SplinePath
from .phase.dynamics import PathDynamics, path_dynamics
from .phase.constraints import CONSTRAINTS
from .phase.sets import (
    PhasePlane,
    ReachableSet,
    ReachAvoidSet,
    SpeedSet,
    forward_reachable_set,
    phase_plane,
    phase_planes,
    reach_avoid_set,
    reach_avoid_sets,
)
from .phase.profile import Profile, time_optimal_profile, velocity_profile
from .phase.trajectory import Trajectory
from .library.switching import Switch, find_switches, switching_interval
from .geometry.scene import Obstacle, Scene
from .geometry.request import MotionRequest
from .geometry.collision import make_checker
from .geometry.spheres import SphereModel
from .library.storage import StorageError
from .library.data import LibraryData
from .library.graph import QueryPrimitive, SegmentEdge, SwitchEdge
from .plans.plan import Plan, read_plan
from .plans.verify import Certificate, verify

__version__ = "0.1.0"

__all__ = [
    "PathgraphError",
    "InputError",
    "RobotError",
    "PathError",
    "InfeasibleError",
    "BindError",
    "Robot",
    "Path",
    "LinearPath",
    "PolynomialPath",
    "SplinePath",
    "HermitePath",
    "PiecewisePath",
    "PathDynamics",
    "path_dynamics",
    "CONSTRAINTS",
    "PhasePlane",
    "SpeedSet",
    "ReachAvoidSet",
    "ReachableSet",
    "phase_plane",
    "phase_planes",
    "reach_avoid_set",
    "reach_avoid_sets",
    "forward_reachable_set",
    "Profile",
    "velocity_profile",
    "time_optimal_profile",
    "Trajectory",
    "Switch",
    "find_switches",
    "switching_interval",
    "Scene",
    "Obstacle",
    "MotionRequest",
    "make_checker",
    "SphereModel",
    "StorageError",
    "LibraryData",
    "SegmentEdge",
    "SwitchEdge",
    "QueryPrimitive",
    "Library",
    "PlanView",
    "Plan",
    "read_plan",
    "Certificate",
    "verify",
]


def __getattr__(name):
    # The planning face reaches planners/, which imports this package: load it on first use only.
    if name == "Library":
        from .faces.facade import Library

        return Library
    if name == "PlanView":  # the 3-D view's page (a face: Library.view makes it)
        from .faces.view import PlanView

        return PlanView
    raise AttributeError(f"module 'pathgraph' has no attribute {name!r}")
