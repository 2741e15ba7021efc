"""The library file: one SQLite database (stdlib sqlite3, WAL journal) written in transactions.

Tables: ``meta`` (schema version, robot identity and limits, scene digest, build parameters, stage
progress, completeness), ``vertices``, ``edges`` (roadmap edges and their validity), ``primitives``,
``segments`` (reach-avoid arrays and transfer maps), ``switches``; optionally ``sweep`` (the swept-volume
index, pathgraph/library/sweep.py: derived data, outside the digest). Every chunk of work is committed in
one transaction, so a build killed at any moment loses at most the chunk in flight, and a restart with
the same command resumes. The digest hashes the content in key order, independent of write order.

Primitives of kind ``"learned"`` are added to a complete library by :meth:`LibraryFile.add_learned`
(planners/experience.py: paths of certified fallback answers), with their segments and switches, in one
transaction; readers that load inside :meth:`LibraryFile.snapshot` see a library before or after it.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
from collections.abc import Iterable
from contextlib import contextmanager
from typing import NamedTuple
from urllib.parse import quote

import numpy as np

from pathgraph._files import atomic_path
from pathgraph.errors import PathgraphError
from pathgraph.geometry.path import HermitePath, path_from_dict, path_to_dict

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS vertices (id INTEGER PRIMARY KEY, q BLOB NOT NULL, tangent BLOB NOT NULL);
CREATE TABLE IF NOT EXISTS edges (id INTEGER PRIMARY KEY, i INTEGER NOT NULL, j INTEGER NOT NULL,
                                  status INTEGER);
CREATE TABLE IF NOT EXISTS primitives (id INTEGER PRIMARY KEY, kind TEXT NOT NULL, start_vertex INTEGER,
                                       end_vertex INTEGER, edge INTEGER, params BLOB NOT NULL);
CREATE TABLE IF NOT EXISTS segments (primitive INTEGER NOT NULL, s0 REAL NOT NULL, s1 REAL NOT NULL, s BLOB,
                                     rest_lo BLOB, rest_hi BLOB, any_lo BLOB, any_hi BLOB, x0 BLOB,
                                     lo_map BLOB, hi_map BLOB, empty INTEGER NOT NULL,
                                     PRIMARY KEY (primitive, s0));
CREATE TABLE IF NOT EXISTS switches (a INTEGER NOT NULL, b INTEGER NOT NULL, s_a REAL NOT NULL,
                                     s_b REAL NOT NULL, ratio REAL, at_speed INTEGER NOT NULL,
                                     PRIMARY KEY (a, b, s_a, s_b));
"""

#: the optional swept-volume index table (pathgraph/library/sweep.py)
_SWEEP_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS sweep (primitive INTEGER PRIMARY KEY, outer BLOB NOT NULL, "
    "inner BLOB NOT NULL, flags INTEGER NOT NULL)"
)

#: tables whose rows :meth:`LibraryFile.row_count` counts
_TABLES = ("vertices", "edges", "primitives", "segments", "switches")

#: edge status values
EDGE_VALID, EDGE_COLLIDES, EDGE_MISALIGNED = 1, 0, 2


class StorageError(PathgraphError):
    """A library file is missing, not a library, of another schema or robot, corrupt, or mismatched."""


class LibraryChanged(StorageError):
    """The file no longer holds the library loaded from it (another process added to it meanwhile)."""


def blob(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def unblob(b: bytes) -> np.ndarray:
    return np.frombuffer(b, dtype="<f8").copy()


def stored_path(kind: str, params: bytes):
    """A primitive's path from its row: Hermite parameters, or a JSON description (user, chain, learned)."""
    if kind in ("user", "chain", "learned"):
        return path_from_dict(json.loads(params.decode()))
    x = unblob(params)
    return HermitePath(*x.reshape(4, -1))


class EdgeRow(NamedTuple):
    """A roadmap edge: its id and the vertices it joins."""

    id: int
    i: int
    j: int


class PrimitiveRow(NamedTuple):
    """A ``primitives`` row: the path's parameters as stored (see :func:`stored_path`)."""

    id: int
    kind: str  # "hermite" (edge), "chain", "user", "learned"
    start_vertex: int | None
    end_vertex: int | None
    edge: int | None
    params: bytes


class SegmentRow(NamedTuple):
    """A ``segments`` row, its arrays decoded (the fields of a SegmentData, in its order, after the key)."""

    primitive: int
    s0: float
    s1: float
    s: np.ndarray
    rest_lo: np.ndarray
    rest_hi: np.ndarray
    any_lo: np.ndarray
    any_hi: np.ndarray
    x0: np.ndarray
    lo_map: np.ndarray
    hi_map: np.ndarray
    empty: bool


class SwitchRow(NamedTuple):
    """A switch a -> b at s_a -> s_b; ``ratio`` (ṡ_b = ratio · ṡ_a) None for a stop-only switch."""

    a: int
    b: int
    s_a: float
    s_b: float
    ratio: float | None


class SweepRow(NamedTuple):
    """A ``sweep`` row: one primitive's swept-volume index entry, as stored (pathgraph/library/sweep.py decodes it)."""

    primitive: int
    outer: bytes
    inner: bytes
    flags: int


class LibraryFile:
    """A connection to a library file (one writer; readers see committed transactions only)."""

    def __init__(self, path: str, conn: sqlite3.Connection):
        self.path = path
        self.conn = conn

    # ------------------------------------------------------------------ opening
    @classmethod
    def create_or_resume(cls, path: str, params: dict) -> tuple["LibraryFile", bool]:
        """Open ``path`` for a build with ``params``; (file, resumed). A file built with other parameters,
        or one that is not a library, is an error and is left untouched."""
        path = os.fspath(path)
        if os.path.isdir(path):
            raise StorageError(f"--out {path} is a directory")
        parent = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(parent):
            raise StorageError(f"cannot create {path}: directory {parent} does not exist")
        exists = os.path.exists(path) and os.path.getsize(path) > 0
        if exists:
            stored = _peek_params(path)
            diff = None if stored is None else _param_diff(stored, params)
            if diff:  # refused without opening it to write
                raise StorageError(
                    f"{path} was built with other parameters ({', '.join(diff)} differ); "
                    "choose another --out or the same parameters to resume"
                )
            lib = cls.open(path, require_complete=False)
            diff = _param_diff(lib.meta("params"), params)
            if diff:
                lib.close()
                raise StorageError(
                    f"{path} was built with other parameters ({', '.join(diff)} differ); "
                    "choose another --out or the same parameters to resume"
                )
            return lib, True
        # the file appears complete with its schema and parameters, or not at all: written aside, renamed
        with atomic_path(path, suffix=".creating") as tmp:
            conn = sqlite3.connect(tmp)
            try:
                conn.executescript(_SCHEMA)
                with conn:
                    for k, v in (
                        ("format", "pathgraph-library"),
                        ("schema_version", SCHEMA_VERSION),
                        ("params", params),
                        ("complete", False),
                        ("stages", {}),
                    ):
                        conn.execute("INSERT INTO meta VALUES (?, ?)", (k, json.dumps(v, sort_keys=True)))
            finally:
                conn.close()
        return cls(path, _connect(path)), False

    @classmethod
    def open(
        cls, path: str, require_complete: bool = True, robot_identity: str | None = None, check: bool = True
    ) -> "LibraryFile":
        """Open an existing library, checking that it is one, of this schema, intact (and complete);
        ``check=False`` skips the integrity scan (a file checked when it was loaded, opened again to write)."""
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise StorageError(f"library file not found: {path}")
        try:
            conn = _connect(path)
            result = conn.execute("PRAGMA quick_check").fetchone()[0] if check else "ok"
            if result != "ok":
                raise StorageError(f"{path} is corrupt: {result}")
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as exc:
            raise StorageError(f"{path} is not a pathgraph library or is corrupt/truncated ({exc})") from None
        lib = cls(path, conn)
        if "meta" not in tables or lib._meta_raw("format") != "pathgraph-library":
            conn.close()
            raise StorageError(f"{path} is not a pathgraph library")
        version = lib.meta("schema_version")
        if version != SCHEMA_VERSION:
            conn.close()
            raise StorageError(f"{path} has schema version {version}; this pathgraph reads version {SCHEMA_VERSION}")
        missing = {"vertices", "edges", "primitives", "segments", "switches"} - tables
        if missing:
            conn.close()
            raise StorageError(f"{path} is truncated: tables {sorted(missing)} are missing")
        if require_complete and not lib.meta("complete"):
            conn.close()
            raise StorageError(f"{path} is an unfinished build; rerun the same build command to resume it")
        built_for = lib.meta("params").get("robot_identity")
        if robot_identity is not None and built_for != robot_identity:
            conn.close()
            raise StorageError(f"{path} was built for another robot (identity {built_for}, expected {robot_identity})")
        return lib

    def close(self) -> None:
        self.conn.close()

    # ------------------------------------------------------------------ meta
    def _meta_raw(self, key: str):
        row = self.conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        try:
            return json.loads(row[0])
        except json.JSONDecodeError:
            raise StorageError(f"{self.path} is corrupt: meta {key!r} is not JSON") from None

    def meta(self, key: str):
        value = self._meta_raw(key)
        if value is None:
            raise StorageError(f"{self.path} is truncated: meta {key!r} is missing")
        return value

    @contextmanager
    def transaction(self):
        """One atomic write: everything inside commits together or not at all."""
        with self.conn:
            yield self.conn

    @contextmanager
    def snapshot(self):
        """One read transaction: every read inside sees the same committed state (WAL), whatever a writer
        commits meanwhile."""
        if self.conn.in_transaction:
            yield self.conn
            return
        self.conn.execute("BEGIN")
        try:
            yield self.conn
        finally:
            self.conn.rollback()

    def set_meta(self, conn, key: str, value) -> None:
        conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value, sort_keys=True)))

    def stage_done(self, name: str) -> bool:
        return bool(self.meta("stages").get(name))

    def mark_stage(self, conn, name: str) -> None:
        stages = self.meta("stages")
        stages[name] = True
        self.set_meta(conn, "stages", stages)

    # ------------------------------------------------------------------ swept-volume index
    def sweep_meta(self) -> dict | None:
        """The meta of the stored swept-volume index (pathgraph/library/sweep.py), or None if the file has none."""
        if self.conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'sweep'").fetchone() is None:
            return None
        return self._meta_raw("sweep")

    # ------------------------------------------------------------------ content
    def digest(self) -> str:
        """sha256 of the content in key order: the same for the same library however it was written."""
        h = hashlib.sha256()
        params = {k: v for k, v in self.meta("params").items() if k not in _OUTSIDE_DIGEST}
        h.update(json.dumps(params, sort_keys=True).encode())
        for table, key in (
            ("vertices", "id"),
            ("edges", "id"),
            ("primitives", "id"),
            ("segments", "primitive, s0"),
            ("switches", "a, b, s_a, s_b"),
        ):
            for row in self.conn.execute(f"SELECT * FROM {table} ORDER BY {key}"):
                for v in row:
                    h.update(repr(v).encode() if not isinstance(v, bytes) else v)
                h.update(b"|")
        return h.hexdigest()

    def stored_digest(self) -> str:
        """The digest the file stores (written with the content it covers: by the build as it completes, by
        :meth:`add_learned`); computed (:meth:`digest`) for a file written before it was stored.
        ``pathgraph info --verify`` recomputes it and compares."""
        stored = self._meta_raw("digest")
        return stored if isinstance(stored, str) else self.digest()

    def store_digest(self, conn) -> str:
        """Compute the digest and store it in the same transaction (``conn``); returns it."""
        digest = self.digest()
        self.set_meta(conn, "digest", digest)
        return digest

    def counts(self) -> dict:
        c = self.conn
        at_speed, stop = c.execute(
            "SELECT COALESCE(SUM(at_speed), 0), COUNT(*) - COALESCE(SUM(at_speed), 0) FROM switches"
        ).fetchone()
        return {
            "vertices": c.execute("SELECT COUNT(*) FROM vertices").fetchone()[0],
            "primitives": c.execute("SELECT COUNT(*) FROM primitives").fetchone()[0],
            "segments": c.execute("SELECT COUNT(*) FROM segments").fetchone()[0],
            "user_primitives": c.execute("SELECT COUNT(*) FROM primitives WHERE kind = 'user'").fetchone()[0],
            "chains": c.execute("SELECT COUNT(*) FROM primitives WHERE kind = 'chain'").fetchone()[0],
            "learned": c.execute("SELECT COUNT(*) FROM primitives WHERE kind = 'learned'").fetchone()[0],
            "switches": {"at_speed": int(at_speed), "stop_only": int(stop)},
        }

    # ------------------------------------------------------------------ rows
    # Writers write on this connection: call them inside :meth:`transaction` (one chunk, one transaction).
    def row_count(self, table: str) -> int:
        """How many rows ``table`` (vertices, edges, primitives, segments or switches) holds."""
        if table not in _TABLES:
            raise ValueError(f"no table {table!r}")
        return self.conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]

    def read_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """The roadmap vertices and their tangents, stacked in id order."""
        rows = self.conn.execute("SELECT q, tangent FROM vertices ORDER BY id").fetchall()
        return np.array([unblob(q) for q, _ in rows]), np.array([unblob(t) for _, t in rows])

    def write_vertices(self, vertices, tangents) -> None:
        """Vertex i with configuration ``vertices[i]`` and tangent ``tangents[i]``."""
        self.conn.executemany(
            "INSERT INTO vertices VALUES (?, ?, ?)",
            [(i, blob(q), blob(t)) for i, (q, t) in enumerate(zip(vertices, tangents))],
        )

    def write_edges(self, edges) -> None:
        """Edge e joining ``edges[e] = (i, j)``, not yet checked (status NULL)."""
        self.conn.executemany(
            "INSERT INTO edges VALUES (?, ?, ?, NULL)", [(e, int(i), int(j)) for e, (i, j) in enumerate(edges)]
        )

    def read_unchecked_edges(self) -> list[EdgeRow]:
        """The edges without a status yet, in id order."""
        rows = self.conn.execute("SELECT id, i, j FROM edges WHERE status IS NULL ORDER BY id")
        return [EdgeRow(*r) for r in rows]

    def read_edges(self, status: int) -> list[EdgeRow]:
        """The edges of ``status`` (EDGE_VALID, EDGE_COLLIDES, EDGE_MISALIGNED), in id order."""
        rows = self.conn.execute("SELECT id, i, j FROM edges WHERE status = ? ORDER BY id", (status,))
        return [EdgeRow(*r) for r in rows]

    def write_edge_status(self, results: Iterable[tuple[int, int]]) -> None:
        """The status of each edge: ``results`` = [(edge id, status)]."""
        self.conn.executemany("UPDATE edges SET status = ? WHERE id = ?", [(s, e) for e, s in results])

    def read_primitives(self) -> list[PrimitiveRow]:
        """Every primitive, in id order."""
        rows = self.conn.execute("SELECT id, kind, start_vertex, end_vertex, edge, params FROM primitives ORDER BY id")
        return [PrimitiveRow(*r) for r in rows]

    def read_primitives_without_segments(self) -> list[PrimitiveRow]:
        """The primitives that have no segment data yet, in id order."""
        rows = self.conn.execute(
            "SELECT id, kind, start_vertex, end_vertex, edge, params FROM primitives "
            "WHERE id NOT IN (SELECT primitive FROM segments) ORDER BY id"
        )
        return [PrimitiveRow(*r) for r in rows]

    def write_primitives(self, rows: Iterable[tuple]) -> None:
        """Primitive rows (id, kind, start_vertex, end_vertex, edge, params), as :class:`PrimitiveRow`."""
        self.conn.executemany("INSERT INTO primitives VALUES (?, ?, ?, ?, ?, ?)", [tuple(r) for r in rows])

    def read_segments(self) -> list[SegmentRow]:
        """Every segment, by primitive and then s0, its arrays decoded."""
        return [
            SegmentRow(r[0], r[1], r[2], *(unblob(r[k]) for k in range(3, 11)), bool(r[11]))
            for r in self.conn.execute("SELECT * FROM segments ORDER BY primitive, s0")
        ]

    def write_segments(self, segments: Iterable[tuple[int, list]]) -> None:
        """The segments of primitives: ``segments`` = [(primitive id, [SegmentData])], in that order."""
        self.conn.executemany(
            "INSERT INTO segments VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [segment_row(pid, d) for pid, parts in segments for d in parts],
        )

    def read_switches(self) -> list[SwitchRow]:
        """Every switch, in key order (a, b, s_a, s_b)."""
        rows = self.conn.execute("SELECT a, b, s_a, s_b, ratio FROM switches ORDER BY a, b, s_a, s_b")
        return [SwitchRow(*r) for r in rows]

    def write_switches(self, rows: Iterable[tuple]) -> None:
        """Switches (a, b, s_a, s_b, ratio | None), ``at_speed`` where ratio is not None; a switch already
        stored (same key) is kept."""
        self.conn.executemany(
            "INSERT OR IGNORE INTO switches VALUES (?, ?, ?, ?, ?, ?)",
            [(a, b, s_a, s_b, r, int(r is not None)) for a, b, s_a, s_b, r in rows],
        )

    # ------------------------------------------------------------------ swept-volume rows
    def create_sweep(self, clear: bool = False) -> None:
        """The ``sweep`` table, created if missing; ``clear``: emptied (an index of other parameters)."""
        self.conn.execute(_SWEEP_SCHEMA)
        if clear:
            self.conn.execute("DELETE FROM sweep")

    def read_sweep_ids(self) -> set[int]:
        """The primitives the stored index has a row for."""
        return {r[0] for r in self.conn.execute("SELECT primitive FROM sweep")}

    def read_sweep(self) -> list[SweepRow]:
        """Every row of the index, in primitive order."""
        rows = self.conn.execute("SELECT primitive, outer, inner, flags FROM sweep ORDER BY primitive")
        return [SweepRow(*r) for r in rows]

    def write_sweep(self, rows: Iterable[tuple]) -> None:
        """Index rows (primitive, outer, inner, flags), replacing any of the same primitive."""
        self.conn.executemany("INSERT OR REPLACE INTO sweep VALUES (?, ?, ?, ?)", [tuple(r) for r in rows])

    def sweep_span(self) -> tuple[int, int, int]:
        """(rows, smallest primitive, largest primitive) of the stored index, from its key alone (no blob read)."""
        n, lo, hi = self.conn.execute("SELECT COUNT(*), MIN(primitive), MAX(primitive) FROM sweep").fetchone()
        return int(n), -1 if lo is None else int(lo), -1 if hi is None else int(hi)

    def sweep_size(self) -> tuple[int, int]:
        """(rows, bytes) of the stored index: bytes counts both blobs and the flags byte of every row."""
        n, size = self.conn.execute(
            "SELECT COUNT(*), COALESCE(SUM(LENGTH(outer) + LENGTH(inner) + 1), 0) FROM sweep"
        ).fetchone()
        return int(n), int(size)

    # ------------------------------------------------------------------ learning
    def add_learned(self, primitives, segments, switches, expect: dict | None = None) -> str:
        """Add learned primitives to a complete library in one transaction; returns the new digest.

        ``primitives``: [(id, path)] (kind "learned", stored as their JSON description); ``segments``:
        {primitive id: [SegmentData]} — all segments of each primitive named, which replace any it had
        (a library primitive split at a new switch point); ``switches``: [(a, b, s_a, s_b, ratio | None)].
        ``expect``: {"primitives", "segments", "switches"} counts the file must hold before (the library the
        caller loaded), else :class:`LibraryChanged` and nothing is written."""
        prim_rows, seg_rows, sw_rows = learned_rows(primitives, segments, switches)
        conn = self.conn
        if conn.in_transaction:
            conn.commit()
        conn.execute("BEGIN IMMEDIATE")  # the write lock first: counts and ids stay ours
        try:
            if expect is not None:
                have = {t: self.row_count(t) for t in ("primitives", "segments", "switches")}
                if any(have[k] != expect[k] for k in have):
                    raise LibraryChanged(f"{self.path} changed since it was loaded ({have} != {expect}): reload it")
            n = conn.execute("SELECT COALESCE(MAX(id) + 1, 0) FROM primitives").fetchone()[0]
            if prim_rows and prim_rows[0][0] != n:
                raise LibraryChanged(f"{self.path} holds {n} primitives; the learned ones start at {prim_rows[0][0]}")
            conn.executemany("INSERT INTO primitives VALUES (?, ?, ?, ?, ?, ?)", prim_rows)
            conn.executemany("DELETE FROM segments WHERE primitive = ?", [(pid,) for pid in sorted(segments)])
            conn.executemany("INSERT INTO segments VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", seg_rows)
            conn.executemany("INSERT OR IGNORE INTO switches VALUES (?, ?, ?, ?, ?, ?)", sw_rows)
            digest = self.store_digest(conn)
        except BaseException:
            conn.rollback()
            raise
        conn.commit()
        return digest


def segment_row(pid: int, d) -> tuple:
    """The ``segments`` row of one SegmentData of primitive ``pid``."""
    return (
        int(pid),
        float(d.s[0]),
        float(d.s[-1]),
        blob(d.s),
        blob(d.x_rest_lo),
        blob(d.x_rest_hi),
        blob(d.x_any_lo),
        blob(d.x_any_hi),
        blob(d.x0),
        blob(d.L),
        blob(d.U),
        int(d.empty),
    )


def learned_rows(primitives, segments, switches) -> tuple[list, list, list]:
    """The rows :meth:`LibraryFile.add_learned` writes (primitives, segments, switches), in key order."""
    prim_rows = [
        (int(pid), "learned", None, None, None, json.dumps(path_to_dict(p), sort_keys=True).encode())
        for pid, p in sorted(primitives, key=lambda x: x[0])
    ]
    seg_rows = sorted((segment_row(pid, d) for pid, parts in segments.items() for d in parts), key=lambda r: r[:2])
    sw_rows = sorted(
        {
            (int(a), int(b), float(s_a), float(s_b)): (None if r is None else float(r))
            for a, b, s_a, s_b, r in switches
        }.items()
    )
    return prim_rows, seg_rows, [(*k, r, int(r is not None)) for k, r in sw_rows]


def extended_digest(digest: str, primitives, segments, switches) -> str:
    """The digest of a library learned in memory only: ``digest`` chained with the rows it would have
    written (it is not the file's: nothing was written)."""
    h = hashlib.sha256(f"{digest}|learned|".encode())
    for rows in learned_rows(primitives, segments, switches):
        for row in rows:
            for v in row:
                h.update(repr(v).encode() if not isinstance(v, bytes) else v)
            h.update(b"|")
        h.update(b"#")
    return h.hexdigest()


def _peek_params(path: str) -> dict | None:
    """The stored build parameters of ``path``, read without locks or WAL files (``immutable``: nothing
    is written beside the file, as a refused resume must leave it); None where that read fails (not a
    library, or a write in progress elsewhere): the full open then decides."""
    try:
        conn = sqlite3.connect(f"file:{quote(os.path.abspath(path))}?mode=ro&immutable=1", uri=True)
        try:
            row = conn.execute("SELECT value FROM meta WHERE key = 'params'").fetchone()
        finally:
            conn.close()
        return json.loads(row[0]) if row else None
    except (sqlite3.Error, ValueError, TypeError):
        return None


def _connect(path: str) -> sqlite3.Connection:
    conn = sqlite3.connect(path, timeout=30.0)
    conn.execute("PRAGMA journal_mode = WAL")
    conn.execute("PRAGMA synchronous = NORMAL")
    return conn


#: Robot limits a library stores (Robot.limit_params); a file written before they were kept has none of them.
_LIMIT_KEYS = (
    "torque_bounds",
    "acceleration_limit",
    "jerk_limit",
    "position_lower",
    "position_upper",
    "energy_limit",
    "ee_speed_limit",
    "ee_frame",
)


#: Build parameters the digest leaves out: the collision geometry's digest and report (Robot.collision_geometry,
#: pathgraph/geometry/meshes.py) describe the robot's files, which the robot identity does not hash; leaving
#: them out keeps the digests of libraries built before they were stored.
_OUTSIDE_DIGEST = ("collision_geometry",)


def _param_diff(stored: dict, params: dict) -> list[str]:
    """Names of the build parameters that differ. Limits an older file does not store are
    not compared: its robot identity (compared) hashes every limit, so equal identities mean equal limits.
    The collision geometry is compared by its digest (its report names files by their paths on this machine)."""
    skip = {k for k in _LIMIT_KEYS if k not in stored}

    def value(d, k):
        v = d.get(k)
        return (v or {}).get("digest") if k == "collision_geometry" else v

    return sorted(k for k in (set(stored) | set(params)) - skip if value(stored, k) != value(params, k))
