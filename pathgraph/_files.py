"""Output files (plans, figures, libraries, bags): written atomically, with the permissions the umask gives.

A temporary file in the destination's folder is created with mode 0666 (the kernel applies the umask, as
for any new file; ``tempfile.mkstemp`` would make it 0600), written, fsynced and renamed onto the
destination, so readers see the old file or the new one, never half.
"""

from __future__ import annotations

import os
import secrets
import shutil
from contextlib import contextmanager
from typing import Iterator

from pathgraph.errors import InputError


def _folder(path: str) -> str:
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"cannot write {path}: directory {folder} does not exist")
    if os.path.isdir(path):
        raise InputError(f"cannot write {path}: it is a directory")
    return folder


def _create(folder: str, suffix: str) -> tuple[int, str]:
    while True:
        tmp = os.path.join(folder, f".pathgraph-{secrets.token_hex(6)}{suffix}")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[str]:
    """The name of a new, empty temporary file beside ``path`` for a writer that opens files by name
    (matplotlib, SQLite); when the block ends it is fsynced and renamed onto ``path``, or removed if the
    block raised."""
    path = os.fspath(path)
    fd, tmp = _create(_folder(path), suffix)
    os.close(fd)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write(path: str | os.PathLike, data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically, mode 0666 less the umask."""
    path = os.fspath(path)
    fd, tmp = _create(_folder(path), ".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextmanager
def new_folder(path: str | os.PathLike) -> Iterator[str]:
    """For a writer that makes a folder itself (a rosbag2): the name of a folder not yet made, in a temporary
    folder beside ``path``; when the block ends it is renamed onto ``path``, or removed if the block raised.
    ``path`` must not exist (an InputError before anything is written)."""
    path = os.fspath(path)
    if os.path.lexists(path):
        raise InputError(f"cannot write {path}: it exists (a new folder is written, never into an old one)")
    folder = _folder(path)
    while True:
        tmp = os.path.join(folder, f".pathgraph-{secrets.token_hex(6)}")
        try:
            os.mkdir(tmp, 0o777)
            break
        except FileExistsError:
            continue
    try:
        inner = os.path.join(tmp, os.path.basename(os.path.abspath(path)))
        yield inner
        os.rename(inner, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
