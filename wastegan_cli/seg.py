"""``wastegan seg`` commands: train, eval, sweep."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import typer

from wastegan.data.layout import DatasetError
from wastegan.locking import LOCK_NAME, contents
from wastegan_cli.common import (
    AMP_HELP,
    DEVICE_HELP,
    check_out_dir,
    distributed,
    is_main_process,
    select_device,
    user_errors,
    writer_lock,
    wrote,
)

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)  # plain help: no names cut at 80 columns


def _parse_list(text: str, kind: type, option: str) -> list:
    try:
        return [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{option}: expected a comma-separated list of {kind.__name__}, got {text!r}") from None


def _parse_pairs(items: list[str], option: str) -> dict[str, str]:
    pairs = {}
    for item in items:
        name, sep, root = item.partition("=")
        if not sep:  # a bare ROOT is named after its folder
            name, root = Path(item).name, item
        if not name or not root:
            raise ValueError(f"{option} {item!r}: expected NAME=ROOT (or ROOT), e.g. wastegan=out/gan_set")
        if name in pairs:
            raise ValueError(f"{option}: name {name!r} given twice")
        pairs[name] = root
    return pairs


def _set_threads(threads: int | None) -> None:
    if threads is None:
        return
    if threads < 1:
        raise ValueError(f"--threads must be >= 1, got {threads}")
    import torch

    torch.set_num_threads(threads)


# What a run folder holds before its first epoch finished: the record of the request, no weights yet.
_RUN_RECORDS = ("run.json", "config.yaml")


def _forget_unstarted_run(out: Path, remove_folder: bool) -> None:
    """After a failed start in a folder that was new or empty: remove the run records the attempt wrote
    (no weights were saved), so the next attempt is a new run, not a forced --resume."""
    if not out.is_dir() or any((out / name).exists() for name in ("last.pt", "best.pt")):
        return
    for name in _RUN_RECORDS:
        (out / name).unlink(missing_ok=True)
    if remove_folder and not contents(out):
        (out / LOCK_NAME).unlink(missing_ok=True)
        out.rmdir()


@app.command()
@user_errors
def train(
    real: Path = typer.Option(..., help="Real labeled dataset root (train split; val split used if present)."),
    synthetic: Path | None = typer.Option(None, help="Synthetic (generated) dataset root."),
    ratio: float = typer.Option(0.0, help="Synthetic frames per real frame (e.g. 0, 1, 2.5, 5, 10, 25)."),
    arch: str | None = typer.Option(None, help="Head: Unet or DeepLabV3Plus (default: the preset's)."),
    encoder: str | None = typer.Option(None, help="Encoder, e.g. resnet50, efficientnet-b0, "
                                                     "tu-mobilenetv3_large_100, tu-mobilevitv2_100."),
    out: Path = typer.Option(..., help="Run folder (must be new or empty, unless --resume)."),
    preset: str = typer.Option("default", help="Preset name (default, tiny) or a YAML file."),
    epochs: int | None = typer.Option(None, help="Override the preset's epochs."),
    epoch_size: str | None = typer.Option(None, help="Override the preset's epoch size: 'all' (every real and "
                                                     "synthetic patch) or 'real' (the real frames' patch count "
                                                     "from the mixed pool: the same steps at every ratio)."),
    scale: int | None = typer.Option(None, help="Override the preset's scale (short side of the frames, px)."),
    crop: int | None = typer.Option(None, help="Override the preset's training crop (px)."),
    batch_size: int | None = typer.Option(None, help="Override the preset's batch size (per process under "
                                                     "torchrun: the global batch is nproc x this)."),
    seed: int | None = typer.Option(None, help="Seed (model init, crops, synthetic sample)."),
    encoder_weights: str | None = typer.Option(None, help="'imagenet' (the installed ImageNet weights of "
                                                         "the encoder, e.g. tu-tf_efficientnet_lite0), 'none' "
                                                         "(random init) or a local file; never a download."),
    init_from: Path | None = typer.Option(None, help="Start from this segmenter checkpoint (fine-tune)."),
    resume: bool = typer.Option(False, help="Continue the run in --out from its last checkpoint."),
    threads: int | None = typer.Option(None, help="torch CPU threads."),
    device: str = typer.Option("auto", help=DEVICE_HELP),
    amp: bool = typer.Option(False, help=AMP_HELP),
) -> None:
    """Train a segmenter on real (+ ratio x synthetic) frames (one process, or one per GPU under torchrun)."""

    from wastegan.seg.models import describe_encoder_weights
    from wastegan.seg.train import load_preset, train_segmenter

    _set_threads(threads)
    check_out_dir(out)
    if not math.isfinite(ratio) or ratio < 0:
        raise ValueError(f"--ratio must be a number >= 0 (synthetic frames per real frame), got {ratio:g}")
    cfg = load_preset(preset, arch=arch, encoder=encoder, epochs=epochs, epoch_size=epoch_size, scale=scale,
                      crop=crop, batch_size=batch_size, seed=seed,
                      encoder_weights=encoder_weights)
    if cfg.encoder_weights == "none":
        cfg = dataclasses.replace(cfg, encoder_weights=None)
    dev = select_device(device, amp)
    if is_main_process():
        print(f"model {cfg.arch} / {cfg.encoder} at scale {cfg.scale} on {cfg.crop}² crops; encoder weights: "
              f"{describe_encoder_weights(cfg.encoder, cfg.encoder_weights)}")
    existed = out.exists()
    fresh = not resume and not (existed and contents(out))
    try:
        with writer_lock(out), distributed(dev) as ctx:
            summary = train_segmenter(cfg, real, out, synthetic=synthetic, ratio=ratio, resume=resume,
                                      init_from=init_from, device=dev, amp=amp, dist=ctx)
    except (DatasetError, FileNotFoundError, ValueError):
        if fresh and is_main_process():  # bad input found after the run folder was started
            _forget_unstarted_run(out, remove_folder=not existed)
        raise
    if not ctx.is_main:
        return
    val = summary["best_val_miou"]
    print(f"best val mIoU: {'n/a (no val split)' if val is None else f'{val:.4f}'} (epoch {summary['best_epoch']})")
    wrote("checkpoint", summary["checkpoint"])
    wrote("summary", out / "summary.json")


@app.command("eval")
@user_errors
def eval_(
    checkpoint: Path = typer.Option(..., help="Segmenter checkpoint (best.pt of a run)."),
    data: Path = typer.Option(..., help="Dataset root."),
    split: str = typer.Option("test", help="Split to evaluate."),
    out: Path | None = typer.Option(None, help="Folder for metrics.json and metrics.md "
                                                   "(default: eval_SPLIT beside the checkpoint)."),
    device: str = typer.Option("auto", help=DEVICE_HELP),
) -> None:
    """mIoU, per-class IoU and pixel accuracy of a checkpoint on a split (full frames, native size)."""
    from wastegan.seg.eval import evaluate, markdown_table

    out = out or checkpoint.parent / f"eval_{split}"
    check_out_dir(out)
    result = evaluate(checkpoint, data, split, out, device=select_device(device))
    print(markdown_table(result))
    wrote("metrics", out / "metrics.json")
    wrote("table", out / "metrics.md")


@app.command()
@user_errors
def calibrate(
    checkpoint: Path = typer.Option(..., help="Segmenter checkpoint (best.pt of a run, or an older file)."),
    data: Path = typer.Option(..., help="Dataset root holding the held-out frames to fit on."),
    split: str = typer.Option("val", help="Split to fit on (never the test split you report)."),
    out: Path | None = typer.Option(None, help="Checkpoint to write (default: overwrite --checkpoint, "
                                                   "atomically)."),
    precision: float = typer.Option(0.9, help="Region precision the operating point must reach."),
) -> None:
    """Fit a checkpoint's softmax temperature and its operating point (the region score threshold the grasp
    selector uses by default) on held-out frames; training does both itself."""
    from wastegan.seg.calibration import calibrate_checkpoint

    if not 0.0 < precision <= 1.0:
        raise ValueError(f"--precision must be in (0, 1], got {precision:g}")
    target = out or checkpoint
    result = calibrate_checkpoint(checkpoint, data, target, split, precision)
    c, p = result["calibration"], result["operating_point"]
    print(f"temperature {c['temperature']:.3f} (ECE {c['ece_before']:.4f} -> {c['ece_after']:.4f}); region "
          f"threshold {p['region_threshold']:.2f}: precision {p['precision']:.3f} (target {p['target_precision']:g}"
          f"{'' if p['target_met'] else ', not reached'}), recall {p['recall']:.3f}, {p['regions']} regions on {split}")
    wrote("checkpoint", target)


@app.command()
@user_errors
def sweep(
    real: Path = typer.Option(..., help="Real labeled dataset root (train/val/test splits)."),
    synthetic: list[str] = typer.Option([], help="Synthetic source as NAME=ROOT or ROOT (repeatable)."),
    ratios: str = typer.Option("0,1,2.5,5,10,25", help="Comma-separated synthetic ratios (0 = real only)."),
    out: Path = typer.Option(..., help="Sweep folder (re-running resumes; done cells are skipped)."),
    seeds: str = typer.Option("0", help="Comma-separated seeds, e.g. 0,1,2."),
    model: list[str] = typer.Option([], help="ARCH:ENCODER (repeatable; default: the preset's model)."),
    preset: str = typer.Option("default", help="Preset name (default, tiny) or a YAML file."),
    epochs: int | None = typer.Option(None, help="Override the preset's epochs."),
    finetune: bool = typer.Option(False, help="Start ratio > 0 cells from the real-only checkpoint."),
    test: list[str] = typer.Option([], help="Extra test set as NAME=ROOT (its test split; repeatable)."),
    threads: int | None = typer.Option(None, help="torch CPU threads."),
    device: str = typer.Option("auto", help=DEVICE_HELP + " With --executor ray: each cell's device, where auto "
                                                          "(or cuda) is the GPU Ray gave the cell."),
    executor: str = typer.Option("local", help="local (cells one after another here) or ray (cells as Ray tasks "
                                               "spread over the GPUs of the machine or cluster)."),
    gpus_per_cell: float = typer.Option(1.0, help="With --executor ray: GPUs each cell asks for (a fraction "
                                                  "shares a GPU; 0 = CPU cells)."),
    address: str | None = typer.Option(None, help="With --executor ray: the Ray cluster (default: a local Ray)."),
) -> None:
    """The augmentation-ratio study: one model per (model, source, ratio, seed), table and plots."""
    from wastegan.seg.sweep import run_sweep
    from wastegan.seg.train import load_preset

    _set_threads(threads)
    check_out_dir(out)
    cfg = load_preset(preset, epochs=epochs)
    if executor == "local":
        device = str(select_device(device))
    run_sweep(cfg, real, _parse_pairs(synthetic, "--synthetic"), _parse_list(ratios, float, "--ratios"), out,
              models=model or None, seeds=_parse_list(seeds, int, "--seeds"), finetune=finetune,
              extra_tests=_parse_pairs(test, "--test"), device=device, executor=executor,
              gpus_per_cell=gpus_per_cell, address=address)
    wrote("results", out / "results.json")
    wrote("table", out / "results.md")
    wrote("plot", out / "miou_vs_ratio.png")
    wrote("class frequencies", out / "class_frequencies.png")
