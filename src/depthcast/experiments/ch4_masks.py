"""Instance masks for chapter 4's trainings from the frozen segmenter (``ch4.instance.masks: segmenter``).

The thesis's set-up: a separately trained instance segmenter, frozen, gives the dynamic-object
proposals of every frame; here the Mask R-CNN of stage ``train_ch4_segmenter``. Its detections
are made disjoint (the highest score keeps a pixel), resized to the depth network's size, the
target's largest-scoring ``n_max`` kept, and each source's detections matched to them one to one
by mask IoU (Hungarian assignment, :func:`~depthcast.models.insta_dm.match_instances`; at 10 Hz an
object moves a few pixels between frames). The result has the layout of the renderer-mask path
(:class:`~depthcast.depthkit.instances.Instances`), so every model trains the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F

from depthcast import layout
from depthcast.depthkit.instances import Instances
from depthcast.models.instance_depth import pad_instances
from depthcast.models.insta_dm import gather_matched, match_instances

SEGMENTER_RUN = layout.run_dir("ch4_segmenter")


def instances_from_masks(target: Sequence[tuple[torch.Tensor, torch.Tensor]],
                         sources: Sequence[Sequence[tuple[torch.Tensor, torch.Tensor]]], n_max: int,
                         min_iou: float = 0.1) -> Instances:
    """``target[b]`` = ``(masks (n, H, W) bool, scores (n,))`` of image b; ``sources[s][b]`` the same
    for source s. Target instances: the ``n_max`` highest-scoring; each source's masks matched to them."""
    def by_score(items):
        order = [s.argsort(descending=True, stable=True) for _, s in items]
        return [m[o] for (m, _), o in zip(items, order)], [s[o] for (_, s), o in zip(items, order)]

    target_masks, target_scores = by_score(target)
    masks, boxes, valid = pad_instances(target_masks, n_max, target_scores)
    source_masks, source_valid = [], []
    for per_image in sources:
        cand_masks, cand_scores = by_score(per_image)
        cands, _, cand_valid = pad_instances(cand_masks, max(4 * n_max, 1), cand_scores)
        match = match_instances(masks, cands, valid, cand_valid, min_iou=min_iou)
        matched, matched_valid = gather_matched(cands.float(), match)
        source_masks.append(matched.bool())
        source_valid.append(matched_valid & valid)
    ids = torch.where(valid, torch.arange(masks.shape[1], device=masks.device).expand_as(valid), -1)
    return Instances(masks, boxes, valid, torch.stack(source_masks, 1), torch.stack(source_valid, 1), ids)


class SegmenterInstances:
    """``segment(target (B, 3, H, W), sources (B, S, 3, H, W)) -> Instances`` with the frozen segmenter."""

    def __init__(self, params, run_dir: Path = SEGMENTER_RUN):
        from depthcast.experiments.ch4_segmenter import SegmenterStageConfig, load_segmenter

        section = dict(params.ch4.instance.segmenter, kitti_root=str(params.data.root("kitti")), seed=params.seed)
        self.cfg = SegmenterStageConfig.from_section(section)
        self.model = load_segmenter(run_dir, section)
        self.n_max = params.ch4.instance.max_instances
        self.min_pixels = params.ch4.instance.min_instance_pixels

    def detect(self, images: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Disjoint masks at the images' size (instances under ``min_pixels`` dropped) and scores."""
        from depthcast.models.instance_segmenter import disjoint_masks, predict

        size = tuple(images.shape[-2:])
        x = F.interpolate(images, size=(self.cfg.height, self.cfg.width), mode="bilinear", align_corners=False)
        with torch.no_grad():
            detections = predict(self.model, x.float(), self.cfg.score_threshold)
        out = []
        for d in detections:
            m = disjoint_masks(d["masks"], d["scores"])
            m = F.interpolate(m[None].float(), size=size, mode="nearest")[0].bool() if len(m) else \
                m.new_zeros(0, *size)
            keep = m.flatten(1).sum(1) >= self.min_pixels
            out.append((m[keep], d["scores"][keep]))
        return out

    def __call__(self, target: torch.Tensor, sources: torch.Tensor) -> Instances:
        B, S = sources.shape[:2]
        found = self.detect(torch.cat([target, sources.transpose(0, 1).flatten(0, 1)]))   # frame-major
        per_source = [found[B * (1 + s):B * (2 + s)] for s in range(S)]
        return instances_from_masks(found[:B], per_source, self.n_max)
