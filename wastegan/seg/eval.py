"""Evaluate a segmenter checkpoint on one split: full frames at native size through ``Segmenter.predict``,
one confusion matrix over the whole split, IoU per class, mIoU over the 5 classes, pixel accuracy
(see ``wastegan.seg.metrics`` for the conventions), and the expected calibration error of the softmax
with the checkpoint's temperature and without it (``wastegan.seg.calibration``). Results as JSON plus a
Markdown table.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from wastegan.atomic import write_json, write_text
from wastegan.classes import IGNORE_INDEX
from wastegan.data.layout import DatasetError, list_frames, read_image, read_mask
from wastegan.device import resolve_device
from wastegan.seg.calibration import CalibrationStats
from wastegan.seg.data import check_classes
from wastegan.seg.infer import Segmenter
from wastegan.seg.metrics import ConfusionMatrix


def evaluate(checkpoint: str | os.PathLike | Segmenter, data: str | os.PathLike, split: str = "test",
             out: str | os.PathLike | None = None, progress: bool = True,
             device: str | torch.device = "cpu") -> dict[str, Any]:
    """Metrics of ``checkpoint`` on ``data/split``; writes ``out/metrics.json`` and ``out/metrics.md`` if given.
    A checkpoint path is loaded on ``device`` (a loaded Segmenter runs where it is)."""
    seg = checkpoint if isinstance(checkpoint, Segmenter) else Segmenter.load(checkpoint, resolve_device(device))
    data = Path(data)
    frames = list_frames(data, split)  # a missing or empty split is a DatasetError naming the folder
    check_classes(data, seg.classes, "the checkpoint")
    cm = ConfusionMatrix(seg.num_classes)
    calibrated, uncalibrated = CalibrationStats(), CalibrationStats()
    t0 = time.perf_counter()
    for frame in tqdm(frames, desc=f"eval {split}", unit="frame", disable=not progress):
        rgb, mask = read_image(frame.image), read_mask(frame.mask)
        if mask.shape != rgb.shape[:2]:
            raise DatasetError(f"{frame.mask}: mask size {mask.shape[::-1]} differs from image {rgb.shape[1::-1]}")
        labeled = mask[mask != IGNORE_INDEX]
        if labeled.size and int(labeled.max()) >= seg.num_classes:
            raise DatasetError(f"{frame.mask}: class id {int(labeled.max())} but the checkpoint has "
                               f"{seg.num_classes} classes ({', '.join(seg.classes)})")
        labels, logits = seg.predict(rgb)
        cm.update(labels, mask)
        logits, target = torch.from_numpy(logits), torch.from_numpy(mask.astype("int64"))
        calibrated.update(torch.softmax(logits, 0), target)
        uncalibrated.update(torch.softmax(logits * seg.temperature, 0), target)
    seconds = time.perf_counter() - t0
    result = {
        "checkpoint": str(getattr(seg, "path", "")),
        "arch": seg.arch, "encoder": seg.encoder, "scale": seg.scale, "crop": seg.crop,
        "data": str(data), "split": split, "frames": len(frames), "device": str(seg.device),
        "ms_per_frame": 1000.0 * seconds / len(frames),
        **cm.summary(seg.classes),
        "temperature": seg.temperature,
        "ece": calibrated.ece(), "ece_uncalibrated": uncalibrated.ece(),
        "reliability": calibrated.summary()["reliability"],
    }
    if out is not None:
        out = Path(out)
        write_json(out / "metrics.json", result)
        write_text(out / "metrics.md", markdown_table(result))
    return result


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.4f}"


def markdown_table(result: dict[str, Any]) -> str:
    """One evaluation as a Markdown table (IoU per class, mIoU, pixel accuracy)."""
    lines = [
        f"# {result['arch']} / {result['encoder']} on {result['data']} ({result['split']}, {result['frames']} frames)",
        "",
        "| class | IoU |",
        "|---|---|",
    ]
    lines += [f"| {name} | {_fmt(v)} |" for name, v in result["iou"].items()]
    lines += [
        f"| **mIoU** ({result['classes_in_mean']} classes) | **{_fmt(result['miou'])}** |",
        f"| pixel accuracy | {_fmt(result['pixel_accuracy'])} |",
        f"| ECE (temperature {result['temperature']:.3f}) | {_fmt(result['ece'])} |",
        f"| ECE without temperature | {_fmt(result['ece_uncalibrated'])} |",
        "",
        "IoU n/a: class neither in the ground truth nor predicted (left out of the mean).",
        "",
    ]
    return "\n".join(lines)
