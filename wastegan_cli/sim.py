"""``wastegan sim`` commands: one trial (sim_trial.py), batches and tuning (sim_batch.py).

The command functions live in their modules and are registered here, so the imports run one way
(sim -> sim_trial, sim_batch) and neither module needs this one.
"""

from __future__ import annotations

import typer

from wastegan_cli import sim_batch, sim_trial

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)  # plain help: no names cut at 80 columns
app.command("trial")(sim_trial.trial)
app.command("trials")(sim_batch.trials)
app.command("tune")(sim_batch.tune_command)

__all__ = ["app"]
