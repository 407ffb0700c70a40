"""The ``wastegan`` command line (typer). One sub-app per command group, one module each."""

from wastegan.cli.main import app, main

__all__ = ["app", "main"]
