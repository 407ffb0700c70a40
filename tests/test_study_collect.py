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


def test_chosen_gain_pairs_each_source_at_its_own_ratio(collect):
    cells = uneven_cells()
    cells += [cell("semanticgan", 2.5, s, 0.30) for s in range(3)]
    g = collect.chosen_gain(cells, "wastegan", 1.0, "semanticgan", 2.5, "test")
    # wastegan ratio 1 is base + 0.02 with bases 0.30, 0.32, 0.31; semanticgan 2.5 is 0.30 for every seed
    assert g["per_seed_points"] == pytest.approx([2.0, 4.0, 3.0])
    assert (g["ratio_a"], g["ratio_b"], g["ratios"]) == (1.0, 2.5, [1.0, 2.5])
    assert "at the ratios chosen on validation: wastegan 1, semanticgan 2.5" in collect.describe_gain(g, "x", 2.2)
    assert collect.chosen_gain(cells, "wastegan", 10.0, "real", 0.0, "test") is None


def test_chosen_ratios_come_from_the_selection(collect):
    selection = {"roles": {"no_aug": {"source": "real", "ratio": 0.0}, "wastegan": {"source": "wastegan", "ratio": 2.5},
                           "oracle": {"source": None, "ratio": None}}}
    assert collect.chosen_ratios(selection) == {"real": 0.0, "wastegan": 2.5}
    assert collect.chosen_ratios(None) == {"real": 0.0}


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
    assert role["ratio"] == 1.0 and role["trial_name"] == "wastegan_r1_s0"
    assert role["checkpoint"] == "/runs/wastegan/1/0/best.pt"
    # every seed's segmenter of the chosen ratio goes on the robot, named by its seed
    assert [(r["seed"], r["trial_name"], r["checkpoint"]) for r in role["seeds"]] == [
        (s, f"wastegan_r1_s{s}", f"/runs/wastegan/1/{s}/best.pt") for s in range(3)]
    assert [r["trial_name"] for r in selection["roles"]["oracle"]["seeds"]] == ["oracle"]
    assert selection["candidates"]["wastegan"]["5"]["competes"] is False
    assert selection["roles"]["no_aug"]["checkpoint"] == "/runs/real/0/0/best.pt"
    assert json.loads((work / "selection.json").read_text())["roles"]["wastegan"]["ratio"] == 1.0


def test_selection_of_some_roles_needs_only_their_cells(tmp_path, collect):
    """select --roles no_aug,oracle works while the GANs' cells are still training (none exist yet)."""
    work = tmp_path / "work"
    for c in uneven_cells():
        if c["source"] != "real":
            continue
        folder = work / "sweep" / "cells" / "m" / c["source"] / f"ratio_{c['ratio']:g}" / f"seed_{c['seed']}"
        folder.mkdir(parents=True)
        (folder / "test.json").write_text(json.dumps(c))
    (work / "study.json").write_text(json.dumps({"seeds": [0, 1, 2], "gans": ["wastegan"],
                                                 "ratios": [0.0, 1.0]}))
    with pytest.raises(SystemExit, match="no finished sweep cell"):
        collect.select(work)
    selection = collect.select(work, ["no_aug", "oracle"])
    assert sorted(selection["roles"]) == ["no_aug", "oracle"]
    assert [r["trial_name"] for r in selection["roles"]["no_aug"]["seeds"]] == ["no_aug_s0", "no_aug_s1", "no_aug_s2"]
    with pytest.raises(SystemExit, match="--roles"):
        collect.select(work, ["no_aug", "wastegan_r1"])


def trial_rate(k: int, n: int) -> dict:
    return {"k": k, "n": n, "value": k / n, "low": 0.0, "high": 1.0}


def trials_summary(counts: dict[str, tuple[int, int, int]], suffix: str = "") -> dict:
    """A `sim trials` summary: {segmenter: (A_C k, A_G k, FPR k)} out of 20 contaminant / 10 paper-only runs."""
    segs = {name + suffix: {"a_c": trial_rate(c, 20), "a_g": trial_rate(g, 20), "fpr": trial_rate(f, 10)}
            for name, (c, g, f) in counts.items()}
    names = list(segs)
    comps = [{"a": a, "b": b, **{m: {"p_value": 0.5} for m in ("a_c", "a_g", "fpr")}}
             for i, a in enumerate(names) for b in names[i + 1:]]
    return {"segmenters": segs, "comparisons": comps}


def seeded_selection() -> dict:
    def role(name: str, seeds=(0, 1, 2)) -> dict:
        runs = [{"seed": s, "trial_name": f"{name}_s{s}", "checkpoint": f"/{name}/{s}.pt"} for s in seeds]
        return {"trial_name": runs[0]["trial_name"], "checkpoint": runs[0]["checkpoint"], "seeds": runs}
    return {"roles": {"no_aug": role("no_aug"), "wastegan": role("wastegan_r1"),
                      "oracle": {"trial_name": "oracle", "checkpoint": "oracle",
                                 "seeds": [{"seed": None, "trial_name": "oracle", "checkpoint": "oracle"}]}}}


SEEDED_COUNTS = {"no_aug_s0": (4, 4, 9), "no_aug_s1": (6, 5, 8), "no_aug_s2": (5, 3, 10),
                 "wastegan_r1_s0": (8, 6, 5), "wastegan_r1_s1": (9, 7, 4), "wastegan_r1_s2": (10, 8, 6),
                 "oracle": (20, 15, 0)}


def test_robot_rates_pool_a_roles_seeds_and_pair_differences_by_seed(collect):
    summary = trials_summary(SEEDED_COUNTS)
    roles = collect.role_trials(summary, seeded_selection())
    assert list(roles) == ["no_aug", "wastegan", "oracle"]
    w = roles["wastegan"]
    assert w["seeds"] == [0, 1, 2] and w["per_seed"]["a_c"] == pytest.approx([0.40, 0.45, 0.50])
    assert (w["pooled"]["a_c"]["k"], w["pooled"]["a_c"]["n"]) == (27, 60)  # Wilson interval over all its runs
    assert w["pooled"]["a_c"]["low"] < 27 / 60 < w["pooled"]["a_c"]["high"]
    assert w["mean"]["a_c"] == pytest.approx(0.45) and w["std"]["a_c"] == pytest.approx(0.05)

    d = collect.role_difference(summary, roles, "wastegan", "no_aug", "a_c")
    assert d["per_seed_points"] == pytest.approx([20.0, 15.0, 25.0])  # seed s against seed s
    half = 4.302652729911275 * 5.0 / math.sqrt(3)
    assert d["ci95_points"] == pytest.approx([20.0 - half, 20.0 + half])
    assert collect.separated(d) and d["per_seed_mcnemar_p"] == [0.5, 0.5, 0.5]
    # FPR: 5/4/6 against 9/8/10 paper-only picks out of 10, lower for wasteGAN at every seed
    assert collect.role_difference(summary, roles, "wastegan", "no_aug", "fpr")["mean_points"] == pytest.approx(-40.0)
    # the oracle ran once: it is paired with each seed of the other role
    gap = collect.role_difference(summary, roles, "oracle", "wastegan", "a_g")
    assert gap["per_seed_points"] == pytest.approx([45.0, 40.0, 35.0])

    text = "\n".join(collect.describe_trials(roles, collect.role_comparisons(summary, roles)))
    assert "A_C (higher is better; best first; pooled over 3 segmenter seed(s)): wastegan 0.45, no_aug 0.25" in text
    assert "has the paper's ranking" in text
    assert "wastegan vs no_aug: A_C +20 pp (per seed +20, +15, +25" in text
    table = "\n".join(collect.table_i(roles, collect.role_comparisons(summary, roles)))
    assert "| wasteGAN (best ratio) | wastegan_r1_s0, wastegan_r1_s1, wastegan_r1_s2 | 0, 1, 2 | 0.45" in table
    assert "0.45 ± 0.05 / 0.35 ± 0.05 / 0.50 ± 0.10" in table
    assert "| wastegan − no_aug | A_C | +20.0, +15.0, +25.0 | +20.0 |" in table


def test_robot_differences_within_seed_noise_are_not_called(collect):
    counts = {**SEEDED_COUNTS, "wastegan_r1_s0": (3, 4, 9), "wastegan_r1_s1": (9, 5, 8), "wastegan_r1_s2": (5, 3, 10)}
    summary = trials_summary(counts)
    roles = collect.role_trials(summary, seeded_selection())
    d = collect.role_difference(summary, roles, "wastegan", "no_aug", "a_c")
    assert d["per_seed_points"] == pytest.approx([-5.0, 15.0, 0.0]) and not collect.separated(d)
    assert collect.difference_verdict(d) == "not distinguishable from seed-to-seed noise"
    text = "\n".join(collect.describe_trials(roles, collect.role_comparisons(summary, roles)))
    assert ("A_C (higher is better; best first; pooled over 3 segmenter seed(s)): wastegan 0.28, no_aug 0.25 — has "
            "the paper's order in its point estimates, but no pair differs by more than the seed noise") in text


def test_tuned_operating_points_table(collect):
    study = {"tuning": {"fpr_limit": 0.1, "seed": 1000, "trials": 12, "runs_per_trial": 12, "paper_only_runs": 10}}
    tunes = {"no_aug": {"best": {"params": {"threshold_complement": 0.05, "min_area_px": 40}}},
             "wastegan": {"best": None, "lowest_fpr": 0.3}}
    tuned = trials_summary({"no_aug_s0": (9, 8, 0), "no_aug_s1": (10, 9, 1), "no_aug_s2": (8, 8, 0)}, "_tuned")
    roles = collect.role_trials(tuned, seeded_selection(), "_tuned")
    assert roles["no_aug"]["trial_names"] == ["no_aug_s0_tuned", "no_aug_s1_tuned", "no_aug_s2_tuned"]
    text = "\n".join(collect.tuned_section(study, {"roles": roles, "comparisons": []}, tunes))
    assert "FPR <= 0.1 on the scenes of protocol seed 1000" in text
    assert "- no_aug: threshold_complement 0.05, min_area_px 40" in text
    assert "- wastegan: none met the FPR limit (lowest FPR 0.3)" in text
    assert "| no augmentation | no_aug_s0_tuned, no_aug_s1_tuned, no_aug_s2_tuned | 0, 1, 2 | 0.45 [" in text
    assert collect.tuned_section({}, {"roles": {}, "comparisons": []}, {}) == []


def test_paper_verdicts_read_our_interval_against_the_papers_value(collect):
    verdict = collect.paper_verdict
    assert verdict(4.0, 7.0, 5.8) == "reproduces"
    assert verdict(5.8, 7.0, 5.8) == verdict(1.0, 5.8, 5.8) == "reproduces"  # the ends belong to the interval
    assert verdict(-12.0, -9.0, -10.0) == "reproduces"  # a negative figure (an FPR difference)
    assert verdict(-1.0, 7.0, 5.8) == "cannot decide"
    assert verdict(0.0, 5.8, 5.8) == "cannot decide"  # holds both, each at an end
    assert verdict(-12.0, 0.0, -10.0) == "cannot decide"
    assert verdict(1.0, 3.0, 5.8) == "same direction, smaller"
    assert verdict(0.001, 5.79, 5.8) == "same direction, smaller"
    assert verdict(6.0, 9.0, 5.8) == "same direction, larger"
    assert verdict(-8.0, -2.0, -10.0) == "same direction, smaller"
    assert verdict(-40.0, -40.0, -10.0) == "same direction, larger"  # a zero-width interval (equal seeds)
    assert verdict(-1.0, 3.0, 5.8) == "contradicts"  # excludes the paper's value and holds 0
    assert verdict(0.0, 3.0, 5.8) == "contradicts"  # 0 at an end is held
    assert verdict(-5.0, -1.0, 5.8) == "contradicts"  # the opposite sign
    assert verdict(2.0, 4.0, -10.0) == "contradicts"


def sweep_cell(source: str, ratio: float, seed: int, miou: float) -> dict:
    """A sweep cell's test.json as the report reads it (model, per-class IoU)."""
    c = cell(source, ratio, seed, miou)
    return {**c, "model": "m", "metrics": {"test": {"miou": miou, "iou": {}}}}


def test_paper_table_lists_every_measured_figure_with_its_verdict(tmp_path, collect):
    work, docs = tmp_path / "work", tmp_path / "docs"
    # wasteGAN − real at three seeds (+3 points each); semanticGAN only at seed 0, so its comparison has no interval
    cells = [sweep_cell(c["source"], c["ratio"], c["seed"], c["metrics"]["test"]["miou"]) for c in uneven_cells()]
    cells.append(sweep_cell("semanticgan", 1.0, 0, 0.31))
    for c in cells:
        folder = work / "sweep" / "cells" / "m" / c["source"] / f"ratio_{c['ratio']:g}" / f"seed_{c['seed']}"
        folder.mkdir(parents=True)
        (folder / "test.json").write_text(json.dumps(c))
    study = {"command": "reproduce.sh", "synthetic_pairs": 10, "gans": ["wastegan", "semanticgan"],
             "ratios": [0.0, 1.0, 2.5, 5.0], "seeds": [0, 1, 2], "seg_scale": 32, "crop": 32, "gan_steps": 10,
             "gan_batch": 8, "frames": {"plant_train": 6}, "seg_preset": "tiny", "seg_epochs": 1, "trial_runs": 20,
             "paper_only_runs": 10, "scale": "quick",
             "tuning": {"fpr_limit": 0.1, "seed": 1000, "trials": 2, "runs_per_trial": 4, "paper_only_runs": 2}}
    (work / "study.json").write_text(json.dumps(study))
    (work / "data").mkdir()  # nothing rendered: the bulk record counts no frames
    selection = {**seeded_selection(), "rule": "by validation mIoU"}
    selection["roles"]["wastegan"].update(source="wastegan", ratio=1.0, val_miou_mean=0.5)
    (work / "selection.json").write_text(json.dumps(selection))
    # robot trials of no_aug and wasteGAN only (semanticGAN's role never ran), at both operating points
    for folder, suffix in (("trials", ""), ("trials_tuned", "_tuned")):
        (work / folder).mkdir()
        (work / folder / "summary.json").write_text(json.dumps(trials_summary(SEEDED_COUNTS, suffix)))

    # a part of the run was carried to a machine that rendered the frames with other bytes (carry.py --allow-drift)
    real_seed_0 = work / "sweep" / "cells" / "m" / "real" / "ratio_0" / "seed_0"
    real_test = json.loads((real_seed_0 / "test.json").read_text())
    real_test["metrics"]["test"]["iou"] = {"background": 0.9, "metal": 0.2}
    (real_seed_0 / "test.json").write_text(json.dumps(real_test))
    (work / "data_drift.jsonl").write_text(json.dumps(
        {"recorded": "2026-01-02T00:00:00+00:00", "host": "h", "cpu": "CPU X", "splits": {
            "data/plant/test": {"expected": {"files": 2, "sha256": "a"},
                                "rendered": {"files": 2, "sha256": "b"}}}}) + "\n")
    (work / "drift_check").mkdir()
    (work / "drift_check" / "metrics.json").write_text(json.dumps({
        "checkpoint": str(real_seed_0 / "best.pt"), "miou": real_test["metrics"]["test"]["miou"] + 0.0005,
        "iou": {"background": 0.901, "metal": 0.2}}))

    result = collect.report(work, docs)
    drift = result["data"]["drift"]
    assert drift["records"] == [{"recorded": "2026-01-02T00:00:00+00:00", "cpu": "CPU X",
                                 "splits": ["data/plant/test"]}]
    assert drift["check"]["delta_points"] == pytest.approx(0.05)
    assert drift["check"]["iou_delta_points"] == pytest.approx({"background": 0.1, "metal": 0.0})
    assert "on CPU X (data/plant/test)" in (docs / "RESULTS.md").read_text()
    assert "(+0.05 points; per class background +0.10, metal +0.00)" in (docs / "RESULTS.md").read_text()
    rows = json.loads((docs / "results.json").read_text())["paper_vs_ours"]
    assert rows == result["paper_vs_ours"]
    by = {(r["figure"], r["where"]): r for r in rows}
    # two mIoU gains, averaged over ratios and at the chosen ratios; Table I's 3 pairs × 3 rates at two points
    assert len(by) == len(rows) == 2 * 2 + 2 * 9

    gain = by[("mIoU gain, wastegan − real", "plant test, mean over ratios")]
    assert (gain["paper"], gain["n_seeds"], gain["verdict"]) == (5.8, 3, "same direction, smaller")
    assert gain["mean"] == pytest.approx(3.0) and gain["ci95"] == pytest.approx([3.0, 3.0])
    chosen = by[("mIoU gain, wastegan − real", "plant test, ratios chosen on validation")]
    assert chosen["mean"] == pytest.approx(2.0) and chosen["n_seeds"] == 3  # ratio 1 only: base + 0.02 per seed
    assert chosen["verdict"] == "same direction, smaller"
    one_seed = by[("mIoU gain, wastegan − semanticgan", "plant test, mean over ratios")]
    assert (one_seed["n_seeds"], one_seed["ci95"]) == (1, None)
    assert one_seed["verdict"] == "not measured (one seed, no interval)"

    # the paper's differences of its Table I rates, in percentage points
    a_c = by[("A_C, wastegan − no_aug", "default operating point")]
    assert (a_c["paper"], a_c["paper_note"], a_c["verdict"]) == (1.0, None, "same direction, larger")
    assert a_c["mean"] == pytest.approx(20.0) and a_c["n_seeds"] == 3  # per seed +20, +15, +25
    a_g = by[("A_G, wastegan − no_aug", "default operating point")]
    assert (a_g["paper"], a_g["verdict"]) == (6.0, "cannot decide")  # per seed +10, +10, +25
    fpr = by[("FPR, wastegan − no_aug", "default operating point")]
    assert (fpr["paper"], fpr["verdict"]) == (-10.0, "same direction, larger")  # −40 at every seed
    for where in ("default operating point", "tuned operating point"):
        for pair in ("wastegan − semanticgan", "semanticgan − no_aug"):
            for label in ("A_C", "A_G", "FPR"):
                row = by[(f"{label}, {pair}", where)]
                assert (row["verdict"], row["mean"], row["n_seeds"]) == ("not measured", None, 0)
    assert by[("FPR, semanticgan − no_aug", "default operating point")]["paper"] == 40.0
    tuned = by[("A_C, wastegan − no_aug", "tuned operating point")]
    assert tuned["paper"] == 1.0 and tuned["paper_note"] == collect.TUNED_PAPER_NOTE
    assert tuned["verdict"] == "same direction, larger"

    text = (docs / "RESULTS.md").read_text()
    section = text.split("## The paper's figures beside ours", 1)[1].split("\n## ", 1)[0]
    assert "| mIoU gain, wastegan − real | plant test, mean over ratios | +5.8 mIoU points | +3.0 [+3.0, +3.0] | 3 | " \
           "same direction, smaller |" in section
    assert "| mIoU gain, wastegan − semanticgan | plant test, mean over ratios | +2.2 mIoU points | " in section
    assert "| 1 | not measured (one seed, no interval) |" in section
    assert "| FPR, wastegan − no_aug | default operating point | -10.0 pp | -40.0 [-40.0, -40.0] | 3 | " \
           "same direction, larger |" in section
    note = collect.TUNED_PAPER_NOTE
    assert f"| A_C, wastegan − no_aug | tuned operating point | +1.0 pp ({note}) | +20.0 [" in section
    assert "| A_G, semanticgan − no_aug | default operating point | -11.0 pp | n/a | 0 | not measured |" in section
    assert sum(line.startswith("| ") for line in section.splitlines()) == 1 + len(rows)  # the header, then the rows


def test_gan_section_shows_the_pairs_used_their_weights_curves_and_pair_consistency(tmp_path, collect):
    """Each GAN's row carries its KID and pair consistency; its figures are the pairs the segmenters trained
    on (zoomed for small patches), its training curves and its last sample grid."""
    import numpy as np
    from PIL import Image

    work, figures = tmp_path / "work", tmp_path / "figures"
    synthetic = work / "synthetic" / "semanticgan"
    for sub in ("train/data", "train/sem_seg"):
        (synthetic / sub).mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(3):
        Image.fromarray(rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)).save(synthetic / f"train/data/{i:06d}.png")
        Image.fromarray(rng.integers(0, 5, (16, 16), dtype=np.uint8)).save(synthetic / f"train/sem_seg/{i:06d}.png")
    (synthetic / "meta.json").write_text(json.dumps({"generation": {"generator": "raw"}}))
    run = work / "gan" / "semanticgan"
    (run / "samples").mkdir(parents=True)
    Image.new("RGB", (8, 8)).save(run / "samples" / "step_000040.png")
    Image.new("RGB", (8, 8)).save(run / "training.png")
    (run / "summary.json").write_text(json.dumps({"steps": 40, "seconds_per_step": 0.5, "train_seconds": 20.0}))
    (work / "quality").mkdir()
    (work / "quality" / "semanticgan.json").write_text(json.dumps({
        "kid": 0.03, "kid_std": 0.01, "pair_consistency": {"pair_consistency_miou": 0.22, "real_patch_miou": 0.57},
        "features": {"network": "encoder"}, "scale": 16, "crop": 16, "n_subsets": 10, "subset_size": 3,
        "definition": "KID"}))
    study = {"gans": ["semanticgan"]}
    section = collect.gan_section(work, study, {}, figures, collect.bulk_record(work, study))
    row = section["rows"][0]
    assert (row["pair_consistency"], row["real_patch_miou"], row["pairs_generator"]) == (0.22, 0.57, "raw")
    assert row["sample_grid_step"] == 40 and row["training_curves"] == "figures/gan_semanticgan_training.png"
    grid = np.asarray(Image.open(figures / "gan_semanticgan_pairs.png"))
    zoom = 1024 // (3 * 16)
    assert grid.shape == (2 * 16 * zoom, 3 * 16 * zoom, 3)  # three pairs in a row, each image above its mask
    assert (figures / "gan_semanticgan_training.png").is_file()


def test_a_trimmed_pack_gives_the_same_report_without_frames_sets_or_weights(tmp_path, collect):
    """Once the report has run on a WORK with its bulk, the record it keeps (bulk_record.json, the pair grids)
    lets `carry.py trim` remove the frames, synthetic sets, weights and trial folders and the report come out
    the same; a WORK with neither bulk nor record is refused by name."""
    from conftest import make_toy_dataset

    carry = load_study_script("carry")
    work = tmp_path / "work"
    make_toy_dataset(work / "data" / "plant", splits=(("train", 3), ("val", 1), ("test", 2)), size=(16, 16))
    make_toy_dataset(work / "synthetic" / "wastegan", splits=(("train", 4),), seed=1, size=(16, 16))
    study = {"command": "WORK=work reproduce.sh", "synthetic_pairs": 4, "gans": ["wastegan"], "ratios": [0.0],
             "seeds": [0], "seg_scale": 16, "crop": 16, "gan_steps": 2, "gan_batch": 2, "frames": {"plant_train": 3},
             "seg_preset": "tiny", "seg_epochs": 1, "trial_runs": 2, "paper_only_runs": 1, "scale": "quick"}
    (work / "study.json").write_text(json.dumps(study))
    (work / "timings.jsonl").write_text(
        '{"stage": "render", "seconds": 1.0, "finished": "2026-01-01T00:00:00+00:00"}\n')
    (work / "gan" / "wastegan").mkdir(parents=True)
    (work / "gan" / "wastegan" / "sampler.pt").write_bytes(b"weights")
    (work / "trials" / "trials" / "run_0").mkdir(parents=True)
    (work / "trials" / "trials" / "run_0" / "record.json").write_text("{}")
    first = collect.report(work, tmp_path / "docs_full")
    assert first["data"]["frames"]["plant train"] == 3 and "wastegan" in first["data"]["class_frequencies"]

    pack = tmp_path / "pack"
    carry.save(work, pack, [])
    carry.trim(pack)
    left = {str(p.relative_to(pack)) for p in pack.rglob("*") if p.is_file()}
    assert not any(name.startswith(("data/", "synthetic/", "trials/trials")) or name.endswith(".pt")
                   for name in left)
    assert "bulk_figures/gan_wastegan_pairs.png" in left
    again = collect.report(pack, tmp_path / "docs_trimmed")
    full = (tmp_path / "docs_full" / "RESULTS.md").read_text().replace(str(work), "W")
    assert (tmp_path / "docs_trimmed" / "RESULTS.md").read_text().replace(str(pack), "W") == full
    assert again["data"] == first["data"]
    assert (tmp_path / "docs_trimmed" / "figures" / "gan_wastegan_pairs.png").read_bytes() == \
        (tmp_path / "docs_full" / "figures" / "gan_wastegan_pairs.png").read_bytes()

    (pack / collect.BULK_RECORD).unlink()
    with pytest.raises(SystemExit, match="neither data/ nor bulk_record.json"):
        collect.report(pack, tmp_path / "docs_none")
