"""``wastegan demo``: the main job on the embedded default.

Compares the small segmenters shipped in ``models/segmenters/`` (trained without augmentation, with
wasteGAN pairs and with semanticGAN pairs; each has a card with the commands that produced it) and
the ground-truth oracle on the same simulated sorting scenes, prints the A_C / A_G / FPR table and
writes the plots and one Meshcat replay; with the generators shipped in ``models/gans/`` (sampler files
of ``gan export``), a grid of their image/mask pairs beside. Nothing is downloaded.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from wastegan.paths import MODELS_DIR
from wastegan_cli.common import fail, user_errors, wrote

# name -> checkpoint file in models/segmenters/ (its card is the .md beside it)
DEMO_SEGMENTERS = {
    "no_aug": "no_aug.pt",
    "wastegan_aug": "wastegan_aug.pt",
    "semanticgan_aug": "semanticgan_aug.pt",
}
PROTOCOLS = {"reduced": (12, 4), "paper": (58, 10)}


def demo_segmenters(models_dir: Path = MODELS_DIR) -> dict[str, str]:
    """{name: checkpoint path} of the shipped demo segmenters plus the oracle; a missing file is an error."""
    folder = models_dir / "segmenters"
    found = {}
    for name, file in DEMO_SEGMENTERS.items():
        path = folder / file
        if not path.is_file():
            raise FileNotFoundError(
                f"demo segmenter {name!r} not found at {path}; the study regenerates the shipped models "
                "(SCALE=cpu bash benchmarks/study/reproduce.sh, see models/README.md)"
            )
        found[name] = str(path)
    found["oracle"] = "oracle"
    return found


def write_generator_grids(folder: Path, out: Path, n: int = 16) -> list[Path]:
    """A sample grid (samples 0..n-1, seed 0) of every shipped generator in ``folder``; [] when there are none."""
    from wastegan.gan.generate import write_sample_grid

    grids = []
    for sampler in sorted(folder.glob("*.pt")) if folder.is_dir() else []:
        write_sample_grid(sampler, out / f"{sampler.stem}.png", n)
        grids.append(out / f"{sampler.stem}.png")
    return grids


@user_errors
def demo(
    protocol: str = typer.Option("reduced", help="'reduced' (12 contaminant + 4 paper-only runs per segmenter) "
                                                 "or 'paper' (58 + 10)."),
    out: Path = typer.Option(Path("out/demo"), help="Output folder (a re-run resumes it)."),
    workers: int = typer.Option(2, min=1, help="Parallel worker processes."),
    seed: int = typer.Option(0, min=0, help="Protocol seed (picks the scenes)."),
    replay: bool = typer.Option(True, help="Also write one Meshcat HTML replay of a wasteGAN-segmenter trial."),
    models: Path = typer.Option(MODELS_DIR, help="Folder holding segmenters/{no_aug,wastegan_aug,semanticgan_aug}.pt."),
    runs: int = typer.Option(None, min=1, help="Override the protocol's contaminant runs per segmenter."),
    paper_only_runs: int = typer.Option(None, min=0, help="Override the protocol's paper-only runs."),
) -> None:
    """Run simulated sorting trials with the shipped segmenters and print the A_C/A_G/FPR table."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"--protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    from drake_systems.trials import CellTrialRunner, LocalExecutor, build_protocol, run_batch, write_report
    from drake_systems.trials.batch import changed_segmenters
    from drake_systems.trials.results import BatchFailed

    default_runs, default_paper_only = PROTOCOLS[protocol]
    runs = default_runs if runs is None else runs
    paper_only = default_paper_only if paper_only_runs is None else paper_only_runs
    segmenters = demo_segmenters(models)
    runners = {name: CellTrialRunner.of(spec, name=name) for name, spec in segmenters.items()}
    plan = build_protocol(runs, paper_only, seed=seed)
    print(f"demo: {len(runners)} segmenters x {len(plan)} scenes ({runs} contaminant + {paper_only} paper-only), "
          f"{workers} workers -> {out}")
    stale = changed_segmenters(out, runners)
    if stale:
        # The shipped models changed since this folder was written: keep the old results, start afresh.
        kept = out.with_name(f"{out.name}.previous-{time.strftime('%Y%m%d-%H%M%S')}")
        out.rename(kept)
        print(f"{out} holds results of other {', '.join(stale)} weights; moved it to {kept}")
    try:
        with LocalExecutor(workers=workers, time_budget_s=300) as executor:
            rows = run_batch(runners, plan, out, executor, seed=seed)
    except BatchFailed as err:
        fail(str(err), code=1)
    write_report(rows, out)
    print((out / "summary.md").read_text())
    wrote("summary (JSON)", out / "summary.json")
    wrote("bar plot with 95% intervals", out / "bars.png")
    for grid in write_generator_grids(models / "gans", out / "gan_samples"):
        wrote("generated pairs", grid)
    if replay:
        from wastegan_cli.sim_trial import run_and_save_trial

        first = next(run for run in plan if not run.paper_only)
        run_and_save_trial(segmenters["wastegan_aug"], first.scene_seed, first.contaminant_class, False,
                           out / "replay", html=out / "replay.html")
    wrote("demo outputs", out)
