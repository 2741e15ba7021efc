"""The phase plane of a path and its sets: admissible region (eq. 4), reach-avoid sets (Definition 1)
and forward-reachable sets, as intervals of ṡ at the grid points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pathgraph import _validate

from pathgraph.phase import recursion
from pathgraph._validate import finite_array, finite_number, positive_int, speed_interval
from pathgraph.phase.constraints import DISCRETIZATIONS, StageRows, interpolate_rows, select, stage_rows
from pathgraph.phase.dynamics import PathDynamics, stacked_dynamics
from pathgraph.errors import InputError
from pathgraph.geometry.path import check_path
from pathgraph.geometry.robot import Robot

_GRID_TOL = 1e-12


_ALL_TRUE: dict[int, np.ndarray] = {}


def _all_true(n: int) -> np.ndarray:
    """A shared read-only mask of n True values (most sets have no empty grid point)."""
    m = _ALL_TRUE.get(n)
    if m is None:
        m = np.ones(n, bool)
        m.setflags(write=False)
        _ALL_TRUE[n] = m
    return m


def make_grid(n_grid: int, s_target: float = 1.0, extra=()) -> np.ndarray:
    """``n_grid`` equal intervals on [0, 1], with ``s_target`` and the ``extra`` points inserted as grid
    points where they are not ones already."""
    n = positive_int(n_grid, "n_grid")
    grid = np.linspace(0.0, 1.0, n + 1)
    for p in (s_target, *extra):
        k = int(np.argmin(np.abs(grid - p)))
        if abs(grid[k] - p) > _GRID_TOL:
            grid = np.sort(np.append(grid, p))
    return grid


def _check_grid(grid) -> np.ndarray:
    s = finite_array(grid, "grid", ndim=1)
    if s.size < 2 or abs(s[0]) > _GRID_TOL or abs(s[-1] - 1.0) > _GRID_TOL or np.any(np.diff(s) <= 0):
        raise InputError("grid must increase strictly from 0 to 1 with at least 2 points")
    return s


@dataclass(frozen=True, eq=False)
class PhasePlane:
    """A path's (s, ṡ) plane on a grid: eq. 2 coefficients, constraint rows and the admissible region X.

    Immutable and shareable (a pinocchio ``Model``-like object); every set is computed from it.
    """

    robot: Robot
    path: object
    s: np.ndarray
    ds: np.ndarray  # grid steps Δ_i
    dynamics: PathDynamics
    constraints: tuple[str, ...]
    margin: float
    discretization: str
    x_adm_lo: np.ndarray  # admissible region X (eq. 4) as x = ṡ² ranges; lo > hi where empty
    x_adm_hi: np.ndarray
    _rows: StageRows | None = field(default=None, repr=False)

    @property
    def rows(self) -> StageRows:
        """The stage rows p u + r x <= w (derived from ``dynamics``; computed once, on first use)."""
        if self._rows is None:
            object.__setattr__(
                self,
                "_rows",
                _stage_rows(
                    self.robot, self.dynamics, self.constraints, self.margin, self.discretization, self.ds, (self.path,)
                ),
            )
        return self._rows

    @property
    def n_grid(self) -> int:
        return self.s.size - 1

    def index(self, s: float, name: str = "s") -> int:
        """Index of grid point ``s`` (an InputError if ``s`` is not on the grid)."""
        if s == 1.0:
            return self.s.size - 1
        s = finite_number(s, name)
        k = min(int(np.searchsorted(self.s, s)), self.s.size - 1)
        if k > 0 and s - self.s[k - 1] < self.s[k] - s:
            k -= 1
        if abs(self.s[k] - s) > 1e-9:
            raise InputError(f"{name} = {s} is not a grid point; build the plane with it in the grid")
        return k

    def _check_target(self, it: int, tlo: float, thi: float) -> None:
        """InputError if the target speeds lie wholly outside the admissible speeds at grid point ``it``."""
        alo, ahi = self.x_adm_lo[it], self.x_adm_hi[it]
        if alo <= ahi and (tlo * tlo > ahi * (1 + 1e-12) + 1e-300 or thi * thi < alo * (1 - 1e-12)):
            raise InputError(
                f"target ṡ in [{tlo:.6g}, {thi:.6g}] at s = {self.s[it]:g} lies outside the admissible speeds "
                f"[{np.sqrt(max(alo, 0)):.6g}, {np.sqrt(ahi):.6g}] there"
            )

    def admissible(self) -> "SpeedSet":
        """The admissible region X (eq. 4) as a set of ṡ intervals."""
        ok = self.x_adm_lo <= self.x_adm_hi
        return SpeedSet(self, self.s, np.where(ok, self.x_adm_lo, 0.0), np.where(ok, self.x_adm_hi, 0.0), ok)

    def reach_avoid_set(self, target=(0.0, 0.0), s_target: float = 1.0) -> "ReachAvoidSet":
        """R(X_T) for X_T = {s = s_target, ṡ in target} (Definition 1), on this plane's grid."""
        it = self.index(s_target, "s_target")
        tlo, thi = speed_interval(target, "target")
        self._check_target(it, tlo, thi)
        xlo, xhi = tlo * tlo, thi * thi
        Klo = np.empty(it + 1)
        Khi = np.empty(it + 1)
        P, R, W = self.rows.P, self.rows.R, self.rows.W
        empty_at = recursion.backward_one(P, R, W, self.x_adm_lo, self.x_adm_hi, self.ds, it, xlo, xhi, Klo, Khi)
        return ReachAvoidSet._make(self, Klo, Khi, empty_at, (tlo, thi), float(self.s[it]))

    def reachable_set(
        self, start=(0.0, 0.0), s_start: float = 0.0, s_end: float = 1.0, within: "SpeedSet | None" = None
    ) -> "ReachableSet":
        """Forward-reachable set from ṡ in ``start`` at ``s_start``, inside ``within`` (default X)."""
        i0 = self.index(s_start, "s_start")
        it = self.index(s_end, "s_end")
        if it <= i0:
            raise InputError(f"s_end = {s_end} must exceed s_start = {s_start}")
        lo, hi = speed_interval(start, "start")
        if within is None:
            Blo, Bhi = self.x_adm_lo, self.x_adm_hi
        else:
            if within.plane is not self:
                raise InputError("`within` belongs to another phase plane")
            Blo = np.full(self.s.size, 1.0)
            Bhi = np.full(self.s.size, 0.0)
            n = within.s.size
            Blo[:n] = np.where(within.mask, within.x_lower, 1.0)
            Bhi[:n] = np.where(within.mask, within.x_upper, 0.0)
            if it >= n:
                raise InputError(f"s_end = {s_end} lies beyond the set's end s = {within.s[-1]}")
        Llo = np.empty(self.s.size)
        Lhi = np.empty(self.s.size)
        empty_at = recursion.forward_one(
            self.rows.P, self.rows.R, self.rows.W, Blo, Bhi, self.ds, i0, it, lo * lo, hi * hi, Llo, Lhi
        )
        sl = slice(i0, it + 1)
        mask = np.ones(it + 1 - i0, bool)
        if empty_at >= 0:
            mask[empty_at - i0 :] = False
        xl = np.where(mask, Llo[sl], 0.0)
        xu = np.where(mask, Lhi[sl], 0.0)
        return ReachableSet(self, self.s[sl], xl, xu, mask, start=(lo, hi))


@dataclass(frozen=True, eq=False)
class SpeedSet:
    """A set of (s, ṡ) states given by an interval of ṡ at each grid point.

    ``x_lower``/``x_upper`` bound ṡ² (exact); ``lower``/``upper`` bound ṡ. Where the set has no state,
    ``mask`` is False and the bounds are 0: an explicit empty result, never NaN.
    """

    plane: PhasePlane
    s: np.ndarray
    x_lower: np.ndarray
    x_upper: np.ndarray
    mask: np.ndarray

    @property
    def lower(self) -> np.ndarray:
        return np.sqrt(self.x_lower)

    @property
    def upper(self) -> np.ndarray:
        return np.sqrt(self.x_upper)

    @property
    def empty(self) -> bool:
        """True when the set holds no state at all."""
        return not bool(self.mask.any())

    def slice(self, s: float) -> tuple[float, float] | None:
        """W(R, s) of eq. 10 as (lo, hi) in ṡ, or None where empty.

        Exact at grid points; between them the bounds of ṡ² are interpolated linearly.
        """
        s = finite_number(s, "s")
        if s < self.s[0] - 1e-12 or s > self.s[-1] + 1e-12:
            raise InputError(f"s = {s} lies outside the set's interval [{self.s[0]:g}, {self.s[-1]:g}]")
        k = int(np.searchsorted(self.s, s))
        k = min(max(k, 0), self.s.size - 1)
        if abs(self.s[k] - s) <= 1e-12 or (k > 0 and abs(self.s[k - 1] - s) <= 1e-12):
            k = k if abs(self.s[k] - s) <= 1e-12 else k - 1
            if not self.mask[k]:
                return None
            return float(np.sqrt(self.x_lower[k])), float(np.sqrt(self.x_upper[k]))
        a = k - 1
        if not (self.mask[a] and self.mask[k]):
            return None
        t = (s - self.s[a]) / (self.s[k] - self.s[a])
        xl = (1 - t) * self.x_lower[a] + t * self.x_lower[k]
        xu = (1 - t) * self.x_upper[a] + t * self.x_upper[k]
        return float(np.sqrt(xl)), float(np.sqrt(xu))

    def contains(self, s: float, sd: float, tol: float = 1e-9) -> bool:
        """Whether the state (s, ṡ) lies in the set (``tol`` relative on ṡ)."""
        w = self.slice(s)
        if w is None:
            return False
        lo, hi = w
        sd = finite_number(sd, "sd")
        return lo - tol * max(1.0, lo) <= sd <= hi + tol * max(1.0, hi)


@dataclass(frozen=True, eq=False)
class ReachAvoidSet(SpeedSet):
    """The maximal reach-avoid set R(X_T) of Definition 1 on the grid ``s`` (which ends at ``s_target``).

    ``reason`` says why the set is empty, where it is.
    """

    target: tuple[float, float] = (0.0, 0.0)
    s_target: float = 1.0
    reason: str | None = None

    @classmethod
    def _make(cls, plane: PhasePlane, Klo, Khi, empty_at: int, target, s_target) -> "ReachAvoidSet":
        n = Klo.size
        if empty_at < 0:  # the kernel wrote every entry
            return cls(plane, plane.s[:n], Klo, Khi, _all_true(n), target=target, s_target=s_target)
        mask = np.ones(n, bool)
        mask[: empty_at + 1] = False
        Klo[: empty_at + 1] = 0.0
        Khi[: empty_at + 1] = 0.0
        return cls(
            plane,
            plane.s[:n],
            Klo,
            Khi,
            mask,
            target=target,
            s_target=s_target,
            reason=_empty_reason(plane, empty_at, target, s_target),
        )

    def reachable(self, start=(0.0, 0.0)) -> "ReachableSet":
        """States of R reachable from ṡ in ``start`` at s = 0 (condition iv of Theorem 1)."""
        return self.plane.reachable_set(start, 0.0, self.s_target, within=self)

    def profile(self, sd_start: float = 0.0, lam: float = 1.0, s_start: float = 0.0):
        """A velocity profile inside R from ṡ = ``sd_start`` (eq. 6; λ = 1 is time-optimal)."""
        from pathgraph.phase.profile import velocity_profile

        return velocity_profile(self, sd_start, lam=lam, s_start=s_start)

    def time_optimal(self, sd_start: float = 0.0, s_start: float = 0.0):
        """The time-optimal profile inside R from ṡ = ``sd_start`` at ``s_start``."""
        return self.profile(sd_start, 1.0, s_start)


@dataclass(frozen=True, eq=False)
class ReachableSet(SpeedSet):
    """Forward-reachable states from ``start`` (an interval of ṡ at the first grid point)."""

    start: tuple[float, float] = (0.0, 0.0)


def _empty_reason(plane: PhasePlane, i: int, target, s_target: float) -> str:
    s = plane.s[i]
    if plane.x_adm_lo[i] > plane.x_adm_hi[i]:
        g = plane.dynamics.g[i]
        lower, upper = plane.robot.scaled_torque_bounds(plane.margin)
        M = plane.dynamics.M[i]
        outside = (g > upper) | (g < lower)  # at rest τ = g: gravity alone breaks a bound
        over = np.flatnonzero(outside & (np.abs(M) <= 1e-9 * max(1.0, float(np.abs(M).max()))))
        if over.size == 0:
            over = np.flatnonzero(outside)
        if over.size:
            excess = np.maximum(g - upper, lower - g)
            j = int(over[np.argmax(excess[over] / (upper[over] - lower[over]))])
            return (
                f"the limits admit no motion at s = {s:.4g}: torque limits cannot hold the arm against "
                f"gravity ({plane.robot.joint_names[j]} needs {_need_text(g[j], lower[j], upper[j])})"
            )
        return (
            f"the limits admit no motion at s = {s:.4g}: no path acceleration satisfies all "
            f"{', '.join(plane.constraints)} limits there at any speed"
        )
    return (
        f"no state at s = {s:.4g} can reach ṡ in [{target[0]:.4g}, {target[1]:.4g}] at s = {s_target:g} "
        f"within the {', '.join(plane.constraints)} limits"
    )


def _need_text(g: float, lower: float, upper: float) -> str:
    """``|g| = 1.47 N·m, limit 0.5`` for symmetric bounds (as messages always said), else
    ``g = 1.47 N·m, bounds [-0.5, 0.6]``."""
    if lower == -upper:
        return f"|g| = {abs(g):.4g} N·m, limit {upper:.4g}"
    return f"g = {g:.4g} N·m, bounds [{lower:.4g}, {upper:.4g}]"


# ----------------------------------------------------------------------------- construction
_CHUNK = 64  # paths per batch chunk: the row arrays stay a few MB and are reused, not paged in anew


_LEFT = 1e-9  # s step to the left limit at a joint of a piecewise path (q'' jumps there)


def _joints_on_grid(path, s: np.ndarray) -> np.ndarray:
    """Grid indices that lie on an interior joint (break) of ``path`` (a PiecewisePath), else empty."""
    b = getattr(path, "breaks", None)
    if b is None or len(b) <= 2:
        return np.zeros(0, dtype=np.int64)
    inner = np.asarray(b, dtype=float)[1:-1]
    k = np.clip(np.searchsorted(s, inner), 1, s.size - 1)
    k = np.where(np.abs(s[k - 1] - inner) < np.abs(s[k] - inner), k - 1, k)
    return np.unique(k[(np.abs(s[k] - inner) <= 1e-12) & (k > 0)])


def _left_rows(robot, paths, s, rows: StageRows, names, margin) -> StageRows | None:
    """``rows`` with the rows at the joints of piecewise paths recomputed from the left (the piece that
    ends there), for the far ends of the stages that end there; None where no path has a joint on the grid."""
    from pathgraph.phase.dynamics import projected_coefficients

    hits = [_joints_on_grid(p, s) for p in paths]
    if not any(h.size for h in hits):
        return None
    one = rows.P.ndim == 2  # one path's rows (N+1, m), else stacked (B, N+1, m)
    P, R, W = ((a[None] if one else a).copy() for a in (rows.P, rows.R, rows.W))
    for k, h in enumerate(hits):
        if not h.size:
            continue
        sl = s[h] - _LEFT
        q, dq, ddq = (paths[k](sl, order) for order in (0, 1, 2))
        M, C, g = projected_coefficients(robot, q, dq, ddq)
        left = stage_rows(robot, PathDynamics(sl, q, dq, ddq, M, C, g), names, margin)
        P[k, h], R[k, h], W[k, h] = left.P, left.R, left.W
    return StageRows(*((a[0] if one else a) for a in (P, R, W)), rows.xcap)


def _stage_rows(robot, dyn, names, margin, discretization, ds, paths=()) -> StageRows:
    rows = stage_rows(robot, dyn, names, margin)
    if discretization == "interpolation":
        rows = interpolate_rows(rows, ds, _left_rows(robot, paths, dyn.s, rows, names, margin) if paths else None)
    return StageRows(*(np.ascontiguousarray(a) for a in (rows.P, rows.R, rows.W, rows.xcap)))


def _arguments(robot, paths, n_grid, constraints, margin, grid, s_target, discretization):
    """Validated (paths, constraint names, margin, grid) shared by every constructor."""
    _validate.robot(robot)
    paths = list(paths)
    if not paths:
        raise InputError("no paths given")
    for p in paths:
        check_path(p, robot.dof)
    names = select(robot, constraints)
    try:
        margin = float(margin)
    except (TypeError, ValueError):
        raise InputError(f"margin must be a number in [0, 1), got {margin!r}") from None
    if not (0.0 <= margin < 1.0):
        raise InputError(f"margin must lie in [0, 1), got {margin}")
    if discretization not in DISCRETIZATIONS:
        raise InputError(f"discretization must be one of {DISCRETIZATIONS}, got {discretization!r}")
    s_target = finite_number(s_target, "s_target")
    if not (0.0 < s_target <= 1.0):
        raise InputError(f"s_target must lie in (0, 1], got {s_target}")
    s = make_grid(n_grid, s_target) if grid is None else _check_grid(grid)
    return paths, names, margin, s


def _chunk_planes(robot, paths, s, names, margin, discretization, keep_rows: bool):
    """Planes of one chunk of paths, and the chunk's stacked rows (B, N+1, m) for the batch kernels."""
    dyn = stacked_dynamics(robot, paths, s)
    moving = np.any(dyn.dq != 0.0, axis=(1, 2))
    finite = (
        np.isfinite(dyn.q).all(axis=(1, 2))
        & np.isfinite(dyn.dq).all(axis=(1, 2))
        & np.isfinite(dyn.ddq).all(axis=(1, 2))
    )
    for k in np.flatnonzero(~(moving & finite)):
        what = "has non-finite values" if not finite[k] else "does not move (q'(s) = 0 on the whole grid)"
        raise InputError(f"path {paths[k]!r} {what} on the grid")
    ds = np.diff(s)
    rows = _stage_rows(robot, dyn, names, margin, discretization, ds, paths)
    lo = np.empty(rows.xcap.shape)
    hi = np.empty(rows.xcap.shape)
    if len(paths) == 1:
        recursion.admissible_one(rows.P[0], rows.R[0], rows.W[0], rows.xcap[0], lo[0], hi[0])
    else:
        recursion.admissible_many(rows.P, rows.R, rows.W, rows.xcap, lo, hi)
    planes = []
    for k, p in enumerate(paths):
        own = StageRows(rows.P[k], rows.R[k], rows.W[k], rows.xcap[k]) if keep_rows else None
        planes.append(PhasePlane(robot, p, s, ds, dyn.path(k), names, margin, discretization, lo[k], hi[k], own))
    return planes, rows


def phase_plane(
    robot: Robot,
    path,
    n_grid: int = 200,
    constraints=None,
    margin: float = 0.0,
    grid=None,
    s_target: float = 1.0,
    discretization: str = "collocation",
) -> PhasePlane:
    """The phase plane of ``path`` for ``robot`` on ``grid`` (default: ``n_grid`` equal steps).

    ``discretization="collocation"`` checks the limits at the grid points (toppra's default);
    ``"interpolation"`` also checks each stage's constant s̈ at the stage's far end, which cuts the
    overshoot between grid points from first to second order in the step.
    """
    paths, names, margin, s = _arguments(robot, [path], n_grid, constraints, margin, grid, s_target, discretization)
    return _chunk_planes(robot, paths, s, names, margin, discretization, keep_rows=True)[0][0]


def phase_planes(
    robot: Robot,
    paths,
    n_grid: int = 200,
    constraints=None,
    margin: float = 0.0,
    grid=None,
    s_target: float = 1.0,
    discretization: str = "collocation",
) -> list[PhasePlane]:
    """Phase planes of many paths on one grid (batched rnea, parallel kernels; rows derived on use)."""
    out = []
    for planes, _ in plane_chunks(robot, paths, n_grid, constraints, margin, grid, s_target, discretization):
        out += planes
    return out


def plane_chunks(
    robot: Robot,
    paths,
    n_grid: int = 200,
    constraints=None,
    margin: float = 0.0,
    grid=None,
    s_target: float = 1.0,
    discretization: str = "collocation",
    chunk: int = _CHUNK,
):
    """Yield (planes, stacked rows) for consecutive chunks of ``paths``: the batch kernels' input."""
    paths, names, margin, s = _arguments(robot, paths, n_grid, constraints, margin, grid, s_target, discretization)
    for c in range(0, len(paths), chunk):
        yield _chunk_planes(robot, paths[c : c + chunk], s, names, margin, discretization, keep_rows=False)


def backward_batch(planes: list[PhasePlane], rows: StageRows, target, s_target: float = 1.0) -> list["ReachAvoidSet"]:
    """Reach-avoid sets of a chunk of planes sharing a grid (one parallel kernel call)."""
    tlo, thi = speed_interval(target, "target")
    it = planes[0].index(s_target, "s_target")
    for pl in planes:
        pl._check_target(it, tlo, thi)
    B = len(planes)
    alo = np.stack([p.x_adm_lo for p in planes])
    ahi = np.stack([p.x_adm_hi for p in planes])
    Klo = np.empty((B, it + 1))
    Khi = np.empty((B, it + 1))
    empty_at = np.empty(B, np.int64)
    recursion.backward_many(
        rows.P, rows.R, rows.W, alo, ahi, planes[0].ds, it, tlo * tlo, thi * thi, Klo, Khi, empty_at
    )
    s_it = float(planes[0].s[it])
    return [ReachAvoidSet._make(pl, Klo[b], Khi[b], int(empty_at[b]), (tlo, thi), s_it) for b, pl in enumerate(planes)]


def reach_avoid_set(
    robot: Robot,
    path,
    target=(0.0, 0.0),
    n_grid: int = 200,
    s_target: float = 1.0,
    constraints=None,
    margin: float = 0.0,
    grid=None,
    discretization: str = "collocation",
) -> ReachAvoidSet:
    """The maximal reach-avoid set R(X_T), X_T = {s = s_target, ṡ in target} (Definition 1, eq. 8).

    ``constraints`` selects from ``"torque", "velocity", "acceleration", "energy", "ee_speed"`` (default:
    all limits the robot has); ``margin`` scales every limit by (1 - margin); ``discretization`` as in
    :func:`phase_plane`.
    """
    plane = phase_plane(robot, path, n_grid, constraints, margin, grid, s_target, discretization)
    return plane.reach_avoid_set(target, s_target)


def reach_avoid_sets(
    robot: Robot,
    paths,
    target=(0.0, 0.0),
    n_grid: int = 200,
    s_target: float = 1.0,
    constraints=None,
    margin: float = 0.0,
    grid=None,
    discretization: str = "collocation",
) -> list[ReachAvoidSet]:
    """``reach_avoid_set`` for many paths at once (batched dynamics, parallel recursion)."""
    speed_interval(target, "target")
    out: list[ReachAvoidSet] = []
    for planes, rows in plane_chunks(robot, paths, n_grid, constraints, margin, grid, s_target, discretization):
        out += backward_batch(planes, rows, target, s_target)
    return out


def forward_reachable_set(
    robot: Robot,
    path,
    start=(0.0, 0.0),
    n_grid: int = 200,
    constraints=None,
    margin: float = 0.0,
    grid=None,
    discretization: str = "collocation",
) -> ReachableSet:
    """States reachable from ṡ in ``start`` at s = 0 within the admissible region (forward recursion)."""
    plane = phase_plane(robot, path, n_grid, constraints, margin, grid, discretization=discretization)
    return plane.reachable_set(start)
