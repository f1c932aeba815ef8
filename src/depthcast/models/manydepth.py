"""ManyDepth-style multi-frame depth (Watson et al. 2021), the chapter-4 baseline of tab:results.

- A **cost volume** at 1/4 resolution: target features ``f_t`` and source features ``f_s``
  (stride 4, a few channels), and for each depth hypothesis ``d_k`` every target pixel is
  back-projected at ``d_k``, moved by ``T_s_t`` and projected into the source
  (:func:`depthcast.geometry.source_pixel_coords`, the same mapping as eq:warpin_with_op);
  ``C_k(p) = mean_c |f_s(p_s^k) - f_t(p)|``, averaged over the sources that see the point.
- **Adaptive depth bins**: ``D`` hypotheses between ``d_min`` and ``d_max`` tracked from the
  single-frame network's predictions of each batch (ManyDepth's ``update_adaptive_depth_bins``:
  batch mean of the per-image min / max, widened by 0.9 / 1.1, exponential moving average 0.99).
- A **single-frame teacher** (encoder + multi-scale decoder) trained alongside, and the
  **consistency mask** where the cost volume's arg-min depth and the teacher disagree
  (:func:`consistency_mask`); there the multi-frame output is supervised by the teacher
  (:func:`consistency_loss`) instead of the photometric loss.
- The multi-frame encoder is ManyDepth's: a ResNet's stem and first stage give the stride-4
  features, a 1x1 convolution the matching features, the cost volume is concatenated to the
  target's stride-4 features, reduced back and passed through the remaining ResNet stages.

Not reproduced: ManyDepth's static-camera / random-source augmentation and its teacher freezing
schedule (a training-loop matter).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import timm
import torch
import torch.nn.functional as F
from torch import nn

from depthcast.geometry import scale_intrinsics, source_pixel_coords
from depthcast.geometry.warp import INSIDE_TOL_PX, sample_image
from depthcast.models.depth_decoder import DepthDecoder, sigmoid_to_depth
from depthcast.models.encoders import INPUT_MEAN, INPUT_STD, Encoder, EncoderError, read_state_dict
from depthcast.models.pose import PoseNet, pair_to_source_target

BINNING = ("linear", "inverse")


# ------------------------------------------------------------------------------------ cost volume
def depth_bins(d_min: float, d_max: float, n: int, binning: str = "linear") -> torch.Tensor:
    """``(n,)`` depth hypotheses in ``[d_min, d_max]``: equally spaced in depth (ManyDepth's default)
    or in inverse depth (``"inverse"``, denser near the camera); increasing."""
    if binning not in BINNING:
        raise ValueError(f"binning must be one of {BINNING}, got {binning!r}")
    if not 0 < d_min < d_max or n < 2:
        raise ValueError(f"need 0 < d_min < d_max and n >= 2, got {d_min}, {d_max}, {n}")
    if binning == "linear":
        return torch.linspace(d_min, d_max, n)
    return 1.0 / torch.linspace(1.0 / d_min, 1.0 / d_max, n)


def cost_volume(target_feats: torch.Tensor, source_feats: torch.Tensor, K: torch.Tensor, T_source_target: torch.Tensor,
                bins: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Plane-sweep matching cost of the target against its sources.

    Args:
        target_feats: ``(B, C, h, w)``.
        source_feats: ``(B, S, C, h, w)``.
        K: ``(B, 3, 3)`` (or ``(3, 3)``) intrinsics *at the feature resolution*.
        T_source_target: ``(B, S, 4, 4)``.
        bins: ``(D,)`` depth hypotheses (shared by the batch).

    Returns:
        ``cost`` ``(B, D, h, w)``: mean absolute feature difference averaged over the sources in
        which the hypothesis lands inside the image and in front of the camera; where none does,
        the pixel's largest valid cost (ManyDepth fills missing entries so they never win the
        arg-min); ``seen`` ``(B, D, h, w)`` the number of sources that saw it.
    """
    B, C, h, w = target_feats.shape
    S = source_feats.shape[1]
    D = bins.numel()
    if source_feats.shape != (B, S, C, h, w) or T_source_target.shape != (B, S, 4, 4):
        raise ValueError(f"source_feats must be (B, S, C, h, w) = ({B}, S, {C}, {h}, {w}) and T (B, S, 4, 4), got "
                         f"{tuple(source_feats.shape)}, {tuple(T_source_target.shape)}")
    K = K.expand(B, 3, 3) if K.dim() == 2 else K
    # coordinates and costs in fp32 whatever the features' dtype (bf16 autocast)
    bins = bins.to(device=target_feats.device, dtype=torch.float32)
    K, T_source_target = K.float(), T_source_target.float()
    total = target_feats.new_zeros(B, D, h, w, dtype=torch.float32)
    seen = torch.zeros_like(total)
    # all hypotheses of one source in one batched warp: (B D) planes of constant depth
    depth = bins.view(1, D, 1, 1, 1).expand(B, D, 1, h, w).reshape(B * D, 1, h, w)
    K_rep = K.repeat_interleave(D, dim=0)
    for s in range(S):
        T = T_source_target[:, s].repeat_interleave(D, dim=0)
        pixels, z = source_pixel_coords(depth, K_rep, T)
        f_s = source_feats[:, s].repeat_interleave(D, dim=0)
        warped = sample_image(f_s, pixels, padding="zeros")
        u, v = pixels[..., 0], pixels[..., 1]
        inside = ((u >= -INSIDE_TOL_PX) & (u <= w - 1 + INSIDE_TOL_PX) & (v >= -INSIDE_TOL_PX)
                  & (v <= h - 1 + INSIDE_TOL_PX) & (z[:, 0] > 0)).to(total.dtype)
        diff = (warped - target_feats.repeat_interleave(D, dim=0)).abs().float().mean(1)
        total = total + (diff * inside).view(B, D, h, w)
        seen = seen + inside.view(B, D, h, w)
    cost = total / seen.clamp_min(1.0)
    missing = seen == 0
    fill = cost.masked_fill(missing, float("-inf")).amax(dim=1, keepdim=True)
    fill = torch.where(torch.isfinite(fill), fill, torch.zeros_like(fill))
    return torch.where(missing, fill.expand_as(cost), cost), seen


def lowest_cost_depth(cost: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """``(B, D, h, w)`` cost -> ``(B, 1, h, w)`` depth of the arg-min hypothesis (ManyDepth's ``lowest_cost``)."""
    return bins.to(cost)[cost.argmin(dim=1, keepdim=True)]


def consistency_mask(mono_depth: torch.Tensor, matching_depth: torch.Tensor, threshold: float = 1.0) -> torch.Tensor:
    """Pixels where the cost volume and the single-frame teacher disagree: ``(B, 1, H, W)`` bool.

    ManyDepth's ``compute_matching_mask``: the two agree where ``(d_cv - d_mono) / d_mono < 1``
    and ``(d_mono - d_cv) / d_cv < 1`` (neither is more than twice the other, for the default
    ``threshold`` of 1); the mask is the complement. ``matching_depth`` (the arg-min depth at
    1/4 resolution) is upsampled to ``mono_depth``'s size by nearest neighbour.
    """
    if matching_depth.shape[-2:] != mono_depth.shape[-2:]:
        matching_depth = F.interpolate(matching_depth, size=mono_depth.shape[-2:], mode="nearest")
    agree = ((matching_depth - mono_depth) / mono_depth < threshold) & \
            ((mono_depth - matching_depth) / matching_depth < threshold)
    return ~agree


def consistency_loss(multi_depth: torch.Tensor, mono_depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """ManyDepth's consistency term: L1 between the multi-frame depth and the *detached* teacher depth,
    averaged over the inconsistent pixels ``mask`` (0 if there are none). All ``(B, 1, H, W)``."""
    m = mask.to(multi_depth.dtype)
    return ((multi_depth - mono_depth.detach()).abs() * m).sum() / m.sum().clamp_min(1.0)


class AdaptiveDepthBins(nn.Module):
    """The tracked ``(d_min, d_max)`` of the cost volume (buffers: saved with the weights).

    :meth:`update` with the teacher's depth ``(B, 1, H, W)`` of a batch: ``d_min = max(floor,
    0.9 mean_b min(D_b))``, ``d_max = 1.1 mean_b max(D_b)``, each tracked with ``momentum``
    (ManyDepth: 0.99; 0 uses the batch's values directly).
    """

    def __init__(self, num_bins: int, init_min: float = 0.1, init_max: float = 10.0, momentum: float = 0.99,
                 floor: float = 0.1, binning: str = "linear"):
        super().__init__()
        self.num_bins, self.momentum, self.floor, self.binning = num_bins, momentum, floor, binning
        self.register_buffer("d_min", torch.tensor(float(init_min)))
        self.register_buffer("d_max", torch.tensor(float(init_max)))

    @torch.no_grad()
    def update(self, mono_depth: torch.Tensor) -> None:
        d = mono_depth.detach().float().flatten(1)
        lo = max(self.floor, 0.9 * float(d.min(1).values.mean()))
        hi = 1.1 * float(d.max(1).values.mean())
        m = self.momentum
        self.d_min.mul_(m).add_((1 - m) * lo)
        self.d_max.mul_(m).add_((1 - m) * hi)
        if self.d_max <= self.d_min:  # degenerate (constant) predictions early in training
            self.d_max.copy_(self.d_min * 1.1 + 1e-3)

    def bins(self) -> torch.Tensor:
        return depth_bins(float(self.d_min), float(self.d_max), self.num_bins, self.binning).to(self.d_min.device)


# ----------------------------------------------------------------------------------- the networks
@dataclass(frozen=True)
class ManyDepthOptions:
    """ManyDepth-style model (cpu / paper): ResNet-18 both, 32 / 96 bins."""

    encoder: str = "resnet18"            # a timm ResNet (the multi-frame encoder splits its stages)
    encoder_weights: str | None = None
    pose_encoder: str = "resnet18"
    pose_weights: str | None = None
    decoder_channels: tuple[int, ...] = (16, 32, 64, 128, 256)
    scales: int = 4
    num_bins: int = 32                   # ManyDepth 96
    matching_channels: int = 16
    binning: str = "linear"
    bins_momentum: float = 0.99
    init_min_depth: float = 0.1          # ManyDepth's initial tracker values
    init_max_depth: float = 10.0
    min_depth: float = 0.1               # sigmoid_to_depth range
    max_depth: float = 100.0
    consistency_threshold: float = 1.0
    matching_sources: tuple[int, ...] = (0,)   # which sources build the cost volume (ManyDepth: t-1 only)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "ManyDepthOptions":
        v = {k: tuple(x) if isinstance(x, list) else x for k, x in dict(values).items()}
        unknown = set(v) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown ManyDepth option(s): {', '.join(sorted(unknown))}")
        return cls(**v)


class MultiFrameEncoder(nn.Module):
    """ResNet with a cost volume after its first stage (ManyDepth's ``ResnetEncoderMatching``).

    ``forward(target, sources, K, T_source_target, bins)`` -> ``(features, cost)``: the five
    features (strides 2..32) of the target for the depth decoder, the stride-4 one carrying the
    cost volume; ``cost`` ``(B, D, H/4, W/4)``.
    """

    def __init__(self, name: str = "resnet18", num_bins: int = 32, matching_channels: int = 16,
                 weights: str | None = None):
        super().__init__()
        net = timm.create_model(name, pretrained=False, num_classes=0)
        if not all(hasattr(net, a) for a in ("conv1", "bn1", "act1", "maxpool", "layer1", "layer4")):
            raise EncoderError(f"the multi-frame encoder needs a timm ResNet, got {name!r}")
        if weights is not None:  # a classifier head in the file is ignored; every backbone tensor must be there
            missing, _ = net.load_state_dict(read_state_dict(weights), strict=False)
            if missing:
                raise EncoderError(f"{weights}: {len(missing)} tensors of {name} are missing (e.g. {missing[0]!r})")
        self.stem = nn.Sequential(net.conv1, net.bn1, net.act1)
        self.stage1 = nn.Sequential(net.maxpool, net.layer1)
        self.stages = nn.ModuleList([net.layer2, net.layer3, net.layer4])
        info = net.feature_info
        self.channels = tuple(i["num_chs"] for i in info)
        c4 = self.channels[1]
        self.prematching = nn.Sequential(nn.Conv2d(c4, matching_channels, 1), nn.ReLU(inplace=True))
        self.reduce = nn.Sequential(nn.Conv2d(c4 + num_bins, c4, 3, padding=1), nn.ReLU(inplace=True))

    def _early(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f2 = self.stem((x - INPUT_MEAN) / INPUT_STD)
        return f2, self.stage1(f2)

    def forward(self, target: torch.Tensor, sources: torch.Tensor, K: torch.Tensor, T_source_target: torch.Tensor,
                bins: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        B, S = sources.shape[:2]
        H, W = target.shape[-2:]
        f2, f4 = self._early(target)
        m_t = self.prematching(f4)
        _, f4_s = self._early(sources.flatten(0, 1))
        m_s = self.prematching(f4_s).unflatten(0, (B, S))
        h, w = f4.shape[-2:]
        K4 = scale_intrinsics(K.expand(B, 3, 3) if K.dim() == 2 else K, w / W, h / H)
        cost, _ = cost_volume(m_t, m_s, K4, T_source_target, bins)
        x = self.reduce(torch.cat([f4, cost], dim=1))
        feats = [f2, x]
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return feats, cost


@dataclass
class ManyDepthOutput:
    """``mono_disps`` / ``multi_disps``: sigmoid maps per scale (full resolution first) of the teacher
    and the multi-frame network; ``poses`` ``(B, s, 4, 4)`` ``T_s_t``; ``cost`` ``(B, D, H/4, W/4)``;
    ``bins`` ``(D,)``; ``matching_depth`` ``(B, 1, H/4, W/4)``; ``inconsistent`` ``(B, 1, H, W)`` bool."""

    mono_disps: list[torch.Tensor]
    multi_disps: list[torch.Tensor]
    poses: torch.Tensor
    cost: torch.Tensor
    bins: torch.Tensor
    matching_depth: torch.Tensor
    inconsistent: torch.Tensor


class ManyDepthModel(nn.Module):
    """Teacher (single frame), pose network, multi-frame network with the adaptive cost volume."""

    def __init__(self, options: ManyDepthOptions = ManyDepthOptions()):
        super().__init__()
        o = self.options = options
        self.teacher_encoder = Encoder(o.encoder, weights=o.encoder_weights)
        self.teacher_decoder = DepthDecoder(self.teacher_encoder.channels, o.decoder_channels, scales=o.scales)
        self.pose = PoseNet(o.pose_encoder, weights=o.pose_weights)
        self.multi_encoder = MultiFrameEncoder(o.encoder, o.num_bins, o.matching_channels, o.encoder_weights)
        self.multi_decoder = DepthDecoder(self.multi_encoder.channels, o.decoder_channels, scales=o.scales)
        self.bins = AdaptiveDepthBins(o.num_bins, o.init_min_depth, o.init_max_depth, o.bins_momentum,
                                      floor=o.min_depth, binning=o.binning)

    def to_depth(self, sigma: torch.Tensor) -> torch.Tensor:
        return sigmoid_to_depth(sigma, self.options.min_depth, self.options.max_depth)

    def depth_outputs(self, image: torch.Tensor) -> list[torch.Tensor]:
        """The single-frame teacher's sigmoid maps of ``image`` ``(B, 3, H, W)`` (the multi-frame
        network needs past frames and intrinsics: :func:`depthcast.depthkit.manydepth.multi_frame_predictor`)."""
        return self.teacher_decoder(self.teacher_encoder(image))

    def poses(self, target: torch.Tensor, sources: torch.Tensor, source_is_earlier: Sequence[bool]) -> torch.Tensor:
        """``(B, s, 4, 4)`` ``T_s_t`` from the PoseNet fed each pair in temporal order (as ch4's baseline)."""
        B, S = sources.shape[:2]
        if len(source_is_earlier) != S:
            raise ValueError(f"{S} sources but {len(source_is_earlier)} source_is_earlier flags")
        earlier = torch.cat([sources[:, k] if e else target for k, e in enumerate(source_is_earlier)])
        later = torch.cat([target if e else sources[:, k] for k, e in enumerate(source_is_earlier)])
        aa, tr = (x.float() for x in self.pose(earlier, later))   # geometry in fp32
        return torch.stack([pair_to_source_target(aa[k * B:(k + 1) * B], tr[k * B:(k + 1) * B], e)
                            for k, e in enumerate(source_is_earlier)], dim=1)

    def forward(self, target: torch.Tensor, sources: torch.Tensor, K: torch.Tensor,
                source_is_earlier: Sequence[bool] = (True, False)) -> ManyDepthOutput:
        """Args: ``target`` ``(B, 3, H, W)``, ``sources`` ``(B, s, 3, H, W)``, ``K`` ``(B, 3, 3)`` full resolution.

        The cost volume uses the sources in ``options.matching_sources`` and the current tracked
        bins; in training mode the bins are then updated from this batch's teacher depth
        (ManyDepth updates after the forward pass too).
        """
        mono = self.teacher_decoder(self.teacher_encoder(target))
        poses = self.poses(target, sources, source_is_earlier)
        idx = list(self.options.matching_sources)
        bins = self.bins.bins()
        feats, cost = self.multi_encoder(target, sources[:, idx], K, poses[:, idx], bins)
        multi = self.multi_decoder(feats)
        mono_depth = self.to_depth(mono[0].float())
        matching = lowest_cost_depth(cost, bins)
        inconsistent = consistency_mask(mono_depth.detach(), matching, self.options.consistency_threshold)
        if self.training:
            self.bins.update(mono_depth)
        return ManyDepthOutput(mono, multi, poses, cost, bins, matching, inconsistent)
