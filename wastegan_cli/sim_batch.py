"""``wastegan sim trials`` and ``wastegan sim tune``: batch trials with A_C/A_G/FPR and grasp tuning."""

from __future__ import annotations

from pathlib import Path

import typer

from wastegan_cli.common import fail, user_errors, wrote

# Options both commands take (typer reads an Option's metadata; one object serves both signatures).
WORKERS = typer.Option(None, min=1,
                       help="Parallel worker processes, or Ray actors (default: 1 local, every CPU on Ray).")
EXECUTOR = typer.Option("local", help="'local' worker processes or 'ray'.")
ADDRESS = typer.Option(None, help="Ray cluster address (default: start a local Ray).")
CELL_CONFIG = typer.Option(None, help="SortingCellConfig YAML (default: built-in defaults).")
TIME_BUDGET = typer.Option(300.0, min=1.0, help="Seconds per trial before it is stopped (timeout).")


def parse_segmenters(specs: list[str]) -> dict[str, str]:
    """``NAME=CKPT`` / ``NAME=oracle`` (a bare ``oracle`` or ``CKPT`` is named after itself) -> {name: spec}."""
    segmenters: dict[str, str] = {}
    for item in specs:
        name, sep, target = item.partition("=")
        if not sep:
            target = item
            name = "oracle" if item == "oracle" else Path(item).stem
        name, target = name.strip(), target.strip()
        if not name or not target:
            raise ValueError(f"--segmenter {item!r}: expected NAME=CKPT or NAME=oracle")
        if name in segmenters:
            raise ValueError(f"--segmenter: the name {name!r} is given twice; names must be unique")
        if target != "oracle" and not Path(target).is_file():
            raise FileNotFoundError(f"--segmenter {name}: checkpoint not found: {target}")
        segmenters[name] = target
    if not segmenters:
        raise ValueError("give at least one --segmenter NAME=CKPT (or NAME=oracle)")
    return segmenters


def _check_executor(executor: str, address: str | None) -> None:
    if executor not in ("local", "ray"):
        raise ValueError(f"--executor must be 'local' or 'ray', got {executor!r}")
    if address is not None and executor != "ray":
        raise ValueError("--address only applies to --executor ray")


def _existing(path: Path | None, what: str) -> str | None:
    if path is None:
        return None
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    return str(path.resolve())


@user_errors
def trials(
    segmenter: list[str] = typer.Option(..., "--segmenter", help="NAME=CKPT or NAME=oracle; repeat to compare."),
    out: Path = typer.Option(..., help="Output folder (resumed when it already holds results)."),
    runs: int = typer.Option(58, min=0, help="Contaminant runs per segmenter (classes cycle 1..4)."),
    paper_only_runs: int = typer.Option(10, min=0, help="Paper-only runs per segmenter (for FPR)."),
    workers: int | None = WORKERS,
    executor: str = EXECUTOR,
    address: str | None = ADDRESS,
    seed: int = typer.Option(0, min=0, help="Protocol seed: picks the scenes, the same for every segmenter."),
    grasp_params: Path | None = typer.Option(None, help="GraspParams YAML (default: sized to the cell's cup)."),
    cell_config: Path | None = CELL_CONFIG,
    time_budget: float = TIME_BUDGET,
    incomplete: str = typer.Option("exclude", help="Errored/timed-out trials in the rates: 'exclude' or 'fail'."),
    thumbnails: bool = typer.Option(True, help="Write a per-trial thumbnail (camera, mask, grasp) for montages."),
    retry_errors: bool = typer.Option(True, help="On resume, run the trials recorded as errors again "
                                                 "(timed-out trials are kept)."),
) -> None:
    """Run the paper's protocol for each segmenter on the same scenes; write A_C/A_G/FPR with intervals.

    Exits 1, saying why, when no trial ran to its end (every one errored or timed out)."""
    from drake_systems.trials.batch import run_batch
    from drake_systems.trials.cell_runner import CellTrialRunner
    from drake_systems.trials.executors import make_executor
    from drake_systems.trials.protocol import build_protocol
    from drake_systems.trials.report import summary_markdown, write_report
    from drake_systems.trials.results import BatchFailed
    from wastegan.grasp.params import GraspParams

    _check_executor(executor, address)
    if incomplete not in ("exclude", "fail"):
        raise ValueError(f"--incomplete must be 'exclude' or 'fail', got {incomplete!r}")
    specs = parse_segmenters(segmenter)
    # None: the cell's default GraspParams, sized to its suction cup
    params = GraspParams.from_yaml(grasp_params).to_dict() if grasp_params else None
    config = _existing(cell_config, "cell config")
    runners = {
        name: CellTrialRunner(segmenter=target if target == "oracle" else str(Path(target).resolve()),
                              cell_config=config, grasp_params=params)
        for name, target in specs.items()
    }
    protocol = build_protocol(runs, paper_only_runs, seed)
    try:
        with make_executor(executor, workers=workers, time_budget_s=time_budget, address=address) as ex:
            rows = run_batch(runners, protocol, out, ex, seed=seed, thumbnails=thumbnails, retry_errors=retry_errors)
    except BatchFailed as err:
        fail(str(err), code=1)
    summary = write_report(rows, out, incomplete)
    print(summary_markdown(summary).split("\n## ")[0])
    wrote("results", out / "results.jsonl")
    wrote("summary", out / "summary.json")
    wrote("table", out / "summary.md")
    wrote("plot", out / "bars.png")
    for file in summary["files"]["montages"].values():
        wrote("montage", out / file)


@user_errors
def tune_command(
    segmenter: str = typer.Option(..., help="Checkpoint (.pt) or 'oracle'."),
    trials: int = typer.Option(..., "--trials", min=1, help="Completed Optuna trials the study should hold."),
    out: Path = typer.Option(..., help="Output folder: study.db, best_params.yaml, tradeoff.png."),
    runs_per_trial: int = typer.Option(8, min=1, help="Contaminant runs per Optuna trial (fixed scenes)."),
    paper_only_runs: int = typer.Option(4, min=0, help="Paper-only runs per Optuna trial (for FPR)."),
    max_fpr: float = typer.Option(0.2, min=0.0, max=1.0, help="Constraint: FPR must not exceed this."),
    workers: int | None = WORKERS,
    executor: str = EXECUTOR,
    address: str | None = ADDRESS,
    seed: int = typer.Option(0, min=0, help="Protocol seed (the scenes) and sampler seed."),
    grasp_params: Path | None = typer.Option(None, help="Base GraspParams YAML for the fields not searched."),
    cell_config: Path | None = CELL_CONFIG,
    storage: str | None = typer.Option(None, help="Optuna storage URL (default: sqlite:///OUT/study.db)."),
    time_budget: float = TIME_BUDGET,
) -> None:
    """Search GraspParams with Optuna: maximise A_G subject to FPR <= --max-fpr (resumable study)."""
    from drake_systems.trials.tune import tune
    from wastegan.grasp.params import GraspParams

    _check_executor(executor, address)
    target = parse_segmenters([f"tuned={segmenter}"])["tuned"]
    summary = tune(
        segmenter=target if target == "oracle" else str(Path(target).resolve()),
        out=out,
        n_trials=trials,
        runs_per_trial=runs_per_trial,
        paper_only_runs=paper_only_runs,
        max_fpr=max_fpr,
        seed=seed,
        workers=workers,
        executor=executor,
        address=address,
        time_budget_s=time_budget,
        base_params=GraspParams.from_yaml(grasp_params) if grasp_params else None,
        cell_config=_existing(cell_config, "cell config"),
        storage=storage,
    )
    best = summary["best"]
    feasible = "" if best["feasible"] else f" (no trial met FPR <= {max_fpr}; lowest-FPR trial shown)"
    print(f"best trial #{best['number']}: A_G={best['a_g']:.3f} FPR={best['fpr'] or 0.0:.3f}{feasible}")
    wrote("study", out / "study.db" if storage is None else storage)
    wrote("best params", out / "best_params.yaml")
    wrote("trade-off plot", out / "tradeoff.png")
    wrote("summary", out / "tune_summary.json")
