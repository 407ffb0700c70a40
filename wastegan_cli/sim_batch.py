"""``wastegan sim trials`` and ``wastegan sim tune``: batch trials with A_C/A_G/FPR and grasp tuning."""

from __future__ import annotations

from pathlib import Path

import typer

from wastegan_cli.common import check_out_dir, fail, user_errors, wrote

# Options both commands take (typer reads an Option's metadata; one object serves both signatures).
WORKERS = typer.Option(None, min=1,
                       help="Parallel worker processes, or Ray actors (default: 1 local, every CPU on Ray).")
EXECUTOR = typer.Option("local", help="'local' worker processes or 'ray'.")
ADDRESS = typer.Option(None, help="Ray cluster address (default: start a local Ray).")
CELL_CONFIG = typer.Option(None, help="SortingCellConfig YAML (default: built-in defaults).")
SCENARIO = typer.Option(None, help="Scenario YAML (cell, segmenter, grasp; drake_systems/scenario.py): the base "
                                   "that --cell-config and --grasp-params replace parts of.")
TIME_BUDGET = typer.Option(300.0, min=1.0, help="Seconds per trial before it is stopped (timeout).")


def parse_segmenters(specs: list[str]) -> dict[str, str]:
    """``NAME=CKPT`` / ``NAME=KIND`` (a registered segmenter kind such as ``oracle``; a bare one is named after
    itself, a bare CKPT after its file) -> {name: what ``SegmenterChoice.parse`` reads}."""
    from drake_systems.scenario import SEGMENTERS

    segmenters: dict[str, str] = {}
    for item in specs:
        name, sep, target = item.partition("=")
        if not sep:
            target = item
            name = item if item in SEGMENTERS else Path(item).stem
        name, target = name.strip(), target.strip()
        if not name or not target:
            raise ValueError(f"--segmenter {item!r}: expected NAME=CKPT or NAME=oracle")
        if name in segmenters:
            raise ValueError(f"--segmenter: the name {name!r} is given twice; names must be unique")
        if target not in SEGMENTERS and not Path(target).is_file():
            raise FileNotFoundError(f"--segmenter {name}: checkpoint not found: {target}")
        segmenters[name] = target if target in SEGMENTERS else str(Path(target).resolve())
    if not segmenters:
        raise ValueError("give at least one --segmenter NAME=CKPT (or NAME=oracle)")
    return segmenters


def parse_named_files(items: list[str], names: set[str], option: str) -> dict[str, Path]:
    """``NAME=FILE`` pairs of ``option`` -> {name: file}; NAME must be one of the batch's segmenters."""
    found: dict[str, Path] = {}
    for item in items:
        name, sep, path = (part.strip() for part in item.partition("="))
        if not sep or not name or not path:
            raise ValueError(f"{option} {item!r}: expected NAME=FILE.yaml")
        if name not in names:
            raise ValueError(f"{option} {item!r}: no --segmenter named {name!r} "
                             f"(the batch has {', '.join(sorted(names))})")
        if name in found:
            raise ValueError(f"{option}: {name!r} is given twice")
        if not Path(path).is_file():
            raise FileNotFoundError(f"{option} {name}: file not found: {path}")
        found[name] = Path(path)
    return found


def _check_executor(executor: str, address: str | None, max_worker_rss_mb: int | None = None) -> None:
    if executor not in ("local", "ray"):
        raise ValueError(f"--executor must be 'local' or 'ray', got {executor!r}")
    if address is not None and executor != "ray":
        raise ValueError("--address only applies to --executor ray")
    if max_worker_rss_mb is not None and executor != "local":
        raise ValueError("--max-worker-rss-mb only applies to --executor local (Ray has its own memory monitor)")


def base_scenario(scenario: Path | None, cell_config: Path | None, grasp_params: Path | None):
    """The Scenario of ``--scenario`` (default: ``Scenario()``) with its cell replaced by ``--cell-config`` and
    its grasp parameters by ``--grasp-params`` where given."""
    from drake_systems.scenario import compose_scenario

    return compose_scenario(_existing(scenario, "scenario"), cell_config=_existing(cell_config, "cell config"),
                            grasp=_existing(grasp_params, "grasp params"))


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
    grasp_params: Path | None = typer.Option(None, help="GraspParams YAML (default: GraspParams())."),
    segmenter_params: list[str] = typer.Option([], "--segmenter-params",
                                               help="NAME=YAML: GraspParams of one segmenter only; repeatable."),
    segmenter_values: list[str] = typer.Option([], "--segmenter-values",
                                               help="NAME=YAML: Scenario values (dotted paths) of one segmenter "
                                                    "only, e.g. its tuned operating point (sim tune's "
                                                    "best_params_fpr<F>.yaml); repeatable."),
    cell_config: Path | None = CELL_CONFIG,
    scenario: Path | None = SCENARIO,
    time_budget: float = TIME_BUDGET,
    max_worker_rss_mb: int | None = typer.Option(
        None, min=0, help="Local workers: a worker process whose peak resident memory has passed this many MB "
                          "after a trial is replaced by a fresh one (each trial's Drake diagram stays in memory "
                          "until its process ends); 0 = never (default 4096)."),
    incomplete: str = typer.Option("exclude", help="Errored/timed-out trials in the rates: 'exclude' or 'fail'."),
    thumbnails: bool = typer.Option(True, help="Write a per-trial thumbnail (camera, mask, grasp) for montages."),
    retry_errors: bool = typer.Option(True, help="On resume, run the trials recorded as errors again."),
    retry_timeouts: bool = typer.Option(True, help="On resume, run the trials that timed out again (e.g. with a "
                                                   "larger --time-budget)."),
) -> None:
    """Run the paper's protocol for each segmenter on the same scenes; write A_C/A_G/FPR with intervals.

    Every checkpoint is loaded before the batch starts (a corrupt or wrong-kind file is an error, exit 2);
    a second batch into the same --out is refused while one runs. Exits 1, saying why, when no trial ran
    to its end (every one errored or timed out)."""
    from drake_systems.scenario import compose_scenario, load_values
    from drake_systems.trials.batch import run_batch
    from drake_systems.trials.cell_runner import CellTrialRunner
    from drake_systems.trials.executors import make_executor
    from drake_systems.trials.protocol import build_protocol
    from drake_systems.trials.report import summary_markdown, write_report
    from drake_systems.trials.results import BatchFailed
    from wastegan.grasp.params import GraspParams

    _check_executor(executor, address, max_worker_rss_mb)
    check_out_dir(out)
    if incomplete not in ("exclude", "fail"):
        raise ValueError(f"--incomplete must be 'exclude' or 'fail', got {incomplete!r}")
    if runs + paper_only_runs == 0:  # before any checkpoint is loaded
        raise ValueError("--runs and --paper-only-runs are both 0: the batch would run no trial")
    specs = parse_segmenters(segmenter)
    base = base_scenario(scenario, cell_config, grasp_params)
    own = {name: GraspParams.from_yaml(path)
           for name, path in parse_named_files(segmenter_params, set(specs), "--segmenter-params").items()}
    values = {name: load_values(path, base)
              for name, path in parse_named_files(segmenter_values, set(specs), "--segmenter-values").items()}
    runners = {name: CellTrialRunner(compose_scenario(base, grasp=own.get(name), segmenter=target,
                                                      values=values.get(name)), name)
               for name, target in specs.items()}
    protocol = build_protocol(runs, paper_only_runs, seed)
    memory_limit = {} if max_worker_rss_mb is None else {"max_worker_rss_mb": max_worker_rss_mb}  # else the default
    try:
        with make_executor(executor, workers=workers, time_budget_s=time_budget, address=address,
                           **memory_limit) as ex:
            rows = run_batch(runners, protocol, out, ex, seed=seed, thumbnails=thumbnails, retry_errors=retry_errors,
                             retry_timeouts=retry_timeouts)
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
    segmenter: str = typer.Option(..., help="Checkpoint (.pt) or a registered kind ('oracle')."),
    trials: int = typer.Option(..., "--trials", min=1, help="Completed Optuna trials the study should hold."),
    out: Path = typer.Option(..., help="Output folder: study.db, tradeoff.png, best_params_fpr<F>.yaml, "
                                       "tune_summary.json."),
    runs_per_trial: int = typer.Option(8, min=1, help="Contaminant runs per Optuna trial (fixed scenes)."),
    paper_only_runs: int = typer.Option(4, min=1, help="Paper-only runs per Optuna trial (for FPR)."),
    max_fpr: float = typer.Option(0.2, min=0.0, max=1.0,
                                  help="Operating point: the highest A_G with FPR <= this, chosen from the stored "
                                       "trials (another value on a finished study answers without simulating)."),
    workers: int | None = WORKERS,
    executor: str = EXECUTOR,
    address: str | None = ADDRESS,
    seed: int = typer.Option(0, min=0, help="Protocol seed (the tuning scenes) and sampler seed."),
    grasp_params: Path | None = typer.Option(None, help="Base GraspParams YAML: the fields not searched and the "
                                                        "'defaults' of the held-out check (default: the "
                                                        "scenario's)."),
    cell_config: Path | None = CELL_CONFIG,
    scenario: Path | None = SCENARIO,
    storage: str | None = typer.Option(None, help="Optuna storage URL (default: sqlite:///OUT/study.db)."),
    time_budget: float = TIME_BUDGET,
    startup_trials: int = typer.Option(8, min=1, help="Random proposals before TPE models the front."),
    holdout_seed: int | None = typer.Option(None, min=0,
                                            help="Also run the chosen parameters and the defaults on this protocol "
                                                 "seed's scenes (held out from tuning) and report both."),
    holdout_runs: int | None = typer.Option(None, min=1, help="Contaminant runs of the held-out check "
                                                               "(default: --runs-per-trial)."),
    holdout_paper_only_runs: int | None = typer.Option(None, min=1, help="Paper-only runs of the held-out check "
                                                                          "(default: --paper-only-runs)."),
) -> None:
    """Map the A_G / FPR trade-off of the grasp values with Optuna (resumable study); pick the operating point.

    Exits 1, saying why, when no trial meets --max-fpr (tradeoff.png and tune_summary.json show the front)."""
    import time

    from drake_systems.scenario import Scenario
    from drake_systems.trials.results import BatchFailed
    from drake_systems.trials.tune import best_params_name, tune
    from wastegan.grasp.params import GraspParams

    started = time.monotonic()
    _check_executor(executor, address)
    check_out_dir(out)
    target = parse_segmenters([f"tuned={segmenter}"])["tuned"]
    try:
        summary = tune(
            segmenter=target,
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
            scenario=_existing(scenario, "scenario") and Scenario.load(scenario),
            storage=storage,
            n_startup_trials=startup_trials,
            holdout_seed=holdout_seed,
            holdout_runs=holdout_runs,
            holdout_paper_only_runs=holdout_paper_only_runs,
        )
    except BatchFailed as err:
        fail(f"{err}\nThe study stopped; running the command again runs this trial again.", code=1)
    print(tune_report(summary))
    if summary["simulated_trials"] == 0 and not (summary.get("holdout") or {}).get("simulated_runs"):
        print(f"answered from the {summary['n_trials']} stored trials without simulating "
              f"({time.monotonic() - started:.1f} s)")
    wrote("study", out / "study.db" if storage is None else storage)
    wrote("trade-off plot", out / "tradeoff.png")
    wrote("summary", out / "tune_summary.json")
    if summary["best"] is None:
        lowest = summary["lowest_fpr"]
        fail(f"no trial met FPR <= {max_fpr:g} (the lowest FPR is {lowest['fpr']:.3f}, trial #{lowest['number']}, "
             f"A_G {lowest['a_g']:.3f}); {best_params_name(max_fpr)} not written. Relax --max-fpr or run more "
             f"--trials; "
             f"the front is in {out / 'tradeoff.png'}", code=1)
    for warning in summary.get("warnings", []):
        print(f"warning: {warning}")
    wrote("best params", out / summary["best_params"])


def _rate(rate: dict | None) -> str:
    if rate is None or rate.get("value") is None:
        return "n/a"
    return f"{rate['value']:.3f} [{rate['low']:.2f}, {rate['high']:.2f}] ({rate['k']}/{rate['n']})"


def tune_report(summary: dict) -> str:
    """The front, the chosen point and the held-out check as Markdown."""
    lines = [f"Pareto front of {summary['n_trials']} trials (A_G up, FPR down; unfinished runs count as failures):",
             "", "| trial | A_G | FPR | A_C | threshold | cup radius (m) | min area (px) |",
             "|---|---|---|---|---|---|---|"]
    by_number = {r["number"]: r for r in summary["trials"]}
    for number in summary["front"]:
        r = by_number[number]
        g, values = r["grasp_params"], r["values"]
        threshold = g["region_threshold"] if g.get("region_threshold") is not None else g["threshold"]
        radius = values.get("cell.suction.radius")
        mark = " *" if summary["best"] is not None and number == summary["best"]["number"] else ""
        lines.append(f"| #{number}{mark} | {r['a_g']:.3f} | {r['fpr']:.3f} | {r['a_c']:.3f} | {threshold:.4f} "
                     f"| {'base' if radius is None else f'{radius:.4f}'} | {g['min_area_px']} |")
    best = summary["best"]
    lines.append("")
    if best is not None:
        lines.append(f"chosen for FPR <= {summary['max_fpr']:g}: trial #{best['number']}, A_G={best['a_g']:.3f} "
                     f"FPR={best['fpr']:.3f}")
    holdout = summary.get("holdout")
    if holdout:
        lines += ["", f"held-out check (protocol seed {holdout['seed']}: {holdout['runs']} contaminant + "
                      f"{holdout['paper_only_runs']} paper-only runs):", "",
                  "| parameters | A_G | FPR | A_C | errors | timeouts |", "|---|---|---|---|---|---|"]
        for key in ("tuned", "default"):
            entry = holdout.get(key)
            if entry is None:
                continue
            label = f"chosen (trial #{entry['trial']})" if key == "tuned" else "defaults"
            lines.append(f"| {label} | {_rate(entry['a_g'])} | {_rate(entry['fpr'])} | {_rate(entry['a_c'])} "
                         f"| {entry['n_error']} | {entry['n_timeout']} |")
        for metric, cmp in (holdout.get("tuned_vs_default") or {}).items():
            if cmp["n_pairs"] == 0:
                continue
            p = "n/a" if cmp["p_value"] is None else f"{cmp['p_value']:.3f}"
            lines.append(f"{metric}: chosen - defaults = {cmp['difference']:+.3f} on {cmp['n_pairs']} paired runs "
                         f"(exact McNemar p = {p})")
    return "\n".join(lines)
