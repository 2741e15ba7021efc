"""The phase plane of a path: projected dynamics (eq. 2), constraints (eqs. 3-4), the compiled recursions,
reach-avoid sets (Definition 1), profiles (eq. 6), trajectories, dense limit checks, feedback and simulation."""
