"""Paper (ZeroWaste class 0, background): office sheets, newspaper and magazine pages, flat, curled or
crumpled, 10-30 cm, plus loosely crumpled balls.

Sheets are thin slabs (``shapes.star_slab_mesh``) over a rectangle or torn outline whose top follows
a crumple height field (smooth noise + one or two folds). The visual slab is 1.5 mm thick so it
renders from both sides; the mass uses the real grammage: m = g · A with g = 45-90 g/m² and A the
sheet area. Collision: a 2x2 grid of convex tiles of the sheet (``base.convex_parts``); a ball is
one hull.
"""

from __future__ import annotations

import numpy as np

from drake_systems.objects import shapes, textures
from drake_systems.objects.base import GeneratedObject, convex_parts, textured_mesh

CLASS_ID = 0
VERSION = 1
VISUAL_THICKNESS = 0.0015  # m


def crumple_field(rng: np.random.Generator, half: np.ndarray, amplitude: float, folds: int):
    """Height field z(xy) for a sheet: smooth random bumps plus V-shaped folds along random lines."""
    waves = rng.normal(size=(6, 2)) * (2 * np.pi / (2 * half.max())) * rng.uniform(0.8, 2.5)
    phases = rng.uniform(0, 2 * np.pi, 6)
    weights = rng.uniform(0.3, 1.0, 6)
    weights /= weights.sum()
    lines = [(rng.normal(size=2), rng.uniform(-0.5, 0.5) * half.min(), rng.uniform(0.3, 1.0) * amplitude)
             for _ in range(folds)]

    def height(xy: np.ndarray) -> np.ndarray:
        z = amplitude * (np.sin(xy @ waves.T + phases) @ weights)
        for normal, offset, depth in lines:
            n = normal / np.linalg.norm(normal)
            z = z + depth * (1.0 - np.abs(xy @ n - offset) / half.max())
        return z

    return height


def sheet(rng: np.random.Generator, kind: str, length: float, aspect: float, amplitude: float,
          folds: int, torn: bool) -> tuple:
    half = np.array([length / 2, length * aspect / 2])
    outline = shapes.rectangle_outline(half[0], half[1], 64)
    if torn:
        outline = shapes.jagged_outline(rng, outline, 0.18, 7)
    vertices, faces, uv = shapes.star_slab_mesh(outline, 8, crumple_field(rng, half, amplitude, folds),
                                                VISUAL_THICKNESS)
    image = textures.paper_texture(rng, kind)
    mesh = textured_mesh(vertices, faces, uv, image)
    outline_area = 0.5 * abs(np.sum(outline[:, 0] * np.roll(outline[:, 1], -1)
                                    - outline[:, 1] * np.roll(outline[:, 0], -1)))
    return mesh, convex_parts(mesh.vertices, (2, 2), max_vertices=24), outline_area


def crumpled_ball(rng: np.random.Generator, kind: str) -> tuple:
    radius = rng.uniform(0.04, 0.065)
    rows = 14
    angle = np.linspace(-np.pi / 2, np.pi / 2, rows)
    grid = shapes.revolve(radius * np.cos(angle), radius * np.sin(angle), 24)
    directions = grid / np.maximum(np.linalg.norm(grid, axis=-1, keepdims=True), 1e-12)
    bumps = shapes.direction_noise(rng, directions, 10, rng.uniform(4.0, 7.0))
    grid = grid * (1.0 + 0.22 * bumps[..., None]) * np.array([1.0, rng.uniform(0.75, 1.0), rng.uniform(0.6, 0.9)])
    vertices, faces, uv = shapes.latlong_mesh(grid)
    mesh = textured_mesh(vertices, faces, uv, textures.paper_texture(rng, kind, size=128))
    # an A4-ish sheet worth of paper scrunched into the ball
    area = rng.uniform(0.03, 0.06)
    return mesh, convex_parts(mesh.vertices), area


def generate(rng: np.random.Generator) -> GeneratedObject:
    kind = str(rng.choice(["office", "newspaper", "magazine", "plain"], p=[0.35, 0.3, 0.2, 0.15]))
    grammage = {"newspaper": 0.045, "magazine": 0.09}.get(kind, 0.08)  # kg / m^2
    style = rng.choice(["flat", "curled", "crumpled", "ball"], p=[0.35, 0.3, 0.25, 0.1])
    if style == "ball":
        mesh, parts, area = crumpled_ball(rng, kind)
    else:
        length = rng.uniform(0.14, 0.30)
        aspect = rng.uniform(0.6, 0.8)
        amplitude, folds = {"flat": (0.002, 0), "curled": (0.006, 1), "crumpled": (0.012, 2)}[style]
        torn = rng.random() < (0.5 if style == "crumpled" else 0.2)
        if style == "crumpled":
            length *= 0.75  # crumpling shrinks the footprint
        mesh, parts, area = sheet(rng, kind, length, aspect, amplitude * rng.uniform(0.6, 1.4), folds, torn)
    return GeneratedObject(visual=mesh, collision=parts, mass=float(grammage * area), variant=f"{style}_{kind}",
                           specular=0.03, shininess=4.0)
