"""The study collector's statistics: paired gains over an uneven sweep, and the no-test-peeking selection."""

from __future__ import annotations

import json
import math

import pytest
from conftest import load_study_script


@pytest.fixture(scope="module")
def collect():
    return load_study_script("collect_results")


def cell(source: str, ratio: float, seed: int, miou: float, val: float | None = None) -> dict:
    return {"source": source, "ratio": ratio, "seed": seed, "val_miou": miou if val is None else val,
            "run": f"/runs/{source}/{ratio:g}/{seed}", "metrics": {"test": {"miou": miou}}}


def uneven_cells() -> list[dict]:
    """Three seeds at ratios 0, 1, 2.5; ratio 5 at seed 0 only, with a large value that must not leak in."""
    cells = []
    for seed, base in enumerate((0.30, 0.32, 0.31)):
        cells.append(cell("real", 0.0, seed, base))
        cells.append(cell("wastegan", 1.0, seed, base + 0.02))
        cells.append(cell("wastegan", 2.5, seed, base + 0.04))
    cells.append(cell("wastegan", 5.0, 0, 0.90))
    return cells


def test_paired_gain_averages_only_ratios_every_seed_has(collect):
    g = collect.paired_gain(uneven_cells(), "wastegan", "real", [0.0, 1.0, 2.5, 5.0], "test")
    assert g["seeds"] == [0, 1, 2]
    assert g["ratios"] == [1.0, 2.5]
    assert g["per_seed_points"] == pytest.approx([3.0, 3.0, 3.0])
    assert g["mean_points"] == pytest.approx(3.0)
    assert g["ci95_points"] == pytest.approx([3.0, 3.0])  # identical per-seed gains: zero-width interval


def test_paired_gain_interval_from_seed_spread(collect):
    cells = [cell("real", 0.0, s, 0.30) for s in range(3)]
    cells += [cell("wastegan", 1.0, s, 0.30 + d) for s, d in enumerate((0.01, 0.03, 0.05))]
    g = collect.paired_gain(cells, "wastegan", "real", [0.0, 1.0], "test")
    assert g["mean_points"] == pytest.approx(3.0)
    half = 4.302652729911275 * 2.0 / math.sqrt(3)  # t_{0.975, 2} * sample std / sqrt(n)
    assert g["ci95_points"] == pytest.approx([3.0 - half, 3.0 + half])


def test_paired_gain_one_seed_has_no_interval(collect):
    cells = [cell("real", 0.0, 0, 0.3), cell("wastegan", 1.0, 0, 0.25)]
    g = collect.paired_gain(cells, "wastegan", "real", [0.0, 1.0], "test")
    assert g["mean_points"] == pytest.approx(-5.0) and g["ci95_points"] is None
    assert "cannot be told" in collect.describe_gain(g, "x", 5.8)


def test_selection_uses_validation_and_only_fully_seeded_ratios(tmp_path, collect):
    work = tmp_path / "work"
    cells = uneven_cells()
    # On the test split ratio 1 is worse than 2.5, but validation prefers ratio 1; ratio 5 (one seed) has the
    # best validation mIoU and must not compete.
    for c in cells:
        if c["source"] == "wastegan":
            c["val_miou"] = {1.0: 0.5, 2.5: 0.4, 5.0: 0.99}[c["ratio"]]
        folder = work / "sweep" / "cells" / "m" / c["source"] / f"ratio_{c['ratio']:g}" / f"seed_{c['seed']}"
        folder.mkdir(parents=True)
        (folder / "test.json").write_text(json.dumps(c))
    (work / "study.json").write_text(json.dumps({"seeds": [0, 1, 2], "gans": ["wastegan"],
                                                 "ratios": [0.0, 1.0, 2.5, 5.0]}))
    selection = collect.select(work)
    role = selection["roles"]["wastegan"]
    assert role["ratio"] == 1.0 and role["trial_name"] == "wastegan_r1"
    assert role["checkpoint"] == "/runs/wastegan/1/0/best.pt"
    assert selection["candidates"]["wastegan"]["5"]["competes"] is False
    assert selection["roles"]["no_aug"]["checkpoint"] == "/runs/real/0/0/best.pt"
    assert json.loads((work / "selection.json").read_text())["roles"]["wastegan"]["ratio"] == 1.0


def test_tuned_operating_points_table(collect):
    study = {"tuning": {"fpr_limit": 0.1, "seed": 1000, "trials": 12, "runs_per_trial": 12, "paper_only_runs": 10}}
    rate = {"k": 9, "n": 12, "value": 0.75, "low": 0.47, "high": 0.91}
    tuned = {"segmenters": {"no_aug_tuned": {"a_c": rate, "a_g": rate, "fpr": {**rate, "k": 0, "value": 0.0}}}}
    tunes = {"no_aug": {"best": {"params": {"threshold_complement": 0.05, "min_area_px": 40}}},
             "wastegan": {"best": None, "lowest_fpr": 0.3}}
    text = "\n".join(collect.tuned_section(study, tuned, tunes))
    assert "FPR <= 0.1 on the scenes of protocol seed 1000" in text
    assert "| no_aug | threshold_complement 0.05, min_area_px 40 |" in text
    assert "| wastegan | none met the FPR limit (lowest FPR 0.3)" in text
    assert collect.tuned_section({}, None, {}) == []
