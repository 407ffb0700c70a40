"""A two-trial Optuna study over GraspParams (stand-in runner): it runs, resumes and writes best params."""

from __future__ import annotations

import optuna
import pytest
from trials_standin import StandInRunner

from drake_systems.trials.tune import SEARCH_SPACE, STUDY_NAME, tune
from wastegan.grasp.params import GraspParams


def standin_factory(params: GraspParams) -> StandInRunner:
    return StandInRunner(grasp_params=params.to_dict())


def test_two_trial_study_writes_best_params_and_resumes(tmp_path):
    summary = tune("standin", tmp_path, n_trials=2, runs_per_trial=4, paper_only_runs=2, max_fpr=0.5,
                   runner_factory=standin_factory, progress=False)
    assert summary["n_trials"] == 2
    best = GraspParams.from_yaml(tmp_path / "best_params.yaml")
    chosen = summary["best"]
    assert best.to_dict() == GraspParams(**{**chosen["grasp_params"],
                                            "classes": tuple(chosen["grasp_params"]["classes"])}).to_dict()
    for name, (low, high, _) in SEARCH_SPACE.items():
        assert low <= getattr(best, name) <= high
    if any(t["feasible"] for t in summary["trials"]):
        feasible = [t for t in summary["trials"] if t["feasible"]]
        assert chosen["a_g"] == max(t["a_g"] for t in feasible) and chosen["fpr"] <= 0.5
    assert (tmp_path / "tradeoff.png").stat().st_size > 0
    assert (tmp_path / "tune_summary.json").is_file()

    # resuming with a larger budget adds exactly the missing trial; the study is shared via SQLite
    tune("standin", tmp_path, n_trials=3, runs_per_trial=4, paper_only_runs=2, max_fpr=0.5,
         runner_factory=standin_factory, progress=False)
    study = optuna.load_study(study_name=STUDY_NAME, storage=f"sqlite:///{tmp_path / 'study.db'}")
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 3
    assert all("fpr" in t.user_attrs and t.constraints for t in complete)

    # the same study with another constraint would mix incomparable trials
    with pytest.raises(ValueError, match="max_fpr"):
        tune("standin", tmp_path, n_trials=4, runs_per_trial=4, paper_only_runs=2, max_fpr=0.1,
             runner_factory=standin_factory, progress=False)
