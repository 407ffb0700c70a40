"""The Ray executor on a real local Ray instance agrees with the local executor (one Ray start-up)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from trials_standin import StandInRunner

from drake_systems.trials.batch import run_batch
from drake_systems.trials.cell_runner import CellTrialRunner
from drake_systems.trials.executors import LocalExecutor, RayExecutor
from drake_systems.trials.protocol import build_protocol
from drake_systems.trials.results import outcome, row_key

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    # Ray workers import the stand-in runner from tests/ (the package itself is installed).
    env = {"PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    yield ray
    ray.shutdown()


def by_key(rows):
    return [outcome(r) for r in sorted(rows, key=row_key)]


def test_ray_and_local_executors_agree(local_ray, tmp_path):
    protocol = build_protocol(6, 2, seed=2)
    runners = {"a": StandInRunner(0.5, crash_runs=("c003",)), "b": StandInRunner(0.8)}
    with LocalExecutor(workers=2) as local:
        local_rows = run_batch(runners, protocol, tmp_path / "local", local, progress=False)
    with RayExecutor(workers=2) as executor:
        ray_rows = run_batch(runners, protocol, tmp_path / "ray", executor, progress=False)
    assert len(ray_rows) == 16
    assert by_key(ray_rows) == by_key(local_rows)
    assert {r["status"] for r in ray_rows if r["run_id"] == "c003" and r["segmenter"] == "a"} == {"error"}
    assert ray.is_initialized()  # an executor that found Ray running leaves it running


def test_ray_executor_times_out_and_survives_a_dead_actor(local_ray, tmp_path):
    # one actor: c001 hangs on an actor that has built its cell, so only the 2 s trial budget applies; c002
    # runs on the fresh replacement actor, whose start-up and death detection the long build budget covers
    # even on a loaded machine
    runner = StandInRunner(0.5, hang_runs=("c001",), die_runs=("c002",))
    with RayExecutor(workers=1, time_budget_s=2.0, build_budget_s=120) as executor:
        rows = run_batch({"a": runner}, build_protocol(4, 0), tmp_path, executor, progress=False)
    status = {r["run_id"]: r["status"] for r in rows}
    assert status == {"c000": "ok", "c001": "timeout", "c002": "error", "c003": "ok"}


@pytest.mark.slow
def test_real_oracle_trial_on_ray_matches_local(local_ray, tmp_path):
    protocol = build_protocol(1, 0, seed=5)
    runners = {"oracle": CellTrialRunner.of("oracle")}
    with LocalExecutor(workers=1, time_budget_s=300) as local:
        local_rows = run_batch(runners, protocol, tmp_path / "local", local, thumbnails=False, progress=False)
    with RayExecutor(workers=1, time_budget_s=300) as executor:
        ray_rows = run_batch(runners, protocol, tmp_path / "ray", executor, thumbnails=False, progress=False)
    assert ray_rows[0]["status"] == "ok", ray_rows[0]["error"]
    assert by_key(ray_rows) == by_key(local_rows)
