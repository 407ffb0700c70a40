"""Learning you can check while a GAN trains (StyleGAN2-ADA's habit): ``metrics.jsonl`` and ``training.png``.

Every ``train.metrics_every`` steps one JSON line is appended to ``RUN/metrics.jsonl``:

- ``step``, ``kimg`` (thousands of real images shown), ``seconds`` (training wall time of this run so far);
- the mean of every loss term and D output over the steps since the previous line (``loss/*``), and the
  fraction of generated pixel values outside [-1, 1] (``loss/clipped``; images are clipped when saved);
- from the EMA generator on a fixed batch of latents: the argmax class shares (``shares/*``, beside the
  real train shares ``real_shares/*``), the contaminant share, the mean top-class probability and the
  fraction of clipped pixel values;
- KID (the unbiased estimate, ``kid`` and ``kid_std``) between the EMA generator's patches and
  patches of held-out real frames (the ``val`` split, else ``test``), on the features of a real-only
  segmenter given as ``kid_features`` (``wastegan.gan.quality``); absent when no feature network is given.
  With it, and where ``wastegan[pretrained]`` is installed, ``kid_imagenet`` / ``kid_imagenet_std``: the same
  KID on the ImageNet EfficientNet-Lite0's pooled features. Each has its floor (``kid_floor``,
  ``kid_imagenet_floor``): the KID of real train patches against the same held-out patches, drawn dashed.

``training.png`` redraws every curve after each line. The lines already written are part of the training
checkpoint, so a resumed run rewrites the file up to its checkpoint and continues it exactly.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from wastegan.atomic import save_figure, write_text
from wastegan.classes import CLASS_NAMES, NUM_CLASSES
from wastegan.data.layout import SPLITS, split_dir
from wastegan.gan.quality import (
    ImageNetFeatures,
    SegmenterFeatures,
    dataset_crops,
    kernel_inception_distance,
    normalize_features,
)
from wastegan.gan.sampling import MaskTally, module_device, sample_inputs
from wastegan.pretrained import PretrainedWeightsError

METRICS_NAME = "metrics.jsonl"
PLOT_NAME = "training.png"
KID_SEED = 0
MONITOR_SAMPLE_OFFSET = 1_000_000  # latent indices of the monitor, apart from the sample grid's


def held_out_split(root: str | os.PathLike) -> str:
    for split in ("val", "test"):
        if split_dir(root, split).is_dir():
            return split
    raise FileNotFoundError(f"{root}: no val or test split for the held-out KID (expected one of {SPLITS[1:]})")


class TrainingMonitor:
    """Measures the EMA generator and writes metrics.jsonl / training.png in the run folder."""

    def __init__(self, out: str | os.PathLike, data_root: str | os.PathLike, scale: int, crop: int, seed: int,
                 n_latents: int = 64, kid_features: str | os.PathLike | None = None, kid_samples: int = 256,
                 real_crops_per_frame: int = 8):
        from wastegan.data.stats import class_frequencies

        self.out = Path(out)
        self.seed, self.n_latents, self.kid_samples = seed, n_latents, kid_samples
        self.scale, self.crop = scale, crop
        freqs = class_frequencies(data_root, ("train",))["frequencies"]
        self.real_shares = {name: float(freqs[name]) for name in CLASS_NAMES[:NUM_CLASSES]}
        self.records: list[dict[str, Any]] = []
        self._window: dict[str, list[float]] = {}
        self.features = self.standard = None
        self.floors: dict[str, float] = {}
        self.kid_note = "KID: off (no kid_features segmenter given)"
        if kid_features is not None:

            self.features = SegmenterFeatures(kid_features)
            split = held_out_split(data_root)
            crops = np.concatenate([dataset_crops(data_root, split, scale, crop, None, KID_SEED + k)
                                    for k in range(real_crops_per_frame)])
            self.real_features = normalize_features(self.features(crops, scale))
            self.kid_note = (f"KID: {len(crops)} patches of {data_root}/{split} vs {kid_samples} EMA samples, "
                             f"features of {kid_features}")
            train_crops = dataset_crops(data_root, "train", scale, crop, kid_samples, KID_SEED + 1)
            self.floors = {"kid_floor": self._kid(self.features, self.real_features, train_crops)}
            try:
                self.standard = ImageNetFeatures()
            except PretrainedWeightsError as err:
                self.kid_note += f"; no ImageNet KID ({err})"
            else:
                self.standard_real = normalize_features(self.standard(crops, scale))
                self.floors["kid_imagenet_floor"] = self._kid(self.standard, self.standard_real, train_crops)
                self.kid_note += "; and on ImageNet EfficientNet-Lite0 features"

    def _kid(self, net, real_features: np.ndarray, images: np.ndarray, with_std: bool = False):
        kid = kernel_inception_distance(real_features, normalize_features(net(images, self.scale)), n_subsets=50,
                                        subset_size=1000, seed=KID_SEED)
        return (kid["kid"], kid["kid_std"]) if with_std else kid["kid"]

    # --- per step -----------------------------------------------------------------------------------

    def observe(self, losses: dict[str, float]) -> None:
        for k, v in losses.items():
            self._window.setdefault(k, []).append(v)

    @torch.no_grad()
    def measure(self, g_ema: torch.nn.Module, step: int, kimg: float, seconds: float) -> dict[str, Any]:
        """One metrics line: window loss means plus the EMA generator's shares, confidence, clipping, KID."""
        from wastegan.gan.sampling import to_uint8_image

        record: dict[str, Any] = {"step": step, "kimg": round(kimg, 3), "seconds": round(seconds, 1)}
        record.update({f"loss/{k}": float(np.mean(v)) for k, v in sorted(self._window.items())})
        self._window = {}
        n = max(self.n_latents, self.kid_samples) if self.features is not None else self.n_latents
        indices = list(range(MONITOR_SAMPLE_OFFSET, MONITOR_SAMPLE_OFFSET + n))
        images, tally, clipped = [], MaskTally(NUM_CLASSES), 0.0
        for start in range(0, len(indices), 32):
            chunk = indices[start:start + 32]
            z, noise = sample_inputs(g_ema, self.seed, chunk, device=module_device(g_ema))
            rgb, logits = g_ema(z, mixing_prob=0.0, noise=noise)
            images.append(to_uint8_image(rgb))
            if start < self.n_latents:
                take = min(len(chunk), self.n_latents - start)
                tally.update(logits[:take])
                clipped += float((rgb[:take].abs() > 1.0).float().sum())
        shares = tally.shares()
        record.update({f"shares/{name}": shares[i] for i, name in enumerate(CLASS_NAMES[:NUM_CLASSES])})
        record.update({f"real_shares/{k}": v for k, v in self.real_shares.items()})
        record["contaminant_share"] = float(1.0 - shares[0])
        record["real_contaminant_share"] = float(1.0 - self.real_shares[CLASS_NAMES[0]])
        record["mean_max_prob"] = tally.mean_max_prob()
        record["clipped_fraction"] = clipped / max(tally.pixels * 3, 1)
        if self.features is not None:
            fake = np.concatenate(images)[: self.kid_samples]
            record["kid"], record["kid_std"] = self._kid(self.features, self.real_features, fake, with_std=True)
            if self.standard is not None:
                record["kid_imagenet"], record["kid_imagenet_std"] = self._kid(self.standard, self.standard_real,
                                                                               fake, with_std=True)
            record.update(self.floors)
        self.records.append(record)
        with open(self.out / METRICS_NAME, "a") as f:
            f.write(json.dumps(record) + "\n")
        self.plot()
        return record

    # --- resume -------------------------------------------------------------------------------------

    def state_dict(self) -> list[dict[str, Any]]:
        return list(self.records)

    def window_state(self) -> dict[str, list[float]]:
        """The loss values observed since the last line (part of the checkpoint, like the lines)."""
        return {k: list(v) for k, v in self._window.items()}

    def load_state_dict(self, records: list[dict[str, Any]], window: dict[str, list[float]] | None = None) -> None:
        """Restore the lines up to the checkpoint (and the losses observed since the last of them) and
        rewrite metrics.jsonl to hold exactly those lines."""
        self.records = list(records)
        self._window = {k: list(v) for k, v in (window or {}).items()}
        write_text(self.out / METRICS_NAME, "".join(json.dumps(r) + "\n" for r in self.records))

    # --- the figure ---------------------------------------------------------------------------------

    def plot(self) -> Path | None:
        if not self.records:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        r = self.records
        steps = [x["step"] for x in r]

        def series(key):
            return [x.get(key, np.nan) for x in r]

        fig, axes = plt.subplots(2, 3, figsize=(15, 8))
        ax = axes[0, 0]
        for key in ("loss/d_rgb", "loss/d_seg"):
            ax.plot(steps, series(key), label=key.split("/")[1])
        ax.set_title("discriminator losses")
        ax = axes[0, 1]
        for key in sorted({k for x in r for k in x if k.startswith("loss/g")}):
            ax.plot(steps, series(key), label=key.split("/")[1])
        ax.set_yscale("symlog", linthresh=0.1)
        ax.set_title("generator loss terms")
        ax = axes[0, 2]
        for key in ("loss/D_rgb_real", "loss/D_rgb_fake", "loss/D_seg_real", "loss/D_seg_fake"):
            ax.plot(steps, series(key), label=key.split("/")[1])
        ax.set_title("D outputs on real / generated")
        ax = axes[1, 0]
        for name in CLASS_NAMES[:NUM_CLASSES]:
            line, = ax.plot(steps, series(f"shares/{name}"), label=name)
            ax.axhline(self.real_shares[name], color=line.get_color(), ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_title("argmax class shares (EMA G; dashed: real)")
        ax = axes[1, 1]
        for key, label in (("kid", "segmenter features"), ("kid_imagenet", "ImageNet features")):
            if any(key in x for x in r):
                kid, std = np.array(series(key)), np.array(series(f"{key}_std"))
                line, = ax.plot(steps, kid, label=label)
                ax.fill_between(steps, kid - std, kid + std, alpha=0.3, color=line.get_color())
                if r[-1].get(f"{key}_floor") is not None:
                    ax.axhline(r[-1][f"{key}_floor"], color=line.get_color(), ls="--", lw=0.8)
        ax.set_title("KID vs held-out real patches (dashed: real train)")
        ax = axes[1, 2]
        ax.plot(steps, series("mean_max_prob"), label="mean max prob")
        ax.plot(steps, series("clipped_fraction"), label="clipped fraction")
        ax.plot(steps, series("loss/clipped"), label="clipped (training G)")
        ax.set_title("mask confidence, clipped pixels")
        for a in axes.flat:
            a.set_xlabel("step")
            if a.lines:
                a.legend(fontsize=7)
        fig.tight_layout()
        return save_figure(fig, self.out / PLOT_NAME)
