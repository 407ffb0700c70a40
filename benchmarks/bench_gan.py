"""Speed of WasteGAN generation and training on this machine's CPU cores or on a CUDA GPU.

    .venv/bin/python benchmarks/bench_gan.py [--threads 1,2] [--batch 8] [--repeats 5] [--presets cpu|main|all]
                                             [--train-steps 3] [--json OUT.json] [--device auto|cpu|cuda[:N]]
                                             [--train-resolution R] [--amp]

    # the GPU figures the study's SCALE=gpu projection reads (benchmarks/study/project_gpu.py):
    .venv/bin/python benchmarks/bench_gan.py --device cuda --presets wastegan --train-resolution 256 \
        --json out/bench_gan_cuda.json

The same figures on either device (on CUDA every timing synchronises the GPU; --threads then only sets
the CPU threads of the host side, and the training rows are measured once).

Measured in one run:
- the machine's matmul throughput (2048^2 fp32 matmul, median) = the practical FLOP/s limit;
- generator time per sample at 64^2, 128^2 and 256^2 (batch 8, torch.inference_mode, median of
  repeats, on the largest thread count), beside its FLOPs per sample (torch.utils.flop_counter), for the
  wastegan (GenXL) and semanticgan (StyleGAN2) presets at their default widths and for wastegan_cpu at its
  CPU widths; ratios to the paper's anchor (0.12 s/sample for wasteGAN on an RTX 4090) and to the FLOP
  limit (FLOPs / matmul FLOP/s); the 256^2 aim is 0.06 s/sample;
- the same 256^2 generator with StyleGAN2's literal grouped per-sample-weight convolution, to show
  what modulating activations instead buys;
- one training step (D_rgb + D_seg, then G) per preset at its own patch size (the *_cpu presets at 64^2,
  the paper presets at 128^2), batch 8, on a synthetic dataset, at every thread count of --threads.

Wall-clock figures depend on the machine and on other processes competing for its cores at the
time of the run; process CPU time is printed beside them.
"""

from __future__ import annotations

import os

# Threads that sleep instead of spinning when they wait: on a machine shared with other processes,
# spinning OpenMP threads steal each other's cores and inflate timings several-fold.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from wastegan.data.layout import write_frame  # noqa: E402
from wastegan.gan import modulated  # noqa: E402
from wastegan.gan.config import load_preset, preset_names  # noqa: E402
from wastegan.gan.generator import build_generator  # noqa: E402
from wastegan.gan.perf import reuse_freed_memory  # noqa: E402
from wastegan.gan.train import GanTrainer  # noqa: E402

PAPER_WASTEGAN_S = 0.12  # s/sample, wasteGAN on an RTX 4090 (paper)
PAPER_SEMANTICGAN_S = 2.2  # s/sample, SemanticGAN (paper)
TARGET_S, AIM_S = 0.12, 0.06  # per 256^2 sample on the CPU cores


DEVICE = torch.device("cpu")  # set by --device


def _sync() -> None:
    if DEVICE.type == "cuda":
        torch.cuda.synchronize(DEVICE)


def timed(fn, repeats: int, warmup: int = 1) -> tuple[float, float]:
    """(median wall seconds, median process CPU seconds) of ``fn()`` (the GPU synchronised around it)."""
    for _ in range(warmup):
        fn()
    walls, cpus = [], []
    for _ in range(repeats):
        _sync()
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        _sync()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def matmul_flops_per_s(repeats: int) -> float:
    a, b = torch.randn(2048, 2048, device=DEVICE), torch.randn(2048, 2048, device=DEVICE)
    wall, _ = timed(lambda: a @ b, repeats, warmup=2)
    return 2 * 2048 ** 3 / wall


def grouped_modulated_conv(self, x, w):
    """StyleGAN2's literal form (per-sample weights, grouped conv), for comparison only."""
    b, c_in, h, wd = x.shape
    s = self.affine(w)
    weight = self.weight[None] * self.scale * s[:, None, :, None, None]
    if self.demodulate:
        weight = weight * torch.rsqrt(weight.pow(2).sum(dim=(2, 3, 4), keepdim=True) + self.eps)
    c_out, k = weight.shape[1], weight.shape[-1]
    x = x.contiguous().reshape(1, b * c_in, h, wd)
    if self.upsample:
        wt = weight.transpose(1, 2).reshape(b * c_in, c_out, k, k) * self.upsample_gain
        y = F.conv_transpose2d(x, wt, stride=2, groups=b)
        y = self.blur(y.reshape(b, c_out, y.shape[-2], y.shape[-1]))
    else:
        y = F.conv2d(x, weight.reshape(b * c_out, c_in, k, k), padding=self.padding, groups=b).reshape(b, c_out, h, wd)
    return y, None


def generator_figures(preset: str, resolution: int, batch: int, repeats: int, flops_limit: float) -> dict:
    cfg = load_preset(preset, {"model": {"resolution": resolution, "scale": max(resolution, 160)}})
    torch.manual_seed(0)
    g = build_generator(cfg.model).eval().to(DEVICE)
    z = torch.randn(batch, cfg.model.d_latent).to(DEVICE)
    counter = FlopCounterMode(display=False)
    with counter:  # FlopCounterMode's module tracker does not run under inference_mode
        g(z)
    flops = counter.get_total_flops() / batch
    with torch.inference_mode():
        wall, cpu = timed(lambda: g(z), repeats)
    per_sample = wall / batch
    return {"preset": preset, "resolution": resolution, "batch": batch, "s_per_sample": per_sample,
            "cpu_s_per_sample": cpu / batch, "gflop_per_sample": flops / 1e9,
            "achieved_gflop_s": flops / per_sample / 1e9, "limit_s_per_sample": flops / flops_limit,
            "ratio_to_limit": per_sample / (flops / flops_limit),
            "ratio_to_paper_anchor": per_sample / PAPER_WASTEGAN_S,
            "params_m": sum(p.numel() for p in g.parameters()) / 1e6}


def grouped_figures(resolution: int, batch: int, repeats: int) -> dict:
    cfg = load_preset("wastegan", {"model": {"resolution": resolution, "scale": max(resolution, 160)}})
    torch.manual_seed(0)
    g = build_generator(cfg.model).eval().to(DEVICE)
    z = torch.randn(batch, cfg.model.d_latent).to(DEVICE)
    fast = modulated.ModulatedConv2d.modulated_conv
    try:
        modulated.ModulatedConv2d.modulated_conv = grouped_modulated_conv
        # The fused epilogue expects a demod scale; the grouped form demodulates inside the weights.
        original_forward = modulated.StyledLayer.forward

        def grouped_layer(self, x, w, noise):
            y, _ = self.conv.modulated_conv(x, w)
            y = y + self.bias[None, :, None, None]
            if noise is not None:
                y = y + self.noise.strength * noise
            return F.leaky_relu(y, 0.2) * 2 ** 0.5

        modulated.StyledLayer.forward = grouped_layer
        with torch.inference_mode():
            wall, cpu = timed(lambda: g(z), repeats)
    finally:
        modulated.ModulatedConv2d.modulated_conv = fast
        modulated.StyledLayer.forward = original_forward
    return {"preset": "wastegan (grouped per-sample weights)", "resolution": resolution, "batch": batch,
            "s_per_sample": wall / batch, "cpu_s_per_sample": cpu / batch}


def synthetic_dataset(root: Path, n: int = 8, height: int = 180, width: int = 240) -> Path:
    rng = np.random.default_rng(0)
    for i in range(n):
        rgb = rng.integers(60, 120, (height, width, 3), dtype=np.uint8)
        mask = np.zeros((height, width), np.uint8)
        for cls in (1, 2, 3, 4):
            top, left = int(rng.integers(0, height - 40)), int(rng.integers(0, width - 40))
            rgb[top:top + 35, left:left + 35] = rng.integers(0, 255, 3)
            mask[top:top + 35, left:left + 35] = cls
        write_frame(root, "train", f"f{i:03d}", rgb, mask)
    return root


def train_figures(presets: list[str], batch: int, steps: int, root: Path, out: Path, threads: int,
                  resolution: int | None = None, amp: bool = False) -> list[dict]:
    rows = []
    for name in presets:
        # The paper presets at 128² (their CPU default); the CPU presets at their own 64²; or --train-resolution.
        override = {} if name.endswith("_cpu") else {"resolution": 128}
        if resolution is not None:
            override = {"resolution": resolution, "scale": max(resolution, 160)}
        cfg = load_preset(name, {"model": override, "train": {"batch_size": batch, "metrics_every": 0}})
        trainer = GanTrainer(cfg, root, out / f"{name}_{threads}", seed=0, progress=False,
                             unlabeled_root=root if cfg.loss.seg_stop_image_grad else None, device=DEVICE, amp=amp)
        wall, cpu = timed(trainer.train_step, steps, warmup=1)
        rows.append({"preset": name, "resolution": cfg.model.resolution, "batch": batch, "threads": threads,
                     "device": str(DEVICE), "amp": amp,
                     "s_per_step": wall, "cpu_s_per_step": cpu, "perceptual_backbone": trainer.perceptual_backbone})
        print(f"  train {name} ({threads} threads): {wall:.3f} s/step", file=sys.stderr)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", default="1,2", help="comma list of torch thread counts for the training steps")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--presets", default="cpu",
                    help="'cpu' (the *_cpu presets and the paper's wastegan, semanticgan), "
                         "'main' (wastegan_cpu, semanticgan_cpu), 'all' (every preset but tiny) or a comma list")
    ap.add_argument("--train-steps", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--device", default="cpu", help="auto, cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--amp", action="store_true", help="training rows with bfloat16 autocast (CUDA only)")
    ap.add_argument("--train-resolution", type=int, default=None,
                    help="patch size of every training row (default: 128² for the paper presets, 64² for *_cpu)")
    args = ap.parse_args()
    global DEVICE
    from wastegan.device import check_amp, device_note, resolve_device

    DEVICE = resolve_device(args.device)
    check_amp(args.amp, DEVICE)
    print(device_note(args.device, DEVICE), file=sys.stderr)
    thread_counts = [int(t) for t in args.threads.split(",")]
    torch.set_num_threads(max(thread_counts))
    if DEVICE.type == "cuda":
        thread_counts = [max(thread_counts)]  # the GPU does the work: one row per preset
    allocator = reuse_freed_memory()
    limit = matmul_flops_per_s(args.repeats)
    where = f"{max(thread_counts)} threads" if DEVICE.type == "cpu" else str(DEVICE)
    print(f"matmul: {limit / 1e9:.0f} GFLOP/s on {where}", file=sys.stderr)
    gen = []
    for res in (64, 128, 256):
        for preset in ("wastegan", "semanticgan", "wastegan_cpu"):
            gen.append(generator_figures(preset, res, args.batch, args.repeats, limit))
            print(f"  generate {preset} {res}: {gen[-1]['s_per_sample'] * 1000:.1f} ms/sample", file=sys.stderr)
    grouped = grouped_figures(256, args.batch, max(2, args.repeats // 2))
    if args.presets == "main":
        presets = ["wastegan_cpu", "semanticgan_cpu"]
    elif args.presets == "cpu":
        presets = [p for p in preset_names() if p.endswith("_cpu")] + ["wastegan", "semanticgan"]
    elif args.presets == "all":
        presets = [p for p in preset_names() if p != "tiny"]
    else:  # a comma list of preset names
        presets = args.presets.split(",")
    train = []
    with tempfile.TemporaryDirectory() as tmp:
        side = max(180, args.train_resolution or 0)
        root = synthetic_dataset(Path(tmp) / "data", height=side, width=side * 4 // 3)
        for threads in thread_counts:
            torch.set_num_threads(threads)
            train += train_figures(presets, args.batch, args.train_steps, root, Path(tmp) / "runs", threads,
                                   args.train_resolution, args.amp)
    fast256 = next(r for r in gen if r["preset"] == "wastegan" and r["resolution"] == 256)
    result = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "threads": args.threads,
                    "device": str(DEVICE),
                    "gpu": torch.cuda.get_device_name(DEVICE) if DEVICE.type == "cuda" else None,
                    "torch": torch.__version__, "matmul_gflop_s": limit / 1e9,
                    "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "glibc_heap_reuse": allocator},
        "note": "wall-clock numbers depend on the machine and on its load at the time of the run",
        "paper_anchor_s_per_sample": {"wastegan_rtx4090": PAPER_WASTEGAN_S, "semanticgan": PAPER_SEMANTICGAN_S},
        "target_s_per_sample_256": TARGET_S, "aim_s_per_sample_256": AIM_S,
        "generation": gen,
        "grouped_weights_256": {**grouped, "speedup_of_activation_modulation": grouped["s_per_sample"]
                                / fast256["s_per_sample"]},
        "meets_target_256": fast256["s_per_sample"] <= TARGET_S, "meets_aim_256": fast256["s_per_sample"] <= AIM_S,
        "training": train,
    }
    print(json.dumps(result, indent=2))
    print("\n| preset | res | s/sample | CPU s/sample | GFLOP/sample | GFLOP/s | limit s | ×limit | ×paper 0.12 s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in gen:
        print(f"| {r['preset']} | {r['resolution']} | {r['s_per_sample']:.4f} | {r['cpu_s_per_sample']:.4f} | "
              f"{r['gflop_per_sample']:.2f} | {r['achieved_gflop_s']:.0f} | {r['limit_s_per_sample']:.4f} | "
              f"{r['ratio_to_limit']:.1f} | {r['ratio_to_paper_anchor']:.2f} |")
    g = result["grouped_weights_256"]
    print(f"| {g['preset']} | 256 | {g['s_per_sample']:.4f} | {g['cpu_s_per_sample']:.4f} | | | | | "
          f"{g['s_per_sample'] / PAPER_WASTEGAN_S:.2f} |")
    print(f"\nactivation modulation vs grouped weights at 256²: {g['speedup_of_activation_modulation']:.1f}× faster; "
          f"256² target ≤ {TARGET_S} s: {'met' if result['meets_target_256'] else 'NOT met'}, "
          f"aim ≤ {AIM_S} s: {'met' if result['meets_aim_256'] else 'NOT met'}")
    print(f"\n| preset (train, batch {args.batch}, {DEVICE}) | patch | threads | s/step | CPU s/step | L_p backbone |")
    print("|---|---|---|---|---|---|")
    for r in train:
        print(f"| {r['preset']} | {r['resolution']}² | {r['threads']} | {r['s_per_step']:.3f} | "
              f"{r['cpu_s_per_step']:.3f} | {r['perceptual_backbone']} |")
    print(f"\n({result['note']}; matmul {limit / 1e9:.0f} GFLOP/s measured now)")
    if args.json:
        from wastegan.atomic import write_json

        write_json(args.json, result)


if __name__ == "__main__":
    main()
