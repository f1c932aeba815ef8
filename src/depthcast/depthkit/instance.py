"""The losses of the piece-wise rigid families: the chapter-4 model (ours, A1-A7) and Insta-DM.

Both warp the sources piece-wise rigidly (thesis ch4 eq:iros_warping,
:func:`depthcast.geometry.instance_warp`) with one pose per target instance once
``Objective.instance_warmup`` steps are done (before that, and for the rigid ablations, they
warp rigidly). From the start, the instance head ran away in a pilot: translations 20x the
camera's after 400 steps, and the depth on *static* points got worse than the median-scaled
constant.
"""

from __future__ import annotations

from torch import nn

from depthcast.depthkit.common import Batch, FamilyLoss, autocast, register_loss, unwrap
from depthcast.depthkit.instances import Instances
from depthcast.losses.reprojection import self_supervised_loss
from depthcast.models.insta_dm import InstaDMModel
from depthcast.models.instance_depth import InstanceDepthModel, warp_masks


class _PiecewiseRigidLoss(FamilyLoss):
    """Shared: instances of the batch, the forward pass (``forward``), the (piece-wise) rigid objective."""

    uses_instances = True

    def piecewise(self, net: nn.Module) -> bool:
        raise NotImplementedError

    def forward(self, model: nn.Module, aug, K, t: int, s_pos: list[int], earlier: tuple[bool, ...],
                inst: Instances):
        raise NotImplementedError

    def instances(self, batch: Batch, t: int, s_pos: list[int]) -> Instances:
        if self.objective.instances is None:
            raise ValueError(f"{type(self).__name__} needs Objective.instances (e.g. depthkit.instances.BatchInstances)")
        return self.objective.instances(batch, t, s_pos)

    def loss(self, model: nn.Module, batch: Batch):
        _, t, s_pos, earlier = self.objective.single_target()
        net = unwrap(model)
        images, K = batch["image"], batch["K"]
        aug = batch.get("image_aug", images)
        opts = self.options()
        target, sources = images[:, t], images[:, s_pos]
        with autocast(self.objective.precision, images.device):
            inst = self.instances(batch, t, s_pos)
            out = self.forward(model, aug, K, t, s_pos, earlier, inst)
        disps = [d.float() for d in out.disps]
        extra = {}
        if self.piecewise(net) and inst.masks.shape[1] > 0 and self.step >= self.objective.instance_warmup:
            extra = dict(instance_masks=warp_masks(inst.masks, inst.valid),
                         instance_poses=out.instance_poses.transpose(1, 2).float())
        loss, logs = self_supervised_loss(target, sources, disps, out.ego_poses.float(), K, net.to_depth, opts,
                                          **extra)
        logs = dict(logs, instances=inst.valid.float().sum(1).mean())
        if extra:  # how far the instances move, relative to the camera (a runaway head shows here)
            t_inst = out.instance_poses[..., :3, 3].norm(dim=-1)[inst.valid].mean()
            logs["instance_to_ego_translation"] = (t_inst / out.ego_poses[..., :3, 3].norm(dim=-1).mean()).detach()
        return loss, logs


@register_loss(InstanceDepthModel)
class InstanceDepthLoss(_PiecewiseRigidLoss):
    """Thesis ch4's model: ego pose and, with ``options.piecewise`` (A6, A7), one pose per instance box."""

    def piecewise(self, net: nn.Module) -> bool:
        return net.options.piecewise

    def forward(self, model, aug, K, t, s_pos, earlier, inst):
        return model(aug[:, t], aug[:, s_pos], inst.boxes, inst.valid)


@register_loss(InstaDMModel)
class InstaDMLoss(_PiecewiseRigidLoss):
    """Insta-DM: the object pose network on the matched masks of each (target, source) pair."""

    def piecewise(self, net: nn.Module) -> bool:
        return True

    def forward(self, model, aug, K, t, s_pos, earlier, inst):
        both = inst.source_valid & inst.valid[:, None]
        return model(aug[:, t], aug[:, s_pos], K, inst.masks.float(), inst.source_masks.float(), both, earlier)
