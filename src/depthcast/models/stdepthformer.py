"""STDepthFormer's networks (thesis ch6 "Architecture", fig:architecture-chapter3): video in, depth sequence out.

The depth network maps the ``k`` context frames ``I_{t-k+1..t}`` to the depth states
``D_t, D_{t+1}, D_{t+3}, D_{t+5}`` in four stages, one class each:

1. **spatial features** — a Swin backbone (:class:`~depthcast.models.encoders.Encoder`, timm)
   shared over the context frames, with gradients through the present frame only
   (:func:`context_features`; thesis: "backpropagation is carried out only on the first frame");
2. **multi-scale spatio-temporal aggregation** — :class:`SpatioTemporalBlock` (fig:spblock), one
   per backbone scale;
3. **the recursive state predictor** ``F_{t+k} = f(F_{t+k-1})`` — :class:`StatePredictor`
   (fig:temporal-block), one per scale, shared by every step (E1: one per step, E2: a Gaussian
   latent, :class:`VariationalStatePredictor`), rolled out by :class:`StateRollout`;
4. **a depth decoder shared by all states** — the kit's :class:`~depthcast.models.depth_decoder.DepthDecoder`
   (Monodepth2's, which the thesis names as the model: 3x3 convolutions with ELU and x2 nearest
   upsampling where its text says transposed convolutions with ReLU) with skips from the
   multi-scale state features.

:class:`TripletPoseNet` is the training-only pose network: the triplet ``(tgt-1, tgt, tgt+1)``
in, ``^{tgt-1}T_{tgt}`` and ``^{tgt+1}T_{tgt}`` out (thesis "The pose network").

Reading of the text where it is silent (each a comment where it is used): the frames' patches are
interleaved along the width, so that every attention window holds the same ``w x w`` patches of
all ``k`` frames (windows of ``w x k w``); "the first feature map" that joins ``F_t`` after the
ST-block, and the one frame the backbone back-propagates through, are the present frame's (our
context order is oldest first, the thesis's code orders frames 0, -1, -2, -3).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from timm.models.swin_transformer import SwinTransformerBlock
from torch import nn

from depthcast.models.encoders import Encoder, EncoderError, read_state_dict
from depthcast.models.forecaster import pose_decoder, pose_from_map


class SwinLayers(nn.Module):
    """``depth`` timm Swin blocks on an NHWC map of fixed ``resolution``, shifted windows every
    other block. ``window``: ``(wh, ww)``; a side longer than the map is clipped to it (timm)."""

    def __init__(self, dim: int, resolution: tuple[int, int], heads: int, depth: int, window: tuple[int, int]):
        super().__init__()
        if dim % heads:
            raise ValueError(f"embedding {dim} is not a multiple of {heads} heads")
        shift = (window[0] // 2, window[1] // 2)
        self.blocks = nn.Sequential(*(
            SwinTransformerBlock(dim, resolution, num_heads=heads, window_size=window,
                                 shift_size=shift if i % 2 else 0)
            for i in range(depth)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(x)


def context_features(backbone: nn.Module, context: torch.Tensor) -> list[torch.Tensor]:
    """Backbone features of every context frame, ``(B, k, C_n, h_n, w_n)`` per scale.

    Stage 1: the backbone is shared over the frames; only the present frame (the last) is
    differentiated, the others run under ``no_grad`` ("calculating the gradient for only one
    context frame is sufficient ... to minimize the memory footprint").
    """
    b, k = context.shape[:2]
    present = backbone(context[:, -1])
    if k == 1:
        return [f[:, None] for f in present]
    with torch.no_grad():
        past = backbone(context[:, :-1].flatten(0, 1))
    return [torch.cat([p.view(b, k - 1, *p.shape[1:]), f[:, None]], dim=1) for p, f in zip(past, present)]


def interleave(frames: torch.Tensor) -> torch.Tensor:
    """``(B, k, C, h, w)`` -> NHWC ``(B, h, w k, C)``, column ``x k + i`` holding frame ``i`` at ``x``."""
    b, k, c, h, w = frames.shape
    return frames.permute(0, 3, 4, 1, 2).reshape(b, h, w * k, c)


def deinterleave(tokens: torch.Tensor, k: int) -> torch.Tensor:
    """Inverse of :func:`interleave`."""
    b, h, wk, c = tokens.shape
    return tokens.view(b, h, wk // k, k, c).permute(0, 3, 4, 1, 2)


class SpatioTemporalBlock(nn.Module):
    """fig:spblock at one scale: ``(B, k, C_n, h, w)`` context features -> ``(B, C_n, h, w)``.

    Each frame's map is projected by a 1x1 conv to ``embed`` channels; the frames' patches form one
    token sequence (interleaved: every window spans all frames); ``depth`` Swin blocks correlate
    them in space and time; the present frame's output is concatenated with the context feature
    ``F_t`` and projected back to ``C_n`` channels.
    """

    def __init__(self, channels: int, frames: int, resolution: tuple[int, int], embed: int, heads: int,
                 depth: int, window: int):
        super().__init__()
        self.frames = frames
        self.embed = nn.Conv2d(channels, embed, 1)
        self.swin = SwinLayers(embed, (resolution[0], resolution[1] * frames), heads, depth, (window, window * frames))
        self.project = nn.Conv2d(embed + channels, channels, 1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        b, k = features.shape[:2]
        if k != self.frames:
            raise ValueError(f"the spatio-temporal block was built for {self.frames} frames, got {k}")
        tokens = self.embed(features.flatten(0, 1)).view(b, k, -1, *features.shape[-2:])
        correlated = deinterleave(self.swin(interleave(tokens)), k)
        return self.project(torch.cat([correlated[:, -1], features[:, -1]], dim=1))


class StatePredictor(nn.Module):
    """fig:temporal-block at one scale, the transition ``F_{t+1} = f(F_t)`` on ``(B, C_n, h, w)``.

    1x1 projection to ``embed``, Swin blocks over patches of size 1, the output concatenated with
    the input (the skip connection) and a linear projection back to ``C_n``.
    """

    def __init__(self, channels: int, resolution: tuple[int, int], embed: int, heads: int, depth: int,
                 window: int):
        super().__init__()
        self.embed = nn.Conv2d(channels, embed, 1)
        self.swin = SwinLayers(embed, resolution, heads, depth, (window, window))
        self.project = nn.Conv2d(self.latent_channels(embed) + channels, channels, 1)   # per-pixel linear

    @staticmethod
    def latent_channels(embed: int) -> int:
        return embed

    def transition(self, x: torch.Tensor) -> torch.Tensor:
        """The Swin output, NCHW (the variational predictor samples its latent here)."""
        return self.swin(self.embed(x).permute(0, 2, 3, 1)).permute(0, 3, 1, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.project(torch.cat([self.transition(x), x], dim=1))


class VariationalStatePredictor(StatePredictor):
    """E2: the state predictor's latent is Gaussian, ``z = mu + sigma * eps`` (a VAE's
    reparametrisation), ``mu`` and ``log sigma^2`` 1x1 heads on the Swin output; in training mode
    ``kl`` holds the KL divergence to N(0, I) of the last calls (mean over latent units), for the loss.

    ``generator``: the noise source at evaluation (seeded by the loader, so samples reproduce).
    """

    def __init__(self, channels: int, resolution: tuple[int, int], embed: int, heads: int, depth: int,
                 window: int):
        super().__init__(channels, resolution, embed, heads, depth, window)
        self.heads = nn.Conv2d(embed, 2 * embed, 1)
        self.kl: list[torch.Tensor] = []
        self.generator: torch.Generator | None = None

    def transition(self, x: torch.Tensor) -> torch.Tensor:
        mu, log_var = self.heads(super().transition(x)).chunk(2, dim=1)
        log_var = log_var.clamp(-10.0, 10.0)
        if self.training:   # the loss's term; kept at evaluation it would pile up, sample after sample
            self.kl.append(0.5 * (mu.pow(2) + log_var.exp() - 1.0 - log_var).mean())
        eps = torch.randn(mu.shape, generator=self.generator, device=mu.device, dtype=mu.dtype)
        return mu + (0.5 * log_var).exp() * eps


PREDICTORS = {"shared": StatePredictor, "unshared": StatePredictor, "vae": VariationalStatePredictor}


class StateRollout(nn.Module):
    """Stage 3 over every scale: ``F_t`` -> the states at ``steps`` (e.g. 0, 1, 3, 5).

    ``shared``: one transition per scale applied recursively (``F_{t+m} = f^m(F_t)``, thesis);
    ``unshared`` (E1): step ``m`` has its own transition ``f_m``; ``vae`` (E2): one shared
    variational transition.
    """

    def __init__(self, channels: Sequence[int], resolutions: Sequence[tuple[int, int]], steps: Sequence[int],
                 kind: str, embed: int, heads: Sequence[int], depth: int, window: int):
        super().__init__()
        if kind not in PREDICTORS:
            raise ValueError(f"state predictor {kind!r}: choose one of {', '.join(PREDICTORS)}")
        self.steps = tuple(int(s) for s in steps)
        if list(self.steps) != sorted(set(self.steps)) or self.steps[0] < 0:
            raise ValueError(f"state steps must be increasing and >= 0, got {self.steps}")
        self.kind = kind
        n_modules = max(self.steps) if kind == "unshared" else min(1, max(self.steps))
        self.transitions = nn.ModuleList(
            nn.ModuleList(PREDICTORS[kind](c, r, embed, h, depth, window) for c, r, h in zip(channels, resolutions, heads))
            for _ in range(n_modules))

    def transition(self, m: int) -> nn.ModuleList:
        """The per-scale modules taking ``F_{t+m-1}`` to ``F_{t+m}``."""
        return self.transitions[m - 1 if self.kind == "unshared" else 0]

    def forward(self, present: Sequence[torch.Tensor]) -> dict[int, list[torch.Tensor]]:
        states, current = {}, list(present)
        if 0 in self.steps:
            states[0] = current
        for m in range(1, max(self.steps) + 1):
            current = [f(x) for f, x in zip(self.transition(m), current)]
            if m in self.steps:
                states[m] = current
        return states

    def take_kl(self) -> torch.Tensor | None:
        """The variational transitions' mean KL term since the last call (None unless E2)."""
        if self.kind != "vae":
            return None
        kls = [kl for scale in self.transitions for f in scale for kl in f.kl]
        for scale in self.transitions:
            for f in scale:
                f.kl = []
        return torch.stack(kls).mean() if kls else None


def load_pair_as_triplet(encoder: Encoder, path) -> None:
    """Start a triplet encoder (9 input channels) from a frame-pair pose encoder's file (6): the first
    convolution's kernels ``[W_a, W_b]`` become ``[W_a / 2, (W_a + W_b) / 2, W_b / 2]``, the mean of the
    pair network's responses to ``(tgt-1, tgt)`` and ``(tgt, tgt+1)`` (a constant input keeps its
    response); every other tensor is copied as it is."""
    given = read_state_dict(path)
    state = {}
    for key, mine in encoder.net.state_dict().items():
        if key not in given:
            raise EncoderError(f"{path}: tensor {key!r} of the encoder is missing (same architecture?)")
        value = given[key]
        if value.ndim == 4 and value.shape[1] == 6 and mine.shape[1] == 9 \
                and (value.shape[0], *value.shape[2:]) == (mine.shape[0], *mine.shape[2:]):
            a, b = value[:, :3], value[:, 3:]
            value = torch.cat([a / 2, (a + b) / 2, b / 2], dim=1)
        if value.shape != mine.shape:
            raise EncoderError(f"{path}: {key} has shape {tuple(value.shape)}, the encoder needs {tuple(mine.shape)}")
        state[key] = value
    encoder.net.load_state_dict(state)


class TripletPoseNet(nn.Module):
    """Monodepth2's pose network on a triplet: ``(I_{tgt-1}, I_tgt, I_{tgt+1})`` stacked on the
    channels -> ``(axis_angle, translation)`` ``(B, 2, 3)`` each: the motions ``^{tgt}T_{tgt-1}``
    and ``^{tgt+1}T_{tgt}`` (earlier camera into the later, as the kit's pair network gives them).
    ``weights``: a local frame-pair pose encoder's file (:func:`load_pair_as_triplet`)."""

    def __init__(self, encoder: str, weights=None, width: int = 256):
        super().__init__()
        self.encoder = Encoder(encoder, in_chans=9)
        if weights is not None:
            load_pair_as_triplet(self.encoder, weights)
        self.decoder = pose_decoder(self.encoder.channels[-1], width)
        self.decoder[-1] = nn.Conv2d(width, 12, 1)   # Monodepth2's decoder with two poses out

    def forward(self, triplet: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.decoder(self.encoder(triplet.flatten(1, 2))[-1])
        first, second = pose_from_map(out[:, :6]), pose_from_map(out[:, 6:])   # the spatial mean is per channel
        return torch.stack([first[0], second[0]], dim=1), torch.stack([first[1], second[1]], dim=1)
