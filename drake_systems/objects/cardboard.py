"""Cardboard (ZeroWaste class 2): flattened boxes and torn pieces of brown corrugated board, some
printed or taped, 12-40 cm.

A flattened box is a 3-6 mm slab over a rectangle (cut corners, a slight warp); a torn piece uses a
jagged outline. Mass: corrugated board has an effective density of about 110-160 kg/m³, so
m = ρ · A · t with the board thickness t. Collision: a 2x2 grid of convex tiles (several contact
points when it lies flat).
"""

from __future__ import annotations

import numpy as np

from drake_systems.objects import shapes, textures
from drake_systems.objects.base import GeneratedObject, convex_parts, textured_mesh

CLASS_ID = 2
VERSION = 1


def generate(rng: np.random.Generator) -> GeneratedObject:
    torn = rng.random() < 0.45
    length = rng.uniform(0.12, 0.25) if torn else rng.uniform(0.2, 0.4)
    half = np.array([length / 2, length * rng.uniform(0.5, 0.9) / 2])
    thickness = rng.uniform(0.003, 0.006)
    outline = shapes.rectangle_outline(half[0], half[1], 48)
    if torn:
        outline = shapes.jagged_outline(rng, outline, 0.22, 6)
    else:
        cut = rng.uniform(0.0, 0.12) * half.min()  # cut-off corners of flaps
        corner = (np.abs(outline[:, 0]) > half[0] - cut) & (np.abs(outline[:, 1]) > half[1] - cut)
        outline[corner] *= 0.97
    warp_axis = rng.normal(size=2)
    warp_axis /= np.linalg.norm(warp_axis)
    warp = rng.uniform(-0.01, 0.01)
    max_half = half.max()

    def height(xy: np.ndarray) -> np.ndarray:
        return warp * ((xy @ warp_axis) / max_half) ** 2  # gentle bending of a stiff board

    vertices, faces, uv = shapes.star_slab_mesh(outline, 4, height, thickness)
    mesh = textured_mesh(vertices, faces, uv, textures.cardboard_texture(rng))
    area = 0.5 * abs(np.sum(outline[:, 0] * np.roll(outline[:, 1], -1) - outline[:, 1] * np.roll(outline[:, 0], -1)))
    density = rng.uniform(110.0, 160.0)
    parts = convex_parts(mesh.vertices, (2, 2), max_vertices=24)
    return GeneratedObject(visual=mesh, collision=parts, mass=float(density * area * thickness),
                           variant="torn_piece" if torn else "flattened_box", specular=0.02, shininess=3.0)
