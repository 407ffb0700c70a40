"""Learning you can check while a segmenter trains: ``metrics.jsonl``, ``training.png`` and ``samples.png``.

After every epoch one JSON line is appended to ``RUN/metrics.jsonl`` (the epoch's ``history.json`` entry:
epoch, mean training loss, learning rate, seconds, validation mIoU and per-class validation IoU, whether it
was the best so far) and ``training.png`` is redrawn: the loss, the validation mIoU and each class's
validation IoU against the epoch. Whenever the validation mIoU improves, ``samples.png`` shows a fixed set of
validation frames (evenly spaced over the split) with their true masks and the current predictions, one
column per frame, so a class that is never predicted shows at a glance.

The lines are the run's history, which the training state holds: a resumed run rewrites the file up to its
checkpoint and continues it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from wastegan.atomic import save_figure, write_text
from wastegan.classes import CLASS_COLORS, CLASS_NAMES, NUM_CLASSES, colorize_mask
from wastegan.pretrained import IMAGENET_MEAN, IMAGENET_STD

METRICS_NAME = "metrics.jsonl"
PLOT_NAME = "training.png"
SAMPLES_NAME = "samples.png"


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (training runs have no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class SegmenterMonitor:
    """Writes metrics.jsonl / training.png / samples.png in a segmenter's run folder (rank 0 only)."""

    def __init__(self, out: str | os.PathLike, val_set=None, n_samples: int = 4, split: str = "val",
                 mean=IMAGENET_MEAN, std=IMAGENET_STD):
        self.out = Path(out)
        self.val_set = val_set
        self.mean, self.std = mean, std  # the network's input normalisation
        self.split = split  # how the sample frames are titled
        self.records: list[dict[str, Any]] = []
        n = len(val_set) if val_set is not None else 0
        self.sample_indices = sorted({int(i) for i in np.linspace(0, n - 1, min(n_samples, n))}) if n else []

    def restore(self, history: list[dict[str, Any]]) -> None:
        """The lines of a resumed run: exactly the epochs its training state holds (a new run writes nothing
        before its first epoch ends, so a start that fails leaves only the request's records)."""
        self.records = [dict(r) for r in history]
        if self.records or (self.out / METRICS_NAME).exists():
            write_text(self.out / METRICS_NAME, "".join(json.dumps(r) + "\n" for r in self.records))

    def record(self, entry: dict[str, Any]) -> None:
        self.records.append(dict(entry))
        with open(self.out / METRICS_NAME, "a") as f:
            f.write(json.dumps(entry) + "\n")
        self.plot()

    def plot(self) -> Path | None:
        if not self.records:
            return None
        plt = _pyplot()
        epochs = [r["epoch"] for r in self.records]
        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        axes[0].plot(epochs, [r["loss"] for r in self.records])
        axes[0].set_title("training loss")
        axes[1].plot(epochs, [np.nan if r.get("val_miou") is None else r["val_miou"] for r in self.records])
        best = [r for r in self.records if r.get("best")]
        if best:
            axes[1].plot([r["epoch"] for r in best], [r["val_miou"] for r in best], "o", ms=3, label="best so far")
            axes[1].legend(fontsize=7)
        axes[1].set_title("validation mIoU")
        for name in CLASS_NAMES[:NUM_CLASSES]:
            axes[2].plot(epochs, [(r.get("val_iou") or {}).get(name, np.nan) for r in self.records], label=name)
        axes[2].set_title("validation IoU per class")
        axes[2].legend(fontsize=7)
        for ax in axes:
            ax.set_xlabel("epoch")
        fig.tight_layout()
        return save_figure(fig, self.out / PLOT_NAME)

    @torch.no_grad()
    def samples(self, model: torch.nn.Module, stride: int, epoch: int) -> Path | None:
        """Image / truth / prediction of the fixed validation frames under the current weights."""
        if not self.sample_indices:
            return None
        from matplotlib.patches import Patch

        from wastegan.seg.infer import forward_padded, normalize

        was_training = model.training
        model.eval()
        device = next(model.parameters()).device
        fig, axes = _pyplot().subplots(3, len(self.sample_indices), figsize=(3.2 * len(self.sample_indices), 7.2),
                                 squeeze=False)
        for col, i in enumerate(self.sample_indices):
            item = self.val_set[i]
            logits = forward_padded(model, normalize(item["image"][None].to(device), self.mean, self.std),
                                    stride)
            pred = logits.argmax(1)[0].cpu().numpy().astype(np.uint8)
            image = (item["image"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
            for row, tile in enumerate((image, colorize_mask(item["mask"].numpy()), colorize_mask(pred))):
                axes[row, col].imshow(tile)
                axes[row, col].axis("off")
            axes[0, col].set_title(f"{self.split} frame {i}", fontsize=8)
        for row, label in enumerate(("image", "truth", f"prediction (epoch {epoch})")):
            axes[row, 0].text(-0.05, 0.5, label, transform=axes[row, 0].transAxes, rotation=90, ha="right",
                              va="center", fontsize=8)
        model.train(was_training)
        fig.legend(handles=[Patch(color=np.asarray(CLASS_COLORS[c]) / 255.0, label=CLASS_NAMES[c])
                            for c in range(NUM_CLASSES)], loc="lower center", ncol=NUM_CLASSES, fontsize=8)
        fig.tight_layout(rect=(0, 0.04, 1, 1))
        return save_figure(fig, self.out / SAMPLES_NAME, dpi=80)
