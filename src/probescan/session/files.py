"""Durable file writes for the session: temporary, fsync, rename, fsync of the folder.

A frame is durable on disk under its final name before the journal row that references
it commits, so a committed row never points at a missing or half-written file. A kill
between the two leaves either a temporary (``.*.tmp``, removed on reopening) or a
complete frame that no row references (moved aside on reopening).
"""

from __future__ import annotations

import errno
import hashlib
import os
from pathlib import Path

TMP_SUFFIX = ".tmp"


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def temp_name(path: Path) -> Path:
    """The temporary beside ``path`` (hidden, with the writer's process id)."""
    return path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")


def is_temp(path: Path) -> bool:
    return path.name.startswith(".") and path.name.endswith(TMP_SUFFIX)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def write_durable(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a fsynced temporary renamed over it.

    The folder is not fsynced here (:func:`fsync_dir`, once for several files).

    Raises
    ------
    OSError
        Whatever the file system refused (no space, read-only...); the temporary is
        removed and nothing is left at ``path`` that was not there before.
    """
    tmp = temp_name(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def fsync_dir(folder: Path) -> None:
    """Make the renames in ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.EBADF):  # folders that cannot be fsynced
            raise
    finally:
        os.close(fd)


def describe_os_error(exc: OSError) -> str:
    """A few words for the user: what the error means for a session folder."""
    if exc.errno == errno.ENOSPC or exc.errno == errno.EDQUOT:
        return "the disk is full"
    if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        return "the session folder is not writable"
    return exc.strerror or str(exc)
