"""Multi-scale depth decoder with sigmoid outputs, and their mapping to depth (thesis ch4 "Depth branch")."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn


def sigmoid_to_depth(sigma: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """``D = 1 / (a sigma + b)`` with ``a, b`` such that ``D`` spans ``[min_depth, max_depth]`` (thesis ch4/ch6).

    ``b = 1 / max_depth`` (sigma = 0 -> far) and ``a = 1 / min_depth - 1 / max_depth`` (sigma = 1 -> near);
    ``a sigma + b`` is the (scaled) disparity.
    """
    a = 1.0 / min_depth - 1.0 / max_depth
    b = 1.0 / max_depth
    return 1.0 / (a * sigma + b)


class _Conv3x3(nn.Module):
    """Reflection-padded 3x3 convolution, optionally followed by ELU (monodepth2's decoder block)."""

    def __init__(self, c_in: int, c_out: int, activation: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3, padding=1, padding_mode="reflect")
        self.act = nn.ELU(inplace=True) if activation else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv(x))


class DepthDecoder(nn.Module):
    """U-Net decoder over encoder features, a sigmoid head at each of ``scales`` levels.

    Driven by the encoder's ``reductions`` (its strides, e.g. 2, 4, 8, 16, 32 for a ResNet, 4, 8,
    16, 32 for a Swin transformer): the deepest feature, at stride ``R = 2^n``, enters; ``n``
    levels follow, level ``i`` (``i = n-1 .. 0``) at stride ``2^i``: conv, x2 nearest upsampling,
    concatenation with the encoder feature of that stride *if the encoder has one* (a Swin has
    none at strides 2 and 1), conv. ``channels`` has one entry per level (``n``).
    ``reductions`` defaults to ``2, 4, .., 2^len(encoder_channels)`` (a ResNet's).

    ``forward(features)`` returns a list of ``(B, 1, H / 2^s, W / 2^s)`` sigmoid maps, full
    resolution (s = 0) first.

    ``initial_sigmoid`` sets every head's bias so that the untrained network outputs about that
    value (None: PyTorch's default initialisation, outputs about 0.5). It was meant to move the
    depth floor (D = 1 / (a sigma + b) >= min_depth) away from the scene: a monocular model's
    scale is free, and ours settles at ~1/70 of metres, which puts min_depth 0.1 at ~7 m.
    Measured (benchmarks/ch4_convergence.py): the scale follows the pose network's small initial
    translations, not the heads' start (0.1 gave ~70, the default ~74) and AbsRel did not change;
    the option stays for that study's rows.
    """

    def __init__(self, encoder_channels: Sequence[int], channels: Sequence[int] = (16, 32, 64, 128, 256),
                 scales: int = 4, reductions: Sequence[int] | None = None, initial_sigmoid: float | None = None):
        super().__init__()
        if reductions is None:
            reductions = tuple(2 ** (i + 1) for i in range(len(encoder_channels)))
        reductions = tuple(int(r) for r in reductions)
        if len(reductions) != len(encoder_channels):
            raise ValueError(f"{len(encoder_channels)} encoder features but {len(reductions)} reductions")
        if any(r <= 0 or r & (r - 1) for r in reductions) or list(reductions) != sorted(set(reductions)):
            raise ValueError(f"encoder reductions must be increasing powers of two, got {reductions}")
        n = reductions[-1].bit_length() - 1      # levels from the deepest stride down to 1
        if len(channels) != n:
            raise ValueError(f"the encoder's deepest stride {reductions[-1]} needs {n} decoder levels, "
                             f"got {len(channels)} decoder channels")
        if not 1 <= scales <= n:
            raise ValueError(f"scales must be in [1, {n}], got {scales}")
        self.scales = scales
        # stride 2^i -> index of the encoder feature concatenated at decoder level i (the deepest enters)
        self.skip_index = {r.bit_length() - 1: k for k, r in enumerate(reductions[:-1])}
        self.up_in = nn.ModuleList()
        self.up_out = nn.ModuleList()
        c_prev = encoder_channels[-1]
        for i in reversed(range(n)):
            self.up_in.append(_Conv3x3(c_prev, channels[i]))
            skip = encoder_channels[self.skip_index[i]] if i in self.skip_index else 0
            self.up_out.append(_Conv3x3(channels[i] + skip, channels[i]))
            c_prev = channels[i]
        self.heads = nn.ModuleList(_Conv3x3(channels[s], 1, activation=False) for s in range(scales))
        if initial_sigmoid is not None:
            if not 0 < initial_sigmoid < 1:
                raise ValueError(f"initial_sigmoid must be in (0, 1), got {initial_sigmoid}")
            for head in self.heads:
                nn.init.constant_(head.conv.bias, math.log(initial_sigmoid / (1 - initial_sigmoid)))

    def forward(self, features: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        n = len(self.up_in)
        x = features[-1]
        outputs: list[torch.Tensor | None] = [None] * self.scales
        for level, (conv_in, conv_out) in enumerate(zip(self.up_in, self.up_out)):
            i = n - 1 - level  # decoder level i works at stride 2**i
            x = F.interpolate(conv_in(x), scale_factor=2, mode="nearest")
            if i in self.skip_index:
                x = torch.cat([x, features[self.skip_index[i]]], dim=1)
            x = conv_out(x)
            if i < self.scales:
                outputs[i] = torch.sigmoid(self.heads[i](x))
        return outputs
