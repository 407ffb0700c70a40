"""Per-class pixel frequencies of a dataset (the paper's class-distribution figure)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from wastegan.classes import CLASS_NAMES, IGNORE_INDEX, NUM_CLASSES
from wastegan.data.layout import SPLITS, list_frames, read_mask


def class_frequencies(root: str | os.PathLike, splits: tuple[str, ...] | None = None) -> dict:
    """Fraction of labeled pixels per class (sums to 1 over the 5 classes; ignore pixels excluded).

    Returns {"frequencies": {name: f}, "pixels": {name: n}, "ignore_pixels": n, "frames": n, "splits": [...]}.
    """
    root = Path(root)
    if splits is None:
        splits = tuple(s for s in SPLITS if (root / s).is_dir())
    counts = np.zeros(256, dtype=np.int64)
    n_frames = 0
    for split in splits:
        for frame in list_frames(root, split):
            counts += np.bincount(read_mask(frame.mask).ravel(), minlength=256)
            n_frames += 1
    labeled = counts[:NUM_CLASSES].sum()
    freqs = counts[:NUM_CLASSES] / labeled if labeled else np.zeros(NUM_CLASSES)
    return {
        "root": str(root),
        "splits": list(splits),
        "frames": n_frames,
        "frequencies": {name: float(f) for name, f in zip(CLASS_NAMES, freqs)},
        "pixels": {name: int(c) for name, c in zip(CLASS_NAMES, counts[:NUM_CLASSES])},
        "ignore_pixels": int(counts[IGNORE_INDEX]),
    }


def plot_class_frequencies(series: dict[str, dict], out: str | os.PathLike, title: str = "") -> Path:
    """Grouped log-scale bar chart; ``series`` maps a label (e.g. "real", "wasteGAN") to a
    ``class_frequencies`` result. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wastegan.atomic import save_figure
    from wastegan.classes import CLASS_COLORS

    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / max(len(series), 1)
    x = np.arange(NUM_CLASSES)
    for i, (label, stats) in enumerate(series.items()):
        values = [max(stats["frequencies"][c], 1e-7) for c in CLASS_NAMES]
        bars = ax.bar(x + (i - (len(series) - 1) / 2) * width, values, width, label=label)
        if len(series) == 1:
            for bar, color in zip(bars, CLASS_COLORS):
                bar.set_color(color / 255.0)
    ax.set_yscale("log")
    ax.set_xticks(x, CLASS_NAMES, rotation=15)
    ax.set_ylabel("pixel frequency (log)")
    ax.set_title(title or "class pixel frequency")
    if len(series) > 1:
        ax.legend()
    fig.tight_layout()
    return save_figure(fig, out)
