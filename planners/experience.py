"""Learning from answers (experience): the path of a certified fallback plan becomes library primitives.

A fallback answer (RRTConnect, smoothed, timed, certified) is knowledge the library did not hold. Its path
is split into primitives of modest length — at most :data:`MAX_LENGTH` rad of joint-space arc length each,
cut at parameter values of equal arc length — of kind ``"learned"``, with:

* reach-avoid data (``pathgraph.library.segment``) with the library's ``n_grid`` and ``n_starts``: n_grid
  intervals per primitive of at most 1.5 rad, at least as fine per radian as the fallback's own grid;
* switches between consecutive pieces: at speed where the tangents agree (cuts inside a smooth spline),
  stop-only at a polyline's corners;
* switches into the library: endpoints that coincide with library primitives' endpoints (a k-d tree,
  ``pathgraph.library.switching.find_endpoint_switches``) and meetings anywhere along library primitives
  (``pathgraph.library.switching.user_switches``: ``find_switches`` on the candidate pairs). A library
  primitive met inside is split there: its segments are recomputed with the new switch point.

The learned primitives' endpoints are nodes of the new library's graph, so a planner built on it
(planners.attach.NodeIndex) attaches later queries there.

Bounded: only certified fallback answers are learned, each learned primitive is checked for collision in
the query's scene, and a path the library already covers is not added: the same start, goal and scene
re-planned on the library alone (``fallback=False``) giving an ok plan within :data:`COVER_TOLERANCE` of
the fallback's duration.

Plain functions over the library data (a :class:`pathgraph.library.data.LibraryData`, never modified: a new one
is returned). A library file, if given, is written in one transaction by
:meth:`pathgraph.library.storage.LibraryFile.add_learned`; otherwise the learned data lives in memory only.
The builders' switch search is reused as the builder runs it (imported when first needed: the builders
sit above the planners).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from pathgraph.errors import PathgraphError
from pathgraph.geometry.path import HermitePath, LinearPath, PiecewisePath, SubPath, path_from_dict, path_to_dict
from pathgraph.geometry.scene import Scene
from pathgraph.library.segment import segment_data, split_point, split_segment_data
from pathgraph.library.storage import LibraryFile, extended_digest
from pathgraph.library.switching import find_endpoint_switches, tangent_ratio, user_switches

__all__ = [
    "MAX_LENGTH",
    "COVER_TOLERANCE",
    "Learned",
    "learnable",
    "learned_primitives",
    "learned_switches",
    "learned_segments",
    "covered",
    "learn_from",
    "learn",
]

#: Joint-space arc length of a learned primitive at most (rad): the planner's exact pass gives a path made
#: at query time n_grid·refine grid steps per 1.5 rad, a library primitive n_grid·refine steps in all.
MAX_LENGTH = 1.5
#: A path is covered when the library alone answers the query within this share of the fallback's duration.
COVER_TOLERANCE = 0.05
#: Ends closer than this meet (as the builder's SWITCH_TOL); switch parameters this close to 0 or 1 are ends.
MEET_TOL = 1e-9
#: Options of the query that the covering re-plan keeps (it is a library-only query otherwise).
REPLAN_OPTIONS = ("dt", "max_expansions", "dominance", "timeout")


@dataclass(frozen=True)
class Learned:
    """What :func:`learn_from` did: the library after it (the one given, if nothing was added), how many
    primitives it added and why (``"learned"``, or the reason nothing was)."""

    library: object
    added: int
    reason: str


def learnable(plan) -> str | None:
    """None if ``plan`` is a certified fallback answer with a path, else why it is not learned."""
    if not getattr(plan, "ok", False):
        return "the plan is not ok"
    if not str(getattr(plan, "method", "")).startswith("fallback"):
        return f"a {plan.method!r} answer: only fallback answers are learned"
    cert = getattr(plan, "certificate", None)
    if cert is None or not cert.passed:
        return "the plan is not certified"
    if not plan.pieces:
        return "the plan has no path"
    return None


def _part(path, a: float, b: float):
    """``path`` on [a, b], as a path on [0, 1] of its own (exact: a line stays a line)."""
    if a == 0.0 and b == 1.0:
        return path
    if isinstance(path, LinearPath):
        return LinearPath(path.q0 if a == 0.0 else path(a), path.q1 if b == 1.0 else path(b))
    if isinstance(path, SubPath):
        h = path.b - path.a
        return SubPath(path.base, path.a + h * a, path.b if b == 1.0 else path.a + h * b)
    return SubPath(path, a, b)


def split_path(path, s0: float = 0.0, s1: float = 1.0, max_length: float = MAX_LENGTH) -> list:
    """``path`` on [s0, s1] cut into the fewest parts of equal arc length at most ``max_length`` rad."""
    s = np.linspace(s0, s1, 2049)
    speed = np.linalg.norm(path(s, 1), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(s))])
    length = float(cum[-1])
    if not length > MEET_TOL:
        return []
    n = max(1, math.ceil(length / max_length - 1e-9))
    cuts = np.interp(np.linspace(0.0, length, n + 1), cum, s)
    cuts[0], cuts[-1] = s0, s1
    return [_part(path, float(a), float(b)) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


def learned_primitives(plan, library=None, max_length: float = MAX_LENGTH) -> list:
    """The paths a fallback ``plan`` adds: each piece's path (a spline, or the lines of a polyline) cut
    into parts of at most ``max_length`` rad, in the order of the plan, as the library file gives them
    back (rebuilt from their stored description). ``library`` is accepted for symmetry and unused."""
    parts = []
    for piece in plan.pieces:
        parts += split_path(piece.path, piece.s0, piece.s1, max_length)
    return [path_from_dict(path_to_dict(p)) for p in parts]


def _end(path) -> tuple:
    """(q(0), q(1), q'(0), q'(1)) of a path (read off a Hermite segment's parameters)."""
    if isinstance(path, HermitePath):
        return path.q0, path.q1, path.dq0, path.dq1
    if isinstance(path, PiecewisePath):  # a chain: its first and last pieces, rescaled
        first, last, b = _end(path.pieces[0]), _end(path.pieces[-1]), path.breaks
        return first[0], last[1], first[2] / (b[1] - b[0]), last[3] / (b[-1] - b[-2])
    return path(0.0), path(1.0), path(0.0, 1), path(1.0, 1)


def _ends(paths) -> tuple[np.ndarray, ...]:
    """Arrays of the starts, ends and end tangents of ``paths`` (find_endpoint_switches' arguments)."""
    q0, q1, d0, d1 = zip(*(_end(p) for p in paths))
    return np.array(q0), np.array(q1), np.array(d0), np.array(d1)


def _bounds(path) -> tuple[np.ndarray, np.ndarray]:
    """A box (lo, hi) holding the whole of ``path``: a cubic Hermite segment lies in the hull of its Bézier
    control points; other paths are sampled, the box widened by the largest step between samples."""
    if isinstance(path, HermitePath):
        pts = np.stack([path.q0, path.q0 + path.dq0 / 3.0, path.q1 - path.dq1 / 3.0, path.q1])
        return pts.min(axis=0), pts.max(axis=0)
    if isinstance(path, LinearPath):
        return np.minimum(path.q0, path.q1), np.maximum(path.q0, path.q1)
    if isinstance(path, PiecewisePath):
        boxes = [_bounds(p) for p in path.pieces]
        return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    pts = path(np.linspace(0.0, 1.0, 257))
    pad = float(np.max(np.abs(np.diff(pts, axis=0))))
    return pts.min(axis=0) - pad, pts.max(axis=0) + pad


def _near(library, paths, radius: float) -> list[int]:
    """Library primitives that may come within ``radius`` of the learned ``paths`` (boxes against dense
    samples of the paths, about 0.02 rad apart): the only ones find_switches needs to look at."""
    if not library.primitives:
        return []
    boxes = [_bounds(p) for p in library.primitives]
    lo = np.array([b[0] for b in boxes]) - radius
    hi = np.array([b[1] for b in boxes]) + radius
    samples = [p(np.linspace(0.0, 1.0, int(np.clip(np.ceil(p.length(32) / 0.02), 8, 2000)))) for p in paths]
    step = max(float(np.max(np.abs(np.diff(x, axis=0)))) for x in samples)  # a meeting lies this near a sample
    pts = np.concatenate(samples)
    near = np.zeros(len(boxes), bool)
    for c in range(0, len(pts), 256):
        x = pts[c : c + 256, None, :]
        near |= np.any(np.all((x >= lo[None] - step) & (x <= hi[None] + step), axis=2), axis=0)
    return [int(i) for i in np.flatnonzero(near)]


def _snap(s: float) -> float:
    return 0.0 if s < MEET_TOL else 1.0 if s > 1.0 - MEET_TOL else float(s)


def learned_switches(library, paths) -> list[tuple]:
    """Switches (a, b, s_a, s_b, ratio | None) of the learned ``paths`` (ids len(library.primitives) on):
    between consecutive pieces, at coinciding endpoints (k-d tree) and anywhere along library primitives
    (the builder's search for user primitives: find_switches on the candidate pairs of a k-d tree over
    dense samples — given only the library primitives whose bounding boxes the learned paths enter)."""
    n = len(library.primitives)
    every = [*library.primitives, *paths]
    ids = list(range(n, n + len(paths)))
    found: dict = {}

    def add(a, b, s_a, s_b, r):
        found.setdefault((int(a), int(b), float(s_a), float(s_b)), None if r is None else float(r))

    for k in range(len(paths) - 1):  # along the learned path
        a, b = paths[k], paths[k + 1]
        if np.max(np.abs(a(1.0) - b(0.0))) <= MEET_TOL:
            add(n + k, n + k + 1, 1.0, 0.0, tangent_ratio(a(1.0, 1), b(0.0, 1)))
    for a, b, r in find_endpoint_switches(*_ends(every)):  # ends on the library's ends
        if a >= n or b >= n:
            add(a, b, 1.0, 0.0, r)
    near = _near(library, paths, 1e-6)  # meetings anywhere along them
    sub = [*(library.primitives[i] for i in near), *paths]
    back = [*near, *ids]  # index in ``sub`` -> primitive id
    for a, b, s_a, s_b, r in user_switches(sub, list(range(len(near), len(sub)))):
        a, b = back[a], back[b]
        n_grid = int(library.params["n_grid"])
        s_a, s_b = split_point(_snap(s_a), n_grid), split_point(_snap(s_b), n_grid)
        if s_a > 0.0 and s_b < 1.0 and a != b:
            add(a, b, s_a, s_b, r)
    return [(*k, r) for k, r in sorted(found.items())]


def learned_segments(robot, library, paths, switches) -> dict:
    """{primitive: [SegmentData]} for the learned ``paths`` (split at their interior switch points), and
    for library primitives that a switch meets at a new interior point (recomputed with it)."""
    n = len(library.primitives)
    every = [*library.primitives, *paths]
    n_grid, n_starts = int(library.params["n_grid"]), int(library.params["n_starts"])
    points: dict[int, set] = {}
    for a, b, s_a, s_b, _ in switches:
        for p, s in ((a, s_a), (b, s_b)):
            if 0.0 < s < 1.0:
                points.setdefault(int(p), set()).add(float(s))
    out: dict = {}
    whole = [i for i in range(n, len(every)) if i not in points]
    if whole:
        for i, d in zip(whole, segment_data(robot, [every[i] for i in whole], n_grid=n_grid, n_starts=n_starts)):
            out[i] = [d]
    for p, pts in sorted(points.items()):
        if p >= n:
            out[p] = split_segment_data(robot, every[p], sorted(pts), n_grid=n_grid, n_starts=n_starts)
            continue
        old = {float(seg.s[0]) for seg in library.segments.get(p, [])[1:]}
        if pts - old:
            out[p] = split_segment_data(robot, every[p], sorted(old | pts), n_grid=n_grid, n_starts=n_starts)
    return {p: out[p] for p in sorted(out)}


def covered(planner, plan, scene=None, options: dict | None = None, tolerance: float = COVER_TOLERANCE) -> bool:
    """Does the library alone answer ``plan``'s query (its start, goal, ``scene``) with an ok plan within
    ``tolerance`` of its duration? (``planner.plan`` with ``fallback=False``; the query's ``dt``,
    ``max_expansions``, ``dominance`` and ``timeout`` are kept.)"""
    opts = dict(options or {})
    given = opts.pop("options", None)  # a PlanOptions, if the query was given one
    kept = {k: getattr(given, k) for k in REPLAN_OPTIONS if given is not None and hasattr(given, k)}
    kept.update({k: v for k, v in opts.items() if k in REPLAN_OPTIONS})
    try:
        again = planner.plan(plan.start, plan.goal, scene, fallback=False, **kept)
    except PathgraphError:
        return False
    return bool(
        again.ok
        and not str(again.method).startswith("fallback")
        and again.duration <= (1.0 + tolerance) * plan.duration
    )


def _counts(library) -> dict:
    return {
        "primitives": len(library.primitives),
        "segments": sum(len(v) for v in library.segments.values()),
        "switches": len(library.switches),
    }


def learn_from(
    library_file,
    library,
    robot,
    plan,
    *,
    planner=None,
    scene=None,
    options: dict | None = None,
    max_length: float = MAX_LENGTH,
    backend: str = "coal",
) -> Learned:
    """Learn ``plan`` into ``library``: a :class:`Learned` with the new LibraryData (or the one given).

    ``library_file``: the library's file (a path or an open :class:`LibraryFile`) to add the primitives
    to in one transaction — it must still hold ``library`` (else :class:`~pathgraph.library.storage.LibraryChanged`
    and nothing is written) — or None to learn in memory only (no file is touched; the digest is the old
    one chained with what was learned). ``planner`` (a Planner on ``library``): the covering check is
    made with it (skipped without one); ``scene``, ``options``: the query's."""
    reason = learnable(plan)
    if reason is not None:
        return Learned(library, 0, reason)
    if planner is not None and covered(planner, plan, scene, options):
        return Learned(
            library,
            0,
            f"the library already covers this path (within {COVER_TOLERANCE:.0%} of its duration without the fallback)",
        )
    paths = learned_primitives(plan, library, max_length)
    if not paths:
        return Learned(library, 0, "the plan's path has no length")
    from pathgraph.geometry.collision import make_checker

    checker = make_checker(robot, Scene.of(scene), backend)
    resolution = float(library.params["resolution"])
    if not all(checker.path_valid(p, resolution) for p in paths):
        return Learned(library, 0, "a learned primitive fails the collision check in the query's scene")
    switches = learned_switches(library, paths)
    segments = learned_segments(robot, library, paths, switches)
    n = len(library.primitives)
    prims = list(enumerate(paths, start=n))
    if library_file is None:
        digest = extended_digest(library.digest, prims, segments, switches)
    else:
        own = isinstance(library_file, (str, os.PathLike))
        f = LibraryFile.open(library_file, check=False) if own else library_file
        try:
            digest = f.add_learned(prims, segments, switches, expect=_counts(library))
        finally:
            if own:
                f.close()
    return Learned(library.with_learned(paths, segments, switches, digest), len(paths), "learned")


def learn(library_file, library, robot, plan, **kwargs):
    """The LibraryData after learning ``plan`` (``library`` itself if nothing was learned); see
    :func:`learn_from` for the arguments."""
    return learn_from(library_file, library, robot, plan, **kwargs).library
