"""Entry point: ``wastegan {data,gan,seg,grasp,sim} ...`` and ``wastegan demo``."""

from __future__ import annotations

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


def main() -> None:
    app()


if __name__ == "__main__":
    main()
