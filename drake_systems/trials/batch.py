"""A resumable batch: every segmenter on every protocol run, results appended as they finish.

Output folder:
  batch.json      the manifest: protocol (counts, seed), each segmenter's runner description,
                  executor settings. A resumed batch must agree with it (same seed, same runner for a
                  segmenter name); counts may grow because the protocol is prefix-stable.
  results.jsonl   one row per finished trial (see results.py); errored and timed-out trials are run
                  again on resume (``retry_errors``, ``retry_timeouts``)
  .lock           held while a batch writes here: a second batch into the same folder is refused
                  (``wastegan.locking.FolderInUse``) instead of running every trial twice
  trials/         per-trial thumbnails written by the workers (SEGMENTER/RUN_ID.png)
  summary.json, summary.md, bars.png, montage_SEGMENTER.png   (report.py)

Tasks are interleaved run by run (run 0 for every segmenter, then run 1, ...), so a batch stopped
early still holds paired results for every segmenter. A batch in which no trial ran to its end (all
errored or timed out) raises ``BatchFailed`` saying why, after recording the rows.

Before anything is written, every runner that has a ``validate()`` method is asked to check its
inputs (``CellTrialRunner`` loads its segmenter checkpoint and cell config): a corrupt or wrong-kind
checkpoint is a ValueError naming the segmenter and the file, not a batch of error rows.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tqdm import tqdm

from drake_systems.trials.protocol import RunSpec
from drake_systems.trials.results import (
    STATUS_ERROR,
    STATUS_OK,
    STATUS_TIMEOUT,
    BatchFailed,
    ResultsLog,
    failure_summary,
    row_key,
)
from drake_systems.trials.runner import TrialRunner, TrialTask
from wastegan.atomic import write_json
from wastegan.locking import folder_lock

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


def validate_runners(segmenters: dict[str, TrialRunner]) -> None:
    """Ask each runner that can (``validate()``) to check its inputs; ValueError names the segmenter."""
    for name, runner in segmenters.items():
        check = getattr(runner, "validate", None)
        if check is None:
            continue
        try:
            check()
        except (ValueError, FileNotFoundError) as err:
            raise type(err)(f"segmenter {name!r}: {err}") from None


def run_batch(
    segmenters: dict[str, TrialRunner],
    protocol: list[RunSpec],
    out: str | Path,
    executor: Any,
    seed: int = 0,
    thumbnails: bool = True,
    progress: bool = True,
    retry_errors: bool = True,
    retry_timeouts: bool = True,
    validate: bool = True,
    label: str = "trials",
) -> list[dict[str, Any]]:
    """Run the trials not yet in ``out/results.jsonl`` (with ``retry_errors`` / ``retry_timeouts``, also
    those recorded as errors / timeouts); return all rows for these segmenters and runs.

    ``executor`` is a LocalExecutor or RayExecutor (anything with ``map(tasks)`` and ``describe()``).
    Raises ``BatchFailed`` (rows recorded) when none of the rows is a trial that ran to its end, and
    ``FolderInUse`` when another process runs a batch in ``out``. ``validate=False`` skips the runners'
    input checks (a caller that checked them already). ``label`` names the batch on its progress bar.
    """
    if not segmenters:
        raise ValueError("no segmenters given")
    if validate:
        validate_runners(segmenters)
    out = Path(out)
    with folder_lock(out):
        return _run_locked(segmenters, protocol, out, executor, seed, thumbnails, progress,
                           retry_errors, retry_timeouts, label)


def _run_locked(segmenters, protocol, out: Path, executor, seed: int, thumbnails: bool, progress: bool,
                retry_errors: bool, retry_timeouts: bool, label: str = "trials") -> list[dict[str, Any]]:
    manifest = {
        "seed": seed,
        "runs": sum(1 for r in protocol if not r.paper_only),
        "paper_only_runs": sum(1 for r in protocol if r.paper_only),
        "segmenters": {name: runner.describe() for name, runner in segmenters.items()},
        "executor": executor.describe(),
    }
    write_json(out / MANIFEST, _check_manifest(out, manifest))

    log = ResultsLog(out / RESULTS)
    retry = {STATUS_ERROR} if retry_errors else set()
    retry |= {STATUS_TIMEOUT} if retry_timeouts else set()
    done = {row_key(row) for row in log.load() if row.get("status") not in retry}
    thumbnail_dir = str(out / THUMBNAILS) if thumbnails else None
    tasks = [
        TrialTask(name, run, runner, thumbnail_dir)
        for run in protocol
        for name, runner in segmenters.items()
        if (name, run.run_id) not in done
    ]
    total = len(protocol) * len(segmenters)
    with tqdm(total=total, initial=total - len(tasks), desc=label, unit="trial", disable=not progress) as bar:
        for row in executor.map(tasks):
            log.append(row)
            bar.update(1)
            bar.set_postfix_str(f"{row['segmenter']} {row['run_id']} {row['status']}", refresh=False)

    wanted = {(name, run.run_id) for run in protocol for name in segmenters}
    rows = [row for row in log.load() if row_key(row) in wanted]
    if rows and not any(row.get("status") == STATUS_OK for row in rows):
        errors = sum(row.get("status") == STATUS_ERROR for row in rows)
        again = {frozenset(): "does not retry them (retries are off)",
                 frozenset({STATUS_ERROR}): "retries the errored trials",
                 frozenset({STATUS_TIMEOUT}): "retries the timed-out trials"}.get(
            frozenset(retry), "retries the errored and timed-out trials")
        raise BatchFailed(
            f"no trial of the batch in {out} ran to its end ({errors} errored, {len(rows) - errors} timed out), "
            f"so nothing was measured:\n{failure_summary(rows)}\nThe rows are in {out / RESULTS}; running the "
            f"batch again {again}.", rows)
    return rows
