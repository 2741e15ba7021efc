"""Joint-space paths q(s), s in [0, 1]: any object callable as ``path(s, order)`` (toppra's protocol)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pathgraph._text import plural
from pathgraph._validate import finite_array
from pathgraph.errors import PathError

_S_TOL = 1e-9


@njit(cache=True)
def _spline_jet(x, coeffs, s, q, dq, ddq):
    """(q, q', q'') of a piecewise cubic (knots x, coefficients (intervals, 4, dof), highest power first)
    at the points s, into the (len(s), dof) outputs: the arithmetic of the numpy form, row by row."""
    last = x.size - 2
    dof = coeffs.shape[2]
    for r in range(s.size):
        sr = s[r]
        i = np.searchsorted(x, sr, side="right") - 1
        if i < 0:
            i = 0
        elif i > last:
            i = last
        t = sr - x[i]
        for j in range(dof):
            c0 = coeffs[i, 0, j]
            c1 = coeffs[i, 1, j]
            c2 = coeffs[i, 2, j]
            c3 = coeffs[i, 3, j]
            a = c0 * t
            q[r, j] = ((a + c1) * t + c2) * t + c3
            dq[r, j] = (3.0 * a + 2.0 * c1) * t + c2
            ddq[r, j] = 6.0 * a + 2.0 * c1


#: The end conditions of a :class:`SplinePath`, as scipy's CubicSpline names them: the third derivative
#: continuous across the second and the second-to-last knots, the second derivative zero, the first zero.
SPLINE_ENDS = ("not-a-knot", "natural", "clamped")


@njit(cache=True)
def _spline_coefficients(x, y, start, end, c):  # pragma: no cover - compiled
    """The C² cubic through (x[i], y[i]) (n >= 2 knots, y (n, dof)) with end conditions ``start``, ``end``
    (indices into SPLINE_ENDS): coefficients into c (n - 1, 4, dof), highest power first, in powers of
    s - x[i] — scipy's CubicSpline (its slopes from the same tridiagonal system, solved by elimination: the
    system is diagonally dominant but for not-a-knot's end rows, whose elimination keeps a positive pivot;
    three knots with not-a-knot at both ends are one parabola, as scipy makes them)."""
    n, dof = y.shape
    dx = np.empty(n - 1)
    for i in range(n - 1):
        dx[i] = x[i + 1] - x[i]
    slope = np.empty((n - 1, dof))
    for i in range(n - 1):
        for j in range(dof):
            slope[i, j] = (y[i + 1, j] - y[i, j]) / dx[i]
    sd = np.empty((n, dof))  # the first derivative at the knots
    if n == 3 and start == 0 and end == 0:  # one parabola: y' linear, through the two chords' midpoints
        for j in range(dof):
            a = (slope[1, j] - slope[0, j]) / (x[2] - x[0])  # half the second derivative
            sd[0, j] = slope[0, j] - a * dx[0]
            sd[1, j] = slope[0, j] + a * dx[0]
            sd[2, j] = slope[1, j] + a * dx[1]
    else:
        lo, di, up = np.zeros(n), np.empty(n), np.zeros(n)
        b = np.empty((n, dof))
        for i in range(1, n - 1):
            lo[i], di[i], up[i] = dx[i], 2.0 * (dx[i - 1] + dx[i]), dx[i - 1]
            for j in range(dof):
                b[i, j] = 3.0 * (dx[i] * slope[i - 1, j] + dx[i - 1] * slope[i, j])
        if start == 0 and n > 2:
            d = x[2] - x[0]
            di[0], up[0] = dx[1], d
            for j in range(dof):
                b[0, j] = ((dx[0] + 2.0 * d) * dx[1] * slope[0, j] + dx[0] * dx[0] * slope[1, j]) / d
        elif start == 2:
            di[0], up[0] = 1.0, 0.0
            b[0, :] = 0.0
        else:  # natural (or not-a-knot with two knots: the line)
            di[0], up[0] = 2.0 * dx[0], dx[0]
            for j in range(dof):
                b[0, j] = 3.0 * (y[1, j] - y[0, j])
        m = n - 1
        if end == 0 and n > 2:
            d = x[m] - x[m - 2]
            lo[m], di[m] = d, dx[m - 2]
            for j in range(dof):
                b[m, j] = (
                    dx[m - 1] * dx[m - 1] * slope[m - 2, j] + (2.0 * d + dx[m - 1]) * dx[m - 2] * slope[m - 1, j]
                ) / d
        elif end == 2:
            lo[m], di[m] = 0.0, 1.0
            b[m, :] = 0.0
        else:
            lo[m], di[m] = dx[m - 1], 2.0 * dx[m - 1]
            for j in range(dof):
                b[m, j] = 3.0 * (y[m, j] - y[m - 1, j])
        for i in range(1, n):  # forward elimination
            f = lo[i] / di[i - 1]
            di[i] -= f * up[i - 1]
            for j in range(dof):
                b[i, j] -= f * b[i - 1, j]
        for j in range(dof):
            sd[m, j] = b[m, j] / di[m]
        for i in range(m - 1, -1, -1):
            for j in range(dof):
                sd[i, j] = (b[i, j] - up[i] * sd[i + 1, j]) / di[i]
    for i in range(n - 1):
        for j in range(dof):
            t = (sd[i, j] + sd[i + 1, j] - 2.0 * slope[i, j]) / dx[i]
            c[i, 0, j] = t / dx[i]
            c[i, 1, j] = (slope[i, j] - sd[i, j]) / dx[i] - t
            c[i, 2, j] = sd[i, j]
            c[i, 3, j] = y[i, j]


@njit(cache=True)
def _spline_eval(x, coeffs, s, order, out):  # pragma: no cover - compiled
    """The ``order``-th derivative (0-3) of the piecewise cubic at the points s into out (len(s), dof):
    :func:`_spline_jet`'s arithmetic (the same values), the third derivative 6 c0."""
    last = x.size - 2
    for r in range(s.size):
        i = np.searchsorted(x, s[r], side="right") - 1
        i = 0 if i < 0 else (last if i > last else i)
        t = s[r] - x[i]
        for j in range(coeffs.shape[2]):
            c0, c1, c2, c3 = coeffs[i, 0, j], coeffs[i, 1, j], coeffs[i, 2, j], coeffs[i, 3, j]
            a = c0 * t
            if order == 0:
                out[r, j] = ((a + c1) * t + c2) * t + c3
            elif order == 1:
                out[r, j] = (3.0 * a + 2.0 * c1) * t + c2
            elif order == 2:
                out[r, j] = 6.0 * a + 2.0 * c1
            else:
                out[r, j] = 6.0 * c0


class Path:
    """Base of pathgraph's paths. ``path(s, order)`` gives the exact ``order``-th derivative in s.

    ``s`` may be a scalar (result shape (dof,)) or an array (result shape (len(s), dof)).
    """

    dof: int
    path_interval = (0.0, 1.0)

    def __call__(self, s, order: int = 0) -> np.ndarray:
        if order not in (0, 1, 2, 3):
            raise PathError(f"order must be 0, 1, 2 or 3, got {order!r}")
        try:
            arr = np.asarray(s, dtype=float)
        except (TypeError, ValueError):
            raise PathError(f"path parameter s must be numeric, got {s!r}") from None
        if not np.all(np.isfinite(arr)):
            raise PathError("path parameter s must be finite")
        if arr.size and (arr.min() < -_S_TOL or arr.max() > 1.0 + _S_TOL):
            raise PathError(f"path parameter s must lie in [0, 1], got [{arr.min():.6g}, {arr.max():.6g}]")
        flat = np.clip(arr.reshape(-1), 0.0, 1.0)
        out = self._eval(flat, order)
        return out[0] if arr.ndim == 0 else out.reshape(arr.shape + (self.dof,))

    def _eval(self, s: np.ndarray, order: int) -> np.ndarray:  # (n,) -> (n, dof)
        raise NotImplementedError

    def jet(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q', q'') at the points of the 1-D array ``s`` in one call (each (len(s), dof))."""
        s = self._check_s(s)
        return self._eval(s, 0), self._eval(s, 1), self._eval(s, 2)

    def _check_s(self, s) -> np.ndarray:
        arr = np.asarray(s, dtype=float).reshape(-1)
        if not np.all(np.isfinite(arr)) or (arr.size and (arr.min() < -_S_TOL or arr.max() > 1.0 + _S_TOL)):
            raise PathError("path parameters s must be finite and lie in [0, 1]")
        return np.clip(arr, 0.0, 1.0)

    # toppra's Interpolator names, so a pathgraph path serves toppra's constraints unchanged
    def eval(self, s) -> np.ndarray:
        return self(s, 0)

    def evald(self, s) -> np.ndarray:
        return self(s, 1)

    def evaldd(self, s) -> np.ndarray:
        return self(s, 2)

    @property
    def start(self) -> np.ndarray:
        return self(0.0)

    @property
    def end(self) -> np.ndarray:
        return self(1.0)

    def length(self, n: int = 256) -> float:
        """Joint-space arc length (Gauss-Legendre quadrature of |q'(s)|)."""
        x, w = np.polynomial.legendre.leggauss(n)
        return float(0.5 * np.sum(w * np.linalg.norm(self(0.5 * (x + 1.0), 1), axis=1)))


class LinearPath(Path):
    """q(s) = q0 + s (q1 - q0) (eq. 14)."""

    def __init__(self, q0, q1):
        self.q0 = finite_array(q0, "q0", ndim=1, error=PathError)
        self.q1 = finite_array(q1, "q1", shape=self.q0.shape, error=PathError)
        self.dof = self.q0.size
        self.direction = self.q1 - self.q0

    def _eval(self, s, order):
        if order == 0:
            return self.q0 + s[:, None] * self.direction
        if order == 1:
            return np.broadcast_to(self.direction, (s.size, self.dof)).copy()
        return np.zeros((s.size, self.dof))

    def __repr__(self):
        return f"LinearPath({self.q0.tolist()}, {self.q1.tolist()})"


class PolynomialPath(Path):
    """q_j(s) = sum_k coeffs[j, k] s^k: one row per joint, increasing powers of s (as the paper's q_A)."""

    def __init__(self, coeffs):
        c = finite_array(coeffs, "coeffs", error=PathError)
        if c.ndim != 2 or c.shape[1] < 1:
            raise PathError(f"coeffs must be a (dof, degree + 1) array, got shape {c.shape}")
        self.coeffs = c
        self.dof = c.shape[0]
        self._derivs = [c]
        for _ in range(3):
            d = self._derivs[-1]
            k = np.arange(1, d.shape[1])
            self._derivs.append(d[:, 1:] * k if d.shape[1] > 1 else np.zeros((self.dof, 1)))

    def _eval(self, s, order):
        c = self._derivs[order]
        out = np.zeros((s.size, self.dof)) + c[:, -1]
        for k in range(c.shape[1] - 2, -1, -1):  # Horner
            out = out * s[:, None] + c[:, k]
        return out

    def __repr__(self):
        return f"PolynomialPath({self.coeffs.tolist()})"

    @staticmethod
    def jets_into(polys, s: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> None:
        """(q, q', q'') of PolynomialPaths of one degree at the checked points ``s``, all at once, into the
        (B, len(s), dof) arrays ``q``, ``dq``, ``ddq``: :meth:`_eval`'s Horner steps over the batch (the same
        floating-point operations, so the same values)."""
        for order, out in enumerate((q, dq, ddq)):
            C = np.stack([p._derivs[order] for p in polys])  # (B, dof, degree + 1 - order)
            acc = np.zeros((len(polys), s.size, C.shape[1])) + C[:, None, :, -1]
            for k in range(C.shape[2] - 2, -1, -1):
                acc = acc * s[None, :, None] + C[:, None, :, k]
            out[...] = acc


class SplinePath(Path):
    """C² cubic spline through ``waypoints`` (rows), knots by chord length (or uniform) scaled to [0, 1]."""

    def __init__(self, waypoints, knots: str | np.ndarray = "chord", bc_type="not-a-knot"):
        w = finite_array(waypoints, "waypoints", ndim=2, error=PathError)
        if w.shape[1] == 0:
            raise PathError("waypoints have no joints (shape {})".format(w.shape))
        if w.shape[0] < 2:
            raise PathError(f"a spline needs at least 2 waypoints, got {w.shape[0]}")
        if isinstance(knots, str):
            if knots == "chord":
                seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
                if np.any(seg <= 1e-12 * max(1.0, float(np.abs(w).max()))):
                    raise PathError("consecutive waypoints coincide; remove duplicates or pass knots")
                u = np.concatenate([[0.0], np.cumsum(seg)])
            elif knots == "uniform":
                u = np.arange(w.shape[0], dtype=float)
            else:
                raise PathError(f"knots must be 'chord', 'uniform' or an array, got {knots!r}")
        else:
            u = finite_array(knots, "knots", shape=(w.shape[0],), error=PathError)
        if np.any(np.diff(u) <= 0):
            raise PathError("knots must be strictly increasing")
        u = (u - u[0]) / (u[-1] - u[0])
        if not isinstance(bc_type, str) or bc_type not in SPLINE_ENDS:
            raise PathError(f"cannot build spline: bc_type must be one of {SPLINE_ENDS}, got {bc_type!r}")
        self.waypoints = w
        self.knots = u
        self.bc_type = bc_type
        self.dof = w.shape[1]
        kind = SPLINE_ENDS.index("natural" if w.shape[0] == 2 else bc_type)  # two waypoints: the line
        self._coeffs = np.empty((w.shape[0] - 1, 4, self.dof))  # (intervals, 4, dof), highest power first
        _spline_coefficients(u, np.array(w, dtype=float, order="C"), kind, kind, self._coeffs)  # (a writable copy)
        if not np.all(np.isfinite(self._coeffs)):
            raise PathError("cannot build spline: its coefficients are not finite (knots too close?)")

    def _eval(self, s, order):
        out = np.empty((s.size, self.dof))
        _spline_eval(self.knots, self._coeffs, np.array(s, dtype=float), order, out)  # (a copy: writable, C)
        return out

    def jet(self, s):
        """(q, q', q'') from the spline's piecewise coefficients (one compiled pass over the points)."""
        s = self._check_s(s)
        out = np.empty((3, s.size, self.dof))
        self._jet_into(s, out[0], out[1], out[2])
        return out[0], out[1], out[2]

    def _jet_into(self, s, q, dq, ddq) -> None:
        """``jet`` of checked points ``s`` written into the (len(s), dof) arrays q, dq, ddq."""
        _spline_jet(self.knots, self._coeffs, s, q, dq, ddq)

    def __repr__(self):
        return f"SplinePath({self.waypoints.shape[0]} waypoints, dof={self.dof})"


@njit(cache=True, inline="always")
def _horner(C, x, q, r):
    """Row r of q = the polynomial path of coefficients C (dof, degree + 1) at x: PolynomialPath._eval's
    arithmetic, operation for operation (the same values)."""
    d = C.shape[1] - 1
    for j in range(C.shape[0]):
        v = 0.0 + C[j, d]
        for k in range(d - 1, -1, -1):
            v = v * x + C[j, k]
        q[r, j] = v


@njit(cache=True)
def polynomial_samples(C, s0, res, max_samples):  # pragma: no cover - compiled
    """pathgraph.geometry.collision's CollisionChecker._samples of the polynomial path of coefficients C (dof,
    degree + 1), compiled: (s, q, status, interval) —
    status 0 done, 1 a step narrower than 1e-12 still moves more than ``res`` at that interval (a jump),
    2 more than ``max_samples`` needed. The same refinement and the same floating-point values as the
    numpy loop (each bad step split into m equal sub-steps, s_i + (s_i+1 - s_i) k / m)."""
    s = s0.copy()
    n, dof = s.size, C.shape[0]
    q = np.empty((n, dof))
    for r in range(n):
        _horner(C, s[r], q, r)
    while True:
        n = s.size
        m = np.ones(n - 1, dtype=np.int64)
        extra, msum, worst, at = 0, 0, np.inf, -1
        for i in range(n - 1):
            step = 0.0
            for j in range(dof):
                step = max(step, abs(q[i + 1, j] - q[i, j]))
            if step > res:
                width = s[i + 1] - s[i]
                if width < 1e-12 and width < worst:
                    worst, at = width, i
                m[i] = math.ceil(step / res * (1 + 1e-12))
                msum += m[i]
                extra += m[i] - 1
        if at >= 0:
            return s, q, 1, at
        if extra == 0:
            return s, q, 0, -1
        if n + msum > max_samples:
            return s, q, 2, -1
        s2 = np.empty(n + extra)
        q2 = np.empty((n + extra, dof))
        r = 0
        for i in range(n):
            s2[r] = s[i]
            q2[r] = q[i]
            r += 1
            if i < n - 1:
                for k in range(1, m[i]):
                    s2[r] = s[i] + (s[i + 1] - s[i]) * k / m[i]
                    _horner(C, s2[r], q2, r)
                    r += 1
        s, q = s2, q2


class HermitePath(Path):
    """Cubic Hermite segment from q0 to q1 with derivatives dq0 = q'(0), dq1 = q'(1) (w.r.t. s)."""

    def __init__(self, q0, q1, dq0, dq1):
        self.q0 = finite_array(q0, "q0", ndim=1, error=PathError)
        n = self.q0.shape
        self.q1 = finite_array(q1, "q1", shape=n, error=PathError)
        self.dq0 = finite_array(dq0, "dq0", shape=n, error=PathError)
        self.dq1 = finite_array(dq1, "dq1", shape=n, error=PathError)
        self.dof = n[0]
        # power-basis coefficients: q(s) = a0 + a1 s + a2 s^2 + a3 s^3
        d = self.q1 - self.q0
        coeffs = np.stack([self.q0, self.dq0, 3 * d - 2 * self.dq0 - self.dq1, -2 * d + self.dq0 + self.dq1], axis=1)
        self._poly = PolynomialPath(coeffs)

    def _eval(self, s, order):
        return self._poly._eval(s, order)

    def __repr__(self):
        return f"HermitePath({self.q0.tolist()} -> {self.q1.tolist()})"


class PiecewisePath(Path):
    """Paths joined end to end: piece k runs over [breaks[k], breaks[k+1]] of s (each piece on its own
    [0, 1]). Derivatives are exact; the joint is C¹ where dq_k(1) / h_k = dq_{k+1}(0) / h_{k+1}
    (h the pieces' shares of s), which ``chain`` arranges for pieces meeting with parallel tangents."""

    def __init__(self, pieces, breaks):
        self.pieces = list(pieces)
        if len(self.pieces) < 1:
            raise PathError("a piecewise path needs at least one piece")
        self.dof = int(self.pieces[0].dof)
        for p in self.pieces:
            check_path(p, self.dof)
        b = finite_array(breaks, "breaks", shape=(len(self.pieces) + 1,), error=PathError)
        if abs(b[0]) > 1e-12 or abs(b[-1] - 1) > 1e-12 or np.any(np.diff(b) <= 0):
            raise PathError("breaks must increase strictly from 0 to 1, one more than the pieces")
        self.breaks = b
        for a, c in zip(self.pieces[:-1], self.pieces[1:]):
            if np.linalg.norm(a(1.0) - c(0.0)) > 1e-9:
                raise PathError("consecutive pieces must meet: piece end and next start differ")

    @classmethod
    def chain(cls, pieces) -> "PiecewisePath":
        """Pieces whose tangents at the joints are parallel, with s shares proportional to |q'| at the
        joints so that q'(s) is continuous there."""
        pieces = list(pieces)
        # share_k ∝ |dq_k(1)| chained: h_{k+1} = h_k |dq_{k+1}(0)| / |dq_k(1)|
        h = [1.0]
        for a, c in zip(pieces[:-1], pieces[1:]):
            h.append(h[-1] * np.linalg.norm(c(0.0, 1)) / np.linalg.norm(a(1.0, 1)))
        h = np.array(h) / np.sum(h)
        return cls(pieces, np.concatenate([[0.0], np.cumsum(h)[:-1], [1.0]]))

    def _eval(self, s, order):
        k = np.clip(np.searchsorted(self.breaks, s, side="right") - 1, 0, len(self.pieces) - 1)
        out = np.empty((s.size, self.dof))
        for i, piece in enumerate(self.pieces):
            m = k == i
            if m.any():
                h = self.breaks[i + 1] - self.breaks[i]
                out[m] = piece(np.clip((s[m] - self.breaks[i]) / h, 0.0, 1.0), order) / h**order
        return out

    def __repr__(self):
        return f"PiecewisePath({plural(len(self.pieces), 'piece')})"


class SubPath(Path):
    """The part [a, b] of another path, on its own [0, 1]: q(σ) = base(a + (b - a) σ)."""

    def __init__(self, base, a: float, b: float):
        check_path(base)
        if not (0.0 <= a < b <= 1.0):
            raise PathError(f"a sub-path needs 0 <= a < b <= 1, got a = {a}, b = {b}")
        self.base, self.a, self.b = base, float(a), float(b)
        self.dof = int(base.dof)

    def _eval(self, s, order):
        h = self.b - self.a
        return self.base(np.clip(self.a + h * s, 0.0, 1.0), order) * h**order

    def __repr__(self):
        return f"SubPath({self.base!r}, {self.a:.6g}, {self.b:.6g})"


def path_jet(path, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q', q'') of any path at the points ``s``: its ``jet`` in one call where it has one (pathgraph's
    paths), else ``path(s, 0)``, ``path(s, 1)``, ``path(s, 2)``."""
    jet = getattr(path, "jet", None)
    return jet(s) if jet is not None else (path(s, 0), path(s, 1), path(s, 2))


def check_path(path, dof: int | None = None):
    """``path`` if it follows the protocol (callable, ``dof``, values finite), else a PathError."""
    if not callable(path) or not hasattr(path, "dof"):
        raise PathError(f"a path must be callable as path(s, order) and have .dof, got {type(path).__name__}")
    if dof is not None and int(path.dof) != dof:
        raise PathError(f"path has {path.dof} joints, the robot has {dof}")
    return path


def path_to_dict(path) -> dict:
    """A JSON-ready description of a pathgraph path (what a library stores for user primitives)."""
    if isinstance(path, LinearPath):
        return {"type": "linear", "q0": path.q0.tolist(), "q1": path.q1.tolist()}
    if isinstance(path, HermitePath):
        return {
            "type": "hermite",
            "q0": path.q0.tolist(),
            "q1": path.q1.tolist(),
            "dq0": path.dq0.tolist(),
            "dq1": path.dq1.tolist(),
        }
    if isinstance(path, PolynomialPath):
        return {"type": "polynomial", "coeffs": path.coeffs.tolist()}
    if isinstance(path, SplinePath):
        return {
            "type": "spline",
            "waypoints": path.waypoints.tolist(),
            "knots": path.knots.tolist(),
            "bc_type": path.bc_type,
        }
    if isinstance(path, PiecewisePath):
        return {"type": "piecewise", "pieces": [path_to_dict(p) for p in path.pieces], "breaks": path.breaks.tolist()}
    if isinstance(path, SubPath):
        return {"type": "sub", "base": path_to_dict(path.base), "a": path.a, "b": path.b}
    raise PathError(
        f"cannot store a {type(path).__name__}: use LinearPath, PolynomialPath, SplinePath, "
        "HermitePath, PiecewisePath or SubPath"
    )


def path_from_dict(d: dict) -> Path:
    """The path ``path_to_dict`` described."""
    try:
        kind = d["type"]
        if kind == "linear":
            return LinearPath(d["q0"], d["q1"])
        if kind == "hermite":
            return HermitePath(d["q0"], d["q1"], d["dq0"], d["dq1"])
        if kind == "polynomial":
            return PolynomialPath(d["coeffs"])
        if kind == "spline":
            return SplinePath(d["waypoints"], knots=np.asarray(d["knots"]), bc_type=d.get("bc_type", "not-a-knot"))
        if kind == "piecewise":
            return PiecewisePath([path_from_dict(p) for p in d["pieces"]], d["breaks"])
        if kind == "sub":
            return SubPath(path_from_dict(d["base"]), d["a"], d["b"])
    except (KeyError, TypeError) as exc:
        raise PathError(f"malformed path description {d!r}: {exc}") from None
    raise PathError(f"unknown path type {d.get('type')!r}")
