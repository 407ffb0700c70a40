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
# (group, command) -> what an interrupted run keeps in OUT and how it goes on
KEPT_ON_INTERRUPT = {
    ("gan", "train"): "OUT/checkpoint.pt, written every checkpoint_every steps, is kept; the same command with "
                      "--resume continues from it bit for bit",
    ("gan", "generate"): "the pairs written are kept; the same command writes the rest",
    ("seg", "train"): "OUT/last.pt, written after each epoch, is kept; the same command with --resume continues "
                      "from it",
    ("seg", "sweep"): "the finished cells are kept; the same command skips them and resumes the cell in training",
    ("data", "render"): "the complete frames are kept; the same command skips them",
    ("sim", "trials"): "the finished trials are in OUT/results.jsonl; the same command runs the rest",
    ("sim", "tune"): "the completed Optuna trials are in OUT/study.db; the same command proposes exactly what an "
                     "uninterrupted study would",
}


def interrupted_line(argv: list[str]) -> str:
    """The one line an interrupted command ends with: what it kept (in its --out) and how to go on."""
    words = [a for a in argv if not a.startswith("-")][:2]
    out = next((argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--out"), None)
    kept = KEPT_ON_INTERRUPT.get(tuple(words))
    if kept is None:
        return "interrupted: finished outputs are kept; run the same command again to continue"
    return f"interrupted: wastegan {' '.join(words)}: {kept.replace('OUT', out) if out else kept}"


def main() -> None:
    """Run the CLI; Ctrl-C ends any command with one line and exit code 130. Every long job writes its
    state atomically as it goes (checkpoints, rows, frames), so what finished is kept and the same
    command (with ``--resume`` where it has one) continues from there; the line says which."""
    try:
        app()
    except SystemExit as done:  # typer ends a KeyboardInterrupt with Exit(130) and no word
        if done.code == INTERRUPTED:
            print(interrupted_line(sys.argv[1:]), file=sys.stderr)
        raise


if __name__ == "__main__":
    main()
