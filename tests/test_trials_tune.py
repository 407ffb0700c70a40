"""Optuna studies over GraspParams with the stand-in runner: the A_G/FPR front, operating points read
from the stored study, resumption after interruptions and kill -9, held-out checks, search spaces."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from trials_standin import StandInRunner

import drake_systems.trials.tune as tune_module
from drake_systems.scenario import SegmenterChoice, load_values
from drake_systems.trials.protocol import build_protocol
from drake_systems.trials.tune import (
    SEARCH_SPACE,
    SOFTMAX_THRESHOLD,
    STUDY_NAME,
    THRESHOLD,
    best_params_name,
    search_space,
    tune,
)

TESTS_DIR = Path(__file__).parent
# Small enough to stay quick, large enough that TPE (after 2 random proposals) shapes the later ones.
TOY = dict(runs_per_trial=3, paper_only_runs=2, n_startup_trials=2, seed=0, progress=False)
N_TRIALS = 5


def standin_factory(values: dict) -> StandInRunner:
    return StandInRunner(values=values)


def no_simulation(values: dict):
    raise AssertionError("the stored study should have answered without running a trial")


def proposals(out: Path) -> list[dict]:
    study = optuna.load_study(study_name=STUDY_NAME, storage=f"sqlite:///{out / 'study.db'}")
    return [t.params for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted study: its proposals and summary are what every interrupted one must reach."""
    out = tmp_path_factory.mktemp("reference")
    summary = tune("standin", out, n_trials=N_TRIALS, max_fpr=0.5, runner_factory=standin_factory, **TOY)
    return out, summary


def test_the_study_stores_the_front_and_answers_any_max_fpr_without_simulating(reference, tmp_path):
    out, summary = reference
    assert summary["n_trials"] == N_TRIALS and summary["simulated_trials"] == N_TRIALS
    trials = summary["trials"]
    assert len({json_key(t["params"]) for t in trials}) == N_TRIALS  # no repeated proposal
    for t in trials:  # per-run outcomes and scores are stored with every trial
        assert len(t["runs"]) == 5 and {r["run_id"] for r in t["runs"]} == {"c000", "c001", "c002", "p000", "p001"}
        assert t["rates"]["fpr"]["n"] == 2 and t["rates"]["a_g"]["n"] == 3
        threshold = t["grasp_params"]["region_threshold"]  # region decisions: the region threshold is searched
        assert 0.3 - 1e-9 <= threshold <= 0.9999 + 1e-9 and t["grasp_params"]["score_type"] == "softmax"
    front = [t for t in trials if t["number"] in summary["front"]]
    for t in trials:  # nothing off the front dominates a front point
        for f in front:
            assert not (t["a_g"] >= f["a_g"] and t["fpr"] <= f["fpr"] and (t["a_g"] > f["a_g"] or t["fpr"] < f["fpr"]))
    best = summary["best"]
    feasible = [t for t in trials if t["fpr"] <= 0.5]
    assert best["a_g"] == max(t["a_g"] for t in feasible) and best["fpr"] <= 0.5
    assert load_values(out / best_params_name(0.5)) == best["values"]  # the chosen Scenario values
    assert set(best["values"]) == {"cell.suction.radius", "grasp.min_area_px", "grasp.approach_offset_m",
                                   "grasp.descend_offset_m", "grasp.region_threshold", "grasp.score_type"}
    assert best["grasp_params"]["min_area_px"] == best["values"]["grasp.min_area_px"]
    assert (out / "tradeoff.png").stat().st_size > 0

    # Other operating points come from the stored trials: the runner factory must not even be called.
    for max_fpr in (0.0, 1.0):
        again = tune("standin", out, n_trials=N_TRIALS, max_fpr=max_fpr, runner_factory=no_simulation, **TOY)
        assert again["simulated_trials"] == 0
        ok = [t for t in trials if t["fpr"] <= max_fpr]
        if ok:
            assert again["best"]["a_g"] == max(t["a_g"] for t in ok) and again["best"]["fpr"] <= max_fpr
            assert (out / best_params_name(max_fpr)).is_file()
        else:  # no feasible point: nothing passes for an answer
            assert again["best"] is None and not again["feasible"] and not (out / best_params_name(max_fpr)).exists()
    assert (out / best_params_name(0.5)).is_file()  # each limit has its own file: the 0.5 answer is still there
    tune("standin", out, n_trials=N_TRIALS, max_fpr=0.5, runner_factory=no_simulation, **TOY)  # restore

    # the same study with another protocol would mix incomparable trials
    with pytest.raises(ValueError, match="protocol"):
        tune("standin", out, n_trials=N_TRIALS, max_fpr=0.5, runner_factory=no_simulation,
             **{**TOY, "runs_per_trial": 4})


def json_key(params: dict) -> str:
    return repr(sorted(params.items()))


def test_a_study_interrupted_at_several_moments_resumes_to_the_same_proposals_and_best(reference, tmp_path,
                                                                                     monkeypatch):
    ref_out, ref = reference
    out = tmp_path / "interrupted"
    real_run_batch = tune_module.run_batch
    calls = {"n": 0}

    def interrupting(moment, error):
        def run_batch(segmenters, protocol, batch_dir, *args, **kwargs):
            calls["n"] += 1
            if calls["n"] == moment:
                if error is KeyboardInterrupt:  # Ctrl-C before the batch: Optuna fails the trial
                    raise KeyboardInterrupt
                # like a kill -9 in mid-batch: two runs recorded, the trial left RUNNING in the study
                real_run_batch(segmenters, protocol[:2], batch_dir, *args, **kwargs)
                raise SystemExit("killed")
            return real_run_batch(segmenters, protocol, batch_dir, *args, **kwargs)
        return run_batch

    for moment, error in ((2, KeyboardInterrupt), (3, KeyboardInterrupt), (2, SystemExit)):
        calls["n"] = 0
        monkeypatch.setattr(tune_module, "run_batch", interrupting(moment, error))
        with pytest.raises(error):
            tune("standin", out, n_trials=N_TRIALS, max_fpr=0.5, runner_factory=standin_factory, **TOY)
    monkeypatch.setattr(tune_module, "run_batch", real_run_batch)
    study = optuna.load_study(study_name=STUDY_NAME, storage=f"sqlite:///{out / 'study.db'}")
    assert [t.state.name for t in study.trials].count("RUNNING") == 1  # the "killed" one
    summary = tune("standin", out, n_trials=N_TRIALS, max_fpr=0.5, runner_factory=standin_factory, **TOY)

    assert proposals(out) == proposals(ref_out)
    assert summary["best"]["grasp_params"] == ref["best"]["grasp_params"]
    assert [(t["a_g"], t["fpr"]) for t in summary["trials"]] == [(t["a_g"], t["fpr"]) for t in ref["trials"]]
    study = optuna.load_study(study_name=STUDY_NAME, storage=f"sqlite:///{out / 'study.db'}")
    failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
    assert len(failed) == 3 and sum(bool(t.user_attrs.get("interrupted")) for t in failed) == 1
    assert "RUNNING" not in [t.state.name for t in study.trials]


KILL_SCRIPT = """
import sys
sys.path[:0] = [{tests!r}, {root!r}]  # the code under test, not whatever checkout the interpreter has installed
from trials_standin import StandInRunner
from drake_systems.trials.tune import tune

calls = []

def factory(values):  # the second trial's runs take a minute: the kill finds the worker in mid-run
    calls.append(1)
    return StandInRunner(values=values, delay_s=60.0 if len(calls) == 2 else 0.0)

if __name__ == "__main__":
    tune("standin", {out!r}, n_trials={n}, max_fpr=0.5, runner_factory=factory, **{toy!r})
"""


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc to find the worker")
def test_kill_9_in_mid_trial_resumes_to_the_reference_and_the_worker_exits_with_its_parent(reference, tmp_path):
    ref_out, ref = reference
    out = tmp_path / "killed"
    script = tmp_path / "tune_job.py"
    script.write_text(KILL_SCRIPT.format(tests=str(TESTS_DIR), root=str(TESTS_DIR.parent), out=str(out), n=N_TRIALS,
                                         toy=TOY))
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path)
    db = out / "study.db"
    deadline = time.monotonic() + 120
    children: list[int] = []
    while time.monotonic() < deadline:  # kill in mid-trial: once trial 2's batch has started
        if db.exists() and (out / "batches").is_dir() and len(list((out / "batches").iterdir())) >= 2:
            time.sleep(0.5)  # its first run is now with the worker
            children = _children(proc.pid)
            if children:
                break
        time.sleep(0.05)
    assert children, "the job never reached its second trial"
    os.kill(proc.pid, signal.SIGKILL)  # the job only: its worker is left to notice
    proc.wait()
    gone_by = time.monotonic() + 5
    while any(_alive(pid) for pid in children) and time.monotonic() < gone_by:
        time.sleep(0.05)
    assert not any(_alive(pid) for pid in children), "the trial worker outlived its killed parent"

    summary = tune("standin", out, n_trials=N_TRIALS, max_fpr=0.5, runner_factory=standin_factory, **TOY)
    assert proposals(out) == proposals(ref_out)
    assert summary["best"]["grasp_params"] == ref["best"]["grasp_params"]


def test_holdout_check_runs_the_chosen_and_default_params_on_other_scenes(reference, tmp_path):
    ref_out, ref = reference
    with pytest.raises(ValueError, match="must differ"):
        tune("standin", ref_out, n_trials=N_TRIALS, max_fpr=0.5, runner_factory=no_simulation, holdout_seed=0, **TOY)
    summary = tune("standin", tmp_path / "h", n_trials=2, max_fpr=1.0, runner_factory=standin_factory,
                   holdout_seed=3, holdout_runs=2, holdout_paper_only_runs=1, **TOY)
    holdout = summary["holdout"]
    assert holdout["seed"] == 3 and holdout["runs"] == 2 and holdout["paper_only_runs"] == 1
    assert holdout["tuned"]["trial"] == summary["best"]["number"]
    assert holdout["tuned"]["values"] == summary["best"]["values"] and holdout["default"]["values"] == {}
    for key in ("tuned", "default"):
        assert holdout[key]["a_g"]["n"] == 2 and holdout[key]["fpr"]["n"] == 1
    assert holdout["simulated_runs"] == 6
    again = tune("standin", tmp_path / "h", n_trials=2, max_fpr=1.0, runner_factory=standin_factory,
                 holdout_seed=3, holdout_runs=2, holdout_paper_only_runs=1, **TOY)
    assert again["simulated_trials"] == 0 and again["holdout"]["simulated_runs"] == 0  # all recorded
    assert again["holdout"]["tuned"] == holdout["tuned"]
    held_seeds = {r.scene_seed for r in build_protocol(2, 1, 3)}
    tuned_seeds = {r.scene_seed for r in build_protocol(3, 2, 0)}
    assert not held_seeds & tuned_seeds


def test_search_spaces_fit_the_segmenter():
    oracle = search_space(SegmenterChoice("oracle").scores)
    assert THRESHOLD not in oracle and set(oracle) == set(SEARCH_SPACE)  # the oracle's score is always 1
    assert "cell.suction.radius" in oracle  # the cup's radius, searched where the cup keeps it
    learned = search_space(SegmenterChoice("standin").scores)
    low, high, _ = learned[THRESHOLD]
    assert (low, high) == SOFTMAX_THRESHOLD and 0.0 < low < high < 1.0  # a calibrated probability


def test_a_trial_whose_runs_all_errored_stops_the_study_and_writes_no_answer(tmp_path):
    from drake_systems.trials.results import BatchFailed

    def crashing(values):
        return StandInRunner(values=values, crash_runs=("c000", "c001", "c002", "p000", "p001"))

    with pytest.raises(BatchFailed, match="no trial of the batch"):
        tune("standin", tmp_path, n_trials=2, max_fpr=0.5, runner_factory=crashing, **TOY)
    assert not list(tmp_path.glob("best_params*.yaml")) and not (tmp_path / "tune_summary.json").exists()
    study = optuna.load_study(study_name=STUDY_NAME, storage=f"sqlite:///{tmp_path / 'study.db'}")
    assert [t.state.name for t in study.trials] == ["FAIL"]  # never a complete trial with A_G = FPR = 0
