"""Compare segmenter training runs: a Markdown table of their figures and a plot of their learning curves.

Each run is a ``seg train`` folder with ``summary.json`` and ``metrics.jsonl``, and optionally the
``seg eval`` results of plant test and lab test in ``eval_plant/`` and ``eval_lab/`` (``metrics.json``).
Runs given as NAME=DIR; the same NAME given several times (seeds of one recipe) is reported as
mean ± sample std, with the per-seed values beside it.

    .venv/bin/python benchmarks/segmenter_runs.py --run lite2=runs/s0 --run lite2=runs/s1 ... \
        --plot docs/figures/segmenter_epochs.png --markdown out/segmenter_runs.md
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import OrderedDict
from pathlib import Path

from wastegan.atomic import save_figure, write_json, write_text
from wastegan.classes import CLASS_NAMES


def read_run(folder: Path) -> dict:
    """A run's figures; a folder with ``seg eval`` results only (a shipped checkpoint evaluated) has no
    training figures."""
    summary = json.loads((folder / "summary.json").read_text()) if (folder / "summary.json").is_file() else {}
    metrics = folder / "metrics.jsonl"
    curve = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()] if metrics.is_file() else []
    row = {"folder": str(folder), "best_val": summary.get("best_val_miou"), "best_epoch": summary.get("best_epoch"),
           "epochs": summary.get("epochs"), "train_s": summary.get("train_seconds"),
           "ece": (summary.get("calibration") or {}).get("ece_after"),
           "region_threshold": (summary.get("operating_point") or {}).get("region_threshold"),
           "curve": [(r["epoch"], r["val_miou"]) for r in curve]}
    for split in ("plant", "lab"):
        path = folder / f"eval_{split}" / "metrics.json"
        if path.is_file():
            m = json.loads(path.read_text())
            row[f"{split}_miou"] = m["miou"]
            row[f"{split}_iou"] = m["iou"]
            if split == "plant":
                row["plant_ece"] = m.get("ece")
    return row


def fmt(values: list[float | None], digits: int = 3) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "n/a"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.mean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", action="append", required=True, help="NAME=RUN_FOLDER (repeat; a name repeated "
                                                                       "for the seeds of one recipe)")
    parser.add_argument("--plot", type=Path, help="PNG of the validation mIoU per epoch")
    parser.add_argument("--markdown", type=Path, help="Markdown table to write")
    parser.add_argument("--json", type=Path, help="JSON of every run's figures")
    args = parser.parse_args(argv)
    groups: OrderedDict[str, list[dict]] = OrderedDict()
    for item in args.run:
        name, sep, folder = item.partition("=")
        if not sep:
            raise SystemExit(f"error: --run {item!r}: expected NAME=RUN_FOLDER")
        groups.setdefault(name, []).append(read_run(Path(folder)))
    contaminants = CLASS_NAMES[1:5]
    lines = ["| recipe | runs | val mIoU | plant test mIoU | " + " | ".join(contaminants) + " | lab test mIoU | "
             "plant ECE | region threshold | train s |",
             "|---" * (9 + len(contaminants)) + "|"]
    for name, runs in groups.items():
        per_class = [fmt([r.get("plant_iou", {}).get(c) for r in runs]) for c in contaminants]
        lines.append(f"| {name} | {len(runs)} | {fmt([r['best_val'] for r in runs])} | "
                     f"{fmt([r.get('plant_miou') for r in runs])} | " + " | ".join(per_class) +
                     f" | {fmt([r.get('lab_miou') for r in runs])} | {fmt([r.get('plant_ece') for r in runs], 4)} | "
                     f"{fmt([r.get('region_threshold') for r in runs], 2)} | {fmt([r['train_s'] for r in runs], 0)} |")
        if len(runs) > 1:
            lines.append(f"| {name}, per seed | | " + ", ".join(f"{r['best_val'] or float('nan'):.3f}" for r in runs)
                         + " | " +
                         ", ".join(f"{r.get('plant_miou', float('nan')):.3f}" for r in runs) + " | " +
                         " | ".join(", ".join(f"{r.get('plant_iou', {}).get(c, float('nan')):.3f}" for r in runs)
                                    for c in contaminants) + " | " +
                         ", ".join(f"{r.get('lab_miou', float('nan')):.3f}" for r in runs) + " | | | |")
    table = "\n".join(lines)
    print(table)
    if args.markdown:
        write_text(args.markdown, table + "\n")
    if args.json:
        write_json(args.json, {name: runs for name, runs in groups.items()})
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9, 5))
        for i, (name, runs) in enumerate(groups.items()):
            for j, r in enumerate(runs):
                if not r["curve"]:
                    continue
                epochs, values = zip(*r["curve"])
                ax.plot(epochs, values, color=f"C{i % 10}", lw=1.2, alpha=0.9 if j == 0 else 0.5,
                        label=name.replace("**", "") if j == 0 else None)
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation mIoU (plant val)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
