"""Procedural waste objects, one seeded generator per ZeroWaste class.

    from drake_systems.objects import load_object
    obj = load_object(class_id=3, seed=7)       # WasteObject: paths to visual.obj / collision_*.obj, mass ...

``load_object`` looks the object up in the mesh cache (``drake_systems.mesh_cache``) under
``objects/<class name>/v<generator version>/<seed>`` and generates it only when it is missing, so a
second call (or a second run) does not regenerate anything. ``generate_object`` builds the meshes in
memory without touching the cache.

Generators (``paper``, ``rigid_plastic``, ``cardboard``, ``metal``, ``soft_plastic``) each expose
``CLASS_ID``, ``VERSION`` and ``generate(rng) -> GeneratedObject``; bump ``VERSION`` whenever a change
alters the output, so stale cache entries are never reused.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

from drake_systems.mesh_cache import MeshCache
from drake_systems.objects import cardboard, metal, paper, rigid_plastic, soft_plastic
from drake_systems.objects.base import GeneratedObject, WasteObject, build_entry, load_entry
from wastegan.classes import CLASS_NAMES

GENERATORS: dict[int, ModuleType] = {m.CLASS_ID: m for m in (paper, rigid_plastic, cardboard, metal, soft_plastic)}
# Names of the generated material per class id (class 0 of ZeroWaste is "background"; its objects are paper).
MATERIAL_NAMES = {0: "paper", 1: "rigid_plastic", 2: "cardboard", 3: "metal", 4: "soft_plastic"}

__all__ = ["GENERATORS", "GeneratedObject", "WasteObject", "generate_object", "load_object", "object_key"]


def _generator(class_id: int) -> ModuleType:
    try:
        return GENERATORS[int(class_id)]
    except KeyError:
        raise ValueError(f"no waste generator for class id {class_id!r}; expected one of "
                         f"{', '.join(f'{k} ({CLASS_NAMES[k]})' for k in GENERATORS)}") from None


def object_rng(class_id: int, seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(class_id), 0x5EED]))


def generate_object(class_id: int, seed: int) -> GeneratedObject:
    """Build the meshes of object (class_id, seed) in memory (deterministic)."""
    if int(seed) < 0:
        raise ValueError(f"object seed must be >= 0, got {seed}")
    return _generator(class_id).generate(object_rng(class_id, seed))


def object_key(class_id: int, seed: int) -> str:
    gen = _generator(class_id)
    return f"objects/{MATERIAL_NAMES[gen.CLASS_ID]}/v{gen.VERSION}/{int(seed):06d}"


def load_object(class_id: int, seed: int, cache: MeshCache | None = None) -> WasteObject:
    """The cached object (class_id, seed); generated and written to the cache on a miss."""
    cache = cache or MeshCache()
    gen = _generator(class_id)

    def build(folder):
        build_entry(folder, generate_object(class_id, seed), gen.CLASS_ID, int(seed), gen.VERSION)

    return load_entry(cache.get_or_build(object_key(class_id, seed), build))
