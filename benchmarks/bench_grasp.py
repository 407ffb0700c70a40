"""Speed of grasp-point selection on 640x480 frames: the reference erosion vs the distance-transform version.

    .venv/bin/python benchmarks/bench_grasp.py [--objects 1,10,50] [--repeats 30] [--json OUT.json]

Each frame holds N random contaminant objects (ellipses and rotated boxes, classes 1-4) on paper
background, with segmenter-like logits and a depth image; both methods run the full ``select_grasps``
(components, cup erosion, thinning, scoring, ranking, 3-D pose of the best point) on one core.
Prints a Markdown table and a JSON summary with the median ms per frame (wall clock, and process CPU
time, which is less sensitive to other processes competing for the cores) and the ratio reference/fast.
The figures depend on the machine and its load at the time of the run.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: before numpy/OpenCV start their pools
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from wastegan.camera import PinholeCamera  # noqa: E402
from wastegan.grasp import GraspParams, select_grasps  # noqa: E402

WIDTH, HEIGHT = 640, 480
TARGET_FAST_MS = 5.0


def make_frame(n_objects: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, PinholeCamera]:
    """(labels (H, W) uint8, logits (5, H, W) float32, depth (H, W) float32 metres, camera)."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((HEIGHT, WIDTH), np.uint8)
    depth = np.full((HEIGHT, WIDTH), 1.0, np.float32)
    # Object size shrinks with the count so that 50 objects still mostly fit side by side.
    scale = 70 if n_objects == 1 else (35 if n_objects <= 10 else 22)
    for _ in range(n_objects):
        c = int(rng.integers(1, 5))
        centre = (float(rng.uniform(40, WIDTH - 40)), float(rng.uniform(40, HEIGHT - 40)))
        size = (float(rng.uniform(0.6, 2.0) * scale), float(rng.uniform(0.6, 2.0) * scale))
        obj = np.zeros((HEIGHT, WIDTH), np.uint8)
        if rng.random() < 0.5:
            cv2.ellipse(obj, (centre, size, float(rng.uniform(0, 180))), 1, -1)
        else:
            box = cv2.boxPoints((centre, size, float(rng.uniform(0, 90))))
            cv2.fillPoly(obj, [np.round(box).astype(np.int32)], 1)
        inside = obj > 0
        labels[inside] = c
        depth[inside] = 1.0 - float(rng.uniform(0.02, 0.12))  # objects stand above the belt
    depth += rng.normal(0, 0.001, depth.shape).astype(np.float32)  # sensor noise
    depth[rng.random(depth.shape) < 0.01] = np.nan  # dropouts
    logits = rng.normal(0, 1, (5, HEIGHT, WIDTH)).astype(np.float32)
    np.put_along_axis(logits, labels[None].astype(np.int64), 4.0, axis=0)  # the label is the argmax
    camera = PinholeCamera(WIDTH, HEIGHT, 600.0, 600.0, WIDTH / 2 - 0.5, HEIGHT / 2 - 0.5)
    return labels, logits, depth, camera


def median_ms(frame: tuple, params: GraspParams, repeats: int) -> tuple[float, float]:
    """(median wall-clock ms, median process CPU ms) of select_grasps on one frame, after a warm-up."""
    labels, logits, depth, camera = frame
    select_grasps(labels, logits, depth, camera, params)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        select_grasps(labels, logits, depth, camera, params)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    return float(np.median(wall) * 1e3), float(np.median(cpu) * 1e3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="1,10,50", help="comma-separated object counts")
    parser.add_argument("--repeats", type=int, default=30, help="timed runs of the fast version per count")
    parser.add_argument("--reference-repeats", type=int, default=5, help="timed runs of the reference per count")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", dest="json_out", default=None, help="also write the JSON summary here")
    args = parser.parse_args()
    cv2.setNumThreads(1)

    params = GraspParams(cup_radius_m=0.015, threshold=0.5, min_area_px=50, top_k=1)
    rows = []
    for n in (int(x) for x in args.objects.split(",")):
        frame = make_frame(n, args.seed + n)
        fast_params, ref_params = params, params.replace(method="reference")
        fast, ref = (select_grasps(*frame, p) for p in (fast_params, ref_params))
        same = ([c.to_dict() for c in fast.candidates] == [c.to_dict() for c in ref.candidates]
                and [g.pixel for g in fast.grasps] == [g.pixel for g in ref.grasps])
        fast_ms, fast_cpu = median_ms(frame, fast_params, args.repeats)
        ref_ms, ref_cpu = median_ms(frame, ref_params, args.reference_repeats)
        rows.append({"objects": n, "components": fast.counts["components"], "candidates": len(fast.candidates),
                     "reference_ms": round(ref_ms, 3), "fast_ms": round(fast_ms, 3),
                     "reference_cpu_ms": round(ref_cpu, 3), "fast_cpu_ms": round(fast_cpu, 3),
                     "ratio_reference_over_fast": round(ref_ms / fast_ms, 1), "same_points": same,
                     "fast_within_target": fast_ms <= TARGET_FAST_MS})

    print("Grasp selection, median ms per 640x480 frame on one core (numbers depend on machine load)\n")
    print("| objects | components | candidates | reference ms | fast ms | fast CPU ms | reference/fast | "
          f"fast <= {TARGET_FAST_MS:g} ms | same points |")
    print("|--------:|-----------:|-----------:|-------------:|--------:|------------:|---------------:|"
          ":---------:|:-----------:|")
    for r in rows:
        print(f"| {r['objects']} | {r['components']} | {r['candidates']} | {r['reference_ms']:.2f} | "
              f"{r['fast_ms']:.2f} | {r['fast_cpu_ms']:.2f} | {r['ratio_reference_over_fast']:.1f} | "
              f"{'yes' if r['fast_within_target'] else 'no'} | {'yes' if r['same_points'] else 'NO'} |")
    summary = {"benchmark": "grasp_selection", "frame": [WIDTH, HEIGHT], "threads": 1,
               "target_fast_ms": TARGET_FAST_MS, "repeats": args.repeats,
               "reference_repeats": args.reference_repeats, "machine": platform.processor() or platform.machine(),
               "note": "medians measured in one run; they depend on machine load", "rows": rows}
    print("\n" + json.dumps(summary, indent=2))
    if args.json_out:
        from wastegan.atomic import write_json

        write_json(args.json_out, summary)


if __name__ == "__main__":
    main()
