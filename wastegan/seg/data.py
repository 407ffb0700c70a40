"""Training data for the segmenters: the real set plus ``ratio x |real|`` synthetic pairs, and class weights.

Sampling (deterministic by seed): with ``n = round(ratio * |real|)`` (half rounds up), the synthetic
frames are a seeded permutation of the synthetic set cut to its first ``n`` entries, so the sample for a
smaller ratio is a prefix of the sample for a larger one (same seed). Only when the synthetic set has
fewer than ``n`` frames are frames repeated: every frame appears ``n // |S|`` times and the first
``n % |S|`` of the permutation once more (balanced sampling with replacement), and ``with_replacement``
is reported so callers can say so.

Class weights come from the real train split's pixel frequencies ``f_c`` (ignore pixels excluded):

- ``inverse_log`` (default, ENet, Paszke et al. 2016):  w_c = 1 / ln(1.02 + f_c)   (bounded by 50.5)
- ``median_frequency`` (Eigen & Fergus 2015):           w_c = median(f) / f_c      (median over present classes)
- ``none``: all ones.

A class absent from the real set gets the largest weight of that scheme (inverse_log: 1/ln 1.02). With
``power`` p the weights are w_c^p: p = 1 is the scheme as published, p < 1 softens it (contaminant-centred
training patches already rebalance what the network sees, and full weights on top of them shift its prior
toward the rare classes, costing their precision).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from wastegan.classes import CLASS_NAMES, NUM_CLASSES
from wastegan.data.layout import DatasetError, list_frames, read_image, read_meta
from wastegan.data.loader import SegmentationDataset, patch_set_scale
from wastegan.data.stats import class_frequencies

log = logging.getLogger(__name__)

WEIGHTINGS = ("inverse_log", "median_frequency", "none")
SYNTHETIC_SPLIT = "train"
# Keys under which a generated set's meta.json may record the resolution it was generated at.
_RESOLUTION_KEYS = ("resolution", "image_size")


def synthetic_count(n_real: int, ratio: float) -> int:
    """Number of synthetic frames for ``ratio`` (``round(ratio * n_real)``, half up)."""
    if not (isinstance(ratio, (int, float)) and math.isfinite(ratio) and ratio >= 0):
        raise ValueError(f"ratio must be a finite number >= 0, got {ratio!r}")
    return int(math.floor(ratio * n_real + 0.5))


def sample_synthetic(n_available: int, n_real: int, ratio: float, seed: int) -> tuple[np.ndarray, bool]:
    """Indices (int64) into a synthetic set of ``n_available`` frames, and whether any index repeats."""
    n = synthetic_count(n_real, ratio)
    if n == 0:
        return np.zeros(0, dtype=np.int64), False
    if n_available <= 0:
        raise ValueError(f"ratio {ratio} asks for {n} synthetic frames but the synthetic set is empty")
    perm = np.random.default_rng(seed).permutation(n_available).astype(np.int64)
    if n <= n_available:
        return perm[:n], False
    repeats, rest = divmod(n, n_available)
    return np.concatenate([perm] * repeats + [perm[:rest]]), True


def class_weights(frequencies: np.ndarray | list[float], method: str = "inverse_log", power: float = 1.0) -> np.ndarray:
    """Cross-entropy class weights (float32, C) from pixel frequencies (see the module docstring)."""
    if not power >= 0:
        raise ValueError(f"class weight power must be >= 0, got {power}")
    return _class_weights(frequencies, method) ** np.float32(power)


def _class_weights(frequencies: np.ndarray | list[float], method: str) -> np.ndarray:
    f = np.asarray(frequencies, dtype=np.float64)
    if method == "none":
        return np.ones_like(f, dtype=np.float32)
    if method == "inverse_log":
        return (1.0 / np.log(1.02 + f)).astype(np.float32)
    if method == "median_frequency":
        present = f > 0
        if not present.any():
            return np.ones_like(f, dtype=np.float32)
        w = np.zeros_like(f)
        w[present] = np.median(f[present]) / f[present]
        w[~present] = w[present].max()
        return w.astype(np.float32)
    raise ValueError(f"unknown class weighting {method!r}; expected one of {', '.join(WEIGHTINGS)}")


def dataset_class_names(root: str | os.PathLike) -> list[str] | None:
    """Class names a dataset's meta.json declares (ordered by id), or None when it declares none.

    Understands the renderer's {"names": [...], "ids": [...]} block, a list of names, a {name: id} or
    {id: name} mapping, or a list of {"name", "id"} records.
    """
    meta = read_meta(root)
    classes = meta.get("classes", meta.get("class_names"))
    if classes is None:
        n = meta.get("num_classes")
        return None if n is None else [f"class_{i}" for i in range(int(n))]
    path = Path(root) / "meta.json"
    try:
        if isinstance(classes, dict) and "names" in classes:
            names = [str(n) for n in classes["names"]]
            items = list(zip((int(i) for i in classes.get("ids", range(len(names)))), names))
        elif isinstance(classes, dict):
            items = [(int(v), str(k)) if not str(k).isdigit() else (int(k), str(v)) for k, v in classes.items()]
        elif classes and isinstance(classes[0], dict):
            items = [(int(c["id"]), str(c["name"])) for c in classes]
        else:
            items = list(enumerate(str(c) for c in classes))
    except (KeyError, TypeError, ValueError):
        raise DatasetError(f"{path}: 'classes' is not a list of names or a name/id mapping") from None
    items = [(i, n) for i, n in items if i != 255]
    return [n for _, n in sorted(items)]


def check_classes(root: str | os.PathLike, expected: list[str] | tuple[str, ...], what: str) -> None:
    """Raise DatasetError when ``root``'s declared classes differ from ``expected`` (``what`` names them)."""
    declared = dataset_class_names(root)
    if declared is not None and list(declared) != list(expected):
        raise DatasetError(
            f"{Path(root) / 'meta.json'}: dataset has {len(declared)} classes ({', '.join(declared)}) but {what} "
            f"has {len(expected)} ({', '.join(expected)})"
        )


def recorded_resolution(meta: dict[str, Any]) -> int | None:
    """The generation resolution a synthetic set's meta.json records (top level or one level down)."""
    candidates = [meta] + [v for v in meta.values() if isinstance(v, dict)]
    for mapping in candidates:
        for key in _RESOLUTION_KEYS:
            value = mapping.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return int(value)
            if isinstance(value, (list, tuple)) and len(value) == 2 and value[0] == value[1]:
                return int(value[0])
    return None


def check_synthetic_compatible(root: str | os.PathLike, scale: int, crop: int) -> None:
    """Refuse a synthetic set whose scale does not match a segmenter trained at ``scale`` / ``crop``.

    A generated set is a patch set: its meta.json records the ``scale`` its patches were learned at and
    their size ``crop``; the scale must equal the segmenter's (resampling GAN samples would change the
    scale the segmenter learns) and the patches must be at least the segmenter's crop. A set generated
    under the former convention (a ``resolution`` that was the short side itself) is refused: it has no
    scale of its own. A set with neither record holds whole frames and is read under the convention; its
    frames must then be at least ``scale`` on the short side (no upsampling).
    """
    root = Path(root)
    frames = list_frames(root, SYNTHETIC_SPLIT)
    check_classes(root, CLASS_NAMES, "the segmenter")
    meta = read_meta(root)
    patches = patch_set_scale(meta)
    if patches is not None:
        set_scale, set_crop = patches
        if set_scale != scale:
            raise DatasetError(
                f"{root / 'meta.json'}: synthetic patches were generated at scale {set_scale} but the segmenter "
                f"trains at scale {scale}; train the GAN at --scale {scale} or the segmenter at scale {set_scale}")
        if set_crop < crop:
            raise DatasetError(f"{root / 'meta.json'}: synthetic patches are {set_crop}² but the segmenter trains on "
                               f"{crop}² crops; use crop <= {set_crop}")
        return
    resolution = recorded_resolution(meta)
    if resolution is not None:
        raise DatasetError(
            f"{root / 'meta.json'}: synthetic set generated at {resolution}x{resolution} under the former scale "
            f"convention (no 'scale' and 'crop' recorded), so the scale of its patches is unknown; regenerate it "
            f"with a GAN trained at --scale {scale}")
    h, w = read_image(frames[0].image).shape[:2]
    if min(h, w) < scale:
        raise DatasetError(
            f"{frames[0].image}: synthetic frame is {w}x{h}, smaller than scale {scale} on its short side")


@dataclasses.dataclass
class TrainingData:
    """The concatenated training set and what it was built from (recorded in checkpoints)."""

    dataset: torch.utils.data.Dataset
    n_real: int
    n_synthetic: int
    synthetic_unique: int
    with_replacement: bool
    real_frequencies: dict[str, float]
    weights: np.ndarray

    def record(self) -> dict[str, Any]:
        return {
            "n_real": self.n_real,
            "n_synthetic": self.n_synthetic,
            "synthetic_unique": self.synthetic_unique,
            "synthetic_with_replacement": self.with_replacement,
            "real_class_frequencies": self.real_frequencies,
            "class_weights": [float(w) for w in self.weights],
        }


def build_training_data(real_root: str | os.PathLike, scale: int, synthetic_root: str | os.PathLike | None = None,
                        ratio: float = 0.0, seed: int = 0, weighting: str = "inverse_log", crop: int | None = None,
                        crops_per_frame: int = 1, scale_jitter: tuple[float, float] | None = None,
                        focus_prob: float = 0.0, weight_power: float = 1.0,
                        focus_balance: str = "frame", paste_prob: float = 0.0) -> TrainingData:
    """Real train split + the seeded synthetic sample, as random crop² patches at ``scale``, every frame and
    every synthetic pair ``crops_per_frame`` times an epoch (see the module docstring). ``paste_prob``
    pastes instances of the real frames into real patches only: the synthetic pairs are added as drawn."""
    crop = scale if crop is None else crop
    patch_options = dict(crop=crop, scale_jitter=scale_jitter, focus_prob=focus_prob, focus_balance=focus_balance)
    real = SegmentationDataset(real_root, "train", scale, mode="random_crop", paste_prob=paste_prob, **patch_options)
    check_classes(real_root, CLASS_NAMES, "the segmenter")
    freqs = class_frequencies(real_root, ("train",))["frequencies"]
    weights = class_weights([freqs[c] for c in CLASS_NAMES[:NUM_CLASSES]], weighting, weight_power)
    repeat = list(range(len(real))) * crops_per_frame
    parts: list[torch.utils.data.Dataset] = [torch.utils.data.Subset(real, repeat) if crops_per_frame > 1 else real]
    n_syn, unique, repeated = 0, 0, False
    if ratio and synthetic_root is None:
        raise ValueError(f"ratio {ratio} needs a synthetic set (--synthetic ROOT)")
    if synthetic_root is not None and synthetic_count(len(real), ratio) > 0:
        check_synthetic_compatible(synthetic_root, scale, crop)
        synthetic = SegmentationDataset(synthetic_root, SYNTHETIC_SPLIT, scale, mode="random_crop", **patch_options)
        indices, repeated = sample_synthetic(len(synthetic), len(real), ratio, seed)
        n_syn, unique = len(indices), len(set(indices.tolist()))
        if repeated:
            log.warning("synthetic set %s has %d frames < %d requested (ratio %g x %d real): sampling with "
                        "replacement (each frame used %d-%d times)", synthetic_root, len(synthetic), n_syn, ratio,
                        len(real), n_syn // len(synthetic), -(-n_syn // len(synthetic)))
        parts.append(torch.utils.data.Subset(synthetic, indices.tolist() * crops_per_frame))
    dataset = parts[0] if len(parts) == 1 else torch.utils.data.ConcatDataset(parts)
    return TrainingData(dataset, len(real), n_syn, unique, repeated, freqs, weights)
