"""Procedural waste objects: closed visual meshes with normals and texture, convex collision parts,
plausible sizes and masses, deterministic per seed, cached on disk."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from drake_systems.mesh_cache import MeshCache
from drake_systems.objects import GENERATORS, generate_object, load_object
from drake_systems.objects.base import closed_copy

# (min longest side m, max longest side m, min mass kg, max mass kg) per class id
PLAUSIBLE = {
    0: (0.06, 0.32, 0.0002, 0.01),  # paper sheets and balls
    1: (0.06, 0.32, 0.002, 0.06),  # bottles, cups, trays
    2: (0.08, 0.45, 0.005, 0.2),  # cardboard
    3: (0.05, 0.14, 0.004, 0.08),  # cans
    4: (0.08, 0.45, 0.0001, 0.01),  # films and bags
}
SEEDS = range(4)


@pytest.mark.parametrize("class_id", sorted(GENERATORS))
def test_generator_meshes_are_closed_textured_and_convex(class_id):
    for seed in SEEDS:
        obj = generate_object(class_id, seed)
        mesh = obj.visual
        assert isinstance(mesh.visual, trimesh.visual.TextureVisuals)
        assert mesh.visual.uv.shape == (len(mesh.vertices), 2)
        assert mesh.visual.material.image.size[0] >= 64
        normals = np.asarray(mesh.vertex_normals)
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-3)
        closed = closed_copy(mesh)
        assert closed.is_watertight, f"class {class_id} seed {seed} ({obj.variant}) visual mesh is not closed"
        assert closed.volume > 0  # outward-facing triangles
        assert 1 <= len(obj.collision) <= 4
        for part in obj.collision:
            assert part.is_convex and part.is_watertight and part.volume > 0
        # the collision parts approximate the visual mesh: distance outside the nearest part is small
        outside = np.full(len(mesh.vertices), np.inf)
        for part in obj.collision:
            # convex part: distance outside = largest signed offset over its face planes
            offsets = np.einsum("vfk,fk->vf", mesh.vertices[:, None, :] - part.triangles[None, :, 0, :],
                                part.face_normals)
            outside = np.minimum(outside, offsets.max(axis=1))
        assert np.mean(outside <= 3e-3) > 0.9 and outside.max() < 0.015
        longest = float(np.ptp(mesh.vertices, axis=0).max())
        lo, hi, m_lo, m_hi = PLAUSIBLE[class_id]
        assert lo <= longest <= hi, f"class {class_id} seed {seed}: size {longest:.3f} m"
        assert m_lo <= obj.mass <= m_hi, f"class {class_id} seed {seed}: mass {obj.mass * 1000:.2f} g"


def test_generation_is_deterministic_and_seeds_differ():
    a, b, c = generate_object(3, 5), generate_object(3, 5), generate_object(3, 6)
    assert np.array_equal(a.visual.vertices, b.visual.vertices)
    assert np.array_equal(np.asarray(a.visual.visual.material.image), np.asarray(b.visual.visual.material.image))
    assert a.visual.vertices.shape != c.visual.vertices.shape or not np.allclose(a.visual.vertices, c.visual.vertices)


def test_can_diameter_matches_a_drink_can():
    diameters = []
    for seed in range(12):
        obj = generate_object(3, seed)
        if obj.variant == "drink_can":  # upright and not crushed: x-y extent is the diameter
            diameters.append(float(np.ptp(obj.visual.vertices[:, 0])))
    assert diameters and all(0.055 <= d <= 0.07 for d in diameters)


def test_cache_hit_on_second_call(tmp_path):
    cache = MeshCache(tmp_path)
    first = load_object(1, 3, cache)
    assert cache.builds == 1
    stamp = first.visual_path.stat().st_mtime_ns
    second = load_object(1, 3, cache)
    assert cache.builds == 1  # no regeneration
    assert second == first and second.visual_path.stat().st_mtime_ns == stamp
    # a fresh cache object on the same folder (a second run) finds it too
    again = MeshCache(tmp_path)
    load_object(1, 3, again)
    assert again.builds == 0
    files = {p.name for p in first.folder.iterdir()}
    assert {"visual.obj", "material.mtl", "material_0.png", "info.json", "collision_0.obj"} <= files
    text = first.visual_path.read_text()
    assert "\nvn " in text and "\nvt " in text and "mtllib" in text
    assert not [p for p in tmp_path.rglob("*.tmp")]  # no temporary folders left behind


def test_cache_root_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("WASTEGAN_CACHE", str(tmp_path / "env_cache"))
    assert MeshCache().root == tmp_path / "env_cache"
    with pytest.raises(ValueError, match="relative path"):
        MeshCache(tmp_path).path("../escape")


def test_unknown_class_is_a_clear_error():
    with pytest.raises(ValueError, match="no waste generator for class id 7"):
        generate_object(7, 0)
