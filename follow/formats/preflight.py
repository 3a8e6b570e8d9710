"""Checks before any capture starts: the output path can be written, the disk has room."""

from __future__ import annotations

import errno
import shutil
from pathlib import Path

from follow.errors import RecordingError


def os_error_text(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "the disk is full (No space left on device)"
    if exc.errno == errno.EFBIG:
        return "the file size limit was reached (File too large)"
    return exc.strerror or str(exc)


def check_writable(path: Path, force: bool) -> None:
    """Fail before any capture starts when ``path`` cannot be written (exists without force, bad directory).

    The check really opens the file (permission bits alone say nothing for root or on read-only mounts); a file it
    had to create is removed again.
    """
    if path.exists() and not force:
        raise RecordingError(f"{path} already exists", "pass --force to overwrite it, or choose another -o path")
    if path.is_dir():
        raise RecordingError(f"{path} is a directory", "give a file path for -o, e.g. rec.mcap")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"cannot create directory {parent}: {exc.strerror}", "choose a writable -o path") from None
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {os_error_text(exc)}", "choose a writable -o path") from None
    if not existed:
        path.unlink(missing_ok=True)


def check_free_space(path: Path, needed_bytes: int) -> None:
    """Fail before capture when the file system holding ``path`` has less than ``needed_bytes`` free."""
    parent = path.parent if str(path.parent) else Path(".")
    try:
        free = shutil.disk_usage(parent).free
    except OSError:
        return  # cannot tell: the writer still reports a full disk clearly
    if free < needed_bytes:
        raise RecordingError(f"only {free / 1e6:.0f} MB free on the disk holding {path}, about "
                             f"{needed_bytes / 1e6:.0f} MB needed", "free disk space, record less (--duration), "
                             "or choose another -o path")
