"""The cell's perception stage per frame: segmenter + workspace gate + region decisions + grasp choice.

For each seed a lab trial scene is built and settled in the robot cell, and the camera's colour and
depth images and pose are read once from the station's ports; then the stage the planner runs on every
observation is timed on that frame: ``Segmenter.predict`` (resize, network, calibrated logits back at
320x240), and ``select_grasps`` with the station's pick workspace and the checkpoint's operating point
(gate, regions, erosion, 3-D pose). Median of --runs calls per seed after two warm-up calls, and the
median over seeds, beside the 60 ms target; each part is also timed alone.

    .venv/bin/python benchmarks/bench_perception.py --segmenter models/segmenters/no_aug.pt [--seeds 0 1 2]

Numbers depend on machine load at run time (use --threads 2 on an otherwise idle 2-core machine).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from drake_systems import SortingCellConfig, build_sorting_cell
from drake_systems.cell import resolve_grasp_params
from wastegan.atomic import write_json
from wastegan.grasp import select_grasps

TARGET_MS = 60.0


def timed(fn, runs: int) -> tuple[float, object]:
    for _ in range(2):
        result = fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times), result


def measure_scene(config, checkpoint: Path, seed: int, runs: int) -> dict:
    """Settle the lab scene of ``seed`` in the cell, read the camera once, and time the perception stage."""
    from pydrake.systems.analysis import Simulator

    cell = build_sorting_cell(config, segmenter=checkpoint, seed=seed)
    simulator = Simulator(cell.diagram)
    cell.steps.settle(simulator)
    context = cell.diagram.GetMutableSubsystemContext(cell.station, simulator.get_mutable_context())
    rgb = np.ascontiguousarray(cell.station.GetOutputPort("camera.rgb_image").Eval(context).data[..., :3])
    depth = np.array(cell.station.GetOutputPort("camera.depth_image").Eval(context).data[..., 0], np.float32)
    selector = cell.systems["grasp_selector"]
    camera = selector.camera_at(cell.station.GetOutputPort("camera.pose").Eval(context))
    segmenter = cell.segmenter
    params = resolve_grasp_params(selector.params, segmenter)
    workspace = cell.station.pick_workspace(params)

    def stage():
        labels, logits = segmenter.predict(rgb)
        return select_grasps(labels, logits, depth, camera, params, workspace=workspace)

    labels, logits = segmenter.predict(rgb)
    pickable = np.isin(labels, params.classes)
    total_ms, result = timed(stage, runs)
    predict_ms, _ = timed(lambda: segmenter.predict(rgb), runs)
    select_ms, _ = timed(lambda: select_grasps(labels, logits, depth, camera, params, workspace=workspace), runs)
    gate_ms, _ = timed(lambda: workspace.pixel_mask(depth, camera, where=pickable), runs)
    return {"seed": seed, "stage_ms": total_ms, "predict_ms": predict_ms, "select_ms": select_ms,
            "gate_ms": gate_ms, "picked": bool(result.grasps), "reason": result.reason}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--segmenter", type=Path, required=True, help="segmenter checkpoint")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("out/bench_perception.json"))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    config = SortingCellConfig.preset("lab")
    rows = []
    for seed in args.seeds:
        rows.append(measure_scene(config, args.segmenter, seed, args.runs))
        r = rows[-1]
        print(f"seed {seed}: stage {r['stage_ms']:.1f} ms (predict {r['predict_ms']:.1f}, select {r['select_ms']:.1f} "
              f"of which gate {r['gate_ms']:.1f}); {'grasp' if r['picked'] else r['reason']}", flush=True)
    median = statistics.median(r["stage_ms"] for r in rows)
    verdict = "meets" if median <= TARGET_MS else "misses"
    print(f"perception stage per 320x240 frame: median {median:.1f} ms over {len(rows)} scenes ({verdict} the "
          f"{TARGET_MS:g} ms target; {args.threads} threads, {args.segmenter})")
    write_json(args.out, {"segmenter": str(args.segmenter), "threads": args.threads, "runs": args.runs,
                          "target_ms": TARGET_MS, "median_stage_ms": median, "rows": rows,
                          "note": "numbers depend on machine load at run time"})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
