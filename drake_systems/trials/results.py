"""Trial result rows and the append-only ``results.jsonl`` that makes a batch resumable.

One JSON object per line, one line per finished trial. The batch process is the only writer: every
finished trial is appended, flushed and fsync'ed before the next one is recorded, so a kill loses at
most the line being written. On resume the file is read back, a truncated last line (the kill's
leftover) is cut off, and the (segmenter, run id) pairs already present are skipped, except errored
and timed-out ones, which are run again (``run_batch(..., retry_errors=True, retry_timeouts=True)``,
the defaults): a retry appends its row, and per pair the first row of a trial that ran to its end
is the result (else the latest error or timeout). Other duplicates keep their first occurrence:
nothing is lost or counted twice.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

from drake_systems.record import ROW_FIELDS
from drake_systems.trials.protocol import RunSpec
from wastegan.atomic import _json_default, write_bytes  # the project's JSON conversions (numpy, Path)

STATUS_OK = "ok"  # the trial ran to its end (successful or not)
STATUS_ERROR = "error"  # the trial raised, or its worker process died
STATUS_TIMEOUT = "timeout"  # the trial ran past its time budget and its worker was killed
STATUSES = (STATUS_OK, STATUS_ERROR, STATUS_TIMEOUT)

# The fields that define a trial's outcome. Two executors running the same trials must agree on
# these; wall times, process ids and host names legitimately differ.
OUTCOME_FIELDS = (
    "segmenter",
    "run_id",
    "scene_seed",
    "contaminant_class",
    "paper_only",
    "status",
    "recognized",
    "grasp_success",
    "picked",
    "predicted_class",
    "failure_reason",
    "failure_category",
    "lifted",
    "scene",
    "grasp",
)


def make_row(segmenter: str, run: RunSpec, status: str, **fields: Any) -> dict[str, Any]:
    """A result row: the run's identity, the status and whatever outcome fields the trial produced.

    Outcome fields the trial did not produce are present as None, so every row has the same keys.
    """
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}, got {status!r}")
    row: dict[str, Any] = {
        "segmenter": segmenter,
        **run.to_dict(),
        "status": status,
        # every field of the trial's record (drake_systems.record.TrialRecord), None until the trial ran
        **dict.fromkeys(ROW_FIELDS),
        "timings": {},
        "error": None,
        "thumbnail": None,
    }
    row.update(fields)
    return row


def outcome(row: dict[str, Any]) -> dict[str, Any]:
    """The executor-independent part of a row (see OUTCOME_FIELDS)."""
    return {key: row.get(key) for key in OUTCOME_FIELDS}


def row_key(row: dict[str, Any]) -> tuple[str, str]:
    return (row["segmenter"], row["run_id"])


class ResultsLog:
    """``results.jsonl``: read back with repair on open, then append one fsync'ed line per trial."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def load(self) -> list[dict[str, Any]]:
        """All complete rows, first occurrence per (segmenter, run id).

        A last line without its newline that does not parse is a write cut short by a kill: it is
        removed from the file (the rest rewritten atomically) so later appends start on a fresh line.
        A bad line anywhere else is real corruption and raises ValueError naming the line.
        """
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        tail = lines.pop()  # b"" when the file ends with a newline
        rows: list[dict[str, Any]] = []
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            rows.append(self._parse(line, number))
        if tail.strip():
            try:
                rows.append(self._parse(tail, len(lines) + 1))
                repaired = data + b"\n"  # a whole row whose newline was lost
            except ValueError:
                warnings.warn(f"{self.path}: dropped a truncated last line ({len(tail)} bytes)", stacklevel=2)
                repaired = data[: len(data) - len(tail)]
            write_bytes(self.path, repaired)
        return _first_per_key(rows, self.path)

    def _parse(self, line: bytes, number: int) -> dict[str, Any]:
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            raise ValueError(f"{self.path}:{number}: not a JSON result row ({err})") from None
        if not isinstance(row, dict) or "segmenter" not in row or "run_id" not in row:
            raise ValueError(f"{self.path}:{number}: expected a result row with 'segmenter' and 'run_id'")
        return row

    def append(self, row: dict[str, Any]) -> None:
        """Append one row durably (flush + fsync) before returning."""
        line = json.dumps(row, sort_keys=True, default=_json_default) + "\n"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


def _first_per_key(rows: list[dict[str, Any]], path: Path) -> list[dict[str, Any]]:
    """One row per (segmenter, run id), in order of first appearance: the first row of a trial that ran
    to its end (a retried error or timeout is superseded silently), else the latest error/timeout."""
    kept: dict[tuple[str, str], dict[str, Any]] = {}
    for row in rows:
        key = row_key(row)
        old = kept.get(key)
        if old is None or old.get("status") != STATUS_OK:
            kept[key] = row  # first row, or a retry of an unfinished trial (dict order stays the first's)
        else:
            warnings.warn(f"{path}: duplicate result for {key}; keeping the first", stacklevel=3)
    return list(kept.values())


class BatchFailed(RuntimeError):
    """No trial of a batch ran to its end: every one errored or timed out (``rows`` holds them)."""

    def __init__(self, message: str, rows: list[dict[str, Any]]):
        super().__init__(message)
        self.rows = rows


def failure_summary(rows: list[dict[str, Any]], limit: int = 3) -> str:
    """The most common reasons rows failed, one line each: ``N x failure_reason: last error line``."""
    counts: dict[str, int] = {}
    for row in rows:
        if row.get("status") == STATUS_OK:
            continue
        lines = [line for line in str(row.get("error") or "").strip().splitlines() if line.strip()]
        reason = f"{row.get('failure_reason') or row.get('status')}: {lines[-1].strip() if lines else 'no detail'}"
        counts[reason] = counts.get(reason, 0) + 1
    common = sorted(counts.items(), key=lambda item: -item[1])
    return "\n".join(f"  {n} x {reason}" for reason, n in common[:limit])
