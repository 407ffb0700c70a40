"""Helpers shared by the command modules: error reporting and output announcements."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable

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
