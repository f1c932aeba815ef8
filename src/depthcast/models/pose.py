"""Ego-motion network: a frame pair in, a 6-DoF pose (axis-angle + translation) out."""

from __future__ import annotations

import torch
from torch import nn

from depthcast.geometry import pose_vec_to_matrix
from depthcast.models.encoders import Encoder

# Outputs are scaled down so that the initial poses are near identity (Zhou et al. 2017).
POSE_SCALE = 0.01


class PoseNet(nn.Module):
    """Separate pose encoder (6-channel input: the two frames stacked) and a small conv decoder.

    ``forward(earlier, later)`` -> ``(axis_angle, translation)`` ``(B, 3)`` each: the motion that
    maps points of the *earlier* camera frame into the *later* one, ``T_later_earlier``.
    """

    def __init__(self, encoder: str = "resnet18", weights=None, width: int = 256):
        super().__init__()
        self.encoder = Encoder(encoder, in_chans=6, weights=weights)
        c = self.encoder.channels[-1]
        self.decoder = nn.Sequential(
            nn.Conv2d(c, width, 1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, 6, 1),
        )

    def forward(self, earlier: torch.Tensor, later: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.decoder(self.encoder(torch.cat([earlier, later], dim=1))[-1]).mean(dim=(2, 3)) * POSE_SCALE
        return out[:, :3], out[:, 3:]


def pair_to_source_target(axis_angle: torch.Tensor, translation: torch.Tensor, source_is_earlier: bool) -> torch.Tensor:
    """``T_source_target`` from a :class:`PoseNet` output for the pair (source, target) in time order.

    The network gives ``T_later_earlier``; for a source after the target that is ``T_source_target``,
    for a source before it, its inverse.
    """
    return pose_vec_to_matrix(axis_angle, translation, invert=source_is_earlier)
