"""Calibrated scores: temperature scaling and the expected calibration error (Guo et al., ICML 2017).

Temperature scaling divides every logit by one scalar T > 0 fitted on held-out (validation) pixels by
minimising the negative log-likelihood

    T* = argmin_T  − Σ_i log softmax(z_i / T)[y_i]          (pixels i with a label, ignore excluded)

It changes no argmax (labels and mIoU stay the same), only how confident the softmax is, so that a
threshold on the top-class probability downstream means a probability.

The expected calibration error bins pixels by their top-class probability into M equal-width bins and
averages the gap between accuracy and confidence, weighted by the bins' pixel counts:

    ECE = Σ_m |B_m| / N · | acc(B_m) − conf(B_m) |           (M = 15)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from wastegan.classes import IGNORE_INDEX
from wastegan.grasp.components import components_fast
from wastegan.grasp.select import decide_region, region_labels
from wastegan.pretrained import IMAGENET_MEAN, IMAGENET_STD

ECE_BINS = 15
MAX_FIT_PIXELS = 2_000_000  # a seeded subsample above this: the fit of one scalar needs far fewer


class CalibrationStats:
    """Histogram of (confidence, correct) over pixels, for the ECE and a reliability diagram."""

    def __init__(self, bins: int = ECE_BINS):
        self.bins = bins
        self.count = np.zeros(bins, np.int64)
        self.confidence = np.zeros(bins, np.float64)
        self.correct = np.zeros(bins, np.float64)

    def update(self, probs: torch.Tensor, target: torch.Tensor) -> None:
        """probs (C, H, W) softmax, target (H, W) ids with 255 = ignore."""
        conf, pred = probs.max(0)
        valid = target != IGNORE_INDEX
        conf, hit = conf[valid].double(), (pred[valid] == target[valid]).double()
        index = (conf * self.bins).long().clamp_(0, self.bins - 1)
        self.count += torch.bincount(index, minlength=self.bins).numpy()
        self.confidence += torch.bincount(index, weights=conf, minlength=self.bins).numpy()
        self.correct += torch.bincount(index, weights=hit, minlength=self.bins).numpy()

    def ece(self) -> float | None:
        n = self.count.sum()
        if n == 0:
            return None
        used = self.count > 0
        gap = np.abs(self.correct[used] - self.confidence[used]) / self.count[used]
        return float((self.count[used] / n * gap).sum())

    def summary(self) -> dict[str, Any]:
        used = self.count > 0
        return {
            "ece": self.ece(), "bins": self.bins, "pixels": int(self.count.sum()),
            "reliability": [{"bin_low": i / self.bins, "bin_high": (i + 1) / self.bins, "pixels": int(self.count[i]),
                             "confidence": float(self.confidence[i] / self.count[i]) if used[i] else None,
                             "accuracy": float(self.correct[i] / self.count[i]) if used[i] else None}
                            for i in range(self.bins)],
        }


def fit_temperature_to_logits(logits: torch.Tensor, targets: torch.Tensor) -> float:
    """T* for logits (N, C) and targets (N,) (no ignore pixels), by L-BFGS on log T (so T stays > 0)."""
    log_t = torch.zeros((), requires_grad=True)
    optimizer = torch.optim.LBFGS([log_t], lr=0.5, max_iter=100, line_search_fn="strong_wolfe")

    def closure():
        optimizer.zero_grad()
        loss = F.cross_entropy(logits / log_t.exp(), targets)
        loss.backward()
        return loss

    optimizer.step(closure)
    t = float(log_t.detach().exp())
    if not math.isfinite(t):
        raise FloatingPointError("temperature fit diverged")
    return t


@torch.no_grad()
def collect_logits(model: torch.nn.Module, dataset, stride: int, mean=IMAGENET_MEAN,
                   std=IMAGENET_STD) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Logits (C, H, W) and masks (H, W) of every frame of a ``mode="full"`` dataset at its scale, the input
    normalised with the network's ``mean`` / ``std``."""
    from wastegan.seg.infer import forward_padded, normalize

    was_training = model.training
    model.eval()
    device = next(model.parameters()).device  # logits come back to the CPU, where T is fitted
    logits, masks = [], []
    for i in range(len(dataset)):
        item = dataset[i]
        x = normalize(item["image"][None].to(device), mean, std)
        logits.append(forward_padded(model, x, stride)[0].cpu())
        masks.append(item["mask"])
    model.train(was_training)
    return logits, masks


def fit_temperature(model: torch.nn.Module, dataset, stride: int, seed: int = 0, mean=IMAGENET_MEAN,
                    std=IMAGENET_STD) -> dict[str, Any]:
    """Fit T on a validation dataset; returns {temperature, nll/ece before and after, pixels}."""
    logits, masks = collect_logits(model, dataset, stride, mean, std)
    flat = torch.cat([z.permute(1, 2, 0).reshape(-1, z.shape[0]) for z in logits])
    target = torch.cat([m.reshape(-1) for m in masks])
    keep = target != IGNORE_INDEX
    flat, target = flat[keep], target[keep]
    if len(target) == 0:
        raise ValueError("temperature scaling: the validation split has no labeled pixels")
    if len(target) > MAX_FIT_PIXELS:
        pick = torch.randperm(len(target), generator=torch.Generator().manual_seed(seed))[:MAX_FIT_PIXELS]
        flat, target = flat[pick], target[pick]
    t = fit_temperature_to_logits(flat, target)
    before, after = CalibrationStats(), CalibrationStats()
    for z, m in zip(logits, masks):
        before.update(torch.softmax(z, 0), m)
        after.update(torch.softmax(z / t, 0), m)
    return {"temperature": t, "fitted_on": "val", "pixels": int(len(target)),
            "nll_before": float(F.cross_entropy(flat, target)), "nll_after": float(F.cross_entropy(flat / t, target)),
            "ece_before": before.ece(), "ece_after": after.ece()}


# --- the operating point: a region score threshold for a stated region precision ------------------------

DEFAULT_REGION_PRECISION = 0.9   # share of decided regions that must be right at the stored operating point
REFERENCE_FRAME_PX = 320 * 240   # GraspParams.min_area_px is counted on the cell camera's 320x240 frames
THRESHOLD_GRID = tuple(round(0.30 + 0.01 * i, 2) for i in range(70))  # 0.30 ... 0.99


def region_scores(logits: torch.Tensor, mask: torch.Tensor, min_area_px: int,
                  classes: tuple[int, ...]) -> list[tuple[float, bool]]:
    """(score, correct) of every predicted region of one frame, decided by the grasp selector's own rule
    (``GraspParams.decision = "region"``: ``wastegan.grasp.select.decide_region`` over the components of
    ``region_labels`` of at least ``min_area_px`` pixels); ``correct`` when most of the region's labelled
    pixels are of its decided class in the truth."""
    probs = torch.softmax(logits.float(), 0).numpy()
    truth = mask.numpy()
    comps, _ = components_fast(region_labels(probs.argmax(0), classes), classes, min_area_px)
    out = []
    for comp in comps:
        comp, score = decide_region(comp, probs, classes)
        labelled = truth[comp.frame_slice()][comp.mask]
        labelled = labelled[labelled != IGNORE_INDEX]
        correct = bool(labelled.size and np.count_nonzero(labelled == comp.class_id) * 2 > labelled.size)
        out.append((score, correct))
    return out


def fit_operating_point(model: torch.nn.Module, dataset, stride: int, temperature: float,
                        target_precision: float = DEFAULT_REGION_PRECISION, min_area_px: int = 50,
                        mean=IMAGENET_MEAN, std=IMAGENET_STD) -> dict[str, Any]:
    """The region score threshold the grasp selector uses by default, fitted on validation frames only.

    Every predicted region of every frame (``region_scores``, calibrated logits z / T, ``min_area_px``
    scaled from the cell camera's 320x240 frame to the frame's own size) is scored; the threshold is the
    lowest on a 0.01 grid in [0.30, 0.99] at which the regions scoring at least that much are right in at
    least ``target_precision`` of cases (the highest-precision threshold, flagged ``target_met: false``,
    when none reaches it). Returns the threshold with its precision and recall (of the right regions kept).
    """
    from wastegan.classes import CONTAMINANTS

    logits, masks = collect_logits(model, dataset, stride, mean, std)
    scored: list[tuple[float, bool]] = []
    for z, m in zip(logits, masks):
        area = max(1, round(min_area_px * z.shape[-2] * z.shape[-1] / REFERENCE_FRAME_PX))
        scored += region_scores(z / temperature, m, area, CONTAMINANTS)
    scores = np.array([s for s, _ in scored], dtype=np.float64)
    right = np.array([c for _, c in scored], dtype=bool)
    n_right = int(right.sum())

    def at(threshold: float) -> tuple[float, float, int]:
        kept = scores >= threshold
        precision = float(right[kept].mean()) if kept.any() else 1.0
        recall = float(right[kept].sum() / n_right) if n_right else 0.0
        return precision, recall, int(kept.sum())

    chosen, met = None, False
    for threshold in THRESHOLD_GRID:
        if at(threshold)[0] >= target_precision:
            chosen, met = threshold, True
            break
    if chosen is None:
        chosen = max(THRESHOLD_GRID, key=lambda t: (at(t)[0], -t))
    precision, recall, kept = at(chosen)
    return {"region_threshold": float(chosen), "target_precision": float(target_precision), "target_met": met,
            "precision": precision, "recall": recall, "regions": int(len(scored)), "regions_kept": kept,
            "right_regions": n_right, "min_area_px": int(min_area_px), "fitted_on": "val",
            "rule": "lowest region score threshold with region precision >= target on validation frames"}


def calibrate_checkpoint(checkpoint, root, out, split: str = "val",
                         target_precision: float = DEFAULT_REGION_PRECISION) -> dict[str, Any]:
    """Fit a checkpoint's temperature and operating point on ROOT/split (a checkpoint made before operating
    points existed, or one fitted on other frames) and write it to ``out`` (atomically; may be the same
    file). Returns {"calibration", "operating_point"}."""
    from wastegan.atomic import torch_save
    from wastegan.data.loader import SegmentationDataset
    from wastegan.seg.infer import Segmenter, read_checkpoint

    ckpt = read_checkpoint(checkpoint)
    seg = Segmenter.load(checkpoint)
    model = seg.model.float()
    dataset = SegmentationDataset(root, split, seg.scale, mode="full")
    calibration = {**fit_temperature(model, dataset, seg.output_stride, mean=seg.mean, std=seg.std),
                   "epoch": ckpt.get("epoch"), "fitted_on": split, "root": str(root)}
    point = fit_operating_point(model, dataset, seg.output_stride, calibration["temperature"], target_precision,
                                mean=seg.mean, std=seg.std)
    torch_save(out, {**ckpt, "calibration": calibration, "operating_point": {**point, "fitted_on": split}})
    return {"calibration": calibration, "operating_point": point}
