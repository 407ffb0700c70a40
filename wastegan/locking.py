"""One writer per output folder: an exclusive ``flock`` on ``FOLDER/.lock`` for as long as a job writes there.

    with folder_lock(out, option="--out"):
        ...  # a second process asking for the same folder gets FolderInUse at once

The lock is the kernel's (``fcntl.flock``): it goes away with the process that holds it, so a killed
job never leaves a stale lock behind; the file itself stays (it only records the last holder's pid,
for the error message). Locks are per open file, so one process must not lock the same folder twice.
A folder the lock created and the job left empty is removed again on exit.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

LOCK_NAME = ".lock"


def contents(folder: str | os.PathLike) -> list[Path]:
    """What ``folder`` holds besides its lock file: a folder whose only entry is the lock is empty."""
    return [p for p in Path(folder).iterdir() if p.name != LOCK_NAME]


class FolderInUse(ValueError):
    """Another process holds the folder's lock (the message names the folder, the option and the pid)."""


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, option: str = "--out") -> Iterator[Path]:
    """Hold an exclusive lock on ``folder`` (created if needed) or raise ``FolderInUse`` at once."""
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock (documented; the project targets Linux)
        yield path
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            raise FolderInUse(
                f"{option} {folder}: in use by another process (pid {holder}, lock {path}); wait for it to "
                f"finish or choose another {option}") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        try:
            yield path
        finally:
            if created and not contents(folder):
                # The job failed before writing anything: leave no folder behind, as if it never ran.
                path.unlink()
                folder.rmdir()
    finally:
        os.close(fd)  # releases the lock
