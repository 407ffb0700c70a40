"""Write the Markdown card of a shipped segmenter: the commands that produced it, data, seed, metrics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from wastegan.atomic import write_text
from wastegan.classes import CLASS_NAMES

SOURCES = {"no_aug": None, "wastegan_aug": "wastegan", "semanticgan_aug": "semanticgan"}


def card(name: str, run: Path, metrics: dict, work: str, steps: int, ratio: float, size: int) -> str:
    info = json.loads((run / "run.json").read_text())
    summary_path = run / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    cfg = info["config"]
    source = SOURCES.get(name)
    lines = [
        f"# Segmenter `{name}`",
        "",
        f"{cfg['arch']} / {cfg['encoder']} at {cfg['image_size']}², random initialisation (no pretrained "
        f"weights), trained {cfg['epochs']} epochs, batch {cfg['batch_size']}, AdamW lr {cfg['lr']} "
        f"wd {cfg['weight_decay']} OneCycle, class weighting `{cfg['class_weighting']}`, seed {cfg['seed']}.",
        "",
        "## Data",
        "",
        f"- real: 100 rendered `plant` train frames (`wastegan data render --domain plant --split train --n 100 "
        f"--seed {cfg['seed']}`), validation on 40 `plant` val frames",
    ]
    if source:
        from wastegan.data.stats import class_frequencies

        freqs = class_frequencies(Path(work) / f"synthetic_{source}")["frequencies"]
        contaminants = 1.0 - freqs["background"]
        lines.append(f"- synthetic: {round(ratio * 100)} pairs ({ratio} x real) from the `{source}` GAN trained "
                     f"{steps} steps at {size}² on the same 100 frames; contaminant classes cover "
                     f"{100 * contaminants:.3f}% of their mask pixels")
    lines += [
        "",
        "## Test metrics (plant test split, full frames)",
        "",
        f"mIoU **{metrics['miou']:.3f}**, pixel accuracy {metrics['pixel_accuracy']:.3f}; "
        f"best validation mIoU {summary.get('best_val_miou', float('nan')):.3f}.",
        "",
        "| class | IoU |",
        "|---|---|",
    ]
    for cls in CLASS_NAMES:
        iou = metrics["iou"].get(cls) if isinstance(metrics["iou"], dict) else None
        lines.append(f"| {cls} | {'n/a' if iou is None else f'{iou:.3f}'} |")
    lines += [
        "",
        "## How it was made",
        "",
        "```bash",
        f"WORK={work} STEPS={steps} RATIO={ratio} SIZE={size} bash benchmarks/study/make_demo_models.sh",
        "```",
        "",
        "These are small CPU-budget models for the demo, not converged ones: the GANs saw only "
        f"{steps} steps. The full study is benchmarks/study/reproduce.sh (benchmarks/study/README.md).",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--name", required=True, choices=sorted(SOURCES))
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--eval", type=Path, required=True)
    parser.add_argument("--work", required=True)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--ratio", type=float, required=True)
    parser.add_argument("--size", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    metrics = json.loads(args.eval.read_text())
    write_text(args.out, card(args.name, args.run, metrics, args.work, args.steps, args.ratio, args.size))
    print(f"wrote card: {args.out}")


if __name__ == "__main__":
    main()
