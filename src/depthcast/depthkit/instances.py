"""The instances of a batch's targets, for the piece-wise rigid families (thesis ch4 eq:iros_warping).

:class:`Instances` is the one layout every producer gives and every instance-aware loss reads:
the renderer's instance ids (:func:`instances_from_ids`) or a frozen segmenter's masks matched
across frames (:func:`depthcast.experiments.ch4_masks.instances_from_masks`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import torch

from depthcast.data.formats.cityscapes import INSTANCE_ID_BASE   # labelId * 1000 + track id
from depthcast.depthkit.common import Batch
from depthcast.errors import UserError
from depthcast.models.instance_depth import mask_boxes



@dataclasses.dataclass
class Instances:
    """The instances of a batch's targets, padded to ``N``, and their masks in each source.

    ``masks`` (B, N, H, W) bool (disjoint), ``boxes`` (B, N, 4) pixels, ``valid`` (B, N),
    ``source_masks`` (B, S, N, H, W), ``source_valid`` (B, S, N) (the instance is visible there),
    ``ids`` (B, N) the instance ids (-1 for padding).
    """

    masks: torch.Tensor
    boxes: torch.Tensor
    valid: torch.Tensor
    source_masks: torch.Tensor
    source_valid: torch.Tensor
    ids: torch.Tensor


def instances_from_ids(target_ids: torch.Tensor, source_ids: torch.Tensor, n_max: int, min_pixels: int) -> Instances:
    """Instances from Cityscapes instance-id maps: ``target_ids`` (B, H, W), ``source_ids`` (B, S, H, W).

    Every id ``>= 1000`` (an instance of a "thing" class) with at least ``min_pixels`` pixels in
    the target is an instance; at most ``n_max`` per image, the largest first. Ids are unique per
    object and stable over time, so the source masks are the same id's pixels.
    """
    B = target_ids.shape[0]
    picked: list[torch.Tensor] = []
    for b in range(B):
        ids, counts = torch.unique(target_ids[b], return_counts=True)
        keep = (ids >= INSTANCE_ID_BASE) & (counts >= min_pixels)
        ids, counts = ids[keep], counts[keep]
        picked.append(ids[counts.argsort(descending=True, stable=True)][:n_max])
    N = max((len(p) for p in picked), default=0)
    chosen = torch.full((B, N), -1, dtype=torch.long, device=target_ids.device)
    for b, p in enumerate(picked):
        chosen[b, :len(p)] = p
    valid = chosen >= 0
    masks = (target_ids[:, None] == chosen[..., None, None]) & valid[..., None, None]
    source_masks = (source_ids[:, :, None] == chosen[:, None, :, None, None]) & valid[:, None, :, None, None]
    boxes = mask_boxes(masks.flatten(0, 1)).view(B, N, 4) if N else masks.new_zeros(B, 0, 4, dtype=torch.float32)
    return Instances(masks, boxes, valid, source_masks, source_masks.flatten(-2).any(-1), chosen)


class MissingInstancesError(UserError, ValueError):
    pass


class BatchInstances:
    """``(batch, t, s_pos) -> Instances``: from the batch's ``instance`` ids (the renderer's) when
    present, else from ``segment(target_images, source_images)`` (a frozen segmenter)."""

    def __init__(self, max_instances: int, min_pixels: int,
                 segment: Callable[[torch.Tensor, torch.Tensor], Instances] | None = None):
        self.max_instances, self.min_pixels, self.segment = max_instances, min_pixels, segment

    def __call__(self, batch: Batch, t: int, s_pos: Sequence[int]) -> Instances:
        if "instance" in batch:
            ids = batch["instance"][:, :, 0]
            return instances_from_ids(ids[:, t], ids[:, list(s_pos)], self.max_instances, self.min_pixels)
        if self.segment is None:
            raise MissingInstancesError("no instance ids in the batch and no segmenter given")
        return self.segment(batch["image"][:, t], batch["image"][:, list(s_pos)])
