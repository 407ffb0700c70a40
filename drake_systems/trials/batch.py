"""A resumable batch: every segmenter on every protocol run, results appended as they finish.

Output folder:
  batch.json      the manifest: protocol (counts, seed), each segmenter's runner description,
                  executor settings. A resumed batch must agree with it (same seed, same runner for a
                  segmenter name); counts may grow because the protocol is prefix-stable.
  results.jsonl   one row per finished trial (see results.py); errored trials are run again on resume
                  (``retry_errors``), timed-out ones are kept
  trials/         per-trial thumbnails written by the workers (SEGMENTER/RUN_ID.png)
  summary.json, summary.md, bars.png, montage_SEGMENTER.png   (report.py)

Tasks are interleaved run by run (run 0 for every segmenter, then run 1, ...), so a batch stopped
early still holds paired results for every segmenter. A batch in which no trial ran to its end (all
errored or timed out) raises ``BatchFailed`` saying why, after recording the rows.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tqdm import tqdm

from drake_systems.trials.protocol import RunSpec
from drake_systems.trials.results import STATUS_ERROR, STATUS_OK, BatchFailed, ResultsLog, failure_summary, row_key
from drake_systems.trials.runner import TrialRunner, TrialTask
from wastegan.atomic import write_json

MANIFEST = "batch.json"
RESULTS = "results.jsonl"
THUMBNAILS = "trials"


def _conflicts(recorded: dict[str, Any], specs: dict[str, Any]) -> list[str]:
    """Names in ``specs`` recorded with another spec."""
    return [name for name, spec in specs.items() if name in recorded and recorded[name] != spec]


def _check_manifest(out: Path, manifest: dict[str, Any]) -> dict[str, Any]:
    """Merge ``manifest`` into an existing one, refusing changes that would mix incomparable results."""
    path = out / MANIFEST
    if not path.exists():
        return manifest
    try:
        old = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None
    if old.get("seed") != manifest["seed"]:
        raise ValueError(
            f"{path}: this folder holds a batch with protocol seed {old.get('seed')}, not {manifest['seed']}; "
            "use another --out or the same --seed"
        )
    for name in _conflicts(old.get("segmenters", {}), manifest["segmenters"]):
        raise ValueError(
            f"{path}: segmenter {name!r} was run as {old['segmenters'][name]}, now {manifest['segmenters'][name]}; "
            "give the new configuration another name or use another --out"
        )
    merged = dict(old)
    merged.update({k: v for k, v in manifest.items() if k != "segmenters"})
    merged["segmenters"] = {**old.get("segmenters", {}), **manifest["segmenters"]}
    merged["runs"] = max(old.get("runs", 0), manifest["runs"])
    merged["paper_only_runs"] = max(old.get("paper_only_runs", 0), manifest["paper_only_runs"])
    return merged


def changed_segmenters(out: str | Path, segmenters: dict[str, TrialRunner]) -> list[str]:
    """Names in ``segmenters`` that ``out``'s batch recorded with another configuration (e.g. other weights);
    run_batch refuses to mix their results."""
    path = Path(out) / MANIFEST
    if not path.is_file():
        return []
    try:
        recorded = json.loads(path.read_text()).get("segmenters", {})
    except json.JSONDecodeError:
        return []  # run_batch reports the damaged file
    return _conflicts(recorded, {name: runner.describe() for name, runner in segmenters.items()})


def run_batch(
    segmenters: dict[str, TrialRunner],
    protocol: list[RunSpec],
    out: str | Path,
    executor: Any,
    seed: int = 0,
    thumbnails: bool = True,
    progress: bool = True,
    retry_errors: bool = True,
) -> list[dict[str, Any]]:
    """Run the trials not yet in ``out/results.jsonl`` (with ``retry_errors``, also those recorded
    as errors); return all rows for these segmenters and runs.

    ``executor`` is a LocalExecutor or RayExecutor (anything with ``map(tasks)`` and ``describe()``).
    Raises ``BatchFailed`` (rows recorded) when none of the rows is a trial that ran to its end.
    """
    if not segmenters:
        raise ValueError("no segmenters given")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "seed": seed,
        "runs": sum(1 for r in protocol if not r.paper_only),
        "paper_only_runs": sum(1 for r in protocol if r.paper_only),
        "segmenters": {name: runner.describe() for name, runner in segmenters.items()},
        "executor": executor.describe(),
    }
    write_json(out / MANIFEST, _check_manifest(out, manifest))

    log = ResultsLog(out / RESULTS)
    done = {row_key(row) for row in log.load() if not (retry_errors and row.get("status") == STATUS_ERROR)}
    thumbnail_dir = str(out / THUMBNAILS) if thumbnails else None
    tasks = [
        TrialTask(name, run, runner, thumbnail_dir)
        for run in protocol
        for name, runner in segmenters.items()
        if (name, run.run_id) not in done
    ]
    total = len(protocol) * len(segmenters)
    with tqdm(total=total, initial=total - len(tasks), desc="trials", unit="trial", disable=not progress) as bar:
        for row in executor.map(tasks):
            log.append(row)
            bar.update(1)
            bar.set_postfix_str(f"{row['segmenter']} {row['run_id']} {row['status']}", refresh=False)

    wanted = {(name, run.run_id) for run in protocol for name in segmenters}
    rows = [row for row in log.load() if row_key(row) in wanted]
    if rows and not any(row.get("status") == STATUS_OK for row in rows):
        errors = sum(row.get("status") == STATUS_ERROR for row in rows)
        raise BatchFailed(
            f"no trial of the batch in {out} ran to its end ({errors} errored, {len(rows) - errors} timed out), "
            f"so nothing was measured:\n{failure_summary(rows)}\nThe rows are in {out / RESULTS}; running the "
            "batch again retries the errored trials.", rows)
    return rows
