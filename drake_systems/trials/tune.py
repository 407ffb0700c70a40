"""Grasp tuning as an operating curve: Optuna maps the A_G / FPR trade-off over a Scenario's grasp values.

Formulation: a two-objective study, maximise A_G and minimise FPR. Every Optuna trial proposes values for
dotted paths of the base ``Scenario`` (``drake_systems.scenario``: the cup radius where the cup keeps it,
``cell.suction.radius``; the grasp parameters under ``grasp.``), runs the same batch of protocol runs
(``runs_per_trial`` contaminant and ``paper_only_runs`` paper-only scenes from one protocol seed, so trials
are compared on identical scenes) and reports (A_G, FPR). Runs that errored or timed out count as failures
here (a contaminant not sorted, a paper-only run that picked: ``incomplete="fail"``), so parameters cannot
look good by making trials fail. The answer is the front, not one point: the Pareto set (no other trial has
both a higher A_G and a lower FPR) is plotted as ``tradeoff.png``, and the operating point is a query on the
stored trials,

    best(max_fpr) = the trial with the highest A_G among those with FPR <= max_fpr
                    (ties: lower FPR, then higher A_C, then the earlier trial),

so another ``max_fpr`` on a finished study answers at once, without simulating anything.

Stored per trial (Optuna user attributes, in the study): the proposed values, the grasp params, A_C/A_G/FPR with their
Wilson intervals, error/timeout counts, the batch folder and every run's outcome (status, recognised,
grasped, picked, predicted class, grasp score, failure reason); ``tune_summary.json`` repeats them.

Resuming: the study lives in SQLite (``OUT/study.db``) and ``OUT`` is locked, so one process writes a
study. The sampler is TPE, re-seeded for every proposal from (seed, number of completed trials when
it is asked) (``SlotSeededTPE``): the k-th proposal depends only on the seed and the k completed
trials before it, so a resumed study draws exactly what an uninterrupted one would have. A trial
left RUNNING by a killed process (or failed by an interruption) is marked FAIL on the next start and
its slot is proposed again, with the same parameters; its batch under ``OUT/batches/<params hash>/``
keeps the runs it finished, so only the rest are simulated.

Search space (``search_space``): the cup radius (``cell.suction.radius``), the minimum component area,
the planner's approach and descend offsets, and the score threshold where there is one: a learned
segmenter's checkpoints are
calibrated (softmax = probability), so it searches a softmax probability threshold in [0.3, 0.9999],
log-uniform in 1 - threshold (Optuna parameter ``threshold_complement``): out of its training domain
a segmenter is often confidently wrong (paper scored 0.9997 as a contaminant), and what separates
its picks then is the number of nines; a segmenter without scores (the oracle: the ground truth, score
1 everywhere; ``SegmenterKind.scores``) has no threshold to search. The chosen point is written as a
values file (``best_params_fpr<F>.yaml``: dotted Scenario paths and their values), which ``sim trials
--segmenter-values NAME=FILE`` applies.

Held-out check (``holdout_seed``): the chosen parameters and the defaults (the base parameters, which
are the cell's defaults unless given) run on another protocol seed's scenes (``OUT/holdout/seed_K``),
so the reported A_G / FPR are not the ones the choice was made on.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from drake_systems.scenario import Scenario, compose_scenario, save_values
from drake_systems.trials.batch import RESULTS, run_batch
from drake_systems.trials.executors import make_executor
from drake_systems.trials.metrics import paired_comparison, segmenter_summary
from drake_systems.trials.protocol import build_protocol
from drake_systems.trials.runner import TrialRunner
from wastegan.atomic import save_figure, write_json
from wastegan.locking import folder_lock

# Scenario path -> (low, high, log scale): what every segmenter searches.
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    # the cup's own radius (erosion, seal model and collision geometry all read it); above 25 mm the IK's
    # approach cone would tilt the lip open past the seal tolerance (SortingCellConfig refuses such a cup)
    "cell.suction.radius": (0.008, 0.025, False),
    "grasp.min_area_px": (10, 400, True),
    "grasp.approach_offset_m": (0.03, 0.15, False),
    "grasp.descend_offset_m": (0.0, 0.03, False),
}
THRESHOLD = "grasp.threshold"  # searched as a softmax probability, drawn as its complement (below)
# A learned segmenter's softmax is calibrated (a probability): its threshold is searched in this range,
# log-uniformly in 1 - threshold (as many proposals in 0.99..0.999 as in 0.9..0.99).
SOFTMAX_THRESHOLD = (0.3, 0.9999)
STUDY_NAME = "grasp_params"
DIRECTIONS = ("maximize", "minimize")  # A_G, FPR
INCOMPLETE = "fail"  # unfinished runs count against the parameters that produced them
DEFAULT_STARTUP_TRIALS = 8  # random proposals before TPE models the front
FORMAT = 2  # of the study's setup record; studies of the single-objective version are refused

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from wastegan.grasp.params import GraspParams


def search_space(scores: bool) -> dict[str, tuple[float, float, bool]]:
    """The searched Scenario paths: the common ones, plus a softmax probability threshold for a segmenter
    whose logits are scores (``scores``; the oracle's score is 1 everywhere): the region threshold under
    region decisions, the point threshold under ``decision: point``."""
    space = dict(SEARCH_SPACE)
    if scores:
        space[THRESHOLD] = (*SOFTMAX_THRESHOLD, True)  # log scale in 1 - threshold
    return space


def suggest_values(trial, base: Scenario, space: dict[str, tuple[float, float, bool]]) -> dict[str, Any]:
    """Draw one set of values for the paths of ``space`` (everything else keeps ``base``'s)."""
    values: dict[str, Any] = {}
    for path, (low, high, log_scale) in space.items():
        if path == THRESHOLD:  # a probability: drawn as its complement, 1 - threshold
            complement = trial.suggest_float("threshold_complement", 1.0 - high, 1.0 - low, log=log_scale)
            # with region decisions (the default) the region threshold is the one in force: the search
            # replaces the segmenter's stored operating point with each proposal
            values["grasp.region_threshold" if base.grasp.decision == "region" else THRESHOLD] = 1.0 - complement
            values["grasp.score_type"] = "softmax"
        elif isinstance(base.value(path), int):
            values[path] = trial.suggest_int(path, int(low), int(high), log=log_scale)
        else:
            values[path] = trial.suggest_float(path, low, high, log=log_scale)
    return values


def values_hash(values: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:12]


def default_runner_factory(base: Scenario) -> Callable[[dict[str, Any]], TrialRunner]:
    """Proposed values -> the runner of ``base`` with them set."""
    from drake_systems.trials.cell_runner import CellTrialRunner

    def factory(values: dict[str, Any]) -> TrialRunner:
        return CellTrialRunner(base.with_values(values, "tuning proposal"), name="tuned")

    return factory


def make_sampler(seed: int, n_startup_trials: int = DEFAULT_STARTUP_TRIALS):
    """The study's sampler: ``SlotSeededTPE`` (defined lazily: Optuna is imported on first use)."""
    import optuna

    class SlotSeededTPE(optuna.samplers.BaseSampler):
        """TPE whose random state for a trial is seeded by (seed, completed trials when it was asked).

        TPE's proposal is a function of its random state and the completed trials; fixing the state per
        slot makes the k-th proposal a function of the seed and the first k results, however many times
        the study was stopped and resumed (a fresh ``TPESampler(seed=...)`` per process would replay its
        first proposals after every resume). Trials run one after the other (one process per study).
        """

        def __init__(self) -> None:
            self.seed = seed
            self.n_startup_trials = n_startup_trials
            self._by_trial: dict[int, tuple[int, Any]] = {}

        def _tpe(self, study, trial):
            if trial.number not in self._by_trial:
                slot = len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
                state = int(np.random.SeedSequence([self.seed, slot]).generate_state(1)[0])
                tpe = optuna.samplers.TPESampler(seed=state, n_startup_trials=self.n_startup_trials)
                self._by_trial[trial.number] = (slot, tpe)
            return self._by_trial[trial.number][1]

        def slot(self, trial_number: int) -> int | None:
            entry = self._by_trial.get(trial_number)
            return None if entry is None else entry[0]

        def before_trial(self, study, trial) -> None:
            self._tpe(study, trial).before_trial(study, trial)

        def infer_relative_search_space(self, study, trial):
            return self._tpe(study, trial).infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            return self._tpe(study, trial).sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, param_name, param_distribution):
            return self._tpe(study, trial).sample_independent(study, trial, param_name, param_distribution)

        def after_trial(self, study, trial, state, values) -> None:
            self._tpe(study, trial).after_trial(study, trial, state, values)
            self._by_trial.pop(trial.number, None)

    return SlotSeededTPE()


def _run_outcome(row: dict[str, Any]) -> dict[str, Any]:
    grasp = row.get("grasp") or {}
    return {
        "run_id": row["run_id"],
        "paper_only": row["paper_only"],
        "contaminant_class": row["contaminant_class"],
        "status": row["status"],
        "recognized": row.get("recognized"),
        "grasp_success": row.get("grasp_success"),
        "picked": row.get("picked"),
        "predicted_class": row.get("predicted_class"),
        "score": grasp.get("score"),
        "failure_reason": row.get("failure_reason"),
    }


def _open_study(storage_url: str, seed: int, n_startup_trials: int):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study(study_name=STUDY_NAME, storage=storage_url, directions=list(DIRECTIONS),
                                    sampler=make_sampler(seed, n_startup_trials), load_if_exists=True)
    except Exception as err:  # noqa: BLE001 - SQLAlchemy/Optuna raise many kinds for a bad URL or file
        # an unknown scheme, a missing database driver, a truncated or non-SQLite file, a locked database
        detail = " ".join(str(err).split())[:300]
        raise ValueError(f"Optuna storage {storage_url}: not one this machine can open ({type(err).__name__}: "
                         f"{detail}); give a database URL such as sqlite:///PATH/study.db, or a folder whose "
                         "study.db is intact") from None
    if [d.name.lower() for d in study.directions] != list(DIRECTIONS):
        raise ValueError(f"{storage_url}: study {STUDY_NAME!r} is a single-objective study of an older version; "
                         "use another --out (or --storage) for the A_G/FPR study")
    return study


def _check_setup(study, storage_url: str, setup: dict[str, Any]) -> None:
    """A resumed study must keep measuring the same thing, or its trials would not be comparable."""
    for key, value in setup.items():
        previous = study.user_attrs.get(key, value)
        if previous != value:
            raise ValueError(
                f"{storage_url}: study {STUDY_NAME!r} was run with {key}={previous!r}, not {value!r}; "
                "use another --out (or --storage) for a different setup")
    for key, value in setup.items():
        if key not in study.user_attrs:
            study.set_user_attr(key, value)


def fail_interrupted_trials(study) -> list[int]:
    """Mark the trials a killed process left RUNNING as FAIL (their slots are proposed again)."""
    from optuna.trial import TrialState

    stale = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for t in stale:
        study._storage.set_trial_user_attr(t._trial_id, "interrupted", True)
        study._storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
    return [t.number for t in stale]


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
    scenario: Scenario | None = None,
    runner_factory: Callable[[dict[str, Any]], TrialRunner] | None = None,
    progress: bool = True,
    n_startup_trials: int = DEFAULT_STARTUP_TRIALS,
    holdout_seed: int | None = None,
    holdout_runs: int | None = None,
    holdout_paper_only_runs: int | None = None,
) -> dict[str, Any]:
    """Run (or resume) the study until it holds ``n_trials`` completed trials; pick the operating point for
    ``max_fpr``; optionally check it on held-out scenes.

    Writes OUT/study.db (unless ``storage`` names another Optuna storage URL), OUT/tradeoff.png,
    OUT/tune_summary.json and, when a trial meets ``max_fpr``, OUT/best_params_fpr<max_fpr>.yaml (the chosen
    values, one file per limit asked for); returns the summary. The base Scenario is ``segmenter`` (a
    checkpoint path or a registered kind such as ``oracle``) in ``scenario`` (None: ``Scenario()``), its
    cell replaced by ``cell_config`` and its grasp parameters by ``base_params`` where given.
    ``runner_factory`` maps proposed values (Scenario path -> value) to a trial runner (default: the base
    Scenario with them set; its checkpoint is loaded here first, so a bad file fails before anything is
    written).
    Raises ``BatchFailed`` when a trial's batch ran nothing to its end (the study stops; that trial is
    failed and its slot runs again next time).
    """
    if not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be a positive integer, got {n_trials!r}")
    if not 0.0 <= max_fpr <= 1.0:
        raise ValueError(f"max_fpr must be in [0, 1], got {max_fpr!r}")
    if runs_per_trial < 1 or paper_only_runs < 1:
        raise ValueError(f"a tuning trial needs contaminant runs (for A_G) and paper-only runs (for FPR); got "
                         f"runs_per_trial={runs_per_trial}, paper_only_runs={paper_only_runs}")
    if holdout_seed is not None and holdout_seed == seed:
        raise ValueError(f"the held-out protocol seed must differ from the tuning seed ({seed}): held-out scenes "
                         "are the ones the parameters were not chosen on")
    protocol = build_protocol(runs_per_trial, paper_only_runs, seed)
    holdout_protocol = None
    if holdout_seed is not None:
        holdout_protocol = build_protocol(runs_per_trial if holdout_runs is None else holdout_runs,
                                          paper_only_runs if holdout_paper_only_runs is None
                                          else holdout_paper_only_runs, holdout_seed)
    base = compose_scenario(scenario, cell_config=cell_config, grasp=base_params, segmenter=segmenter)
    if runner_factory is None:
        base.check()  # every trial's runner differs only in the proposed values: load once, here, before writing
        factory = default_runner_factory(base)
    else:
        factory = runner_factory
    space = search_space(base.segmenter.scores)

    out = Path(out)
    with folder_lock(out):
        storage_url = storage or f"sqlite:///{(out / 'study.db').resolve()}"
        study = _open_study(storage_url, seed, n_startup_trials)
        _check_setup(study, storage_url, {
            "format": FORMAT,
            "segmenter": segmenter,
            "segmenter_sha256": _file_digest(segmenter),
            "cell_config": cell_config,
            "cell_config_sha256": _file_digest(cell_config),
            "protocol": {"runs": runs_per_trial, "paper_only_runs": paper_only_runs, "seed": seed},
            "base_scenario": base.to_dict(),
            "search_space": {k: list(v) for k, v in space.items()},
            "sampler": {"name": "SlotSeededTPE", "seed": seed, "n_startup_trials": n_startup_trials},
            "incomplete": INCOMPLETE,
        })
        interrupted = fail_interrupted_trials(study)
        if interrupted:
            log.warning("trial(s) %s were interrupted (left running by a stopped process); their slots run again",
                        interrupted)
        simulated = _optimize(study, n_trials, out, protocol, base, space, factory, seed, progress,
                              dict(kind=executor, workers=workers, time_budget_s=time_budget_s, address=address))
        summary = write_tuning_outputs(study, out, max_fpr)
        summary["simulated_trials"] = simulated
        if holdout_protocol is not None:
            summary["holdout"] = holdout_check(summary, base, factory, holdout_protocol, holdout_seed, out, progress,
                                               dict(kind=executor, workers=workers, time_budget_s=time_budget_s,
                                                    address=address))
            tradeoff_plot(summary, out / "tradeoff.png")
            write_json(out / "tune_summary.json", summary)
    return summary


def _file_digest(path: str | None) -> str | None:
    if path is None or not Path(path).is_file():  # a registered kind (oracle), or no file
        return None
    from wastegan.hashing import file_sha256

    return file_sha256(path)


def _optimize(study, n_trials: int, out: Path, protocol, base: Scenario, space, factory, seed: int,
              progress: bool, executor_args: dict[str, Any]) -> int:
    """Run trials until the study holds ``n_trials`` completed ones; returns how many were run now."""
    from optuna.trial import TrialState

    def complete() -> int:
        return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    if complete() >= n_trials:
        return 0  # the stored trials answer: no executor, no simulation
    ran = 0
    with make_executor(executor_args.pop("kind"), **executor_args) as ex:

        def objective(trial) -> tuple[float, float]:
            trial.set_user_attr("slot", study.sampler.slot(trial.number))
            values = suggest_values(trial, base, space)
            batch_dir = out / "batches" / values_hash(values)
            trial.set_user_attr("values", values)
            trial.set_user_attr("grasp_params", base.with_values(values).grasp.to_dict())
            trial.set_user_attr("batch", str(batch_dir.relative_to(out)))
            started = time.monotonic()
            # the overall counter: which of the study's trials this batch is
            label = f"tuning trial {complete() + 1}/{n_trials}"
            rows = run_batch({"tuned": factory(values)}, protocol, batch_dir, ex, seed=seed, thumbnails=False,
                             progress=progress, validate=False, label=label)
            s = segmenter_summary(rows, incomplete=INCOMPLETE)
            for key in ("a_c", "a_g", "fpr"):
                trial.set_user_attr(key, s[key])
            trial.set_user_attr("n_error", s["n_error"])
            trial.set_user_attr("n_timeout", s["n_timeout"])
            trial.set_user_attr("runs", [_run_outcome(r) for r in rows])
            trial.set_user_attr("wall_s", time.monotonic() - started)
            return s["a_g"]["value"], s["fpr"]["value"]

        while complete() < n_trials:
            study.optimize(objective, n_trials=1, catch=())
            ran += 1
    return ran


def trial_rows(study) -> list[dict[str, Any]]:
    """The completed trials, in order: number, A_G, FPR, A_C (values), intervals, params, runs."""
    from optuna.trial import TrialState

    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        a = t.user_attrs
        rows.append({
            "number": t.number,
            "slot": a.get("slot"),
            "a_g": t.values[0],
            "fpr": t.values[1],
            "a_c": a["a_c"]["value"],
            "rates": {key: a[key] for key in ("a_c", "a_g", "fpr")},
            "n_error": a.get("n_error", 0),
            "n_timeout": a.get("n_timeout", 0),
            "params": dict(t.params),
            "values": a["values"],
            "grasp_params": a["grasp_params"],
            "batch": a["batch"],
            "runs": a.get("runs", []),
        })
    return rows


def pareto_front(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Trials no other trial dominates (A_G at least as high and FPR at least as low, one strictly),
    sorted by FPR; of equal points the earliest trial stands for them."""
    front = []
    for r in rows:
        dominated = any(o["a_g"] >= r["a_g"] and o["fpr"] <= r["fpr"] and (o["a_g"] > r["a_g"] or o["fpr"] < r["fpr"])
                        for o in rows)
        duplicate = any((o["a_g"], o["fpr"]) == (r["a_g"], r["fpr"]) for o in front)
        if not dominated and not duplicate:
            front.append(r)
    return sorted(front, key=lambda r: (r["fpr"], -r["a_g"]))


def choose(rows: list[dict[str, Any]], max_fpr: float) -> dict[str, Any] | None:
    """The highest A_G with FPR <= max_fpr (ties: lower FPR, higher A_C, earlier trial); None if none."""
    feasible = [r for r in rows if r["fpr"] <= max_fpr + 1e-12]
    if not feasible:
        return None
    return min(feasible, key=lambda r: (-r["a_g"], r["fpr"], -(r["a_c"] or 0.0), r["number"]))


def write_tuning_outputs(study, out: Path, max_fpr: float) -> dict[str, Any]:
    """tune_summary.json, tradeoff.png and (when a trial meets ``max_fpr``) its best_params file, from the
    stored trials alone."""
    rows = trial_rows(study)
    if not rows:
        raise ValueError(f"{out}: the study has no completed trial yet")
    best = choose(rows, max_fpr)
    front = pareto_front(rows)
    best_file = out / best_params_name(max_fpr)  # one file per --max-fpr: another query does not overwrite it
    warnings = []
    if best is not None:
        save_values(best["values"], best_file)
        if best["a_g"] <= 0:
            warnings.append(f"the chosen point never sorts a contaminant (A_G 0 at FPR {best['fpr']:.3f}): with "
                            f"{len(rows)} trials no point with A_G > 0 meets FPR <= {max_fpr:g}; run more --trials "
                            f"or relax --max-fpr")
    else:
        best_file.unlink(missing_ok=True)
        lowest = min(r["fpr"] for r in rows)
        log.warning("no trial met FPR <= %s (lowest FPR %.3f); %s not written", max_fpr, lowest, best_file.name)
    for warning in warnings:
        log.warning("%s", warning)
    summary = {
        "objective": "A_G / FPR front (maximise A_G, minimise FPR); operating point: highest A_G with FPR <= max_fpr",
        "incomplete_runs": "counted as failures (contaminant not sorted, paper-only run picked)",
        "max_fpr": max_fpr,
        "n_trials": len(rows),
        "feasible": best is not None,
        "best": best,
        "best_params": best_file.name if best is not None else None,
        "warnings": warnings,
        "front": [r["number"] for r in front],
        "lowest_fpr": min(rows, key=lambda r: (r["fpr"], -r["a_g"], r["number"])),
        "tradeoff": "tradeoff.png",
        "trials": rows,
    }
    tradeoff_plot(summary, out / "tradeoff.png")
    write_json(out / "tune_summary.json", summary)
    return summary


def best_params_name(max_fpr: float) -> str:
    """The file the operating point for ``max_fpr`` is written to, e.g. ``best_params_fpr0.1.yaml``."""
    return f"best_params_fpr{max_fpr:g}.yaml"


def holdout_check(summary: dict[str, Any], base: Scenario, factory, protocol, holdout_seed: int, out: Path,
                  progress: bool, executor_args: dict[str, Any]) -> dict[str, Any]:
    """The chosen values and the base Scenario's on the held-out protocol seed (a resumable batch)."""
    runners = {"default": factory({})}
    chosen = None
    if summary["best"] is not None:
        chosen = summary["best"]["values"]
        runners[f"tuned_{values_hash(chosen)}"] = factory(chosen)
    batch_dir = out / "holdout" / f"seed_{holdout_seed}"
    recorded = len(_raw_lines(batch_dir / RESULTS))
    with make_executor(executor_args.pop("kind"), **executor_args) as ex:
        rows = run_batch(runners, protocol, batch_dir, ex, seed=holdout_seed, thumbnails=False, progress=progress,
                         validate=False)
    by_name = {name: [r for r in rows if r["segmenter"] == name] for name in runners}
    result: dict[str, Any] = {
        "seed": holdout_seed,
        "runs": sum(1 for r in protocol if not r.paper_only),
        "paper_only_runs": sum(1 for r in protocol if r.paper_only),
        "batch": str(batch_dir.relative_to(out)),
        "simulated_runs": len(_raw_lines(batch_dir / RESULTS)) - recorded,  # 0: all were recorded already
        "incomplete_runs": INCOMPLETE,
        "default": _holdout_entry(by_name["default"], {}),
        "tuned": None,
    }
    if chosen is not None:
        tuned_rows = by_name[f"tuned_{values_hash(chosen)}"]
        result["tuned"] = {**_holdout_entry(tuned_rows, chosen), "trial": summary["best"]["number"]}
        result["tuned_vs_default"] = {m: paired_comparison(tuned_rows, by_name["default"], m, INCOMPLETE)
                                      for m in ("a_g", "fpr")}
    return result


def _raw_lines(path: Path) -> list[bytes]:
    return [line for line in path.read_bytes().splitlines() if line.strip()] if path.is_file() else []


def _holdout_entry(rows: list[dict[str, Any]], values: dict[str, Any]) -> dict[str, Any]:
    s = segmenter_summary(rows, incomplete=INCOMPLETE)
    return {"a_c": s["a_c"], "a_g": s["a_g"], "fpr": s["fpr"], "n_error": s["n_error"], "n_timeout": s["n_timeout"],
            "values": values}


def tradeoff_plot(summary: dict[str, Any], path: Path) -> None:
    """A_G against FPR for every completed trial: the Pareto front, the FPR limit, the chosen trial and,
    when measured, the chosen and default parameters on the held-out scenes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, best, max_fpr = summary["trials"], summary["best"], summary["max_fpr"]
    front_ids = set(summary["front"])
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    # trials often land on the same (FPR, A_G) point on a small protocol: one marker per point, sized by
    # its count and labelled "xN", so stacked trials stay visible
    counts: dict[tuple[float, float], int] = {}
    for r in rows:
        counts[(r["fpr"], r["a_g"])] = counts.get((r["fpr"], r["a_g"]), 0) + 1
    others = sorted({(r["fpr"], r["a_g"]) for r in rows if r["number"] not in front_ids})
    if others:
        ax.scatter(*zip(*others, strict=True), s=[30 + 25 * (counts[p] - 1) for p in others], c="tab:gray",
                   alpha=0.6, label="trial (size: trials on the point)")
    for (fpr, a_g), n in counts.items():
        if n > 1:
            ax.annotate(f"x{n}", (fpr, a_g), textcoords="offset points", xytext=(6, -10), fontsize=7)
    front = sorted((r["fpr"], r["a_g"]) for r in rows if r["number"] in front_ids)
    ax.plot(*zip(*front, strict=True), "o-", c="tab:blue", drawstyle="steps-post", label="Pareto front")
    if best is not None:
        ax.scatter([best["fpr"]], [best["a_g"]], marker="*", s=260, c="tab:red", zorder=5,
                   label=f"chosen: trial #{best['number']}")
    ax.axvline(max_fpr, ls="--", c="k", lw=1, label=f"max FPR {max_fpr:g}")
    holdout = summary.get("holdout")
    if holdout:
        for key, marker, colour, label in (("tuned", "D", "tab:red", "chosen, held-out"),
                                           ("default", "s", "k", "defaults, held-out")):
            entry = holdout.get(key)
            if entry and entry["a_g"]["value"] is not None and entry["fpr"]["value"] is not None:
                ax.scatter([entry["fpr"]["value"]], [entry["a_g"]["value"]], marker=marker, s=70, facecolors="none",
                           edgecolors=colour, linewidths=1.8, zorder=6, label=f"{label} (seed {holdout['seed']})")
    ax.set_xlabel("FPR (paper-only runs with a pick)")
    ax.set_ylabel("A_G (contaminant in the bin)")
    ax.set_title(f"{len(rows)} trials; unfinished runs count as failures", fontsize=9)
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    save_figure(fig, path)
