"""Segmenter speed on the CPU or a CUDA GPU (--device): training seconds per epoch and inference ms per camera frame.

Per model (the default preset's network first, then the paper's eight head x encoder combinations, or the
models given with --models; each runs the default recipe, the default network with its preset's head options):
- training: the real training loop (``train_segmenter``, the default recipe: scale 160, 64² patches,
  8 patches per frame per epoch, batch 16, AdamW + OneCycle, class-weighted CE, augmentation on) over
  100 frames; the last epoch's wall time is reported (epoch 1 also decodes and caches the frames);
- inference: ``Segmenter.predict`` on one 320x240 frame (the cell camera's; short side resized to the
  scale, logits back to 320x240) and on one 640x480 frame (a plant frame), median of --runs calls after 2
  warm-up calls, at the default scale and at the former convention's (64: the frame shrunk to 85x64),
  with the ratio of the two; the 320x240 figure is checked against the 40 ms target for the default model.

The frames are toy images (coloured shapes on a textured belt, ``wastegan.seg.toy``), not rendered
or real data: speed does not depend on content. Numbers depend on the machine's load at run time:
when other processes share the cores, 2 torch threads oversubscribe them and wall times grow several
fold; compare with ``--threads 1`` (the JSON also records CPU ms per frame, less load-sensitive).

    .venv/bin/python benchmarks/bench_seg.py [--models DeepLabV3Plus:tu-mobilenetv3_large_100 ...] [--device cuda]

The same figures on either device (``Segmenter.predict`` returns CPU arrays, so each timed call includes
the transfer back; the JSON records the device).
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
TARGET_CAMERA_MS = 40.0  # per 320x240 camera frame, default model, default scale
FORMER_SCALE = 64        # the former convention: short side = the 64² GAN's resolution


def median_ms(seg: Segmenter, frame: np.ndarray, runs: int) -> tuple[float, float]:
    """(wall, CPU) median milliseconds of seg.predict(frame) after two warm-up calls."""
    for _ in range(2):
        seg.predict(frame)
    times, cpu_times = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        seg.predict(frame)
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
    return 1000.0 * statistics.median(times), 1000.0 * statistics.median(cpu_times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", nargs="*", help="ARCH:ENCODER pairs (default: the paper's eight)")
    parser.add_argument("--frames", type=int, default=100, help="training frames (default 100)")
    parser.add_argument("--scale", type=int, default=None, help="override the default preset's scale")
    parser.add_argument("--crop", type=int, default=None, help="override the default preset's training crop")
    parser.add_argument("--epochs", type=int, default=2, help="epochs to run; the last one is timed")
    parser.add_argument("--runs", type=int, default=10, help="timed inference calls per model")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (the machine has 2 cores)")
    parser.add_argument("--out", type=Path, default=Path("out/bench_seg"), help="folder for JSON + Markdown")
    parser.add_argument("--device", default="cpu", help="auto, cpu, cuda or cuda:N (default cpu)")
    args = parser.parse_args(argv)

    from wastegan.device import device_note, resolve_device

    device = resolve_device(args.device)
    print(device_note(args.device, device), flush=True)
    torch.set_num_threads(args.threads)
    default_cfg = load_preset("default")
    default_model = (default_cfg.arch, default_cfg.encoder)  # the preset owns the default network and its head
    models = ([tuple(m.split(":", 1)) for m in args.models] if args.models
              else [default_model] + [m for m in PAPER_MODELS if m != default_model])
    rng = np.random.default_rng(0)
    frame, _ = toy_frame(rng, 640, 480, objects=6)
    camera_frame, _ = toy_frame(rng, 320, 240, objects=4)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_seg_") as tmp:
        data = write_toy_dataset(Path(tmp) / "toy", {"train": args.frames}, width=640, height=480, objects=6)
        for arch, encoder in models:
            cfg = load_preset("default", arch=arch, encoder=encoder, scale=args.scale, crop=args.crop,
                              epochs=args.epochs)
            run = Path(tmp) / model_slug(arch, encoder)
            summary = train_segmenter(cfg, data, run, progress=False, device=device)
            history = json.loads((run / "history.json").read_text())
            epoch_s = history[-1]["seconds"]
            seg = Segmenter.load(run / "best.pt", device)
            params = sum(p.numel() for p in seg.model.parameters())
            ms, cpu_ms = median_ms(seg, frame, args.runs)
            cam_ms, cam_cpu_ms = median_ms(seg, camera_frame, args.runs)
            labels, logits = seg.predict(frame)
            assert labels.shape == (480, 640) and logits.shape == (5, 480, 640)
            seg.scale = FORMER_SCALE  # the same network run at the former convention's scale
            former_cam_ms, _ = median_ms(seg, camera_frame, args.runs)
            row = {"model": model_slug(arch, encoder), "arch": cfg.arch, "encoder": cfg.encoder,
                   "params_m": params / 1e6, "train_s_per_epoch": epoch_s,
                   "train_s_per_batch": epoch_s / -(-args.frames * cfg.crops_per_frame // cfg.batch_size),
                   "infer_ms_320x240": cam_ms, "infer_cpu_ms_320x240": cam_cpu_ms,
                   "infer_ms_320x240_former_scale": former_cam_ms,
                   "ratio_to_former_scale": cam_ms / former_cam_ms,
                   "infer_ms_640x480": ms, "fps": 1000.0 / ms,
                   # CPU time summed over threads: less sensitive to other processes than wall time.
                   "infer_cpu_ms_640x480": cpu_ms,
                   "fps_ratio_to_target": (1000.0 / ms) / TARGET_FPS,
                   "meets_camera_target": cam_ms <= TARGET_CAMERA_MS,
                   "default_model": (cfg.arch, cfg.encoder) == default_model,
                   "model_options": seg.meta.get("model_options", {}),
                   "train_seconds_total": summary["train_seconds"]}
            rows.append(row)
            print(f"{row['model']:<40} {epoch_s:7.2f} s/epoch  {cam_ms:6.1f} ms/320x240 (scale {cfg.scale}; "
                  f"{former_cam_ms:.1f} at scale {FORMER_SCALE}, x{row['ratio_to_former_scale']:.2f})  "
                  f"{ms:6.1f} ms/640x480", flush=True)

    result = {
        "benchmark": f"segmenter training s/epoch and inference ms per 640x480 frame ({device})",
        "device": str(device), "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
        "frames": args.frames, "scale": cfg.scale, "crop": cfg.crop, "crops_per_frame": cfg.crops_per_frame,
        "former_scale": FORMER_SCALE, "batch_size": cfg.batch_size, "threads": args.threads,
        "target_ms_320x240_default_model": TARGET_CAMERA_MS,
        "epochs_run": args.epochs, "timed_epoch": args.epochs, "inference_runs": args.runs,
        "target_fps_default_model": TARGET_FPS, "data": "toy frames (wastegan.seg.toy), 640x480",
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0], "torch": torch.__version__},
        "note": "numbers depend on machine load at run time",
        "models": rows,
    }
    lines = [
        f"# Segmenter speed ({device if device.type == 'cuda' else f'{args.threads} CPU threads'}; "
        f"{args.frames} toy frames at scale {cfg.scale}, "
        f"{cfg.crop}² patches x {cfg.crops_per_frame} per frame, batch {cfg.batch_size})",
        "", "Numbers depend on machine load at run time. Inference: one frame through Segmenter.predict "
        f"(median of {args.runs}); 'former' = the same network at scale {FORMER_SCALE} (the frame shrunk to "
        f"85x64). Target: {TARGET_CAMERA_MS:g} ms per 320x240 camera frame for the default model.", "",
        "| model | params (M) | train s/epoch | ms / 320x240 | CPU ms / 320x240 | ms / 320x240 former | ratio | "
        "ms / 640x480 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        star = " (default)" if r["default_model"] else ""
        lines.append(f"| {r['model']}{star} | {r['params_m']:.1f} | {r['train_s_per_epoch']:.2f} | "
                     f"{r['infer_ms_320x240']:.1f} | {r['infer_cpu_ms_320x240']:.1f} | "
                     f"{r['infer_ms_320x240_former_scale']:.1f} | {r['ratio_to_former_scale']:.2f} | "
                     f"{r['infer_ms_640x480']:.1f} |")
    default = [r for r in rows if r["default_model"]]
    if default:
        d = default[0]
        verdict = "meets" if d["meets_camera_target"] else "misses"
        lines += ["", f"Default model: {d['infer_ms_320x240']:.1f} ms per 320x240 frame at scale {cfg.scale} "
                      f"({verdict} the {TARGET_CAMERA_MS:g} ms target), {d['ratio_to_former_scale']:.2f}x the "
                      f"former scale-{FORMER_SCALE} time."]
        print(lines[-1])
    write_json(args.out / "bench_seg.json", result)
    write_text(args.out / "bench_seg.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out / 'bench_seg.json'} and {args.out / 'bench_seg.md'}")
    print("note: numbers depend on machine load at run time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
