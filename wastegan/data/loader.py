"""PyTorch dataset over the layout, with the project's one scale convention.

A frame is resized so that its short side equals ``image_size`` (area/bilinear for images,
nearest-neighbour ONLY for masks, so no invalid ids appear at edges), then:

- ``mode="random_crop"``: a random image_size² crop and a random horizontal flip (training),
- ``mode="center_crop"``: the central image_size² crop (deterministic evaluation of square models),
- ``mode="full"``: the whole resized frame (segmenter evaluation).

Items are ``{"image": float32 (3, H, W) in [0, 1], "mask": int64 (H, W), "name": str}``.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import torch

from wastegan.data.layout import DatasetError, list_frames, read_image, read_mask

MODES = ("random_crop", "center_crop", "full")


def resize_short_side(image: np.ndarray, size: int, nearest: bool = False) -> np.ndarray:
    h, w = image.shape[:2]
    scale = size / min(h, w)
    new_w, new_h = max(size, round(w * scale)), max(size, round(h * scale))
    if (new_w, new_h) == (w, h):
        return image
    if nearest:
        interp = cv2.INTER_NEAREST
    else:
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    return cv2.resize(image, (new_w, new_h), interpolation=interp)


def resize_pair(image: np.ndarray, mask: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    return resize_short_side(image, size), resize_short_side(mask, size, nearest=True)


class SegmentationDataset(torch.utils.data.Dataset):
    """Image/mask pairs of one split, resized per the scale convention and cached in memory.

    ``names`` restricts to a subset (e.g. a seeded sample of a synthetic set).
    """

    def __init__(self, root: str | os.PathLike, split: str, image_size: int, mode: str = "random_crop",
                 names: list[str] | None = None, cache: bool = True):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if image_size < 8:
            raise ValueError(f"image_size must be >= 8, got {image_size}")
        self.root = Path(root)
        self.split = split
        self.image_size = image_size
        self.mode = mode
        frames = list_frames(self.root, split)
        if names is not None:
            by_name = {f.name: f for f in frames}
            missing = [n for n in names if n not in by_name]
            if missing:
                raise DatasetError(f"{self.root / split}: frame {missing[0]!r} not found")
            frames = [by_name[n] for n in names]
        self.frames = frames
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] | None = {} if cache else None

    def __len__(self) -> int:
        return len(self.frames)

    def load_resized(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(RGB uint8, mask uint8) of frame ``index`` with the short side at image_size."""
        if self._cache is not None and index in self._cache:
            return self._cache[index]
        frame = self.frames[index]
        image, mask = read_image(frame.image), read_mask(frame.mask)
        if image.shape[:2] != mask.shape:
            raise DatasetError(f"{frame.mask}: mask size {mask.shape[::-1]} differs from image size "
                               f"{image.shape[1::-1]}")
        pair = resize_pair(image, mask, self.image_size)
        if self._cache is not None:
            self._cache[index] = pair
        return pair

    def __getitem__(self, index: int) -> dict:
        image, mask = self.load_resized(index)
        s = self.image_size
        h, w = mask.shape
        if self.mode == "random_crop":
            # torch's global generator: seeded by the caller / DataLoader worker seeding.
            top = int(torch.randint(0, h - s + 1, ()).item())
            left = int(torch.randint(0, w - s + 1, ()).item())
            image, mask = image[top:top + s, left:left + s], mask[top:top + s, left:left + s]
            if torch.rand(()).item() < 0.5:
                image, mask = image[:, ::-1], mask[:, ::-1]
        elif self.mode == "center_crop":
            top, left = (h - s) // 2, (w - s) // 2
            image, mask = image[top:top + s, left:left + s], mask[top:top + s, left:left + s]
        image_t = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)
        mask_t = torch.from_numpy(np.ascontiguousarray(mask)).long()
        return {"image": image_t, "mask": mask_t, "name": self.frames[index].name}
