"""Entry point: ``wastegan {data,gan,seg,grasp,sim} ...`` and ``wastegan demo``."""

from __future__ import annotations

import sys

import typer

from wastegan import __version__
from wastegan_cli import data, gan, grasp, seg, sim
from wastegan_cli.demo import demo

app = typer.Typer(
    name="wastegan",
    help="WasteGAN data augmentation, segmenters, grasp selection and the simulated sorting cell.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain click help: option names are never cut at 80 columns
)
app.add_typer(data.app, name="data", help="Render, validate and summarise labeled datasets.")
app.add_typer(gan.app, name="gan", help="Train WasteGAN / baselines and generate image+mask pairs.")
app.add_typer(seg.app, name="seg", help="Train and evaluate segmenters; the augmentation-ratio study.")
app.add_typer(grasp.app, name="grasp", help="Suction grasp-point selection from segmentation masks.")
app.add_typer(sim.app, name="sim", help="Simulated sorting trials in the Drake robot cell.")
app.command("demo")(demo)


@app.callback()
def _root(version: bool = typer.Option(False, "--version", help="Print the version and exit.")) -> None:
    if version:
        print(__version__)
        raise typer.Exit()


INTERRUPTED = 130  # the shell's code for a command ended by SIGINT (128 + 2)


def main() -> None:
    """Run the CLI; Ctrl-C ends any command with one line and exit code 130. Every long job writes its
    state atomically as it goes (checkpoints, rows, frames), so what finished is kept and the same
    command (with ``--resume`` where it has one) continues from there."""
    try:
        app()
    except SystemExit as done:  # typer ends a KeyboardInterrupt with Exit(130) and no word
        if done.code == INTERRUPTED:
            print("interrupted: finished outputs are kept; run the same command again (with --resume where it "
                  "has one) to continue", file=sys.stderr)
        raise


if __name__ == "__main__":
    main()
