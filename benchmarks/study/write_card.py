"""Ship the study's robot segmenters as the demo's models: copy each selected checkpoint into
models/segmenters/ and write its Markdown card (the command that made it, data, seed, selection, metrics).

    write_card.py --work WORK --out models/segmenters

Reads WORK/selection.json (collect_results.py select) and, for each role's sweep cell, its run.json,
summary.json and test.json. The demo's names: no_aug, wastegan_aug, semanticgan_aug.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from wastegan.atomic import copy_file, write_text
from wastegan.classes import CLASS_NAMES
from wastegan.data.stats import class_frequencies

DEMO_NAMES = {"no_aug": "no_aug", "wastegan": "wastegan_aug", "semanticgan": "semanticgan_aug"}
TEST_LABELS = {"test": "plant test", "lab": "lab test (domain shift)"}


def metrics_table(metrics: dict[str, dict[str, Any]]) -> list[str]:
    tests = list(metrics)
    lines = ["| class | " + " | ".join(TEST_LABELS.get(t, t) for t in tests) + " |",
             "|---|" + "---|" * len(tests)]
    for cls in CLASS_NAMES:
        cells = [metrics[t]["iou"].get(cls) for t in tests]
        lines.append(f"| {cls} | " + " | ".join("n/a" if v is None else f"{v:.3f}" for v in cells) + " |")
    lines.append("| **mIoU** | " + " | ".join(f"**{metrics[t]['miou']:.3f}**" for t in tests) + " |")
    return lines


def card(name: str, role: dict[str, Any], cell: Path, study: dict[str, Any]) -> str:
    config = json.loads((cell / "run.json").read_text())["config"]
    summary = json.loads((cell / "summary.json").read_text())
    result = json.loads((cell / "test.json").read_text())
    data = summary["data"]
    lines = [
        f"# Segmenter `{name}`",
        "",
        f"{config['arch']} / {config['encoder']} at {config['image_size']}², random initialisation (no "
        f"pretrained weights), {config['epochs']} epochs, batch {config['batch_size']}, AdamW lr {config['lr']} "
        f"wd {config['weight_decay']} with OneCycle, class weighting `{config['class_weighting']}`, seed "
        f"{summary['seed']}. Best validation mIoU {summary['best_val_miou']:.3f} (epoch {summary['best_epoch']}); "
        "this checkpoint holds those weights.",
        "",
        "## Data",
        "",
        f"- real: the {data['n_real']} rendered `plant` train frames of the study; validation on `plant` val",
    ]
    if data.get("synthetic"):
        freqs = class_frequencies(data["synthetic"])["frequencies"]
        contaminants = sum(freqs[c] for c in CLASS_NAMES[1:])
        lines.append(f"- synthetic: {data['n_synthetic']} pairs (ratio {role['ratio']:g}) from the `{role['source']}` "
                     f"GAN, trained {study['gan_steps']} steps of batch {study['gan_batch']} at "
                     f"{study['resolution']}² on the same real frames; contaminant classes cover "
                     f"{100 * contaminants:.3f}% of their mask pixels")
    lines += ["", "## Selection", "", f"Chosen without the test splits: {study_rule(role)}", "",
              "## Test metrics (full frames)", ""]
    lines += metrics_table(result["metrics"])
    lines += ["", "## How it was made", "", "```bash", study["command"], "```", "",
              f"It is the study's sweep cell `{role['source'] or 'real'}/ratio_{role['ratio']:g}/"
              f"seed_{summary['seed']}`; "
              "the study's RESULTS.md puts it among the other cells and seeds. A CPU-budget "
              "model (see the GAN training length there), not a converged one.", ""]
    return "\n".join(lines)


def study_rule(role: dict[str, Any]) -> str:
    if role["source"] in (None, "real"):
        return "the real-only cell of the first seed."
    return (f"ratio {role['ratio']:g} had the highest mean validation mIoU ({role['val_miou_mean']:.3f}) among the "
            f"{role['source']} ratios run at every seed; this is the first seed's checkpoint.")


def ship(work: Path, out: Path) -> list[Path]:
    selection = json.loads((work / "selection.json").read_text())
    study = json.loads((work / "study.json").read_text())
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for role_name, demo_name in DEMO_NAMES.items():
        role = selection["roles"].get(role_name)
        if role is None:
            raise SystemExit(f"error: {work / 'selection.json'} has no '{role_name}' role")
        checkpoint = Path(role["checkpoint"])
        copy_file(checkpoint, out / f"{demo_name}.pt")
        write_text(out / f"{demo_name}.md", card(demo_name, role, checkpoint.parent, study))
        written += [out / f"{demo_name}.pt", out / f"{demo_name}.md"]
        print(f"shipped {checkpoint} -> {out / demo_name}.pt (+ card)")
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True, help="the study's WORK folder")
    parser.add_argument("--out", type=Path, required=True, help="folder for the .pt files and cards")
    args = parser.parse_args()
    ship(args.work, args.out)


if __name__ == "__main__":
    main()
