"""Dataset validation (``wastegan data check``): every file readable, sizes paired, ids valid."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from wastegan.camera import PinholeCamera
from wastegan.config import from_dict
from wastegan.data.layout import SPLITS, DatasetError, list_frames, read_depth, read_image, read_mask, read_meta


@dataclasses.dataclass
class CheckReport:
    root: Path
    frames: dict[str, int]  # split -> number of valid frames
    with_depth: dict[str, int]

    def summary(self) -> str:
        parts = [f"{s}: {n} frames ({self.with_depth[s]} with depth)" for s, n in self.frames.items()]
        return f"{self.root}: OK — " + "; ".join(parts)


def check_dataset(root: str | os.PathLike, splits: tuple[str, ...] | None = None) -> CheckReport:
    """Validate a dataset; raises DatasetError naming the first offending file.

    ``splits=None`` checks every split folder present (at least one must exist); named splits must exist.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder not found")
    meta = read_meta(root)  # absent is fine (ZeroWaste-f has none); present, it must be a JSON object
    if "camera" in meta:  # the intrinsics grasp deprojection reads: typed, finite, positive sizes
        camera = from_dict(PinholeCamera, meta["camera"], f"{Path(root) / 'meta.json'}: camera")
        if camera.width < 1 or camera.height < 1 or camera.fx <= 0 or camera.fy <= 0:
            raise DatasetError(f"{Path(root) / 'meta.json'}: camera: width, height, fx and fy must be > 0, got "
                               f"{camera.width}, {camera.height}, {camera.fx}, {camera.fy}")
    if splits is None:
        splits = tuple(s for s in SPLITS if (root / s).is_dir())
        if not splits:
            raise DatasetError(f"{root}: no split folders (expected one of {', '.join(SPLITS)})")
    frames: dict[str, int] = {}
    depths: dict[str, int] = {}
    for split in splits:
        listed = list_frames(root, split, require_masks=True)
        n_depth = 0
        for frame in listed:
            image = read_image(frame.image)
            mask = read_mask(frame.mask)
            if mask.shape != image.shape[:2]:
                raise DatasetError(
                    f"{frame.mask}: mask size {mask.shape[1]}x{mask.shape[0]} differs from image "
                    f"{frame.image.name} size {image.shape[1]}x{image.shape[0]}"
                )
            if frame.depth is not None:
                depth = read_depth(frame.depth)
                if depth.shape != image.shape[:2]:
                    raise DatasetError(f"{frame.depth}: depth size {depth.shape[::-1]} differs from image size "
                                       f"{image.shape[1::-1]}")
                if not np.isfinite(depth).any():
                    raise DatasetError(f"{frame.depth}: depth image holds no valid reading")
                n_depth += 1
        frames[split] = len(listed)
        depths[split] = n_depth
    return CheckReport(root, frames, depths)
