"""The ``wastegan`` command line (typer), the layer above both ``wastegan`` (ML) and ``drake_systems``.

One sub-app per command group, one module each; ``main.py`` assembles them. Modules import their
heavy dependencies (torch, pydrake) inside the commands, so ``wastegan --help`` and ``wastegan data
check`` stay fast.
"""

from wastegan_cli.main import app, main

__all__ = ["app", "main"]
