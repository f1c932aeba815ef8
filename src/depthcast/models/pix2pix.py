"""pix2pix networks for the a contrario experiments (thesis ch3; Isola et al. 2017), and the
conditional-discriminator interface every chapter-3 cGAN shares.

* :class:`UnetGenerator` — U-Net with skips (encoder C64-C128-C256-C512-..., decoder with
  dropout 0.5 on the three innermost non-bottleneck levels, as pix2pix's ``unet_256``), output
  ``tanh`` (images), ``relu`` (depth) or ``none`` (logits; the caller applies the softmax over
  classes for image→label).
* :func:`depth_resnet_generator` — the ResNet generator of :mod:`depthcast.models.gan`
  (``n_blocks=9`` in the thesis) with batch norm and dropout, 1 output channel and a ReLU
  instead of the tanh (thesis appendix, "Reproducibility").
* Conditional discriminators take ``(x, y)`` and return :class:`DOut`: one score map per scale
  and the intermediate features of each scale (for pix2pixHD's feature matching).
  :class:`ConditionalPatchD` is the 70×70 PatchGAN (``n_layers=3``) on ``cat(x, y)``;
  :class:`MultiscalePatchD` is pix2pixHD's multi-scale version (the same D on 1×, ½×, ¼×).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from depthcast.models.gan import Norm, PatchDiscriminator, ResnetGenerator, init_weights, norm_layer

Activation = Literal["tanh", "relu", "none"]


class DOut(NamedTuple):
    scores: list[torch.Tensor]            # one raw score map per scale
    features: list[list[torch.Tensor]]    # per scale: the activations before the last layer


def _activation(kind: Activation) -> nn.Module:
    if kind == "tanh":
        return nn.Tanh()
    if kind == "relu":
        return nn.ReLU()
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown output activation {kind!r}; choose tanh, relu or none")


class UnetGenerator(nn.Module):
    """pix2pix's U-Net: ``num_downs`` stride-2 4×4 convolutions down, as many up, with skips.

    Input sides must be multiples of ``2 ** num_downs`` (``num_downs=8`` for 256², the thesis's
    U-Net256). Encoder: conv (no norm on the first) + LeakyReLU 0.2; decoder: ReLU + transposed
    conv + norm (+ dropout on the three levels above the bottleneck).
    """

    def __init__(self, in_channels: int, out_channels: int, ngf: int = 64, num_downs: int = 8,
                 norm: Norm = "batch", dropout: float = 0.5, activation: Activation = "tanh"):
        super().__init__()
        if num_downs < 2:
            raise ValueError("num_downs must be at least 2")
        self.stride = 2**num_downs
        bias = norm != "batch"
        chans = [min(ngf * 2**i, ngf * 8) for i in range(num_downs)]
        self.down = nn.ModuleList()
        prev = in_channels
        for i, c in enumerate(chans):
            layers: list[nn.Module] = [] if i == 0 else [nn.LeakyReLU(0.2, True)]
            layers.append(nn.Conv2d(prev, c, 4, stride=2, padding=1, bias=bias or i == 0 or i == num_downs - 1))
            if 0 < i < num_downs - 1:
                layers.append(norm_layer(norm, c))
            self.down.append(nn.Sequential(*layers))
            prev = c
        self.up = nn.ModuleList()
        for j in range(num_downs - 1, 0, -1):     # decoder level j produces the skip size of encoder level j-1
            cin = chans[j] if j == num_downs - 1 else chans[j] * 2
            cout = chans[j - 1]
            layers = [nn.ReLU(True), nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1, bias=bias),
                      norm_layer(norm, cout)]
            if dropout > 0 and num_downs - 1 - j in (1, 2, 3):
                layers.append(nn.Dropout(dropout))
            self.up.append(nn.Sequential(*layers))
        self.out = nn.Sequential(nn.ReLU(True), nn.ConvTranspose2d(chans[0] * 2, out_channels, 4, stride=2, padding=1),
                                 _activation(activation))
        init_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        if h % self.stride or w % self.stride:
            raise ValueError(f"U-Net input {h}x{w} is not a multiple of {self.stride}")
        skips = []
        for layer in self.down:
            x = layer(x)
            skips.append(x)
        x = skips.pop()
        for layer in self.up:
            x = torch.cat([layer(x), skips.pop()], dim=1)
        return self.out(x)


def depth_resnet_generator(in_channels: int = 3, ngf: int = 64, n_blocks: int = 9, dropout: float = 0.5,
                           norm: Norm = "batch") -> ResnetGenerator:
    """The thesis's depth generator: ResNet-``n_blocks``, 1 channel, ReLU output (depth ≥ 0)."""
    g = ResnetGenerator(in_channels, 1, ngf, n_blocks, norm=norm, dropout=dropout)
    if not isinstance(g.net[-1], nn.Tanh):
        raise RuntimeError("ResnetGenerator no longer ends with a tanh")
    g.net[-1] = nn.ReLU()
    return g


def _run_with_features(net: nn.Sequential, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Output of ``net`` and the activations after each of its LeakyReLUs."""
    feats = []
    for layer in net:
        x = layer(x)
        if isinstance(layer, nn.LeakyReLU):
            feats.append(x)
    return x, feats


class ConditionalPatchD(nn.Module):
    """PatchGAN on ``cat(x, y)`` (70×70 patches for ``n_layers=3``): D(x, y) of eq:discriminator."""

    def __init__(self, x_channels: int, y_channels: int, ndf: int = 64, n_layers: int = 3, norm: Norm = "instance"):
        super().__init__()
        self.d = PatchDiscriminator(x_channels + y_channels, ndf, n_layers, norm=norm)

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> DOut:
        score, feats = _run_with_features(self.d.net, torch.cat([x, y], dim=1))
        return DOut([score], [feats])


def downsample(x: torch.Tensor) -> torch.Tensor:
    """pix2pixHD's scale step: 3×3 average pooling, stride 2, padding not counted."""
    return F.avg_pool2d(x, 3, stride=2, padding=1, count_include_pad=False)


class MultiscalePatchD(nn.Module):
    """pix2pixHD's multi-scale discriminator: ``num_d`` PatchGANs on the pair at 1×, ½×, ¼× ..."""

    def __init__(self, x_channels: int, y_channels: int, ndf: int = 64, n_layers: int = 3, num_d: int = 2,
                 norm: Norm = "instance"):
        super().__init__()
        self.ds = nn.ModuleList(PatchDiscriminator(x_channels + y_channels, ndf, n_layers, norm=norm)
                                for _ in range(num_d))

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> DOut:
        inp = torch.cat([x, y], dim=1)
        scores, feats = [], []
        for k, d in enumerate(self.ds):
            if k:
                inp = downsample(inp)
            s, f = _run_with_features(d.net, inp)
            scores.append(s)
            feats.append(f)
        return DOut(scores, feats)


def feature_matching_loss(fake: DOut, real: DOut) -> torch.Tensor:
    """pix2pixHD's feature-matching term: mean over scales of the summed L1 distances between
    D's intermediate features on ``(x, G(x))`` and on ``(x, y)`` (real features detached)."""
    total = torch.zeros((), device=fake.scores[0].device)
    for ff, fr in zip(fake.features, real.features):
        for a, b in zip(ff, fr):
            total = total + F.l1_loss(a, b.detach())
    return total / max(len(fake.features), 1)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
