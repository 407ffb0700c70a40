"""Semantic segmentation metrics from one confusion matrix accumulated over a whole split.

Confusion matrix ``M`` (C x C, int64): rows are ground truth, columns are predictions, so ``M[t, p]``
counts pixels of true class ``t`` predicted as ``p``. Pixels labeled 255 (ignore) are not counted.

    IoU_c  = M[c, c] / (sum_p M[c, p] + sum_t M[t, c] - M[c, c])      (TP / (TP + FN + FP))
    mIoU   = mean of IoU_c over the C classes (background included)
    pixAcc = trace(M) / sum(M)

Absent classes follow the usual convention (mmsegmentation, detectron2): a class that never occurs in
the ground truth AND is never predicted has an undefined IoU (0/0) reported as NaN and left out of the
mean. A class absent from the ground truth but predicted somewhere has IoU 0 and does count.
"""

from __future__ import annotations

import numpy as np

from wastegan.classes import CLASS_NAMES, IGNORE_INDEX, NUM_CLASSES


def _as_numpy(a) -> np.ndarray:
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    return np.asarray(a)


def confusion_matrix(pred, target, num_classes: int = NUM_CLASSES, ignore_index: int = IGNORE_INDEX) -> np.ndarray:
    """(C, C) int64 counts for one batch; ``pred`` and ``target`` are integer arrays/tensors of one shape."""
    pred, target = _as_numpy(pred).astype(np.int64).ravel(), _as_numpy(target).astype(np.int64).ravel()
    if pred.shape != target.shape:
        raise ValueError(f"prediction has {pred.size} pixels but the target has {target.size}")
    valid = target != ignore_index
    pred, target = pred[valid], target[valid]
    if target.size and (target.min() < 0 or target.max() >= num_classes):
        bad = sorted(set(np.unique(target[(target < 0) | (target >= num_classes)]).tolist()))
        raise ValueError(f"target label(s) {bad[:8]} outside 0..{num_classes - 1} (and {ignore_index} = ignore)")
    if pred.size and (pred.min() < 0 or pred.max() >= num_classes):
        raise ValueError(f"predicted label(s) outside 0..{num_classes - 1}")
    return np.bincount(target * num_classes + pred, minlength=num_classes**2).reshape(num_classes, num_classes)


class ConfusionMatrix:
    """Running sum of per-batch confusion matrices (the one matrix a split's metrics come from)."""

    def __init__(self, num_classes: int = NUM_CLASSES, ignore_index: int = IGNORE_INDEX):
        self.num_classes = num_classes
        self.ignore_index = ignore_index
        self.matrix = np.zeros((num_classes, num_classes), dtype=np.int64)

    def update(self, pred, target) -> None:
        self.matrix += confusion_matrix(pred, target, self.num_classes, self.ignore_index)

    def summary(self, class_names: tuple[str, ...] | list[str] | None = None) -> dict:
        return summarize(self.matrix, class_names)


def iou_per_class(matrix: np.ndarray) -> np.ndarray:
    """IoU of each class (float64, C); NaN where the class is neither present nor predicted."""
    matrix = np.asarray(matrix, dtype=np.float64)
    tp = np.diag(matrix)
    union = matrix.sum(axis=0) + matrix.sum(axis=1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / np.where(union > 0, union, 1.0), np.nan)


def mean_iou(matrix: np.ndarray) -> float:
    """Mean IoU over the classes with a defined IoU (NaN if none is defined, i.e. no labeled pixel)."""
    iou = iou_per_class(matrix)
    return float(np.nanmean(iou)) if np.isfinite(iou).any() else float("nan")


def pixel_accuracy(matrix: np.ndarray) -> float:
    matrix = np.asarray(matrix)
    total = matrix.sum()
    return float(np.trace(matrix) / total) if total else float("nan")


def summarize(matrix: np.ndarray, class_names: tuple[str, ...] | list[str] | None = None) -> dict:
    """JSON-ready metrics: mIoU, pixel accuracy, per-class IoU (None where undefined) and the matrix."""
    matrix = np.asarray(matrix, dtype=np.int64)
    names = list(class_names) if class_names is not None else list(CLASS_NAMES[: matrix.shape[0]])
    if len(names) != matrix.shape[0]:
        raise ValueError(f"{len(names)} class names for a {matrix.shape[0]}-class confusion matrix")
    iou = iou_per_class(matrix)
    miou = mean_iou(matrix)
    acc = pixel_accuracy(matrix)
    return {
        "miou": None if np.isnan(miou) else miou,
        "pixel_accuracy": None if np.isnan(acc) else acc,
        "iou": {n: (None if np.isnan(v) else float(v)) for n, v in zip(names, iou)},
        "classes_in_mean": int(np.isfinite(iou).sum()),
        "pixels": int(matrix.sum()),
        "confusion_matrix": matrix.tolist(),
    }
