"""Segmentation metrics on confusion matrices computed by hand."""

import numpy as np
import pytest
import torch

from depthcast.metrics.segmentation import IGNORE_INDEX, confusion_matrix, per_class_iou, scores

# 3 classes; the last pixel is ignored.  gt:   0 0 0 1 1 2 255
#                                        pred: 0 0 1 1 2 2 0
GT = np.array([0, 0, 0, 1, 1, 2, IGNORE_INDEX])
PRED = np.array([0, 0, 1, 1, 2, 2, 0])


def test_confusion_matrix_by_hand():
    cm = confusion_matrix(PRED, GT, 3)
    # rows: ground truth, columns: prediction
    assert cm.tolist() == [[2, 1, 0], [0, 1, 1], [0, 0, 1]]
    assert cm.dtype == np.int64


def test_scores_by_hand():
    s = scores(confusion_matrix(PRED, GT, 3))
    assert s["pixel_acc"] == pytest.approx(4 / 6)
    assert s["mean_acc"] == pytest.approx((2 / 3 + 1 / 2 + 1) / 3)
    # IoU: class 0: 2 / (3 + 2 - 2); class 1: 1 / (2 + 2 - 1); class 2: 1 / (1 + 2 - 1)
    assert per_class_iou(confusion_matrix(PRED, GT, 3)) == pytest.approx([2 / 3, 1 / 3, 1 / 2])
    assert s["miou"] == pytest.approx(0.5)
    assert s["fw_iou"] == pytest.approx((3 * 2 / 3 + 2 * 1 / 3 + 1 * 1 / 2) / 6)


def test_absent_and_spurious_classes():
    # 4 classes; GT only class 0; class 3 predicted but absent (IoU 0, counted); 1 and 2 nowhere (NaN, skipped)
    cm = confusion_matrix(np.array([0, 3]), np.array([0, 0]), 4)
    iou = per_class_iou(cm)
    assert iou[0] == pytest.approx(0.5) and iou[3] == 0.0 and np.isnan(iou[1]) and np.isnan(iou[2])
    s = scores(cm)
    assert s["miou"] == pytest.approx(0.25)
    assert s["mean_acc"] == pytest.approx(0.5)   # over classes present in the GT only
    assert s["pixel_acc"] == pytest.approx(0.5)
    assert s["fw_iou"] == pytest.approx(0.5)


def test_perfect_prediction_and_torch_input():
    gt = torch.randint(0, 5, (2, 8, 8))
    s = scores(confusion_matrix(gt, gt, 5))
    assert all(v == pytest.approx(1.0) for v in s.values())


def test_matrices_add_over_images():
    rng = np.random.default_rng(0)
    gt, pred = rng.integers(0, 4, (3, 6, 6)), rng.integers(0, 4, (3, 6, 6))
    total = sum(confusion_matrix(p, g, 4) for p, g in zip(pred, gt))
    assert (total == confusion_matrix(pred, gt, 4)).all()


def test_empty_matrix_gives_nan():
    s = scores(np.zeros((3, 3)))
    assert all(np.isnan(v) for v in s.values())


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="outside"):
        confusion_matrix(np.array([0, 7]), np.array([0, 1]), 3)
    with pytest.raises(ValueError, match="outside"):
        confusion_matrix(np.array([0, 1]), np.array([0, 5]), 3)
    with pytest.raises(ValueError, match="differ in size"):
        confusion_matrix(np.zeros(3), np.zeros(4), 3)
    with pytest.raises(ValueError, match="square"):
        scores(np.zeros((2, 3)))
