"""The paper's sorting metrics with 95% intervals, and paired tests between segmenters.

Definitions (Bacchin et al., WasteGAN, Table I):
  A_C  = recognised contaminant runs / contaminant runs   (grasp point on the contaminant, right class)
  A_G  = grasped contaminant runs / contaminant runs      (the contaminant ended in the place bin)
  FPR  = paper-only runs with a pick / paper-only runs    (the system picked something that isn't there)
and beside the paper's FPR (a pick *attempted*), what the attempt did:
  FPR_lifted = paper-only runs where paper was lifted / paper-only runs   (the vacuum held paper at the lift)

Failures are counted by category (``drake_systems.failures.Failure``; a row's ``failure_category``),
each with a few example details (``failure_examples``): the real numbers, never masked or cut.

Intervals are Wilson score intervals (Wilson 1927) from ``scipy.stats.binomtest(...).proportion_ci``.
The paired comparison of two segmenters on the same runs is the exact McNemar test: under the null
hypothesis the discordant pairs (one succeeds, the other fails) split 50/50, i.e. an exact two-sided
binomial (sign) test on the discordant counts.

A rate over zero runs has no value: ``value``, ``low`` and ``high`` are None (NaN-free JSON), and
``n`` = 0 says why. Rows whose trial did not finish (status error/timeout) are excluded by default
and counted in ``n_error``/``n_timeout``; ``incomplete="fail"`` counts them as failures instead
(a contaminant not recognised and not grasped, a paper-only run that picked) — the conservative view.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.stats import binomtest

from drake_systems.failures import UNCLASSIFIED, Failure, stage_of
from drake_systems.trials.results import STATUS_ERROR, STATUS_OK, STATUS_TIMEOUT
from wastegan.classes import CLASS_NAMES, CONTAMINANTS

CONFIDENCE = 0.95
INCOMPLETE_POLICIES = ("exclude", "fail")

# metric name -> (which runs it is computed on, the row field that is the success event)
METRICS = {
    "a_c": (False, "recognized"),
    "a_g": (False, "grasp_success"),
    "fpr": (True, "picked"),
    "fpr_lifted": (True, "lifted"),
}
EXAMPLES_PER_CATEGORY = 3  # example details kept per failure category


@dataclass(frozen=True)
class Rate:
    """k successes out of n with its Wilson interval; value/low/high are None when n == 0."""

    k: int
    n: int
    value: float | None
    low: float | None
    high: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def wilson_rate(k: int, n: int, confidence: float = CONFIDENCE) -> Rate:
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return Rate(0, 0, None, None, None)
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return Rate(k, n, k / n, float(ci.low), float(ci.high))


def _check_policy(incomplete: str) -> None:
    if incomplete not in INCOMPLETE_POLICIES:
        raise ValueError(f"incomplete must be one of {INCOMPLETE_POLICIES}, got {incomplete!r}")


def event(row: dict[str, Any], metric: str, incomplete: str = "exclude") -> bool | None:
    """The row's success event for ``metric`` (True/False), or None when the row doesn't count."""
    paper_only, field = METRICS[metric]
    if bool(row["paper_only"]) != paper_only:
        return None
    if row["status"] != STATUS_OK:
        if incomplete == "exclude":
            return None
        return paper_only  # conservative: an unfinished paper-only run counts as a pick (and a lift)
    return bool(row.get(field))


def rate(rows: Iterable[dict[str, Any]], metric: str, incomplete: str = "exclude") -> Rate:
    _check_policy(incomplete)
    events = [e for e in (event(r, metric, incomplete) for r in rows) if e is not None]
    return wilson_rate(sum(events), len(events))


def segmenter_summary(rows: list[dict[str, Any]], incomplete: str = "exclude") -> dict[str, Any]:
    """A_C, A_G, FPR with intervals, per-class A_C/A_G, failure reasons and run counts for one segmenter."""
    _check_policy(incomplete)
    contaminant = [r for r in rows if not r["paper_only"]]
    paper = [r for r in rows if r["paper_only"]]
    per_class = {}
    for cls in CONTAMINANTS:
        of_class = [r for r in contaminant if r["contaminant_class"] == cls]
        per_class[CLASS_NAMES[cls]] = {
            "class_id": cls,
            "a_c": rate(of_class, "a_c", incomplete).to_dict(),
            "a_g": rate(of_class, "a_g", incomplete).to_dict(),
        }
    status = Counter(r["status"] for r in rows)
    failed = [r for r in contaminant if not (r["status"] == STATUS_OK and r["grasp_success"])]
    examples: dict[str, list[str]] = {}
    for r in failed + [r for r in paper if r["status"] != STATUS_OK or r.get("picked")]:
        shown = examples.setdefault(failure_category(r), [])
        if len(shown) < EXAMPLES_PER_CATEGORY:
            shown.append(f"{r['run_id']}: {failure_detail(r)}")
    return {
        "a_c": rate(rows, "a_c", incomplete).to_dict(),
        "a_g": rate(rows, "a_g", incomplete).to_dict(),
        "fpr": rate(rows, "fpr", incomplete).to_dict(),
        "fpr_lifted": rate(rows, "fpr_lifted", incomplete).to_dict(),
        "per_class": per_class,
        # Why contaminant runs did not end in the bin (by category, with example details), and what
        # happened on paper-only runs.
        "failure_reasons": dict(Counter(failure_category(r) for r in failed)),
        # the same failures by the stage of the attempt they belong to (perception, planning, motion, ...)
        "failure_stages": dict(Counter(stage_of(failure_category(r)) or UNCLASSIFIED for r in failed)),
        "failure_examples": examples,
        "paper_only_outcomes": dict(Counter(_paper_outcome(r) for r in paper)),
        **throughput(rows),
        "paper_share": scene_paper_share(rows),
        # scenes that still moved after the preset's settle time: settled on longer / observed moving
        "n_settle_retried": sum(1 for r in rows if (r.get("settle_retries") or 0) > 0),
        "n_unsettled": sum(1 for r in rows if r.get("settled") is False),
        "n_runs": len(rows),
        "n_contaminant_runs": len(contaminant),
        "n_paper_only_runs": len(paper),
        "n_ok": status.get(STATUS_OK, 0),
        "n_error": status.get(STATUS_ERROR, 0),
        "n_timeout": status.get(STATUS_TIMEOUT, 0),
    }


def throughput(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Picks per minute of simulated time: contaminants placed in the bin over the simulated time of every
    completed attempt (first image to the end of the attempt, failures and paper-only runs included), and
    the median cycle time of a successful pick (first image to release)."""
    done = [r for r in rows if r["status"] == STATUS_OK and (r.get("timings") or {}).get("sim_time") is not None]
    minutes = sum(float(r["timings"]["sim_time"]) for r in done) / 60.0
    picks = sum(1 for r in done if r.get("grasp_success"))
    cycles = sorted(float(r["timings"]["cycle_sim_time"]) for r in done
                    if r.get("grasp_success") and r["timings"].get("cycle_sim_time") is not None)
    return {"picks_per_minute": picks / minutes if minutes > 0 else None,
            "median_cycle_s": float(np.median(cycles)) if cycles else None,
            "n_cycles": len(cycles), "sim_minutes": minutes}


def scene_paper_share(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """How much of the bin the scenes covered with paper when the robot looked: median, 10th percentile and
    minimum over the rows of the share of bin-interior pixels on paper; None for rows without it."""
    shares = [float(r["paper_share"]) for r in rows if r.get("paper_share") is not None]
    if not shares:
        return None
    return {"median": float(np.median(shares)), "p10": float(np.percentile(shares, 10)), "min": min(shares),
            "n": len(shares)}


def failure_category(row: dict[str, Any]) -> str:
    """The row's failure category: ``trial error`` / ``trial timeout`` for unfinished trials, else its
    ``failure_category`` (a ``Failure`` value); a row without one (written before categories existed,
    or by another runner) is counted under its whole ``failure_reason``."""
    if row["status"] == STATUS_ERROR:
        return Failure.TRIAL_ERROR.value
    if row["status"] == STATUS_TIMEOUT:
        return Failure.TRIAL_TIMEOUT.value
    return row.get("failure_category") or row.get("failure_reason") or UNCLASSIFIED


def failure_detail(row: dict[str, Any]) -> str:
    """The measurements behind the row's failure (for unfinished trials: the last line of the error)."""
    if row["status"] != STATUS_OK:
        lines = [line.strip() for line in str(row.get("error") or "").splitlines() if line.strip()]
        return lines[-1] if lines else str(row.get("failure_reason") or row["status"])
    return str(row.get("failure_detail") or row.get("failure_reason") or "no detail recorded")


def _paper_outcome(row: dict[str, Any]) -> str:
    if row["status"] != STATUS_OK:
        return failure_category(row)
    if not row["picked"]:
        return "no pick"
    return "picked, paper lifted" if row.get("lifted") else "picked, nothing lifted"


def paired_comparison(
    rows_a: list[dict[str, Any]], rows_b: list[dict[str, Any]], metric: str, incomplete: str = "exclude"
) -> dict[str, Any]:
    """Exact McNemar test of segmenter A vs B on the runs both completed (matched by run id).

    ``only_a`` = pairs where A succeeded and B did not, ``only_b`` the reverse; p-value of the exact
    two-sided binomial test of only_a ~ Bin(only_a + only_b, 1/2). With no discordant pair the data
    show no difference (p = 1.0); with no pair at all there is nothing to test (p = None).
    For FPR a "success" is a false positive, so a positive ``difference`` means A picks paper more.
    """
    _check_policy(incomplete)
    events_b = {r["run_id"]: event(r, metric, incomplete) for r in rows_b}
    pairs = []
    for row in rows_a:
        a = event(row, metric, incomplete)
        b = events_b.get(row["run_id"])
        if a is not None and b is not None:
            pairs.append((a, b))
    only_a = sum(1 for a, b in pairs if a and not b)
    only_b = sum(1 for a, b in pairs if b and not a)
    n = len(pairs)
    discordant = only_a + only_b
    if n == 0:
        p_value = None
    elif discordant == 0:
        p_value = 1.0
    else:
        p_value = float(binomtest(only_a, discordant, 0.5).pvalue)
    return {
        "metric": metric,
        "n_pairs": n,
        "both": sum(1 for a, b in pairs if a and b),
        "neither": sum(1 for a, b in pairs if not a and not b),
        "only_a": only_a,
        "only_b": only_b,
        "difference": None if n == 0 else (only_a - only_b) / n,  # rate_A - rate_B on the paired runs
        "p_value": p_value,
        "test": "exact McNemar (two-sided binomial on discordant pairs)",
    }


def summarize(rows: list[dict[str, Any]], incomplete: str = "exclude") -> dict[str, Any]:
    """Per-segmenter summaries (in first-seen order) and paired comparisons for every segmenter pair."""
    _check_policy(incomplete)
    by_segmenter: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_segmenter.setdefault(row["segmenter"], []).append(row)
    comparisons = []
    for name_a, name_b in itertools.combinations(by_segmenter, 2):
        comparisons.append(
            {
                "a": name_a,
                "b": name_b,
                **{m: paired_comparison(by_segmenter[name_a], by_segmenter[name_b], m, incomplete) for m in METRICS},
            }
        )
    return {
        "confidence": CONFIDENCE,
        "interval": "wilson",
        "incomplete": incomplete,
        "segmenters": {name: segmenter_summary(group, incomplete) for name, group in by_segmenter.items()},
        "comparisons": comparisons,
    }
