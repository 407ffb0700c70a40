"""Grasp-parameter tuning with Optuna: maximise A_G subject to FPR <= max_fpr on fixed scenes.

Formulation (single objective with a constraint): every Optuna trial proposes ``GraspParams``, runs
the same batch of protocol runs (``runs_per_trial`` contaminant + ``paper_only_runs`` paper-only
scenes from one protocol seed, so trials are compared on identical scenes) and reports

    objective   A_G                          (maximised)
    constraint  FPR - max_fpr <= 0           (``Trial.set_constraint``; TPE samples feasibly)

A constraint rather than a second objective because the paper's use is "sort as much as possible
without picking paper more than X% of the time": the answer is one parameter set, not a front.
The best trial is the feasible one with the highest A_G (Optuna's ``study.best_trial`` with
constraints); if no trial is feasible the one with the lowest FPR is reported and marked so.

The study lives in SQLite (``sqlite:///OUT/study.db``) so a stopped tuning resumes and several
processes can share it: ``n_trials`` counts completed trials in the study, and a trial killed
mid-way is detected by Optuna's heartbeat and retried with the same parameters. Each parameter set's
batch is kept under ``OUT/batches/<params hash>/`` (resumable like any batch, so a retried trial
re-uses the runs it already finished).

Search space (``SEARCH_SPACE``): cup radius, score type with a threshold range per score type,
minimum component area, and the planner's approach/descend offsets.
"""

from __future__ import annotations

import hashlib
import json
import logging
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drake_systems.trials.batch import run_batch
from drake_systems.trials.executors import make_executor
from drake_systems.trials.metrics import segmenter_summary
from drake_systems.trials.protocol import build_protocol
from drake_systems.trials.runner import TrialRunner
from wastegan.atomic import save_figure, write_json
from wastegan.grasp.params import GraspParams

# name -> (low, high, log scale). threshold depends on the score type (a probability or a logit).
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "cup_radius_m": (0.008, 0.03, False),
    "min_area_px": (10, 400, True),
    "approach_offset_m": (0.03, 0.15, False),
    "descend_offset_m": (0.0, 0.03, False),
}
THRESHOLD_RANGE = {"softmax": (0.3, 0.95), "logit": (0.0, 8.0)}
STUDY_NAME = "grasp_params"

log = logging.getLogger(__name__)


def suggest_params(trial, base: GraspParams) -> GraspParams:
    """Draw one ``GraspParams`` from the search space (fields outside it keep ``base``'s values)."""
    changes: dict[str, Any] = {}
    for name, (low, high, log_scale) in SEARCH_SPACE.items():
        if isinstance(getattr(base, name), int):
            changes[name] = trial.suggest_int(name, int(low), int(high), log=log_scale)
        else:
            changes[name] = trial.suggest_float(name, low, high, log=log_scale)
    score_type = trial.suggest_categorical("score_type", list(THRESHOLD_RANGE))
    low, high = THRESHOLD_RANGE[score_type]
    changes["score_type"] = score_type
    changes["threshold"] = trial.suggest_float(f"threshold_{score_type}", low, high)
    return base.replace(**changes)


def params_hash(params: GraspParams) -> str:
    return hashlib.sha256(json.dumps(params.to_dict(), sort_keys=True).encode()).hexdigest()[:12]


def default_runner_factory(segmenter: str, cell_config: str | None) -> Callable[[GraspParams], TrialRunner]:
    from drake_systems.trials.cell_runner import CellTrialRunner

    def factory(params: GraspParams) -> TrialRunner:
        return CellTrialRunner(segmenter=segmenter, cell_config=cell_config, grasp_params=params.to_dict())

    return factory


def tune(
    segmenter: str,
    out: str | Path,
    n_trials: int,
    runs_per_trial: int = 8,
    paper_only_runs: int = 4,
    max_fpr: float = 0.2,
    seed: int = 0,
    workers: int | None = 1,
    executor: str = "local",
    address: str | None = None,
    time_budget_s: float | None = None,
    base_params: GraspParams | None = None,
    cell_config: str | None = None,
    storage: str | None = None,
    runner_factory: Callable[[GraspParams], TrialRunner] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the study until it holds ``n_trials`` completed trials; write best params.

    Writes OUT/study.db (unless ``storage`` names another Optuna storage URL), OUT/best_params.yaml,
    OUT/tune_summary.json and OUT/tradeoff.png; returns the summary. ``runner_factory`` maps a
    ``GraspParams`` to a trial runner (default: the sorting cell with ``segmenter``).
    """
    import optuna
    from optuna.exceptions import ExperimentalWarning
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    if not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be a positive integer, got {n_trials!r}")
    if not 0.0 <= max_fpr <= 1.0:
        raise ValueError(f"max_fpr must be in [0, 1], got {max_fpr!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = base_params or GraspParams()
    factory = runner_factory or default_runner_factory(segmenter, cell_config)
    protocol = build_protocol(runs_per_trial, paper_only_runs, seed)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExperimentalWarning)  # heartbeats are marked experimental
        storage_obj = RDBStorage(
            storage or f"sqlite:///{(out / 'study.db').resolve()}",
            heartbeat_interval=60,
            grace_period=180,
            heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=1),
        )
    study = optuna.create_study(
        study_name=STUDY_NAME,
        storage=storage_obj,
        direction="maximize",
        sampler=optuna.samplers.TPESampler(seed=seed, n_startup_trials=8),
        load_if_exists=True,
    )
    # A resumed study must keep measuring the same thing, or its trials would not be comparable.
    setup = {
        "segmenter": segmenter,
        "cell_config": cell_config,
        "max_fpr": max_fpr,
        "protocol": {"runs": runs_per_trial, "paper_only_runs": paper_only_runs, "seed": seed},
        "base_params": base.to_dict(),
    }
    for key, value in setup.items():
        previous = study.user_attrs.get(key, value)
        if previous != value:
            raise ValueError(
                f"{storage_obj.url}: study {STUDY_NAME!r} was run with {key}={previous!r}, not {value!r}; "
                "use another --out (or --storage) for a different setup"
            )
        study.set_user_attr(key, value)

    with make_executor(executor, workers=workers, time_budget_s=time_budget_s, address=address) as ex:

        def objective(trial) -> float:
            params = suggest_params(trial, base)
            batch_dir = out / "batches" / params_hash(params)
            rows = run_batch({"tuned": factory(params)}, protocol, batch_dir, ex, seed=seed,
                             thumbnails=False, progress=progress)
            s = segmenter_summary(rows)
            a_g = s["a_g"]["value"] or 0.0
            fpr = s["fpr"]["value"] or 0.0
            trial.set_user_attr("grasp_params", params.to_dict())
            trial.set_user_attr("batch", str(batch_dir.relative_to(out)))
            for key in ("a_c", "a_g", "fpr"):
                trial.set_user_attr(key, s[key])
            trial.set_user_attr("n_error", s["n_error"])
            trial.set_user_attr("n_timeout", s["n_timeout"])
            trial.set_constraint("fpr", fpr - max_fpr)
            return a_g

        done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        if done < n_trials:
            optuna.logging.set_verbosity(optuna.logging.WARNING)
            study.optimize(
                objective,
                n_trials=n_trials - done,
                callbacks=[MaxTrialsCallback(n_trials, states=(TrialState.COMPLETE,))],
                catch=(),
            )
    return write_tuning_outputs(study, out, max_fpr)


def _trial_rows(study) -> list[dict[str, Any]]:
    from optuna.trial import TrialState

    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        rows.append(
            {
                "number": t.number,
                "a_g": t.value,
                "fpr": t.user_attrs["fpr"]["value"],
                "a_c": t.user_attrs["a_c"]["value"],
                "feasible": all(v <= 0 for v in t.constraints.values()),
                "grasp_params": t.user_attrs["grasp_params"],
                "batch": t.user_attrs["batch"],
            }
        )
    return rows


def write_tuning_outputs(study, out: Path, max_fpr: float) -> dict[str, Any]:
    rows = _trial_rows(study)
    if not rows:
        raise ValueError(f"{out}: the study has no completed trial yet")
    feasible = [r for r in rows if r["feasible"]]
    if feasible:
        best_number = study.best_trial.number  # Optuna: highest A_G among feasible trials
        best = next(r for r in rows if r["number"] == best_number)
    else:
        best = min(rows, key=lambda r: ((r["fpr"] if r["fpr"] is not None else 1.0), -(r["a_g"] or 0.0)))
        log.warning("no trial met FPR <= %s; best_params.yaml holds the lowest-FPR trial", max_fpr)
    GraspParams(**_as_params(best["grasp_params"])).to_yaml(out / "best_params.yaml")
    tradeoff_plot(rows, best, max_fpr, out / "tradeoff.png")
    summary = {
        "objective": "maximise A_G subject to FPR <= max_fpr",
        "max_fpr": max_fpr,
        "n_trials": len(rows),
        "best": {**best, "feasible": best["feasible"]},
        "best_params": "best_params.yaml",
        "tradeoff": "tradeoff.png",
        "trials": rows,
    }
    write_json(out / "tune_summary.json", summary)
    return summary


def _as_params(data: dict[str, Any]) -> dict[str, Any]:
    data = dict(data)
    if isinstance(data.get("classes"), list):
        data["classes"] = tuple(data["classes"])
    return data


def tradeoff_plot(rows: list[dict[str, Any]], best: dict[str, Any], max_fpr: float, path: Path) -> None:
    """A_G against FPR for every completed trial; the FPR limit and the chosen trial marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for feasible, colour, label in ((True, "tab:blue", "feasible"), (False, "tab:gray", "FPR above limit")):
        pts = [(r["fpr"] or 0.0, r["a_g"] or 0.0) for r in rows if r["feasible"] == feasible]
        if pts:
            ax.scatter(*zip(*pts, strict=True), c=colour, label=label, alpha=0.8)
    ax.scatter([best["fpr"] or 0.0], [best["a_g"] or 0.0], marker="*", s=250, c="tab:red", label="chosen")
    ax.axvline(max_fpr, ls="--", c="k", lw=1, label=f"max FPR {max_fpr:g}")
    ax.set_xlabel("FPR (paper-only runs with a pick)")
    ax.set_ylabel("A_G (contaminant in the bin)")
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    save_figure(fig, path)
