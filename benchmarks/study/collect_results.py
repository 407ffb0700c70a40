"""Collect the outputs of benchmarks/study/reproduce.sh into RESULTS.md, results.json and figures/.

    collect_results.py select --work WORK [--roles R,..] -> WORK/selection.json (segmenters for the robot trials)
    collect_results.py report --work WORK --docs DOCS  -> DOCS/RESULTS.md, DOCS/results.json, DOCS/figures/

Selection rule (fixed before any test number is looked at): for each of wasteGAN and semanticGAN, among
the ratios > 0 run at the most seeds, the one with the highest mean VALIDATION mIoU over seeds (ties: the
smaller ratio); the robot trials use that ratio's checkpoint of every seed (the first seed's is tuned and
shipped), and no-aug is the real-only cells. Every sentence of the findings section is derived from the
measured numbers. Differences in mIoU are paired by seed (each seed's augmented cells against the same
seed's real-only cell), and so are differences in the robot's rates (each seed's segmenters ran the same
scenes); either is called distinguishable from noise only when the 95% t-interval over seeds excludes zero.
The section "The paper's figures beside ours" reads the same intervals against the paper's values (paper_verdict).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as scipy_stats

from drake_systems.trials.metrics import wilson_rate
from wastegan.atomic import copy_file, write_json, write_png, write_text
from wastegan.classes import CLASS_NAMES
from wastegan.data.layout import DatasetError, list_frames, read_image, read_mask
from wastegan.data.stats import class_frequencies, plot_class_frequencies
from wastegan.seg.sweep import PRIMARY_TEST, REAL_ONLY, aggregate, plot_miou_vs_ratio

# The paper's own numbers (Bacchin et al., WasteGAN): mean mIoU gains and Table I.
PAPER_MIOU_GAIN_VS_REAL = 5.8          # mIoU points, wasteGAN-augmented vs real-only, on average
PAPER_MIOU_GAIN_VS_SEMANTICGAN = 2.2   # mIoU points, wasteGAN vs semanticGAN augmentation, on average
PAPER_TABLE_I = {"no_aug": {"a_c": 0.44, "a_g": 0.29, "fpr": 0.3},
                 "semanticgan": {"a_c": 0.32, "a_g": 0.18, "fpr": 0.7},
                 "wastegan": {"a_c": 0.45, "a_g": 0.35, "fpr": 0.2}}
PAPER_MIOU_GAINS = {("wastegan", REAL_ONLY): PAPER_MIOU_GAIN_VS_REAL,  # (A, B) of paired_gain -> the paper's A − B
                    ("wastegan", "semanticgan"): PAPER_MIOU_GAIN_VS_SEMANTICGAN}
# The headline mIoU comparisons (A, B): averaged over ratios, and between the robot's segmenters (each source at
# its validation-chosen ratio).
HEADLINE_PAIRS = (("wastegan", REAL_ONLY), ("semanticgan", REAL_ONLY), ("wastegan", "semanticgan"))
ROLE_LABELS = {"no_aug": "no augmentation", "wastegan": "wasteGAN (best ratio)",
               "semanticgan": "semanticGAN (best ratio)", "oracle": "oracle (ground-truth masks)"}
METRIC_LABELS = {"a_c": "A_C", "a_g": "A_G", "fpr": "FPR"}
ALPHA = 0.05


# --- reading the sweep --------------------------------------------------------------------------------

def load_cells(sweep: Path) -> list[dict[str, Any]]:
    """Every finished sweep cell (its test.json), whichever sweep invocation produced it."""
    return [json.loads(p.read_text()) for p in sorted(sweep.glob("cells/*/*/ratio_*/seed_*/test.json"))]


def seed_values(cells: list[dict], source: str, ratio: float, key) -> dict[int, float]:
    """{seed: value} of the cells of one (source, ratio); ``key(cell)`` picks the value (None = skip)."""
    out = {}
    for c in cells:
        if c["source"] == source and math.isclose(c["ratio"], ratio):
            v = key(c)
            if v is not None:
                out[c["seed"]] = float(v)
    return out


def test_miou(test: str):
    return lambda c: (c["metrics"].get(test) or {}).get("miou")


def val_miou(c: dict) -> float | None:
    return c.get("val_miou")


def seed_differences(cells: list[dict], a: str, ratio_a: float, b: str, ratio_b: float,
                     test: str) -> dict[int, float]:
    """mIoU(a, ratio_a) − mIoU(b, ratio_b) in mIoU points (× 100), per seed that has both cells."""
    va = seed_values(cells, a, ratio_a, test_miou(test))
    vb = seed_values(cells, b, ratio_b, test_miou(test))
    return {seed: 100.0 * (va[seed] - vb[seed]) for seed in sorted(va.keys() & vb.keys())}


def gain_record(a: str, b: str, test: str, per_seed: dict[int, float], ratios: list[float],
                **extra: Any) -> dict[str, Any]:
    """A paired comparison's entry: per-seed values in points, their mean and 95% t-interval over seeds."""
    values = [per_seed[seed] for seed in sorted(per_seed)]
    spread = seed_interval(values)
    return {"a": a, "b": b, "test": test, "mean_points": spread["mean"], "seeds": sorted(per_seed),
            "n_seeds": spread["n"], "ratios": ratios, "per_seed_points": values, "std_points": spread["std"],
            "ci95_points": spread["ci95"], "p_value": spread["p_value"], **extra}


def paired_gain(cells: list[dict], a: str, b: str, ratios: list[float], test: str) -> dict[str, Any] | None:
    """Mean over ratios > 0 of mIoU(a, r) − mIoU(b, r), computed per seed, then mean ± 95% t-interval over
    seeds; b may be REAL_ONLY (its ratio-0 cell of the same seed). In mIoU points (× 100).

    With an uneven design (some ratios run at fewer seeds) the average is taken over the ratios that have
    every seed of the best-covered ratio, so each seed's value averages the same ratios."""
    diffs = {r: d for r in ratios if r > 0
             for d in [seed_differences(cells, a, r, b, 0.0 if b == REAL_ONLY else r, test)] if d}
    if not diffs:
        return None
    seeds = max((set(d) for d in diffs.values()), key=lambda d: (len(d), sorted(d)))
    used = sorted(r for r, d in diffs.items() if seeds <= d.keys())
    return gain_record(a, b, test, {seed: float(np.mean([diffs[r][seed] for r in used])) for seed in seeds}, used)


def chosen_gain(cells: list[dict], a: str, ratio_a: float, b: str, ratio_b: float,
                test: str) -> dict[str, Any] | None:
    """mIoU(a) − mIoU(b), each source at the ratio chosen for it on validation (the robot's segmenters), paired
    by seed; b = REAL_ONLY compares with the same seed's ratio-0 cell. Same fields as paired_gain, plus the two
    ratios."""
    per_seed = seed_differences(cells, a, ratio_a, b, ratio_b, test)
    if not per_seed:
        return None
    return gain_record(a, b, test, per_seed, sorted({ratio_a, ratio_b} - {0.0}), ratio_a=ratio_a, ratio_b=ratio_b)


def seed_interval(values: list[float]) -> dict[str, Any]:
    """Mean of per-seed values with the sample std and the 95% t-interval over seeds (None with one seed),
    and the one-sample t-test p-value against zero (None when every seed gives the same value)."""
    v = np.asarray(values, dtype=float)
    n = len(v)
    out = {"n": n, "mean": float(v.mean()), "std": None, "ci95": None, "p_value": None}
    if n > 1:
        sem = v.std(ddof=1) / math.sqrt(n)
        half = float(scipy_stats.t.ppf(0.975, n - 1) * sem)
        out.update(std=float(v.std(ddof=1)), ci95=[out["mean"] - half, out["mean"] + half],
                   p_value=float(scipy_stats.ttest_1samp(v, 0.0).pvalue) if sem > 0 else None)
    return out


ROLES = ("no_aug", "wastegan", "semanticgan", "oracle")


def select(work: Path, roles_wanted: list[str] | None = None) -> dict[str, Any]:
    """The robot-trial segmenters by the rule of the module docstring; writes WORK/selection.json.

    ``roles_wanted`` (default: every role) limits the selection to those roles, so the trials of a role whose
    cells are all finished (no-aug, the oracle) can run while the other sources' cells still train; a role
    left out needs none of its cells."""
    wanted = list(ROLES) if roles_wanted is None else roles_wanted
    unknown = sorted(set(wanted) - set(ROLES))
    if unknown or not wanted:
        raise SystemExit(f"error: --roles: expected a comma list of {', '.join(ROLES)}, got {','.join(wanted)!r}")
    study = json.loads((work / "study.json").read_text())
    cells = load_cells(work / "sweep")
    seeds = study["seeds"]
    first = seeds[0]

    def role(source: str, ratio: float, name: str, **extra: Any) -> dict[str, Any]:
        """The role's checkpoint of every study seed that has the cell; the first of them is the role's own
        (tuned, shipped)."""
        by_seed = {c["seed"]: str(Path(c["run"]) / "best.pt") for c in cells
                   if c["source"] == source and math.isclose(c["ratio"], ratio) and c["seed"] in seeds}
        if not by_seed:
            raise SystemExit(f"error: no finished sweep cell for {source} at ratio {ratio:g} in {work / 'sweep'}")
        runs = [{"seed": s, "trial_name": f"{name}_s{s}", "checkpoint": by_seed[s]} for s in seeds if s in by_seed]
        return {"source": source, "ratio": ratio, "trial_name": runs[0]["trial_name"],
                "checkpoint": runs[0]["checkpoint"], "seeds": runs, **extra}

    roles: dict[str, Any] = {"no_aug": role(REAL_ONLY, 0.0, "no_aug")} if "no_aug" in wanted else {}
    candidates = {}
    for source in ("wastegan", "semanticgan"):
        if source not in study["gans"] or source not in wanted:
            continue
        table = {r: v for r in study["ratios"] if r > 0 for v in [seed_values(cells, source, r, val_miou)] if v}
        if not table:
            raise SystemExit(f"error: no finished sweep cell with a validation mIoU for {source}")
        # Only ratios run at the most seeds compete, so a one-seed ratio cannot win on seed luck.
        most = max(len(v) for v in table.values())
        means = {r: float(np.mean(list(v.values()))) for r, v in table.items() if len(v) == most}
        best = max(sorted(means), key=lambda r: means[r])  # sorted + strict max: ties go to the smaller ratio
        candidates[source] = {f"{r:g}": {"val_miou_mean": float(np.mean(list(v.values()))), "n_seeds": len(v),
                                         "competes": r in means} for r, v in table.items()}
        roles[source] = role(source, best, f"{source}_r{best:g}", val_miou_mean=means[best])
    if "oracle" in wanted:
        roles["oracle"] = {"source": None, "ratio": None, "trial_name": "oracle", "checkpoint": "oracle",
                           "seeds": [{"seed": None, "trial_name": "oracle", "checkpoint": "oracle"}]}
    selection = {"rule": "per source, among the ratios > 0 run at the most seeds, the one with the highest mean "
                         "validation mIoU over seeds (ties: the smaller ratio); that ratio's checkpoint of every "
                         "seed goes on the robot, the first seed's being the one tuned and shipped; no-aug = the "
                         "real-only cells. No test split is used.",
                 "first_seed": first, "roles": roles, "candidates": candidates}
    write_json(work / "selection.json", selection)
    for name, r in roles.items():
        for run in r["seeds"]:
            print(f"{name:12s} -> {run['trial_name']}: {run['checkpoint']}")
    return selection


# --- the report ---------------------------------------------------------------------------------------

def read_json(path: Path) -> Any:
    return json.loads(path.read_text()) if path.is_file() else None


def read_jsonl(path: Path) -> list[Any]:
    """The records of a JSON-lines file ([] if absent)."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def timing_rows(work: Path) -> list[dict[str, Any]]:
    """The rows of WORK/timings.jsonl, one per finished stage invocation."""
    return read_jsonl(work / "timings.jsonl")


def timings(work: Path) -> dict[str, float]:
    """Seconds per stage, summed over every invocation that ran it (resumed stages add up)."""
    total: dict[str, float] = {}
    for row in timing_rows(work):
        total[row["stage"]] = total.get(row["stage"], 0.0) + float(row["seconds"])
    return total


def elapsed_seconds(work: Path) -> float | None:
    """Wall time from the start of the first recorded stage to the end of the last one (None if none)."""
    rows = timing_rows(work)
    if not rows:
        return None
    ends = [datetime.fromisoformat(r["finished"]).timestamp() for r in rows]
    starts = [e - float(r["seconds"]) for e, r in zip(ends, rows)]
    return max(ends) - min(starts)


def fmt_seconds(s: float | None) -> str:
    if s is None:
        return "n/a"
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def fmt_rate(rate: dict | None) -> str:
    if not rate or not rate.get("n"):
        return "n/a"
    return f"{rate['value']:.2f} [{rate['low']:.2f}, {rate['high']:.2f}] ({rate['k']}/{rate['n']})"


def copy_figure(src: Path, figures: Path, name: str) -> str | None:
    """Copy ``src`` to figures/name; returns the link relative to RESULTS.md (None when absent)."""
    if not src.is_file():
        return None
    copy_file(src, figures / name)
    return f"figures/{name}"


BULK_RECORD = "bulk_record.json"   # what the report measures on WORK's bulk folders, kept for when they are gone
BULK_FIGURES = "bulk_figures"      # the pair grids drawn from the synthetic sets, kept beside it
BULK_FOLDERS = ("data", "synthetic")


def bulk_record(work: Path, study: dict) -> dict[str, Any]:
    """What the report reads from WORK's bulk folders (the rendered frames and the synthetic sets): frame
    counts, class frequencies, each set's generator and a grid of its first pairs, and the drift check.

    Measured and written to WORK/bulk_record.json (grids under WORK/bulk_figures/) whenever the bulk is
    there, so a run whose bulk is gone (carried, or trimmed once its results are written) is collected
    again from the record; without the bulk, the recorded measurement is read."""
    path = work / BULK_RECORD
    if not any((work / folder).is_dir() for folder in BULK_FOLDERS):
        record = read_json(path)
        if record is None:
            raise SystemExit(f"error: {work} holds neither data/ nor {BULK_RECORD}: the report needs the "
                             "rendered frames or their record")
        return record
    plant, lab = work / "data" / "plant", work / "data" / "lab"
    counts = {}
    for label, root, split in (("plant train", plant, "train"), ("plant val", plant, "val"),
                               ("plant test", plant, "test"), ("lab test", lab, "test")):
        try:
            counts[label] = len(list_frames(root, split))
        except DatasetError:
            counts[label] = 0
    series = {}
    for label, root, split in (("plant train (real)", plant, "train"), ("plant test", plant, "test"),
                               ("lab test", lab, "test")):
        if counts[label.split(" (")[0]]:
            series[label] = class_frequencies(root, (split,))["frequencies"]
    pairs = {}
    for gan in study["gans"]:
        root = work / "synthetic" / gan
        if (root / "train").is_dir():
            series[gan] = class_frequencies(root, ("train",))["frequencies"]
        grid = pairs_grid(root, work / BULK_FIGURES, f"gan_{gan}_pairs.png")
        pairs[gan] = {"generator": pairs_generator(root), "grid": grid and f"{BULK_FIGURES}/{grid}"}
    record = {"frames": counts, "class_frequencies": series, "pairs": pairs, "drift": drift_section(work)}
    write_json(path, record)
    return record


def data_section(record: dict, figures: Path) -> dict[str, Any]:
    series = record["class_frequencies"]
    figure = None
    if series:
        figures.mkdir(parents=True, exist_ok=True)
        plot_class_frequencies({k: {"frequencies": v} for k, v in series.items()}, figures / "class_frequencies.png",
                               title="class pixel frequency: real splits vs each synthetic set")
        figure = "figures/class_frequencies.png"
    return {"frames": record["frames"], "class_frequencies": series, "figure": figure, "drift": record["drift"]}


def drift_section(work: Path) -> dict[str, Any] | None:
    """The renders accepted with other bytes than the carried results were made on (carry.py verify
    --allow-drift, WORK/data_drift.jsonl) and the drift check: the real-only seed-0 segmenter's plant test
    mIoU on the frames of the last machine beside the one in its carried test.json. None when no drift."""
    records = read_jsonl(work / "data_drift.jsonl")
    if not records:
        return None
    check = read_json(work / "drift_check" / "metrics.json")
    carried = None
    if check:
        test = read_json(Path(check["checkpoint"]).parent / "test.json")
        carried = test["metrics"]["test"] if test else None
    return {"records": [{"recorded": r["recorded"], "cpu": r["cpu"], "splits": sorted(r["splits"])} for r in records],
            "check": None if not (check and carried) else {
                "checkpoint": check["checkpoint"], "miou_rendered_here": check["miou"],
                "miou_carried": carried["miou"], "delta_points": 100 * (check["miou"] - carried["miou"]),
                "iou_delta_points": {c: 100 * (check["iou"][c] - carried["iou"][c]) for c in check["iou"]}}}


def pairs_grid(synthetic: Path, figures: Path, name: str, n: int = 16) -> str | None:
    """A grid of the first ``n`` pairs of a synthetic set, the pairs the segmenters trained on (images above
    their masks), written as figures/name; returns name, or None when the set is absent."""
    from wastegan.gan.sampling import sample_grid

    try:
        frames = list_frames(synthetic, "train")[:n]
    except DatasetError:
        return None
    images = np.stack([read_image(f.image) for f in frames])
    masks = np.stack([read_mask(f.mask) for f in frames])
    grid = sample_grid(images, masks)
    zoom = max(1, 1024 // grid.shape[1])  # small patches (64² at the cpu scale) shown at a readable size
    write_png(figures / name, grid.repeat(zoom, axis=0).repeat(zoom, axis=1))
    return name


def gan_section(work: Path, study: dict, times: dict[str, float], figures: Path,
                record: dict) -> dict[str, Any]:
    rows = []
    reference = read_json(work / "quality" / "real_train.json")
    for gan in study["gans"]:
        run = work / "gan" / gan
        summary = read_json(run / "summary.json") or {}
        quality = read_json(work / "quality" / f"{gan}.json") or {}
        consistency = quality.get("pair_consistency") or {}
        grids = sorted((run / "samples").glob("step_*.png"))
        pairs = record["pairs"].get(gan) or {}
        rows.append({
            "gan": gan, "steps": summary.get("steps"), "seconds_per_step": summary.get("seconds_per_step"),
            # the run's own clock, kept in its checkpoint: it counts the steps of an interrupted invocation,
            # whose stage time never reaches timings.jsonl
            "train_seconds": summary.get("train_seconds", times.get(f"gan_train_{gan}")),
            "generate_seconds": times.get(f"gan_generate_{gan}"),
            "kid": quality.get("kid"), "kid_std": quality.get("kid_std"),
            "perceptual_backbone": summary.get("perceptual_backbone"),
            "sample_grid": copy_figure(grids[-1], figures, f"gan_{gan}_samples.png") if grids else None,
            "sample_grid_step": int(grids[-1].stem.split("_")[1]) if grids else None,
            "pair_consistency": consistency.get("pair_consistency_miou"),
            "real_patch_miou": consistency.get("real_patch_miou"),
            "pairs_grid": pairs.get("grid") and copy_figure(work / pairs["grid"], figures, f"gan_{gan}_pairs.png"),
            "pairs_generator": pairs.get("generator"),
            "training_curves": copy_figure(run / "training.png", figures, f"gan_{gan}_training.png"),
        })
    features = None
    for gan in [*study["gans"], "real_train"]:
        q = read_json(work / "quality" / f"{gan}.json")
        if q:
            features = {**q["features"], "scale": q["scale"], "crop": q["crop"], "n_subsets": q["n_subsets"],
                        "subset_size": q["subset_size"], "definition": q["definition"]}
            break
    return {"rows": rows, "reference_kid": None if not reference else
            {"kid": reference["kid"], "kid_std": reference["kid_std"]}, "features": features}


def pairs_generator(synthetic: Path) -> str | None:
    """Which weights a synthetic set was drawn from ('ema' or 'raw', its meta.json), None when unknown."""
    return (read_json(synthetic / "meta.json") or {}).get("generation", {}).get("generator")


def chosen_ratios(selection: dict | None) -> dict[str, float]:
    """Each source's ratio on the robot (selection.json, chosen on validation); the real-only cells at 0."""
    roles = (selection or {}).get("roles", {})
    chosen = {REAL_ONLY: 0.0}
    chosen.update({r["source"]: float(r["ratio"]) for r in roles.values() if r.get("source") not in (None, REAL_ONLY)})
    return chosen


def segmentation_section(work: Path, study: dict, figures: Path, selection: dict | None = None) -> dict[str, Any]:
    cells = load_cells(work / "sweep")
    record = read_json(work / "sweep" / "sweep.json") or {"tests": {PRIMARY_TEST: ""}}
    tests = list(record["tests"])
    rows_by_test = {t: aggregate(cells, t) for t in tests}
    plots = {}
    for t, rows in rows_by_test.items():
        if rows:
            name = "miou_vs_ratio.png" if t == PRIMARY_TEST else f"miou_vs_ratio_{t}.png"
            where = "plant test" if t == PRIMARY_TEST else f"{t} test"
            figures.mkdir(parents=True, exist_ok=True)
            plot_miou_vs_ratio(rows, figures / name, f"mIoU vs synthetic ratio ({where}; mean ± std over seeds)")
            plots[t] = f"figures/{name}"
    val_rows = []
    for source in [REAL_ONLY, *study["gans"]]:
        for r in ([0.0] if source == REAL_ONLY else [r for r in study["ratios"] if r > 0]):
            v = seed_values(cells, source, r, val_miou)
            if v:
                arr = np.array(list(v.values()))
                val_rows.append({"source": source, "ratio": r, "val_miou_mean": float(arr.mean()),
                                 "val_miou_std": float(arr.std(ddof=1)) if len(arr) > 1 else 0.0, "n": len(arr)})
    gains = {}
    for t in tests:
        pairs = list(HEADLINE_PAIRS)
        pairs += [("wastegan", g) for g in study["gans"] if g not in ("wastegan", "semanticgan")]
        pairs += [(g, REAL_ONLY) for g in study["gans"] if g not in ("wastegan", "semanticgan")]
        gains[t] = [g for a, b in pairs if a in study["gans"] and (b == REAL_ONLY or b in study["gans"])
                    for g in [paired_gain(cells, a, b, study["ratios"], t)] if g is not None]
    # The same comparisons between the robot's segmenters: each GAN source at its validation-chosen ratio.
    chosen = chosen_ratios(selection)
    chosen_gains = {t: [g for a, b in HEADLINE_PAIRS if a in chosen and b in chosen
                        for g in [chosen_gain(cells, a, chosen[a], b, chosen[b], t)] if g is not None]
                    for t in tests}
    return {"tests": tests, "summary": rows_by_test, "val": val_rows, "gains": gains, "chosen_gains": chosen_gains,
            "plots": plots, "n_cells": len(cells), "train_seconds": sum(c.get("train_seconds") or 0.0 for c in cells)}


def find_gain(seg: dict, test: str, a: str, b: str, key: str = "gains") -> dict | None:
    """A paired comparison of seg: averaged over ratios ("gains") or at the chosen ratios ("chosen_gains")."""
    return next((g for g in seg.get(key, {}).get(test, []) if g["a"] == a and g["b"] == b), None)


# --- robot trials per role, over its seeds ---------------------------------------------------------------

TRIAL_ROLES = ("no_aug", "semanticgan", "wastegan", "oracle")
# The role differences A − B that the paper's Table I orders.
TABLE_I_PAIRS = (("wastegan", "no_aug"), ("wastegan", "semanticgan"), ("semanticgan", "no_aug"))


def role_runs(role: dict) -> list[dict]:
    """The role's trial segmenters, one per seed (a selection written before seeds were recorded: one)."""
    return role.get("seeds") or [{"seed": None, "trial_name": role["trial_name"], "checkpoint": role["checkpoint"]}]


def role_trials(summary: dict | None, selection: dict | None, suffix: str = "") -> dict[str, Any]:
    """Each role's robot rates from a trials summary (its segmenters named trial_name + suffix): per seed,
    pooled over the seeds (Wilson interval over all their runs; the seeds share the scenes, so the interval is
    that of one set of runs made several times) and mean ± std over the seeds."""
    if not summary or not selection:
        return {}
    segs = summary["segmenters"]
    out: dict[str, Any] = {}
    for name in TRIAL_ROLES:
        info = selection["roles"].get(name)
        runs = [r for r in role_runs(info) if r["trial_name"] + suffix in segs] if info else []
        if not runs:
            continue
        entry: dict[str, Any] = {"seeds": [r["seed"] for r in runs], "trial_names": [r["trial_name"] + suffix
                                                                                   for r in runs],
                                 "per_seed": {}, "pooled": {}, "mean": {}, "std": {}}
        for metric in METRIC_LABELS:
            rates = [segs[r["trial_name"] + suffix][metric] for r in runs]
            entry["per_seed"][metric] = [x["value"] for x in rates]
            entry["pooled"][metric] = wilson_rate(sum(x["k"] for x in rates), sum(x["n"] for x in rates)).to_dict()
            values = [x["value"] for x in rates if x["value"] is not None]
            spread = seed_interval(values) if values else {"mean": None, "std": None}
            entry["mean"][metric], entry["std"][metric] = spread["mean"], spread["std"]
        out[name] = entry
    return out


def role_difference(summary: dict, roles: dict[str, Any], a: str, b: str, metric: str) -> dict[str, Any] | None:
    """rate(a) − rate(b) paired by seed (each seed's segmenters ran the same scenes), mean ± 95% t-interval over
    the seeds; a role with a single set of runs (the oracle) is paired with each seed of the other. Beside it,
    each seed's exact McNemar p-value on its paired runs (from the trials summary)."""
    ra, rb = roles.get(a), roles.get(b)
    if not ra or not rb:
        return None
    partners = dict(zip(rb["seeds"], rb["trial_names"]))
    pairs = []  # (trial name of a, trial name of b): the same seed, or every run of a role that ran once
    for seed, name in zip(ra["seeds"], ra["trial_names"]):
        if seed is None or len(partners) == 1:
            pairs += [(name, other) for other in partners.values()]
        elif seed in partners:
            pairs.append((name, partners[seed]))
    segs = summary["segmenters"]
    diffs, p_values = [], []
    for name_a, name_b in pairs:
        va, vb = segs[name_a][metric]["value"], segs[name_b][metric]["value"]
        if va is None or vb is None:
            continue
        diffs.append(100.0 * (va - vb))
        comp = next((c for c in summary["comparisons"] if {c["a"], c["b"]} == {name_a, name_b}), None)
        p_values.append(None if comp is None else comp[metric]["p_value"])
    if not diffs:
        return None
    spread = seed_interval(diffs)
    return {"a": a, "b": b, "metric": metric, "per_seed_points": diffs, "mean_points": spread["mean"],
            "std_points": spread["std"], "ci95_points": spread["ci95"], "n_seeds": spread["n"],
            "per_seed_mcnemar_p": p_values}


def role_comparisons(summary: dict | None, roles: dict[str, Any]) -> list[dict[str, Any]]:
    """The differences the paper's Table I orders (and the oracle's gap), for every metric."""
    if not summary:
        return []
    out = []
    for a, b in (*TABLE_I_PAIRS, ("oracle", "wastegan"), ("oracle", "no_aug")):
        for metric in METRIC_LABELS:
            d = role_difference(summary, roles, a, b, metric)
            if d is not None:
                out.append(d)
    return out


def separated(d: dict[str, Any] | None) -> bool:
    """A difference only when its interval over seeds excludes zero (the rule of the mIoU gains)."""
    return d is not None and d["ci95_points"] is not None and (d["ci95_points"][0] > 0 or d["ci95_points"][1] < 0)


def difference_verdict(d: dict[str, Any]) -> str:
    if d["ci95_points"] is None:
        return "one seed: no seed-noise estimate"
    return "larger than the seed-to-seed noise" if separated(d) else "not distinguishable from seed-to-seed noise"


def find_difference(comparisons: list[dict[str, Any]], metric: str, a: str, b: str) -> dict[str, Any] | None:
    return next((c for c in comparisons if c["metric"] == metric and {c["a"], c["b"]} == {a, b}), None)


# --- the paper's figures beside ours ---------------------------------------------------------------------

TUNED_PAPER_NOTE = "the paper's only, untuned point"  # the paper tunes no operating point


def paper_verdict(low: float, high: float, paper: float) -> str:
    """How our 95% interval over seeds [low, high] reads against the paper's value (same units; the ends belong
    to the interval)."""
    holds_paper, holds_zero = low <= paper <= high, low <= 0.0 <= high
    if holds_paper:
        return "cannot decide" if holds_zero else "reproduces"
    if holds_zero or np.sign(low) != np.sign(paper):  # zero inside, or the whole interval on the other side of it
        return "contradicts"
    # the interval lies on the paper's side of zero, wholly between zero and the paper's value or wholly beyond it
    return "same direction, smaller" if abs(low) < abs(paper) else "same direction, larger"


def paper_table_i_difference(a: str, b: str, metric: str) -> float:
    """The paper's Table I rate of role a minus that of role b, in percentage points; rounded, since the table
    has two decimals and 100 × (0.45 − 0.44) is 1.0000000000000009 in floating point."""
    return round(100.0 * (PAPER_TABLE_I[a][metric] - PAPER_TABLE_I[b][metric]), 6)


def paper_row(figure: str, where: str, unit: str, paper: float, ours: dict[str, Any] | None,
              paper_note: str | None = None) -> dict[str, Any]:
    """One figure of the paper beside our measurement of it: a paired_gain or role_difference entry, or None."""
    if ours is None:
        verdict = "not measured"
    elif ours["ci95_points"] is None:
        verdict = "not measured (one seed, no interval)"
    else:
        verdict = paper_verdict(*ours["ci95_points"], paper)
    return {"figure": figure, "where": where, "unit": unit, "paper": paper, "paper_note": paper_note,
            "mean": None if ours is None else ours["mean_points"],
            "ci95": None if ours is None else ours["ci95_points"],
            "n_seeds": 0 if ours is None else ours["n_seeds"], "verdict": verdict}


def paper_figures(seg: dict, robot: dict[str, Any]) -> list[dict[str, Any]]:
    """Every figure of the paper this study measures: its mIoU gains on the primary test, and Table I's role
    differences at the default operating point and, once tuned trials exist, at the tuned one."""
    rows = [paper_row(f"mIoU gain, {a} − {b}", where, "mIoU points", paper, find_gain(seg, PRIMARY_TEST, a, b, key))
            for key, where in (("gains", "plant test, mean over ratios"),
                               ("chosen_gains", "plant test, ratios chosen on validation"))
            for (a, b), paper in PAPER_MIOU_GAINS.items()]
    points = [("default", "default operating point", None)]
    if robot["tuned"]["roles"]:
        points.append(("tuned", "tuned operating point", TUNED_PAPER_NOTE))
    for key, where, note in points:
        for a, b in TABLE_I_PAIRS:
            for metric, label in METRIC_LABELS.items():
                # role_comparisons gives each Table I pair in this order, so the sign is the paper's A − B
                ours = next((c for c in robot[key]["comparisons"] if (c["a"], c["b"], c["metric"]) == (a, b, metric)),
                            None)
                paper = paper_table_i_difference(a, b, metric)
                rows.append(paper_row(f"{label}, {a} − {b}", where, "pp", paper, ours, note))
    return rows


# --- sentences from numbers -------------------------------------------------------------------------------

GAIN_AGREEMENT = {  # paper_verdict -> the clause describe_gain adds ("contradicts" depends on where zero lies)
    "reproduces": " — the same direction as the paper, and the paper's value lies inside the interval",
    "same direction, smaller": " — the same direction as the paper, but smaller than its value",
    "same direction, larger": " — the same direction as the paper, but larger than its value",
    "cannot decide": " — the interval holds both zero and the paper's value, so this run neither confirms nor "
                     "rules out the paper's gain"}


def describe_gain(g: dict | None, what: str, paper: float | None) -> str:
    if g is None:
        return f"{what}: not measured (no paired cells)."
    seeds = f"{g['n_seeds']} seed{'s' if g['n_seeds'] != 1 else ''}"
    if "ratio_a" in g:  # a chosen_gain: each source at its own ratio
        at = [f"{s} {r:g}" for s, r in ((g["a"], g["ratio_a"]), (g["b"], g["ratio_b"])) if s != REAL_ONLY]
        over = f"at the ratios chosen on validation: {', '.join(at)}"
    else:
        over = "on average over ratios " + ", ".join(f"{r:g}" for r in g.get("ratios", []))
    text = f"{what}: {g['mean_points']:+.1f} mIoU points {over} ({seeds}"
    if g["ci95_points"] is not None:
        lo, hi = g["ci95_points"]
        text += f", 95% CI [{lo:+.1f}, {hi:+.1f}])"
    else:
        text += ", so no seed-noise estimate)"
    if paper is not None:
        text += f"; the paper reports {paper:+.1f}"
    if g["ci95_points"] is None:
        verdict = "with one seed the sign cannot be told from training noise"
    elif g["ci95_points"][0] > 0:
        verdict = "a gain larger than the seed-to-seed noise"
    elif g["ci95_points"][1] < 0:
        verdict = "a loss larger than the seed-to-seed noise"
    else:
        verdict = "not distinguishable from seed-to-seed noise"
    agree = ""
    if paper is not None and g["ci95_points"] is not None:
        against_paper = paper_verdict(*g["ci95_points"], paper)
        if against_paper == "contradicts":
            agree = (" — this DISAGREES with the paper's direction" if separated(g) else
                     " — so this run does not reproduce the paper's gain (its value lies "
                     f"{'above' if paper > g['ci95_points'][1] else 'below'} the interval)")
        else:
            agree = GAIN_AGREEMENT[against_paper]
    return f"{text}: {verdict}{agree}."


def describe_trials(roles: dict[str, Any], comparisons: list[dict[str, Any]], where: str = "") -> list[str]:
    if not roles:
        return [f"Robot trials{where}: not run yet."]
    out = []
    for metric, label in METRIC_LABELS.items():
        present = [r for r in ("no_aug", "semanticgan", "wastegan") if r in roles
                   and roles[r]["pooled"][metric]["n"]]
        if len(present) < 2:
            continue
        sign = 1.0 if metric != "fpr" else -1.0  # "better" = higher A_C/A_G, lower FPR
        value = {r: roles[r]["pooled"][metric]["value"] for r in present}
        ours = {r: sign * value[r] for r in present}
        paper = {r: sign * PAPER_TABLE_I[r][metric] for r in present}
        n_seeds = {len(roles[r]["seeds"]) for r in present}
        values = ", ".join(f"{r} {value[r]:.2f}" for r in sorted(present, key=lambda r: -ours[r]))
        pairs = [(a, b) for a in present for b in present if paper[a] > paper[b]]  # the paper's strict orderings
        distinct = [(a, b) for a, b in pairs if separated(find_difference(comparisons, metric, a, b))]
        reversed_ = [(a, b) for a, b in pairs if ours[a] < ours[b]]
        tied = [(a, b) for a, b in pairs if ours[a] == ours[b]]
        if any(pair in distinct for pair in reversed_):
            verdict = "DISAGREES with the paper: here " + ", ".join(f"{b} beats {a}" for a, b in reversed_)
        elif reversed_:
            verdict = ("the point estimates reverse the paper's order (" + ", ".join(
                f"{b} above {a}" for a, b in reversed_) + "), but no reversed pair differs by more than the "
                "seed-to-seed noise")
        elif tied:
            verdict = "does not separate what the paper separates (" + ", ".join(
                f"{a} vs {b}" for a, b in tied) + " tie here)"
        elif pairs and not distinct:
            verdict = "has the paper's order in its point estimates, but no pair differs by more than the seed noise"
        else:
            verdict = "has the paper's ranking"
        seeds = "/".join(str(n) for n in sorted(n_seeds))
        out.append(f"{label}{where} ({'higher' if sign > 0 else 'lower'} is better; best first; pooled over "
                   f"{seeds} segmenter seed(s)): {values} — {verdict}; the paper: " + ", ".join(
                       f"{r} {PAPER_TABLE_I[r][metric]:.2f}" for r in sorted(present, key=lambda r: -paper[r])) + ".")
    for a, b in (("wastegan", "no_aug"), ("wastegan", "semanticgan")):
        parts = []
        for c in comparisons:
            if (c["a"], c["b"]) != (a, b):
                continue
            ci = ("" if c["ci95_points"] is None else
                  f", 95% CI over seeds [{c['ci95_points'][0]:+.0f}, {c['ci95_points'][1]:+.0f}]")
            per_seed = ", ".join(f"{v:+.0f}" for v in c["per_seed_points"])
            parts.append(f"{METRIC_LABELS[c['metric']]} {c['mean_points']:+.0f} pp (per seed {per_seed}{ci}: "
                         f"{difference_verdict(c)})")
        if parts:
            out.append(f"{a} vs {b}{where}: " + "; ".join(parts) + ".")
    gap = next((c for c in comparisons if (c["a"], c["b"]) == ("oracle", "wastegan") and c["metric"] == "a_g"), None)
    if gap and "oracle" in roles:
        oracle = roles["oracle"]["pooled"]["a_g"]["value"]
        out.append(f"The oracle (ground-truth masks){where} reaches A_G {oracle:.2f}, {gap['mean_points']:+.0f} pp "
                   f"above wasteGAN's segmenters, a gap that perception accounts for; the oracle's own misses "
                   f"({1 - oracle:.2f} of its runs) are grasping/transport failures of the cell.")
    return out


# How a sweep cell's epochs are counted (TrainConfig.epoch_size), as the report says it.
EPOCH_SIZE_TEXT = {
    "all": "of every real and synthetic patch (a ratio-r cell trains (1 + r) × the real-only steps, the paper's "
           "protocol)",
    "real": "of the real frames' patch count drawn from the mixed pool (every cell trains the same steps, so "
            "a gain of augmentation is not a gain of longer training)",
}


def describe_plan(plan: list[dict]) -> str:
    return "; ".join(f"{', '.join(g['sources'])} at ratios {', '.join(f'{r:g}' for r in g['ratios'])} × seeds "
                     f"{', '.join(map(str, g['seeds']))}" for g in plan)


def findings(study: dict, data: dict, gans: dict, seg: dict, robot: dict[str, Any],
             selection: dict | None) -> list[str]:
    out = [f"Scale of this run: frames at short side {study['seg_scale']} px, GANs and segmenters trained on "
           f"{study['crop']}² patches of them (the paper: 256² GAN images), "
           f"{study['gan_steps']} GAN steps of batch {study['gan_batch']}, {study['frames']['plant_train']} labeled "
           f"plant frames, segmenter preset `{study['seg_preset']}` for {study['seg_epochs']} epoch(s) "
           f"{EPOCH_SIZE_TEXT[study.get('seg_epoch_size', 'all')]}, seeds "
           f"{', '.join(map(str, study['seeds']))}, ratios {', '.join(f'{r:g}' for r in study['ratios'])}, "
           f"{study['trial_runs']} + {study['paper_only_runs']} robot runs per segmenter (scale '{study['scale']}')"
           + (f"; sweep cells: {describe_plan(study['sweep_plan'])}." if study.get("sweep_plan") else ".")]
    kimg = study["gan_steps"] * study["gan_batch"] / 1000
    out.append(f"GAN training length: {study['gan_steps']} steps × {study['gan_batch']} = {kimg:g}k real images shown "
               "to the discriminators. StyleGAN2-family GANs are usually trained on thousands of k images, so "
               "at this length the samples are those of the start of training (see the grids).")
    real = data["class_frequencies"].get("plant train (real)")
    if real:
        share = lambda f: sum(f[c] for c in CLASS_NAMES[1:])  # noqa: E731 - contaminant pixel share
        synth = [(g, data["class_frequencies"][g]) for g in study["gans"] if g in data["class_frequencies"]]
        if synth:
            text = (f"Contaminant pixels (classes 1-4) in the masks: real train {100 * share(real):.1f}%, "
                    + ", ".join(f"{g} {100 * share(f):.2f}%" for g, f in synth) + ".")
            empty = [g for g, f in synth if share(f) < 0.1 * share(real)]
            crowded = [g for g, f in synth if share(f) > 3.0 * share(real)]
            if empty:
                text += (f" The masks of {', '.join(empty)} are nearly all background (under a tenth of the real "
                         "share): such pairs teach the segmenter to call objects background.")
            if crowded:
                text += (f" {', '.join(crowded)} label{'s' if len(crowded) == 1 else ''} over three times the real "
                         "share as contaminants.")
            out.append(text)
    t = PRIMARY_TEST
    real_row = next((r for r in seg["summary"].get(t, []) if r["source"] == REAL_ONLY), None)
    if real_row:
        missed = [c for c in CLASS_NAMES if (real_row["iou_mean"].get(c) or 0.0) < 0.01]
        if missed:
            out.append(f"The real-only segmenter at scale {study['seg_scale']} finds almost none of "
                       f"{', '.join(missed)} (plant-test IoU < 0.01, {real_row['n']} seed(s)); its mIoU "
                       f"{real_row['miou_mean']:.3f} comes from the other classes.")
    out.append(describe_gain(find_gain(seg, t, "wastegan", REAL_ONLY), "wasteGAN augmentation vs real-only "
                             "(plant test)", PAPER_MIOU_GAIN_VS_REAL))
    out.append(describe_gain(find_gain(seg, t, "semanticgan", REAL_ONLY), "semanticGAN augmentation vs real-only "
                             "(plant test)", None))
    out.append(describe_gain(find_gain(seg, t, "wastegan", "semanticgan"), "wasteGAN vs semanticGAN augmentation "
                             "(plant test)", PAPER_MIOU_GAIN_VS_SEMANTICGAN))
    for a, b in HEADLINE_PAIRS:  # the robot's segmenters: each source at its validation-chosen ratio
        g = find_gain(seg, t, a, b, "chosen_gains")
        if g is not None:
            out.append(describe_gain(g, f"The robot's segmenters, {a} vs {b} (plant test)",
                                     PAPER_MIOU_GAINS.get((a, b))))
    for test in seg["tests"]:
        if test != t:
            out.append(describe_gain(find_gain(seg, test, "wastegan", REAL_ONLY),
                                     f"wasteGAN augmentation vs real-only ({test} test, domain shift)", None))
    for g in study["gans"]:
        if g not in ("wastegan", "semanticgan"):
            out.append(describe_gain(find_gain(seg, t, "wastegan", g),
                                     f"full wasteGAN vs the {g} ablation (plant test; positive = the ingredient "
                                     f"helps)", None))
    rows = [r for r in gans["rows"] if r["kid"] is not None]
    if rows:
        ranked = sorted(rows, key=lambda r: r["kid"])
        text = "KID (lower is closer to plant test): " + ", ".join(
            f"{r['gan']} {1000 * r['kid']:.1f} ± {1000 * r['kid_std']:.1f}" for r in ranked) + " (×10⁻³)"
        ref = gans["reference_kid"]
        if ref:
            text += (f"; real train frames vs plant test give {1000 * ref['kid']:.1f} ± {1000 * ref['kid_std']:.1f}, "
                     f"the floor for this feature network")
            overlapping = [r["gan"] for r in ranked if r["kid"] - 2 * r["kid_std"] <= ref["kid"] + 2 * ref["kid_std"]]
            text += (f"; {', '.join(overlapping)} within two std of it" if overlapping
                     else "; every GAN is clearly farther from the real data than the real frames are")
        out.append(text + ".")
        for w, s in (("wastegan", "semanticgan"),):
            rw = next((r for r in rows if r["gan"] == w), None)
            rs = next((r for r in rows if r["gan"] == s), None)
            if rw and rs:
                gap = abs(rw["kid"] - rs["kid"]) > 2 * math.hypot(rw["kid_std"], rs["kid_std"])
                closer = w if rw["kid"] < rs["kid"] else s
                out.append(f"By KID, {closer} is closer to the real data"
                           + (" (by more than twice the subset spread)." if gap else
                              ", but within the subset spread of the other."))
    if selection:
        for source in ("wastegan", "semanticgan"):
            role = selection["roles"].get(source)
            if role:
                out.append(f"Best {source} ratio by validation mIoU: {role['ratio']:g} "
                           f"(mean val mIoU {role['val_miou_mean']:.3f}); its segmenters of "
                           f"{len(role_runs(role))} seed(s) are the ones used on the robot.")
    out += describe_trials(robot["default"]["roles"], robot["default"]["comparisons"])
    if robot["tuned"]["roles"]:
        out += describe_trials(robot["tuned"]["roles"], robot["tuned"]["comparisons"], " at the tuned operating point")
    return out


# --- Markdown -----------------------------------------------------------------------------------------------

def fmt_spread(mean: float | None, std: float | None) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:.2f}" if std is None else f"{mean:.2f} ± {std:.2f}"


def table_i(roles: dict[str, Any], comparisons: list[dict[str, Any]]) -> list[str]:
    """Table I (pooled rates, per-seed spread, the paper) and the seed-paired differences between roles."""
    lines = ["| segmenter | trial names | seeds | A_C | A_G | FPR | mean ± std over seeds (A_C / A_G / FPR) | "
             "paper A_C / A_G / FPR |", "|---|---|---|---|---|---|---|---|"]
    for role, r in roles.items():
        p = PAPER_TABLE_I.get(role)
        paper = "—" if p is None else f"{p['a_c']:.2f} / {p['a_g']:.2f} / {p['fpr']:.2f}"
        seeds = ", ".join("—" if x is None else str(x) for x in r["seeds"])
        spread = " / ".join(fmt_spread(r["mean"][m], r["std"][m]) for m in ("a_c", "a_g", "fpr"))
        lines.append(f"| {ROLE_LABELS[role]} | {', '.join(r['trial_names'])} | {seeds} | "
                     + " | ".join(fmt_rate(r["pooled"][m]) for m in ("a_c", "a_g", "fpr")) + f" | {spread} | {paper} |")
    if comparisons:
        lines += ["", "Differences between roles, paired by seed (each seed's segmenters ran the same scenes): "
                  "per-seed A − B, their mean with the 95% t-interval over seeds, and each seed's exact McNemar "
                  "p-value on its paired runs.", "",
                  "| A − B | metric | per seed (pp) | mean (pp) | 95% CI over seeds | verdict | McNemar p per seed |",
                  "|---|---|---|---|---|---|---|"]
        for c in comparisons:
            ci = "n/a" if c["ci95_points"] is None else f"[{c['ci95_points'][0]:+.1f}, {c['ci95_points'][1]:+.1f}]"
            ps = ", ".join("n/a" if v is None else f"{v:.3g}" for v in c["per_seed_mcnemar_p"])
            lines.append(f"| {c['a']} − {c['b']} | {METRIC_LABELS[c['metric']]} | "
                         f"{', '.join(f'{v:+.1f}' for v in c['per_seed_points'])} | {c['mean_points']:+.1f} | {ci} | "
                         f"{difference_verdict(c)} | {ps} |")
    return lines


def tuned_section(study: dict, robot_tuned: dict[str, Any], tunes: dict[str, dict]) -> list[str]:
    """Table I again at each learned role's tuned operating point (FPR <= the limit on validation scenes)."""
    tuning = study.get("tuning")
    if not tuning or not tuning.get("trials"):
        return []
    lines = ["", f"### At a tuned operating point (FPR <= {tuning['fpr_limit']:g} on the scenes of protocol seed "
             f"{tuning['seed']}, {tuning['trials']} sim tune trials of {tuning['runs_per_trial']} + "
             f"{tuning['paper_only_runs']} runs)", "",
             "Each role's operating point is tuned once, with its first seed's segmenter on the validation scenes, "
             "and then used by all its seeds' segmenters on the test scenes (the temperature-scaled scores make "
             "one threshold mean the same probability for each).", ""]
    if not tunes:
        return lines + ["Not run yet."]
    points = {}
    for name, summary in tunes.items():
        best = summary.get("best")
        points[name] = (f"none met the FPR limit (lowest FPR {summary.get('lowest_fpr', 'n/a')})" if not best else
                        ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                  for k, v in best["params"].items()))
    lines += ["Operating points (validation):", ""] + [f"- {name}: {point}" for name, point in points.items()] + [""]
    if not robot_tuned["roles"]:
        return lines + ["Trials at the tuned points: not run yet."]
    return lines + table_i(robot_tuned["roles"], robot_tuned["comparisons"])


def paper_section(rows: list[dict[str, Any]]) -> list[str]:
    """The paper_figures rows as a table, with the rule its verdicts follow."""
    lines = ["## The paper's figures beside ours", "",
             "Every figure of the paper this study measures, beside our mean and 95% t-interval over seeds (paired "
             "by seed, as in the sections below). The verdict reads our interval: *reproduces* = it holds the "
             "paper's value and excludes 0; *cannot decide* = it holds both; *same direction, smaller / larger* = "
             "it has the paper's sign and excludes both 0 and the paper's value; *contradicts* = it excludes the "
             "paper's value and holds 0 or has the opposite sign. Table I's values are differences of the paper's "
             "rates; the rates themselves stand beside ours in the Table I section.", "",
             "| figure | where | paper | ours: mean [95% CI] | seeds | verdict |", "|---|---|---|---|---|---|"]
    for r in rows:
        paper = f"{r['paper']:+.1f} {r['unit']}" + (f" ({r['paper_note']})" if r["paper_note"] else "")
        ours = "n/a" if r["mean"] is None else f"{r['mean']:+.1f}" + (
            "" if r["ci95"] is None else f" [{r['ci95'][0]:+.1f}, {r['ci95'][1]:+.1f}]")
        lines.append(f"| {r['figure']} | {r['where']} | {paper} | {ours} | {r['n_seeds']} | {r['verdict']} |")
    return lines + [""]


def seed_std_points(seg: dict) -> float:
    """The sample std over seeds of the real-only cell's plant test mIoU, in points (nan without the cell)."""
    rows = [r for r in seg["summary"].get(PRIMARY_TEST, []) if r["source"] == REAL_ONLY]
    return 100 * rows[0]["miou_std"] if rows and rows[0]["miou_std"] is not None else float("nan")


def markdown(study, times, elapsed, data, gans, seg, selection, robot, bars, found, tuned_lines=(),
             paper_lines=()) -> str:
    lines = ["# Results: the paper's evaluation on the embedded benchmark", "",
             f"Produced by `{study['command']}` (benchmarks/study/reproduce.sh) and collected by "
             "benchmarks/study/collect_results.py; machine-readable copy: [results.json](results.json).", "",
             f"**Scale**: {found[0].removeprefix('Scale of this run: ')}", "",
             "## What this shows / where it disagrees", ""]
    lines += [f"- {s}" for s in found[1:]]
    lines += ["", *paper_lines]
    lines += ["## Data", "", "| split | frames |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in data["frames"].items()]
    lines += ["", f"Synthetic pairs per GAN: {study['synthetic_pairs']}.", ""]
    if data["figure"]:
        lines += [f"![class frequencies]({data['figure']})", ""]
    lines += ["| set | " + " | ".join(CLASS_NAMES) + " |", "|---|" + "---|" * len(CLASS_NAMES)]
    for label, freqs in data["class_frequencies"].items():
        lines.append(f"| {label} | " + " | ".join(f"{freqs[c]:.4f}" for c in CLASS_NAMES) + " |")
    drift = data.get("drift")
    if drift:
        where = "; ".join(f"{r['recorded']} on {r['cpu']} ({', '.join(r['splits'])})" for r in drift["records"])
        lines += ["", f"**Frames rendered again with other bytes**: a part of this run was carried to another machine, "
                  f"whose renderer drew the same scenes with other bytes (floating point differs across CPUs): "
                  f"{where}. Cells trained after that point saw these frames."]
        c = drift["check"]
        if c:
            lines += [f"Drift check: the real-only seed-0 segmenter scores plant test mIoU "
                      f"{c['miou_rendered_here']:.4f} "
                      f"on the new frames against {c['miou_carried']:.4f} carried ({c['delta_points']:+.2f} points; "
                      "per class " + ", ".join(f"{k} {v:+.2f}" for k, v in c["iou_delta_points"].items()) +
                      f"), beside a seed-to-seed std of {seed_std_points(seg):.2f} points for real-only plant "
                      "test mIoU; cells from both renders are compared as one."]
    feat = gans["features"]
    lines += ["", "## GANs", ""]
    if feat:
        lines += [f"KID: {feat['definition']}; {feat['n_subsets']} subsets of {feat['subset_size']} images at "
                  f"{feat['crop']}² patches at scale {feat['scale']}, against plant test. Features: "
                  f"{feat['network']} ({feat['layer']}, "
                  f"d = {feat['feature_dim']}), trained on the real plant frames only — not Inception, so values "
                  f"are comparable within this study only.", ""]
    lines += ["| GAN | steps | s/step | training wall time | KID ×10³ | pair consistency mIoU | L_p backbone | "
              "pairs drawn from |", "|---|---|---|---|---|---|---|---|"]
    for r in gans["rows"]:
        kid = "n/a" if r["kid"] is None else f"{1000 * r['kid']:.2f} ± {1000 * r['kid_std']:.2f}"
        sps = "n/a" if r["seconds_per_step"] is None else f"{r['seconds_per_step']:.2f}"
        pc = "n/a" if r["pair_consistency"] is None else f"{r['pair_consistency']:.3f}"
        weights = {"ema": "EMA generator", "raw": "training weights"}.get(r["pairs_generator"], "n/a")
        lines.append(f"| {r['gan']} | {r['steps']} | {sps} | {fmt_seconds(r['train_seconds'])} | {kid} | {pc} | "
                     f"{r['perceptual_backbone']} | {weights} |")
    ref = gans["reference_kid"]
    if ref:
        real_pc = next((r["real_patch_miou"] for r in gans["rows"] if r["real_patch_miou"] is not None), None)
        lines.append(f"| *real train frames (reference)* | — | — | — | {1000 * ref['kid']:.2f} ± "
                     f"{1000 * ref['kid_std']:.2f} | {'—' if real_pc is None else f'{real_pc:.3f}'} | — | — |")
    lines += ["", "Pair consistency: the mIoU between a GAN's masks and the labels the KID feature network (the "
              "real-only segmenter) gives its images; on the reference row, that segmenter's mIoU on real "
              "plant-test patches of the same size, the value a perfectly consistent GAN would approach."]
    if any(r["train_seconds"] is None or r["seconds_per_step"] is None for r in gans["rows"]):
        lines += ["", "n/a in the time columns: that GAN's checkpoint was already trained when this study ran "
                  "(its `gan train` resumed a finished run), so no training time was measured here."]
    for r in gans["rows"]:
        shown = [f"![{r['gan']} pairs]({r['pairs_grid']})" if r["pairs_grid"] else None,
                 f"![{r['gan']} training curves]({r['training_curves']})" if r["training_curves"] else None,
                 f"![{r['gan']} samples at step {r['sample_grid_step']}]({r['sample_grid']})" if r["sample_grid"]
                 else None]
        if any(shown):
            lines += ["", f"### {r['gan']}", "", *[x for x in shown if x]]
    lines += ["", "Per GAN: the first 16 pairs the segmenters trained on (images on top, masks in class colours "
              "below); the training curves from its metrics.jsonl (losses, discriminator outputs, "
              "the EMA generator's argmax class shares against the real ones, its KID on held-out real patches, "
              "mask confidence); the EMA generator's sample grid at its last step.", "",
              "## Segmentation: mIoU versus synthetic ratio", ""]
    lines += [f"{seg['n_cells']} cells (one segmenter each, trained from scratch), "
              f"{fmt_seconds(seg['train_seconds'])} of training in total. mIoU over the 5 classes, mean ± sample "
              "std over seeds; Δ vs the real-only cell.", ""]
    for test in seg["tests"]:
        where = "plant test" if test == PRIMARY_TEST else f"{test} test"
        lines += [f"### {where}", ""]
        if test in seg["plots"]:
            lines += [f"![mIoU vs ratio, {where}]({seg['plots'][test]})", ""]
        lines += ["| source | ratio | mIoU | Δ vs real-only | seeds | " + " | ".join(CLASS_NAMES) + " |",
                  "|---|---|---|---|---|" + "---|" * len(CLASS_NAMES)]
        for r in seg["summary"][test]:
            d = r["delta_vs_real_only"]
            delta = "—" if r["source"] == REAL_ONLY or d is None else f"{100 * d:+.1f}"
            ious = " | ".join("n/a" if r["iou_mean"][c] is None else f"{r['iou_mean'][c]:.3f}" for c in CLASS_NAMES)
            lines.append(f"| {r['source']} | {r['ratio']:g} | {r['miou_mean']:.3f} ± {r['miou_std']:.3f} | "
                         f"{delta} | {r['n']} | {ious} |")
        lines += ["", "| comparison (paired by seed, mean over the ratios listed) | ratios | mIoU points | 95% CI | "
                  "seeds | paper |", "|---|---|---|---|---|---|"]
        for g in seg["gains"].get(test, []) + seg.get("chosen_gains", {}).get(test, []):
            ci = "n/a (1 seed)" if g["ci95_points"] is None else \
                f"[{g['ci95_points'][0]:+.1f}, {g['ci95_points'][1]:+.1f}]"
            p = PAPER_MIOU_GAINS.get((g["a"], g["b"])) if test == PRIMARY_TEST else None
            ratios = (", ".join(f"{r:g}" for r in g["ratios"]) if "ratio_a" not in g else
                      f"{g['ratio_a']:g} vs {g['ratio_b']:g} (chosen on validation)")
            lines.append(f"| {g['a']} − {g['b']} | {ratios} | {g['mean_points']:+.1f} | {ci} | {g['n_seeds']} | "
                         f"{'—' if p is None else f'{p:+.1f}'} |")
        lines.append("")
    lines += ["### Validation mIoU (used to pick the robot segmenters)", "",
              "| source | ratio | val mIoU | seeds |", "|---|---|---|---|"]
    lines += [f"| {r['source']} | {r['ratio']:g} | {r['val_miou_mean']:.3f} ± {r['val_miou_std']:.3f} | {r['n']} |"
              for r in seg["val"]]
    lines += ["", "## Robot trials (the paper's Table I)", ""]
    if selection:
        lines += [f"Selection: {selection['rule']}", ""]
    if robot["default"]["roles"]:
        lines += [f"{study['trial_runs']} contaminant + {study['paper_only_runs']} paper-only runs per segmenter on "
                  "the same scenes, for each seed's segmenter of a role. Rates pooled over a role's seeds, with "
                  "Wilson 95% intervals and counts; paper values in the last column. Every segmenter's own rates and "
                  "the McNemar tests of every pair are in the trials' summary.md.", ""]
        lines += table_i(robot["default"]["roles"], robot["default"]["comparisons"])
        if bars:
            lines += ["", f"![trial rates]({bars})"]
    else:
        lines.append("Not run yet.")
    lines += list(tuned_lines)
    lines += ["", "## Wall time per stage", "", "| stage | wall time |", "|---|---|"]
    lines += [f"| {k} | {fmt_seconds(v)} |" for k, v in times.items()]
    lines += [f"| **sum of stages** | **{fmt_seconds(sum(times.values()))}** |",
              f"| **elapsed, first stage start to last stage end** | **{fmt_seconds(elapsed)}** |", "",
              "Times depend on the machine and its load during the run. Stages of jobs run side by side overlap, "
              "so their sum can exceed the elapsed time. A stage that found its outputs complete (frames or a "
              "GAN carried over into the same WORK) shows only its checking time, and an invocation that was "
              "stopped and resumed records only the part that completed. The GAN table's training time is the "
              "run's own clock instead, kept in its checkpoint, so it also counts stopped invocations up to their "
              "last checkpoint. A run carried across machines (benchmarks/study/carry.py) renders its data again "
              "on each, which adds render seconds, and its elapsed span includes the time between machines.", ""]
    return "\n".join(lines)


def report(work: Path, docs: Path) -> dict[str, Any]:
    study = json.loads((work / "study.json").read_text())
    figures = docs / "figures"
    times = timings(work)
    record = bulk_record(work, study)
    data = data_section(record, figures)
    gans = gan_section(work, study, times, figures, record)
    selection = read_json(work / "selection.json")
    seg = segmentation_section(work, study, figures, selection)
    trials = read_json(work / "trials" / "summary.json")
    tuned = read_json(work / "trials_tuned" / "summary.json")
    robot = {}
    for key, summary, suffix in (("default", trials, ""), ("tuned", tuned, "_tuned")):
        roles = role_trials(summary, selection, suffix)
        robot[key] = {"roles": roles, "comparisons": role_comparisons(summary, roles)}
    bars = copy_figure(work / "trials" / "bars.png", figures, "trials_bars.png")
    found = findings(study, data, gans, seg, robot, selection)
    tunes = {p.parent.name: read_json(p) for p in sorted((work / "tune").glob("*/tune_summary.json"))}
    beside_paper = paper_figures(seg, robot)
    result = {"study": study, "timings_seconds": times, "elapsed_seconds": elapsed_seconds(work), "data": data,
              "gans": gans, "segmentation": seg, "selection": selection, "robot": robot,
              "trials": trials, "trials_tuned": tuned, "tuning": tunes, "paper": {
                  "miou_gain_vs_real_points": PAPER_MIOU_GAIN_VS_REAL,
                  "miou_gain_vs_semanticgan_points": PAPER_MIOU_GAIN_VS_SEMANTICGAN, "table_i": PAPER_TABLE_I},
              "paper_vs_ours": beside_paper, "findings": found}
    write_json(docs / "results.json", result)
    write_text(docs / "RESULTS.md",
               markdown(study, times, elapsed_seconds(work), data, gans, seg, selection, robot, bars, found,
                        tuned_section(study, robot["tuned"], tunes), paper_section(beside_paper)))
    print(f"wrote {docs / 'RESULTS.md'}, {docs / 'results.json'} and {figures}/", file=sys.stderr)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_select = sub.add_parser("select", help="pick the robot-trial segmenters by validation mIoU")
    p_select.add_argument("--work", type=Path, required=True)
    p_select.add_argument("--roles", help=f"comma list of the roles to select (default: all of {','.join(ROLES)})")
    p_report = sub.add_parser("report", help="write RESULTS.md, results.json and figures/")
    p_report.add_argument("--work", type=Path, required=True)
    p_report.add_argument("--docs", type=Path, required=True, help="folder for RESULTS.md (the repo's docs/ for "
                                                                    "the real run)")
    args = parser.parse_args()
    if args.command == "select":
        select(args.work, args.roles.split(",") if args.roles is not None else None)
    else:
        report(args.work, args.docs)


if __name__ == "__main__":
    main()
