"""The frozen instance segmenter of chapter 4: a torchvision Mask R-CNN on the chapter's own pyramid.

The thesis freezes an EfficientPS (EfficientNet + BiFPN + Mask R-CNN head) pretrained on
Cityscapes; its stand-in here is ``torchvision.models.detection.MaskRCNN`` trained from scratch
(no weights, nothing downloaded) on the synthetic KITTI instance labels, with the same kind of
backbone as the depth model (:class:`~depthcast.models.fpn.FeaturePyramid`, a timm backbone +
BiFPN, P4..P32 plus a stride-64 max-pool level for the RPN) and sizes shrunk for the cpu preset.

Also here: the quality measures reported for it (:func:`evaluate_masks`: mask AP at IoU 0.5 and
the panoptic-quality triple PQ / SQ / RQ of the thing classes, per class — the thesis quotes PQ
and SQ for EfficientPS) and :func:`predict`, the per-image instance masks after NMS that the
depth model consumes (pad them with :func:`~depthcast.models.instance_depth.pad_instances`).
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment
from torch import nn
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.ops import MultiScaleRoIAlign, nms

from depthcast.models.fpn import FeaturePyramid, FPNOptions
from depthcast.models.instance_depth import first_cover

#: Detected classes; label ``k`` (1-based, 0 is background) is ``CLASSES[k - 1]``.
CLASSES = ("car", "pedestrian", "cyclist")
#: Renderer class (objects.csv) -> detected class. Trucks and buses count as cars (too few to learn
#: apart at this size); a cyclist is its rider and bicycle pixels together (one track).
DEFAULT_CLASS_MAP = {"car": "car", "truck": "car", "bus": "car", "person": "pedestrian", "rider": "cyclist"}


@dataclass(frozen=True)
class SegmenterOptions:
    """Mask R-CNN sizes (cpu defaults; torchvision's own in brackets)."""

    backbone: str = "resnet18"
    weights: str | None = None
    fpn_channels: int = 64                         # [256]
    fpn_repeats: int = 1
    anchor_sizes: tuple[int, ...] = (8, 16, 32, 64, 128)   # one per level P4, P8, P16, P32, pool [32..512]
    aspect_ratios: tuple[float, ...] = (0.5, 1.0, 2.0)
    rpn_pre_nms_top_n_train: int = 600             # [2000]
    rpn_post_nms_top_n_train: int = 300            # [2000]
    rpn_pre_nms_top_n_test: int = 300              # [1000]
    rpn_post_nms_top_n_test: int = 100             # [1000]
    rpn_batch_size_per_image: int = 128            # [256]
    box_batch_size_per_image: int = 128            # [512]
    representation_size: int = 256                 # box-head MLP width [1024]
    mask_layers: tuple[int, ...] = (64, 64, 64, 64)   # [256 x 4]
    box_score_thresh: float = 0.05
    box_nms_thresh: float = 0.5                    # per-class NMS of the detections
    detections_per_img: int = 32                   # [100]

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "SegmenterOptions":
        v = {k: tuple(x) if isinstance(x, list) else x for k, x in dict(values).items()}
        unknown = set(v) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown segmenter option(s): {', '.join(sorted(unknown))}")
        return cls(**v)


class PyramidBackbone(nn.Module):
    """:class:`FeaturePyramid` in the interface torchvision's detectors expect.

    ``forward(images)`` -> ``OrderedDict`` ``"0".."3"`` = P4..P32 and ``"pool"`` = P32 max-pooled
    to stride 64 (what torchvision's FPN adds for the RPN); ``out_channels`` attribute.
    """

    def __init__(self, options: FPNOptions):
        super().__init__()
        self.body = FeaturePyramid(options)
        self.out_channels = self.body.channels

    def forward(self, images: torch.Tensor) -> OrderedDict[str, torch.Tensor]:
        _, pyramid = self.body(images)
        out = OrderedDict((str(i), p) for i, p in enumerate(pyramid))
        out["pool"] = F.max_pool2d(pyramid[-1], 1, 2)
        return out


def build_segmenter(options: SegmenterOptions, image_size: tuple[int, int],
                    num_classes: int = len(CLASSES) + 1) -> MaskRCNN:
    """A Mask R-CNN for images of ``image_size`` (H, W), never resized (min/max size = the image's)."""
    o = options
    backbone = PyramidBackbone(FPNOptions(backbone=o.backbone, weights=o.weights, channels=o.fpn_channels,
                                          repeats=o.fpn_repeats))
    if len(o.anchor_sizes) != 5:
        raise ValueError(f"anchor_sizes needs one size per level (P4, P8, P16, P32, pool), got {o.anchor_sizes}")
    anchors = AnchorGenerator(tuple((s,) for s in o.anchor_sizes), (tuple(o.aspect_ratios),) * 5)
    C = backbone.out_channels
    names = ["0", "1", "2", "3"]
    H, W = image_size
    return MaskRCNN(
        backbone, num_classes=None,
        # the backbone's Encoder normalises (x - 0.45) / 0.225 itself: no second normalisation
        min_size=min(H, W), max_size=max(H, W), image_mean=[0.0, 0.0, 0.0], image_std=[1.0, 1.0, 1.0],
        rpn_anchor_generator=anchors,
        rpn_pre_nms_top_n_train=o.rpn_pre_nms_top_n_train, rpn_post_nms_top_n_train=o.rpn_post_nms_top_n_train,
        rpn_pre_nms_top_n_test=o.rpn_pre_nms_top_n_test, rpn_post_nms_top_n_test=o.rpn_post_nms_top_n_test,
        rpn_batch_size_per_image=o.rpn_batch_size_per_image,
        box_roi_pool=MultiScaleRoIAlign(names, 7, 2),
        box_head=TwoMLPHead(C * 7 * 7, o.representation_size),
        box_predictor=FastRCNNPredictor(o.representation_size, num_classes),
        box_batch_size_per_image=o.box_batch_size_per_image, box_score_thresh=o.box_score_thresh,
        box_nms_thresh=o.box_nms_thresh, box_detections_per_img=o.detections_per_img,
        mask_roi_pool=MultiScaleRoIAlign(names, 14, 2),
        mask_head=MaskRCNNHeads(C, list(o.mask_layers), 1),
        mask_predictor=MaskRCNNPredictor(o.mask_layers[-1], o.mask_layers[-1], num_classes),
    )


def detection_loss(model: MaskRCNN, images: Sequence[torch.Tensor], targets: Sequence[Mapping[str, torch.Tensor]]
                   ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Sum of Mask R-CNN's five training losses (RPN objectness/box, classifier, box, mask) and each part."""
    losses = model(list(images), [dict(t) for t in targets])
    return sum(losses.values()), {k: v.detach() for k, v in losses.items()}


@torch.no_grad()
def predict(model: MaskRCNN, images: torch.Tensor | Sequence[torch.Tensor], score_threshold: float = 0.5,
            mask_threshold: float = 0.5, class_agnostic_nms: float | None = 0.7) -> list[dict[str, torch.Tensor]]:
    """Instance masks per image, after NMS.

    Args:
        images: ``(B, 3, H, W)`` in [0, 1] (or a list of ``(3, H, W)``).
        score_threshold: detections below are dropped.
        mask_threshold: the soft mask is binarised at this value.
        class_agnostic_nms: IoU above which a lower-scored box of *another* class is dropped too
            (Mask R-CNN's own NMS is per class); None to skip.

    Returns:
        One dict per image: ``boxes`` ``(n, 4)``, ``labels`` ``(n,)`` (1-based into :data:`CLASSES`),
        ``scores`` ``(n,)``, ``masks`` ``(n, H, W)`` bool, sorted by decreasing score.
    """
    was_training = model.training
    model.eval()
    try:
        raw = model(list(images))
    finally:
        model.train(was_training)
    out = []
    for r in raw:
        keep = r["scores"] >= score_threshold
        boxes, labels, scores, masks = r["boxes"][keep], r["labels"][keep], r["scores"][keep], r["masks"][keep]
        if class_agnostic_nms is not None and len(scores):
            k = nms(boxes, scores, class_agnostic_nms)
            boxes, labels, scores, masks = boxes[k], labels[k], scores[k], masks[k]
        order = scores.argsort(descending=True)
        out.append({"boxes": boxes[order], "labels": labels[order], "scores": scores[order],
                    "masks": masks[order, 0] >= mask_threshold})
    return out


# ------------------------------------------------------------------------------------ evaluation
def mask_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``(n, H, W)`` x ``(m, H, W)`` bool masks -> ``(n, m)`` IoU (0 where both are empty)."""
    a, b = a.flatten(1).float(), b.flatten(1).float()
    inter = a @ b.T
    union = a.sum(1)[:, None] + b.sum(1)[None] - inter
    return torch.where(union > 0, inter / union.clamp_min(1), torch.zeros_like(inter))


def _average_precision(tp: np.ndarray, scores: np.ndarray, n_gt: int) -> float:
    """All-point interpolated AP (PASCAL VOC 2010+ / COCO-style area under the monotone PR curve)."""
    if n_gt == 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    tp = tp[order].astype(float)
    ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1e-12)
    r = np.concatenate([[0.0], recall, [recall[-1] if len(recall) else 0.0]])
    p = np.concatenate([[1.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    return float(np.sum((r[1:] - r[:-1]) * p[1:]))


def evaluate_masks(predictions: Sequence[Mapping[str, torch.Tensor]],
                   ground_truths: Sequence[Mapping[str, torch.Tensor]],
                   classes: Sequence[str] = CLASSES, iou_threshold: float = 0.5, pq_score_threshold: float = 0.5
                   ) -> dict[str, Any]:
    """Mask quality per class: AP at ``iou_threshold`` and PQ / SQ / RQ of the thing classes.

    ``predictions``: per image ``masks`` ``(n, H, W)`` bool, ``labels`` ``(n,)`` 1-based, ``scores``;
    ``ground_truths``: per image ``masks`` ``(m, H, W)``, ``labels`` ``(m,)``.

    - AP: predictions of a class ranked by score over the whole set, each greedily matched to the
      unmatched GT instance of that class (same image) of highest IoU; TP if IoU >= threshold.
    - PQ = sum of TP IoUs / (TP + FP/2 + FN/2), SQ = mean TP IoU, RQ = TP / (TP + FP/2 + FN/2),
      with predictions scored >= ``pq_score_threshold`` and the unique IoU > 0.5 matching
      (one-to-one by Hungarian assignment on IoU, pairs kept above 0.5).

    Returns ``{"per_class": {name: {ap50, pq, sq, rq, n_gt, n_pred}}, "map50", "pq", "sq", "rq"}``
    (means over the classes that have GT instances; NaN entries where a class has none).
    """
    if len(predictions) != len(ground_truths):
        raise ValueError(f"{len(predictions)} predictions for {len(ground_truths)} images")
    per_class: dict[str, dict[str, float]] = {}
    for k, name in enumerate(classes, start=1):
        tps, scores, n_gt, n_pred = [], [], 0, 0
        pq_tp, pq_fp, pq_fn, iou_sum = 0, 0, 0, 0.0
        for pred, gt in zip(predictions, ground_truths):
            pm = pred["masks"][pred["labels"] == k].bool()
            ps = pred["scores"][pred["labels"] == k].float()
            gm = gt["masks"][gt["labels"] == k].bool()
            n_gt += len(gm)
            n_pred += len(pm)
            iou = mask_iou(pm, gm) if len(pm) and len(gm) else torch.zeros(len(pm), len(gm))
            # AP: greedy in score order
            taken = torch.zeros(len(gm), dtype=torch.bool)
            for i in ps.argsort(descending=True).tolist():
                cand = iou[i].masked_fill(taken, -1.0) if len(gm) else iou[i]
                j = int(cand.argmax()) if len(gm) else -1
                hit = j >= 0 and float(cand[j]) >= iou_threshold
                if hit:
                    taken[j] = True
                tps.append(hit)
                scores.append(float(ps[i]))
            # PQ: confident predictions, unique matching above 0.5
            sel = ps >= pq_score_threshold
            iou_pq = iou[sel]
            matched = 0
            if iou_pq.numel():
                rows, cols = linear_sum_assignment(-iou_pq.numpy())
                good = iou_pq[rows, cols] > 0.5
                matched = int(good.sum())
                iou_sum += float(iou_pq[rows, cols][good].sum())
            pq_tp += matched
            pq_fp += int(sel.sum()) - matched
            pq_fn += len(gm) - matched
        denom = pq_tp + 0.5 * pq_fp + 0.5 * pq_fn
        per_class[name] = {
            "ap50": _average_precision(np.array(tps, dtype=bool), np.array(scores), n_gt),
            "pq": iou_sum / denom if denom else float("nan"),
            "sq": iou_sum / pq_tp if pq_tp else float("nan"),
            "rq": pq_tp / denom if denom else float("nan"),
            "n_gt": n_gt, "n_pred": n_pred,
        }
    summary: dict[str, Any] = {"per_class": per_class}
    present = [c for c in per_class.values() if c["n_gt"] > 0]
    for key, metric in (("map50", "ap50"), ("pq", "pq"), ("sq", "sq"), ("rq", "rq")):
        vals = [c[metric] for c in present if not np.isnan(c[metric])]
        summary[key] = float(np.mean(vals)) if vals else float("nan")
    return summary


def disjoint_masks(masks: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
    """Give each pixel to the highest-scoring instance covering it: ``(n, H, W)`` -> disjoint ``(n, H, W)``
    (instance warping needs disjoint masks; overlapping detections would move a pixel twice)."""
    if masks.shape[0] == 0:
        return masks.bool()
    order = scores.argsort(descending=True)
    out = torch.zeros_like(masks, dtype=torch.bool)
    out[order] = first_cover(masks[order], dim=0)
    return out


__all__ = ["CLASSES", "DEFAULT_CLASS_MAP", "SegmenterOptions", "PyramidBackbone", "build_segmenter",
           "detection_loss", "predict", "evaluate_masks", "mask_iou", "disjoint_masks"]
