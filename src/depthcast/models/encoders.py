"""Image encoders from timm, by name: trained from scratch by default, or from a local weights file.

Nothing is ever downloaded: ``weights`` is either None (random initialisation) or the path of a
file the user names (a timm/torchvision state dict as ``.safetensors``, ``.pth`` or ``.bin``).
"""

from __future__ import annotations

from pathlib import Path

import timm
import torch
from torch import nn

from depthcast.errors import UserError

# The input normalisation of the self-supervised depth literature (monodepth2): (x - 0.45) / 0.225.
INPUT_MEAN = 0.45
INPUT_STD = 0.225


class EncoderError(UserError, ValueError):
    pass


class Encoder(nn.Module):
    """``timm.create_model(name, features_only=True)``: images ``(B, C, H, W)`` in [0, 1] -> feature list.

    ``channels[i]`` and ``reductions[i]`` describe output ``i`` (strides 2, 4, 8, 16, 32 for a
    ResNet). ``in_chans`` is 6 for a pose network fed a frame pair.
    """

    def __init__(self, name: str, in_chans: int = 3, weights: str | Path | None = None):
        super().__init__()
        if name not in timm.list_models():
            raise EncoderError(f"encoder {name!r} is not a timm model (see timm.list_models())")
        kwargs = dict(features_only=True, in_chans=in_chans)
        if weights is None:
            self.net = timm.create_model(name, pretrained=False, **kwargs)
        else:
            path = Path(weights)
            if not path.is_file():
                raise EncoderError(f"encoder weights {path} not found (weights are only read from local files)")
            # timm loads the file (adapting the first conv to in_chans) and never goes online.
            self.net = timm.create_model(name, pretrained=True, pretrained_cfg_overlay=dict(file=str(path)), **kwargs)
        self.channels = tuple(self.net.feature_info.channels())
        self.reductions = tuple(self.net.feature_info.reduction())

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        return self.net((x - INPUT_MEAN) / INPUT_STD)
