"""Protocol run list and the A_C / A_G / FPR metrics on hand-made trial records."""

from __future__ import annotations

import json
import math

import pytest
from scipy.stats import binomtest

from drake_systems.trials.metrics import paired_comparison, rate, segmenter_summary, summarize, wilson_rate
from drake_systems.trials.protocol import build_protocol
from drake_systems.trials.results import make_row


def rows_for(name, outcomes, paper=()):
    """outcomes: list of (class, recognized, grasped) for contaminant runs; paper: list of picked."""
    protocol = build_protocol(len(outcomes), len(paper))
    rows = []
    for run, (cls, rec, grasp) in zip(protocol[: len(outcomes)], outcomes, strict=True):
        assert run.contaminant_class == cls
        rows.append(make_row(name, run, "ok", recognized=rec, grasp_success=grasp, picked=True,
                             failure_reason=None if grasp else "dropped"))
    for run, picked in zip(protocol[len(outcomes):], paper, strict=True):
        rows.append(make_row(name, run, "ok", picked=picked, failure_reason=None if picked else "no contaminant"))
    return rows


def test_protocol_counts_classes_and_seeds():
    protocol = build_protocol(58, 10, seed=3)
    contaminant = [r for r in protocol if not r.paper_only]
    paper = [r for r in protocol if r.paper_only]
    assert len(contaminant) == 58 and len(paper) == 10
    assert [r.contaminant_class for r in contaminant[:8]] == [1, 2, 3, 4, 1, 2, 3, 4]
    assert all(r.contaminant_class is None for r in paper)
    seeds = [r.scene_seed for r in protocol]
    assert len(set(seeds)) == len(seeds)
    assert len({r.run_id for r in protocol}) == len(protocol)
    # prefix-stable: a longer protocol keeps every earlier run unchanged
    longer = build_protocol(60, 12, seed=3)
    assert set(protocol) <= set(longer)
    # a different protocol seed gives different scenes
    assert not {r.scene_seed for r in build_protocol(58, 10, seed=4)} & set(seeds)
    with pytest.raises(ValueError, match="runs"):
        build_protocol(-1, 10)


def test_wilson_interval_matches_formula_and_handles_zero():
    r = wilson_rate(7, 10)
    z = 1.959963984540054
    p, n = 0.7, 10
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert r.value == pytest.approx(0.7)
    assert r.low == pytest.approx(centre - half, abs=1e-9) and r.high == pytest.approx(centre + half, abs=1e-9)
    empty = wilson_rate(0, 0)
    assert (empty.k, empty.n, empty.value, empty.low, empty.high) == (0, 0, None, None, None)
    assert wilson_rate(0, 5).low == 0.0 and wilson_rate(5, 5).high == pytest.approx(1.0)
    with pytest.raises(ValueError):
        wilson_rate(3, 2)


def test_a_c_a_g_fpr_per_class_and_reasons():
    rows = rows_for(
        "seg",
        [(1, True, True), (2, True, False), (3, False, False), (4, True, True), (1, False, False)],
        paper=[True, False, False, False],
    )
    s = segmenter_summary(rows)
    assert (s["a_c"]["k"], s["a_c"]["n"]) == (3, 5)
    assert (s["a_g"]["k"], s["a_g"]["n"]) == (2, 5)
    assert (s["fpr"]["k"], s["fpr"]["n"]) == (1, 4)
    assert s["per_class"]["rigid_plastic"]["a_c"]["k"] == 1 and s["per_class"]["rigid_plastic"]["a_c"]["n"] == 2
    assert s["per_class"]["metal"]["a_g"]["value"] == 0.0
    assert s["failure_reasons"] == {"dropped": 3}
    assert s["paper_only_outcomes"] == {"picked, nothing lifted": 1, "no pick": 3}
    assert s["n_runs"] == 9 and s["n_ok"] == 9


def test_zero_division_is_explicit():
    only_paper = rows_for("seg", [], paper=[False, False])
    s = segmenter_summary(only_paper)
    assert s["a_c"] == {"k": 0, "n": 0, "value": None, "low": None, "high": None}
    assert s["per_class"]["cardboard"]["a_g"]["value"] is None
    assert s["fpr"]["value"] == 0.0
    only_contaminant = rows_for("seg", [(1, True, True)])
    assert segmenter_summary(only_contaminant)["fpr"]["n"] == 0
    assert segmenter_summary([])["a_g"]["value"] is None
    comparison = paired_comparison(only_paper, only_contaminant, "a_g")
    assert comparison["n_pairs"] == 0 and comparison["p_value"] is None and comparison["difference"] is None


def test_incomplete_rows_excluded_or_counted_as_failures():
    protocol = build_protocol(2, 1)
    rows = [
        make_row("s", protocol[0], "ok", recognized=True, grasp_success=True, picked=True),
        make_row("s", protocol[1], "timeout", failure_reason="timeout"),
        make_row("s", protocol[2], "error", failure_reason="error: RuntimeError"),
    ]
    excluded = segmenter_summary(rows)
    assert (excluded["a_g"]["k"], excluded["a_g"]["n"]) == (1, 1)
    assert excluded["fpr"]["n"] == 0
    assert (excluded["n_timeout"], excluded["n_error"]) == (1, 1)
    assert excluded["failure_reasons"] == {"trial timeout": 1}
    failed = segmenter_summary(rows, incomplete="fail")
    assert (failed["a_g"]["k"], failed["a_g"]["n"]) == (1, 2)
    assert (failed["fpr"]["k"], failed["fpr"]["n"]) == (1, 1)
    with pytest.raises(ValueError, match="incomplete"):
        rate(rows, "a_g", incomplete="ignore")


def test_paired_comparison_is_exact_mcnemar():
    # A succeeds on runs 0..7, B on runs 6..9: discordant only_a = 6, only_b = 2.
    a = rows_for("a", [(1 + i % 4, i < 8, i < 8) for i in range(10)])
    b = rows_for("b", [(1 + i % 4, i >= 6, i >= 6) for i in range(10)])
    c = paired_comparison(a, b, "a_g")
    assert (c["n_pairs"], c["both"], c["only_a"], c["only_b"], c["neither"]) == (10, 2, 6, 2, 0)
    assert c["p_value"] == pytest.approx(binomtest(6, 8, 0.5).pvalue)
    assert c["difference"] == pytest.approx(0.4)
    same = paired_comparison(a, a, "a_c")
    assert same["p_value"] == 1.0 and same["only_a"] == same["only_b"] == 0
    # pairs are matched by run id, not by position
    c_shuffled = paired_comparison(a, list(reversed(b)), "a_g")
    assert c_shuffled["p_value"] == c["p_value"]
    summary = summarize(a + b)
    assert list(summary["segmenters"]) == ["a", "b"]
    assert summary["comparisons"][0]["a_g"]["only_a"] == 6


def test_failure_reasons_are_counted_by_category_with_real_details():
    from drake_systems.trials.report import summary_markdown

    protocol = build_protocol(3, 2)
    rows = [
        make_row("s", protocol[0], "ok", recognized=True, grasp_success=False, picked=True,
                 failure_category="no seal", failure_detail="seal quality 0.31 < threshold 0.5 after pressing 4.0 mm",
                 failure_reason="no seal: seal quality 0.31 < threshold 0.5 after pressing 4.0 mm"),
        make_row("s", protocol[1], "ok", recognized=False, grasp_success=False, picked=False,
                 failure_category="target too small", failure_detail="1 component(s) too small for the cup"),
        make_row("s", protocol[2], "error", failure_reason="error (RuntimeError)",
                 error="Traceback ...\nRuntimeError: IK model: bad box"),
        make_row("s", protocol[3], "ok", picked=True, lifted=True, failure_category="false positive",
                 failure_detail="grasp at pixel (10, 12) predicted metal on object 3; object 3 lifted"),
        make_row("s", protocol[4], "ok", picked=True, lifted=False, failure_category="false positive",
                 failure_detail="grasp at pixel (40, 2) predicted metal on object 1; nothing lifted",
                 settle_retries=1),
    ]
    s = segmenter_summary(rows)
    assert s["failure_reasons"] == {"no seal": 1, "target too small": 1, "trial error": 1}
    assert s["failure_examples"]["no seal"] == ["c000: seal quality 0.31 < threshold 0.5 after pressing 4.0 mm"]
    assert s["failure_examples"]["trial error"] == ["c002: RuntimeError: IK model: bad box"]
    # FPR both ways: two picks attempted on two paper-only runs, one of them lifted paper
    assert (s["fpr"]["k"], s["fpr"]["n"]) == (2, 2)
    assert (s["fpr_lifted"]["k"], s["fpr_lifted"]["n"]) == (1, 2)
    assert s["paper_only_outcomes"] == {"picked, paper lifted": 1, "picked, nothing lifted": 1}
    assert s["n_settle_retried"] == 1
    text = summary_markdown(summarize(rows))
    assert "seal quality 0.31 < threshold 0.5" in text and "#" not in text.split("## Failure categories")[1]
    assert "FPR_lifted" in text and "50.0%" in text
    assert "scenes settled longer before the robot looked: 1 of 5" in text


def test_report_files_from_hand_made_records(tmp_path):
    from drake_systems.trials.report import write_report

    rows = rows_for("a", [(1, True, True), (2, False, False)], paper=[False]) + rows_for(
        "b", [(1, True, False), (2, True, True)], paper=[True])
    summary = write_report(rows, tmp_path, incomplete="fail")
    md = (tmp_path / "summary.md").read_text()
    assert "| a | 50.0% [9.5, 90.5] (1/2) |" in md and "count as failures" in md
    assert "a vs b" in md
    assert (tmp_path / "bars.png").stat().st_size > 0
    assert summary["files"]["montages"] == {}  # no thumbnails in hand-made rows
    assert json.loads((tmp_path / "summary.json").read_text())["segmenters"]["b"]["fpr"]["k"] == 1


def test_picks_per_minute_of_simulated_time_and_cycle_time():
    """Two successes in 3 minutes of simulated attempts (a failure and a paper run included) -> 0.67 picks a
    minute; the cycle is the median first-image-to-release time of the successes."""
    rows = rows_for("s", [(1, True, True), (2, True, True), (3, True, False)], paper=[False])
    for row, (sim, cycle) in zip(rows, [(40.0, 12.0), (50.0, 14.0), (60.0, None), (30.0, None)]):
        row["timings"] = {"sim_time": sim, "cycle_sim_time": cycle}
    summary = segmenter_summary(rows)
    assert summary["picks_per_minute"] == pytest.approx(2 / 3.0)
    assert summary["median_cycle_s"] == pytest.approx(13.0) and summary["n_cycles"] == 2
    assert segmenter_summary(rows_for("s", [(1, True, True)]))["picks_per_minute"] is None  # no timings


def test_a_row_carries_every_field_of_the_trial_record_and_the_report_its_paper_share(tmp_path):
    """The record's fields are declared once (drake_systems.record): a row has them all, filled from a
    trial or None before it ran, and the scenes' paper share reaches summary.json and summary.md."""
    import dataclasses

    from drake_systems.record import ROW_FIELDS, RUN_OWNED, TrialRecord, row_fields
    from drake_systems.trials.report import write_report

    declared = {f.name for f in dataclasses.fields(TrialRecord)}
    run = build_protocol(1, 0)[0]
    assert set(ROW_FIELDS) == declared - set(RUN_OWNED) and set(ROW_FIELDS) <= set(make_row("s", run, "error"))
    record = TrialRecord(seed=3, contaminant_class=1, paper_only=False, scene=[], target_class=1, grasp=None,
                         picked=False, predicted_class=None, grasp_object=None, grasp_object_class=None,
                         recognized=False, grasp_success=False, held_object=None, failure_reason=None,
                         final_phase="DONE", timings={"sim_time": 3.0}, paper_share=0.8)
    rows = [make_row("s", run, "ok", **row_fields(record))]
    rows += [make_row("s", r, "ok", **{**row_fields(record), "paper_share": share})
             for r, share in zip(build_protocol(3, 0)[1:], (0.7, 0.9))]
    summary = write_report(rows, tmp_path)
    assert summary["segmenters"]["s"]["paper_share"] == pytest.approx({"median": 0.8, "p10": 0.72, "min": 0.7,
                                                                       "n": 3})
    assert "share of the pixels inside the bin that are paper" in (tmp_path / "summary.md").read_text()
