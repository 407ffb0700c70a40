"""Helpers shared by the command modules: error reporting and output announcements."""

from __future__ import annotations

import contextlib
import functools
import os
import sys
from collections.abc import Callable, Iterator

import typer

from wastegan.data.layout import DatasetError

# Errors that are the user's input, reported as one clear line and exit code 2 (no traceback).
USER_ERRORS = (DatasetError, FileNotFoundError, ValueError)


def fail(message: str, code: int = 2) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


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

    return wrapper


def wrote(what: str, path) -> None:
    # stderr, so that a command whose stdout is JSON stays machine-readable
    print(f"wrote {what}: {path}", file=sys.stderr)


DEVICE_HELP = "auto (CUDA when available, else the CPU; the log says which), cpu, cuda or cuda:N."
AMP_HELP = "Mixed precision (bfloat16 autocast; CUDA only, refused on the CPU)."


def is_main_process() -> bool:
    """False in the processes of rank > 0 under torchrun (they print nothing)."""
    return os.environ.get("RANK", "0") in ("", "0")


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
