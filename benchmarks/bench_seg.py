"""Segmenter speed on the CPU: training seconds per epoch and inference ms per 640x480 frame.

Per model (the paper's eight head x encoder combinations, or a subset given with --models):
- training: the real training loop (``train_segmenter``, default recipe: batch 16, AdamW + OneCycle,
  class-weighted CE, augmentation on) over 100 frames at 128²; the last epoch's wall time is reported
  (epoch 1 also decodes and caches the frames);
- inference: ``Segmenter.predict`` on one 640x480 frame (short side resized to 128, logits back to
  640x480), median of --runs calls after 2 warm-up calls; frames/s and its ratio to the robot loop's
  5 frames/s target (the target applies to the default model, DeepLabV3Plus + MobileNetV3-Large).

The frames are toy images (coloured shapes on a textured belt, ``wastegan.seg.toy``), not rendered
or real data: speed does not depend on content. Numbers depend on the machine's load at run time:
when other processes share the cores, 2 torch threads oversubscribe them and wall times grow several
fold; compare with ``--threads 1`` (the JSON also records CPU ms per frame, less load-sensitive).

    .venv/bin/python benchmarks/bench_seg.py [--models DeepLabV3Plus:tu-mobilenetv3_large_100 ...]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from wastegan.atomic import write_json, write_text
from wastegan.seg.infer import Segmenter
from wastegan.seg.models import PAPER_MODELS, model_slug
from wastegan.seg.toy import toy_frame, write_toy_dataset
from wastegan.seg.train import load_preset, train_segmenter

TARGET_FPS = 5.0
DEFAULT_MODEL = ("DeepLabV3Plus", "tu-mobilenetv3_large_100")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", nargs="*", help="ARCH:ENCODER pairs (default: the paper's eight)")
    parser.add_argument("--frames", type=int, default=100, help="training frames (default 100)")
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--epochs", type=int, default=2, help="epochs to run; the last one is timed")
    parser.add_argument("--runs", type=int, default=10, help="timed inference calls per model")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (the machine has 2 cores)")
    parser.add_argument("--out", type=Path, default=Path("out/bench_seg"), help="folder for JSON + Markdown")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    models = [tuple(m.split(":", 1)) for m in args.models] if args.models else list(PAPER_MODELS)
    rng = np.random.default_rng(0)
    frame, _ = toy_frame(rng, 640, 480, objects=6)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_seg_") as tmp:
        data = write_toy_dataset(Path(tmp) / "toy", {"train": args.frames}, width=640, height=480, objects=6)
        for arch, encoder in models:
            cfg = load_preset("default", arch=arch, encoder=encoder, image_size=args.image_size, epochs=args.epochs)
            run = Path(tmp) / model_slug(arch, encoder)
            summary = train_segmenter(cfg, data, run, progress=False)
            history = json.loads((run / "history.json").read_text())
            epoch_s = history[-1]["seconds"]
            seg = Segmenter.load(run / "best.pt")
            params = sum(p.numel() for p in seg.model.parameters())
            for _ in range(2):
                seg.predict(frame)
            times, cpu_times = [], []
            for _ in range(args.runs):
                t0, c0 = time.perf_counter(), time.process_time()
                labels, logits = seg.predict(frame)
                times.append(time.perf_counter() - t0)
                cpu_times.append(time.process_time() - c0)
            assert labels.shape == (480, 640) and logits.shape == (5, 480, 640)
            ms = 1000.0 * statistics.median(times)
            row = {"model": model_slug(arch, encoder), "arch": cfg.arch, "encoder": cfg.encoder,
                   "params_m": params / 1e6, "train_s_per_epoch": epoch_s,
                   "train_s_per_batch": epoch_s / -(-args.frames // cfg.batch_size),
                   "infer_ms_640x480": ms, "infer_ms_min": 1000.0 * min(times), "fps": 1000.0 / ms,
                   # CPU time summed over threads: less sensitive to other processes than wall time.
                   "infer_cpu_ms_640x480": 1000.0 * statistics.median(cpu_times),
                   "fps_ratio_to_target": (1000.0 / ms) / TARGET_FPS,
                   "default_model": (cfg.arch, cfg.encoder) == DEFAULT_MODEL,
                   "train_seconds_total": summary["train_seconds"]}
            rows.append(row)
            print(f"{row['model']:<40} {epoch_s:7.2f} s/epoch  {ms:7.1f} ms/frame  {row['fps']:5.2f} fps "
                  f"({row['fps_ratio_to_target']:.2f}x the {TARGET_FPS:g} fps target)", flush=True)

    result = {
        "benchmark": "segmenter training s/epoch and inference ms per 640x480 frame (CPU)",
        "frames": args.frames, "image_size": args.image_size, "batch_size": 16, "threads": args.threads,
        "epochs_run": args.epochs, "timed_epoch": args.epochs, "inference_runs": args.runs,
        "target_fps_default_model": TARGET_FPS, "data": "toy frames (wastegan.seg.toy), 640x480",
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0], "torch": torch.__version__},
        "note": "numbers depend on machine load at run time",
        "models": rows,
    }
    lines = [
        f"# Segmenter speed ({args.threads} CPU threads; {args.frames} toy frames at {args.image_size}², batch 16)",
        "", "Numbers depend on machine load at run time. Inference: one 640x480 frame through Segmenter.predict "
        f"(median of {args.runs}). Target: {TARGET_FPS:g} frames/s for the default model.", "",
        "| model | params (M) | train s/epoch | infer ms/frame (wall) | infer CPU ms/frame | fps | fps / target |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        star = " (default)" if r["default_model"] else ""
        lines.append(f"| {r['model']}{star} | {r['params_m']:.1f} | {r['train_s_per_epoch']:.2f} | "
                     f"{r['infer_ms_640x480']:.1f} | {r['infer_cpu_ms_640x480']:.1f} | {r['fps']:.2f} | "
                     f"{r['fps_ratio_to_target']:.2f} |")
    default = [r for r in rows if r["default_model"]]
    if default:
        d = default[0]
        verdict = "meets" if d["fps"] >= TARGET_FPS else "misses"
        lines += ["", f"Default model: {d['fps']:.2f} fps = {d['fps_ratio_to_target']:.2f}x the target ({verdict} it)."]
        print(lines[-1])
    write_json(args.out / "bench_seg.json", result)
    write_text(args.out / "bench_seg.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out / 'bench_seg.json'} and {args.out / 'bench_seg.md'}")
    print("note: numbers depend on machine load at run time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
