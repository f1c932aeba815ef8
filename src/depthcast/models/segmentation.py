"""DeepLabV3+ (Chen et al. 2018, "Encoder-decoder with atrous separable convolution"): the
chapter-3 segmentation model M, trained on day images and then frozen.

The network is ``segmentation_models_pytorch.DeepLabV3Plus`` with a timm encoder (``tu-<name>``)
trained from scratch (``encoder_weights=None``: nothing is downloaded). This module only puts the
project's interface around it: RGB in [0, 1] with a fixed normalisation, the narrow ResNets of the
cpu presets, and the pooled deepest features the chapter's FID uses.

As built by the library: the encoder at output stride 16 (or 8; the last stages dilated); ASPP
on its deepest features (a 1×1 branch, one depthwise-separable 3×3 atrous branch per rate, three
rates, image pooling), projected to ``decoder_channels``; the stride-4 features reduced to 48 channels,
concatenated with the 4× upsampled ASPP output, a separable 3×3 convolution, the classifier, and
4× bilinear upsampling. The paper's values are ``decoder_channels=256`` and rates (6, 12, 18) at
stride 16; the presets scale them with the input size. The library ties the ASPP and decoder
widths (one ``decoder_channels``) and fixes the low-level projection at the paper's 48 channels.
Inputs must be divisible by 16 (the library checks).

Input: ``(B, 3, H, W)``; output: class logits ``(B, classes, H, W)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

# Fixed input normalisation (ImageNet statistics, a convention: no pretrained weights are used).
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
ASPP_DROPOUT = 0.1  # the value this project's own DeepLabV3+ used before the library took over


class DeepLabV3Plus(nn.Module):
    """The library's DeepLabV3+ from scratch behind this project's interface; see the module docstring."""

    def __init__(self, num_classes: int, *, encoder: str = "resnet18", encoder_width: int = 0,
                 aspp_rates: Sequence[int] = (6, 12, 18), decoder_channels: int = 256, output_stride: int = 16):
        super().__init__()
        import segmentation_models_pytorch as smp

        kwargs = {}
        if encoder_width:  # a narrower ResNet: stage widths w, 2w, 4w, 8w (timm ResNet only)
            if not encoder.startswith("resnet"):
                raise ValueError(f"encoder_width applies to timm ResNets only, not {encoder!r}")
            w = encoder_width
            kwargs = dict(channels=(w, 2 * w, 4 * w, 8 * w), stem_width=w)
        self.net = smp.DeepLabV3Plus(f"tu-{encoder}", encoder_weights=None, encoder_output_stride=output_stride,
                                     decoder_channels=decoder_channels, decoder_atrous_rates=tuple(aspp_rates),
                                     decoder_aspp_dropout=ASPP_DROPOUT, classes=num_classes, **kwargs)
        self.register_buffer("mean", torch.tensor(MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(STD).view(1, 3, 1, 1), persistent=False)
        self.num_classes = num_classes

    def forward(self, images01: torch.Tensor) -> torch.Tensor:
        return self.net((images01 - self.mean) / self.std)

    def pooled_features(self, images01: torch.Tensor) -> torch.Tensor:
        """``(B, C)``: the encoder's deepest features averaged over the image."""
        return self.net.encoder((images01 - self.mean) / self.std)[-1].mean(dim=(2, 3))


def freeze(model: nn.Module) -> nn.Module:
    """Eval mode (batch-norm statistics fixed) and no parameter gradients; gradients still flow
    *through* the model to its input, as the adapter's training needs."""
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model
