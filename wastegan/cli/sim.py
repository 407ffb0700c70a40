"""``wastegan sim`` commands: one trial (sim_trial.py), batches and tuning (sim_batch.py)."""

from __future__ import annotations

import typer

app = typer.Typer(no_args_is_help=True)

from wastegan.cli import sim_batch, sim_trial  # noqa: E402  (modules register their commands on `app`)

__all__ = ["app", "sim_batch", "sim_trial"]
