"""Batch sorting trials: the paper's protocol, A_C/A_G/FPR with intervals, executors, reports, tuning.

    from drake_systems.trials import CellTrialRunner, LocalExecutor, build_protocol, run_batch, write_report

    if __name__ == "__main__":  # workers start with "spawn", which re-imports the main script
        runners = {"no_aug": CellTrialRunner.of("models/noaug.pt"), "oracle": CellTrialRunner.of("oracle")}
        with LocalExecutor(workers=2, time_budget_s=300) as executor:
            rows = run_batch(runners, build_protocol(58, 10, seed=0), "out/trials", executor)
        summary = write_report(rows, "out/trials")    # summary.json/.md, bars.png, montages
        tune("oracle", "out/tune", n_trials=20)       # Optuna A_G/FPR front -> tradeoff.png, best_params_fpr0.2.yaml

Modules: protocol (run list), results (rows, results.jsonl), metrics (rates, Wilson intervals,
McNemar), runner (worker-side task execution), cell_runner (the Drake cell as a trial runner),
executors (local processes, Ray), batch (resumable batch), report (files), tune (Optuna).
Nothing here imports pydrake at import time; the cell is built inside the workers.
"""

from drake_systems.trials.batch import run_batch
from drake_systems.trials.cell_runner import CellTrialRunner
from drake_systems.trials.executors import LocalExecutor, RayExecutor, make_executor
from drake_systems.trials.metrics import paired_comparison, segmenter_summary, summarize, wilson_rate
from drake_systems.trials.protocol import RunSpec, build_protocol
from drake_systems.trials.report import write_report
from drake_systems.trials.results import ResultsLog, make_row

__all__ = [
    "CellTrialRunner",
    "LocalExecutor",
    "RayExecutor",
    "ResultsLog",
    "RunSpec",
    "build_protocol",
    "make_executor",
    "make_row",
    "paired_comparison",
    "run_batch",
    "segmenter_summary",
    "summarize",
    "wilson_rate",
    "write_report",
]
