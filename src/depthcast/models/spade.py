"""Label→image networks beyond pix2pix, for tab:high_resolution (thesis ch3).

* :class:`SpadeGenerator` — SPADE (Park et al. 2019): the generator starts from the label map
  downsampled to ``H / 2**n_up`` (no VAE encoder), and every residual block normalises its
  activations with parameter-free batch norm, then modulates them with a per-pixel scale and
  shift predicted from the label map (spatially-adaptive normalisation, :class:`Spade`).
* :class:`FpseDiscriminator` — CC-FPSE's feature-pyramid semantics-embedding discriminator
  (Liu et al. 2019): a bottom-up/top-down feature pyramid on the image; at each of its scales a
  patch score plus the *semantic embedding* term ``Σ_c f(y)_c · e(x)_c`` (the projection of the
  image features on an embedding of the label map at that scale). It returns
  :class:`depthcast.models.pix2pix.DOut` like the other conditional discriminators.

Simplifications (cpu sizes, written from the papers): no spectral norm, no perceptual (VGG)
loss (no ImageNet weights offline); CC-FPSE's generator (conditional convolutions predicted
from the label map) is replaced by the SPADE generator, so the "CC-FPSE-style" model is SPADE's
generator with CC-FPSE's discriminator.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from depthcast.models.gan import init_weights
from depthcast.models.pix2pix import DOut


class Spade(nn.Module):
    """``BN(h) · (1 + γ(x)) + β(x)`` with γ, β convolutions of the label map resized to ``h``."""

    def __init__(self, channels: int, label_channels: int, hidden: int = 32):
        super().__init__()
        self.norm = nn.BatchNorm2d(channels, affine=False)
        self.shared = nn.Sequential(nn.Conv2d(label_channels, hidden, 3, padding=1), nn.ReLU(True))
        self.gamma = nn.Conv2d(hidden, channels, 3, padding=1)
        self.beta = nn.Conv2d(hidden, channels, 3, padding=1)

    def forward(self, h: torch.Tensor, seg: torch.Tensor) -> torch.Tensor:
        seg = F.interpolate(seg, size=h.shape[-2:], mode="nearest")
        a = self.shared(seg)
        return self.norm(h) * (1 + self.gamma(a)) + self.beta(a)


class SpadeResBlock(nn.Module):
    def __init__(self, cin: int, cout: int, label_channels: int, hidden: int = 32):
        super().__init__()
        mid = min(cin, cout)
        self.n0, self.c0 = Spade(cin, label_channels, hidden), nn.Conv2d(cin, mid, 3, padding=1)
        self.n1, self.c1 = Spade(mid, label_channels, hidden), nn.Conv2d(mid, cout, 3, padding=1)
        if cin != cout:
            self.ns, self.cs = Spade(cin, label_channels, hidden), nn.Conv2d(cin, cout, 1, bias=False)

    def forward(self, h: torch.Tensor, seg: torch.Tensor) -> torch.Tensor:
        s = self.cs(self.ns(h, seg)) if hasattr(self, "cs") else h
        d = self.c0(F.leaky_relu(self.n0(h, seg), 0.2))
        d = self.c1(F.leaky_relu(self.n1(d, seg), 0.2))
        return s + d


class SpadeGenerator(nn.Module):
    """SPADE generator: ``(B, label_channels, H, W)`` one-hot labels → ``(B, 3, H, W)`` in [-1, 1].

    Starts at ``H / 2**n_up`` with ``nf * 2**(n_up-1)``-ish channels (capped at ``8 nf``) and
    halves them at each of the ``n_up`` upsamplings.
    """

    def __init__(self, label_channels: int, out_channels: int = 3, nf: int = 64, n_up: int = 4, hidden: int = 32):
        super().__init__()
        self.n_up = n_up
        chans = [min(nf * 2**(n_up - i), nf * 8) for i in range(n_up + 1)]
        self.head = nn.Conv2d(label_channels, chans[0], 3, padding=1)
        self.blocks = nn.ModuleList([SpadeResBlock(chans[0], chans[0], label_channels, hidden)] +
                                    [SpadeResBlock(chans[i], chans[i + 1], label_channels, hidden)
                                     for i in range(n_up)])
        self.out = nn.Conv2d(chans[-1], out_channels, 3, padding=1)
        init_weights(self)

    def forward(self, seg: torch.Tensor) -> torch.Tensor:
        h, w = seg.shape[-2:]
        s = 2**self.n_up
        if h % s or w % s:
            raise ValueError(f"SPADE input {h}x{w} is not a multiple of {s}")
        x = self.head(F.interpolate(seg, size=(h // s, w // s), mode="nearest"))
        x = self.blocks[0](x, seg)
        for block in self.blocks[1:]:
            x = block(F.interpolate(x, scale_factor=2, mode="nearest"), seg)
        return torch.tanh(self.out(F.leaky_relu(x, 0.2)))


class FpseDiscriminator(nn.Module):
    """CC-FPSE's discriminator D(x, y): x the one-hot label map, y the image.

    Bottom-up: four stride-2 convolutions on y (plus x concatenated at the input, as CC-FPSE's
    code does); top-down: lateral 1×1 convolutions added to the upsampled coarser level; outputs
    at the three finest pyramid levels: ``score_k = conv(f_k) + Σ_c f_k,c · e_k(x)_c``.
    """

    def __init__(self, label_channels: int, image_channels: int = 3, ndf: int = 64, levels: int = 3):
        super().__init__()
        self.levels = levels
        chans = [ndf * min(2**i, 8) for i in range(levels + 1)]
        self.bottom_up = nn.ModuleList()
        prev = image_channels + label_channels
        for c in chans:
            self.bottom_up.append(nn.Sequential(nn.Conv2d(prev, c, 4, stride=2, padding=1),
                                                nn.InstanceNorm2d(c), nn.LeakyReLU(0.2, True)))
            prev = c
        width = chans[1]
        self.lateral = nn.ModuleList(nn.Conv2d(c, width, 1) for c in chans)
        self.smooth = nn.ModuleList(nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.LeakyReLU(0.2, True))
                                    for _ in range(levels))
        self.score = nn.ModuleList(nn.Conv2d(width, 1, 1) for _ in range(levels))
        self.embed = nn.ModuleList(nn.Conv2d(label_channels, width, 1, bias=False) for _ in range(levels))
        init_weights(self)

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> DOut:
        feats, h = [], torch.cat([y, x], dim=1)
        for layer in self.bottom_up:
            h = layer(h)
            feats.append(h)
        top = self.lateral[-1](feats[-1])
        pyramid = []
        for k in range(len(feats) - 2, -1, -1):  # coarse to fine
            top = F.interpolate(top, size=feats[k].shape[-2:], mode="nearest") + self.lateral[k](feats[k])
            pyramid.append(top)
        pyramid = pyramid[::-1][: self.levels]     # the finest `levels` levels, fine first
        scores, out_feats = [], []
        for k, p in enumerate(pyramid):
            f = self.smooth[k](p)
            seg = F.interpolate(x, size=f.shape[-2:], mode="bilinear", align_corners=False)
            scores.append(self.score[k](f) + (f * self.embed[k](seg)).sum(1, keepdim=True))
            out_feats.append([f])
        return DOut(scores, out_feats)
