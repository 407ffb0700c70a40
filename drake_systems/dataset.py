"""Render a ZeroWaste-like labeled RGB-D dataset with Drake (``wastegan data render``).

    render_dataset(domain, split, n, seed, out, width=640, height=480) -> {"rendered", "skipped", "root"}

For frame i of a split: seed_i = SeedSequence([seed, crc32(split), i]) -> ``scene.sample_scene``
-> ``scene.build_world`` (SAP plant + VTK renderer + RgbdSensor) -> ``scene.settle`` -> render colour,
depth and labels -> ``wastegan.data.layout.write_frame`` (RGB PNG, class-id mask PNG, uint16 mm
depth PNG with 0 = no return). The same (domain, seed, split, i, size) always gives the same frame,
whatever was rendered before it, so a run can stop anywhere and resume: frames whose files are all
present are skipped. Beside each frame, ``SPLIT/scenes/NAME.json`` records the sampled scene
(object classes, mesh seeds, initial poses, lights, the jittered camera) and how the settle ended.

``ROOT/meta.json`` holds the class names/ids, the nominal camera (intrinsics + pose; per-frame
jitter is in the scene files), the domain preset values, the seeds and the tool version. Resuming
with settings that contradict it (another domain, seed or image size for the same split) is an
error naming meta.json, so a dataset never mixes frames of different recipes silently.
"""

from __future__ import annotations

import os
import time
import zlib
from pathlib import Path

import numpy as np
from tqdm import tqdm

import wastegan
from drake_systems.mesh_cache import MeshCache
from drake_systems.objects import GENERATORS
from drake_systems.presets import DomainPreset, load_preset
from drake_systems.scene import SURFACE_VERSION, SceneSpec, build_world, nominal_camera, sample_scene, settle
from wastegan.atomic import write_json
from wastegan.classes import CLASS_NAMES, IGNORE_INDEX
from wastegan.config import to_dict
from wastegan.data.layout import SPLITS, frame_is_complete, read_meta, split_dir, write_frame, write_meta

META_FORMAT = 1


def frame_seed(seed: int, split: str, index: int) -> int:
    """Seed of frame ``index`` of ``split``: independent of every other frame."""
    entropy = [int(seed), zlib.crc32(split.encode()), int(index)]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)[0])


def frame_name(index: int) -> str:
    return f"{index:06d}"


def render_frame(spec: SceneSpec, cache: MeshCache | None = None) -> dict:
    """Settle and render one scene: {"rgb", "depth", "mask", "settle", "timing": {build, settle, render}}."""
    t0 = time.perf_counter()
    world = build_world(spec, cache)
    simulator = world.simulator()
    t1 = time.perf_counter()
    result = settle(simulator, world.plant, world.handles, spec.settle)
    t2 = time.perf_counter()
    rgb, depth, mask = world.render(simulator.get_context())
    t3 = time.perf_counter()
    return {"rgb": rgb, "depth": depth, "mask": mask, "settle": result,
            "timing": {"build": t1 - t0, "settle": t2 - t1, "render": t3 - t2}}


def build_meta(preset: DomainPreset, split: str, seed: int, n: int, width: int, height: int) -> dict:
    return {
        "format": META_FORMAT,
        "tool": {"name": "wastegan", "version": wastegan.__version__, "renderer": "drake RenderEngineVtk"},
        "classes": {"names": list(CLASS_NAMES), "ids": list(range(len(CLASS_NAMES))), "ignore": IGNORE_INDEX,
                    "note": "paper and the belt/bin are class 0; 255 marks pixels that see no scene geometry"},
        "domain": preset.name,
        "camera": nominal_camera(preset, width, height).to_dict(),
        "camera_jitter": {"position_m": preset.camera.position_jitter,
                          "angle_deg": preset.camera.angle_jitter_deg,
                          "per_frame": "SPLIT/scenes/NAME.json"},
        "depth": {"units": "millimetres", "dtype": "uint16", "invalid": 0, "axis": "camera +z"},
        "preset": to_dict(preset),
        "generators": {CLASS_NAMES[k]: {"module": m.__name__, "version": m.VERSION} for k, m in GENERATORS.items()},
        "surface_version": SURFACE_VERSION,
        "splits": {split: {"seed": seed, "n": n, "width": width, "height": height, "domain": preset.name}},
    }


def _merge_meta(root: Path, meta: dict, split: str) -> dict:
    """Existing meta.json + this split's entry; raises ValueError on contradicting settings."""
    old = read_meta(root)
    if not old:
        return meta
    path = root / "meta.json"
    entry = meta["splits"][split]
    previous = old.get("splits", {}).get(split)
    if previous is not None:
        for key in ("seed", "width", "height", "domain"):
            if previous.get(key) != entry[key]:
                raise ValueError(f"{path}: split {split!r} was rendered with {key}={previous.get(key)!r}, "
                                 f"this run asks for {key}={entry[key]!r}; use another --out or the same settings")
        entry["n"] = max(int(previous.get("n", 0)), entry["n"])
    merged = dict(old)
    merged.setdefault("splits", {})[split] = entry
    merged["tool"] = meta["tool"]
    return merged


def render_dataset(domain: str, split: str, n: int, seed: int, out: str | os.PathLike, width: int = 640,
                   height: int = 480, cache: MeshCache | None = None, progress: bool = True) -> dict:
    """Render ``n`` frames of ``domain`` into ``out/split`` (resuming); see the module docstring."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    if width < 16 or height < 16:
        raise ValueError(f"image size must be at least 16x16 pixels, got {width}x{height}")
    preset = load_preset(domain)
    root = Path(out)
    cache = cache or MeshCache()
    meta = _merge_meta(root, build_meta(preset, split, seed, n, width, height), split)
    root.mkdir(parents=True, exist_ok=True)
    write_meta(root, meta)

    rendered = skipped = 0
    timings: list[dict] = []
    scenes_dir = split_dir(root, split) / "scenes"
    for index in tqdm(range(n), desc=f"render {preset.name}/{split}", unit="frame", disable=not progress):
        name = frame_name(index)
        if frame_is_complete(root, split, name, with_depth=True):
            skipped += 1
            continue
        spec = sample_scene(preset, frame_seed(seed, split, index), width=width, height=height, cache=cache)
        frame = render_frame(spec, cache)
        t0 = time.perf_counter()
        record = spec.to_dict()
        record["settle_result"] = to_dict(frame["settle"])
        record["frame"] = {"split": split, "index": index, "seed": seed}
        write_json(scenes_dir / f"{name}.json", record)
        write_frame(root, split, name, frame["rgb"], frame["mask"], frame["depth"])
        frame["timing"]["write"] = time.perf_counter() - t0
        timings.append(frame["timing"])
        rendered += 1
    summary = {"rendered": rendered, "skipped": skipped, "root": root}
    if timings:
        summary["median_seconds"] = {k: float(np.median([t[k] for t in timings])) for k in timings[0]}
    return summary
