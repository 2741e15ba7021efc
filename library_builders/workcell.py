"""Roadmap vertices for a workcell: where example tasks say the work is, and the space around it.

A robot-level roadmap spreads its vertices uniformly over joint space; in a cluttered cell the goals lie
in narrow regions (inside a box, between shelf boards) that a uniform roadmap of a few thousand vertices
does not reach. Given example tasks (start/goal configurations) and instances of the cell, the vertices
are, in this order (the order in which the builder gives them edges):

1. the tasks' ends themselves;
   then the waypoints of each task's solution in its instance (experience: OMPL RRTConnect, simplified,
   seeded; consecutive waypoints joined by roadmap edges, ``EXPERIENCE_STEP`` rad apart at most);
2. their joint-space neighbourhoods: Gaussian perturbations of each end (``NEIGHBOURHOOD_SIGMA`` rad);
3. the task region: end-effector poses drawn in the box spanned by the tasks' end-effector positions
   (grown by ``REGION_PAD`` m) with the orientation of a random task end perturbed by
   ``ORIENTATION_SIGMA`` rad, solved by IK from random seeds (other arm postures than the examples'),
   each with its way out: the tool drawn back along its approach axis (planners.attach.APPROACH),
   joined to it by a roadmap edge — goals in boxes and shelves are entered and left that way;
4. uniform configurations, for the rest of the space.

Every vertex is valid in at least one instance of the cell (a :class:`~pathgraph.geometry.collision.SceneSetChecker`).
All draws come from one local generator seeded by the build seed: the same inputs give the same vertices.
"""

from __future__ import annotations

import numpy as np

from pathgraph.errors import InputError

from planners.attach import approach_configurations
from .roadmap import sample_configurations

NEIGHBOURHOOD_SIGMA = 0.15  # rad, joint-space spread around a task end
REGION_PAD = 0.03  # m, added around the box of the tasks' end-effector positions
ORIENTATION_SIGMA = 0.15  # rad, rotation noise of task-region poses
EXPERIENCE_STEP = 1.0  # rad (Euclidean), longest roadmap edge along a task's solution
EXPERIENCE_TIME = 2.0  # s, RRTConnect time limit per task (reproducible while it finds a path)
SHORTCUT_ROUNDS = 100  # random shortcutting rounds per task solution (planners.rrt.shortcut)
#: Shares of the vertices (after the task ends themselves) by kind; the rest are uniform.
SHARES = {"neighbourhood": 0.2, "region": 0.35}


def _rotation(rng: np.random.Generator, sigma: float) -> np.ndarray:
    import pinocchio as pin

    return pin.exp3(rng.normal(0.0, sigma, 3))


def experience(robot, scenes, ends: np.ndarray, resolution: float, seed: int, backend: str = "coal"):
    """Waypoints (n_k, dof) of each task's solution, one task at a time (a generator: the caller stops
    when its vertex budget is spent): task k in scene k when there are as many scenes as tasks, else in the
    first scene where both its ends are valid; RRTConnect (seeded, ``EXPERIENCE_TIME``) without OMPL's
    clock-bound simplifier, then :func:`shortcut`; densified to ``EXPERIENCE_STEP``. Reproducible as long as
    RRTConnect finds its path within its time limit (a task it does not solve adds nothing)."""
    from pathgraph.geometry.collision import make_checker
    from pathgraph.errors import InfeasibleError

    from planners.rrt import rrt_connect, shortcut

    tasks = ends.reshape(-1, 2, robot.dof)
    checkers = [make_checker(robot, s, backend) for s in scenes] or [make_checker(robot, None, backend)]
    for k, (a, b) in enumerate(tasks):
        pool = [checkers[k]] if len(checkers) == len(tasks) else checkers
        c = next((c for c in pool if c.is_valid(a) and c.is_valid(b)), None)
        if c is None or np.max(np.abs(a - b)) <= 1e-9:
            continue
        try:
            w = rrt_connect(
                robot,
                c,
                a,
                b,
                time_limit=EXPERIENCE_TIME,
                resolution=resolution,
                simplify=False,
                seed=int(seed) * 1000 + k,
            )
        except InfeasibleError:
            continue
        w = shortcut(w, c, resolution, np.random.default_rng([int(seed), k]), SHORTCUT_ROUNDS)
        dense = [w[0]]
        for x, y in zip(w[:-1], w[1:]):
            m = int(np.ceil(np.linalg.norm(y - x) / EXPERIENCE_STEP))
            dense.extend(x + (y - x) * t for t in np.arange(1, m + 1) / m)
        yield np.array(dense)


def task_region_vertices(
    robot, checker, ends: np.ndarray, count: int, seed: int, scenes=(), resolution: float = 0.02, backend: str = "coal"
) -> tuple[np.ndarray, dict, np.ndarray]:
    """``count`` vertices for a workcell with task ends ``ends`` (2m, dof: start, goal, start, ...), valid
    in some instance (``checker.valid_many`` / ``is_valid``); (vertices, how many of each kind, edges
    (e, 2) that join consecutive waypoints of the tasks' solutions)."""
    import pinocchio as pin

    from pathgraph.geometry.ik import Pose, frame_pose, solve_ik
    from pathgraph.errors import InfeasibleError

    rng = np.random.default_rng([int(seed), 0x70617468])
    lo, hi = robot.position_lower, robot.position_upper
    uniq = []
    for q in ends:  # the ends, without repeats (starts are often shared)
        if not any(np.max(np.abs(q - u)) <= 1e-9 for u in uniq):
            uniq.append(q)
    out = [np.array(uniq)[:count]]
    counts = {"task": len(out[0])}
    # 1b. experience: the tasks' solutions, their waypoints as vertices and consecutive ones as edges
    verts = list(out[0])
    edges = []

    def index(q) -> int:
        for i, u in enumerate(verts):
            if np.max(np.abs(q - u)) <= 1e-9:
                return i
        verts.append(q)
        return len(verts) - 1

    n_exp = 0
    for w in experience(robot, scenes, ends, resolution, seed, backend):
        if len(verts) + len(w) > count // 2:
            break
        ids = [index(q) for q in w]
        edges += [(min(i, j), max(i, j)) for i, j in zip(ids[:-1], ids[1:]) if i != j]
        n_exp += 1
    out = [np.array(verts)]
    counts["experience"] = len(verts) - counts["task"]
    counts["experience_paths"] = n_exp
    n_left = count - len(verts)
    # 2. neighbourhoods
    n_nb = int(SHARES["neighbourhood"] * n_left)
    nb: list[np.ndarray] = []
    for _ in range(50):
        if len(nb) >= n_nb:
            break
        base = np.array(uniq)[rng.integers(0, len(uniq), 2 * (n_nb - len(nb)))]
        Q = np.clip(base + rng.normal(0.0, NEIGHBOURHOOD_SIGMA, base.shape), lo, hi)
        nb.extend(Q[checker.valid_many(Q)])
    out.append(np.array(nb[:n_nb]).reshape(-1, robot.dof))
    counts["neighbourhood"] = len(out[-1])
    # 3. the task region by IK
    n_region = int(SHARES["region"] * n_left)
    poses = [frame_pose(robot, q) for q in uniq]
    P = np.array([p.position for p in poses])
    box_lo, box_hi = P.min(0) - REGION_PAD, P.max(0) + REGION_PAD
    region: list[np.ndarray] = []
    for attempt in range(4 * n_region):
        if len(region) >= n_region:
            break
        ref = poses[int(rng.integers(len(poses)))].to_se3()
        target = pin.SE3(ref.rotation @ _rotation(rng, ORIENTATION_SIGMA), rng.uniform(box_lo, box_hi))
        try:
            q = solve_ik(
                robot,
                Pose.from_se3(target, robot.ee_frame),
                n_seeds=4,
                checker=checker,
                rng_seed=int(rng.integers(2**31)),
            )
        except InfeasibleError:
            continue
        chain = [q] + approach_configurations(robot, q, checker, resolution)  # and the way out
        base = len(verts) + len(region)
        region.extend(chain)
        edges += [(base + a, base + a + 1) for a in range(len(chain) - 1)]
    region = region[: max(0, count - len(verts))]
    edges = [(i, j) for i, j in edges if j < len(verts) + len(region)]
    out.append(np.array(region).reshape(-1, robot.dof))
    counts["region"] = len(region)
    # 4. uniform
    n_uniform = count - sum(len(x) for x in out)
    if n_uniform > 0:
        out.append(sample_configurations(lo, hi, n_uniform, checker.valid_many, int(rng.integers(2**31))))
    counts["uniform"] = max(0, n_uniform)
    V = np.concatenate(out)
    if len(V) < 2:
        raise InputError("a workcell roadmap needs at least 2 vertices")
    return V, counts, np.array(sorted(set(edges)), dtype=np.int64).reshape(-1, 2)
