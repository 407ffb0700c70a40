"""What a waste-object generator returns, how it is stored in the mesh cache, and how it is read back.

A generator turns a seeded ``numpy.random.Generator`` into a ``GeneratedObject``: a textured visual
mesh, one or a few convex collision parts, and a mass from its material (areal or volumetric density).
``build_entry`` writes it into a cache folder::

    visual.obj + material.mtl + material_0.png    visual mesh (normals, texture coordinates)
    collision_0.obj, collision_1.obj, ...          convex parts (each is its own convex hull)
    info.json                                      class, seed, version, variant, mass, centre of mass,
                                                   inertia about the centre of mass, extents

``WasteObject`` is the loaded entry (paths + mass properties) that the Drake scene registers.
Frames: every mesh is expressed in its body frame B, whose origin is the centre of the visual mesh's
axis-aligned bounding box.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from drake_systems.mesh_cache import export_plain_obj, export_textured_obj
from wastegan.atomic import write_json

MAX_HULL_VERTICES = 48


@dataclasses.dataclass
class GeneratedObject:
    visual: trimesh.Trimesh
    collision: list[trimesh.Trimesh]
    mass: float  # kg
    variant: str  # e.g. "bottle", "crumpled_sheet"
    specular: float = 0.1  # material specular level in [0, 1]
    shininess: float = 8.0


@dataclasses.dataclass(frozen=True)
class WasteObject:
    class_id: int
    seed: int
    version: int
    variant: str
    folder: Path
    mass: float
    com: tuple[float, float, float]  # centre of mass in B (m)
    inertia: tuple[tuple[float, ...], ...]  # 3x3 rotational inertia about the centre of mass, in B (kg m^2)
    extents: tuple[float, float, float]  # visual bounding-box size (m)
    n_collision: int

    @property
    def visual_path(self) -> Path:
        return self.folder / "visual.obj"

    @property
    def collision_paths(self) -> list[Path]:
        return [self.folder / f"collision_{i}.obj" for i in range(self.n_collision)]

    def collision_vertices(self) -> np.ndarray:
        """(N, 3) vertices of all convex parts in B (used for placement footprints)."""
        return np.concatenate([_read_obj_vertices(p) for p in self.collision_paths])


def _read_obj_vertices(path: Path) -> np.ndarray:
    rows = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
    return np.asarray(rows, dtype=np.float64)


def smooth_vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals where coincident vertices (texture seams, poles) share one normal,
    so seams do not show as shading creases."""
    key = np.round(vertices / 1e-7).astype(np.int64)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    p = vertices[faces]
    face_n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # length = 2 * area
    acc = np.zeros((inverse.max() + 1, 3))
    for corner in range(3):
        np.add.at(acc, inverse[faces[:, corner]], face_n)
    acc /= np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)
    return acc[inverse]


def textured_mesh(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, image: np.ndarray) -> trimesh.Trimesh:
    """Trimesh with per-vertex texture coordinates, a diffuse image and smooth normals, recentred on
    its bounding-box centre (the body frame origin)."""
    vertices = np.asarray(vertices, float)
    vertices = vertices - 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(faces, np.int64), process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=np.asarray(uv, float), image=Image.fromarray(image))
    mesh.vertex_normals = smooth_vertex_normals(vertices, mesh.faces)
    return mesh


def closed_copy(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh with coincident vertices merged regardless of texture coordinates (seams closed)."""
    closed = trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces), process=False)
    closed.merge_vertices(merge_tex=True, merge_norm=True)
    closed.remove_unreferenced_vertices()
    return closed


def reduced_hull(points: np.ndarray, max_vertices: int = MAX_HULL_VERTICES) -> trimesh.Trimesh:
    """Convex hull of ``points`` with at most ``max_vertices`` vertices: farthest-point sampling of the
    full hull's vertices keeps its extremes (corners, rims) and drops near-coplanar ones, which keeps
    convex-convex contact queries cheap."""
    hull = trimesh.convex.convex_hull(np.asarray(points, float))
    vertices = np.asarray(hull.vertices)
    if len(vertices) <= max_vertices:
        return hull
    centre = vertices.mean(axis=0)
    chosen = [int(np.argmax(np.linalg.norm(vertices - centre, axis=1)))]
    dist = np.linalg.norm(vertices - vertices[chosen[0]], axis=1)
    for _ in range(max_vertices - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(vertices - vertices[chosen[-1]], axis=1))
    return trimesh.convex.convex_hull(vertices[chosen])


def convex_parts(points: np.ndarray, tiles: tuple[int, int] = (1, 1), overlap: float = 0.02,
                 max_vertices: int = MAX_HULL_VERTICES) -> list[trimesh.Trimesh]:
    """Convex hull(s) of ``points``: one hull, or a ``tiles`` = (nx, ny) grid of hulls over the x-y
    bounding box. Tiled thin sheets (a) follow their crumples, so objects on them do not float on
    the hull of the highest crumple, and (b) get one point contact per tile, so a sheet resting on a
    flat support has several contact points instead of rocking on one. ``overlap`` is the fraction
    of the extent that neighbouring tiles share."""
    points = np.asarray(points, float)
    nx, ny = tiles
    if nx * ny <= 1:
        return [reduced_hull(points, max_vertices)]
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    pad = overlap * (hi - lo)
    edges_x, edges_y = np.linspace(lo[0], hi[0], nx + 1), np.linspace(lo[1], hi[1], ny + 1)
    parts = []
    for i in range(nx):
        for j in range(ny):
            inside = ((points[:, 0] >= edges_x[i] - pad[0]) & (points[:, 0] <= edges_x[i + 1] + pad[0])
                      & (points[:, 1] >= edges_y[j] - pad[1]) & (points[:, 1] <= edges_y[j + 1] + pad[1]))
            if inside.sum() >= 4:
                parts.append(reduced_hull(points[inside], max_vertices))
    return parts


def build_entry(folder: Path, obj: GeneratedObject, class_id: int, seed: int, version: int) -> None:
    """Write ``obj`` into a (temporary) cache folder; see the module docstring for the files."""
    export_textured_obj(obj.visual, folder, specular=obj.specular, shininess=obj.shininess)
    for i, part in enumerate(obj.collision):
        export_plain_obj(part, folder / f"collision_{i}.obj")
    hull = trimesh.convex.convex_hull(np.concatenate([np.asarray(p.vertices) for p in obj.collision]))
    # Solid-hull mass distribution scaled to the material mass: a fair inertia for rigid-body contact.
    unit = hull.volume
    com = hull.center_mass
    inertia = hull.moment_inertia * (obj.mass / unit)  # about the centre of mass, density 1 -> scaled
    info = {
        "class_id": class_id, "seed": seed, "version": version, "variant": obj.variant,
        "mass": float(obj.mass), "com": com.tolist(), "inertia": inertia.tolist(),
        "extents": np.ptp(np.asarray(obj.visual.vertices), axis=0).tolist(),
        "n_collision": len(obj.collision),
    }
    write_json(folder / "info.json", info)


def load_entry(folder: Path) -> WasteObject:
    info = json.loads((Path(folder) / "info.json").read_text())
    return WasteObject(
        class_id=int(info["class_id"]), seed=int(info["seed"]), version=int(info["version"]),
        variant=str(info["variant"]), folder=Path(folder), mass=float(info["mass"]),
        com=tuple(float(v) for v in info["com"]),
        inertia=tuple(tuple(float(v) for v in row) for row in info["inertia"]),
        extents=tuple(float(v) for v in info["extents"]), n_collision=int(info["n_collision"]),
    )
