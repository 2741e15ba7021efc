"""Derived arrays of a library file, stored beside it in the form a query reads them (docs/DESIGN.md, decision 7).

The SQLite file stays the one source of truth; what ``Library.open`` would otherwise recompute from it — the
swept-volume index's CSR arrays, the switch graph's node configurations, the departures and arrivals
attachment searches, the robot's sphere model and its pair tables' proven cells — lives in ``FILE.arrays/``,
one folder per *group*::

    FILE.arrays/sweep-<key>/manifest.json, outer_occupied.npy, ...

A group's ``key`` hashes what its arrays derive from (the library's digest, the index's meta, the robot's
collision-geometry digest) and the source of the code that derives them, so a sidecar from another
library, another index or an older pathgraph is never read: it is made again. Arrays are memory-mapped
read-only, so processes that open the same library share one copy through the page cache. A group is
written atomically (a temporary folder, fsynced, renamed into place, under ``FILE.arrays/.lock``); a folder
that is missing, truncated (a file's size differs from its manifest) or unreadable counts as absent. Groups
are written only by a caller that may write the library (the build, ``pathgraph index``, ``Library.open(...,
writable=True)``); otherwise a made group is kept in memory and a one-line notice logged.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import logging
import os
import secrets
import shutil
import threading
from typing import Callable

import numpy as np

__all__ = ["Sidecar", "code_key", "folder_of"]

log = logging.getLogger("pathgraph.sidecar")

FORMAT = "pathgraph-sidecar"
#: np.load parses each .npy header with ast.literal_eval, which CPython 3.11 does not survive in two threads at
#: once ("AST constructor recursion depth mismatch"): libraries opened in threads read their headers in turn.
_LOAD_LOCK = threading.Lock()


def folder_of(library_path: str) -> str:
    """The sidecar folder of a library file."""
    return os.fspath(library_path) + ".arrays"


@functools.lru_cache(maxsize=None)
def code_key(*modules: str) -> str:
    """A short hash of the source of ``modules`` (importable names): a group derived by other code is
    another group."""
    import importlib.util

    h = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        origin = getattr(spec, "origin", None) if spec is not None else None
        if origin and os.path.isfile(origin):
            with open(origin, "rb") as f:
                h.update(f.read())
        else:
            h.update(name.encode())
    return h.hexdigest()[:16]


def group_key(*parts) -> str:
    """The key of a group: a short hash of the JSON of ``parts``."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:20]


class Sidecar:
    """The sidecar folder of one library file: :meth:`group` reads a group's arrays (memory-mapped) or makes
    them; ``writable`` says whether made groups are written back. Not thread-safe; reads are."""

    def __init__(self, library_path: str, writable: bool = False):
        self.library_path = os.fspath(library_path)
        self.folder = folder_of(self.library_path)
        self.writable = bool(writable)
        self.made: list[str] = []  # groups made in this process (written back when writable)
        self.read: list[str] = []  # groups read from the folder

    def group(self, name: str, key: str, make: Callable[[], tuple[dict, dict]]) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays, meta) of group ``name`` under ``key``: read from the folder when it holds them intact,
        else ``make()`` -> (arrays {name: ndarray}, meta: a JSON-able dict), written back when writable."""
        got = self._read(name, key)
        if got is not None:
            self.read.append(name)
            return got
        arrays, meta = make()
        arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        self.made.append(name)
        if self.writable:
            try:
                self._write(name, key, arrays, meta)
            except OSError as exc:  # a sidecar that cannot be written costs time, never the open
                log.warning("could not write %s/%s (%s): kept in memory", self.folder, name, exc)
        else:
            log.info(
                "%s: sidecar group %r made in memory (open the library writable, or rebuild, to store it)",
                self.library_path,
                name,
            )
        return arrays, meta

    def get(self, name: str, key: str) -> tuple[dict[str, np.ndarray], dict] | None:
        """(arrays, meta) of group ``name`` under ``key`` if the folder holds them intact, else None (nothing
        made): for a group too costly to make during an open that may not write it back."""
        got = self._read(name, key)
        if got is not None:
            self.read.append(name)
        return got

    # ----------------------------------------------------------------- reading
    def _path(self, name: str, key: str) -> str:
        return os.path.join(self.folder, f"{name}-{key}")

    def _read(self, name: str, key: str) -> tuple[dict, dict] | None:
        where = self._path(name, key)
        try:
            with open(os.path.join(where, "manifest.json"), "rb") as f:
                manifest = json.loads(f.read())
            if manifest.get("format") != FORMAT or manifest.get("group") != name or manifest.get("key") != key:
                return None
            arrays = {}
            for a, spec in manifest["arrays"].items():
                file = os.path.join(where, a + ".npy")
                if os.path.getsize(file) != spec["bytes"]:
                    return None  # truncated (or replaced)
                with _LOAD_LOCK:
                    arr = np.load(file, mmap_mode="r" if spec["bytes"] > 4096 else None, allow_pickle=False)
                if list(arr.shape) != spec["shape"] or arr.dtype.str != spec["dtype"]:
                    return None
                arrays[a] = arr
            return arrays, manifest.get("meta", {})
        except (OSError, ValueError, KeyError, TypeError):
            return None

    # ----------------------------------------------------------------- writing
    def _write(self, name: str, key: str, arrays: dict, meta: dict) -> None:
        os.makedirs(self.folder, exist_ok=True)
        with open(os.path.join(self.folder, ".lock"), "a+b") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # one writer at a time; readers never wait
            final = self._path(name, key)
            if self._read(name, key) is None:
                tmp = os.path.join(self.folder, f".tmp-{name}-{secrets.token_hex(6)}")
                os.makedirs(tmp)
                try:
                    specs = {}
                    for a, arr in arrays.items():
                        file = os.path.join(tmp, a + ".npy")
                        with open(file, "wb") as f:
                            np.save(f, arr, allow_pickle=False)
                            f.flush()
                            os.fsync(f.fileno())
                        specs[a] = {"shape": list(arr.shape), "dtype": arr.dtype.str, "bytes": os.path.getsize(file)}
                    manifest = {"format": FORMAT, "group": name, "key": key, "arrays": specs, "meta": meta}
                    with open(os.path.join(tmp, "manifest.json"), "w") as f:
                        f.write(json.dumps(manifest, sort_keys=True))
                        f.flush()
                        os.fsync(f.fileno())
                    if os.path.isdir(final):  # a damaged copy: replaced
                        shutil.rmtree(final, ignore_errors=True)
                    os.rename(tmp, final)
                    _fsync_dir(self.folder)
                finally:
                    if os.path.isdir(tmp):
                        shutil.rmtree(tmp, ignore_errors=True)
            for entry in os.listdir(self.folder):  # older groups of this name, and leftovers of crashed writers
                path = os.path.join(self.folder, entry)
                stale = entry.startswith(f"{name}-") and entry != os.path.basename(final)
                if (stale or entry.startswith(f".tmp-{name}-")) and os.path.isdir(path):
                    shutil.rmtree(path, ignore_errors=True)


def _fsync_dir(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
