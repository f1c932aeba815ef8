"""The ManyDepth-style family's loss and multi-frame predictor (thesis ch4 tab:results baseline, ch6 C6.4).

Loss (Watson et al. 2021): the single-frame teacher's objective, the multi-frame network's
objective outside the consistency mask, and the consistency loss inside it
(:func:`depthcast.models.manydepth.consistency_loss`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn

from depthcast.depthkit.common import Batch, FamilyLoss, autocast, register_loss, unwrap
from depthcast.depthkit.validation import register_predictor
from depthcast.losses.reprojection import self_supervised_loss
from depthcast.models.manydepth import ManyDepthModel, consistency_loss


@register_loss(ManyDepthModel)
class ManyDepthLoss(FamilyLoss):
    def loss(self, model: nn.Module, batch: Batch):
        _, t, s_pos, earlier = self.objective.single_target()
        net = unwrap(model)
        images, K = batch["image"], batch["K"]
        aug = batch.get("image_aug", images)
        opts = self.options()
        target, sources = images[:, t], images[:, s_pos]
        with autocast(self.objective.precision, images.device):
            out = model(aug[:, t], aug[:, s_pos], K, earlier)
        mono = [d.float() for d in out.mono_disps]
        multi = [d.float() for d in out.multi_disps]
        l_mono, logs = self_supervised_loss(target, sources, mono, out.poses, K, net.to_depth, opts)
        l_multi, _ = self_supervised_loss(target, sources, multi, out.poses, K, net.to_depth, opts,
                                          exclude=out.inconsistent)
        l_cons = consistency_loss(net.to_depth(multi[0]), net.to_depth(mono[0]), out.inconsistent)
        logs = dict(logs, teacher=l_mono.detach(), consistency=l_cons.detach(),
                    inconsistent=out.inconsistent.float().mean())
        return l_mono + l_multi + l_cons, logs


@register_predictor(ManyDepthModel)
def multi_frame_predictor(model: ManyDepthModel, intrinsics: Callable[[Sequence], torch.Tensor] | None):
    """``(predict(frames, entries), input_offsets (-1, 0))``: the multi-frame depth from ``(I_t-1, I_t)``;
    ``intrinsics(entries)`` gives the test frames' ``(B, 3, 3)`` K (the cost volume needs them).
    Training curves use the single-frame teacher (``model.depth_outputs``)."""
    if intrinsics is None:
        raise ValueError("the ManyDepth predictor needs the test frames' intrinsics")
    device = next(model.parameters()).device

    def predict_multi(images: torch.Tensor, entries) -> torch.Tensor:
        K = intrinsics(entries)
        previous, target = images[:, 0].to(device), images[:, 1].to(device)
        with torch.no_grad():
            out = model(target, previous[:, None].expand(-1, 2, -1, -1, -1), K.to(device), (True, True))
            return model.to_depth(out.multi_disps[0].float())
    return predict_multi, (-1, 0)
