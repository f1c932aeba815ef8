"""Backbone + bidirectional feature pyramid giving P4, P8, P16, P32 (thesis ch4 "Architecture").

The thesis's model is EfficientPS: an EfficientNet backbone and a BiFPN (Tan et al. 2020), whose
pyramid levels ``P_4, P_8, P_16, P_32`` (named by their stride) feed every head. Here:

- :class:`FeaturePyramid` = a timm ``features_only`` backbone (:class:`~depthcast.models.encoders.Encoder`,
  so local weight files load the same way) + :class:`BiFPN`;
- :class:`BiFPN` = lateral 1x1 projections to ``channels``, then ``repeats`` BiFPN layers, each a
  top-down pass (coarse to fine) followed by a bottom-up pass (fine to coarse), with EfficientDet's
  fast normalised fusion ``O = sum_i w_i I_i / (eps + sum_j w_j)``, ``w_i = relu(w_i')``, and
  depthwise-separable 3x3 convolutions.

GroupNorm instead of EfficientDet's BatchNorm: the thesis trains with batch 2 and the tests are
batch-size agnostic, both of which BatchNorm handles badly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from depthcast.models.encoders import Encoder

PYRAMID_STRIDES = (4, 8, 16, 32)


@dataclass(frozen=True)
class FPNOptions:
    """Backbone and pyramid of the chapter-4 model (cpu: resnet18 / 64 ch; paper: efficientnet_b5 or b6 / 256 ch)."""

    backbone: str = "resnet18"          # any timm model with features_only and strides 4..32
    weights: str | None = None          # local weights file of the backbone (nothing is downloaded)
    channels: int = 64                  # pyramid width (thesis 256)
    repeats: int = 1                    # stacked BiFPN layers (EfficientDet-D0: 3)
    in_chans: int = 3


def _groups(channels: int) -> int:
    for g in (8, 4, 2):
        if channels % g == 0:
            return g
    return 1


class SeparableConv(nn.Module):
    """Depthwise 3x3 + pointwise 1x1 + GroupNorm (+ SiLU): EfficientDet's BiFPN convolution."""

    def __init__(self, channels: int, activation: bool = True):
        super().__init__()
        self.depthwise = nn.Conv2d(channels, channels, 3, padding=1, groups=channels, bias=False)
        self.pointwise = nn.Conv2d(channels, channels, 1, bias=False)
        self.norm = nn.GroupNorm(_groups(channels), channels)
        self.act = nn.SiLU(inplace=True) if activation else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.norm(self.pointwise(self.depthwise(x))))


class _Fuse(nn.Module):
    """Fast normalised fusion of ``n`` same-shape maps, then a separable conv."""

    def __init__(self, n: int, channels: int, eps: float = 1e-4):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(n))
        self.eps = eps
        self.conv = SeparableConv(channels)

    def forward(self, inputs: Sequence[torch.Tensor]) -> torch.Tensor:
        w = F.relu(self.weight)
        w = w / (w.sum() + self.eps)
        return self.conv(sum(wi * x for wi, x in zip(w, inputs)))


def _resize_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Nearest resize to ``ref``'s spatial size (odd sizes: x2 up / down is not always exact)."""
    return x if x.shape[-2:] == ref.shape[-2:] else F.interpolate(x, size=ref.shape[-2:], mode="nearest")


class BiFPNLayer(nn.Module):
    """One top-down + bottom-up pass over ``L`` levels of ``channels`` each (finest first)."""

    def __init__(self, channels: int, levels: int = 4):
        super().__init__()
        self.levels = levels
        # top-down: level i (from L-2 down to 0) fuses its input and the upsampled coarser level
        self.td = nn.ModuleList(_Fuse(2, channels) for _ in range(levels - 1))
        # bottom-up: level i (1..L-1) fuses input, top-down node (not for the coarsest) and the
        # downsampled finer output
        self.bu = nn.ModuleList(_Fuse(3 if i < levels - 1 else 2, channels) for i in range(1, levels))

    def forward(self, feats: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        L = self.levels
        td: list[torch.Tensor] = [None] * L  # type: ignore[list-item]
        td[L - 1] = feats[L - 1]
        for i in range(L - 2, -1, -1):
            up = F.interpolate(td[i + 1], size=feats[i].shape[-2:], mode="nearest")
            td[i] = self.td[i]([feats[i], up])
        out = [td[0]]
        for i in range(1, L):
            down = _resize_to(F.max_pool2d(out[i - 1], 3, stride=2, padding=1), feats[i])
            parts = [feats[i], td[i], down] if i < L - 1 else [feats[i], down]
            out.append(self.bu[i - 1](parts))
        return out


class BiFPN(nn.Module):
    """Lateral projections of backbone features ``C_4..C_32`` to ``channels``, then ``repeats`` BiFPN layers.

    ``forward(feats)`` with ``feats[i]`` ``(B, in_channels[i], H / s_i, W / s_i)`` returns the list
    ``[P4, P8, P16, P32]`` of ``(B, channels, H / s_i, W / s_i)``.
    """

    def __init__(self, in_channels: Sequence[int], channels: int, repeats: int = 1):
        super().__init__()
        self.lateral = nn.ModuleList(
            nn.Sequential(nn.Conv2d(c, channels, 1, bias=False), nn.GroupNorm(_groups(channels), channels))
            for c in in_channels)
        self.layers = nn.ModuleList(BiFPNLayer(channels, len(in_channels)) for _ in range(repeats))

    def forward(self, feats: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        x = [lat(f) for lat, f in zip(self.lateral, feats)]
        for layer in self.layers:
            x = layer(x)
        return x


class FeaturePyramid(nn.Module):
    """timm backbone + :class:`BiFPN`: images ``(B, 3, H, W)`` in [0, 1] -> ``(stem, [P4, P8, P16, P32])``.

    ``stem`` is the backbone's stride-2 feature ``(B, stem_channels, H/2, W/2)`` (the finest skip of
    the depth decoder); the pyramid levels have ``channels`` channels each. ``H`` and ``W`` should be
    multiples of 32 (any size works; odd sizes are resized between levels).
    """

    def __init__(self, options: FPNOptions = FPNOptions()):
        super().__init__()
        self.options = options
        self.backbone = Encoder(options.backbone, in_chans=options.in_chans,
                                weights=Path(options.weights) if options.weights else None)
        red = self.backbone.reductions
        missing = [s for s in (2, *PYRAMID_STRIDES) if s not in red]
        if missing:
            raise ValueError(f"backbone {options.backbone!r} has feature strides {red}; strides {missing} are missing")
        # the last feature of each stride (timm may give several per stride for some models)
        self._index = {s: max(i for i, r in enumerate(red) if r == s) for s in (2, *PYRAMID_STRIDES)}
        self.stem_channels = self.backbone.channels[self._index[2]]
        self.fpn = BiFPN([self.backbone.channels[self._index[s]] for s in PYRAMID_STRIDES], options.channels,
                         options.repeats)
        self.channels = options.channels
        self.strides = PYRAMID_STRIDES

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        feats = self.backbone(images)
        pyramid = self.fpn([feats[self._index[s]] for s in PYRAMID_STRIDES])
        return feats[self._index[2]], pyramid


def level_index(stride: int) -> int:
    """Index of ``P_stride`` in the pyramid list (4 -> 0, ..., 32 -> 3)."""
    if stride not in PYRAMID_STRIDES:
        raise ValueError(f"pyramid level must be one of {PYRAMID_STRIDES}, got {stride}")
    return PYRAMID_STRIDES.index(stride)
