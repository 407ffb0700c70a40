"""The sorting-line worlds: the seeded colour post-process, the first worlds kept as plant_v1 /
lab_v1 (same frames as before), and a tiny render of the new plant domain."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from drake_systems.dataset import frame_seed, render_frame
from drake_systems.mesh_cache import MeshCache
from drake_systems.objects import generate_object
from drake_systems.postprocess import ImageEffects, apply_effects, motion_blur_kernel, sample_effects
from drake_systems.presets import PostProcessPreset, load_preset
from drake_systems.scene import sample_scene

# Frame i of split "train", seed 0, at 96x72, as the first worlds render (domains "plant" and "lab" of render
# version 2, before the sorting-line revision) with the library versions pinned in pyproject.toml: the
# scene spec's sha256[:16] (sampling is NumPy and mesh generation, the same on every CPU) and the frames
# themselves in tests/data/first_world_frames.npz. The frames are compared by content, not by bytes: VTK's
# rasteriser and the physics settle round differently on other CPUs, so a label image may differ at a few
# edge pixels and colour by a few levels there. (Their byte digests on the machine that recorded them:
# plant_v1 0 ba1460cad781fb7e / 2551f84ee4e53251, plant_v1 1 c8e9aa79cca52524 / c6028de4a5f6840c,
# lab_v1 0 c350c95be1aa80f3 / 0cc479265e04be22.)
FIRST_WORLD_SPECS = {
    ("plant_v1", 0): "483cb70c78399d03",
    ("plant_v1", 1): "aa02ae183b9dedcc",
    ("lab_v1", 0): "6d0c42ee1914c447",
}
FIRST_WORLD_FRAMES = Path(__file__).parent / "data" / "first_world_frames.npz"
MAX_LABEL_CHANGE = 0.005  # share of pixels whose class may differ (object edges)
MAX_MEAN_COLOUR_CHANGE = 2.0  # grey levels, mean absolute difference over the frame


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("sorting_line_cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("WASTEGAN_CACHE", str(path))
        yield MeshCache()


def test_effects_are_seeded_and_deterministic():
    preset = load_preset("plant").postprocess
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    a, b = sample_effects(preset, 7, 64), sample_effects(preset, 7, 64)
    assert a == b and a != sample_effects(preset, 8, 64)
    assert not a.identity and 60 <= a.jpeg_quality <= 85
    assert np.array_equal(apply_effects(rgb, a), apply_effects(rgb, b))
    assert not np.array_equal(apply_effects(rgb, a), apply_effects(rgb, sample_effects(preset, 8, 64)))
    assert not np.array_equal(apply_effects(rgb, a), rgb)
    assert sample_effects(PostProcessPreset(), 7, 64).identity  # the first worlds: no post-process
    assert np.array_equal(apply_effects(rgb, sample_effects(PostProcessPreset(), 7, 64)), rgb)


def test_each_effect_does_what_it_says():
    kernel = motion_blur_kernel(5.0, 0.0)
    assert kernel.sum() == pytest.approx(1.0) and kernel[kernel.shape[0] // 2].sum() == pytest.approx(1.0)
    stripes = np.zeros((32, 32, 3), np.uint8)
    stripes[:, ::4] = 255  # vertical lines: a blur along x smears them, a blur along y would not
    blurred = apply_effects(stripes, ImageEffects(motion_blur_px=5.0))
    assert blurred[:, ::4].mean() < 200 and blurred[:, 2::4].mean() > 20
    assert np.array_equal(apply_effects(stripes, ImageEffects(motion_blur_px=5.0, motion_blur_angle_deg=90.0))[4:-4],
                          stripes[4:-4])
    grey = np.full((33, 45, 3), 200, np.uint8)
    vignetted = apply_effects(grey, ImageEffects(vignetting=0.3))
    assert vignetted[16, 22, 0] == 200 and vignetted[0, 0, 0] == 140
    noisy = apply_effects(grey, ImageEffects(noise_sigma=4.0, noise_seed=3))
    assert 3.0 < noisy.astype(float).std() < 5.0
    assert np.array_equal(noisy, apply_effects(grey, ImageEffects(noise_sigma=4.0, noise_seed=3)))
    with pytest.raises(ValueError, match="uint8"):
        apply_effects(grey.astype(np.float32), ImageEffects(noise_sigma=1.0))


@pytest.mark.parametrize("domain,index", sorted(FIRST_WORLD_SPECS))
def test_first_worlds_render_the_frames_they_rendered_before(cache, domain, index):
    spec = sample_scene(domain, frame_seed(0, "train", index), width=96, height=72, cache=cache)
    assert hashlib.sha256(json.dumps(spec.to_dict(), sort_keys=True).encode()).hexdigest()[:16] == \
        FIRST_WORLD_SPECS[(domain, index)]
    frame = render_frame(spec, cache)
    stored = np.load(FIRST_WORLD_FRAMES)
    rgb, mask = stored[f"{domain}_{index}_rgb"], stored[f"{domain}_{index}_mask"]
    assert frame["mask"].shape == mask.shape and (frame["mask"] != mask).mean() <= MAX_LABEL_CHANGE
    assert np.abs(frame["rgb"].astype(float) - rgb).mean() <= MAX_MEAN_COLOUR_CHANGE
    assert len(np.unique(mask)) >= 2  # the stored frame shows objects, not an empty surface
    assert all(o.object_set == "basic" for o in spec.objects) and spec.effects.identity


def test_new_plant_frame_has_the_class_ids_and_effects(cache):
    spec = sample_scene("plant", frame_seed(0, "train", 1), width=128, height=96, cache=cache)
    assert all(o.object_set == "sorting_line" for o in spec.objects)
    assert not spec.effects.identity and spec.surface.wear > 0
    frame = render_frame(spec, cache)
    ids = set(np.unique(frame["mask"]).tolist())
    assert ids <= {0, 1, 2, 3, 4} and 0 in ids and len(ids) >= 2  # paper and belt are 0, some contaminant shows
    assert (frame["mask"] == 0).mean() > 0.6
    assert frame["rgb"].shape == (96, 128, 3)
    again = render_frame(sample_scene("plant", frame_seed(0, "train", 1), width=128, height=96, cache=cache), cache)
    assert np.array_equal(frame["rgb"], again["rgb"]) and np.array_equal(frame["mask"], again["mask"])


@pytest.mark.parametrize("class_id", [0, 1, 2, 3, 4])
def test_sorting_line_objects_are_sized_for_the_plant_view(class_id):
    # the plant camera sees ~0.76 m across: sheets, boards, bottles and films span 20-35 % of it
    spans = [max(generate_object(class_id, seed, "sorting_line").visual.extents[:2]) for seed in range(6)]
    low, high = {3: (0.07, 0.2)}.get(class_id, (0.1, 0.4))
    assert low <= np.median(spans) <= high


def test_sorting_line_paper_has_at_most_a_2x2_grid_of_collision_tiles():
    # the plant piles ~30 sheets: 2x2 tiles per sheet keep its build and settle within the render budget
    parts = [len(generate_object(0, seed, "sorting_line").collision) for seed in range(8)]
    assert max(parts) <= 4 and min(parts) >= 1
