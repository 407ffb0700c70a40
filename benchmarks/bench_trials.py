"""Benchmark: sorting-trial throughput with 1 vs 2 worker processes, and the paper protocol's wall time.

    .venv/bin/python benchmarks/bench_trials.py [--trials 6] [--segmenter oracle] [--full]

Measures steady-state trials per minute (workers warmed up first, so cell building is not counted)
with --workers 1 and --workers 2 on the same runs (trial lengths vary a lot between scenes: a
successful pick simulates the whole transfer), the scaling ratio, and the projected wall time of
the paper protocol (3 segmenters x (58 + 10) runs) at the 2-worker rate plus one cell build per
worker and segmenter. ``--full`` also runs that protocol for real (three copies of --segmenter under
different names) and reports the measured time. Target: full protocol <= 20 minutes on 2 cores.
Numbers depend on machine load (other processes on the same cores slow every figure).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drake_systems.trials.batch import run_batch  # noqa: E402
from drake_systems.trials.cell_runner import CellTrialRunner  # noqa: E402
from drake_systems.trials.executors import LocalExecutor  # noqa: E402
from drake_systems.trials.protocol import PAPER_CONTAMINANT_RUNS, PAPER_ONLY_RUNS, build_protocol  # noqa: E402
from drake_systems.trials.report import write_report  # noqa: E402

TARGET_MINUTES = 20.0
N_SEGMENTERS = 3


def timed_batch(executor: LocalExecutor, runner: CellTrialRunner, runs: int, paper: int, seed: int, out: Path):
    protocol = build_protocol(runs, paper, seed)
    start = time.perf_counter()
    rows = run_batch({"bench": runner}, protocol, out, executor, seed=seed, thumbnails=False, progress=False)
    return time.perf_counter() - start, rows


def measure(workers: int, runner: CellTrialRunner, trials: int, tmp: Path) -> dict:
    with LocalExecutor(workers=workers, time_budget_s=600) as executor:
        # warm-up: one trial per worker builds its cell (different seed, so no scene is reused)
        warm_s, warm_rows = timed_batch(executor, runner, workers, 0, 99, tmp / f"warm{workers}")
        elapsed, rows = timed_batch(executor, runner, trials, 0, 7, tmp / f"run{workers}")
    per_trial = [r["wall_s"] for r in rows]
    stages = {}
    for stage in ("build", "settle", "perceive", "plan", "execute"):
        values = [r["timings"][stage] for r in rows if stage in (r.get("timings") or {})]
        if values:
            stages[stage] = statistics.median(values)
    return {
        "workers": workers,
        "trials": len(rows),
        "elapsed_s": elapsed,
        "trials_per_minute": 60.0 * len(rows) / elapsed,
        "median_trial_s": statistics.median(per_trial),
        "warmup_s": warm_s,
        "build_s": statistics.median(r["build_s"] for r in warm_rows),
        "statuses": dict(Counter(r["status"] for r in rows)),
        "errors": sorted({r["failure_reason"] for r in rows if r["status"] != "ok"}),
        "median_stage_s": stages,
        "load_average_1min": os.getloadavg()[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=6, help="timed trials (the same runs for 1 and 2 workers)")
    parser.add_argument("--segmenter", default="oracle", help="'oracle' or a checkpoint path")
    parser.add_argument("--full", action="store_true", help="also run the full paper protocol (3 x 68 trials)")
    parser.add_argument("--json", type=Path, help="write the figures here too")
    args = parser.parse_args()

    runner = CellTrialRunner.of(args.segmenter)
    print("sorting-trial throughput (numbers depend on machine load)")
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        one = measure(1, runner, args.trials, tmp)
        two = measure(2, runner, args.trials, tmp)  # the same runs: the ratio compares equal work
        total_trials = N_SEGMENTERS * (PAPER_CONTAMINANT_RUNS + PAPER_ONLY_RUNS)
        projected_min = total_trials / two["trials_per_minute"] + N_SEGMENTERS * two["build_s"] / 60.0
        figures = {"segmenter": args.segmenter, "workers_1": one, "workers_2": two,
                   "scaling_ratio": two["trials_per_minute"] / one["trials_per_minute"],
                   "protocol_trials": total_trials, "projected_protocol_minutes_2_workers": projected_min,
                   "target_minutes": TARGET_MINUTES}
        for f in (one, two):
            print(f"  --workers {f['workers']}: {f['trials']} trials in {f['elapsed_s']:.1f} s = "
                  f"{f['trials_per_minute']:.2f} trials/min (median trial {f['median_trial_s']:.1f} s, "
                  f"cell build {f['build_s']:.1f} s, statuses {f['statuses']}, load avg {f['load_average_1min']:.1f})")
            print(f"      median stage seconds: {', '.join(f'{k} {v:.2f}' for k, v in f['median_stage_s'].items())}"
                  + (f"; not ok: {f['errors']}" if f["errors"] else ""))
        print(f"  scaling ratio (2 workers / 1 worker): {figures['scaling_ratio']:.2f}x")
        print(f"  paper protocol {N_SEGMENTERS} x {PAPER_CONTAMINANT_RUNS + PAPER_ONLY_RUNS} = {total_trials} trials, "
              f"projected with 2 workers: {projected_min:.1f} min (target <= {TARGET_MINUTES:.0f} min: "
              f"{'met' if projected_min <= TARGET_MINUTES else 'NOT met'})")
        if args.full:
            segmenters = {f"seg{i}": runner for i in range(N_SEGMENTERS)}
            protocol = build_protocol(PAPER_CONTAMINANT_RUNS, PAPER_ONLY_RUNS, 0)
            start = time.perf_counter()
            with LocalExecutor(workers=2, time_budget_s=600) as executor:
                rows = run_batch(segmenters, protocol, tmp / "full", executor)
            measured_min = (time.perf_counter() - start) / 60.0
            summary = write_report(rows, tmp / "full")
            figures["measured_protocol_minutes_2_workers"] = measured_min
            figures["full_protocol_a_g"] = {k: v["a_g"]["value"] for k, v in summary["segmenters"].items()}
            print(f"  paper protocol measured with 2 workers: {measured_min:.1f} min "
                  f"({'met' if measured_min <= TARGET_MINUTES else 'NOT met'}); A_G per copy: "
                  f"{figures['full_protocol_a_g']}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
