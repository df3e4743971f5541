"""Atomic writes: the whole file or none, and an existing file survives a failed write."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from styleshot.atomic import atomic_path


def test_success_moves_the_file_into_place_with_umask_permissions(tmp_path):
    target = tmp_path / "sub" / "out.bin"
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"whole")
    assert target.read_bytes() == b"whole"
    assert os.listdir(target.parent) == ["out.bin"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_failure_leaves_the_old_file_and_no_temp_file(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("killed mid-write")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["out.bin"]


def test_atomic_path_flushes_the_file_and_its_folder_before_and_after_the_rename(tmp_path, monkeypatch):
    """The new bytes reach the disk before the name points at them, and the rename after."""
    from styleshot import atomic

    synced = []
    real = atomic.fsync
    monkeypatch.setattr(atomic, "fsync", lambda p: (synced.append((Path(p), Path(p).exists() and Path(p).is_file())), real(p)))
    target = tmp_path / "sub" / "file.bin"
    with atomic.atomic_path(target) as tmp:
        tmp.write_bytes(b"new")
    assert [p for p, _ in synced] == [tmp, target.parent] and synced[0][1]  # the temp file, then the folder
    assert target.read_bytes() == b"new" and os.listdir(target.parent) == ["file.bin"]


def test_check_writable_names_the_path_that_cannot_be_written(tmp_path):
    from styleshot import StyleshotError
    from styleshot.atomic import check_writable

    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(StyleshotError, match=r"^--out .*a_file/out.md cannot be written: .*a_file is a file, not a folder\.$"):
        check_writable(blocker / "out.md", "--out")
    with pytest.raises(StyleshotError, match="is a folder: expected a file to write"):
        check_writable(tmp_path, "--out")
    assert check_writable(tmp_path / "new" / "out.md", "--out") == tmp_path / "new" / "out.md"
    assert list((tmp_path / "new").iterdir()) == []  # the folder made, no probe file left
