"""Render a ZeroWaste-like labeled RGB-D dataset with Drake (``wastegan data render``).

    render_dataset(domain, split, n, seed, out, width=640, height=480) -> {"rendered", "skipped", "root", ...}

For frame i of a split: seed_i = SeedSequence([seed, crc32(split), i]) -> ``scene.sample_scene``
-> ``scene.build_physics`` (collision-only SAP plant) -> ``scene.settle`` -> the settled poses are
drawn by a ``render_session.FrameRenderer`` that lives for the whole run (colour, depth, labels)
-> the colour image goes through the scene's seeded camera effects (``SceneSpec.effects``,
``drake_systems.postprocess``; labels and depth are left as rendered)
-> ``wastegan.data.layout.write_frame`` (RGB PNG, class-id mask PNG, uint16 mm depth PNG with
0 = no return). The same (domain, seed, split, i, size) always gives the same frame, whatever was
rendered before it (the renderer keeps no geometry of one frame into the next), so a run can stop
anywhere and resume: frames whose files are all present are skipped. Beside each frame,
``SPLIT/scenes/NAME.json`` records the sampled scene (object classes, mesh seeds, initial poses,
lights, the jittered camera) and how the settle ended.

``ROOT/meta.json`` holds the class names/ids, the nominal camera (intrinsics + pose; per-frame
jitter is in the scene files), the domain preset values, the seeds, the tool version and the
render version. Resuming with settings that contradict it (another domain, seed or image size for
the same split, or a split rendered by another render version) is an error naming meta.json, so a
dataset never mixes frames of different recipes silently.

The summary also carries the median wall and CPU seconds per stage (``STAGES``) of the frames
this call rendered.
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
from drake_systems.objects import OBJECT_SETS
from drake_systems.postprocess import apply_effects
from drake_systems.presets import DomainPreset, load_preset
from drake_systems.render_session import FrameRenderer
from drake_systems.scene import (
    SURFACE_VERSION,
    SceneSpec,
    bin_paper_share,
    build_physics,
    labels_to_classes,
    labels_to_instances,
    nominal_camera,
    sample_scene,
    settle,
)
from wastegan.atomic import remove_stale_temps, write_json
from wastegan.classes import CLASS_NAMES, IGNORE_INDEX
from wastegan.config import to_dict
from wastegan.data.layout import (
    DEPTH_DIR,
    IMAGE_DIR,
    MASK_DIR,
    SPLITS,
    check_set_size,
    frame_is_complete,
    read_meta,
    split_dir,
    write_frame,
    write_meta,
)
from wastegan.locking import folder_lock

META_FORMAT = 1
# Bumped whenever the same scene renders to other pixels. 2: camera headlight is a point light
# (no shadow pass), images come from a persistent RenderEngineVtk (render_session.FrameRenderer).
# 3: the sorting-line worlds (plant, lab) and the colour post-process; plant_v1 and lab_v1 render the
# pixels version 2 rendered for plant and lab.
RENDER_VERSION = 3


MAX_PIXELS = 4096 * 4096  # the largest frame a render accepts (the renderer's buffers and the PNGs)


def frame_seed(seed: int, split: str, index: int) -> int:
    """Seed of frame ``index`` of ``split``: independent of every other frame."""
    entropy = [int(seed), zlib.crc32(split.encode()), int(index)]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)[0])


def frame_name(index: int) -> str:
    return f"{index:06d}"


class _Clock:
    """Wall (perf_counter) and CPU (process_time: all threads of this process, so the renderer's
    rasteriser threads count too) seconds since the last ``lap``."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self) -> tuple[float, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        lap = (wall - self.wall, cpu - self.cpu)
        self.wall, self.cpu = wall, cpu
        return lap


def render_frame(spec: SceneSpec, cache: MeshCache | None = None, renderer: FrameRenderer | None = None) -> dict:
    """Settle and render one scene: {"rgb", "depth", "mask", "instances", "paper_share", "settle", "timing",
    "cpu"}; instances is the scene object index per pixel (-1 = none), paper_share the share of the
    pixels inside the bin that see paper (``scene.bin_paper_share``; None without a bin), timing and cpu
    the wall and CPU seconds of build (physics diagram), settle and render.

    Physics runs in a collision-only plant (``scene.build_physics``); the settled poses are drawn by
    ``renderer`` (a ``FrameRenderer`` kept across frames; a new one when None). The frame equals
    what ``scene.build_world`` renders for the same scene (depth and labels exactly, colour to
    within shadow-map sampling at a few pixels) and then passes the colour image through the
    scene's camera effects (``spec.effects``)."""
    cache = cache or MeshCache()
    renderer = renderer or FrameRenderer(cache)
    clock = _Clock()
    world = build_physics(spec, cache)
    simulator = world.simulator()
    build = clock.lap()
    result = settle(simulator, world.plant, world.handles, spec.settle)
    poses = world.object_poses(simulator.get_context())
    settled = clock.lap()
    rgb, depth, label = renderer.render(spec, poses)
    rgb = apply_effects(rgb, spec.effects)
    mask = labels_to_classes(label, world.handles)
    instances = labels_to_instances(label, world.handles) - 1
    share = bin_paper_share(spec, depth, instances) if spec.surface.kind == "bin" else None
    rendered = clock.lap()
    stages = {"build": build, "settle": settled, "render": rendered}
    return {"rgb": rgb, "depth": depth, "mask": mask, "instances": instances, "paper_share": share, "settle": result,
            "timing": {k: v[0] for k, v in stages.items()}, "cpu": {k: v[1] for k, v in stages.items()}}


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
        "object_set": preset.objects.object_set,
        "generators": {CLASS_NAMES[k]: {"module": m.__name__, "version": m.VERSION}
                       for k, m in OBJECT_SETS[preset.objects.object_set].items()},
        "postprocess": {"module": "drake_systems.postprocess", "per_frame": "SPLIT/scenes/NAME.json effects",
                        "applies_to": "colour image only"},
        "surface_version": SURFACE_VERSION,
        "render_version": RENDER_VERSION,
        "splits": {split: {"seed": seed, "n": n, "width": width, "height": height, "domain": preset.name,
                           "render_version": RENDER_VERSION}},
    }


def _merge_meta(root: Path, meta: dict, split: str, renders: bool = True) -> dict:
    """Existing meta.json + this split's entry; raises ValueError on contradicting settings.
    ``renders``: this run adds frames (a split of another render version may only be left as is)."""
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
        old_version = int(previous.get("render_version", 1))
        if old_version != entry["render_version"] and not renders:
            entry["render_version"] = old_version  # nothing new is drawn: the split stays what it was
        elif old_version != entry["render_version"]:
            raise ValueError(f"{path}: split {split!r} was rendered by render version {old_version}, this tool "
                             f"renders version {entry['render_version']} (other pixels for the same scenes); "
                             f"render into another --out so the split does not mix both")
        entry["n"] = max(int(previous.get("n", 0)), entry["n"])
    merged = dict(old)
    merged.setdefault("splits", {})[split] = entry
    merged["tool"] = meta["tool"]
    merged["render_version"] = meta["render_version"]
    return merged


def render_dataset(domain: str, split: str, n: int, seed: int, out: str | os.PathLike, width: int = 640,
                   height: int = 480, cache: MeshCache | None = None, progress: bool = True) -> dict:
    """Render ``n`` frames of ``domain`` into ``out/split`` (resuming); see the module docstring.

    ``out`` is locked while it renders (``wastegan.locking``: a second render into it is refused), and
    the temporary files a killed render left there are removed first."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    if width < 16 or height < 16 or width * height > MAX_PIXELS:
        raise ValueError(f"image size must be at least 16x16 and at most {MAX_PIXELS} pixels, got {width}x{height}")
    # a frame's PNGs (colour, mask, 16-bit depth) take at least a byte a pixel together
    check_set_size(out, n, width * height)
    preset = load_preset(domain)
    root = Path(out)
    with folder_lock(root):  # one writer per dataset; so a killed run's temporary files can go
        for folder in (root, *(split_dir(root, split) / sub for sub in (IMAGE_DIR, MASK_DIR, DEPTH_DIR, "scenes"))):
            remove_stale_temps(folder)
        return _render_locked(preset, split, n, seed, root, width, height, cache or MeshCache(), progress)


def _render_locked(preset: DomainPreset, split: str, n: int, seed: int, root: Path, width: int, height: int,
                   cache: MeshCache, progress: bool) -> dict:
    missing = any(not frame_is_complete(root, split, frame_name(i), with_depth=True) for i in range(n))
    meta = _merge_meta(root, build_meta(preset, split, seed, n, width, height), split, renders=missing)
    root.mkdir(parents=True, exist_ok=True)
    write_meta(root, meta)

    rendered = skipped = 0
    timings: list[dict] = []
    renderer = FrameRenderer(cache)  # one render engine set for the whole run
    for index in tqdm(range(n), desc=f"render {preset.name}/{split}", unit="frame", disable=not progress):
        name = frame_name(index)
        if frame_is_complete(root, split, name, with_depth=True):
            skipped += 1
            continue
        timings.append(produce_frame(preset, split, seed, index, root, width, height, cache, renderer))
        rendered += 1
    summary = {"rendered": rendered, "skipped": skipped, "root": root}
    if timings:
        summary["median_seconds"] = {k: float(np.median([t["wall"][k] for t in timings])) for k in STAGES}
        summary["median_cpu_seconds"] = {k: float(np.median([t["cpu"][k] for t in timings])) for k in STAGES}
    return summary


STAGES = ("sample", "build", "settle", "render", "write", "total")


def produce_frame(preset: DomainPreset, split: str, seed: int, index: int, root: Path, width: int, height: int,
                  cache: MeshCache, renderer: FrameRenderer) -> dict:
    """Sample, settle, render and write frame ``index`` of ``split``; returns its wall and CPU
    seconds per stage ({"wall": {...}, "cpu": {...}, "objects", "settle"}), see ``STAGES``."""
    name = frame_name(index)
    clock = _Clock()
    spec = sample_scene(preset, frame_seed(seed, split, index), width=width, height=height, cache=cache)
    sample = clock.lap()
    frame = render_frame(spec, cache, renderer)
    clock.lap()
    record = spec.to_dict()
    record["settle_result"] = to_dict(frame["settle"])
    record["paper_share"] = frame["paper_share"]
    record["frame"] = {"split": split, "index": index, "seed": seed, "render_version": RENDER_VERSION}
    write_json(split_dir(root, split) / "scenes" / f"{name}.json", record)
    write_frame(root, split, name, frame["rgb"], frame["mask"], frame["depth"])
    write = clock.lap()
    wall = {"sample": sample[0], **frame["timing"], "write": write[0]}
    cpu = {"sample": sample[1], **frame["cpu"], "write": write[1]}
    wall["total"], cpu["total"] = sum(wall.values()), sum(cpu.values())
    return {"wall": wall, "cpu": cpu, "objects": len(spec.objects), "settle": frame["settle"]}
