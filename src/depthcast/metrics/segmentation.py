"""Semantic-segmentation metrics from a confusion matrix (DESIGN §5; Long et al. 2015's definitions).

With ``n_ij`` the number of pixels of ground-truth class ``i`` predicted as class ``j``,
``t_i = Σ_j n_ij`` the pixels of class ``i``, and the IoU of class ``i``
``IoU_i = n_ii / (t_i + Σ_j n_ji − n_ii)``:

* pixel accuracy      ``PA = Σ_i n_ii / Σ_i t_i``
* mean accuracy       ``mean_i n_ii / t_i``          over classes present in the ground truth
* mean IoU            ``mIoU = mean_i IoU_i``         over classes present in the ground truth *or* the prediction
* frequency-weighted  ``fwIoU = Σ_i t_i IoU_i / Σ_i t_i``

A class that appears in neither the ground truth nor the prediction has no IoU (NaN) and does
not enter the means; a class predicted but absent from the ground truth has IoU 0 and does.
Pixels whose label is ``ignore_index`` are not counted. The counting is torchmetrics'
(``multiclass_confusion_matrix``); the scores follow the definitions above (torchmetrics' IoU
averages treat a class absent from both maps differently, hence the means here).
"""

from __future__ import annotations

import numpy as np
import torch
from torchmetrics.functional.classification import multiclass_confusion_matrix

IGNORE_INDEX = 255


def confusion_matrix(pred, target, num_classes: int, ignore_index: int = IGNORE_INDEX) -> np.ndarray:
    """``(C, C)`` int64 counts, rows = ground-truth class, columns = predicted class.

    ``pred`` and ``target`` are integer label maps of the same shape (NumPy or torch); target
    pixels equal to ``ignore_index`` are skipped; any other value outside ``[0, C)`` is an error.
    """
    p = torch.as_tensor(pred).reshape(-1).long()
    t = torch.as_tensor(target).reshape(-1).long()
    if p.shape != t.shape:
        raise ValueError(f"prediction and target differ in size: {tuple(torch.as_tensor(pred).shape)} vs "
                         f"{tuple(torch.as_tensor(target).shape)}")
    keep = t != ignore_index
    for name, x in (("target", t[keep]), ("prediction", p[keep])):
        if x.numel() and (int(x.min()) < 0 or int(x.max()) >= num_classes):
            raise ValueError(f"{name} holds labels outside [0, {num_classes}) other than {ignore_index}")
    counts = multiclass_confusion_matrix(p, t, num_classes, ignore_index=ignore_index, validate_args=False)
    return counts.cpu().numpy().astype(np.int64)


def per_class_iou(cm: np.ndarray) -> np.ndarray:
    """IoU of each class (NaN where the class is in neither the ground truth nor the prediction)."""
    cm = np.asarray(cm, dtype=np.float64)
    tp = np.diag(cm)
    union = cm.sum(axis=1) + cm.sum(axis=0) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / union, np.nan)


def scores(cm: np.ndarray) -> dict[str, float]:
    """Pixel accuracy, mean accuracy, frequency-weighted IoU and mIoU of a confusion matrix.

    All NaN for a matrix with no counted pixel.
    """
    cm = np.asarray(cm, dtype=np.float64)
    if cm.ndim != 2 or cm.shape[0] != cm.shape[1]:
        raise ValueError(f"a confusion matrix is square, got shape {cm.shape}")
    total = cm.sum()
    if total == 0:
        return {"pixel_acc": float("nan"), "mean_acc": float("nan"), "fw_iou": float("nan"), "miou": float("nan")}
    tp = np.diag(cm)
    gt = cm.sum(axis=1)
    iou = per_class_iou(cm)
    present = gt > 0
    return {
        "pixel_acc": float(tp.sum() / total),
        "mean_acc": float(np.mean(tp[present] / gt[present])),
        "fw_iou": float(np.sum(gt[present] * iou[present]) / total),
        "miou": float(np.nanmean(iou)),
    }
