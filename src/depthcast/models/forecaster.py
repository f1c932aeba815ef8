"""Chapter 5's networks: the Temporal Aggregation Module, the forecasting depth network and the
forecasting pose networks (thesis ch5 "The architecture", fig:icpr_architecture).

Shapes: a context is ``(B, K, 3, H, W)``, frames in time order ``t-(K-1) .. t`` (the last one is
the present). Everything here forecasts from the context only (eq:problem_formulation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from depthcast.models.encoders import Encoder, EncoderError, read_state_dict
from depthcast.models.pose import POSE_SCALE


def temporal_encoding(k: int, d_model: int, device=None) -> torch.Tensor:
    """``(k, d_model)`` sinusoidal encoding of the frames' time offsets ``-(k-1) .. 0`` (Vaswani et al.'s
    table, indexed by the offset from the present frame so that the present has the same code for
    any k; this is what makes the TAM sensitive to the frames' order)."""
    position = torch.arange(-(k - 1), 1, dtype=torch.float32, device=device)[:, None]
    frequency = torch.exp(torch.arange(0, d_model, 2, dtype=torch.float32, device=device)
                          * (-math.log(10_000.0) / d_model))
    code = torch.zeros(k, d_model, device=device)
    code[:, 0::2] = torch.sin(position * frequency)
    code[:, 1::2] = torch.cos(position * frequency)[:, : d_model // 2]
    return code


class TemporalAggregation(nn.Module):
    """The TAM (thesis ch5 "Temporal aggregation module"): the last encoder level of every context
    frame, ``(B, K, C, h, w)``, through

    - the *embedding projection* ``R^{K x C x h x w} -> R^{K x d_model}`` (a 1x1 convolution to
      ``embed_channels``, then a linear map of the flattened ``embed_channels x h x w``: the plain
      flattening "is not memory efficient for the transformers"), plus the frames' temporal encoding;
    - an ``N``-layer transformer encoder (``heads`` heads, feed-forward ``ffn``) correlating the frames.

    Returns ``(B, K, d_model)``: the fused spatio-temporal tokens, one per frame.
    """

    def __init__(self, channels: int, feature_size: tuple[int, int], d_model: int, heads: int, layers: int,
                 ffn: int, embed_channels: int, dropout: float = 0.0):
        super().__init__()
        h, w = feature_size
        self.reduce = nn.Conv2d(channels, embed_channels, 1)
        self.embed = nn.Linear(embed_channels * h * w, d_model)
        layer = nn.TransformerEncoderLayer(d_model, heads, ffn, dropout=dropout, batch_first=True)
        self.transformer = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.d_model = d_model

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        b, k = features.shape[:2]
        tokens = self.embed(self.reduce(features.flatten(0, 1)).flatten(1)).view(b, k, -1)
        return self.transformer(tokens + temporal_encoding(k, self.d_model, tokens.device).to(tokens.dtype))


class TokenToMap(nn.Module):
    """The present frame's TAM token back to a ``(B, channels, h, w)`` map the decoder concatenates
    with the present frame's last encoder level (``dec f = [enc f_t, TAM(enc f_{t-3:t})]``)."""

    def __init__(self, d_model: int, channels: int, feature_size: tuple[int, int]):
        super().__init__()
        self.shape = (channels, *feature_size)
        self.linear = nn.Linear(d_model, channels * feature_size[0] * feature_size[1])

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.linear(tokens[:, -1])).view(tokens.shape[0], *self.shape)


class ConcatenatedFeatures(nn.Module):
    """Ablation (a) "without TAM": the context's last encoder levels concatenated along channels
    and mixed by a 1x1 convolution into the same ``(B, channels, h, w)`` map."""

    def __init__(self, channels: int, frames: int, out_channels: int):
        super().__init__()
        self.mix = nn.Conv2d(frames * channels, out_channels, 1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.mix(features.flatten(1, 2)))


def _up_level(c_in: int, c_out: int) -> nn.Sequential:
    """A decoder level (thesis: "transposed convolution with a kernel of 3x3 ..., batch
    normalization and Relu activation in that order"): x2 resolution."""
    return nn.Sequential(nn.ConvTranspose2d(c_in, c_out, 3, stride=2, padding=1, output_padding=1),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class ForecastDecoder(nn.Module):
    """The forecasting decoder: from stride ``2^n`` to full resolution, one :func:`_up_level` per
    stride; after the level that reaches stride 2 the present frame's first encoder level (the
    "skip connection at the start of ResNet") is concatenated. A forecasting head (1x1 conv +
    sigmoid) on each of the last ``scales`` levels; ``forward`` returns them full resolution first.
    """

    def __init__(self, in_channels: int, skip_channels: int, channels: Sequence[int], scales: int):
        super().__init__()
        n = len(channels)
        if not 1 <= scales <= n:
            raise ValueError(f"scales must be in [1, {n}], got {scales}")
        self.scales = scales
        self.levels = nn.ModuleList()
        c = in_channels
        for i in reversed(range(n)):   # level i outputs stride 2^i
            self.levels.append(_up_level(c + (skip_channels if i == 0 else 0), channels[i]))
            c = channels[i]
        self.heads = nn.ModuleList(nn.Conv2d(channels[s], 1, 1) for s in range(scales))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> list[torch.Tensor]:
        n = len(self.levels)
        outputs: list[torch.Tensor | None] = [None] * self.scales
        for level, up in enumerate(self.levels):
            i = n - 1 - level
            if i == 0:
                x = torch.cat([x, skip], dim=1)
            x = up(x)
            if i < self.scales:
                outputs[i] = torch.sigmoid(self.heads[i](x))
        return outputs


def pose_decoder(channels: int, width: int) -> nn.Sequential:
    """Monodepth2's pose decoder over a feature map: 6 numbers per position, averaged by the caller."""
    return nn.Sequential(nn.Conv2d(channels, width, 1), nn.ReLU(inplace=True),
                         nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(width, 6, 1))


def pose_from_map(out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, 6, h, w)`` decoder output -> ``(axis_angle, translation)``, scaled to start near identity."""
    out = out.mean(dim=(2, 3)) * POSE_SCALE
    return out[:, :3], out[:, 3:]


def load_tiled(encoder: Encoder, path) -> None:
    """Load encoder weights whose first convolution takes fewer input channels than ``encoder``'s
    (a pose encoder trained on a frame pair, for a context of k frames): its kernels are tiled over
    the new channels and divided by the repeats, so that the response to a constant input is kept
    (timm's rule for RGB weights on N channels; timm itself only adapts 3-channel kernels)."""
    given = read_state_dict(path)
    state = {}
    for key, mine in encoder.net.state_dict().items():
        if key not in given:
            raise EncoderError(f"{path}: tensor {key!r} of the encoder is missing (same architecture?)")
        value = given[key]
        if value.shape != mine.shape and value.ndim == 4 and value.shape[1] and mine.shape[1] % value.shape[1] == 0 \
                and (value.shape[0], *value.shape[2:]) == (mine.shape[0], *mine.shape[2:]):
            repeats = mine.shape[1] // value.shape[1]
            value = value.repeat(1, repeats, 1, 1) / repeats
        if value.shape != mine.shape:
            raise EncoderError(f"{path}: {key} has shape {tuple(value.shape)}, the encoder needs {tuple(mine.shape)}")
        state[key] = value
    encoder.net.load_state_dict(state)


def load_decoder(decoder: nn.Module, path, prefix: str = "decoder.") -> None:
    """Start ``decoder`` from the ``prefix`` tensors of a trained model's weights file (e.g. the
    chapter-4 Monodepth2-style baseline's ``decoder.*``). Heads the file has and ``decoder`` has not
    (fewer scales) are left out; a layer with more input channels than the file's (the forecaster's
    bottleneck, which also takes the TAM's map) gets the file's kernels on the first channels and
    zeros on the others, so that the new input starts without effect."""
    given = {k[len(prefix):]: v for k, v in read_state_dict(path).items() if k.startswith(prefix)}
    if not given:
        raise EncoderError(f"{path}: no {prefix}* tensors (not a Monodepth2-style model's weights?)")
    state = {}
    for key, mine in decoder.state_dict().items():
        if key not in given:
            raise EncoderError(f"{path}: tensor {prefix}{key} is missing (is it a decoder of the same channels?)")
        value = given[key]
        if value.shape != mine.shape and value.ndim == 4 and value.shape[1] < mine.shape[1] \
                and (value.shape[0], *value.shape[2:]) == (mine.shape[0], *mine.shape[2:]):
            value = torch.cat([value, value.new_zeros(value.shape[0], mine.shape[1] - value.shape[1],
                                                      *value.shape[2:])], dim=1)
        if value.shape != mine.shape:
            raise EncoderError(f"{path}: {prefix}{key} has shape {tuple(value.shape)}, the decoder needs "
                               f"{tuple(mine.shape)}")
        state[key] = value
    decoder.load_state_dict(state)


def load_pose_decoder(decoder: nn.Sequential, path, steps: int, prefix: str = "pose.decoder.") -> None:
    """Start a forecast pose decoder from a trained frame-pair pose network's (the ``pose.decoder.*``
    tensors of a Monodepth2-style model, e.g. the chapter-4 baseline), with its output layer scaled
    by ``steps``: the pair network gives the motion of one frame step, and ``steps`` of them at
    constant velocity are the motion of t -> t+n (exact for the translation, to first order for
    the rotation). A forecaster so started predicts the constant-velocity extrapolation of the
    context's motion, and learns from there."""
    load_decoder(decoder, path, prefix=prefix)
    with torch.no_grad():
        decoder[-1].weight.mul_(steps)
        decoder[-1].bias.mul_(steps)


class ContextPoseNet(nn.Module):
    """The forecasting pose network (thesis: a ResNet feature extractor + Monodepth2's pose decoder
    on the context frames only): the ``frames`` context images stacked on the channels.

    ``forward(context)`` -> ``(axis_angle, translation)`` ``(B, 3)`` each: the forecast motion
    ``^{t+n}T_t`` that maps points of the present camera into the camera of ``t + n``. ``weights``:
    a local encoder file, e.g. a frame-pair pose encoder's (:func:`load_tiled` spreads its kernels
    over the context); ``decoder_weights``: a trained Monodepth2-style model whose pose decoder
    starts this one, extrapolated ``horizon`` frames ahead (:func:`load_pose_decoder`).
    """

    def __init__(self, encoder: str, frames: int, weights=None, width: int = 256, decoder_weights=None,
                 horizon: int = 1):
        super().__init__()
        self.encoder = Encoder(encoder, in_chans=3 * frames)
        if weights is not None:
            load_tiled(self.encoder, weights)
        self.decoder = pose_decoder(self.encoder.channels[-1], width)
        if decoder_weights is not None:
            load_pose_decoder(self.decoder, decoder_weights, horizon)

    def forward(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return pose_from_map(self.decoder(self.encoder(context.flatten(1, 2))[-1]))


class SharedFeaturePose(nn.Module):
    """Ablation (b) "shared pose/depth features": the pose decoder reads the depth encoder's last
    level of every context frame (concatenated on the channels) instead of its own encoder."""

    def __init__(self, channels: int, frames: int, width: int = 256):
        super().__init__()
        self.decoder = pose_decoder(frames * channels, width)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return pose_from_map(self.decoder(features.flatten(1, 2)))
