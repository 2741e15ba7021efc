"""pathgraph: kinodynamic path switching for robot manipulators.

Robot → path → projected dynamics (eq. 2) → constraints (eqs. 3-4) → reach-avoid sets (Definition 1)
→ profiles (eq. 6) → trajectories.
"""
import os as _os

# pinocchio's rneaInParallel runs on libgomp. With its default wait policy (spinning), a worker thread
# that the OS put on the caller's CPU stalls every call (~8 ms whatever the batch size; seen in about half
# of the processes on a 2-vCPU machine). Passive waiting avoids that without pinning threads to cores
# (OMP_PROC_BIND=true also cures it, but pins the main thread, and every thread and child process it
# starts, to one core). Set OMP_WAIT_POLICY yourself before importing pinocchio to choose otherwise.
_os.environ.setdefault("OMP_WAIT_POLICY", "passive")

from .errors import BindError, InfeasibleError, InputError, PathError, PathgraphError, RobotError
from .robot import Robot
from .path import HermitePath, LinearPath, Path, PiecewisePath, PolynomialPath, SplinePath
from .dynamics import PathDynamics, path_dynamics
from .constraints import CONSTRAINTS
from .sets import (PhasePlane, ReachableSet, ReachAvoidSet, SpeedSet, forward_reachable_set, phase_plane,
                   phase_planes, reach_avoid_set, reach_avoid_sets)
from .profile import Profile, time_optimal_profile, velocity_profile
from .trajectory import Trajectory
from .switching import Switch, find_switches, switching_interval
from .scene import Obstacle, Scene
from .collision import make_checker
from .storage import StorageError
from .library import LibraryData
from .plan import Plan
from .verify import Certificate, verify

__version__ = "0.1.0"

__all__ = [
    "PathgraphError", "InputError", "RobotError", "PathError", "InfeasibleError", "BindError",
    "Robot", "Path", "LinearPath", "PolynomialPath", "SplinePath", "HermitePath", "PiecewisePath",
    "PathDynamics", "path_dynamics", "CONSTRAINTS",
    "PhasePlane", "SpeedSet", "ReachAvoidSet", "ReachableSet", "phase_plane", "phase_planes",
    "reach_avoid_set", "reach_avoid_sets", "forward_reachable_set",
    "Profile", "velocity_profile", "time_optimal_profile", "Trajectory",
    "Switch", "find_switches", "switching_interval", "Scene", "Obstacle", "make_checker",
    "StorageError", "LibraryData", "Library", "Plan", "Certificate", "verify",
]


def __getattr__(name):
    # The planning face reaches planners/, which imports this package: load it on first use only.
    if name == "Library":
        from .facade import Library
        return Library
    raise AttributeError(f"module 'pathgraph' has no attribute {name!r}")
