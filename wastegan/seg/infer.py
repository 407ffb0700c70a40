"""The segmenter inference API used by evaluation, the grasp CLI and the robot cell.

    seg = Segmenter.load("best.pt")
    labels, logits = seg.predict(rgb)      # rgb (H, W, 3) uint8 -> (H, W) uint8, (C, H, W) float32

Scale convention (README, "Data layout"): the frame is resized so that its short side equals the checkpoint's
``scale``, normalised, padded (edge replication, bottom/right) to a multiple of the encoder's output
stride and run whole through the network (fully convolutional; training used ``crop``² patches at the
same scale); the padding is cropped off the logits, which are divided by the checkpoint's softmax
temperature (fitted on validation frames, so softmax(logits) is a calibrated probability) and resized
back to the native frame size bilinearly; labels are their argmax.

Checkpoint file (``format: wastegan-segmenter``, version 2): arch, encoder, classes, num_classes, scale,
crop, calibration (temperature, ECE before/after on val), operating_point (the region score threshold the
grasp selector uses by default, fitted on val: ``wastegan.seg.calibration.fit_operating_point``; None in
checkpoints made before it), normalisation, output_stride, state_dict,
plus provenance (data, ratio, seed, val mIoU, config). Version-1 checkpoints (one ``image_size`` that
was both the short side and the crop) are refused with a message saying why.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from wastegan.classes import IGNORE_INDEX
from wastegan.pretrained import IMAGENET_MEAN, IMAGENET_STD
from wastegan.torch_files import load_torch_file

CHECKPOINT_FORMAT = "wastegan-segmenter"
CHECKPOINT_VERSION = 2
TRAIN_STATE_FORMAT = "wastegan-segmenter-train-state"
REQUIRED_KEYS = ("arch", "encoder", "classes", "num_classes", "scale", "crop", "normalization", "state_dict")


class CheckpointError(ValueError):
    """A checkpoint file that is missing, unreadable, or not a segmenter checkpoint (names the file)."""


def normalize(images: torch.Tensor, mean: tuple[float, ...], std: tuple[float, ...]) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1] -> (x - mean) / std per channel."""
    m = torch.tensor(mean, dtype=images.dtype, device=images.device).view(1, -1, 1, 1)
    s = torch.tensor(std, dtype=images.dtype, device=images.device).view(1, -1, 1, 1)
    return (images - m) / s


def forward_padded(model: torch.nn.Module, images: torch.Tensor, stride: int) -> torch.Tensor:
    """Logits (B, C, H, W) for normalised images (B, 3, H, W) of any size: pad to ``stride``, run, crop."""
    h, w = images.shape[-2:]
    pad_h, pad_w = (-h) % stride, (-w) % stride
    if pad_h or pad_w:
        images = F.pad(images, (0, pad_w, 0, pad_h), mode="replicate")
    return model(images)[..., :h, :w]


def argmax_channels(logits: torch.Tensor) -> torch.Tensor:
    """Argmax over the class axis of (C, H, W) logits as (H, W) uint8; ties go to the lowest class id.

    A running maximum over the C planes: torch's ``argmax(dim=0)`` over a short leading axis is about
    20x slower on CPU (≈60 ms vs 3 ms for 5 x 480 x 640), which would dominate the robot loop.
    """
    best = logits[0].clone()
    labels = torch.zeros(logits.shape[1:], dtype=torch.uint8, device=logits.device)
    for c in range(1, logits.shape[0]):
        better = logits[c] > best
        best = torch.maximum(best, logits[c])
        labels[better] = c
    return labels


def make_checkpoint(state_dict: dict[str, torch.Tensor], *, arch: str, encoder: str,
                    classes: list[str] | tuple[str, ...], scale: int, crop: int, output_stride: int,
                    mean=IMAGENET_MEAN, std=IMAGENET_STD, provenance: dict[str, Any] | None = None,
                    calibration: dict[str, Any] | None = None,
                    model_options: dict[str, Any] | None = None,
                    operating_point: dict[str, Any] | None = None) -> dict[str, Any]:
    """The dict ``Segmenter.load`` reads (only builtins and tensors, so ``weights_only`` loading works)."""
    return {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "arch": arch,
        "encoder": encoder,
        "classes": list(classes),
        "num_classes": len(classes),
        "ignore_index": IGNORE_INDEX,
        "scale": int(scale),
        "crop": int(crop),
        "calibration": calibration,
        "operating_point": operating_point,
        "output_stride": int(output_stride),
        "model_options": dict(model_options or {}),
        "normalization": {"input": "rgb / 255", "mean": list(mean), "std": list(std)},
        "state_dict": {k: v.detach().cpu().clone() for k, v in state_dict.items()},
        **(provenance or {}),
    }


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load and validate a segmenter checkpoint dict; CheckpointError/FileNotFoundError name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"segmenter checkpoint not found: {path}")
    ckpt = load_torch_file(path, "checkpoint file (corrupt or truncated?)", CheckpointError)
    if isinstance(ckpt, dict) and ckpt.get("format") == TRAIN_STATE_FORMAT:
        raise CheckpointError(f"{path}: this is a training state for --resume; load best.pt from the run folder")
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a wastegan segmenter checkpoint (no format '{CHECKPOINT_FORMAT}')")
    if "scale" not in ckpt and "image_size" in ckpt:
        raise CheckpointError(
            f"{path}: a version-1 segmenter checkpoint (image_size {ckpt['image_size']}: frames shrunk to that "
            f"short side, where small contaminants are a few pixels); this version keeps scale and crop apart "
            f"and stores a calibration, so retrain it with 'wastegan seg train'")
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"{path}: segmenter checkpoint lacks {', '.join(missing)}")
    if len(ckpt["classes"]) != ckpt["num_classes"]:
        raise CheckpointError(f"{path}: {len(ckpt['classes'])} class names but num_classes={ckpt['num_classes']}")
    return ckpt


def write_half_precision_checkpoint(source: str | os.PathLike, target: str | os.PathLike) -> Path:
    """Copy a segmenter checkpoint with its floating-point weights stored as float16, half the bytes (for
    shipping: a U-Net / ResNet-18 is 50 MB in float32). ``Segmenter.load`` computes in float32 as always; the
    predictions change only by the rounding of the weights to float16 (11 significant bits)."""
    from wastegan.atomic import torch_save
    from wastegan.device import half_precision_state

    ckpt = read_checkpoint(source)
    torch_save(Path(target), {**ckpt, "state_dict": half_precision_state(ckpt["state_dict"]),
                              "weights_dtype": "float16"})
    return Path(target)


class Segmenter:
    """A trained segmentation network with its checkpoint's scale and normalisation (CPU by default)."""

    def __init__(self, model: torch.nn.Module, meta: dict[str, Any], device: str | torch.device = "cpu"):
        from wastegan.device import resolve_device

        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.meta = {k: v for k, v in meta.items() if k != "state_dict"}
        self.arch: str = meta["arch"]
        self.encoder: str = meta["encoder"]
        self.classes: list[str] = list(meta["classes"])
        self.num_classes: int = int(meta["num_classes"])
        self.scale: int = int(meta["scale"])
        self.crop: int = int(meta["crop"])
        calibration = meta.get("calibration") or {}
        self.temperature: float = float(calibration.get("temperature", 1.0))
        # the region score threshold fitted on val (None in checkpoints made before operating points)
        self.operating_point: dict[str, Any] | None = meta.get("operating_point")
        self.output_stride: int = int(meta.get("output_stride", 32))
        self.mean = tuple(meta["normalization"]["mean"])
        self.std = tuple(meta["normalization"]["std"])

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> Segmenter:
        """Rebuild the network from ``path`` (no weight download) on ``device`` (the file is read on the CPU,
        whatever device trained it); raises CheckpointError on a bad file."""
        from wastegan.seg.models import build_model

        ckpt = read_checkpoint(path)
        try:
            model = build_model(ckpt["arch"], ckpt["encoder"], ckpt["num_classes"],
                                options=ckpt.get("model_options"))
            # float16 weights of a shipped file become float32: load_state_dict copies into the parameters' dtype
            model.load_state_dict(ckpt["state_dict"])
        except (RuntimeError, ValueError, KeyError) as err:
            raise CheckpointError(f"{path}: weights do not fit {ckpt['arch']}/{ckpt['encoder']}: {err}") from None
        seg = cls(model, ckpt, device)
        seg.path = Path(path)
        return seg

    def to(self, device: str | torch.device) -> Segmenter:
        """Move the network to ``device`` (``auto``, ``cpu``, ``cuda[:N]``; ``wastegan.device``); returns self."""
        from wastegan.device import resolve_device

        self.device = resolve_device(device)
        self.model = self.model.to(self.device)
        return self

    def __repr__(self) -> str:
        return (f"Segmenter(arch={self.arch!r}, encoder={self.encoder!r}, scale={self.scale}, crop={self.crop}, "
                f"temperature={self.temperature:.3f}, classes={self.num_classes})")

    @torch.inference_mode()
    def predict_patches(self, patches: np.ndarray, batch: int = 32) -> np.ndarray:
        """Calibrated logits (N, C, h, w) for patches (N, h, w, 3) uint8 that are already at this model's
        scale (e.g. GAN samples of the same scale, or crops of frames resized to it): no resizing."""
        patches = np.asarray(patches)
        if patches.ndim != 4 or patches.shape[3] != 3 or patches.dtype != np.uint8:
            raise ValueError(f"predict_patches expects (N, h, w, 3) uint8, got {patches.dtype} {patches.shape}")
        out = []
        for start in range(0, len(patches), batch):
            x = torch.from_numpy(np.ascontiguousarray(patches[start:start + batch])).to(self.device)
            x = x.permute(0, 3, 1, 2).float().div_(255.0)
            logits = forward_padded(self.model, normalize(x, self.mean, self.std), self.output_stride)
            out.append((logits / self.temperature).float().cpu().numpy())
        return np.concatenate(out)

    @torch.inference_mode()
    def predict(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Labels (H, W) uint8 and calibrated logits (C, H, W) float32 (softmax = probability) at the native
        size of ``rgb`` (H, W, 3) uint8."""
        from wastegan.data.loader import resize_short_side

        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"predict expects an RGB uint8 image (H, W, 3), got {rgb.dtype} {rgb.shape}")
        h, w = rgb.shape[:2]
        small = resize_short_side(rgb, self.scale)
        x = torch.from_numpy(np.ascontiguousarray(small)).to(self.device).permute(2, 0, 1)[None].float().div_(255.0)
        logits = forward_padded(self.model, normalize(x, self.mean, self.std), self.output_stride)
        if self.temperature != 1.0:
            logits = logits / self.temperature
        if logits.shape[-2:] != (h, w):
            logits = F.interpolate(logits, size=(h, w), mode="bilinear", align_corners=False)
        logits = logits[0].float()
        labels = argmax_channels(logits)
        return labels.cpu().numpy(), logits.cpu().numpy()
