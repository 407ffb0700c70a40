"""Helpers shared by the command modules: error reporting, output checks and announcements."""

from __future__ import annotations

import contextlib
import errno
import functools
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import typer

from wastegan.data.layout import DatasetError

# Errors that are the user's input, reported as one clear line and exit code 2 (no traceback).
USER_ERRORS = (DatasetError, FileNotFoundError, ValueError)
# File-system refusals that are the situation, not a bug: a full disk, a path that is a file where a
# folder is needed (or the reverse), no permission. Reported as ``error: ...`` with exit code 2 too.
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
FILESYSTEM_ERRNOS = (*NO_SPACE, errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.EACCES, errno.EPERM,
                     errno.EROFS, errno.ENAMETOOLONG, errno.EFBIG)
# How libraries that wrap the C error report a full disk (SQLite via SQLAlchemy, PyTorch's zip writer).
NO_SPACE_TEXT = ("No space left on device", "database or disk is full")


def fail(message: str, code: int = 2) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def _chain(err: BaseException):
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        yield err
        err = err.__cause__ or err.__context__


def disk_full(err: BaseException) -> bool:
    """Whether ``err`` (or an error it was raised from) says the disk or quota is full."""
    return any((isinstance(e, OSError) and e.errno in NO_SPACE) or any(t in str(e) for t in NO_SPACE_TEXT)
               for e in _chain(err))


def _where(err: BaseException) -> str:
    for e in _chain(err):
        if isinstance(e, OSError) and e.filename is not None:
            return f" writing {e.filename}"
    return ""


def filesystem_message(err: OSError) -> str:
    """``PATH: reason`` for an OSError (both file names for a rename)."""
    names = [str(n) for n in (err.filename, err.filename2) if n is not None]
    reason = err.strerror or str(err)
    if err.errno == errno.EFBIG:
        reason += (" (the process's file-size limit, ulimit -f; the interrupted write left no partial file, "
                   "finished outputs are kept)")
    return f"{' -> '.join(names)}: {reason}" if names else reason


def user_errors(fn: Callable) -> Callable:
    """Turn input errors raised inside a command into ``error: ...`` and a non-zero exit."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except FloatingPointError as err:  # a training loss became NaN/inf; the last good checkpoint is kept
            fail(str(err), code=3)
        except USER_ERRORS as err:
            fail(str(err))
        except Exception as err:  # noqa: BLE001 - only the disk-full / file-system cases are handled here
            if disk_full(err):
                fail(f"no space left on the device{_where(err)}: free some space and run the command again "
                     "(finished outputs are kept; the interrupted write left no partial file)")
            if isinstance(err, OSError) and err.errno in FILESYSTEM_ERRNOS:
                fail(filesystem_message(err))
            raise

    return wrapper


def _parents_are_folders(path: Path, option: str) -> None:
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{option} {path}: {parent} is a file, not a folder")
            return


def check_out_dir(path: Path | None, option: str = "--out") -> None:
    """``path`` must be a folder or not exist yet (and no part of it may be a file)."""
    if path is None:
        return
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: exists and is not a folder (expected a folder to write into)")
    _parents_are_folders(path, option)


def check_out_file(path: Path | None, option: str = "--out") -> None:
    """``path`` must be a file (it is replaced) or not exist yet, in a folder that can exist."""
    if path is None:
        return
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a folder (expected a file name to write)")
    _parents_are_folders(path, option)


def wrote(what: str, path) -> None:
    # stderr, so that a command whose stdout is JSON stays machine-readable
    print(f"wrote {what}: {path}", file=sys.stderr)


DEVICE_HELP = "auto (CUDA when available, else the CPU; the log says which), cpu, cuda or cuda:N."
AMP_HELP = "Mixed precision (bfloat16 autocast; CUDA only, refused on the CPU)."


def is_main_process() -> bool:
    """False in the processes of rank > 0 under torchrun (they print nothing)."""
    return os.environ.get("RANK", "0") in ("", "0")


def writer_lock(out: Path, option: str = "--out"):
    """The run folder's lock (``wastegan.locking.folder_lock``) for the whole job, in the process that writes
    there: a second writer is refused at once with the holder's pid. Under torchrun only rank 0 writes, so
    only rank 0 locks."""
    from wastegan.locking import folder_lock

    return folder_lock(out, option=option) if is_main_process() else contextlib.nullcontext(out)


def select_device(spec: str, amp: bool = False):
    """Resolve --device (and check --amp) once per command; says on stderr which device was chosen."""
    from wastegan.device import check_amp, device_note, resolve_device

    device = resolve_device(spec)
    check_amp(amp, device)
    if is_main_process():
        print(device_note(spec, device), file=sys.stderr)
    return device


@contextlib.contextmanager
def distributed(device) -> Iterator:
    """The torchrun process group of this command (a single-process context without torchrun)."""
    from wastegan.distributed import init_from_env

    ctx = init_from_env(device)
    if ctx.enabled and ctx.is_main:
        print(f"distributed: {ctx.world_size} processes ({ctx.backend})", file=sys.stderr)
    try:
        yield ctx
    finally:
        ctx.close()


def read_json_file(path: Path, option: str) -> dict:
    """A JSON object from ``path`` (given as ``option``), or a clear error naming both."""
    from wastegan.data.layout import read_json_object

    if not path.is_file():
        raise FileNotFoundError(f"{option} {path}: file not found")
    return read_json_object(path, f"{option} {path}")
