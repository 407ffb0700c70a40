"""Batch report: summary.json for machines; summary.md (Table I layout), bars.png, montages for people.

summary.md follows Table I of Bacchin et al. (WasteGAN): one row per segmenter, columns A_C, A_G and
FPR, here with the Wilson 95% interval and the counts behind each rate, and beside the paper's FPR
(a pick attempted on a paper-only scene) FPR_lifted (paper actually lifted); then per-class rates,
the paired tests between segmenters, the failure categories with example details
(``drake_systems.failures``) and how many scenes needed a longer settle.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from drake_systems.failures import STAGES, UNCLASSIFIED, stage_of
from drake_systems.trials.metrics import METRICS, summarize
from drake_systems.trials.runner import safe_name
from wastegan.atomic import save_figure, write_json, write_text
from wastegan.classes import CLASS_COLORS, CLASS_NAMES

METRIC_LABELS = {"a_c": "A_C", "a_g": "A_G", "fpr": "FPR", "fpr_lifted": "FPR_lifted"}
INCOMPLETE_WORDS = {"exclude": "are excluded from the rates", "fail": "count as failures (FPR: as picks)"}
MONTAGE_PER_KIND = 4  # successes and failures shown per segmenter


def format_rate(rate: dict[str, Any]) -> str:
    if rate["n"] == 0:
        return "n/a (n=0)"
    return f"{100 * rate['value']:.1f}% [{100 * rate['low']:.1f}, {100 * rate['high']:.1f}] ({rate['k']}/{rate['n']})"


def format_p(p: float | None) -> str:
    return "n/a" if p is None else f"{p:.3g}"


def summary_markdown(summary: dict[str, Any]) -> str:
    segs = summary["segmenters"]
    lines = [
        "# Sorting trials",
        "",
        f"Rates with Wilson {int(100 * summary['confidence'])}% intervals and counts; unfinished trials "
        f"(error/timeout) {INCOMPLETE_WORDS[summary['incomplete']]}.",
        "",
        "FPR: paper-only runs where a pick was attempted (the paper's definition); FPR_lifted: paper-only "
        "runs where the vacuum actually lifted paper.",
        "",
        "Picks/min: contaminants placed per minute of simulated time over every completed attempt; cycle: "
        "median simulated time of a successful pick from the first image to the release.",
        "",
        "| Segmenter | A_C | A_G | FPR | FPR_lifted | picks/min | cycle (s) | runs (ok/error/timeout) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in segs.items():
        ppm, cycle = s.get("picks_per_minute"), s.get("median_cycle_s")
        lines.append(
            f"| {name} | {format_rate(s['a_c'])} | {format_rate(s['a_g'])} | {format_rate(s['fpr'])} "
            f"| {format_rate(s['fpr_lifted'])} | {'n/a' if ppm is None else f'{ppm:.2f}'} "
            f"| {'n/a' if cycle is None else f'{cycle:.1f}'} "
            f"| {s['n_runs']} ({s['n_ok']}/{s['n_error']}/{s['n_timeout']}) |"
        )
    shares = {name: s["paper_share"] for name, s in segs.items() if s.get("paper_share")}
    if shares:
        lines += ["", "Scenes: share of the pixels inside the bin that are paper when the robot looks, median "
                  "(10th percentile): " + ", ".join(f"{name} {100 * sh['median']:.0f} % ({100 * sh['p10']:.0f} %)"
                                                    for name, sh in shares.items()) + "."]
    lines += ["", "## Per contaminant class (A_C / A_G)", ""]
    class_names = list(next(iter(segs.values()))["per_class"]) if segs else []
    lines += ["| Segmenter | " + " | ".join(class_names) + " |", "|---" * (len(class_names) + 1) + "|"]
    for name, s in segs.items():
        cells = [
            f"{_short(s['per_class'][c]['a_c'])} / {_short(s['per_class'][c]['a_g'])}" for c in class_names
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if summary["comparisons"]:
        lines += [
            "",
            "## Paired comparisons (same scenes; exact McNemar test)",
            "",
            "only A / only B = paired runs where just that segmenter succeeded (for FPR: picked paper).",
            "",
            "| A vs B | metric | pairs | only A | only B | A - B | p |",
            "|---|---|---|---|---|---|---|",
        ]
        for comp in summary["comparisons"]:
            for metric in METRICS:
                c = comp[metric]
                diff = "n/a" if c["difference"] is None else f"{100 * c['difference']:+.1f} pp"
                lines.append(
                    f"| {comp['a']} vs {comp['b']} | {METRIC_LABELS[metric]} | {c['n_pairs']} | {c['only_a']} "
                    f"| {c['only_b']} | {diff} | {format_p(c['p_value'])} |"
                )
    lines += ["", "## Failure categories (contaminant runs not ending in the bin)", "",
              "Categories are listed in the README (drake_systems.failures); examples give the run and the "
              "measurements.", ""]
    for name, s in segs.items():
        lines.append(f"**{name}**")
        lines.append("")
        if not s["failure_reasons"]:
            lines.append("- none")
        else:
            stages = s.get("failure_stages") or {}
            lines.append("- by stage: " + ", ".join(f"{stage} {stages[stage]}" for stage in (*STAGES, UNCLASSIFIED)
                                                    if stage in stages))
        for category, count in sorted(s["failure_reasons"].items(), key=lambda kv: (-kv[1], kv[0])):
            lines.append(f"- {category}: {count}")
            for example in s["failure_examples"].get(category, []):
                lines.append(f"    - {example}")
        outcomes = ", ".join(f"{k}: {v}" for k, v in sorted(s["paper_only_outcomes"].items(), key=lambda kv: -kv[1]))
        lines.append(f"- paper-only runs: {outcomes or 'none'}")
        for example in s["failure_examples"].get("false positive", []):
            lines.append(f"    - {example}")
        lines.append(f"- scenes settled longer before the robot looked: {s.get('n_settle_retried', 0)} of "
                     f"{s['n_runs']}; observed while still moving: {s.get('n_unsettled', 0)}")
        lines.append("")
    return "\n".join(lines) + "\n"


def _short(rate: dict[str, Any]) -> str:
    return "n/a" if rate["n"] == 0 else f"{100 * rate['value']:.0f}% ({rate['k']}/{rate['n']})"


def bar_plot(summary: dict[str, Any], path: Path) -> None:
    """Grouped bars (A_C, A_G, FPR) per segmenter with asymmetric Wilson-interval error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    segs = summary["segmenters"]
    metrics = list(METRICS)
    width = 0.8 / max(1, len(segs))
    fig, ax = plt.subplots(figsize=(2.2 + 1.6 * len(metrics) * max(1, len(segs)) * 0.5, 3.6))
    for i, (name, s) in enumerate(segs.items()):
        x = np.arange(len(metrics)) + (i - (len(segs) - 1) / 2) * width
        values = [s[m]["value"] if s[m]["n"] else np.nan for m in metrics]
        low = [s[m]["value"] - s[m]["low"] if s[m]["n"] else 0.0 for m in metrics]
        high = [s[m]["high"] - s[m]["value"] if s[m]["n"] else 0.0 for m in metrics]
        ax.bar(x, values, width, yerr=[low, high], capsize=3, label=name)
    ax.set_xticks(np.arange(len(metrics)), [METRIC_LABELS[m] for m in metrics])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel(f"rate (Wilson {int(100 * summary['confidence'])}% CI)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    save_figure(fig, path)


def montage(rows: list[dict[str, Any]], out: Path, name: str, path: Path, successes: int = MONTAGE_PER_KIND,
            failures: int = MONTAGE_PER_KIND, columns: int = MONTAGE_PER_KIND) -> bool:
    """Sample successes and failures of one segmenter from the per-trial thumbnails (camera view | predicted
    classes, the grasp pixel ringed), captioned with the run, the contaminant class, and for a failure its
    stage, category and measurements; a class-colour legend below. False if there is no thumbnail."""
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    def success(row):
        return bool(row["grasp_success"]) if not row["paper_only"] else not row["picked"]

    with_thumbs = [r for r in rows if r.get("thumbnail") and (out / r["thumbnail"]).is_file()]
    wins = [r for r in with_thumbs if r["status"] == "ok" and success(r)][:successes]
    losses = [r for r in with_thumbs if r["status"] == "ok" and not success(r)][:failures]
    if not wins and not losses:
        return False
    n_rows = sum(-(-len(group) // columns) for group in (wins, losses) if group)
    fig, axes = plt.subplots(n_rows, columns, figsize=(4.4 * columns, 3.6 * n_rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    slot = 0
    for kind, group in (("success", wins), ("failure", losses)):
        for i, row in enumerate(group):
            ax = axes.flat[slot + i]
            image = cv2.cvtColor(cv2.imread(str(out / row["thumbnail"])), cv2.COLOR_BGR2RGB)
            ax.imshow(image)
            what = "paper only" if row["paper_only"] else CLASS_NAMES[row["contaminant_class"]]
            title = f"{kind}: {row['run_id']} ({what})"
            if kind == "failure":
                category = row.get("failure_category") or "unclassified"
                stage = stage_of(category)
                detail = textwrap.shorten(str(row.get("failure_detail") or ""), width=110, placeholder="...")
                title += f"\n{stage + ': ' if stage else ''}{category}\n" + "\n".join(textwrap.wrap(detail, 52))
            ax.set_title(title, fontsize=7.5, loc="left")
        slot += -(-len(group) // columns) * columns if group else 0
    fig.legend(handles=[Patch(color=np.asarray(CLASS_COLORS[c]) / 255.0, label=CLASS_NAMES[c])
                        for c in range(len(CLASS_NAMES))], loc="lower center", ncol=len(CLASS_NAMES), fontsize=8,
               title="predicted class (right half of each picture; white ring: the grasp pixel)", title_fontsize=8)
    fig.suptitle(name)
    fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    save_figure(fig, path)
    return True


def write_report(rows: list[dict[str, Any]], out: str | Path, incomplete: str = "exclude") -> dict[str, Any]:
    """Write summary.json, summary.md, bars.png and montage_SEGMENTER.png into ``out``; return the summary."""
    out = Path(out)
    summary = summarize(rows, incomplete)
    manifest = out / "batch.json"
    summary["batch"] = json.loads(manifest.read_text()) if manifest.is_file() else None
    summary["files"] = {"summary_md": "summary.md", "bars": "bars.png", "montages": {}}
    bar_plot(summary, out / "bars.png")
    for name in summary["segmenters"]:
        file = f"montage_{safe_name(name)}.png"
        if montage([r for r in rows if r["segmenter"] == name], out, name, out / file):
            summary["files"]["montages"][name] = file
    write_text(out / "summary.md", summary_markdown(summary))
    write_json(out / "summary.json", summary)
    return summary
