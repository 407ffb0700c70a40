"""Toy labeled frames for smoke runs and timing: coloured rectangles and disks on a textured belt.

Each contaminant class has its own base colour (jittered per object) so that a small network can learn
the task in seconds; the background is grey noise with stripes. Frames follow the dataset layout and
are written with ``wastegan.data.layout.write_frame``. Deterministic per seed.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from wastegan.classes import CLASS_NAMES, NUM_CLASSES
from wastegan.data.layout import write_frame, write_meta

# Base RGB per class id 1..4 (background is textured grey).
_BASE_COLORS = {1: (220, 50, 50), 2: (170, 120, 60), 3: (60, 120, 230), 4: (70, 210, 80)}


def toy_frame(rng: np.random.Generator, width: int = 64, height: int = 48, objects: int = 3,
              ignore_border: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One (RGB uint8 (H, W, 3), mask uint8 (H, W)) pair; ``ignore_border`` pixels around objects get 255."""
    grey = rng.integers(90, 150)
    rgb = np.clip(grey + rng.normal(0, 12, (height, width, 1)), 0, 255).repeat(3, axis=2)
    stripes = 10 * np.sin(np.arange(width) / rng.uniform(2, 6))[None, :, None]
    rgb = np.clip(rgb + stripes, 0, 255).astype(np.uint8)
    mask = np.zeros((height, width), dtype=np.uint8)
    short = min(width, height)
    for _ in range(objects):
        cls = int(rng.integers(1, NUM_CLASSES))
        color = np.clip(np.array(_BASE_COLORS[cls]) + rng.integers(-20, 21, 3), 0, 255)
        shape = np.zeros_like(mask)
        cx, cy = int(rng.integers(0, width)), int(rng.integers(0, height))
        size = int(rng.integers(short // 8, short // 3 + 1))
        if rng.random() < 0.5:
            cv2.circle(shape, (cx, cy), size, 1, thickness=-1)
        else:
            cv2.rectangle(shape, (cx - size, cy - size // 2), (cx + size, cy + size // 2), 1, thickness=-1)
        inside = shape.astype(bool)
        rgb[inside] = color
        mask[inside] = cls
        if ignore_border:
            ring = cv2.dilate(shape, np.ones((2 * ignore_border + 1,) * 2, np.uint8)).astype(bool) & ~inside
            mask[ring & (mask == 0)] = 255
    return rgb, mask


def write_toy_dataset(root: str | os.PathLike, splits: dict[str, int], seed: int = 0, width: int = 64,
                      height: int = 48, meta: dict | None = None, **frame_kwargs) -> Path:
    """Write ``{split: n_frames}`` toy frames under ``root`` (plus meta.json with the class names)."""
    root = Path(root)
    for split_index, (split, n) in enumerate(sorted(splits.items())):
        rng = np.random.default_rng([seed, split_index])
        for i in range(n):
            rgb, mask = toy_frame(rng, width, height, **frame_kwargs)
            write_frame(root, split, f"toy_{i:05d}", rgb, mask)
    write_meta(root, {"classes": list(CLASS_NAMES), "domain": "toy", "seed": seed, **(meta or {})})
    return root
