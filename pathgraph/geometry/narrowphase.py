"""Exact narrow-phase tests of the "spheres" backend (pathgraph/geometry/sphere_checker.py), compiled:
a point's squared distance to and containment in a box, cylinder or sphere obstacle (the array form of
:func:`~pathgraph.geometry.sphere_kernels.obstacle_arrays`), separating-axis tests of two triangles (17 axes)
and of a triangle and a box (13 axes), and a triangle's closest point to a point (a triangle against a
sphere). Each test answers 0 separated (by more than ``eps``), 1 overlapping (by more than ``eps`` on every
axis) or 2 too close to tell: the backend sends only the last to coal.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["point_dist2", "point_inside", "to_frame", "tri_obstacle", "tri_tri"]


@njit(cache=True, inline="always")
def to_frame(R, i, x, y, z):
    """The vector (x, y, z) in frame i of the rotations R (n, 3, 3): R[i]ᵀ (x, y, z)."""
    return (
        R[i, 0, 0] * x + R[i, 1, 0] * y + R[i, 2, 0] * z,
        R[i, 0, 1] * x + R[i, 1, 1] * y + R[i, 2, 1] * z,
        R[i, 0, 2] * x + R[i, 1, 2] * y + R[i, 2, 2] * z,
    )


@njit(cache=True, inline="always")
def point_dist2(kind, R, P, H, o, x, y, z):
    """Squared distance from point (x, y, z) to obstacle o (0 inside)."""
    dx, dy, dz = x - P[o, 0], y - P[o, 1], z - P[o, 2]
    if kind[o] == 2:
        d = math.sqrt(dx * dx + dy * dy + dz * dz) - H[o, 0]
        return d * d if d > 0 else 0.0
    lx, ly, lz = to_frame(R, o, dx, dy, dz)
    if kind[o] == 0:
        ex = max(abs(lx) - H[o, 0], 0.0)
        ey = max(abs(ly) - H[o, 1], 0.0)
        ez = max(abs(lz) - H[o, 2], 0.0)
        return ex * ex + ey * ey + ez * ez
    er = max(math.sqrt(lx * lx + ly * ly) - H[o, 0], 0.0)
    ez = max(abs(lz) - H[o, 2], 0.0)
    return er * er + ez * ez


@njit(cache=True, inline="always")
def point_inside(kind, R, P, H, o, x, y, z, eps):
    """True if point (x, y, z) lies inside obstacle o by more than eps."""
    dx, dy, dz = x - P[o, 0], y - P[o, 1], z - P[o, 2]
    if kind[o] == 2:
        return dx * dx + dy * dy + dz * dz < (H[o, 0] - eps) ** 2 and H[o, 0] > eps
    lx, ly, lz = to_frame(R, o, dx, dy, dz)
    if kind[o] == 0:
        return abs(lx) < H[o, 0] - eps and abs(ly) < H[o, 1] - eps and abs(lz) < H[o, 2] - eps
    return math.sqrt(lx * lx + ly * ly) < H[o, 0] - eps and abs(lz) < H[o, 2] - eps


@njit(cache=True)
def _sat(T, U, axes, nax, eps):
    """Separating-axis verdict of two convex point sets T (p, 3), U (q, 3) on ``axes[:nax]``: 0 separated by
    more than eps on some axis, 1 overlapping by more than eps on every axis (they intersect), 2 neither."""
    sure = True
    for a in range(nax):
        lx, ly, lz = axes[a, 0], axes[a, 1], axes[a, 2]
        n = math.sqrt(lx * lx + ly * ly + lz * lz)
        if n < 1e-12:
            continue  # parallel edges: no axis
        t0, t1 = np.inf, -np.inf
        for k in range(T.shape[0]):
            d = (T[k, 0] * lx + T[k, 1] * ly + T[k, 2] * lz) / n
            t0, t1 = min(t0, d), max(t1, d)
        u0, u1 = np.inf, -np.inf
        for k in range(U.shape[0]):
            d = (U[k, 0] * lx + U[k, 1] * ly + U[k, 2] * lz) / n
            u0, u1 = min(u0, d), max(u1, d)
        gap = max(u0 - t1, t0 - u1)
        if gap > eps:
            return 0
        if gap > -eps:
            sure = False
    return 1 if sure else 2


@njit(cache=True, inline="always")
def _cross(a, b, out, k):
    out[k, 0] = a[1] * b[2] - a[2] * b[1]
    out[k, 1] = a[2] * b[0] - a[0] * b[2]
    out[k, 2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _tri_axis(T, U, lx, ly, lz, eps) -> int:
    """Triangles T, U on axis (lx, ly, lz), unnormalised: 0 separated by more than eps, 1 overlapping by more
    than eps, 2 neither, 3 no axis (parallel edges)."""
    n2 = lx * lx + ly * ly + lz * lz
    if n2 < 1e-24:
        return 3
    a = T[0, 0] * lx + T[0, 1] * ly + T[0, 2] * lz
    b = T[1, 0] * lx + T[1, 1] * ly + T[1, 2] * lz
    c = T[2, 0] * lx + T[2, 1] * ly + T[2, 2] * lz
    t0, t1 = min(a, b, c), max(a, b, c)
    a = U[0, 0] * lx + U[0, 1] * ly + U[0, 2] * lz
    b = U[1, 0] * lx + U[1, 1] * ly + U[1, 2] * lz
    c = U[2, 0] * lx + U[2, 1] * ly + U[2, 2] * lz
    u0, u1 = min(a, b, c), max(a, b, c)
    gap = max(u0 - t1, t0 - u1)
    tol = eps * math.sqrt(n2)  # the gap along the unit axis against eps, without dividing every projection
    if gap > tol:
        return 0
    return 2 if gap > -tol else 1


@njit(cache=True, inline="always")
def _edge(T, i):
    """Edge i of triangle T: T[i + 1] - T[i] (indices mod 3)."""
    j = (i + 1) % 3
    return T[j, 0] - T[i, 0], T[j, 1] - T[i, 1], T[j, 2] - T[i, 2]


@njit(cache=True, inline="always")
def _cross3(a, b):
    """a x b of two 3-tuples."""
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def tri_tri(T, U, eps):
    """Triangles T, U (3, 3): 0 apart, 1 intersecting, 2 too close to tell (by eps). The 17 separating axes
    (the two normals, the 9 edge x edge crosses, the 6 in-plane edge normals of a coplanar pair) made and
    tried one at a time, the normals first: a separated pair mostly ends at one of them."""
    n = _cross3(_edge(T, 0), _edge(T, 1))
    m = _cross3(_edge(U, 0), _edge(U, 1))
    sure = True
    for a in range(17):
        if a == 0:  # the normals
            axis = n
        elif a == 1:
            axis = m
        elif a < 11:  # edge x edge
            axis = _cross3(_edge(T, (a - 2) // 3), _edge(U, (a - 2) % 3))
        elif a < 14:  # in-plane edge normals (a coplanar pair)
            axis = _cross3(n, _edge(T, a - 11))
        else:
            axis = _cross3(m, _edge(U, a - 14))
        v = _tri_axis(T, U, axis[0], axis[1], axis[2], eps)
        if v == 0:
            return 0
        sure = sure and v != 2
    return 1 if sure else 2


@njit(cache=True)
def tri_obstacle(kind, R, P, H, o, T, eps, L, box, axes, e, f):
    """Triangle T (3, 3, world) against obstacle o: 0 apart, 1 intersecting, 2 too close to tell. A box by 13
    separating axes; a sphere by the triangle's closest point; a cylinder by its bounding box (apart or
    uncertain: a cylinder's contacts are left to coal)."""
    for k in range(3):  # the triangle in the obstacle's frame
        dx, dy, dz = T[k, 0] - P[o, 0], T[k, 1] - P[o, 1], T[k, 2] - P[o, 2]
        L[k, 0] = R[o, 0, 0] * dx + R[o, 1, 0] * dy + R[o, 2, 0] * dz
        L[k, 1] = R[o, 0, 1] * dx + R[o, 1, 1] * dy + R[o, 2, 1] * dz
        L[k, 2] = R[o, 0, 2] * dx + R[o, 1, 2] * dy + R[o, 2, 2] * dz
    if kind[o] == 2:
        d = _point_triangle(0.0, 0.0, 0.0, L)
        if d > H[o, 0] + eps:
            return 0
        return 1 if d < H[o, 0] - eps else 2
    for c in range(8):  # the box (a cylinder's bounding box), as its 8 corners
        box[c, 0] = H[o, 0] if c & 1 else -H[o, 0]
        box[c, 1] = H[o, 1] if c & 2 else -H[o, 1]
        box[c, 2] = H[o, 2] if c & 4 else -H[o, 2]
    for k in range(3):
        for d in range(3):
            e[k, d] = L[(k + 1) % 3, d] - L[k, d]
            f[k, d] = 1.0 if k == d else 0.0
    for k in range(3):
        for d in range(3):
            axes[k, d] = f[k, d]
    _cross(e[0], e[1], axes, 3)
    m = 4
    for i in range(3):
        for j in range(3):
            _cross(e[i], f[j], axes, m)
            m += 1
    v = _sat(L, box, axes, m, eps)
    if kind[o] == 1 and v != 0:
        return 2
    return v


@njit(cache=True)
def _point_triangle(px, py, pz, T):
    """Distance from a point to triangle T (3, 3) (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ax, ay, az = T[0, 0], T[0, 1], T[0, 2]
    abx, aby, abz = T[1, 0] - ax, T[1, 1] - ay, T[1, 2] - az
    acx, acy, acz = T[2, 0] - ax, T[2, 1] - ay, T[2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0 and d2 <= 0:
        return math.sqrt(apx * apx + apy * apy + apz * apz)
    bpx, bpy, bpz = px - T[1, 0], py - T[1, 1], pz - T[1, 2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0 and d4 <= d3:
        return math.sqrt(bpx * bpx + bpy * bpy + bpz * bpz)
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        v = d1 / (d1 - d3)
        qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
        return math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
    cpx, cpy, cpz = px - T[2, 0], py - T[2, 1], pz - T[2, 2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0 and d5 <= d6:
        return math.sqrt(cpx * cpx + cpy * cpy + cpz * cpz)
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        w = d2 / (d2 - d6)
        qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
        return math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
    va = d3 * d6 - d5 * d4
    if va <= 0 and (d4 - d3) >= 0 and (d5 - d6) >= 0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        qx = T[1, 0] + w * (T[2, 0] - T[1, 0])
        qy = T[1, 1] + w * (T[2, 1] - T[1, 1])
        qz = T[1, 2] + w * (T[2, 2] - T[1, 2])
        return math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
    den = 1.0 / (va + vb + vc)
    v, w = vb * den, vc * den
    qx, qy, qz = ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w
    return math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
