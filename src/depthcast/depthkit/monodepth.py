"""The Monodepth2-style family: a depth network (encoder + multi-scale decoder) and a separate pose network.

Thesis ch4 "Depth branch" (the chapter-4 baseline) and the single-frame teacher of the later
chapters. The loss is the objective of :func:`depthcast.losses.reprojection.self_supervised_loss`
on one target and its sources, the pose network fed each (source, target) pair in time order.
"""

from __future__ import annotations

import torch
from torch import nn

from depthcast.config import DepthNetConfig
from depthcast.depthkit.common import Batch, FamilyLoss, autocast, register_loss, unwrap
from depthcast.losses.reprojection import self_supervised_loss
from depthcast.models.depth_decoder import DepthDecoder, sigmoid_to_depth
from depthcast.models.encoders import Encoder
from depthcast.models.pose import PoseNet, pair_to_source_target


class MonocularDepthPose(nn.Module):
    """Depth network (encoder + multi-scale decoder) and pose network, trained together."""

    def __init__(self, cfg: DepthNetConfig, scales: int = 4):
        super().__init__()
        self.encoder = Encoder(cfg.encoder, weights=cfg.encoder_weights)
        self.decoder = DepthDecoder(self.encoder.channels, cfg.decoder_channels, scales=scales,
                                    reductions=self.encoder.reductions, initial_sigmoid=cfg.initial_sigmoid)
        self.pose = PoseNet(cfg.pose_encoder, weights=cfg.pose_weights)
        self.min_depth, self.max_depth = cfg.min_depth, cfg.max_depth

    def depth_outputs(self, image: torch.Tensor) -> list[torch.Tensor]:
        """Sigmoid maps per scale, full resolution first."""
        return self.decoder(self.encoder(image))

    def to_depth(self, sigma: torch.Tensor) -> torch.Tensor:
        return sigmoid_to_depth(sigma, self.min_depth, self.max_depth)

    def forward(self, target: torch.Tensor, earlier: torch.Tensor, later: torch.Tensor):
        """Depth outputs of ``target`` and poses of the (earlier, later) pairs, all pairs in one batch."""
        return self.depth_outputs(target), self.pose(earlier, later)


@register_loss(MonocularDepthPose)
class MonocularLoss(FamilyLoss):
    """One target, its sources: min-reprojection + auto-mask + smoothness over the scales.

    The networks see the colour-jittered frames (``image_aug``), the loss the originals. With a
    stereo snippet (``stereo_image`` / ``stereo_T`` in the batch) the other camera's frame at t is
    a source too, warped with the rig's known extrinsics (Monodepth2's mono + stereo training):
    its metric baseline fixes the scale.
    """

    def loss(self, model: nn.Module, batch: Batch):
        target_offset, t, s_pos, _ = self.objective.single_target()
        sources = self.objective.spec.sources[target_offset]
        images = batch["image"]
        aug = batch.get("image_aug", images)
        B = images.shape[0]
        earlier = torch.cat([aug[:, min(p, t)] for p in s_pos])
        later = torch.cat([aug[:, max(p, t)] for p in s_pos])
        with autocast(self.objective.precision, images.device):
            disps, (axis_angle, translation) = model(aug[:, t], earlier, later)
        disps = [d.float() for d in disps]
        T = torch.stack([pair_to_source_target(axis_angle[i * B:(i + 1) * B].float(),
                                               translation[i * B:(i + 1) * B].float(), o < target_offset)
                         for i, o in enumerate(sources)], dim=1)
        source_images = images[:, s_pos]
        if "stereo_image" in batch:  # Monodepth2's MS: the other camera is one more source, its pose known
            source_images = torch.cat([source_images, batch["stereo_image"]], dim=1)
            T = torch.cat([T, batch["stereo_T"].to(T)], dim=1)
        return self_supervised_loss(images[:, t], source_images, disps, T, batch["K"], unwrap(model).to_depth,
                                    self.options())
