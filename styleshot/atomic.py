"""Atomic writes: every file styleshot writes appears whole or not at all."""

from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success move it onto `path`, on failure delete it.

    `os.replace` in the same folder is atomic, so a killed run never leaves half a file that a
    later run would trust, and an existing file stays as it was. The temporary file is created by
    the writer (not `mkstemp`), so the result gets the usual umask permissions, not 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        yield tmp
        fsync(tmp)  # the bytes on disk before the name points at them: a crash leaves the old file or the new one
        os.replace(tmp, path)
        fsync(path.parent)  # and the rename itself
    finally:
        tmp.unlink(missing_ok=True)


def fsync(path: Path) -> None:
    """Flush a file's (or a folder's entries') writes to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def check_writable(path: str | os.PathLike, what: str) -> Path:
    """`path` can be written as a new file (its folder is created if missing), or one sentence naming `what`."""
    from styleshot import StyleshotError

    path = Path(path)
    if path.is_dir():
        raise StyleshotError(f"{what} {path} is a folder: expected a file to write.")
    if blocker := next((p for p in path.parents if p.exists() and not p.is_dir()), None):
        raise StyleshotError(f"{what} {path} cannot be written: {blocker} is a file, not a folder.")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.parent / f".{path.name}.{os.getpid()}.probe"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise StyleshotError(f"{what} {path} cannot be written: {exc.strerror}.") from None
    return path
