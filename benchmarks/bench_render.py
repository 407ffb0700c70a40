"""Seconds per finished labeled RGB-D frame (build + settle + render + write) for both domains.

    .venv/bin/python benchmarks/bench_render.py [--frames 5] [--width 640] [--height 480]

Each domain first fills the mesh cache with its whole mesh pool (cold generation cost reported
separately), renders one warm-up frame (imports, VTK start-up), then
``--frames`` timed frames through the same code path as ``wastegan data render``. Reports medians of
build (diagram + geometry loading), settle (SAP simulation), render (colour + depth + label) and
write (PNGs + scene JSON), their total against the 1.0 s target, and the settle statistics.
Numbers depend on machine load (other processes on the same cores slow every phase).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def bench_domain(domain: str, frames: int, width: int, height: int, out: Path) -> dict:
    from drake_systems.dataset import frame_name, frame_seed, render_frame
    from drake_systems.mesh_cache import MeshCache
    from drake_systems.scene import sample_scene
    from wastegan.atomic import write_json
    from wastegan.config import to_dict
    from wastegan.data.layout import write_frame

    cache = MeshCache()
    warm = warm_mesh_pool(domain, cache)
    rows = []
    for index in range(frames + 1):
        t0 = time.perf_counter()
        spec = sample_scene(domain, frame_seed(0, "train", index), width=width, height=height, cache=cache)
        sample_s = time.perf_counter() - t0
        frame = render_frame(spec, cache)
        t1 = time.perf_counter()
        record = spec.to_dict()
        record["settle_result"] = to_dict(frame["settle"])
        write_json(out / domain / "train" / "scenes" / f"{frame_name(index)}.json", record)
        write_frame(out / domain, "train", frame_name(index), frame["rgb"], frame["mask"], frame["depth"])
        timing = dict(frame["timing"], sample=sample_s, write=time.perf_counter() - t1)
        timing["total"] = sum(timing[k] for k in ("sample", "build", "settle", "render", "write"))
        timing["objects"] = len(spec.objects)
        timing["settle_sim_s"] = frame["settle"].time
        timing["settled"] = frame["settle"].settled
        if index > 0:  # frame 0 is the warm-up
            rows.append(timing)
    keys = ("sample", "build", "settle", "render", "write", "total", "objects", "settle_sim_s")
    med = {k: float(np.median([r[k] for r in rows])) for k in keys}
    med["settled_fraction"] = float(np.mean([r["settled"] for r in rows]))
    med["frames"] = len(rows)
    med["target_ratio"] = med["total"] / 1.0  # <= 1 meets the 1.0 s per frame target
    med.update(warm)
    return med


def warm_mesh_pool(domain: str, cache) -> dict:
    """Generate every mesh the domain can draw (its mesh pool per class) so timed frames measure the
    steady state of a long render job; reports what the cold generation cost."""
    from drake_systems.objects import GENERATORS, load_object
    from drake_systems.presets import load_preset

    pool = load_preset(domain).objects.mesh_pool
    builds = cache.builds
    t0 = time.perf_counter()
    for class_id in GENERATORS:
        for seed in range(pool):
            load_object(class_id, seed, cache)
    generated = cache.builds - builds
    return {"pool_generated": generated, "pool_seconds": time.perf_counter() - t0,
            "seconds_per_generated_mesh": (time.perf_counter() - t0) / generated if generated else 0.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--domains", default="plant,lab")
    args = parser.parse_args()
    results = {"width": args.width, "height": args.height, "load_average": os.getloadavg(),
               "note": "medians over frames after one warm-up frame; numbers depend on machine load"}
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        for domain in args.domains.split(","):
            results[domain] = bench_domain(domain, args.frames, args.width, args.height, Path(tmp))
    print(json.dumps(results, indent=2))
    print(f"\nseconds per finished frame at {args.width}x{args.height} (median of {args.frames}; "
          f"load average {results['load_average'][0]:.1f} — figures depend on machine load)")
    print(f"{'domain':<7} {'objects':>7} {'sample':>7} {'build':>7} {'settle':>7} {'render':>7} {'write':>7} "
          f"{'total':>7} {'vs 1.0s':>8}")
    for domain in args.domains.split(","):
        r = results[domain]
        print(f"{domain:<7} {r['objects']:>7.0f} {r['sample']:>7.3f} {r['build']:>7.3f} {r['settle']:>7.3f} "
              f"{r['render']:>7.3f} {r['write']:>7.3f} {r['total']:>7.3f} {r['target_ratio']:>7.2f}x")


if __name__ == "__main__":
    main()
