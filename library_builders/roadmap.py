"""Roadmaps in joint space and the tangent-consistent primitives built along their edges.

The roadmap is a k-nearest PRM: configurations drawn with OMPL's random number generator under a local
seed, kept where the validity checker accepts them, joined to their k nearest neighbours (a k-d tree).
OMPL's own PRM grows its roadmap for a time budget in a background thread, which no seed makes
reproducible; a library must be the same for the same seed on any machine and worker count
(docs/DESIGN.md, decision 8).

Each vertex carries one unit tangent direction; every primitive through a vertex is tangent to it there
(docs/DESIGN.md, decision 4), so two primitives that pass through the vertex in the same direction satisfy
condition (ii) of Theorem 1 and switch at speed; turns back are stop-only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ompl import util as ou
from scipy.spatial import cKDTree

from pathgraph.errors import InputError
from pathgraph.geometry.path import HermitePath
from pathgraph.library.switching import MIN_ALIGNMENT


@dataclass(frozen=True)
class Roadmap:
    """Vertices (V, dof), unit tangents (V, dof) and undirected edges (E, 2) with i < j, sorted."""

    vertices: np.ndarray
    tangents: np.ndarray
    edges: np.ndarray


def sample_configurations(
    lower: np.ndarray, upper: np.ndarray, count: int, valid_many, seed: int, max_draws: int | None = None
) -> np.ndarray:
    """``count`` valid configurations drawn uniformly in [lower, upper] with OMPL's RNG (local seed)."""
    rng = ou.RNG(int(seed) % (2**32 - 1) + 1)
    dof = lower.size
    out: list[np.ndarray] = []
    drawn = 0
    max_draws = max_draws or 200 * count + 1000
    while len(out) < count:
        n = min(max(2 * (count - len(out)), 64), max_draws - drawn)
        if n <= 0:
            raise InputError(
                f"only {len(out)} of {count} random configurations are valid after {drawn} draws "
                "(is the robot in collision everywhere?)"
            )
        batch = np.array([[rng.uniformReal(lower[j], upper[j]) for j in range(dof)] for _ in range(n)])
        drawn += n
        ok = valid_many(batch)
        out.extend(batch[ok])
    return np.array(out[:count])


def vertex_tangents(vertices: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Each vertex's tangent: the principal direction of its unit edge directions (sign: first nonzero
    component positive), so straight-through neighbours are the best aligned."""
    V, dof = vertices.shape
    dirs: list[list[np.ndarray]] = [[] for _ in range(V)]
    for i, j in edges:
        d = vertices[j] - vertices[i]
        d = d / np.linalg.norm(d)
        dirs[i].append(d)
        dirs[j].append(-d)
    t = np.zeros((V, dof))
    for v in range(V):
        if not dirs[v]:
            t[v, 0] = 1.0
            continue
        _, _, vt = np.linalg.svd(np.array(dirs[v]), full_matrices=False)
        d = vt[0]
        k = int(np.flatnonzero(np.abs(d) > 1e-12)[0])
        t[v] = d if d[k] > 0 else -d
    return t


def neighbours(vertices: np.ndarray, k: int) -> np.ndarray:
    """Indices (V, k) of each vertex's k nearest other vertices, nearest first (-1 where fewer exist)."""
    kk = min(k + 1, len(vertices))
    _, idx = cKDTree(vertices).query(vertices, kk)
    idx = np.asarray(idx).reshape(len(vertices), kk)
    out = np.full((len(vertices), k), -1, dtype=np.int64)
    for i, row in enumerate(idx):
        row = [int(j) for j in row if j != i][:k]
        out[i, : len(row)] = row
    return out


def build_roadmap(vertices: np.ndarray, k: int, extra_edges=()) -> Roadmap:
    """Join every vertex to its k nearest neighbours (and the ``extra_edges`` pairs); tangents from the
    neighbourhoods."""
    if len(vertices) < 2:
        raise InputError("a roadmap needs at least 2 vertices")
    nb = neighbours(vertices, k)
    pairs = {(min(i, int(j)), max(i, int(j))) for i, row in enumerate(nb) for j in row if j >= 0}
    pairs |= {(int(min(i, j)), int(max(i, j))) for i, j in extra_edges if i != j}
    edges = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
    return Roadmap(vertices, vertex_tangents(vertices, edges), edges)


def edge_ranks(vertices: np.ndarray, edges: np.ndarray, k: int) -> np.ndarray:
    """Per edge (i, j), how near the two are as neighbours: the smaller of j's place in i's list of
    nearest vertices and i's in j's (0 = nearest; k for edges outside both lists, e.g. added ones)."""
    nb = neighbours(vertices, k)
    place = [{int(j): r for r, j in enumerate(row) if j >= 0} for row in nb]
    return np.array([min(place[i].get(int(j), k), place[j].get(int(i), k)) for i, j in edges], dtype=np.int64)


def edge_path(roadmap: Roadmap, i: int, j: int) -> HermitePath | None:
    """The primitive from vertex i to vertex j: a cubic Hermite segment tangent to both vertices'
    directions, with |q'| equal to the chord length at both ends; None if an end is badly aligned."""
    qi, qj = roadmap.vertices[i], roadmap.vertices[j]
    chord = qj - qi
    length = float(np.linalg.norm(chord))
    ci, cj = float(roadmap.tangents[i] @ chord) / length, float(roadmap.tangents[j] @ chord) / length
    if abs(ci) < MIN_ALIGNMENT or abs(cj) < MIN_ALIGNMENT:
        return None
    return HermitePath(qi, qj, np.sign(ci) * length * roadmap.tangents[i], np.sign(cj) * length * roadmap.tangents[j])


def reverse(path: HermitePath) -> HermitePath:
    """The same curve traversed backwards: q(s) -> q(1 - s)."""
    return HermitePath(path.q1, path.q0, -path.dq1, -path.dq0)
