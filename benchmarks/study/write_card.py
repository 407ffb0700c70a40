"""Ship segmenters as the demo's models: copy each checkpoint into models/segmenters/ with float16 weights
(``write_half_precision_checkpoint``: half the bytes, the same network) and write its Markdown card
(the commands that made it, data, seed, calibration, selection, metrics).

    write_card.py --work WORK --out models/segmenters                       # the study's robot segmenters
    write_card.py --run no_aug=RUN --run wastegan_aug=RUN2 ... --test test=PLANT --test lab=LAB \
                  --out models/segmenters                                   # single `seg train` runs

With --work it reads WORK/selection.json (collect_results.py select) and, for each role's sweep cell, its
run.json, summary.json and test.json. With --run it reads each run folder's run.json and summary.json,
evaluates best.pt on the test splits given (test.json in the run folder, reused when present) and
reconstructs the commands from the run, the synthetic set's meta.json and its GAN's run folder. The
demo's names: no_aug, wastegan_aug, semanticgan_aug.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from wastegan.atomic import write_text
from wastegan.classes import CLASS_NAMES
from wastegan.data.stats import class_frequencies
from wastegan.seg.infer import write_half_precision_checkpoint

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


def loss_text(config: dict[str, Any]) -> str:
    """The training loss of a run's config, as the card states it."""
    power = config.get("class_weight_power", 1.0)
    text = f"cross-entropy weighted `{config['class_weighting']}`" + (f" ^ {power:g}" if power != 1.0 else "")
    region = config.get("region_loss", "none")
    if region != "none":
        text += f" + {config.get('region_loss_weight', 1.0):g} × {'Dice' if region == 'dice' else 'Lovász-softmax'}"
    return text


def init_text(config: dict[str, Any]) -> str:
    """How the run's encoder started and was fine-tuned, as the card states it."""
    weights = config.get("encoder_weights")
    if weights == "imagenet":
        scale = config.get("encoder_lr_scale", 1.0)
        return (f"encoder from the installed ImageNet weights (`--encoder-weights imagenet`; wastegan.pretrained), "
                f"fine-tuned at {scale:g} x the decoder's learning rate")
    return "random initialisation (no pretrained weights)" if weights is None else f"encoder weights from {weights}"


def card(name: str, role: dict[str, Any], cell: Path, study: dict[str, Any]) -> str:
    config = json.loads((cell / "run.json").read_text())["config"]
    summary = json.loads((cell / "summary.json").read_text())
    result = json.loads((cell / "test.json").read_text())
    data = summary["data"]
    lines = [
        f"# Segmenter `{name}`",
        "",
        f"{config['arch']} / {config['encoder']} at scale {config['scale']} (frames resized to that short side) on "
        f"{config['crop']}² training patches, {config['crops_per_frame']} per frame per epoch; {init_text(config)}, "
        f"{config['epochs']} epochs, batch {config['batch_size']}, AdamW lr {config['lr']} "
        f"wd {config['weight_decay']} with OneCycle, loss {loss_text(config)}, seed {summary['seed']}. "
        f"Best validation mIoU {summary['best_val_miou']:.3f} (epoch {summary['best_epoch']}); "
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
                     f"{study['crop']}² patches at scale {study['seg_scale']} on the same real frames; contaminant "
                     f"classes cover "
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
        write_half_precision_checkpoint(checkpoint, out / f"{demo_name}.pt")
        write_text(out / f"{demo_name}.md", card(demo_name, role, checkpoint.parent, study))
        written += [out / f"{demo_name}.pt", out / f"{demo_name}.md"]
        print(f"shipped {checkpoint} -> {out / demo_name}.pt (+ card)")
    return written


def run_metrics(run: Path, tests: dict[str, Path]) -> dict[str, Any]:
    """{test name: {miou, iou}} of run/best.pt on each test root's test split (cached in run/test.json)."""
    from wastegan.atomic import write_json
    from wastegan.hashing import file_sha256
    from wastegan.seg.eval import evaluate

    cache = run / "test.json"
    saved = json.loads(cache.read_text()) if cache.is_file() else {"metrics": {}}
    for name, root in tests.items():
        # the set's meta.json (its world preset, seeds and sizes) tells a re-rendered set at the same path apart
        meta = file_sha256(Path(root) / "meta.json") if (Path(root) / "meta.json").is_file() else None
        kept = saved["metrics"].get(name)
        if kept is None or kept.get("data") != str(root) or kept.get("meta_sha256") != meta:
            done = run / f"eval_{name}" / "metrics.json"  # a `seg eval --out RUN/eval_NAME` of the same data
            result = json.loads(done.read_text()) if done.is_file() else None
            stale = result is not None and meta is not None and \
                done.stat().st_mtime < (Path(root) / "meta.json").stat().st_mtime  # evaluated before a re-render
            if result is None or stale or Path(result["data"]).resolve() != Path(root).resolve():
                result = evaluate(run / "best.pt", root, "test", progress=False)
            saved["metrics"][name] = {k: result[k] for k in ("miou", "iou", "ece", "ece_uncalibrated", "frames")}
            saved["metrics"][name].update(data=str(root), meta_sha256=meta)
            write_json(cache, saved)
    return saved["metrics"]


def commands_for(run: Path) -> list[str]:
    """The wastegan commands that made a `seg train` run: GAN training and generation first, if any."""
    record = json.loads((run / "run.json").read_text())
    data, config = record["data"], record["config"]
    commands = []
    if data.get("synthetic"):
        meta = json.loads((Path(data["synthetic"]) / "meta.json").read_text())
        gen = meta["generation"]
        gan_run = Path(gen["checkpoint"]).parent
        export = []
        if (gan_run / "summary.json").is_file():
            gan_summary = json.loads((gan_run / "summary.json").read_text())
        else:  # a sampler file of `gan export`: its own bookkeeping says how it was trained
            from wastegan.torch_files import load_torch_file

            sampler = load_torch_file(gen["checkpoint"], "WasteGAN sampler file")
            gan_summary = {k: sampler.get(k) for k in ("data_root", "preset", "seed")} | {"steps": sampler["step"]}
            gan_run = Path("RUN")
            prior = f" --mask-prior {sampler['mask_prior']['data']}" if sampler.get("mask_prior") else ""
            export = [f"wastegan gan export --checkpoint {gan_run}/checkpoint.pt --weights {sampler['weights']}{prior} "
                      f"--out {gen['checkpoint']}"]
        extra = "".join(f" {flag} {gan_summary[key]}" for flag, key in (("--unlabeled", "unlabeled_root"),
                                                                       ("--kid-features", "kid_features"))
                        if gan_summary.get(key))
        train = (f"wastegan gan train --data {gan_summary['data_root']} --preset {gan_summary['preset']} --steps "
                 f"{gan_summary['steps']} --seed {gan_summary['seed']}{extra} --out {gan_run}")
        weights = "" if export else f" --weights {gen.get('generator', 'ema')}"
        commands += [train, *export, f"wastegan gan generate --checkpoint {gen['checkpoint']} --n {gen['n']} --seed "
                                     f"{gen['seed']}{weights} --out {data['synthetic']}"]
    synthetic = f" --synthetic {data['synthetic']} --ratio {data['ratio']:g}" if data.get("synthetic") else ""
    if data.get("synthetic") and config.get("epoch_size", "all") != "all":
        synthetic += f" --epoch-size {config['epoch_size']}"
    commands.append(f"wastegan seg train --real {data['real']}{synthetic} --seed {config['seed']} --out {run}"
                    "  # the default preset (docs/SEGMENTER.md)")
    return commands


def run_card(name: str, run: Path, tests: dict[str, Path]) -> str:
    config = json.loads((run / "run.json").read_text())["config"]
    summary = json.loads((run / "summary.json").read_text())
    data = summary["data"]
    calibration = summary.get("calibration") or {}
    lines = [
        f"# Segmenter `{name}`", "",
        f"{config['arch']} / {config['encoder']} at scale {config['scale']} (frames resized to that short side; "
        f"inference on the whole frame) trained on {config['crop']}² patches, {config['crops_per_frame']} per frame "
        f"per epoch (scale jitter {config['scale_jitter']}, contaminant-centred with probability "
        f"{config['focus_prob']}); {init_text(config)}; colour augmentation `{config.get('photometric', 'mild')}`; "
        f"{config['epochs']} epochs, batch {config['batch_size']}, AdamW lr {config['lr']} wd "
        f"{config['weight_decay']} with OneCycle, class weighting `{config['class_weighting']}`, seed "
        f"{summary['seed']}. Best validation mIoU "
        f"{summary['best_val_miou']:.3f} (epoch {summary['best_epoch']}); this checkpoint holds those weights.",
    ]
    if calibration:
        lines += ["", f"Softmax temperature {calibration['temperature']:.3f}, fitted on the validation split "
                      f"(validation ECE {calibration['ece_before']:.3f} -> {calibration['ece_after']:.3f}); the "
                      "checkpoint's logits are divided by it, so a softmax threshold is a probability."]
    point = summary.get("operating_point")
    if point:
        lines += ["", f"Operating point: region threshold {point['region_threshold']:.2f}, the lowest at which "
                      f"{100 * point['precision']:.0f} % (target {100 * point['target_precision']:.0f} %) of the "
                      f"{point['regions_kept']} decided regions kept on the validation frames are right (recall "
                      f"{point['recall']:.2f} of the right ones); the robot cell's grasp selector uses it unless "
                      "`region_threshold` is set."]
    lines += ["", "## Data", "", f"- real: the {data['n_real']} frames of `{data['real']}` (train split); "
              "validation on its val split"]
    if data.get("synthetic"):
        freqs = class_frequencies(data["synthetic"])["frequencies"]
        contaminants = sum(freqs[c] for c in CLASS_NAMES[1:])
        lines.append(f"- synthetic: {data['n_synthetic']} generated pairs (ratio {data['ratio']:g}) from "
                     f"`{data['synthetic']}`; contaminant classes cover {100 * contaminants:.2f}% of their mask "
                     f"pixels")
    metrics = run_metrics(run, tests)
    lines += ["", "## Test metrics (full frames)", ""] + metrics_table(metrics)
    lines += ["", "ECE with the temperature: " + ", ".join(
        f"{TEST_LABELS.get(t, t)} {m['ece']:.3f} (without: {m['ece_uncalibrated']:.3f})" for t, m in metrics.items())]
    lines += ["", "## How it was made", "", "```bash", *commands_for(run), "```", ""]
    return "\n".join(lines)


def ship_runs(runs: dict[str, Path], tests: dict[str, Path], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, run in runs.items():
        card_text = run_card(name, run, tests)
        write_half_precision_checkpoint(run / "best.pt", out / f"{name}.pt")
        write_text(out / f"{name}.md", card_text)
        written += [out / f"{name}.pt", out / f"{name}.md"]
        print(f"shipped {run / 'best.pt'} -> {out / name}.pt (+ card)")
    return written


def _pairs(values: list[str], option: str) -> dict[str, Path]:
    pairs = {}
    for value in values:
        name, sep, path = value.partition("=")
        if not sep or not name:
            raise SystemExit(f"error: {option} expects NAME=PATH, got {value!r}")
        pairs[name] = Path(path)
    return pairs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, help="the study's WORK folder")
    parser.add_argument("--run", action="append", default=[], help="NAME=RUN_FOLDER of a `seg train` run")
    parser.add_argument("--test", action="append", default=[], help="NAME=ROOT test set for --run cards")
    parser.add_argument("--out", type=Path, required=True, help="folder for the .pt files and cards")
    args = parser.parse_args()
    if (args.work is None) == (not args.run):
        raise SystemExit("error: give either --work or --run NAME=RUN (one or more)")
    if args.work is not None:
        ship(args.work, args.out)
    else:
        ship_runs(_pairs(args.run, "--run"), _pairs(args.test, "--test"), args.out)


if __name__ == "__main__":
    main()
