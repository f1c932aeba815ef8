"""DeepLabV3+ (Chen et al. 2018, "Encoder-decoder with atrous separable convolution"): the
chapter-3 segmentation model M, trained on day images and then frozen.

Encoder: any timm backbone with ``features_only`` and ``output_stride`` (a ResNet here, from
scratch: nothing is downloaded), run at output stride 16 (the last stage dilated). ASPP on the
stride-16 features: a 1×1 branch, one 3×3 atrous branch per rate, and image-level pooling,
concatenated and projected. Decoder: the stride-4 features reduced by a 1×1 convolution,
concatenated with the 4× upsampled ASPP output, two 3×3 convolutions, a 1×1 classifier, and
bilinear upsampling to the input size. The paper's values are ``aspp_channels=256``,
``low_level_channels=48``, ``decoder_channels=256``, rates (6, 12, 18) at stride 16; the
presets scale them with the input size. (Plain rather than depthwise-separable convolutions.)

Input: RGB in [0, 1], ``(B, 3, H, W)``; output: class logits ``(B, classes, H, W)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import timm
import torch
import torch.nn.functional as F
from torch import nn

# Fixed input normalisation (ImageNet statistics, a convention: no pretrained weights are used).
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


def _cbr(cin: int, cout: int, k: int = 1, dilation: int = 1) -> nn.Sequential:
    pad = dilation * (k - 1) // 2
    return nn.Sequential(nn.Conv2d(cin, cout, k, padding=pad, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ASPP(nn.Module):
    """Atrous spatial pyramid pooling (DeepLabV3): 1×1, 3×3 at each rate, image pooling → 1×1 projection."""

    def __init__(self, cin: int, cout: int, rates: Sequence[int], dropout: float = 0.1):
        super().__init__()
        self.branches = nn.ModuleList([_cbr(cin, cout, 1)] + [_cbr(cin, cout, 3, r) for r in rates])
        self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(cin, cout, 1, bias=False), nn.ReLU(inplace=True))
        self.project = nn.Sequential(_cbr(cout * (len(rates) + 2), cout, 1), nn.Dropout(dropout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feats = [b(x) for b in self.branches]
        feats.append(self.pool(x).expand(-1, -1, *x.shape[-2:]))
        return self.project(torch.cat(feats, dim=1))


class DeepLabV3Plus(nn.Module):
    """DeepLabV3+ with a timm encoder trained from scratch; see the module docstring."""

    def __init__(self, num_classes: int, *, encoder: str = "resnet18", encoder_width: int = 0,
                 aspp_channels: int = 256, aspp_rates: Sequence[int] = (6, 12, 18), low_level_channels: int = 48,
                 decoder_channels: int = 256, output_stride: int = 16):
        super().__init__()
        kwargs = {}
        if encoder_width:  # a narrower ResNet: stage widths w, 2w, 4w, 8w (timm ResNet only)
            if not encoder.startswith("resnet"):
                raise ValueError(f"encoder_width applies to timm ResNets only, not {encoder!r}")
            w = encoder_width
            kwargs = dict(channels=(w, 2 * w, 4 * w, 8 * w), stem_width=w)
        self.encoder = timm.create_model(encoder, pretrained=False, features_only=True, out_indices=(1, 4),
                                         output_stride=output_stride, **kwargs)
        low_ch, high_ch = self.encoder.feature_info.channels()
        if self.encoder.feature_info.reduction()[0] != 4:
            raise ValueError(f"{encoder}: its first feature level is not at stride 4")
        self.aspp = ASPP(high_ch, aspp_channels, aspp_rates)
        self.low_level = _cbr(low_ch, low_level_channels, 1)
        self.decoder = nn.Sequential(_cbr(aspp_channels + low_level_channels, decoder_channels, 3),
                                     _cbr(decoder_channels, decoder_channels, 3))
        self.classifier = nn.Conv2d(decoder_channels, num_classes, 1)
        self.register_buffer("mean", torch.tensor(MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(STD).view(1, 3, 1, 1), persistent=False)
        self.num_classes = num_classes

    def forward(self, images01: torch.Tensor) -> torch.Tensor:
        size = images01.shape[-2:]
        low, high = self.encoder((images01 - self.mean) / self.std)
        x = F.interpolate(self.aspp(high), size=low.shape[-2:], mode="bilinear", align_corners=False)
        x = self.decoder(torch.cat([x, self.low_level(low)], dim=1))
        return F.interpolate(self.classifier(x), size=size, mode="bilinear", align_corners=False)


def freeze(model: nn.Module) -> nn.Module:
    """Eval mode (batch-norm statistics fixed) and no parameter gradients; gradients still flow
    *through* the model to its input, as the adapter's training needs."""
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model
