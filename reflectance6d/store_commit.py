"""Commit markers, content digests, per-position write locks and durable file writes.

A position is committed when its marker ``positions/pNNNNNN/COMMIT.json`` exists. The
marker is written last, after every array and attribute of the position (and, with
``durable=True``, after all of them were flushed to disk with fsync), by writing a
temporary file, fsyncing it and renaming it into place; so a reader sees either no
marker or a complete one. It records a random ``write_id`` and, for every view and
level, the entry count and a BLAKE2b digest of each array's bytes. Readers check the
``write_id`` before and after a read (a rewrite in between is reported), and
``verify`` recomputes the digests.

A writer holds an exclusive ``fcntl.flock`` on ``.locks/pNNNNNN.lock`` while it writes
a position. The kernel drops the lock when the process dies (also on SIGKILL), so
cleanup can tell an abandoned, uncommitted position (lock free → delete) from one that
another process is writing right now (lock held → leave alone).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import uuid
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import StoreError
from .store_layout import MARKER_NAME, SCHEMA_VERSION, position_name

__all__ = [
    "digest",
    "write_json_atomic",
    "read_marker",
    "new_write_id",
    "position_lock",
    "try_position_lock",
    "fsync_tree",
    "remove_tree",
    "MARKER_FORMAT",
]

MARKER_FORMAT = "reflectance6d-field-commit"


def digest(array: np.ndarray) -> str:
    """``"blake2b-128:<hex>"`` of the array's little-endian C-order bytes."""
    a = np.ascontiguousarray(array)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    h = hashlib.blake2b(digest_size=16)
    h.update(a.reshape(-1).view(np.uint8).data if a.size else b"")
    return "blake2b-128:" + h.hexdigest()


def new_write_id() -> str:
    return uuid.uuid4().hex


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def write_json_atomic(path: Path, obj: dict, *, durable: bool = True) -> None:
    """Write JSON to ``path`` via a temporary file and a rename (fsynced if durable)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    data = json.dumps(obj, indent=1, sort_keys=True).encode()
    with open(tmp, "wb") as f:
        f.write(data)
        if durable:
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, path)
    if durable:
        _fsync_dir(path.parent)


def read_marker(position_dir: Path) -> dict | None:
    """The commit marker of a position directory, or None when there is none.

    Raises StoreError for a marker that is not valid JSON or not a marker.
    """
    p = Path(position_dir) / MARKER_NAME
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        return None
    try:
        m = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise StoreError(f"commit marker {str(p)!r} is not valid JSON: {exc}") from exc
    if not isinstance(m, dict) or m.get("format") != MARKER_FORMAT:
        raise StoreError(f"{str(p)!r} is not a reflectance6d commit marker")
    if int(m.get("schema_version", 0)) > SCHEMA_VERSION:
        from .errors import SchemaError

        raise SchemaError(
            f"commit marker {str(p)!r} has schema_version {m.get('schema_version')}; "
            f"this reflectance6d reads up to {SCHEMA_VERSION}: upgrade reflectance6d"
        )
    return m


def _lock_path(root: Path, position: int) -> Path:
    d = Path(root) / ".locks"
    d.mkdir(exist_ok=True)
    return d / f"{position_name(position)}.lock"


@contextlib.contextmanager
def position_lock(root: Path, position: int) -> Iterator[None]:
    """Hold the position's write lock; StoreError if another process holds it."""
    fd = try_position_lock(root, position)
    if fd is None:
        raise StoreError(
            f"position {position} of field {str(root)!r} is being written by another process "
            "(its lock .locks/" + position_name(position) + ".lock is held)"
        )
    try:
        yield
    finally:
        _unlock(fd)


def try_position_lock(root: Path, position: int) -> int | None:
    """A file descriptor holding the lock, or None if another process holds it."""
    path = _lock_path(root, position)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - no advisory locks (Windows): no protection
        return fd
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def _unlock(fd: int) -> None:
    try:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_UN)
    except ImportError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def fsync_tree(path: Path) -> None:
    """fsync every file and directory under ``path`` (so a marker written next is durable)."""
    for dirpath, _dirs, files in os.walk(path):
        for name in files:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        _fsync_dir(Path(dirpath))


def remove_tree(path: Path) -> None:
    """Remove a directory tree; missing is fine."""
    import shutil

    try:
        shutil.rmtree(path)
    except FileNotFoundError:
        pass
