"""The day→night domain adapter A of chapter 3 (fig:ch3_architecture) and its loss (eq:adpt_eq).

Architecture, as the thesis describes it: an encoder–decoder with skip connections; ReLU
activations; max pooling to downsample; transposed convolutions to upsample; ResNet blocks at
the lowest resolution that remap the night representation into one that suits the frozen model
M. Not specified by the thesis, and chosen here: two 3×3 convolutions per level, widths
doubling per level, batch norm, skip connections by concatenation (U-Net style), and a
*residual output* ``A(x) = x + head(features)`` whose last layer starts at zero, so an
untrained adapter is the identity and training starts from "M without adaptation".

Upsampling (``upsample``), measured in ``benchmarks/ch3_adapter_upsampling.py``: with a 2×2
transposed convolution of stride 2 (``transposed_k2``) every output pixel of a 2×2 block comes
from one input pixel through its own kernel tap, so nothing ties the four together, and
L_adpt — which only asks M's *prediction* to match — never asks them to agree: the adapted
images carry a strong period-2 checkerboard. ``transposed_k4`` (kernel 4, stride 2, padding 1)
overlaps the taps evenly, but each pixel of a block still sums its own pair of taps, so a
random initialisation paints a grid on a constant map too; ``resize_conv`` upsamples bilinearly
and then convolves (3×3), which cannot produce a fixed period-2 pattern from a smooth map
(Odena et al. 2016, "Deconvolution and checkerboard artifacts").

Input and output: RGB in [0, 1] (the output is not clamped: M normalises it like any image).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _double_conv(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                         nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class _ResBlock(nn.Module):
    def __init__(self, ch: int):
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(ch, ch, 3, padding=1, bias=False), nn.BatchNorm2d(ch),
                                  nn.ReLU(inplace=True),
                                  nn.Conv2d(ch, ch, 3, padding=1, bias=False), nn.BatchNorm2d(ch))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.body(x))


UPSAMPLERS = ("transposed_k2", "transposed_k4", "resize_conv")


def upsampler(kind: str, cin: int, cout: int) -> nn.Module:
    """×2 upsampling from ``cin`` to ``cout`` channels (see the module docstring for the kinds)."""
    if kind == "transposed_k2":
        return nn.ConvTranspose2d(cin, cout, 2, stride=2)
    if kind == "transposed_k4":
        return nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1)
    if kind == "resize_conv":
        return nn.Sequential(nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                             nn.Conv2d(cin, cout, 3, padding=1))
    raise ValueError(f"unknown adapter upsampling {kind!r}; choose one of {', '.join(UPSAMPLERS)}")


class Adapter(nn.Module):
    """Encoder–decoder adapter: ``levels`` max-pool steps, ``n_blocks`` ResNet blocks at the bottom.

    ``(B, 3, H, W) → (B, 3, H, W)``; ``H`` and ``W`` must be multiples of ``2 ** levels``.
    """

    def __init__(self, channels: int = 3, width: int = 32, levels: int = 3, n_blocks: int = 3,
                 upsample: str = "transposed_k2"):
        super().__init__()
        if levels < 1:
            raise ValueError("the adapter needs at least one level")
        widths = [width * 2**i for i in range(levels + 1)]
        self.levels = levels
        self.enc = nn.ModuleList([_double_conv(channels, widths[0])] +
                                 [_double_conv(widths[i], widths[i + 1]) for i in range(levels)])
        self.bottleneck = nn.Sequential(*[_ResBlock(widths[-1]) for _ in range(n_blocks)])
        self.up = nn.ModuleList([upsampler(upsample, widths[i + 1], widths[i]) for i in reversed(range(levels))])
        self.dec = nn.ModuleList([_double_conv(2 * widths[i], widths[i]) for i in reversed(range(levels))])
        self.head = nn.Conv2d(widths[0], channels, 1)
        nn.init.zeros_(self.head.weight)  # identity at initialisation (residual output)
        nn.init.zeros_(self.head.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        if h % 2**self.levels or w % 2**self.levels:
            raise ValueError(f"adapter input {h}x{w} is not a multiple of {2 ** self.levels}")
        skips = []
        f = x
        for i, block in enumerate(self.enc):
            f = block(f if i == 0 else F.max_pool2d(f, 2))
            skips.append(f)
        f = self.bottleneck(skips.pop())
        for up, dec in zip(self.up, self.dec):
            f = dec(torch.cat([up(f), skips.pop()], dim=1))
        return x + self.head(f)


def adapter_loss(adapted_logits: torch.Tensor, day_logits: torch.Tensor, target: str = "probabilities") -> torch.Tensor:
    """Thesis eq:adpt_eq: ``L_adpt = Σ_i |M(A(I_night^i)) − S_mask^i|`` with ``S_mask^i = M(I_day^i)``.

    ``adapted_logits`` = M(A(G_day→night(I_day))), ``day_logits`` = M(I_day), both ``(B, C, H, W)``
    logits of the frozen M; the target side carries no gradient. The thesis leaves open what
    "M(·)" is in the difference; ``target`` chooses:

    * ``probabilities`` (default): both sides are M's softmax class probabilities, L1 summed over
      classes (= twice the total-variation distance of the two per-pixel distributions);
    * ``labels``: S_mask is M's day *label map* as one-hot vectors, so the per-pixel term is
      ``2 (1 − p_label)``.

    The sum over images and pixels is taken as a mean (a constant factor, which only rescales
    the learning rate), so the value does not depend on batch size or resolution.
    """
    p = adapted_logits.softmax(dim=1)
    with torch.no_grad():
        if target == "probabilities":
            s = day_logits.softmax(dim=1)
        elif target == "labels":
            s = F.one_hot(day_logits.argmax(dim=1), day_logits.shape[1]).permute(0, 3, 1, 2).to(p.dtype)
        else:
            raise ValueError(f"unknown adapter target {target!r}; choose probabilities or labels")
    return (p - s).abs().sum(dim=1).mean()
