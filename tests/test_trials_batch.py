"""Batch machinery with a stand-in runner: worker processes, crashes, time budgets, resume."""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from trials_standin import StandInRunner

from drake_systems.trials.batch import run_batch
from drake_systems.trials.executors import DEFAULT_MAX_WORKER_RSS_MB, LocalExecutor, make_executor
from drake_systems.trials.protocol import build_protocol
from drake_systems.trials.results import ResultsLog, outcome, row_key

TESTS_DIR = Path(__file__).parent


def read_rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]


def test_local_batch_records_crash_death_and_timeout_and_goes_on(tmp_path):
    build_log = tmp_path / "builds.txt"
    runner = StandInRunner(
        skill=0.6, crash_runs=("c001",), die_runs=("c002",), hang_runs=("p000",), build_log=str(build_log)
    )
    protocol = build_protocol(6, 2)
    with LocalExecutor(workers=2, time_budget_s=1.5, build_budget_s=30) as executor:
        start = time.monotonic()
        rows = run_batch({"s": runner, "t": StandInRunner(skill=0.9)}, protocol, tmp_path, executor, progress=False)
        elapsed = time.monotonic() - start
    assert len(rows) == 16 and len({row_key(r) for r in rows}) == 16
    by_key = {row_key(r): r for r in rows}
    assert by_key[("s", "c001")]["status"] == "error"
    assert "stand-in crash on c001" in by_key[("s", "c001")]["error"]
    assert by_key[("s", "c002")]["status"] == "error"
    assert "exited with code 3" in by_key[("s", "c002")]["error"]
    assert by_key[("s", "p000")]["status"] == "timeout"
    assert by_key[("s", "p000")]["failure_reason"] == "timeout"
    assert all(r["status"] == "ok" for r in rows if r["segmenter"] == "t")
    assert elapsed < 30  # the hanging trial was killed, not waited for
    # one cell build per worker process that ran the runner (the dead/killed workers were replaced)
    builds = build_log.read_text().split()
    assert len(builds) <= 4 and len(builds) < sum(r["segmenter"] == "s" for r in rows)
    thumbs = [r["thumbnail"] for r in rows if r["status"] == "ok"]
    assert all(t and (tmp_path / t).is_file() for t in thumbs)
    assert json.loads((tmp_path / "batch.json").read_text())["segmenters"]["s"]["skill"] == 0.6


def test_results_are_independent_of_worker_count(tmp_path):
    protocol = build_protocol(5, 2, seed=1)
    runners = {"a": StandInRunner(0.5), "b": StandInRunner(0.8)}
    with make_executor("local", workers=1) as one:
        rows1 = run_batch(runners, protocol, tmp_path / "one", one, progress=False)
    with make_executor("local", workers=2) as two:
        rows2 = run_batch(runners, protocol, tmp_path / "two", two, progress=False)
    key = lambda r: row_key(r)  # noqa: E731
    assert [outcome(r) for r in sorted(rows1, key=key)] == [outcome(r) for r in sorted(rows2, key=key)]
    # paired replay: every segmenter saw the same scene on a run
    scenes = {}
    for r in rows1:
        scenes.setdefault(r["run_id"], []).append(r["scene"])
    assert all(s[0] == s[1] for s in scenes.values())


def test_a_worker_past_its_memory_limit_is_replaced_and_results_stay_the_same(tmp_path, caplog):
    """Like a worker that keeps every Drake diagram it built: each trial holds 50 MB until its process ends."""
    hold = 50
    protocol = build_protocol(6, 0)
    runner = StandInRunner(0.6, hold_mb=hold)
    with LocalExecutor(workers=1, max_worker_rss_mb=None) as unlimited:
        reference = run_batch({"a": runner}, protocol, tmp_path / "unlimited", unlimited, progress=False)
    assert len({r["worker"] for r in reference}) == 1  # one process ran them all, growing trial by trial
    peaks = [r["worker_peak_rss_mb"] for r in reference]
    assert peaks[-1] - peaks[0] > 4.5 * hold
    # a limit between the 2nd and 3rd trial's peak of a fresh worker: each worker runs 3 trials
    limit = round(peaks[0] + 1.5 * hold)
    build_log = tmp_path / "builds.txt"
    with caplog.at_level(logging.WARNING, logger="drake_systems.trials.executors"):
        with LocalExecutor(workers=1, max_worker_rss_mb=limit) as limited:
            rows = run_batch({"a": dataclasses.replace(runner, build_log=str(build_log))}, protocol,
                             tmp_path / "limited", limited, progress=False)
    assert [outcome(r) for r in rows] == [outcome(r) for r in reference]
    assert [len(list(runs)) for _, runs in itertools.groupby(r["worker"] for r in rows)] == [3, 3]
    assert len(set(build_log.read_text().split())) == 2  # one cell build per worker process
    replaced = [rec.getMessage() for rec in caplog.records if "replacing it" in rec.getMessage()]
    assert len(replaced) == 2 and all(f"max_worker_rss_mb={limit}" in m for m in replaced)
    assert json.loads((tmp_path / "limited" / "batch.json").read_text())["executor"]["max_worker_rss_mb"] == limit
    assert LocalExecutor().describe()["max_worker_rss_mb"] == DEFAULT_MAX_WORKER_RSS_MB
    assert LocalExecutor(max_worker_rss_mb=0).max_worker_rss_mb is None  # 0 turns the guard off
    with pytest.raises(ValueError, match="max_worker_rss_mb"):
        LocalExecutor(max_worker_rss_mb=-1)
    with pytest.raises(ValueError, match="--max-worker-rss-mb only applies to --executor local"):
        make_executor("ray", max_worker_rss_mb=1024)

def test_resume_after_truncated_results(tmp_path):
    protocol = build_protocol(4, 2)
    runners = {"a": StandInRunner(0.5)}
    with LocalExecutor(workers=1) as executor:
        full = run_batch(runners, protocol, tmp_path / "ref", executor, progress=False)
        out = tmp_path / "cut"
        run_batch(runners, protocol, out, executor, progress=False)
        # simulate a kill in the middle of writing the 4th line
        data = (out / "results.jsonl").read_bytes()
        lines = data.split(b"\n")
        cut = b"\n".join(lines[:3]) + b"\n" + lines[3][: len(lines[3]) // 2]
        (out / "results.jsonl").write_bytes(cut)
        with pytest.warns(UserWarning, match="truncated"):
            resumed = run_batch(runners, protocol, out, executor, progress=False)
    assert len(read_rows(out)) == 6  # the cut row was run again; nothing counted twice
    key = lambda r: row_key(r)  # noqa: E731
    assert [outcome(r) for r in sorted(resumed, key=key)] == [outcome(r) for r in sorted(full, key=key)]


def test_results_log_duplicates_and_corruption(tmp_path):
    log = ResultsLog(tmp_path / "results.jsonl")
    log.append({"segmenter": "a", "run_id": "c000", "status": "ok"})
    log.append({"segmenter": "a", "run_id": "c000", "status": "error"})
    with pytest.warns(UserWarning, match="duplicate"):
        rows = log.load()
    assert rows == [{"segmenter": "a", "run_id": "c000", "status": "ok"}]
    # a whole row that lost only its newline is kept
    with open(log.path, "ab") as f:
        f.write(b'{"segmenter": "a", "run_id": "c001", "status": "ok"}')
    with pytest.warns(UserWarning):
        assert len(log.load()) == 2
    assert log.path.read_bytes().endswith(b"\n")
    # corruption that isn't the last line is an error naming the line
    log.path.write_text('{"segmenter": "a", "run_id": "c000"}\nnot json\n{"segmenter": "a", "run_id": "c1"}\n')
    with pytest.raises(ValueError, match=r"results.jsonl:2"):
        log.load()


def test_resume_refuses_a_different_configuration(tmp_path):
    protocol = build_protocol(1, 0)
    with LocalExecutor(workers=1) as executor:
        run_batch({"a": StandInRunner(0.5)}, protocol, tmp_path, executor, seed=0, progress=False)
        with pytest.raises(ValueError, match="protocol seed"):
            run_batch({"a": StandInRunner(0.5)}, protocol, tmp_path, executor, seed=1, progress=False)
        with pytest.raises(ValueError, match="segmenter 'a' was run as"):
            run_batch({"a": StandInRunner(0.9)}, protocol, tmp_path, executor, progress=False)
    with pytest.raises(ValueError, match="workers"):
        LocalExecutor(workers=0)
    with pytest.raises(ValueError, match="time_budget_s"):
        LocalExecutor(time_budget_s=0)


BATCH_SCRIPT = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {tests!r})
    from trials_standin import StandInRunner
    from drake_systems.trials.batch import run_batch
    from drake_systems.trials.executors import LocalExecutor
    from drake_systems.trials.protocol import build_protocol

    if __name__ == "__main__":
        with LocalExecutor(workers=1) as ex:
            run_batch({{"a": StandInRunner(0.5, delay_s=0.25)}}, build_protocol(10, 2), {out!r}, ex, progress=False)
    """
)


def test_resume_after_killed_batch_process(tmp_path):
    out = tmp_path / "batch"
    script = tmp_path / "batch.py"
    script.write_text(BATCH_SCRIPT.format(tests=str(TESTS_DIR), out=str(out)))
    proc = subprocess.Popen([sys.executable, str(script)], start_new_session=True)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if results.exists() and len(results.read_bytes().splitlines()) >= 3:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the batch and its worker, like a kill -9 of the job
    proc.wait()
    done_before = len(ResultsLog(results).load())
    assert 3 <= done_before < 12
    proc = subprocess.run([sys.executable, str(script)], timeout=120)
    assert proc.returncode == 0
    rows = read_rows(out)
    assert len(rows) == 12 and len({row_key(r) for r in rows}) == 12


def test_errored_trials_are_retried_on_resume_and_a_batch_that_ran_nothing_raises(tmp_path):
    from drake_systems.trials.results import BatchFailed

    protocol = build_protocol(2, 0)
    with LocalExecutor(workers=1) as executor:
        for out in (tmp_path / "retry", tmp_path / "keep"):
            with pytest.raises(BatchFailed, match=r"no trial .* ran to its end \(2 errored, 0 timed out\)") as info:
                run_batch({"a": StandInRunner(crash_runs=("c000", "c001"))}, protocol, out, executor, progress=False)
            assert "1 x error (RuntimeError): RuntimeError: stand-in crash on c001" in str(info.value)
            assert [r["status"] for r in info.value.rows] == ["error", "error"]
        # the cause went away (StandInRunner's description does not name the crashing runs): resume
        rows = run_batch({"a": StandInRunner()}, protocol, tmp_path / "retry", executor, progress=False)
        assert [r["status"] for r in rows] == ["ok", "ok"]
        assert len(read_rows(tmp_path / "retry")) == 4  # the errors stay in the log, superseded by the retries
        with pytest.raises(BatchFailed):
            run_batch({"a": StandInRunner()}, protocol, tmp_path / "keep", executor, progress=False,
                      retry_errors=False)
        assert len(read_rows(tmp_path / "keep")) == 2  # errored trials counted as done: nothing ran


def test_a_script_without_the_main_guard_fails_loudly_and_says_why(tmp_path):
    """README's old trials example: under 'spawn' every worker re-runs the unguarded script and dies."""
    script = tmp_path / "unguarded.py"
    body = BATCH_SCRIPT.format(tests=str(TESTS_DIR), out=str(tmp_path / "batch"))
    script.write_text(body.replace('if __name__ == "__main__":\n    ', "if True:\n    ")
                      .replace("build_protocol(10, 2)", "build_protocol(2, 0)"))
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "BatchFailed" in proc.stderr and "ran to its end" in proc.stderr
    assert 'if __name__ == "__main__":' in proc.stderr and "spawn" in proc.stderr


def test_timed_out_trials_are_retried_on_resume_unless_told_not_to(tmp_path):
    protocol = build_protocol(2, 0)
    hanging = StandInRunner(hang_runs=("c001",))  # describe() does not name the hanging runs
    with LocalExecutor(workers=1, time_budget_s=1.0, build_budget_s=20) as executor:
        for out in (tmp_path / "retry", tmp_path / "keep"):
            rows = run_batch({"a": hanging}, protocol, out, executor, progress=False)
            assert [r["status"] for r in rows] == ["ok", "timeout"]
        # e.g. a larger --time-budget next time: the timed-out trial runs again and its new row is the result
        rows = run_batch({"a": StandInRunner()}, protocol, tmp_path / "retry", executor, progress=False)
        assert [r["status"] for r in rows] == ["ok", "ok"] and len(read_rows(tmp_path / "retry")) == 3
        rows = run_batch({"a": StandInRunner()}, protocol, tmp_path / "keep", executor, progress=False,
                         retry_timeouts=False)
        assert [r["status"] for r in rows] == ["ok", "timeout"] and len(read_rows(tmp_path / "keep")) == 2
