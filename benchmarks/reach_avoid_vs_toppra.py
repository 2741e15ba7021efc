"""Reach-avoid sets: pathgraph against toppra 0.6 (controllable sets), on the same Panda paths and grids.

What is measured (median wall-clock times, ``time.perf_counter``, garbage collector paused while timing):

1. one path, coefficients included (N = 100 and N = 1000)
     toppra    ``TOPPRA([velocity, torque], path, gridpoints, "seidel")`` + ``compute_controllable_sets(0, 0)``
     pathgraph ``pg.reach_avoid_set(robot, path, n_grid=N, constraints=("torque", "velocity"))``
   Both evaluate the path and the three inverse-dynamics terms of eq. 2 at every grid point (toppra: three
   rnea calls; pathgraph: one fused compiled pass, pathgraph.phase.coefficients), then the recursion.
2. recursion alone, coefficients given (N = 100 and N = 1000)
     toppra    ``compute_controllable_sets(0, 0)`` on a pre-built instance
     pathgraph ``plane.reach_avoid_set((0, 0))`` on a pre-built ``pg.phase_plane``
3. batch, coefficients included (N = 200)
     pathgraph ``pg.reach_avoid_sets`` on many paths (SplinePath objects built outside the timing),
     in paths per second; toppra's paths per second are 1 / (median time of item 1's toppra call on a
     smaller sample of the same paths).

Ratios are toppra time / pathgraph time (for the batch: pathgraph paths/s / toppra paths/s); each row shows
its goal and whether it is met (the batch goal is pathgraph's own rate). Paths are
C² splines through 5 random Panda configurations in the middle 60 % of each joint's range (fixed seed).
The correctness line gives the largest difference between toppra's and pathgraph's bounds of ṡ (square
roots of the sets), relative to the path's largest ṡ bound, over every compared path: the speeds above
are speeds of equal results. After the table, a phase breakdown shows where pathgraph's time goes
(path evaluation, coefficients, constraint rows, kernels, the rest), timed inside the real calls.

Run it on an idle machine: a warning is printed when other processes took CPU during the run. The script
sets OMP_WAIT_POLICY=passive unless it is set, as pathgraph does (see the comment at the top of the code).

Run (about 1 minute on 2 cores; ``--quick`` takes about 20 s)::

    python benchmarks/reach_avoid_vs_toppra.py [--quick] [--json FILE] [--seed SEED]
"""

from __future__ import annotations

import os

# libgomp runs pinocchio's rneaInParallel and numba's parallel kernels and reads its settings when it
# loads. With spinning waits, about half of the processes on this 2-vCPU machine park a worker on the CPU
# where the caller spins, and every rneaInParallel call then takes ~8 ms whatever its size. pathgraph
# sets OMP_WAIT_POLICY=passive on import; set here too, before anything loads libgomp.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from dataclasses import asdict, dataclass  # noqa: E402
from functools import partial  # noqa: E402
from typing import Callable, Iterator, NamedTuple, Sequence  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the checkout, installed or not
from machine import busy_cpu_seconds, contention_warning  # noqa: E402  (benchmarks/machine.py)
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
import toppra as ta  # noqa: E402
import toppra.constraint as tc  # noqa: E402

import pathgraph as pg  # noqa: E402
from pathgraph.phase import dynamics, recursion, sets  # noqa: E402

CONSTRAINTS = ("torque", "velocity")
SINGLE_GRIDS = (100, 1000)
BATCH_GRID = 200
#: Goals, per row: ratio toppra / pathgraph for one path with coefficients, by grid size
GOAL_SINGLE = {100: 5.0, 1000: 10.0}
GOAL_RECURSION = 100.0  # ratio, recursion alone
GOAL_BATCH_RATE = 5000.0  # pathgraph paths (primitives) per second, batch, coefficients included
PHASE_REPEATS = 30  # calls per single-path phase breakdown


@dataclass(frozen=True)
class Settings:
    n_paths: int  # paths per single-path measurement
    repeats: int  # timed calls per path (single-path measurements)
    batch_paths: int  # paths in the pathgraph batch
    batch_repeats: int  # timed batch calls
    toppra_sample: int  # paths on which toppra's batch rate is measured


FULL = Settings(n_paths=30, repeats=10, batch_paths=2000, batch_repeats=9, toppra_sample=50)
QUICK = Settings(n_paths=5, repeats=3, batch_paths=2000, batch_repeats=2, toppra_sample=10)


@dataclass(frozen=True)
class Row:
    """One line of the table. ``rate`` rows hold paths/s (higher is better), the others seconds."""

    name: str
    toppra: float
    pathgraph: float
    goal: float
    rate: bool = False

    @property
    def ratio(self) -> float:
        return self.pathgraph / self.toppra if self.rate else self.toppra / self.pathgraph

    @property
    def met(self) -> bool:
        return (self.pathgraph if self.rate else self.ratio) >= self.goal


# ----------------------------------------------------------------------------- inputs
def random_paths(robot: pg.Robot, count: int, seed: int) -> list[pg.SplinePath]:
    """Splines through 5 random configurations in the middle 60 % of the joint ranges."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.position_lower, robot.position_upper
    return [pg.SplinePath(lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(5, robot.dof))) for _ in range(count)]


def toppra_constraints(robot: pg.Robot) -> list:
    """toppra's joint velocity and torque constraints for ``robot`` (pinocchio rnea as inverse dynamics)."""
    data = robot.model.createData()

    def inv_dyn(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return pin.rnea(robot.model, data, q, v, a)

    vel = tc.JointVelocityConstraint(np.stack([-robot.velocity_limit, robot.velocity_limit], 1))
    tq = tc.JointTorqueConstraint(inv_dyn, np.stack([-robot.torque_limit, robot.torque_limit], 1), np.zeros(robot.dof))
    return [vel, tq]


def toppra_instance(constraints: list, path, n_grid: int):
    """A toppra TOPPRA instance; building it computes the constraint coefficients on the grid."""
    return ta.algorithm.TOPPRA(
        constraints,
        path,
        gridpoints=np.linspace(0.0, 1.0, n_grid + 1),
        solver_wrapper="seidel",
        parametrizer="ParametrizeConstAccel",
    )


def toppra_sets(constraints: list, path, n_grid: int) -> np.ndarray:
    """toppra's controllable sets (N+1, 2) of ṡ², coefficients included."""
    return toppra_instance(constraints, path, n_grid).compute_controllable_sets(0.0, 0.0)


def pathgraph_set(robot: pg.Robot, path, n_grid: int) -> pg.ReachAvoidSet:
    """pathgraph's reach-avoid set of ``path`` to rest at s = 1, coefficients included."""
    return pg.reach_avoid_set(robot, path, n_grid=n_grid, constraints=CONSTRAINTS)


def pathgraph_sets(robot: pg.Robot, paths: Sequence) -> list[pg.ReachAvoidSet]:
    """pathgraph's batched reach-avoid sets on the batch grid, coefficients included."""
    return pg.reach_avoid_sets(robot, paths, n_grid=BATCH_GRID, constraints=CONSTRAINTS)


# ----------------------------------------------------------------------------- timing
@contextmanager
def gc_paused() -> Iterator[None]:
    """The garbage collector off (as in ``timeit``), so that its pauses do not land in one sample."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def time_calls(fn: Callable[[], object], repeats: int) -> list[float]:
    """Seconds of ``repeats`` calls of ``fn`` after one untimed warm-up call, gc paused."""
    fn()
    times = []
    with gc_paused():
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return times


def median_time(fn: Callable[[], object], repeats: int) -> float:
    return statistics.median(time_calls(fn, repeats))


def median_over_paths(make_call: Callable[[object], Callable[[], object]], paths: Sequence, repeats: int) -> float:
    """Median over all (path, repeat) samples of the call ``make_call(path)``."""
    return statistics.median(t for p in paths for t in time_calls(make_call(p), repeats))


# ----------------------------------------------------------------------------- correctness
@dataclass
class Agreement:
    """Largest relative gap of the ṡ bounds over the compared paths, and feasibility disagreements."""

    paths: int = 0
    infeasible: int = 0
    feasibility_mismatch: int = 0
    max_rel_diff: float = 0.0

    def add(self, K: np.ndarray, ras: pg.ReachAvoidSet) -> None:
        self.paths += 1
        toppra_ok = bool(np.all(np.isfinite(K))) and bool(np.all(K[:, 1] >= K[:, 0]))
        ours_ok = bool(ras.mask.all())
        if not (toppra_ok and ours_ok):
            self.infeasible += 1
            self.feasibility_mismatch += int(toppra_ok != ours_ok)
            return
        theirs = np.sqrt(np.maximum(K, 0.0))
        ours = np.stack([ras.lower, ras.upper], axis=1)
        scale = max(float(ours[:, 1].max()), 1e-300)
        self.max_rel_diff = max(self.max_rel_diff, float(np.abs(theirs - ours).max()) / scale)

    def line(self) -> str:
        text = (
            f"correctness: max |sqrt(K_toppra) - sqrt(K_pathgraph)| / max sdot bound = "
            f"{self.max_rel_diff:.2e} over {self.paths} path-grid pairs"
        )
        if self.infeasible:
            text += f" ({self.infeasible} infeasible, {self.feasibility_mismatch} disagree on feasibility)"
        return text


def compare(
    constraints: list, paths: Sequence, n_grid: int, ours: Sequence[pg.ReachAvoidSet], agreement: Agreement
) -> None:
    """Add toppra's sets of ``paths`` against pathgraph's results ``ours`` (same order) to ``agreement``."""
    for p, ras in zip(paths, ours, strict=True):
        agreement.add(toppra_sets(constraints, p, n_grid), ras)


# ----------------------------------------------------------------------------- measurements
def single_path_rows(robot: pg.Robot, constraints: list, paths: Sequence, n_grid: int, repeats: int) -> list[Row]:
    """Rows 1 and 2 of the docstring at grid ``n_grid``."""
    t_full = median_over_paths(lambda p: lambda: toppra_sets(constraints, p, n_grid), paths, repeats)
    p_full = median_over_paths(lambda p: lambda: pathgraph_set(robot, p, n_grid), paths, repeats)

    def toppra_recursion(p) -> Callable[[], object]:
        inst = toppra_instance(constraints, p, n_grid)
        return lambda: inst.compute_controllable_sets(0.0, 0.0)

    def pathgraph_recursion(p) -> Callable[[], object]:
        plane = pg.phase_plane(robot, p, n_grid=n_grid, constraints=CONSTRAINTS)
        return lambda: plane.reach_avoid_set((0.0, 0.0))

    t_rec = median_over_paths(toppra_recursion, paths, repeats)
    p_rec = median_over_paths(pathgraph_recursion, paths, repeats)
    return [
        Row(f"one path, coefficients included, N={n_grid}", t_full, p_full, GOAL_SINGLE[n_grid]),
        Row(f"recursion alone (coefficients given), N={n_grid}", t_rec, p_rec, GOAL_RECURSION),
    ]


def batch_row(robot: pg.Robot, constraints: list, paths: Sequence, settings: Settings) -> Row:
    """Row 3 of the docstring: paths per second at grid ``BATCH_GRID``."""
    sample = paths[: settings.toppra_sample]
    t_per_path = median_over_paths(lambda p: lambda: toppra_sets(constraints, p, BATCH_GRID), sample, 1)
    t_batch = median_time(partial(pathgraph_sets, robot, paths), settings.batch_repeats)
    return Row(
        f"batch: {len(paths)} paths, coefficients included, N={BATCH_GRID} [paths/s]",
        1.0 / t_per_path,
        len(paths) / t_batch,
        GOAL_BATCH_RATE,
        rate=True,
    )


# ----------------------------------------------------------------------------- phase breakdown
#: Functions timed inside pathgraph's own calls (patched in this process only, never on disk), as
#: (module, name, phase). ``stacked_dynamics`` contains ``projected_coefficients``. A function that
#: no longer exists under its name is skipped, and its time then shows up under "rest".
PHASES = (
    (sets, "stacked_dynamics", "dynamics"),
    (dynamics, "projected_coefficients", "rnea"),
    (sets, "stage_rows", "rows"),
    (recursion, "admissible_one", "admissible"),
    (recursion, "admissible_many", "admissible"),
    (recursion, "backward_one", "backward"),
    (recursion, "backward_many", "backward"),
)
PHASE_LABELS = {
    "evaluation": "path evaluation (spline calls, concatenation)",
    "rnea": "coefficients M, C, g (projected_coefficients)",
    "rows": "constraint rows (stage_rows)",
    "admissible": "admissible-region kernel",
    "backward": "backward recursion kernel",
    "rest": "rest (checks, stacking, copies, result objects)",
    "total": "total",
}


@contextmanager
def timed_phases() -> Iterator[dict[str, float]]:
    """Wrap the PHASES functions so that each call adds its seconds to the yielded dict."""
    spent: dict[str, float] = defaultdict(float)
    present = [entry for entry in PHASES if hasattr(entry[0], entry[1])]  # pathgraph is being edited
    saved = [(module, name, getattr(module, name)) for module, name, _ in present]

    def timer(fn: Callable, phase: str) -> Callable:
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[phase] += time.perf_counter() - t0

        return timed

    for (module, name, phase), (_, _, fn) in zip(present, saved):
        setattr(module, name, timer(fn, phase))
    try:
        yield spent
    finally:
        for module, name, fn in saved:
            setattr(module, name, fn)


def phase_times(call: Callable[[], object], repeats: int) -> dict[str, float]:
    """Median seconds per phase (PHASE_LABELS keys) of ``call``, measured inside the real call."""
    call()
    samples = []
    with timed_phases() as spent, gc_paused():
        for _ in range(repeats):
            spent.clear()
            t0 = time.perf_counter()
            call()
            total = time.perf_counter() - t0
            samples.append(
                {
                    "evaluation": spent["dynamics"] - spent["rnea"],
                    "rnea": spent["rnea"],
                    "rows": spent["rows"],
                    "admissible": spent["admissible"],
                    "backward": spent["backward"],
                    "rest": total - spent["dynamics"] - spent["rows"] - spent["admissible"] - spent["backward"],
                    "total": total,
                }
            )
    return {key: statistics.median(x[key] for x in samples) for key in PHASE_LABELS}


def rnea_floor(robot: pg.Robot, paths: Sequence, n_grid: int) -> Callable[[], None]:
    """The three sweeps as one pinocchio ``rneaInParallel`` call each on every core (no Python loop)."""
    s = np.linspace(0.0, 1.0, n_grid + 1)
    q, dq, ddq = (np.asfortranarray(np.concatenate([p(s, k) for p in paths]).T) for k in (0, 1, 2))
    zero = np.zeros_like(q, order="F")
    threads = os.cpu_count() or 1
    pool = pin.ModelPool(robot.model, threads)

    def sweeps() -> None:
        for v, a in ((zero, zero), (zero, dq), (dq, ddq)):
            pin.rneaInParallel(threads, pool, q, v, a)

    return sweeps


class PhaseCase(NamedTuple):
    title: str
    call: Callable[[], object]  # the pathgraph call of one table row
    floor: Callable[[], None] | None  # its rnea sweeps done by pinocchio alone, if it has any
    repeats: int


def phase_cases(robot: pg.Robot, paths: Sequence, settings: Settings) -> list[PhaseCase]:
    """One case per pathgraph call of the table (the single-path ones on the first path)."""
    cases = []
    for n in SINGLE_GRIDS:
        plane = pg.phase_plane(robot, paths[0], n_grid=n, constraints=CONSTRAINTS)
        cases.append(
            PhaseCase(
                f"pg.reach_avoid_set, one path, N={n}",
                partial(pathgraph_set, robot, paths[0], n),
                rnea_floor(robot, paths[:1], n),
                PHASE_REPEATS,
            )
        )
        cases.append(
            PhaseCase(
                f"plane.reach_avoid_set (recursion alone), N={n}",
                partial(plane.reach_avoid_set, (0.0, 0.0)),
                None,
                PHASE_REPEATS,
            )
        )
    cases.append(
        PhaseCase(
            f"pg.reach_avoid_sets, {len(paths)} paths, N={BATCH_GRID}",
            partial(pathgraph_sets, robot, paths),
            rnea_floor(robot, paths, BATCH_GRID),
            settings.batch_repeats,
        )
    )
    return cases


# ----------------------------------------------------------------------------- output
def fmt_value(value: float, rate: bool) -> str:
    if rate:
        return f"{value:,.0f} paths/s"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if value >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value * 1e9:.3g} ns"


def table(rows: Sequence[Row]) -> str:
    head = ("measurement", "toppra", "pathgraph", "ratio", "goal", "status")
    body = [
        (
            r.name,
            fmt_value(r.toppra, r.rate),
            fmt_value(r.pathgraph, r.rate),
            f"{r.ratio:,.1f}x",
            f">= {r.goal:,.0f} paths/s" if r.rate else f">= {r.goal:g}x",
            "met" if r.met else "NOT met",
        )
        for r in rows
    ]
    widths = [max(len(line[k]) for line in (head, *body)) for k in range(len(head))]
    lines = [
        "  ".join(c.ljust(w) if k == 0 else c.rjust(w) for k, (c, w) in enumerate(zip(line, widths)))
        for line in (head, *body)
    ]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def phase_table(title: str, phases: dict[str, float | None], floor: float | None) -> str:
    width = max(len(v) for v in PHASE_LABELS.values())
    lines = [title]
    for key, label in PHASE_LABELS.items():
        t = phases[key]
        if key in ("rest", "total") or t > 0.0:
            lines.append(f"  {label.ljust(width)}  {fmt_value(t, False):>9}  {100 * t / phases['total']:5.1f} %")
    if floor is not None:
        lines.append(
            f"  {'reference: the 3 sweeps in pinocchio rneaInParallel'.ljust(width)}  {fmt_value(floor, False):>9}"
        )
    return "\n".join(lines)


def machine() -> dict[str, object]:
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "numpy": np.__version__,
        "pinocchio": pin.__version__,
        "pathgraph": pg.__version__,
        "OMP_WAIT_POLICY": os.environ["OMP_WAIT_POLICY"],
    }


# ----------------------------------------------------------------------------- main
def coefficient_agreement(robot: pg.Robot, paths: Sequence, n_grid: int) -> str:
    """The fused coefficient pass against pinocchio's three rnea sweeps on the same path grids: the largest
    difference of M, C or g relative to that array's largest entry."""
    from pathgraph.phase.dynamics import projected_coefficients

    grid = np.linspace(0.0, 1.0, n_grid + 1)
    worst = 0.0
    for p in paths:
        q, dq, ddq = p.jet(grid)
        fused = projected_coefficients(robot, q, dq, ddq, method="fused")
        ref = projected_coefficients(robot, q, dq, ddq, method="rnea")
        worst = max(
            worst, max(float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300)) for a, b in zip(fused, ref))
        )
    return (
        f"coefficients: fused pass vs pinocchio's rnea, max relative difference {worst:.2e} over "
        f"{len(paths)} paths, N={n_grid}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer paths and repeats (about 20 s)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random paths (default 0)")
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    logging.getLogger("toppra").setLevel(logging.ERROR)
    cpu_start, wall_start = busy_cpu_seconds(), time.perf_counter()

    robot = pg.Robot.from_example("panda")
    constraints = toppra_constraints(robot)
    batch = random_paths(robot, settings.batch_paths, args.seed)
    single = batch[: settings.n_paths]
    print(
        f"panda, constraints {CONSTRAINTS}, {os.cpu_count()} cpus, "
        f"OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}, {settings}",
        flush=True,
    )

    # The comparisons run first, untimed: they also compile the numba kernels (one- and many-path).
    agreement = Agreement()
    rows: list[Row] = []
    for n_grid in SINGLE_GRIDS:
        compare(constraints, single, n_grid, [pathgraph_set(robot, p, n_grid) for p in single], agreement)
        rows += single_path_rows(robot, constraints, single, n_grid, settings.repeats)
        print(f"  N={n_grid} done", flush=True)
    sample = batch[: settings.toppra_sample]
    compare(constraints, sample, BATCH_GRID, pathgraph_sets(robot, batch)[: len(sample)], agreement)
    rows.append(batch_row(robot, constraints, batch, settings))

    print()
    print(table(rows))
    print(agreement.line())
    print(coefficient_agreement(robot, single, 1000))

    print("\nwhere pathgraph's time goes (median per call, timed inside the real calls):")
    phases: dict[str, dict[str, float | None]] = {}
    for case in phase_cases(robot, batch, settings):
        floor = None if case.floor is None else median_time(case.floor, case.repeats)
        phases[case.title] = {**phase_times(case.call, case.repeats), "rnea_floor": floor}
        print(phase_table(case.title, phases[case.title], floor), flush=True)
    warning = contention_warning(cpu_start, time.perf_counter() - wall_start)
    if warning:
        print("\n" + warning)

    if args.json:
        result = {
            "machine": machine(),
            "settings": asdict(settings),
            "seed": args.seed,
            "rows": [{**asdict(r), "ratio": r.ratio, "met": r.met, "unit": "paths/s" if r.rate else "s"} for r in rows],
            "correctness": asdict(agreement),
            "phases_s": phases,
            "contention_warning": warning,
        }
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
