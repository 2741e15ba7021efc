"""What a library stores per primitive so that queries never touch the grid: its reach-avoid sets for
arriving at rest and for finishing at any admissible speed, and its monotone transfer map.

The transfer map (docs/DESIGN.md, decision 3): from ṡ² = x0 at s = 0, the states reachable at s = 1 inside R_any
form [L(x0), U(x0)], with L and U the ends of the λ = 0 and λ = 1 profiles (eq. 6); both increase with
x0, so an interval [a, b] of entry states maps to [L(a), U(b)]. L and U are stored at ``n_starts``
points of W(R_any, 0) and interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathgraph.phase import recursion
from pathgraph.phase.sets import backward_batch, make_grid, phase_plane, plane_chunks


@dataclass(frozen=True)
class SegmentData:
    """A segment [s[0], s[-1]] of a primitive between switch points: its sets on the grid ``s`` (bounds of
    ṡ²) for arriving at rest at s[-1] and for finishing it at any admissible speed, and its transfer map."""

    s: np.ndarray  # the grid points of the segment
    x_rest_lo: np.ndarray  # R_rest: arrive at rest at s = s[-1]
    x_rest_hi: np.ndarray
    x_any_lo: np.ndarray  # R_any: reach s[-1] at any admissible speed
    x_any_hi: np.ndarray
    x0: np.ndarray  # transfer map: entry states at s[0] (in W(R_any, s[0]))
    L: np.ndarray  # smallest reachable ṡ² at s[-1] from each x0
    U: np.ndarray  # largest
    empty: bool  # R_any is empty: the primitive cannot be traversed at all

    def transfer(self, lo: float, hi: float) -> tuple[float, float] | None:
        """Reachable ṡ² interval at s[-1] from entry ṡ² in [lo, hi] (clipped to W(R_any, s[0])), or None."""
        if self.empty:
            return None
        tol = 1e-9 * max(1.0, self.x0[-1])  # round-off of the recursions, not of the physics
        if lo > self.x0[-1] + tol or hi < self.x0[0] - tol or lo > hi:
            return None
        lo, hi = min(max(lo, self.x0[0]), self.x0[-1]), max(min(hi, self.x0[-1]), self.x0[0])
        return float(np.interp(lo, self.x0, self.L)), float(np.interp(hi, self.x0, self.U))


def segment_time_bound(seg) -> float:
    """A lower bound of the time to traverse a segment: the sum over stages of Δs / the fastest ṡ in R_any."""
    hi = np.sqrt(np.maximum(seg.x_any_hi, 0.0))
    v = np.maximum(hi[:-1], hi[1:])
    with np.errstate(divide="ignore"):
        return float(np.sum(np.where(v > 0, np.diff(seg.s) / np.where(v > 0, v, 1.0), np.inf)))


def _segments(planes, rows, i0: int, it: int, n_starts: int) -> list[SegmentData]:
    """SegmentData of [s_i0, s_it] for a chunk of planes sharing a grid."""
    s_end = float(planes[0].s[it])
    rest = backward_batch(planes, rows, (0.0, 0.0), s_end)
    anyv = backward_batch(planes, rows, (0.0, np.inf), s_end)
    B = len(planes)
    Klo = np.stack([r.x_lower if not r.empty else np.ones(it + 1) for r in anyv])
    Khi = np.stack([r.x_upper if not r.empty else np.zeros(it + 1) for r in anyv])
    empty = [bool(r.empty or not r.mask[i0]) for r in anyv]
    frac = np.linspace(0.0, 1.0, n_starts)
    X0 = Klo[:, i0 : i0 + 1] + frac[None, :] * (Khi[:, i0 : i0 + 1] - Klo[:, i0 : i0 + 1])
    L = np.empty((B, n_starts))
    U = np.empty((B, n_starts))
    ds = planes[0].ds
    recursion.transfer_many(rows.P, rows.R, rows.W, Klo, Khi, ds, i0, it, X0, 0.0, L)
    recursion.transfer_many(rows.P, rows.R, rows.W, Klo, Khi, ds, i0, it, X0, 1.0, U)
    sl = slice(i0, it + 1)
    z = np.zeros(n_starts)
    return [
        SegmentData(
            planes[0].s[sl],
            rest[b].x_lower[sl],
            rest[b].x_upper[sl],
            anyv[b].x_lower[sl],
            anyv[b].x_upper[sl],
            z if empty[b] else X0[b],
            z if empty[b] else L[b],
            z if empty[b] else U[b],
            empty[b],
        )
        for b in range(B)
    ]


def segment_data(robot, paths, n_grid: int = 100, constraints=None, n_starts: int = 16) -> list[SegmentData]:
    """SegmentData of whole paths [0, 1]: batched dynamics, two backward passes, 2 x ``n_starts`` profiles."""
    out: list[SegmentData] = []
    for planes, rows in plane_chunks(robot, paths, n_grid, constraints):
        out += _segments(planes, rows, 0, planes[0].n_grid, n_starts)
    return out


def grid_segment_data(robot, path, grid, constraints=None, n_starts: int = 16) -> SegmentData:
    """SegmentData of a whole path on the given grid (e.g. the grid a profile on it was timed on)."""
    plane = phase_plane(robot, path, grid=grid, constraints=constraints)
    rows = plane.rows
    stacked = type(rows)(rows.P[None], rows.R[None], rows.W[None], rows.xcap[None])
    return _segments([plane], stacked, 0, plane.n_grid, n_starts)[0]


def segment_grid(n_grid: int, splits=()) -> np.ndarray:
    """The grid of a primitive in a library: ``n_grid`` equal steps with its switch points inserted."""
    return make_grid(n_grid, 1.0, sorted({float(s) for s in splits}))


def split_point(s: float, n_grid: int) -> float:
    """Where a primitive's segments split for a switch at ``s``: the point of its ``n_grid`` equal steps
    that ``s`` rounds to (``segment_grid`` merges points within 1e-12 of one), else ``s`` itself. Switches
    are stored at this value, so that they meet the segments' ends exactly."""
    k = round(float(s) * n_grid)
    g = k / n_grid
    return float(g) if abs(g - s) <= 1e-12 else float(s)


def split_segment_data(
    robot, path, splits, n_grid: int = 100, constraints=None, n_starts: int = 16
) -> list[SegmentData]:
    """SegmentData of the segments between consecutive ``splits`` (switch points, with 0 and 1; points
    that the grid merges give one split)."""
    points = sorted({0.0, 1.0, *(float(s) for s in splits)})
    plane = phase_plane(robot, path, grid=segment_grid(n_grid, points), constraints=constraints)
    rows = plane.rows
    stacked = type(rows)(rows.P[None], rows.R[None], rows.W[None], rows.xcap[None])
    idx = sorted({plane.index(p) for p in points})
    return [_segments([plane], stacked, a, b, n_starts)[0] for a, b in zip(idx[:-1], idx[1:])]
