"""Executors: run trial tasks in worker processes (local) or as Ray actors, with time budgets.

Both executors keep W long-lived workers, each with its own ``CellCache``; a task goes to an idle
worker, so a worker's cells are reused across its trials. A trial has ``time_budget_s`` seconds
(plus ``build_budget_s`` when its worker must first build the cell); past that its worker is killed
(the only way to stop a Drake simulation mid-step), the trial is recorded as "timeout", and a fresh
worker takes the slot. A worker that dies (segfault, out of memory) records an "error" row. Results
come back as they finish (``map`` is a generator); their content does not depend on the executor.

A local worker whose peak resident memory has passed ``max_worker_rss_mb`` after a trial is retired
and replaced by a fresh process: every trial builds a new Drake diagram, and a diagram the worker
drops is never freed (the MultibodyPlant holds pybind keep-alive references Python's GC cannot see),
so a worker grows by some 40 MB (oracle) to 100 MB (learned segmenter) per trial. Unchecked, W
workers exhaust the machine in a long batch, and its stalled trials would be recorded as timeouts.

Local workers are ``multiprocessing`` processes from a "spawn" (default) or "forkserver" context:
never "fork", because pydrake and PyTorch keep threads that a forked child would inherit broken.
Ray is an optional import, only touched by ``RayExecutor``.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import os
import pickle
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

from drake_systems.trials.results import STATUS_ERROR, STATUS_TIMEOUT, make_row
from drake_systems.trials.runner import DEFAULT_CACHE_SIZE, CellCache, TrialTask, execute_pickled

log = logging.getLogger(__name__)

DEFAULT_BUILD_BUDGET_S = 600.0
# A local worker past this peak resident memory is replaced after its trial. 4 GB is some 40-100
# trials of growth: the cost of a replacement (one process start, one cell build) stays small, and
# two workers stay well inside a 24 GB machine.
DEFAULT_MAX_WORKER_RSS_MB = 4096
# One compute thread per worker: W workers on W cores must not oversubscribe them, and equal
# thread counts keep float results identical between executors.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def _check_budget(name: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise ValueError(f"{name} must be > 0 seconds (or None for no limit), got {value!r}")


def _check_memory_limit(value: float | None) -> None:
    if value is not None and not value >= 0:
        raise ValueError(f"max_worker_rss_mb must be >= 0 MB (0 or None for no limit), got {value!r}")


def _deadline(task_key: str, cached_keys: list[str], time_budget_s: float | None, build_budget_s: float) -> float:
    if time_budget_s is None:
        return float("inf")
    budget = time_budget_s if task_key in cached_keys else time_budget_s + build_budget_s
    return time.monotonic() + budget


def _timeout_row(task: TrialTask, budget_s: float | None, started: float) -> dict[str, Any]:
    row = make_row(task.segmenter, task.run, STATUS_TIMEOUT, failure_reason="timeout")
    row["error"] = f"trial exceeded its time budget of {budget_s} s; worker killed"
    row["wall_s"] = time.monotonic() - started
    return row


# Said when a local worker dies before it finished any trial: the usual cause under "spawn".
SPAWN_HINT = ("; it had not finished any trial: a worker that dies at once is often a script that starts the batch "
              "without an `if __name__ == \"__main__\":` guard (workers start with 'spawn', which re-imports the main "
              "script)")


def _lost_worker_row(task: TrialTask, why: str) -> dict[str, Any]:
    return make_row(task.segmenter, task.run, STATUS_ERROR, failure_reason="error (worker died)", error=why)


def _complete_row(task: TrialTask, row: dict[str, Any]) -> dict[str, Any]:
    """A worker that could not unpickle a task returns a bare error: give it the task's identity."""
    if "unpickle_error" in row:
        return make_row(
            task.segmenter,
            task.run,
            STATUS_ERROR,
            failure_reason="error (task could not be loaded in the worker)",
            error=row["unpickle_error"],
        )
    return row


# --------------------------------------------------------------------------------------------- local


PARENT_CHECK_S = 0.5  # how often a local worker checks that the batch process is still there


def _exit_with_parent(death_signal: bool = True, period_s: float = PARENT_CHECK_S) -> None:
    """End this worker process as soon as the batch process that started it is gone.

    A killed batch (kill -9, out of memory) cannot stop its workers, and a trial can run for minutes
    before the worker next reads its pipe: without this the workers would simulate on for nobody.
    Linux's parent-death signal does it at once (``death_signal``: armed only when the worker was
    started from the parent's main thread, since the signal follows the starting thread, not the
    process); a daemon thread polling the parent id covers the rest (the parent is this process's
    parent at start: the batch process under "spawn", the fork server, which ends with it, otherwise).
    """
    import ctypes
    import signal

    if death_signal:
        try:
            PR_SET_PDEATHSIG = 1
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):  # not Linux: the thread below does it
            pass

    parent_pid = os.getppid()

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(70)  # orphaned: nobody reads the results any more
            time.sleep(period_s)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _worker_main(conn: multiprocessing.connection.Connection, cache_size: int, death_signal: bool = False) -> None:
    """Worker loop: receive a pickled task, reply (row, cached keys); None or a closed pipe ends it.

    Ctrl-C reaches every process of the terminal's group; a worker ignores it and the batch process,
    which keeps the finished rows, ends the workers (no worker prints a traceback of its own)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent(death_signal)
    os.environ.update(WORKER_ENV)
    cache = CellCache(cache_size)
    while True:
        try:
            payload = conn.recv_bytes()
        except (EOFError, OSError):
            return
        if not payload:
            return
        row = execute_pickled(payload, cache)
        conn.send((row, cache.keys()))


class _LocalWorker:
    def __init__(self, context: multiprocessing.context.BaseContext, cache_size: int):
        self.conn, child = context.Pipe(duplex=True)
        from_main_thread = threading.current_thread() is threading.main_thread()
        self.process = context.Process(target=_worker_main, args=(child, cache_size, from_main_thread),
                                       daemon=True)
        self.process.start()
        child.close()
        self.cached_keys: list[str] = []
        self.finished_tasks = 0
        self.task: TrialTask | None = None
        self.deadline = float("inf")
        self.started = 0.0

    def submit(self, task: TrialTask, time_budget_s: float | None, build_budget_s: float) -> None:
        self.task = task
        self.started = time.monotonic()
        self.deadline = _deadline(task.runner.cache_key(), self.cached_keys, time_budget_s, build_budget_s)
        self.conn.send_bytes(pickle.dumps(task))

    def death(self) -> str:
        """Why the worker's trial is lost, once its process has exited."""
        why = f"worker process exited with code {self.process.exitcode} during the trial"
        return why + (SPAWN_HINT if self.finished_tasks == 0 else "")

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(timeout=10)
        self.conn.close()

    def stop(self) -> None:
        try:
            self.conn.send_bytes(b"")
        except OSError:
            pass
        self.process.join(timeout=10)
        self.kill()


class LocalExecutor:
    """``workers`` local processes. Use as a context manager (or call ``close``) to stop them.

    ``max_worker_rss_mb``: a worker whose peak resident memory has passed this many MB after a trial
    is replaced by a fresh process (None or 0: never).
    """

    def __init__(
        self,
        workers: int = 1,
        time_budget_s: float | None = None,
        build_budget_s: float = DEFAULT_BUILD_BUDGET_S,
        start_method: str = "spawn",
        cache_size: int = DEFAULT_CACHE_SIZE,
        max_worker_rss_mb: float | None = DEFAULT_MAX_WORKER_RSS_MB,
    ):
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        if start_method not in ("spawn", "forkserver"):
            raise ValueError(f"start_method must be 'spawn' or 'forkserver', got {start_method!r}")
        _check_budget("time_budget_s", time_budget_s)
        _check_budget("build_budget_s", build_budget_s)
        _check_memory_limit(max_worker_rss_mb)
        self.workers = workers
        self.time_budget_s = time_budget_s
        self.build_budget_s = build_budget_s
        self.cache_size = cache_size
        self.max_worker_rss_mb = max_worker_rss_mb or None
        self._context = multiprocessing.get_context(start_method)
        self._pool: list[_LocalWorker] = []

    def describe(self) -> dict[str, Any]:
        return {
            "executor": "local",
            "workers": self.workers,
            "time_budget_s": self.time_budget_s,
            "max_worker_rss_mb": self.max_worker_rss_mb,
        }

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for worker in self._pool:
            worker.stop()
        self._pool = []

    def map(self, tasks: Iterable[TrialTask]) -> Iterator[dict[str, Any]]:
        """Run every task; yield each result row as it finishes (completion order)."""
        queue = deque(tasks)
        while len(self._pool) < min(self.workers, len(queue)):
            self._pool.append(_LocalWorker(self._context, self.cache_size))
        try:
            while queue or any(w.task is not None for w in self._pool):
                for worker in self._pool:
                    if worker.task is None and queue:
                        worker.submit(queue.popleft(), self.time_budget_s, self.build_budget_s)
                yield from self._collect()
        except BaseException:
            # Interrupted (KeyboardInterrupt, generator closed): the busy workers' trials are lost
            # anyway, so stop them now instead of letting them run on unobserved.
            for worker in self._pool:
                if worker.task is not None:
                    worker.kill()
            self._pool = [w for w in self._pool if w.task is None]
            raise

    def _collect(self) -> Iterator[dict[str, Any]]:
        busy = [w for w in self._pool if w.task is not None]
        timeout = max(0.0, min(w.deadline for w in busy) - time.monotonic())
        waitables = [w.conn for w in busy] + [w.process.sentinel for w in busy]
        multiprocessing.connection.wait(waitables, timeout=None if timeout == float("inf") else timeout)
        now = time.monotonic()
        for worker in busy:
            task = worker.task
            assert task is not None
            replace = False
            if worker.conn.poll():
                try:
                    row, worker.cached_keys = worker.conn.recv()
                    row = _complete_row(task, row)
                    worker.finished_tasks += 1
                    replace = self._past_memory_limit(worker, row)
                except (EOFError, OSError):
                    worker.process.join(timeout=5)  # a closed pipe: the worker died
                    row, replace = _lost_worker_row(task, worker.death()), True
            elif not worker.process.is_alive():
                row, replace = _lost_worker_row(task, worker.death()), True
            elif now >= worker.deadline:
                row, replace = _timeout_row(task, self.time_budget_s, worker.started), True
            else:
                continue
            worker.task = None
            if replace:
                # Killed even when retired after a finished trial: its row and thumbnail are in, and
                # SIGKILL frees a large heap at once instead of waiting on the interpreter's shutdown.
                worker.kill()
                self._pool[self._pool.index(worker)] = _LocalWorker(self._context, self.cache_size)
            yield row

    def _past_memory_limit(self, worker: _LocalWorker, row: dict[str, Any]) -> bool:
        """Whether ``worker``, which just produced ``row``, has passed its memory limit (logged)."""
        peak = row.get("worker_peak_rss_mb")
        if self.max_worker_rss_mb is None or peak is None or peak <= self.max_worker_rss_mb:
            return False
        log.warning(
            "worker process %d reached a peak resident memory of %.1f MB after %d trial(s), past the limit "
            "max_worker_rss_mb=%g: replacing it with a fresh process (Drake diagrams it dropped are freed only "
            "when it ends)",
            worker.process.pid,
            peak,
            worker.finished_tasks,
            self.max_worker_rss_mb,
        )
        return True


# ----------------------------------------------------------------------------------------------- ray


class TrialActor:
    """The state of one Ray worker: its cell cache. Wrapped with ``ray.remote`` by RayExecutor."""

    def __init__(self, cache_size: int = DEFAULT_CACHE_SIZE):
        os.environ.update(WORKER_ENV)
        self.cache = CellCache(cache_size)

    def run(self, payload: bytes) -> tuple[dict[str, Any], list[str]]:
        row = execute_pickled(payload, self.cache)
        return row, self.cache.keys()


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ValueError("the ray executor needs Ray: pip install 'wastegan[ray]'") from None
    return ray


class RayExecutor:
    """``workers`` Ray actors (one CPU each) on the cluster at ``address``, or on a local Ray.

    Connects with ``ray.init(address=...)`` unless Ray is already initialised in this process
    (then the existing connection is used and left open). ``workers=None`` uses every CPU the
    cluster reports.
    """

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        time_budget_s: float | None = None,
        build_budget_s: float = DEFAULT_BUILD_BUDGET_S,
        cache_size: int = DEFAULT_CACHE_SIZE,
        init_kwargs: dict[str, Any] | None = None,
    ):
        if workers is not None and (not isinstance(workers, int) or workers < 1):
            raise ValueError(f"workers must be a positive integer or None, got {workers!r}")
        _check_budget("time_budget_s", time_budget_s)
        _check_budget("build_budget_s", build_budget_s)
        self.ray = _import_ray()
        self._owns_ray = False
        if not self.ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": False, **(init_kwargs or {})}
            # Workers import this package from the same source tree as the driver.
            kwargs.setdefault("runtime_env", {"env_vars": dict(WORKER_ENV)})
            self.ray.init(address=address, **kwargs)
            self._owns_ray = True
        if workers is None:
            workers = max(1, int(self.ray.cluster_resources().get("CPU", 1)))
        self.address = address
        self.workers = workers
        self.time_budget_s = time_budget_s
        self.build_budget_s = build_budget_s
        self.cache_size = cache_size
        self._actor_class = self.ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(TrialActor)
        self._actors: list[Any] = []
        self._cached: dict[int, list[str]] = {}

    def describe(self) -> dict[str, Any]:
        return {
            "executor": "ray",
            "address": self.address,
            "workers": self.workers,
            "time_budget_s": self.time_budget_s,
        }

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for actor in self._actors:
            self.ray.kill(actor)
        self._actors = []
        if self._owns_ray:
            self.ray.shutdown()
            self._owns_ray = False

    def _new_actor(self) -> Any:
        actor = self._actor_class.remote(self.cache_size)
        self._cached[id(actor)] = []
        return actor

    def map(self, tasks: Iterable[TrialTask]) -> Iterator[dict[str, Any]]:
        ray = self.ray
        queue = deque(tasks)
        while len(self._actors) < min(self.workers, len(queue)):
            self._actors.append(self._new_actor())
        idle = deque(self._actors)
        in_flight: dict[Any, tuple[Any, TrialTask, float, float]] = {}  # ref -> (actor, task, start, deadline)
        try:
            while queue or in_flight:
                while idle and queue:
                    actor, task = idle.popleft(), queue.popleft()
                    deadline = _deadline(
                        task.runner.cache_key(), self._cached[id(actor)], self.time_budget_s, self.build_budget_s
                    )
                    ref = actor.run.remote(pickle.dumps(task))
                    in_flight[ref] = (actor, task, time.monotonic(), deadline)
                timeout = max(0.0, min(d for *_, d in in_flight.values()) - time.monotonic())
                ready, _ = ray.wait(
                    list(in_flight), num_returns=1, timeout=None if timeout == float("inf") else timeout
                )
                now = time.monotonic()
                for ref in list(in_flight):
                    actor, task, started, deadline = in_flight[ref]
                    if ref in ready:
                        try:
                            row, self._cached[id(actor)] = ray.get(ref)
                            row = _complete_row(task, row)
                        except ray.exceptions.RayError as err:
                            row = _lost_worker_row(task, f"Ray actor failed: {type(err).__name__}: {err}")
                            actor = self._replace(actor)
                    elif now >= deadline:
                        row = _timeout_row(task, self.time_budget_s, started)
                        actor = self._replace(actor)
                    else:
                        continue
                    del in_flight[ref]
                    idle.append(actor)
                    yield row
        except BaseException:
            for actor, *_ in in_flight.values():
                self._replace(actor)
            raise

    def _replace(self, actor: Any) -> Any:
        """Kill ``actor`` (stopping whatever it runs) and put a fresh one in its slot."""
        self.ray.kill(actor, no_restart=True)
        self._cached.pop(id(actor), None)
        fresh = self._new_actor()
        self._actors[self._actors.index(actor)] = fresh
        return fresh


def make_executor(
    kind: str = "local",
    workers: int | None = 1,
    time_budget_s: float | None = None,
    address: str | None = None,
    **kwargs: Any,
) -> LocalExecutor | RayExecutor:
    """``kind`` = "local" (``workers`` processes) or "ray" (``address`` or a local Ray)."""
    if kind == "local":
        if address is not None:
            raise ValueError("--address only applies to --executor ray")
        return LocalExecutor(workers=workers or 1, time_budget_s=time_budget_s, **kwargs)
    if kind == "ray":
        if kwargs.pop("max_worker_rss_mb", None) is not None:
            raise ValueError("--max-worker-rss-mb only applies to --executor local (Ray has its own memory monitor)")
        return RayExecutor(address=address, workers=workers, time_budget_s=time_budget_s, **kwargs)
    raise ValueError(f"executor must be 'local' or 'ray', got {kind!r}")
