"""Chapter 5's forecasting families and their one objective (thesis ch5, eq:problem_formulation).

A forecaster maps the context ``I_{t-(k-1)} .. I_t`` to the depth of ``t + n`` and the motion
``^{t+n}T_t`` (eq:problem_formulation), and is trained by reconstructing ``I_{t+n}`` from the
present frame ``I_t`` warped with both (sec:objetives: SSIM + L1, the auto-mask against the
unwarped ``I_t``, edge-aware smoothness, over the decoder's scales) — one call of
:func:`depthcast.losses.reprojection.self_supervised_loss` with ``I_t`` as the only source.

- :class:`TAMForecaster` — the thesis's network: a shared encoder on every context frame, the
  Temporal Aggregation Module, the transposed-convolution decoder fed the present frame's skips
  (``ch5.model.decoder: transposed``; ``monodepth2``: the kit's decoder over the present frame's
  pyramid, startable from the chapter-4 baseline's), and a pose network on the context;
  ablations (a) without TAM and (b) shared pose/depth features are its switches
  (``Ch5VariantConfig``).
- :class:`ForecastMonodepth2` — the baseline: Monodepth2's depth and pose networks with the
  context frames concatenated as their input.
"""

from __future__ import annotations

import torch
from torch import nn

from depthcast.config import Ch5NetConfig, Ch5VariantConfig
from depthcast.depthkit.common import Batch, FamilyLoss, autocast, register_loss, unwrap
from depthcast.losses.reprojection import self_supervised_loss
from depthcast.models.depth_decoder import DepthDecoder, sigmoid_to_depth
from depthcast.models.encoders import Encoder
from depthcast.models.forecaster import (ConcatenatedFeatures, ContextPoseNet, ForecastDecoder, SharedFeaturePose,
                                         TemporalAggregation, TokenToMap, load_decoder)
from depthcast.models.pose import pair_to_source_target

Pose = tuple[torch.Tensor, torch.Tensor]


class Forecaster(nn.Module):
    """Base of the forecasting families: ``forward(context (B, K, 3, H, W)) -> (disps, (axis_angle,
    translation))``, the sigmoid maps of ``D(t+n)`` full resolution first and ``^{t+n}T_t``."""

    def __init__(self, cfg: Ch5NetConfig, variant: Ch5VariantConfig, context: int):
        super().__init__()
        self.context, self.horizon = int(context), int(variant.horizon)
        self.min_depth, self.max_depth = cfg.min_depth, cfg.max_depth

    def to_depth(self, sigma: torch.Tensor) -> torch.Tensor:
        return sigmoid_to_depth(sigma, self.min_depth, self.max_depth)

    def _check(self, context: torch.Tensor) -> None:
        if context.ndim != 5 or context.shape[1] != self.context or context.shape[2] != 3:
            raise ValueError(f"a forecaster of k={self.context} takes (B, {self.context}, 3, H, W) context frames, "
                             f"got {tuple(context.shape)}")

    def depth_outputs(self, context: torch.Tensor) -> list[torch.Tensor]:
        return self(context)[0]


def context_pose_net(cfg: Ch5NetConfig, variant: Ch5VariantConfig, context: int) -> ContextPoseNet:
    """The forecast pose network of both families, its decoder started (when ``pose_decoder_weights``
    names a trained model) as the constant-velocity extrapolation over the variant's horizon."""
    return ContextPoseNet(cfg.pose_encoder, context, cfg.pose_weights, cfg.pose_width,
                          decoder_weights=cfg.pose_decoder_weights, horizon=variant.horizon)


class TAMForecaster(Forecaster):
    """The thesis's forecaster (fig:icpr_architecture): encoder per frame -> TAM -> decoder; pose net.

    ``feature_size``: the last encoder level's ``(h, w)`` (input size / 32), which the TAM's
    embedding projection is built for.
    """

    def __init__(self, cfg: Ch5NetConfig, variant: Ch5VariantConfig, context: int, feature_size: tuple[int, int]):
        super().__init__(cfg, variant, context)
        self.encoder = Encoder(cfg.encoder, weights=cfg.encoder_weights)
        c = self.encoder.channels[-1]
        if variant.tam:
            self.motion = nn.Sequential(
                TemporalAggregation(c, feature_size, cfg.d_model, cfg.heads, cfg.layers, cfg.ffn, cfg.embed_channels),
                TokenToMap(cfg.d_model, cfg.embed_channels, feature_size))
        else:
            self.motion = ConcatenatedFeatures(c, context, cfg.embed_channels)
        self.kit_decoder = cfg.decoder == "monodepth2"
        if self.kit_decoder:   # the present frame's whole pyramid, the motion map joining its last level
            self.decoder = DepthDecoder([*self.encoder.channels[:-1], c + cfg.embed_channels], cfg.decoder_channels,
                                        scales=variant.scales, reductions=self.encoder.reductions)
            if cfg.decoder_weights is not None:
                load_decoder(self.decoder, cfg.decoder_weights)
        else:
            if cfg.decoder_weights is not None:
                raise ValueError("ch5.model.decoder_weights: the thesis's transposed decoder has no trained "
                                 "counterpart to start from; set decoder: monodepth2 or decoder_weights: null")
            self.decoder = ForecastDecoder(c + cfg.embed_channels, self.encoder.channels[0], cfg.decoder_channels,
                                           variant.scales)
        self.shared_encoder = variant.shared_encoder
        self.pose = (SharedFeaturePose(c, context, cfg.pose_width) if variant.shared_encoder
                     else context_pose_net(cfg, variant, context))

    def forward(self, context: torch.Tensor) -> tuple[list[torch.Tensor], Pose]:
        self._check(context)
        b, k = context.shape[:2]
        features = [f.view(b, k, *f.shape[1:]) for f in self.encoder(context.flatten(0, 1))]
        last = features[-1]
        bottleneck = torch.cat([last[:, -1], self.motion(last)], dim=1)
        if self.kit_decoder:
            disps = self.decoder([f[:, -1] for f in features[:-1]] + [bottleneck])
        else:
            disps = self.decoder(bottleneck, features[0][:, -1])
        pose = self.pose(last) if self.shared_encoder else self.pose(context)
        return disps, pose


class ForecastMonodepth2(Forecaster):
    """ForecastMonodepth2 (thesis ch5 "Baselines"): Monodepth2 "with a modified input. The context
    images are concatenated and used as input for both depth and pose networks"."""

    def __init__(self, cfg: Ch5NetConfig, variant: Ch5VariantConfig, context: int):
        super().__init__(cfg, variant, context)
        self.encoder = Encoder(cfg.encoder, in_chans=3 * context, weights=cfg.encoder_weights)
        self.decoder = DepthDecoder(self.encoder.channels, cfg.decoder_channels, scales=variant.scales,
                                    reductions=self.encoder.reductions)
        if cfg.decoder_weights is not None:
            load_decoder(self.decoder, cfg.decoder_weights)
        self.pose = context_pose_net(cfg, variant, context)

    def forward(self, context: torch.Tensor) -> tuple[list[torch.Tensor], Pose]:
        self._check(context)
        return self.decoder(self.encoder(context.flatten(1, 2))), self.pose(context)


def build_forecaster(cfg: Ch5NetConfig, variant: Ch5VariantConfig, context: int,
                     image_size: tuple[int, int]) -> Forecaster:
    """The variant's family at network input ``image_size`` ``(H, W)``."""
    if variant.family == "forecast_monodepth2":
        return ForecastMonodepth2(cfg, variant, context)
    return TAMForecaster(cfg, variant, context, (image_size[0] // 32, image_size[1] // 32))


@register_loss(Forecaster)
class ForecastLoss(FamilyLoss):
    """Reconstruct ``I_{t+n}`` from ``I_t`` with the forecast depth and pose (thesis ch5 sec:objetives).

    The snippet spec must have the context as inputs, one target ``n`` and the present frame as its
    only source (:func:`depthcast.data.sequences.ch5`): a forecaster predicts one motion, that of
    t -> t+n. The networks see the colour-jittered frames, the loss the originals.
    """

    def loss(self, model: nn.Module, batch: Batch):
        spec = self.objective.spec
        target, t_pos, s_pos, _ = self.objective.single_target()
        if tuple(spec.sources[target]) != (0,):
            raise ValueError(f"snippet {spec.name!r}: a forecaster warps the present frame (source 0) into "
                             f"t+{target}, got sources {spec.sources[target]}")
        images = batch["image"]
        aug = batch.get("image_aug", images)
        with autocast(self.objective.precision, images.device):
            disps, (axis_angle, translation) = model(aug[:, list(spec.input_positions)])
        # the network forecasts ^{t+n}T_t (later <- earlier); the source t is the earlier frame
        T = pair_to_source_target(axis_angle.float(), translation.float(), source_is_earlier=True)[:, None]
        return self_supervised_loss(images[:, t_pos], images[:, s_pos], [d.float() for d in disps], T, batch["K"],
                                    unwrap(model).to_depth, self.options())


def forecast_predictor(model: Forecaster):
    """``context (B, K, 3, H, W) -> D(t+n) (B, 1, H, W)`` from the last (full-resolution) head."""
    device = next(model.parameters()).device

    def predict(frames: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return model.to_depth(model.depth_outputs(frames.to(device))[0].float())

    return predict
