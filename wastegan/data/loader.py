"""PyTorch dataset over the layout, with the project's one scale convention.

Scale and crop are kept apart (README, "Data layout"):

- ``scale``: a frame is resized so that its short side is ``scale`` pixels (area/bilinear for images,
  nearest-neighbour ONLY for masks, so no invalid ids appear at edges);
- ``crop``: models train on ``crop``² patches of such frames; the GAN learns patches of that size at the
  same scale, so its pairs are exactly what a segmenter at that scale trains on.

A *patch set* (a generated set whose meta.json records ``scale`` and ``crop``) already holds crop² patches
at its scale: its frames are used as they are, never resized again (resizing a patch to the short side
would change the scale it was generated at).

Modes:

- ``mode="random_crop"``: a random crop² patch and a random horizontal flip (training); with
  ``scale_jitter=(lo, hi)`` the patch covers ``crop / f`` pixels of the frame for f ~ U(lo, hi) and is
  resized to crop² (images bilinear, masks nearest), i.e. a zoom in or out around the nominal scale;
  with ``focus_prob > 0`` the patch is centred, with that probability, on a random pixel of a random
  contaminant class present in the frame (rare classes would otherwise be seen a few times an epoch);
  ``focus_balance="set"`` draws that class uniformly among the classes present anywhere in the set and the
  patch from a random frame holding it, so a class found in a quarter of the frames is centred as often as
  one found in all of them (``"frame"``: the indexed frame's own classes);
  with ``paste_prob > 0`` a contaminant instance of another frame of the set is pasted, with that
  probability, into the patch (copy-paste augmentation, Ghiasi et al. 2021): an instance is a connected
  component of one contaminant class in a resized mask (at least ``MIN_PASTE_AREA`` pixels), its class
  drawn uniformly over the classes that have instances, turned by a random multiple of 90° and mirrored
  at random, placed with its centre anywhere in the patch; its pixels overwrite the patch's image and
  mask. A rare class then appears on every kind of background, not only where it happened to lie;
- ``mode="center_crop"``: the central crop² patch (deterministic evaluation of square models),
- ``mode="full"``: the whole resized frame (segmenter evaluation and inference).

Items are ``{"image": float32 (3, H, W) in [0, 1], "mask": int64 (H, W), "name": str}``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from wastegan.data.layout import DatasetError, list_frames, read_image, read_mask, read_meta

MODES = ("random_crop", "center_crop", "full")
FOCUS_BALANCES = ("frame", "set")
MIN_PASTE_AREA = 30  # pixels at the set's scale: smaller components are slivers of occluded objects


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


def patch_set_scale(meta: dict[str, Any]) -> tuple[int, int] | None:
    """(scale, crop) of a patch set's meta.json (a generated set), or None for a set of whole frames."""
    scale, crop = meta.get("scale"), meta.get("crop")
    if isinstance(scale, int) and isinstance(crop, int) and not isinstance(scale, bool):
        return scale, crop
    return None


def draw_by_class(by_class: dict[int, list]) -> tuple[int, Any]:
    """(class, item): a class drawn uniformly over the keys, then one of its items (torch's global generator)."""
    classes = sorted(by_class)
    c = classes[int(torch.randint(0, len(classes), ()).item())]
    return c, by_class[c][int(torch.randint(0, len(by_class[c]), ()).item())]


def random_patch_box(h: int, w: int, size: int, rng: torch.Generator | None = None,
                     center: tuple[int, int] | None = None) -> tuple[int, int]:
    """(top, left) of a size² box inside an h x w frame: uniform, or as close to ``center`` as fits."""
    if center is None:
        top = int(torch.randint(0, h - size + 1, (), generator=rng).item())
        left = int(torch.randint(0, w - size + 1, (), generator=rng).item())
        return top, left
    cy, cx = center
    return int(np.clip(cy - size // 2, 0, h - size)), int(np.clip(cx - size // 2, 0, w - size))


class SegmentationDataset(torch.utils.data.Dataset):
    """Image/mask pairs of one split at ``scale`` (short side), cached in memory; see the module docstring.

    ``crop`` is the patch size of the crop modes (default: ``scale``); ``names`` restricts to a subset
    (e.g. a seeded sample of a synthetic set). Random choices use torch's global generator, seeded by the
    caller, so a seeded run draws the same patches.
    """

    def __init__(self, root: str | os.PathLike, split: str, scale: int, mode: str = "random_crop",
                 names: list[str] | None = None, cache: bool = True, crop: int | None = None,
                 scale_jitter: tuple[float, float] | None = None, focus_prob: float = 0.0,
                 focus_classes: tuple[int, ...] = (1, 2, 3, 4), focus_balance: str = "frame",
                 paste_prob: float = 0.0):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if scale < 8:
            raise ValueError(f"scale must be >= 8, got {scale}")
        crop = scale if crop is None else crop
        if not 8 <= crop <= scale:
            raise ValueError(f"crop must be in [8, scale={scale}], got {crop}")
        if scale_jitter is not None and not 0 < scale_jitter[0] <= scale_jitter[1]:
            raise ValueError(f"scale_jitter must be (low, high) with 0 < low <= high, got {scale_jitter}")
        if not 0.0 <= focus_prob <= 1.0:
            raise ValueError(f"focus_prob must be in [0, 1], got {focus_prob}")
        if focus_balance not in FOCUS_BALANCES:
            raise ValueError(f"focus_balance must be one of {', '.join(FOCUS_BALANCES)}, got {focus_balance!r}")
        if not 0.0 <= paste_prob <= 1.0:
            raise ValueError(f"paste_prob must be in [0, 1], got {paste_prob}")
        self.root = Path(root)
        self.split = split
        self.scale = scale
        self.crop = crop
        self.mode = mode
        self.scale_jitter = scale_jitter
        self.focus_prob = focus_prob
        self.focus_classes = tuple(focus_classes)
        self.focus_balance = focus_balance
        self.paste_prob = paste_prob
        self._frames_by_class: dict[int, list[int]] | None = None
        self._instances: dict[int, list[tuple[int, int, int, np.ndarray]]] | None = None
        self.patch_set = patch_set_scale(read_meta(self.root))
        if self.patch_set is not None and self.patch_set[0] != scale:
            raise DatasetError(f"{self.root / 'meta.json'}: a patch set at scale {self.patch_set[0]} cannot be "
                               f"read at scale {scale} (its patches would change scale)")
        frames = list_frames(self.root, split)
        if names is not None:
            by_name = {f.name: f for f in frames}
            missing = [n for n in names if n not in by_name]
            if missing:
                raise DatasetError(f"{self.root / split}: frame {missing[0]!r} not found")
            frames = [by_name[n] for n in names]
        self.frames = frames
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] | None = {} if cache else None
        self._focus: dict[int, dict[int, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.frames)

    def load_resized(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(RGB uint8, mask uint8) of frame ``index`` with the short side at ``scale`` (patch sets as stored)."""
        if self._cache is not None and index in self._cache:
            return self._cache[index]
        frame = self.frames[index]
        image, mask = read_image(frame.image), read_mask(frame.mask)
        if image.shape[:2] != mask.shape:
            raise DatasetError(f"{frame.mask}: mask size {mask.shape[::-1]} differs from image size "
                               f"{image.shape[1::-1]}")
        if self.patch_set is not None:
            if self.mode != "full" and min(mask.shape) < self.crop:
                raise DatasetError(f"{frame.image}: patch is {mask.shape[1]}x{mask.shape[0]}, smaller than crop "
                                   f"{self.crop}")
            pair = (image, mask)
        else:
            pair = resize_pair(image, mask, self.scale)
        if self._cache is not None:
            self._cache[index] = pair
        return pair

    def _focus_pixels(self, index: int, mask: np.ndarray) -> dict[int, np.ndarray]:
        if index not in self._focus:
            self._focus[index] = {c: np.argwhere(mask == c) for c in self.focus_classes if (mask == c).any()}
        return self._focus[index]

    def frames_by_class(self) -> dict[int, list[int]]:
        """Focus class -> indices of the frames holding it (scanned once, from the resized masks)."""
        if self._frames_by_class is None:
            found: dict[int, list[int]] = {}
            for i in range(len(self)):
                for c in self._focus_pixels(i, self.load_resized(i)[1]):
                    found.setdefault(c, []).append(i)
            self._frames_by_class = found
        return self._frames_by_class

    def instances(self) -> dict[int, list[tuple[int, int, int, np.ndarray]]]:
        """Contaminant class -> its instances in the set, each (frame index, top, left, boolean mask of the
        component inside its bounding box), from the resized masks (scanned once)."""
        if self._instances is None:
            found: dict[int, list[tuple[int, int, int, np.ndarray]]] = {}
            for i in range(len(self)):
                mask = self.load_resized(i)[1]
                for c in self.focus_classes:
                    n, labels, stats, _ = cv2.connectedComponentsWithStats((mask == c).astype(np.uint8), connectivity=8)
                    for k in range(1, n):
                        left, top, w, h, area = (int(v) for v in stats[k])
                        if area >= MIN_PASTE_AREA:
                            found.setdefault(c, []).append(
                                (i, top, left, labels[top:top + h, left:left + w] == k))
            self._instances = found
        return self._instances

    def _paste_instance(self, image: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The patch with one instance of another frame pasted in (copies; the cached frame is untouched)."""
        by_class = self.instances()
        if not by_class:
            return image, mask
        c, (index, top, left, shape) = draw_by_class(by_class)
        source = self.load_resized(index)[0][top:top + shape.shape[0], left:left + shape.shape[1]]
        turns, mirror = int(torch.randint(0, 4, ()).item()), bool(torch.rand(()).item() < 0.5)
        source, shape = np.rot90(source, turns), np.rot90(shape, turns)
        if mirror:
            source, shape = source[:, ::-1], shape[:, ::-1]
        h, w = mask.shape
        ih, iw = shape.shape
        cy, cx = int(torch.randint(0, h, ()).item()), int(torch.randint(0, w, ()).item())
        y0, x0 = cy - ih // 2, cx - iw // 2  # the instance's top-left in patch coordinates (may lie outside)
        py0, px0, py1, px1 = max(0, y0), max(0, x0), min(h, y0 + ih), min(w, x0 + iw)
        region = shape[py0 - y0:py1 - y0, px0 - x0:px1 - x0]
        image, mask = image.copy(), mask.copy()
        image[py0:py1, px0:px1][region] = source[py0 - y0:py1 - y0, px0 - x0:px1 - x0][region]
        mask[py0:py1, px0:px1][region] = c
        return image, mask

    def _focus_centre(self, index: int, mask: np.ndarray) -> tuple[int, tuple[int, int] | None]:
        """(frame index, patch centre) of a focused patch; the frame changes only with ``focus_balance="set"``."""
        if self.focus_balance == "set":
            by_class = self.frames_by_class()
            if not by_class:
                return index, None
            c, index = draw_by_class(by_class)
            chosen = self._focus_pixels(index, self.load_resized(index)[1])[c]
        else:
            pixels = self._focus_pixels(index, mask)
            if not pixels:
                return index, None
            classes = sorted(pixels)
            chosen = pixels[classes[int(torch.randint(0, len(classes), ()).item())]]
        cy, cx = chosen[int(torch.randint(0, len(chosen), ()).item())]
        return index, (int(cy), int(cx))

    def _random_patch(self, index: int, image: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        size = self.crop
        if self.scale_jitter is not None:
            lo, hi = self.scale_jitter
            factor = lo + (hi - lo) * float(torch.rand(()).item())
            size = int(max(8, round(self.crop / factor)))
        center = None
        if self.focus_prob > 0 and float(torch.rand(()).item()) < self.focus_prob:
            focus_index, center = self._focus_centre(index, mask)
            if focus_index != index:
                index = focus_index
                image, mask = self.load_resized(index)
        h, w = mask.shape
        size = min(h, w, size)
        top, left = random_patch_box(h, w, size, center=center)
        image, mask = image[top:top + size, left:left + size], mask[top:top + size, left:left + size]
        if self.paste_prob > 0 and float(torch.rand(()).item()) < self.paste_prob:
            image, mask = self._paste_instance(image, mask)  # at the frame's scale, before the zoom
        if size != self.crop:
            image = cv2.resize(image, (self.crop, self.crop), interpolation=cv2.INTER_LINEAR)
            mask = cv2.resize(mask, (self.crop, self.crop), interpolation=cv2.INTER_NEAREST)
        if torch.rand(()).item() < 0.5:
            image, mask = image[:, ::-1], mask[:, ::-1]
        return image, mask, index

    def __getitem__(self, index: int) -> dict:
        image, mask = self.load_resized(index)
        if self.mode == "random_crop":
            image, mask, index = self._random_patch(index, image, mask)
        elif self.mode == "center_crop":
            h, w = mask.shape
            s = self.crop
            top, left = (h - s) // 2, (w - s) // 2
            image, mask = image[top:top + s, left:left + s], mask[top:top + s, left:left + s]
        image_t = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)
        mask_t = torch.from_numpy(np.ascontiguousarray(mask)).long()
        return {"image": image_t, "mask": mask_t, "name": self.frames[index].name}
