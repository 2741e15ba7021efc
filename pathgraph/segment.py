"""What a library stores per primitive so that queries never touch the grid: its reach-avoid sets for
arriving at rest and for finishing at any admissible speed, and its monotone transfer map.

The transfer map (DESIGN decision 3): from ṡ² = x0 at s = 0, the states reachable at s = 1 inside R_any
form [L(x0), U(x0)], with L and U the ends of the λ = 0 and λ = 1 profiles (eq. 6); both increase with
x0, so an interval [a, b] of entry states maps to [L(a), U(b)]. L and U are stored at ``n_starts``
points of W(R_any, 0) and interpolated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import recursion
from .sets import backward_batch, plane_chunks


@dataclass(frozen=True)
class SegmentData:
    """Per-primitive sets on the grid (bounds of ṡ²) and the transfer map samples."""

    x_rest_lo: np.ndarray        # R_rest: arrive at rest at s = 1
    x_rest_hi: np.ndarray
    x_any_lo: np.ndarray         # R_any: finish at any admissible speed
    x_any_hi: np.ndarray
    x0: np.ndarray               # transfer map: entry states at s = 0 (in W(R_any, 0))
    L: np.ndarray                # smallest reachable ṡ² at s = 1 from each x0
    U: np.ndarray                # largest
    empty: bool                  # R_any is empty: the primitive cannot be traversed at all

    def transfer(self, lo: float, hi: float) -> tuple[float, float] | None:
        """Reachable ṡ² interval at s = 1 from entry ṡ² in [lo, hi] (clipped to W(R_any, 0)), or None."""
        if self.empty:
            return None
        lo, hi = max(lo, self.x0[0]), min(hi, self.x0[-1])
        if lo > hi:
            return None
        return float(np.interp(lo, self.x0, self.L)), float(np.interp(hi, self.x0, self.U))


def segment_data(robot, paths, n_grid: int = 100, constraints=None, n_starts: int = 16) -> list[SegmentData]:
    """SegmentData of many paths: batched dynamics, two backward passes and 2 x ``n_starts`` profiles each."""
    out: list[SegmentData] = []
    for planes, rows in plane_chunks(robot, paths, n_grid, constraints):
        rest = backward_batch(planes, rows, (0.0, 0.0))
        anyv = backward_batch(planes, rows, (0.0, np.inf))
        B, it = len(planes), planes[0].n_grid
        Klo = np.stack([r.x_lower if not r.empty else np.ones(it + 1) for r in anyv])
        Khi = np.stack([r.x_upper if not r.empty else np.zeros(it + 1) for r in anyv])
        frac = np.linspace(0.0, 1.0, n_starts)
        X0 = Klo[:, :1] + frac[None, :] * (Khi[:, :1] - Klo[:, :1])
        L = np.empty((B, n_starts))
        U = np.empty((B, n_starts))
        ds = planes[0].ds
        recursion.transfer_many(rows.P, rows.R, rows.W, Klo, Khi, ds, it, X0, 0.0, L)
        recursion.transfer_many(rows.P, rows.R, rows.W, Klo, Khi, ds, it, X0, 1.0, U)
        for b in range(B):
            e = anyv[b].empty
            out.append(SegmentData(rest[b].x_lower, rest[b].x_upper, anyv[b].x_lower, anyv[b].x_upper,
                                   np.zeros(n_starts) if e else X0[b], np.zeros(n_starts) if e else L[b],
                                   np.zeros(n_starts) if e else U[b], e))
    return out
