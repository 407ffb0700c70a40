"""Offline GAN quality: the Kernel Inception Distance (KID) between real and generated image sets.

KID (Bińkowski et al., "Demystifying MMD GANs", ICLR 2018, §3 and App. D) is the squared maximum mean
discrepancy between two feature distributions under the cubic polynomial kernel

    k(x, y) = (xᵀy / d + 1)³                               (d = feature dimension)

estimated without bias on m real features X and n generated features Y:

    MMD²_u = 1/(m(m−1)) Σ_{i≠j} k(x_i, x_j) + 1/(n(n−1)) Σ_{i≠j} k(y_i, y_j) − 2/(mn) Σ_{i,j} k(x_i, y_j)

and averaged over random subsets (drawn without replacement, the same size from both sets); the
spread over subsets is reported as its standard deviation. The estimator is unbiased, so two samples
of one distribution give values scattered around 0 (slightly negative values are normal).

The features are not Inception's (nothing is downloaded): they come from a network trained here, the
encoder of a segmenter trained on the real frames (``wastegan.seg.Segmenter``), as the global average
of its deepest encoder stage. Unlike Inception's pool features these have no fixed range and are heavy
tailed: for a small encoder trained on 100 frames a few images have feature norms fifty times the
median, and under the cubic kernel those few pairs would dominate every estimate. So each feature
vector is scaled to norm sqrt(d) (``normalize_features``); xᵀy/d is then the cosine similarity, the
kernel is bounded (0 <= k <= 8), and KID depends on the direction of the features, not on the
network's arbitrary activation scale.

Images enter the network as GAN training sees the real data: short side resized to the GAN's
resolution, a seeded random square crop and flip, then resized to the segmenter's ``image_size`` and
normalised like its input. Numbers are comparable only under the same feature network, resolution
and real set; the output records all three.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from wastegan.data.layout import list_frames, read_image, read_meta
from wastegan.data.loader import resize_short_side

DEFAULT_SUBSETS = 100
DEFAULT_SUBSET_SIZE = 1000
KID_DEFINITION = ("unbiased MMD² with kernel k(x,y) = (xᵀy/d + 1)³, mean and std over random subsets "
                  "(Bińkowski et al. 2018)")


# --- the estimator ----------------------------------------------------------------------------------

def polynomial_kernel(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """k(x, y) = (xᵀy / d + 1)³ for every pair: (m, d), (n, d) -> (m, n)."""
    d = x.shape[1]
    return (x @ y.T / d + 1.0) ** 3


def mmd2_unbiased(x: np.ndarray, y: np.ndarray) -> float:
    """The unbiased MMD² estimate of the module docstring for features x (m, d) and y (n, d), m, n ≥ 2."""
    m, n = len(x), len(y)
    if m < 2 or n < 2:
        raise ValueError(f"the unbiased MMD² needs at least 2 samples per set, got {m} and {n}")
    k_xx, k_yy, k_xy = polynomial_kernel(x, x), polynomial_kernel(y, y), polynomial_kernel(x, y)
    within_x = (k_xx.sum() - np.trace(k_xx)) / (m * (m - 1))
    within_y = (k_yy.sum() - np.trace(k_yy)) / (n * (n - 1))
    return float(within_x + within_y - 2.0 * k_xy.mean())


def kernel_inception_distance(real: np.ndarray, fake: np.ndarray, n_subsets: int = DEFAULT_SUBSETS,
                              subset_size: int = DEFAULT_SUBSET_SIZE, seed: int = 0) -> dict[str, Any]:
    """KID of two feature sets (N, d): mean and std of MMD²_u over ``n_subsets`` random subsets of
    ``min(subset_size, N_real, N_fake)`` rows each (without replacement), deterministic per seed."""
    real, fake = np.asarray(real, dtype=np.float64), np.asarray(fake, dtype=np.float64)
    if real.ndim != 2 or fake.ndim != 2 or real.shape[1] != fake.shape[1]:
        raise ValueError(f"feature sets must be (N, d) with the same d, got {real.shape} and {fake.shape}")
    if not (np.isfinite(real).all() and np.isfinite(fake).all()):
        raise ValueError("feature sets contain NaN or inf")
    if n_subsets < 1:
        raise ValueError(f"n_subsets must be >= 1, got {n_subsets}")
    size = min(subset_size, len(real), len(fake))
    if size < 2:
        raise ValueError(f"KID needs at least 2 images per set, got {len(real)} real and {len(fake)} generated")
    rng = np.random.default_rng(seed)
    values = np.array([mmd2_unbiased(real[rng.choice(len(real), size, replace=False)],
                                     fake[rng.choice(len(fake), size, replace=False)]) for _ in range(n_subsets)])
    return {"kid": float(values.mean()), "kid_std": float(values.std(ddof=1)) if n_subsets > 1 else 0.0,
            "subset_size": int(size), "n_subsets": int(n_subsets), "n_real": len(real), "n_fake": len(fake)}


def normalize_features(x: np.ndarray) -> np.ndarray:
    """(N, d) -> (N, d) with every row scaled to norm sqrt(d), so xᵀy / d is the cosine similarity; a zero
    row stays zero (it has no direction)."""
    norms = np.linalg.norm(x, axis=1, keepdims=True)
    return np.where(norms > 0, x * (np.sqrt(x.shape[1]) / np.where(norms > 0, norms, 1.0)), 0.0)


# --- the feature network ----------------------------------------------------------------------------

class SegmenterFeatures:
    """Global-average-pooled deepest encoder features of a trained segmenter: uint8 images -> (B, d)."""

    def __init__(self, checkpoint: str | os.PathLike, batch: int = 32):
        from wastegan.seg import Segmenter

        if batch < 1:
            raise ValueError(f"feature batch must be >= 1, got {batch}")
        self.checkpoint = Path(checkpoint)
        self.segmenter = Segmenter.load(self.checkpoint)
        self.batch = batch
        self.feature_dim: int | None = None

    def describe(self) -> dict[str, Any]:
        seg = self.segmenter
        data = seg.meta.get("data") or {}
        return {
            "network": f"encoder of the {seg.arch} / {seg.encoder} segmenter {self.checkpoint}",
            "layer": "deepest encoder stage, global average pooled",
            "checkpoint": str(self.checkpoint.resolve()), "arch": seg.arch, "encoder": seg.encoder,
            "image_size": seg.image_size, "feature_dim": self.feature_dim,
            "trained_on": {"real": data.get("real"), "synthetic": data.get("synthetic"), "ratio": data.get("ratio")},
            "val_miou": seg.meta.get("val_miou"),
        }

    @torch.inference_mode()
    def __call__(self, images: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) uint8 -> (N, d) float64."""
        from wastegan.seg.infer import normalize

        seg = self.segmenter
        out = []
        for start in range(0, len(images), self.batch):
            x = torch.from_numpy(np.ascontiguousarray(images[start:start + self.batch]))
            x = x.permute(0, 3, 1, 2).float().div_(255.0)  # (B, 3, H, W) in [0, 1]
            if x.shape[-2:] != (seg.image_size, seg.image_size):
                x = F.interpolate(x, size=(seg.image_size, seg.image_size), mode="bilinear", align_corners=False,
                                  antialias=True)
            x = normalize(x, seg.mean, seg.std)
            pad = (-seg.image_size) % 32  # smp encoders downsample by 32
            if pad:
                x = F.pad(x, (0, pad, 0, pad), mode="replicate")
            deepest = seg.model.encoder(x)[-1]  # (B, d, h, w)
            out.append(deepest.mean(dim=(2, 3)).double().cpu().numpy())
        features = np.concatenate(out)
        self.feature_dim = int(features.shape[1])
        return features


# --- the image sets ---------------------------------------------------------------------------------

def dataset_crops(root: str | os.PathLike, split: str, resolution: int, n: int | None, seed: int) -> np.ndarray:
    """Up to ``n`` frames of ROOT/SPLIT (a seeded subset when there are more), each short-side resized
    to ``resolution`` with a seeded random resolution² crop and horizontal flip: (N, R, R, 3) uint8."""
    frames = list_frames(root, split)
    rng = np.random.default_rng(seed)
    if n is not None and n < len(frames):
        frames = [frames[i] for i in sorted(rng.choice(len(frames), n, replace=False))]
    crops = []
    for frame in frames:
        image = resize_short_side(read_image(frame.image), resolution)
        h, w = image.shape[:2]
        top, left = int(rng.integers(0, h - resolution + 1)), int(rng.integers(0, w - resolution + 1))
        crop = image[top:top + resolution, left:left + resolution]
        crops.append(crop[:, ::-1] if rng.random() < 0.5 else crop)
    return np.stack(crops)


def generator_images(checkpoint: str | os.PathLike, n: int, seed: int, batch: int = 16) -> tuple[np.ndarray, dict]:
    """``n`` images of a GAN training checkpoint's EMA generator (sample i as in ``gan generate``)."""
    from wastegan.gan.generate import load_generator
    from wastegan.gan.sampling import render_samples

    if n < 2:
        raise ValueError(f"--n must be >= 2 for KID, got {n}")
    g, cfg, info = load_generator(checkpoint)
    images = [render_samples(g, seed, list(range(s, min(n, s + batch))))[0] for s in range(0, n, batch)]
    return np.concatenate(images), {"resolution": cfg.model.resolution, **info}


def synthetic_resolution(root: str | os.PathLike) -> int | None:
    from wastegan.seg.data import recorded_resolution

    return recorded_resolution(read_meta(root))


def measure_kid(*, real_root: str | os.PathLike, features: str | os.PathLike,
                checkpoint: str | os.PathLike | None = None, synthetic_root: str | os.PathLike | None = None,
                real_split: str = "test", synthetic_split: str = "train", n: int | None = 1000, seed: int = 0,
                resolution: int | None = None, n_subsets: int = DEFAULT_SUBSETS,
                subset_size: int = DEFAULT_SUBSET_SIZE, batch: int = 32) -> dict[str, Any]:
    """KID between ROOT/real_split and a GAN checkpoint's samples or a dataset split; the result dict
    records the feature network, resolution, sets and seeds."""
    if (checkpoint is None) == (synthetic_root is None):
        raise ValueError("give exactly one of --checkpoint (a GAN checkpoint) or --synthetic (a dataset root)")
    if n is not None and n < 2:
        raise ValueError(f"--n must be >= 2 for KID, got {n}")
    net = SegmenterFeatures(features, batch=batch)
    if checkpoint is not None:
        fake_images, info = generator_images(checkpoint, n or DEFAULT_SUBSET_SIZE, seed)
        fake = {"kind": "gan_checkpoint", "checkpoint": str(Path(checkpoint).resolve()), "sample_seed": seed,
                "step": info["step"], "preset": info["preset"]}
        gan_resolution = info["resolution"]
    else:
        gan_resolution = synthetic_resolution(synthetic_root)
        meta = read_meta(synthetic_root)
        fake = {"kind": "dataset", "root": str(synthetic_root), "split": synthetic_split,
                "source": meta.get("source"), "preset": (meta.get("generation") or {}).get("preset"),
                "step": (meta.get("generation") or {}).get("checkpoint_step")}
        fake_images = None
    resolution = resolution or gan_resolution or net.segmenter.image_size
    if fake_images is None:
        fake_images = dataset_crops(synthetic_root, synthetic_split, resolution, n, seed + 1)
    elif fake_images.shape[1] != resolution:
        fake_images = np.stack([resize_short_side(im, resolution) for im in fake_images])
    real_images = dataset_crops(real_root, real_split, resolution, n, seed)
    real_features, fake_features = normalize_features(net(real_images)), normalize_features(net(fake_images))
    result = kernel_inception_distance(real_features, fake_features, n_subsets, subset_size, seed)
    return {
        **result,
        "definition": KID_DEFINITION,
        "feature_scaling": {"rule": "each feature vector scaled to norm sqrt(d): the kernel acts on cosine "
                                    "similarities"},
        "resolution": int(resolution),
        "seed": seed,
        "real": {"root": str(real_root), "split": real_split},
        "fake": fake,
        "features": net.describe(),
    }
