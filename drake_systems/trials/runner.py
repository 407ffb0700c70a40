"""What a worker process executes: a picklable trial runner, a per-process cell cache, one task.

A *trial runner* is a small picklable object (a top-level class) that knows how to build a sorting
cell and how to run one protocol run on it:

    runner.cache_key() -> str                      # cells with equal keys are interchangeable
    runner.build() -> cell                         # expensive: diagram + segmenter, once per process
    runner.run(cell, run: RunSpec, thumbnail: Path | None) -> dict   # outcome fields of a result row
    runner.describe() -> dict                      # JSON description, saved in the batch manifest

Workers keep the cells they built (``CellCache``), so a segmenter's cell is built once per worker
process, not once per trial. ``execute_task`` never raises: an exception inside the trial becomes an
"error" row carrying the traceback, so one bad trial cannot stop a batch. Every row carries its
process's peak resident memory so far (``worker_peak_rss_mb``), which the local executor checks
against its limit.
"""

from __future__ import annotations

import os
import pickle
import resource
import sys
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from drake_systems.trials.protocol import RunSpec
from drake_systems.trials.results import STATUS_ERROR, STATUS_OK, make_row

DEFAULT_CACHE_SIZE = 4  # cells kept per worker process (one per segmenter in a typical comparison)


class TrialRunner(Protocol):
    def cache_key(self) -> str: ...

    def build(self) -> Any: ...

    def run(self, cell: Any, run: RunSpec, thumbnail: Path | None) -> dict[str, Any]: ...

    def describe(self) -> dict[str, Any]: ...


@dataclass
class TrialTask:
    """One trial to execute: which segmenter (by its batch name), which run, with which runner."""

    segmenter: str
    run: RunSpec
    runner: TrialRunner
    thumbnail_dir: str | None = None  # DIR/trials; the worker writes SEGMENTER/RUN_ID.png there

    def thumbnail_path(self) -> Path | None:
        if self.thumbnail_dir is None:
            return None
        return Path(self.thumbnail_dir) / safe_name(self.segmenter) / f"{self.run.run_id}.png"


def safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


class CellCache:
    """Least-recently-used cells of one worker process, keyed by ``runner.cache_key()``."""

    def __init__(self, size: int = DEFAULT_CACHE_SIZE):
        if size < 1:
            raise ValueError(f"cell cache size must be >= 1, got {size}")
        self.size = size
        self._cells: OrderedDict[str, Any] = OrderedDict()

    def keys(self) -> list[str]:
        return list(self._cells)

    def get(self, runner: TrialRunner) -> tuple[Any, float]:
        """(cell, seconds spent building it here; 0.0 when it was cached)."""
        key = runner.cache_key()
        if key in self._cells:
            self._cells.move_to_end(key)
            return self._cells[key], 0.0
        start = time.perf_counter()
        cell = runner.build()
        build_s = time.perf_counter() - start
        self._cells[key] = cell
        while len(self._cells) > self.size:
            self._cells.popitem(last=False)
        return cell, build_s


def peak_rss_mb() -> float:
    """This process's peak resident memory in MB (MiB).

    On Linux the peak of this process image (VmHWM), not ``ru_maxrss``: Linux carries ru_maxrss over
    exec, so a "spawn" worker's would start at its parent's peak (the batch process, checkpoints loaded).
    """
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024  # kB
    except (OSError, ValueError, IndexError):
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024 if sys.platform == "darwin" else 1024)  # bytes on macOS, KiB elsewhere


def execute_task(task: TrialTask, cache: CellCache) -> dict[str, Any]:
    """Run one task in this process and return its result row (never raises)."""
    start = time.perf_counter()
    build_s = 0.0
    try:
        cell, build_s = cache.get(task.runner)
        thumbnail = task.thumbnail_path()
        fields = task.runner.run(cell, task.run, thumbnail)
        row = make_row(task.segmenter, task.run, STATUS_OK, **fields)
        if thumbnail is not None and thumbnail.exists():
            row["thumbnail"] = str(thumbnail.relative_to(Path(task.thumbnail_dir).parent))
    except Exception as err:  # noqa: BLE001 — any trial failure is data, recorded and the batch goes on
        row = make_row(
            task.segmenter,
            task.run,
            STATUS_ERROR,
            failure_reason=f"error ({type(err).__name__})",
            error="".join(traceback.format_exception(err))[-4000:],
        )
    row["wall_s"] = time.perf_counter() - start
    row["build_s"] = build_s
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    row["worker_peak_rss_mb"] = round(peak_rss_mb(), 1)
    return row


def execute_pickled(payload: bytes, cache: CellCache) -> dict[str, Any]:
    """``execute_task`` on a pickled task; a task that cannot be unpickled here is an error row too."""
    try:
        task = pickle.loads(payload)
    except Exception as err:  # noqa: BLE001
        return {"status": STATUS_ERROR, "unpickle_error": f"{type(err).__name__}: {err}"}
    return execute_task(task, cache)
