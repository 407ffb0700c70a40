"""Offline GAN quality: the Kernel Inception Distance (KID) between real and generated image sets.

KID (Bińkowski et al., "Demystifying MMD GANs", ICLR 2018, §3 and App. D) is the squared maximum mean
discrepancy between two feature distributions under the cubic polynomial kernel

    k(x, y) = (xᵀy / d + 1)³                               (d = feature dimension)

estimated without bias on m real features X and n generated features Y:

    MMD²_u = 1/(m(m−1)) Σ_{i≠j} k(x_i, x_j) + 1/(n(n−1)) Σ_{i≠j} k(y_i, y_j) − 2/(mn) Σ_{i,j} k(x_i, y_j)

and averaged over random subsets (drawn without replacement, the same size from both sets); the
spread over subsets is reported as its standard deviation. The estimator is unbiased, so two samples
of one distribution give values scattered around 0 (slightly negative values are normal).

Two feature networks, both without any download:

- ``imagenet`` (``ImageNetFeatures``), in the spirit of Inception-KID: the 1280-d pooled pre-logit features of
  the ImageNet EfficientNet-Lite0 classifier installed by ``wastegan[pretrained]``, patches resized to its
  224² input (as Inception-KID resizes to 299²). Comparable across GANs, segmenters and projects.
- a segmenter checkpoint (``SegmenterFeatures``): the encoder of a segmenter trained on the real frames
  (``wastegan.seg.Segmenter``), as the global average of its deepest encoder stage; tuned to this data's
  classes, comparable only under the same checkpoint.

Each KID comes with its floor (``measure_kid(floor_split="train")``): the KID between the held-out real
patches and the real training patches under the same network, the value a generator that reproduced its
training frames would reach, so a GAN's figure reads against what the data itself allows.

The segmenter's features have no fixed range and are heavy tailed: for a small encoder trained on 100 frames
a few images have feature norms fifty times the median, and under the cubic kernel those few pairs would
dominate every estimate. So each feature vector is scaled to norm sqrt(d) (``normalize_features``); xᵀy/d is
then the cosine similarity, the kernel is bounded (0 <= k <= 8), and KID depends on the direction of the
features, not on the network's arbitrary activation scale. The ImageNet features are scaled the same way, so
both KIDs share one estimator.

Images enter the network as GAN training sees the real data: frames with their short side resized to
the GAN's scale, a seeded random crop² patch and flip (generated patches as they are), normalised like
the segmenter's input and, when the segmenter's scale differs from the GAN's, zoomed by the ratio of the
two. Numbers are comparable only under the same feature network, scale, crop and real set; the output
records them.

Pair consistency measures whether a generated mask belongs to its own image: a segmenter trained on real
frames only labels the generated image, and the mIoU between its labels and the generated mask is
reported beside the same segmenter's mIoU on real test patches of the same scale and size (the ceiling a
perfectly consistent generator would reach). Each comes with its chance floor, the same score with every
mask paired with another sample's image (the set rolled by one): a class whose masks sit anywhere scores
about its floor, and the agreement a generator owes to its images is the part above it
(``above_chance_miou`` against the real patches' ``real_above_chance_miou``, per class ``iou_over_shuffled``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from wastegan.data.layout import list_frames, read_image, read_mask, read_meta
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
            "scale": seg.scale, "crop": seg.crop, "feature_dim": self.feature_dim,
            "trained_on": {"real": data.get("real"), "synthetic": data.get("synthetic"), "ratio": data.get("ratio")},
            "val_miou": seg.meta.get("val_miou"),
        }

    @torch.inference_mode()
    def __call__(self, images: np.ndarray, image_scale: int | None = None) -> np.ndarray:
        """(N, H, W, 3) uint8 patches at short-side scale ``image_scale`` (None: the segmenter's) -> (N, d)."""
        from wastegan.seg.infer import normalize

        seg = self.segmenter
        zoom = 1.0 if image_scale is None else seg.scale / image_scale
        out = []
        for start in range(0, len(images), self.batch):
            x = torch.from_numpy(np.ascontiguousarray(images[start:start + self.batch]))
            x = x.permute(0, 3, 1, 2).float().div_(255.0)  # (B, 3, H, W) in [0, 1]
            if zoom != 1.0:
                size = tuple(max(8, round(d * zoom)) for d in x.shape[-2:])
                x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
            x = normalize(x, seg.mean, seg.std)
            pad_h, pad_w = (-x.shape[-2]) % 32, (-x.shape[-1]) % 32  # smp encoders downsample by 32
            if pad_h or pad_w:
                x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
            deepest = seg.model.encoder(x)[-1]  # (B, d, h, w)
            out.append(deepest.mean(dim=(2, 3)).double().cpu().numpy())
        features = np.concatenate(out)
        self.feature_dim = int(features.shape[1])
        return features


IMAGENET_FEATURES = "imagenet"  # the name --features takes for the pretrained network
IMAGENET_INPUT = 224            # EfficientNet-Lite0's ImageNet resolution


class ImageNetFeatures:
    """Pooled pre-logit features (1280-d) of the installed ImageNet EfficientNet-Lite0 classifier: uint8
    patches -> (B, 1280), each patch resized to the network's 224² input."""

    def __init__(self, batch: int = 32, weights_name: str = "efficientnet_lite0"):
        from wastegan.pretrained import pretrained_weights

        if batch < 1:
            raise ValueError(f"feature batch must be >= 1, got {batch}")
        self.weights = pretrained_weights(weights_name)
        self.model = self.weights.classifier()
        self.batch = batch
        self.feature_dim: int | None = None

    def describe(self) -> dict[str, Any]:
        return {"network": f"ImageNet {self.weights.name} classifier ({self.weights.record()['package']})",
                "layer": "pooled pre-logit features", "input": f"patch resized to {IMAGENET_INPUT}², [-1, 1]",
                "weights": self.weights.record(), "feature_dim": self.feature_dim}

    @torch.inference_mode()
    def __call__(self, images: np.ndarray, image_scale: int | None = None) -> np.ndarray:
        """(N, H, W, 3) uint8 patches -> (N, 1280); ``image_scale`` is not needed (every patch is resized)."""
        from wastegan.seg.infer import normalize

        out = []
        for start in range(0, len(images), self.batch):
            x = torch.from_numpy(np.ascontiguousarray(images[start:start + self.batch]))
            x = x.permute(0, 3, 1, 2).float().div_(255.0)
            x = F.interpolate(x, size=(IMAGENET_INPUT, IMAGENET_INPUT), mode="bilinear", align_corners=False)
            x = normalize(x, self.weights.mean, self.weights.std)
            pooled = self.model.forward_head(self.model.forward_features(x), pre_logits=True)
            out.append(pooled.double().cpu().numpy())
        features = np.concatenate(out)
        self.feature_dim = int(features.shape[1])
        return features


def feature_network(features: str | os.PathLike, batch: int = 32) -> SegmenterFeatures | ImageNetFeatures:
    """``"imagenet"`` -> ImageNetFeatures; anything else is a segmenter checkpoint -> SegmenterFeatures."""
    if str(features) == IMAGENET_FEATURES:
        return ImageNetFeatures(batch=batch)
    return SegmenterFeatures(features, batch=batch)


# --- the image sets ---------------------------------------------------------------------------------

def dataset_crops(root: str | os.PathLike, split: str, scale: int, crop: int, n: int | None, seed: int,
                  with_masks: bool = False):
    """Up to ``n`` frames of ROOT/SPLIT (a seeded subset when there are more), each short-side resized to
    ``scale`` (patch sets as stored) with a seeded random crop² patch and horizontal flip:
    (N, crop, crop, 3) uint8, and with ``with_masks`` also the (N, crop, crop) uint8 masks."""
    from wastegan.data.loader import patch_set_scale

    frames = list_frames(root, split)
    patches = patch_set_scale(read_meta(root)) is not None
    rng = np.random.default_rng(seed)
    if n is not None and n < len(frames):
        frames = [frames[i] for i in sorted(rng.choice(len(frames), n, replace=False))]
    crops, masks = [], []
    for frame in frames:
        image, mask = read_image(frame.image), read_mask(frame.mask) if with_masks else None
        if not patches:
            image = resize_short_side(image, scale)
            mask = resize_short_side(mask, scale, nearest=True) if with_masks else None
        h, w = image.shape[:2]
        if min(h, w) < crop:
            raise ValueError(f"{frame.image}: {w}x{h} at scale {scale} is smaller than the crop {crop}")
        top, left = int(rng.integers(0, h - crop + 1)), int(rng.integers(0, w - crop + 1))
        flip = rng.random() < 0.5
        image = image[top:top + crop, left:left + crop]
        crops.append(image[:, ::-1] if flip else image)
        if with_masks:
            mask = mask[top:top + crop, left:left + crop]
            masks.append(mask[:, ::-1] if flip else mask)
    return (np.stack(crops), np.stack(masks)) if with_masks else np.stack(crops)


def generator_samples(checkpoint: str | os.PathLike, n: int, seed: int, batch: int = 16, ema: bool = True
                      ) -> tuple[np.ndarray, np.ndarray, dict]:
    """``n`` image/mask pairs of a GAN checkpoint's EMA (or raw) generator (sample i as in ``gan generate``)."""
    from wastegan.gan.generate import load_generator
    from wastegan.gan.sampling import render_samples

    g, cfg, info = load_generator(checkpoint, ema=ema)
    pairs = [render_samples(g, seed, list(range(s, min(n, s + batch)))) for s in range(0, n, batch)]
    images, masks = np.concatenate([p[0] for p in pairs]), np.concatenate([p[1] for p in pairs])
    return images, masks, {"scale": cfg.model.scale, "crop": cfg.model.resolution, **info}


@torch.inference_mode()
def generator_mask_statistics(checkpoint: str | os.PathLike, n: int, seed: int, batch: int = 32,
                              real_root: str | os.PathLike | None = None, ema: bool = True) -> dict[str, Any]:
    """What ``n`` generated masks (samples 0..n-1 of ``gan generate --seed``) hold: the argmax share of
    every class, the contaminant share beside the real train share, which classes appear, and the mean
    top-class probability (``--min-confidence`` blanks pixels below its value)."""
    from wastegan.classes import CLASS_NAMES, NUM_CLASSES
    from wastegan.gan.generate import load_generator
    from wastegan.gan.sampling import MaskTally, sample_inputs

    g, _, info = load_generator(checkpoint, ema=ema)
    tally = MaskTally(NUM_CLASSES)
    for start in range(0, n, batch):
        z, noise = sample_inputs(g, seed, list(range(start, min(n, start + batch))))
        tally.update(g(z, mixing_prob=0.0, noise=noise)[1])
    shares = tally.shares()
    result = {"n": n, "seed": seed, "step": info["step"], "generator": info["weights"],
              "shares": {name: shares[i] for i, name in enumerate(CLASS_NAMES[:NUM_CLASSES])},
              "contaminant_share": 1.0 - shares[0],
              "classes_present": [name for i, name in enumerate(CLASS_NAMES[:NUM_CLASSES]) if tally.counts[i] > 0],
              "mean_max_prob": tally.mean_max_prob(), "fraction_below_0.5": tally.below_half / tally.pixels}
    if real_root is not None:
        from wastegan.data.stats import class_frequencies

        freqs = class_frequencies(real_root, ("train",))["frequencies"]
        result["real_contaminant_share"] = 1.0 - freqs[CLASS_NAMES[0]]
        result["ratio_to_real_share"] = result["contaminant_share"] / result["real_contaminant_share"]
    return result


def synthetic_scale(root: str | os.PathLike) -> tuple[int, int] | None:
    """(scale, crop) a generated set records, or None."""
    from wastegan.data.loader import patch_set_scale

    return patch_set_scale(read_meta(root))


def _fake_set(checkpoint, synthetic_root, synthetic_split: str, n: int | None, seed: int, with_masks: bool,
              ema: bool = True):
    """The generated side of a comparison: images (and masks), its description, and its (scale, crop)."""
    if (checkpoint is None) == (synthetic_root is None):
        raise ValueError("give exactly one of --checkpoint (a GAN checkpoint) or --synthetic (a dataset root)")
    if checkpoint is not None:
        images, masks, info = generator_samples(checkpoint, n or DEFAULT_SUBSET_SIZE, seed, ema=ema)
        fake = {"kind": "gan_checkpoint", "checkpoint": str(Path(checkpoint).resolve()), "sample_seed": seed,
                "step": info["step"], "preset": info["preset"], "generator": info["weights"]}
        return images, masks, fake, (info["scale"], info["crop"])
    meta = read_meta(synthetic_root)
    fake = {"kind": "dataset", "root": str(synthetic_root), "split": synthetic_split,
            "source": meta.get("source"), "preset": (meta.get("generation") or {}).get("preset"),
            "step": (meta.get("generation") or {}).get("checkpoint_step")}
    return None, None, fake, synthetic_scale(synthetic_root)


def measure_kid(*, real_root: str | os.PathLike, features: str | os.PathLike,
                checkpoint: str | os.PathLike | None = None, synthetic_root: str | os.PathLike | None = None,
                real_split: str = "test", synthetic_split: str = "train", n: int | None = 1000, seed: int = 0,
                scale: int | None = None, crop: int | None = None, n_subsets: int = DEFAULT_SUBSETS,
                subset_size: int = DEFAULT_SUBSET_SIZE, batch: int = 32, ema: bool = True,
                floor_split: str | None = None) -> dict[str, Any]:
    """KID between patches of ROOT/real_split and a GAN checkpoint's samples or a dataset split; the result
    dict records the feature network (``features``: ``"imagenet"`` or a segmenter checkpoint), scale, crop,
    sets and seeds. With ``floor_split`` (e.g. ``"train"``) it also holds ``floor``: the KID between the same
    real patches and patches of ROOT/floor_split under the same network (module docstring)."""
    if n is not None and n < 2:
        raise ValueError(f"--n must be >= 2 for KID, got {n}")
    net = feature_network(features, batch=batch)
    fake_images, _, fake, recorded = _fake_set(checkpoint, synthetic_root, synthetic_split, n, seed, False, ema)
    own = (net.segmenter.scale, net.segmenter.crop) if isinstance(net, SegmenterFeatures) else (None, None)
    scale = scale or (recorded[0] if recorded else own[0])
    crop = crop or (recorded[1] if recorded else own[1])
    if scale is None or crop is None:
        raise ValueError("KID on ImageNet features of a dataset needs --scale and --crop (or a set that records them)")
    if fake_images is None:
        fake_images = dataset_crops(synthetic_root, synthetic_split, scale, crop, n, seed + 1)
    real_images = dataset_crops(real_root, real_split, scale, crop, n, seed)
    real_features = normalize_features(net(real_images, scale))
    fake_features = normalize_features(net(fake_images, scale))
    result = kernel_inception_distance(real_features, fake_features, n_subsets, subset_size, seed)
    out = {
        **result,
        "definition": KID_DEFINITION,
        "feature_scaling": {"rule": "each feature vector scaled to norm sqrt(d): the kernel acts on cosine "
                                    "similarities"},
        "scale": int(scale), "crop": int(crop),
        "seed": seed,
        "real": {"root": str(real_root), "split": real_split},
        "fake": fake,
        "features": net.describe(),
    }
    if floor_split is not None:
        floor_images = dataset_crops(real_root, floor_split, scale, crop, n, seed + 2)
        floor = kernel_inception_distance(real_features, normalize_features(net(floor_images, scale)), n_subsets,
                                          subset_size, seed)
        out["floor"] = {**floor, "real": {"root": str(real_root), "split": floor_split},
                        "meaning": f"KID of real {real_split} patches against real {floor_split} patches"}
    return out


def patch_miou(segmenter, images: np.ndarray, masks: np.ndarray) -> dict[str, Any]:
    """mIoU (and per-class IoU) between ``masks`` and the segmenter's labels of ``images`` (patches at its scale)."""
    return labels_miou(segmenter.predict_patches(images).argmax(1), masks)


def labels_miou(labels: np.ndarray, masks: np.ndarray) -> dict[str, Any]:
    """mIoU (and per-class IoU) between predicted ``labels`` (N, H, W) and ``masks`` (N, H, W)."""
    from wastegan.classes import CLASS_NAMES
    from wastegan.seg.metrics import ConfusionMatrix

    cm = ConfusionMatrix(len(CLASS_NAMES))
    for pred, mask in zip(labels, masks):
        cm.update(pred.astype(np.uint8), mask)
    summary = cm.summary(CLASS_NAMES)
    return {"miou": summary["miou"], "iou": summary["iou"]}


def measure_pair_consistency(*, real_root: str | os.PathLike, segmenter: str | os.PathLike,
                             checkpoint: str | os.PathLike | None = None,
                             synthetic_root: str | os.PathLike | None = None, real_split: str = "test",
                             synthetic_split: str = "train", n: int | None = 1000, seed: int = 0,
                             ema: bool = True) -> dict[str, Any]:
    """Pair consistency (module docstring): the real-only segmenter's mIoU against the generated masks of
    the generated images, and its mIoU on real ``real_split`` patches of the same scale and size."""
    from wastegan.seg import Segmenter

    seg = Segmenter.load(segmenter)
    images, masks, fake, recorded = _fake_set(checkpoint, synthetic_root, synthetic_split, n, seed, True, ema)
    if recorded is None:
        raise ValueError(f"{synthetic_root}: records no scale and crop; pair consistency needs a generated set")
    scale, crop = recorded
    if scale != seg.scale:
        raise ValueError(f"{segmenter}: segmenter at scale {seg.scale}, generated pairs at scale {scale}; use a "
                         f"segmenter trained at the GAN's scale")
    if images is None:
        images, masks = dataset_crops(synthetic_root, synthetic_split, scale, crop, n, seed + 1, with_masks=True)
    real_images, real_masks = dataset_crops(real_root, real_split, scale, crop, n, seed, with_masks=True)
    labels, real_labels = (seg.predict_patches(x).argmax(1) for x in (images, real_images))
    generated, real = labels_miou(labels, masks), labels_miou(real_labels, real_masks)
    # the chance floor: each mask scored against another sample's image (the set rolled by one), so the
    # figure above it is what the masks owe to their own images
    shuffled = labels_miou(labels, np.roll(masks, 1, axis=0))
    real_shuffled = labels_miou(real_labels, np.roll(real_masks, 1, axis=0))
    above = generated["miou"] - shuffled["miou"]
    real_above = real["miou"] - real_shuffled["miou"]
    return {
        "pair_consistency_miou": generated["miou"], "pair_consistency_iou": generated["iou"],
        "real_patch_miou": real["miou"], "real_patch_iou": real["iou"],
        "ratio_to_real": (generated["miou"] / real["miou"]) if real["miou"] else None,
        "shuffled_miou": shuffled["miou"], "shuffled_iou": shuffled["iou"],
        "real_shuffled_miou": real_shuffled["miou"], "real_shuffled_iou": real_shuffled["iou"],
        "above_chance_miou": above, "real_above_chance_miou": real_above,
        "above_chance_ratio_to_real": above / real_above if real_above > 0 else None,
        "iou_over_shuffled": {c: (generated["iou"][c] / shuffled["iou"][c]) if shuffled["iou"].get(c) else None
                              for c in generated["iou"] if generated["iou"].get(c) is not None},
        "floor": "shuffled pairs: each mask against another sample's image (the set rolled by one)",
        "definition": "mIoU between generated masks and the labels a real-only segmenter gives the generated "
                      "images, beside that segmenter's mIoU on real patches of the same scale and size",
        "scale": scale, "crop": crop, "n_generated": int(len(images)), "n_real": int(len(real_images)),
        "seed": seed, "real": {"root": str(real_root), "split": real_split}, "fake": fake,
        "segmenter": str(Path(segmenter).resolve()),
    }
