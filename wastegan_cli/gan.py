"""`wastegan gan` commands: train WasteGAN / its baselines and generate synthetic image+mask pairs."""

from __future__ import annotations

from pathlib import Path

import typer

from wastegan_cli.common import (
    AMP_HELP,
    DEVICE_HELP,
    check_out_dir,
    check_out_file,
    distributed,
    read_json_file,
    select_device,
    user_errors,
    writer_lock,
    wrote,
)

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)  # plain help: no names cut at 80 columns


@app.command("train")
@user_errors
def train(
    data: Path = typer.Option(..., "--data", help="Labeled dataset ROOT (uses ROOT/train)."),
    preset: str | None = typer.Option(None, "--preset",
                                      help="Preset name (see wastegan/gan/presets) or a YAML path "
                                           "(default wastegan; with --resume the checkpoint's)."),
    steps: int = typer.Option(..., "--steps", help="Total training steps (a resumed run continues to this)."),
    out: Path = typer.Option(..., "--out", help="Run folder: checkpoint.pt, config.yaml, samples/, losses.json."),
    resume: bool = typer.Option(False, "--resume", help="Continue from OUT/checkpoint.pt."),
    resolution: int | None = typer.Option(None, "--resolution",
                                          help="Override model.resolution, the patch size (power of 2)."),
    scale: int | None = typer.Option(None, "--scale",
                                     help="Override model.scale, the short side of the frames patches are cut from."),
    kid_features: Path | None = typer.Option(None, "--kid-features",
                                             help="A real-only segmenter checkpoint whose encoder gives the KID "
                                                  "features in metrics.jsonl (none: no KID while training)."),
    threads: int | None = typer.Option(None, "--threads", help="torch CPU threads."),
    seed: int = typer.Option(0, "--seed", help="Seed of initialisation, data order, latents."),
    unlabeled: Path | None = typer.Option(None, "--unlabeled",
                                          help="Extra unlabeled images (ROOT/train/data) for D_rgb."),
    batch_size: int | None = typer.Option(None, "--batch-size",
                                          help="Override train.batch_size (per process under torchrun: the "
                                               "global batch is nproc x this)."),
    device: str = typer.Option("auto", "--device", help=DEVICE_HELP),
    amp: bool = typer.Option(False, "--amp", help=AMP_HELP),
) -> None:
    """Train a GAN preset on ROOT/train (one process, or one per GPU under torchrun: README, "GPUs")."""
    from wastegan.gan.perf import reuse_freed_memory

    check_out_dir(out)
    reuse_freed_memory()
    if steps < 1:
        raise ValueError(f"--steps must be >= 1, got {steps}")
    if threads is not None:
        if threads < 1:
            raise ValueError(f"--threads must be >= 1, got {threads}")
        import torch

        torch.set_num_threads(threads)
    if kid_features is not None and not kid_features.is_file():
        raise FileNotFoundError(f"--kid-features: segmenter checkpoint not found: {kid_features}")
    dev = select_device(device, amp)
    with writer_lock(out), distributed(dev) as ctx:
        _train(data, preset, steps, out, resume, resolution, scale, kid_features, seed, unlabeled, batch_size, dev,
               amp, ctx)


def _train(data, preset, steps, out, resume, resolution, scale, kid_features, seed, unlabeled, batch_size, device,
           amp, ctx) -> None:
    from wastegan.config import to_dict
    from wastegan.gan.config import load_preset
    from wastegan.gan.train import CHECKPOINT_NAME, GanTrainer

    overrides: dict = {}
    model_overrides = {k: v for k, v in (("resolution", resolution), ("scale", scale)) if v is not None}
    if model_overrides:
        overrides["model"] = model_overrides
    if batch_size is not None:
        overrides["train"] = {"batch_size": batch_size}
    if resume:
        from wastegan.gan.train import load_checkpoint

        recorded = load_checkpoint(out / CHECKPOINT_NAME)["data_root"]
        if Path(recorded).resolve() != data.resolve():
            raise ValueError(f"{out / CHECKPOINT_NAME}: the run was trained on --data {recorded}, not {data}; a "
                             f"resumed run must see the same data (choose another --out for a new run)")
        trainer = GanTrainer.resume(out, data_root=data, unlabeled_root=unlabeled, device=device, amp=amp, dist=ctx)
        if preset is not None or overrides:
            # Only a config identical to the checkpoint's continues the same run.
            base = load_preset(preset or trainer.cfg.name, overrides)
            asked, have = to_dict(base), to_dict(trainer.cfg)
            changed = sorted(f"{sec}.{k}" for sec, vals in asked.items() if isinstance(vals, dict)
                             for k, v in vals.items() if have[sec].get(k) != v)
            if changed or asked["name"] != have["name"]:
                raise ValueError(f"{out / CHECKPOINT_NAME}: its config differs from the requested one "
                                 f"({', '.join(changed) or 'preset name'}); resume without changing the config")
        if ctx.is_main:
            print(f"resuming {out / CHECKPOINT_NAME} at step {trainer.step}")
    else:
        if (out / CHECKPOINT_NAME).exists():
            raise ValueError(f"{out / CHECKPOINT_NAME} already exists; pass --resume to continue it "
                             f"or choose another --out")
        trainer = GanTrainer(load_preset(preset or "wastegan", overrides), data, out, seed=seed,
                             unlabeled_root=unlabeled, kid_features=kid_features, device=device, amp=amp, dist=ctx)
    if trainer.monitor is not None:
        print(f"metrics: {out / 'metrics.jsonl'}, curves: {out / 'training.png'}, samples: {out / 'samples'}")
    summary = trainer.train(steps)
    if not ctx.is_main:
        return
    rate = "no step run" if summary["seconds_per_step"] is None else f"{summary['seconds_per_step']:.3f} s/step"
    print(f"{summary['steps']} steps, {rate}; {summary['perceptual_note']}")
    wrote("checkpoint", summary["checkpoint"])
    wrote("summary", out / "summary.json")
    wrote("samples", out / "samples")
    if trainer.monitor is not None:
        wrote("metrics", out / "metrics.jsonl")
        wrote("curves", out / "training.png")


@app.command("train-many")
@user_errors
def train_many(
    plan: Path = typer.Option(..., "--plan", help="YAML with `runs:`, a list of {out, data, steps, preset, seed, "
                                                  "unlabeled, kid_features, overrides} (wastegan.remote.GanRun)."),
    executor: str = typer.Option("ray", "--executor", help="ray (every run a Ray task) or local (one after another)."),
    gpus_per_run: float = typer.Option(1.0, "--gpus-per-run", help="GPUs each Ray task asks for (0 = CPU)."),
    address: str | None = typer.Option(None, "--address", help="A Ray cluster (default: a local Ray)."),
    device: str = typer.Option("auto", "--device", help=DEVICE_HELP + " In a Ray task auto is the task's GPU."),
    amp: bool = typer.Option(False, "--amp", help=AMP_HELP),
) -> None:
    """Several GAN runs at once, as Ray tasks spread over the GPUs of a machine or cluster (each continues
    its checkpoint when it has one)."""
    from wastegan.remote import load_plan, train_gan_runs

    if not plan.is_file():
        raise FileNotFoundError(f"--plan: {plan} not found")
    for summary in train_gan_runs(load_plan(plan).runs, executor, gpus_per_run, address, device, amp):
        wrote("checkpoint", summary["checkpoint"])


@app.command("generate")
@user_errors
def generate(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="A checkpoint.pt written by `wastegan gan train`, or "
                                                              "a sampler file of `gan export` (its one generator)."),
    n: int = typer.Option(..., "--n", help="Number of image/mask pairs."),
    out: Path = typer.Option(..., "--out", help="Dataset ROOT to write (ROOT/train/{data,sem_seg}, meta.json)."),
    batch: int = typer.Option(8, "--batch", help="Samples per forward pass."),
    seed: int = typer.Option(0, "--seed", help="Sample i depends only on (checkpoint, seed, i)."),
    min_confidence: float | None = typer.Option(None, "--min-confidence",
                                                help="Mark pixels whose top class probability is below this as 255."),
    split: str = typer.Option("train", "--split", help="Split folder to write."),
    weights: str = typer.Option("ema", "--weights", help="ema (the EMA generator) or raw (the training "
                                                          "generator's weights)."),
    device: str = typer.Option("auto", "--device", help=DEVICE_HELP),
) -> None:
    """Generate N synthetic image/mask pairs (resumable, deterministic per seed)."""
    from wastegan.atomic import remove_stale_temps
    from wastegan.data.layout import IMAGE_DIR, MASK_DIR, split_dir
    from wastegan.gan.generate import generate_dataset
    from wastegan.gan.perf import reuse_freed_memory

    check_out_dir(out)
    reuse_freed_memory()
    dev = select_device(device)
    with writer_lock(out):  # one writer; then a killed run's temporary files can go
        for folder in (out, split_dir(out, split) / IMAGE_DIR, split_dir(out, split) / MASK_DIR):
            remove_stale_temps(folder)
        result = generate_dataset(checkpoint, n, out, batch=batch, seed=seed, min_confidence=min_confidence,
                                  split=split, weights=weights, device=dev)
    speed = f", {result['seconds_per_sample']:.3f} s/sample" if result["seconds_per_sample"] else ""
    print(f"{result['written']} written, {result['skipped']} already there{speed}")
    wrote("synthetic dataset", result["root"])


@app.command("export")
@user_errors
def export(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="A checkpoint.pt written by `wastegan gan train`."),
    out: Path = typer.Option(..., "--out", help="Sampler file to write (e.g. models/gans/NAME.pt); its card "
                                                "goes beside it as NAME.md."),
    weights: str = typer.Option("ema", "--weights", help="ema (the EMA generator) or raw (the training "
                                                          "generator's weights)."),
    quality: Path | None = typer.Option(None, "--quality", help="A `gan quality` JSON of these weights, for the card."),
    command: list[str] = typer.Option([], "--command", help="A command that made it, for the card (repeatable)."),
    mask_prior: Path | None = typer.Option(None, "--mask-prior", help="A labeled dataset ROOT: offset the mask "
                                           "logits so the samples' argmax class shares match its train split's."),
    half: bool = typer.Option(False, "--half", help="Store the weights as float16 (half the bytes, for shipping; "
                                                    "sampling still computes in float32)."),
) -> None:
    """Write the generator a user samples from (one set of weights, config, step, metrics; no discriminators
    or optimiser state) and its card: `gan generate` and `gan quality` read it like a checkpoint."""
    from wastegan.atomic import write_text
    from wastegan.gan.export import export_generator, sampler_card

    check_out_file(out)
    if out.suffix != ".pt":
        raise ValueError(f"--out {out}: expected a .pt file name (the card is written beside it as .md)")
    report = read_json_file(quality, "--quality") if quality is not None else None
    info = export_generator(checkpoint, out, weights=weights, mask_prior_data=mask_prior, half=half)
    write_text(out.with_suffix(".md"), sampler_card(out.stem, info, report, command or None))
    print(f"{info['preset']} step {info['step']}, {info['weights']} generator, {out.stat().st_size / 1e6:.1f} MB")
    wrote("sampler", out)
    wrote("card", out.with_suffix(".md"))


@app.command("samples")
@user_errors
def samples(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="A GAN checkpoint.pt or a sampler file of `gan export`."),
    out: Path = typer.Option(..., "--out", help="PNG to write: rows of images, each above its coloured masks."),
    n: int = typer.Option(16, "--n", min=1, help="Samples (0..n-1, the ones `gan generate --seed` writes)."),
    seed: int = typer.Option(0, "--seed", help="Sample seed."),
    columns: int = typer.Option(8, "--columns", min=1, help="Samples per row."),
    weights: str = typer.Option("ema", "--weights", help="With a checkpoint: ema or raw."),
) -> None:
    """A sample grid of a generator, to look at what it draws."""
    from wastegan.gan.generate import WEIGHTS, write_sample_grid

    check_out_file(out)
    if weights not in WEIGHTS:
        raise ValueError(f"--weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    info = write_sample_grid(checkpoint, out, n, seed, columns, ema=weights == "ema")
    print(f"{n} samples of {info['preset']} step {info['step']} ({info['weights']} generator)")
    wrote("sample grid", out)


def _print_kid(which: str, result: dict) -> None:
    floor = result.get("floor")
    print(f"KID on {which} {result['kid']:.5f} ± {result['kid_std']:.5f}"
          + (f" (floor, real {floor['real']['split']} vs real: {floor['kid']:.5f})" if floor else "")
          + f" ({result['n_real']} real, {result['n_fake']} generated, {result['n_subsets']} subsets of "
          f"{result['subset_size']}, scale {result['scale']}, {result['crop']}² patches)")


@app.command("quality")
@user_errors
def quality(
    real: Path = typer.Option(..., "--real", help="Real dataset ROOT (its --real-split, default test)."),
    features: str = typer.Option(..., "--features",
                                 help="Segmenter checkpoint (best.pt) trained on the real data, whose encoder "
                                      "gives the features, or 'imagenet' (ImageNet EfficientNet-Lite0 only)."),
    imagenet_kid: bool = typer.Option(True, "--imagenet-kid/--no-imagenet-kid",
                                      help="Beside a segmenter's KID, also KID on the installed ImageNet "
                                           "EfficientNet-Lite0's pooled features (wastegan[pretrained])."),
    floor_split: str | None = typer.Option("train", "--floor-split",
                                           help="Real split whose patches give each KID's floor (KID of "
                                                "--real-split vs this split, same network); 'none': no floor."),
    out: Path = typer.Option(..., "--out", help="JSON file to write."),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="GAN checkpoint.pt or sampler file to sample "
                                                                      "from."),
    synthetic: Path | None = typer.Option(None, "--synthetic", help="Or: a dataset ROOT (generated, or real for "
                                                                     "a reference value)."),
    n: int = typer.Option(1000, "--n", help="Images per set at most (the GAN draws exactly N)."),
    seed: int = typer.Option(0, "--seed", help="Seed of crops, GAN samples and KID subsets."),
    real_split: str = typer.Option("test", "--real-split", help="Split of --real."),
    synthetic_split: str = typer.Option("train", "--synthetic-split", help="Split of --synthetic."),
    scale: int | None = typer.Option(None, "--scale", help="Short side of the real frames (default: the GAN's)."),
    crop: int | None = typer.Option(None, "--crop", help="Patch size (default: the GAN's)."),
    subsets: int = typer.Option(100, "--subsets", help="Random subsets KID is averaged over."),
    subset_size: int = typer.Option(1000, "--subset-size", help="Images per subset (capped at the set sizes)."),
    pairs: bool = typer.Option(False, "--pair-consistency",
                               help="Also measure pair consistency: the --features segmenter's mIoU against the "
                                    "generated masks, beside its mIoU on real patches."),
    weights: str = typer.Option("ema", "--weights", help="With --checkpoint: ema (the EMA generator) or raw (the "
                                                          "training generator's weights)."),
) -> None:
    """KID between real frames and GAN samples, on features of a segmenter trained here (no downloads), and
    optionally the pair consistency of the generated image/mask pairs."""
    from wastegan.atomic import write_json
    from wastegan.gan.generate import WEIGHTS
    from wastegan.gan.quality import IMAGENET_FEATURES, measure_kid, measure_pair_consistency

    check_out_file(out)
    if n < 2:
        raise ValueError(f"--n must be >= 2, got {n}")
    if weights not in WEIGHTS:
        raise ValueError(f"--weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    ema = weights == "ema"
    by_segmenter = features != IMAGENET_FEATURES
    if by_segmenter and not Path(features).is_file():
        raise FileNotFoundError(f"--features: segmenter checkpoint not found: {features} (or 'imagenet')")
    if pairs and not by_segmenter:
        raise ValueError("--pair-consistency needs a segmenter checkpoint as --features, not 'imagenet'")
    floor = None if floor_split in (None, "none") else floor_split
    kid_args = dict(real_root=real, checkpoint=checkpoint, synthetic_root=synthetic, real_split=real_split,
                    synthetic_split=synthetic_split, n=n, seed=seed, scale=scale, crop=crop, n_subsets=subsets,
                    subset_size=subset_size, ema=ema, floor_split=floor)
    result = measure_kid(features=features, **kid_args)
    _print_kid("segmenter features" if by_segmenter else "ImageNet features", result)
    if by_segmenter and imagenet_kid:
        result["imagenet_kid"] = measure_kid(features=IMAGENET_FEATURES,
                                             **{**kid_args, "scale": result["scale"], "crop": result["crop"]})
        _print_kid("ImageNet features", result["imagenet_kid"])
    if checkpoint is not None:
        from wastegan.gan.quality import generator_mask_statistics

        masks = generator_mask_statistics(checkpoint, n, seed, real_root=real, ema=ema)
        result["masks"] = masks
        print(f"masks of {n} samples: contaminant share {masks['contaminant_share']:.4f} (real "
              f"{masks['real_contaminant_share']:.4f}, x{masks['ratio_to_real_share']:.2f}), classes "
              f"{', '.join(masks['classes_present'])}, mean max probability {masks['mean_max_prob']:.3f}")
    if pairs:
        pc = measure_pair_consistency(real_root=real, segmenter=features, checkpoint=checkpoint,
                                      synthetic_root=synthetic, real_split=real_split,
                                      synthetic_split=synthetic_split, n=n, seed=seed, ema=ema)
        result["pair_consistency"] = pc
        ratio = pc["above_chance_ratio_to_real"]
        print(f"pair consistency mIoU {pc['pair_consistency_miou']:.4f} (shuffled floor {pc['shuffled_miou']:.4f}) vs "
              f"real-patch mIoU {pc['real_patch_miou']:.4f} (floor {pc['real_shuffled_miou']:.4f}); above chance "
              f"{pc['above_chance_miou']:.4f} vs {pc['real_above_chance_miou']:.4f}"
              + (f" (x{ratio:.2f})" if ratio is not None else ""))
        print("per class, pair IoU / shuffled floor: " + ", ".join(
            f"{c} {pc['pair_consistency_iou'][c]:.3f} / {pc['shuffled_iou'].get(c) or 0.0:.3f}"
            for c in pc["pair_consistency_iou"] if pc["pair_consistency_iou"][c] is not None))
    write_json(out, result)
    wrote("quality", out)
