"""On-disk cache of generated meshes: one folder per entry, created atomically.

Layout::

    CACHE_ROOT/<key>/            e.g.  objects/metal/v1/000042/
        visual.obj               triangle mesh with vertex normals and texture coordinates
        material.mtl             its material (diffuse texture, specular terms)
        material_0.png           the diffuse texture image
        ...                      whatever else the entry's builder writes (collision hulls, info.json)

``CACHE_ROOT`` is, in order: the ``root`` argument, the ``WASTEGAN_CACHE`` environment variable,
``~/.cache/wastegan``. An entry is built into a temporary sibling folder and renamed into place only
when its builder returned, so readers never see a half-written entry and concurrent builders of the
same key do not corrupt each other (the first rename wins; the loser's folder is discarded).

Every entry gets its own folder because mesh exporters write materials and textures under fixed
names next to the mesh (trimesh's .obj export writes material.mtl and material_0.png whatever the mesh is
called, so two meshes in one folder would overwrite each other's textures).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

DEFAULT_CACHE = Path("~/.cache/wastegan")
ENV_VAR = "WASTEGAN_CACHE"
COMPLETE_MARKER = ".complete"


def cache_root(root: str | os.PathLike | None = None) -> Path:
    """The cache root: ``root`` if given, else $WASTEGAN_CACHE, else ~/.cache/wastegan."""
    if root is not None:
        return Path(root).expanduser()
    env = os.environ.get(ENV_VAR)
    return Path(env).expanduser() if env else DEFAULT_CACHE.expanduser()


class MeshCache:
    """Folders of generated assets keyed by a relative path; ``builds`` counts cache misses."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = cache_root(root)
        self.builds = 0

    def path(self, key: str) -> Path:
        key_path = Path(key)
        if key_path.is_absolute() or ".." in key_path.parts:
            raise ValueError(f"mesh cache key must be a relative path without '..', got {key!r}")
        return self.root / key_path

    def contains(self, key: str) -> bool:
        return (self.path(key) / COMPLETE_MARKER).is_file()

    def get_or_build(self, key: str, build: Callable[[Path], None]) -> Path:
        """Folder of entry ``key``; calls ``build(tmp_folder)`` to fill it when missing."""
        final = self.path(key)
        if (final / COMPLETE_MARKER).is_file():
            return final
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
        try:
            build(tmp)
            (tmp / COMPLETE_MARKER).write_text("")
            if final.exists() and not (final / COMPLETE_MARKER).is_file():
                shutil.rmtree(final)  # a folder left by an interrupted older writer
            try:
                os.rename(tmp, final)
            except OSError:
                if not (final / COMPLETE_MARKER).is_file():
                    raise
                # another process finished the same entry first; keep theirs
            else:
                self.builds += 1
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
        return final


def export_textured_obj(mesh, folder: Path, specular: float = 0.1, shininess: float = 8.0) -> Path:
    """Write ``mesh`` (trimesh.Trimesh with TextureVisuals) as visual.obj in ``folder`` with trimesh.

    The .obj carries vertex normals (RenderEngineVtk needs them) and texture coordinates; trimesh
    writes material.mtl and material_0.png beside it. The material is set here so the diffuse texture
    is not dimmed (Kd = 1) and the specular term fits the material (paper matte, metal shiny).
    """
    import trimesh

    image = getattr(getattr(mesh.visual, "material", None), "image", None)
    if not isinstance(mesh.visual, trimesh.visual.TextureVisuals) or image is None:
        raise ValueError(f"{folder}/visual.obj: mesh has no texture image to export")
    level = int(round(255 * float(np.clip(specular, 0.0, 1.0))))
    mesh.visual.material = trimesh.visual.material.SimpleMaterial(
        image=image, diffuse=(255, 255, 255, 255), ambient=(255, 255, 255, 255),
        specular=(level, level, level, 255), glossiness=float(shininess))
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "visual.obj"
    mesh.export(path, include_normals=True)
    return path


def export_plain_obj(mesh, path: Path) -> Path:
    """Write an untextured mesh (e.g. a convex collision hull) as .obj with normals."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path, include_normals=True, include_texture=False)
    return path
