"""Real mini-batches for GAN training: labeled image/mask crops and optional unlabeled images.

Labeled frames come from ``wastegan.data.SegmentationDataset(mode="random_crop")`` (short side resized
to ``scale``, a random crop² patch, horizontal flip, nearest-neighbour masks): the patches a segmenter at
the same scale trains on. Unlabeled images (SemanticGAN's extra
data for D_rgb) get the same image treatment. The order of frames is a seeded permutation per epoch
whose position is part of the checkpoint, so a resumed run sees exactly the batches it would have.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from wastegan.data.layout import list_frames, read_image
from wastegan.data.loader import SegmentationDataset, random_patch_box, resize_short_side


class ShuffledBatches:
    """Endless batches of indices into ``n`` items: a fresh seeded permutation every epoch."""

    def __init__(self, n: int, batch_size: int, seed: int):
        if n < 1:
            raise ValueError("no training frames")
        self.n, self.batch_size, self.seed = n, batch_size, seed
        self.epoch, self.position = 0, 0
        self._perm: list[int] | None = None

    def _permutation(self) -> list[int]:
        if self._perm is None:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
            self._perm = torch.randperm(self.n, generator=g).tolist()
        return self._perm

    def next(self) -> list[int]:
        out = []
        while len(out) < self.batch_size:
            if self.position >= self.n:
                self.epoch, self.position, self._perm = self.epoch + 1, 0, None
            out.append(self._permutation()[self.position])
            self.position += 1
        return out

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "position": self.position}

    def load_state_dict(self, state: dict) -> None:
        self.epoch, self.position, self._perm = int(state["epoch"]), int(state["position"]), None


def one_hot_mask(mask: torch.Tensor, num_classes: int) -> torch.Tensor:
    """(B, H, W) int ids (255 = ignore) -> (B, C, H, W) float one-hot, all zeros at ignored pixels."""
    valid = mask < num_classes
    onehot = F.one_hot(torch.where(valid, mask, torch.zeros_like(mask)), num_classes)
    return onehot.permute(0, 3, 1, 2).to(torch.float32) * valid.unsqueeze(1)


class UnlabeledImages(torch.utils.data.Dataset):
    """Images of ``ROOT/train/data`` (masks not needed), short side at ``scale``, random crop² + flip."""

    def __init__(self, root: str | os.PathLike, scale: int, crop: int):
        self.root = Path(root)
        self.scale, self.crop = scale, crop
        self.frames = list_frames(self.root, "train", require_masks=False)
        self._cache: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> torch.Tensor:
        if index not in self._cache:
            self._cache[index] = resize_short_side(read_image(self.frames[index].image), self.scale)
        image = self._cache[index]
        s = self.crop
        h, w = image.shape[:2]
        top, left = random_patch_box(h, w, s)
        image = image[top:top + s, left:left + s]
        if torch.rand(()).item() < 0.5:
            image = image[:, ::-1]
        return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)


class RealBatches:
    """Labeled (and optionally unlabeled) real batches: images in [-1, 1], masks one-hot."""

    def __init__(self, data_root: str | os.PathLike, scale: int, crop: int, batch_size: int, num_classes: int,
                 seed: int, unlabeled_root: str | os.PathLike | None = None):
        self.labeled = SegmentationDataset(data_root, "train", scale, mode="random_crop", crop=crop)
        self.num_classes = num_classes
        self.order = ShuffledBatches(len(self.labeled), batch_size, seed)
        self.unlabeled = UnlabeledImages(unlabeled_root, scale, crop) if unlabeled_root else None
        self.unlabeled_order = (ShuffledBatches(len(self.unlabeled), batch_size, seed + 1)
                                if self.unlabeled is not None else None)

    def next(self) -> dict[str, torch.Tensor]:
        items = [self.labeled[i] for i in self.order.next()]
        images = torch.stack([it["image"] for it in items]) * 2.0 - 1.0
        masks = torch.stack([it["mask"] for it in items])
        for it in items:
            bad = it["mask"][(it["mask"] >= self.num_classes) & (it["mask"] != 255)]
            if bad.numel():
                raise ValueError(f"frame {it['name']}: mask id {int(bad[0])} >= num_classes {self.num_classes}")
        batch = {"image": images, "mask": masks, "onehot": one_hot_mask(masks, self.num_classes)}
        if self.unlabeled is not None:
            batch["unlabeled"] = torch.stack([self.unlabeled[i] for i in self.unlabeled_order.next()]) * 2.0 - 1.0
        return batch

    def state_dict(self) -> dict:
        return {"labeled": self.order.state_dict(),
                "unlabeled": self.unlabeled_order.state_dict() if self.unlabeled_order else None}

    def load_state_dict(self, state: dict) -> None:
        self.order.load_state_dict(state["labeled"])
        if self.unlabeled_order is not None and state.get("unlabeled"):
            self.unlabeled_order.load_state_dict(state["unlabeled"])
