"""mIoU / IoU / pixel accuracy on hand-made confusion matrices (wastegan.seg.metrics)."""

import numpy as np
import pytest
import torch

from wastegan.seg.metrics import ConfusionMatrix, confusion_matrix, iou_per_class, mean_iou, pixel_accuracy, summarize


def test_perfect_prediction_scores_one():
    target = np.array([[0, 1, 2], [3, 4, 0]])
    cm = confusion_matrix(target, target, 5)
    assert np.array_equal(cm, np.diag([2, 1, 1, 1, 1]))
    assert mean_iou(cm) == 1.0 and pixel_accuracy(cm) == 1.0


def test_all_wrong_scores_zero():
    target = np.array([0, 1, 2, 3, 4])
    pred = (target + 1) % 5
    cm = confusion_matrix(pred, target, 5)
    assert np.all(iou_per_class(cm) == 0.0)
    assert mean_iou(cm) == 0.0 and pixel_accuracy(cm) == 0.0


def test_rows_are_truth_and_columns_predictions():
    cm = confusion_matrix(np.array([1, 1, 0]), np.array([0, 1, 0]), 3)
    assert cm.tolist() == [[1, 1, 0], [0, 1, 0], [0, 0, 0]]


def test_absent_class_is_nan_and_excluded_but_predicted_absent_class_counts():
    # Classes 0..2 present; 3 never present nor predicted -> NaN, left out; 4 absent but predicted -> IoU 0.
    target = np.array([0, 0, 1, 1, 2, 2])
    pred = np.array([0, 0, 1, 1, 2, 4])
    iou = iou_per_class(confusion_matrix(pred, target, 5))
    assert np.isnan(iou[3])
    np.testing.assert_allclose(iou[[0, 1, 2, 4]], [1.0, 1.0, 0.5, 0.0])
    assert mean_iou(confusion_matrix(pred, target, 5)) == pytest.approx((1 + 1 + 0.5 + 0) / 4)
    summary = summarize(confusion_matrix(pred, target, 5))
    assert summary["iou"]["metal"] is None and summary["classes_in_mean"] == 4


def test_hand_computed_iou():
    # truth 0: 3 px (2 right, 1 -> class 1); truth 1: 1 px right.  IoU0 = 2/3, IoU1 = 1/2.
    cm = confusion_matrix(np.array([0, 0, 1, 1]), np.array([0, 0, 0, 1]), 2)
    np.testing.assert_allclose(iou_per_class(cm), [2 / 3, 1 / 2])
    assert pixel_accuracy(cm) == pytest.approx(3 / 4)


def test_ignore_pixels_are_not_counted_whatever_is_predicted():
    target = np.array([0, 255, 1, 255])
    pred = np.array([0, 3, 1, 4])
    cm = confusion_matrix(pred, target, 5)
    assert cm.sum() == 2 and mean_iou(cm) == 1.0


def test_accumulation_equals_one_matrix_over_the_split_and_accepts_tensors():
    rng = np.random.default_rng(0)
    preds = [rng.integers(0, 5, (4, 6)) for _ in range(3)]
    targets = [rng.integers(0, 5, (4, 6)) for _ in range(3)]
    acc = ConfusionMatrix(5)
    for p, t in zip(preds, targets):
        acc.update(torch.from_numpy(p), torch.from_numpy(t))
    whole = confusion_matrix(np.stack(preds), np.stack(targets), 5)
    assert np.array_equal(acc.matrix, whole)
    # mean of per-batch mIoUs is NOT the split mIoU in general; the split one comes from the summed matrix.
    assert acc.summary()["miou"] == pytest.approx(mean_iou(whole))


def test_out_of_range_labels_are_an_error():
    with pytest.raises(ValueError, match="outside 0..4"):
        confusion_matrix(np.array([0]), np.array([7]), 5)
    with pytest.raises(ValueError, match="pixels"):
        confusion_matrix(np.zeros(3), np.zeros(4), 5)


def test_no_labeled_pixel_gives_undefined_metrics():
    summary = summarize(confusion_matrix(np.array([1, 2]), np.array([255, 255]), 5))
    assert summary["miou"] is None and summary["pixel_accuracy"] is None
