"""Rigid plastic (ZeroWaste class 1): bottles, cups, trays and clamshells, clear or coloured.

Bottles and cups are surfaces of revolution (a cup is a closed wall profile: outside up, over the
rim, inside down); bottles may be crushed (squashed across one axis). Trays and clamshells are
flattened superellipsoids (rounded boxes). Mass is a thin shell: m = ρ · S · t with PET/PP density
ρ = 900-1400 kg/m³ and wall t = 0.25-0.5 mm (for a cup S counts both faces of the wall, so it is
halved). Collision: one convex hull.
"""

from __future__ import annotations

import numpy as np

from drake_systems.objects import shapes, textures
from drake_systems.objects.base import GeneratedObject, closed_copy, convex_parts, textured_mesh

CLASS_ID = 1
VERSION = 1


def bottle(rng: np.random.Generator) -> tuple:
    radius = rng.uniform(0.03, 0.045)
    height = rng.uniform(0.17, 0.3)
    neck = rng.uniform(0.012, 0.016)
    shoulder = rng.uniform(0.6, 0.75) * height
    r = np.array([0.0, radius * 0.8, radius, radius, radius * 0.97, radius, radius * 0.8, neck * 1.3,
                  neck, neck, neck * 1.15, neck * 1.15, 0.0])
    z = np.array([0.0, 0.0, 0.01, 0.3 * height, 0.45 * height, shoulder, shoulder + 0.06 * height,
                  height - 0.06, height - 0.03, height - 0.02, height - 0.02, height, height])
    grid = shapes.revolve(r, z - height / 2, 28)
    crushed = rng.random() < 0.4
    if crushed:  # flattened across the axis that ends up vertical
        grid *= np.array([rng.uniform(0.3, 0.7), 1.0, 1.0])
    # lay it on its side: bottles on a belt lie down (axis along x)
    grid = grid[..., [2, 1, 0]] * np.array([1.0, 1.0, -1.0])
    v = shapes.profile_arclength(r, z)
    cap_fraction = 1.0 - float(v[9])
    return grid, v, cap_fraction, "bottle" + ("_crushed" if crushed else ""), 1.0


def cup(rng: np.random.Generator) -> tuple:
    bottom, top = rng.uniform(0.022, 0.032), rng.uniform(0.036, 0.048)
    height = rng.uniform(0.07, 0.12)
    wall = 0.002
    r = np.array([0.0, bottom, top, top + wall, top - wall, bottom - wall, 0.0])
    z = np.array([0.0, 0.0, height, height, height - wall, wall, wall])
    grid = shapes.revolve(r, z - height / 2, 28)
    grid = grid[..., [2, 1, 0]] * np.array([1.0, 1.0, -1.0])  # on a belt cups lie on their side
    v = shapes.profile_arclength(r, z)
    return grid, v, 0.0, "cup", 0.5


def tray(rng: np.random.Generator) -> tuple:
    half = (rng.uniform(0.05, 0.11), rng.uniform(0.04, 0.08), rng.uniform(0.012, 0.035))
    grid = shapes.superellipsoid_grid(half, rng.uniform(0.15, 0.35), rng.uniform(0.15, 0.3), 14, 28)
    return grid, None, 0.0, "clamshell" if half[2] > 0.022 else "tray", 1.0


def generate(rng: np.random.Generator) -> GeneratedObject:
    kind = rng.choice(["bottle", "cup", "tray"], p=[0.5, 0.25, 0.25])
    grid, v_coords, cap_fraction, variant, area_factor = {"bottle": bottle, "cup": cup, "tray": tray}[kind](rng)
    vertices, faces, uv = shapes.latlong_mesh(grid, v_coords=v_coords)
    clear = rng.random() < 0.55
    image = textures.plastic_texture(rng, clear, cap_fraction)
    mesh = textured_mesh(vertices, faces, uv, image)
    density, wall = rng.uniform(900.0, 1400.0), rng.uniform(0.00025, 0.0005)
    mass = density * closed_copy(mesh).area * area_factor * wall
    return GeneratedObject(visual=mesh, collision=convex_parts(mesh.vertices), mass=float(mass),
                           variant=("clear_" if clear else "coloured_") + variant, specular=0.5, shininess=30.0)
